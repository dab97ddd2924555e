"""Polynomial UAV trajectories through control waypoints, time allocation and yaw (§IV-D.1).

The paper (Zhu et al., ICRA 2021, §IV-D.1) connects the N control waypoints ``c_i = (p_i, ψ_i)`` with
N − 1 polynomial segments of k coefficients (k = 12) "for minimum-snap dynamics given a reference speed
and acceleration as shown in Richter et al." This module implements that construction:

* **Richter, Bry & Roy (2016), unconstrained QP.** Each segment is described by its end derivatives
  ``d = [p⁽⁰…m−1⁾(0), p⁽⁰…m−1⁾(T)]`` with m = k/2; the coefficients follow by ``c = A⁻¹ d`` and the
  segment cost ``∫₀ᵀ ‖p⁽ʳ⁾‖² dt = dᵀ A⁻ᵀ Q A⁻¹ d``. Sharing the knot derivatives between neighbouring
  segments makes derivatives 0…m−1 continuous; the fixed ones ``d_F`` (waypoint positions, and zero
  derivatives 1…m−1 at both ends: start and end at rest) and the free ones ``d_P`` (derivatives 1…m−1
  at interior waypoints) give the closed form ``d_P* = −R_PP⁻¹ R_PF d_F`` with ``R = Σ_s (A⁻ᵀ Q A⁻¹)_s``
  assembled over segments. x, y, z and the unwrapped yaw share R and are solved in one call.
* **Normalised time.** Every segment is written on τ = t / T ∈ [0, 1]. Then A⁻ᵀ Q A⁻¹ is one constant
  matrix ``H`` per (k, r) — computed once in exact rational arithmetic — and a segment of duration T
  contributes ``T^(1−2r+i+j) H_ij`` (i, j the derivative orders of the two entries). The free-variable
  system is solved after symmetric diagonal (Jacobi) scaling, which removes the T^(±…) spread.
* **Time allocation** (:func:`segment_times`): the authors' rule from mav_trajectory_generation
  (``estimateSegmentTimesNfabian``) or the velocity-ramp rule, each from v_max and a_max, floored by
  |Δψ| / yaw_rate_max and a minimum segment time.
* **Yaw** follows the waypoints' yaws the short way round (differences wrapped into (−π, π]) and is the
  fourth dimension of the same minimum-derivative problem. Its peak rate is computed per segment (grid
  plus Newton refinement of the extrema of dψ/dt); segments that exceed yaw_rate_max are stretched by the
  excess ratio and the problem re-solved once, and any remaining excess is removed by stretching all
  segment times by the same factor, which scales every rate by exactly 1/c (the solution for times c·T is
  ``p(t / c)``), so the limit holds by construction.
* **End constraints** (:class:`EndConstraints`): ours, or the authors' (issue 27 row 5: the 5th end derivative
  free, no yaw-rate limit, a 0.01 s minimum segment time).

The paper states minimum snap (``derivative=4``, the default); the authors' code minimises acceleration
(``derivative=2``). The constant matrices, the solve and the peak-rate search are in :mod:`ipp.polynomials`.

Shapes: S segments, N = S + 1 waypoints, k coefficients per segment, m = k / 2 continuous derivatives,
D = 4 dimensions (x, y, z, yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ipp import checks
from ipp.polynomials import (
    cost_matrix,
    derivative_basis,
    layout,
    peak_rates,
    rate_grid,
    segment_coefficients,
    solve_knot_derivatives,
)

__all__ = [
    "END_DERIVATIVES",
    "RULES",
    "EndConstraints",
    "Limits",
    "Trajectory",
    "TrajectorySample",
    "segment_times",
    "wrap_angle",
]

RULES = ("authors", "ramp")
"""Time-allocation rules accepted by :func:`segment_times`."""

MAGIC_FABIAN_CONSTANT = 6.5
"""mav_trajectory_generation's ``estimateSegmentTimesNfabian`` constant."""

MIN_SEGMENT_TIME = 0.1
"""Default floor (s) on a segment's duration, for zero-length segments without yaw change."""

END_DERIVATIVES = ("all", "up_to_snap")
"""``trajectory.end_constraints.fixed_derivatives``: which derivatives are 0 at the trajectory's two ends. ``all``:
1…m−1 (at rest to the highest knot derivative; m = k/2 = 6 for k = 12); ``up_to_snap`` (the authors' code): 1…4,
the 5th and higher left to the optimisation (free knot variables, like an interior knot's)."""


@dataclass(frozen=True)
class EndConstraints:
    """How a trajectory meets its ends and its limits (``trajectory.end_constraints.*``; issue 27 row 5).

    ``fixed_derivatives`` (:data:`END_DERIVATIVES`): ``all`` (ours) or ``up_to_snap`` (the authors').
    ``yaw_rate_limit``: True (ours) floors each segment time at |Δψ| / yaw_rate_max and stretches segments whose
    peak yaw rate exceeds it; False (the authors') does neither (the yaw may turn faster than yaw_rate_max).
    ``min_segment_time`` (s, ≥ 0): the shortest segment (ours :data:`MIN_SEGMENT_TIME`, the authors' 0.01 s)."""

    fixed_derivatives: str = "all"
    yaw_rate_limit: bool = True
    min_segment_time: float = MIN_SEGMENT_TIME

    def __post_init__(self) -> None:
        if self.fixed_derivatives not in END_DERIVATIVES:
            raise ValueError(f"trajectory.end_constraints.fixed_derivatives={self.fixed_derivatives!r}, expected "
                             f"one of {', '.join(END_DERIVATIVES)}")
        if not isinstance(self.yaw_rate_limit, bool):
            value = self.yaw_rate_limit
            raise ValueError(f"trajectory.end_constraints.yaw_rate_limit={value!r}, expected true or false")
        checks.non_negative("trajectory.end_constraints.min_segment_time", self.min_segment_time, "s")

    @property
    def end_free_from(self) -> int | None:
        """The lowest end derivative left free (:func:`ipp.polynomials.layout`), None when all are fixed."""
        return 5 if self.fixed_derivatives == "up_to_snap" else None  # snap is the 4th: the 5th and up free

ENFORCE_LIMITS = True
"""Default of ``enforce_limits`` (:meth:`Trajectory.through`, ``World``, ``trajectory.enforce_limits`` in
conf/config.yaml): stretch segment times so sampled speed and acceleration respect the limits. Not in the
paper or the authors' code (``False`` reproduces them), but a flown trajectory should be flyable."""

_MAX_COEFFICIENTS = 20  # beyond this the solve loses more than ~1e-8 (relative) in knot continuity


@dataclass(frozen=True)
class Limits:
    """UAV dynamic limits used for time allocation (paper §V: 4 m/s, 3 m/s², 90°/s).

    ``v_max`` in m/s, ``a_max`` in m/s², ``yaw_rate_max`` in rad/s.
    """

    v_max: float = 4.0
    a_max: float = 3.0
    yaw_rate_max: float = np.pi / 2

    def __post_init__(self) -> None:
        for name, unit in (("v_max", "m/s"), ("a_max", "m/s²"), ("yaw_rate_max", "rad/s")):
            object.__setattr__(self, name, checks.positive(f"Limits.{name}", getattr(self, name), unit))


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Angles wrapped into (−π, π] (so a difference of exactly ±π turns by +π)."""
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2.0 * np.pi)


def _check_rule(rule: str) -> None:
    if rule not in RULES:
        raise ValueError(f"rule must be one of {RULES}, got {rule!r}")


def segment_times(
    distances: np.ndarray,
    limits: Limits | None = None,
    rule: str = "authors",
    *,
    yaw_changes: np.ndarray | None = None,
    min_time: float = 0.0,
) -> np.ndarray:
    """Segment durations (S,) in s from segment lengths ``distances`` (S,) in m.

    ``rule="authors"`` — mav_trajectory_generation's ``estimateSegmentTimesNfabian``, used by the authors:
    ``t = 2d/v · (1 + 6.5 · (v/a) · exp(−2d/v))``.
    ``rule="ramp"`` — a rest-to-rest velocity ramp (mav_trajectory_generation's
    ``computeTimeVelocityRamp``): ``t = 2√(d/a)`` if ``d < v²/a`` else ``2v/a + (d − v²/a)/v``.

    With ``yaw_changes`` (S,) in rad the time is at least ``|Δψ| / yaw_rate_max``; every time is at least
    ``min_time``. These are the times :meth:`Trajectory.through` starts from; it may stretch segments
    further so that the sampled yaw rate honours the limit.
    """
    limits = Limits() if limits is None else limits
    _check_rule(rule)
    d = np.asarray(distances, dtype=float)
    if d.ndim != 1:
        raise ValueError(f"distances must have shape (S,), got shape {d.shape}")
    if not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ValueError(f"distances must be finite and >= 0, got {d}")
    v, a = limits.v_max, limits.a_max
    if rule == "authors":
        t = 2.0 * d / v * (1.0 + MAGIC_FABIAN_CONSTANT * (v / a) * np.exp(-2.0 * d / v))
    else:
        ramp = v * v / a  # distance needed to reach v_max and brake again
        t = np.where(d < ramp, 2.0 * np.sqrt(d / a), 2.0 * v / a + (d - ramp) / v)
    if yaw_changes is not None:
        dpsi = np.asarray(yaw_changes, dtype=float)
        if dpsi.shape != d.shape or not np.all(np.isfinite(dpsi)):
            raise ValueError(f"yaw_changes must be finite with the shape of distances {d.shape}, got {dpsi.shape}")
        t = np.maximum(t, np.abs(dpsi) / limits.yaw_rate_max)
    return np.maximum(t, checks.non_negative("min_time", min_time, "s"))


class TrajectorySample(NamedTuple):
    """States sampled at ``time``: (T,) times give (T, 3) / (T,) arrays, a scalar time gives (3,) / ()."""

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: np.ndarray  # wrapped into (−π, π]
    yaw_rate: np.ndarray


def _check_settings(coefficients: object, derivative: object) -> tuple[int, int]:
    r = checks.count("derivative", derivative, 1)
    k = checks.count("coefficients", coefficients, 2)
    if k % 2 or k < 2 * r or k > _MAX_COEFFICIENTS:
        raise ValueError(f"coefficients must be even, >= 2*derivative = {2 * r} and <= {_MAX_COEFFICIENTS}, got {k}")
    return k, r


def _check_waypoints(waypoints: object) -> np.ndarray:
    try:
        w = np.array(waypoints, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"waypoints must be a numeric (N, 4) array [x, y, z, yaw], got {waypoints!r}") from None
    if w.ndim != 2 or w.shape[1] != 4 or w.shape[0] < 2:
        raise ValueError(f"waypoints must have shape (N, 4) [x, y, z, yaw] with N >= 2, got shape {w.shape}")
    bad = ~np.isfinite(w).all(axis=1)
    if bad.any():
        raise ValueError(f"waypoints must be finite, got NaN/inf in row(s) {np.flatnonzero(bad).tolist()}")
    return w


class Trajectory:
    """Piecewise-polynomial trajectory of x, y, z and yaw (paper §IV-D.1; Richter et al. 2016).

    Build with :meth:`through`. The constructor takes a solved (or any) set of knot derivatives:
    ``Trajectory(segment_times (S,), knot_derivatives (S+1, m, 4), derivative)`` — used to stretch time and
    by the tests to perturb the free derivatives.

    Attributes: ``waypoints`` (N, 4) as given; ``segment_times`` (S,);
    ``times`` (N,) knot times starting at 0; ``duration``; ``knot_derivatives`` (N, m, 4) — derivatives
    0…m−1 of (x, y, z, unwrapped yaw) at the knots, in SI units; ``coefficients`` (S, k, 4) monomial
    coefficients on the centred segment time u = 2(t − tₛ)/Tₛ − 1 ∈ [−1, 1]; ``derivative`` r, the minimised
    order.
    """

    def __init__(
        self,
        segment_times: np.ndarray,
        knot_derivatives: np.ndarray,
        derivative: int = 4,
        waypoints: np.ndarray | None = None,
    ) -> None:
        seg = np.asarray(segment_times, dtype=float)
        kd = np.asarray(knot_derivatives, dtype=float)
        if seg.ndim != 1 or kd.ndim != 3 or kd.shape[0] != seg.size + 1 or kd.shape[2] != 4:
            raise ValueError(
                f"need segment_times (S,) and knot_derivatives (S+1, m, 4), got {seg.shape} and {kd.shape}"
            )
        if not (np.all(np.isfinite(seg)) and np.all(seg > 0)):
            raise ValueError(f"segment_times must be finite and > 0, got {seg}")
        if not np.all(np.isfinite(kd)):
            raise ValueError("knot_derivatives must be finite")
        k, derivative = _check_settings(2 * kd.shape[1], derivative)
        self.derivative = derivative
        self.segment_times = seg
        self.times = np.concatenate([[0.0], np.cumsum(seg)])
        self.duration = float(self.times[-1])
        self.knot_derivatives = kd
        self.coefficients = segment_coefficients(kd, seg, k)
        if waypoints is None:
            waypoints = kd[:, 0].copy()
            waypoints[:, 3] = wrap_angle(waypoints[:, 3])
        self.waypoints = waypoints
        for arr in (self.segment_times, self.times, self.knot_derivatives, self.coefficients, self.waypoints):
            arr.setflags(write=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def through(
        cls,
        waypoints: np.ndarray,
        limits: Limits | None = None,
        coefficients: int = 12,
        derivative: int = 4,
        rule: str = "authors",
        *,
        min_segment_time: float | None = None,
        enforce_limits: bool = ENFORCE_LIMITS,
        end_constraints: EndConstraints | None = None,
    ) -> Trajectory:
        """The minimum-``derivative`` trajectory through ``waypoints`` (N, 4) [x, y, z, yaw], at rest at
        both ends, with segment times from ``rule`` (see :func:`segment_times`) and the yaw-rate limit
        honoured. ``coefficients`` per segment (k = 12 in the paper); ``derivative`` = 4 (snap, the paper)
        or 2 (acceleration, the authors' code).

        Neither time rule guarantees ‖v‖ ≤ v_max or ‖a‖ ≤ a_max for the polynomial (min-snap profiles peak
        well above the mean speed, and the authors' rule is linear in d for short hops, so accelerations
        grow as 1/d). ``enforce_limits=True`` (the default, :data:`ENFORCE_LIMITS`; not in the paper or the
        authors' code, which ``False`` reproduces) stretches all times by the smallest common factor that
        brings the peaks, found on a grid of 8k points per segment, to the limits to within ~0.2 % (like
        mav_trajectory_generation's ``scaleSegmentTimesToMeetConstraints``).

        ``end_constraints`` (:class:`EndConstraints`, default ours): the end derivatives fixed, the yaw-rate limit
        and the minimum segment time; ``min_segment_time`` (s), when given, overrides the latter.
        """
        ends = EndConstraints() if end_constraints is None else end_constraints
        if min_segment_time is not None:
            ends = EndConstraints(ends.fixed_derivatives, ends.yaw_rate_limit, min_segment_time)
        limits = Limits() if limits is None else limits
        if not isinstance(limits, Limits):
            raise ValueError(f"limits must be a Limits instance, got {limits!r}")
        k, r = _check_settings(coefficients, derivative)
        _check_rule(rule)
        w = _check_waypoints(waypoints)
        values = w.copy()
        dpsi = wrap_angle(np.diff(w[:, 3]))  # shortest angular direction
        values[1:, 3] = w[0, 3] + np.cumsum(dpsi)
        dist = np.sqrt((np.diff(w[:, :3], axis=0) ** 2).sum(axis=1))
        times = segment_times(dist, limits, rule, yaw_changes=dpsi if ends.yaw_rate_limit else None,
                              min_time=ends.min_segment_time)
        free = ends.end_free_from
        kd = solve_knot_derivatives(values, times, k, r, free)
        if ends.yaw_rate_limit and np.any(dpsi != 0):
            # Yaw-rate limit: stretch offending segments once and re-solve, then remove any residual
            # excess with a uniform stretch (exact: the solution for times c·T is p(t/c)).
            ratio = cls._yaw_rate_ratio(kd, times, k, limits)
            if np.any(ratio > 1.0):
                times = times * np.maximum(ratio, 1.0)
                kd = solve_knot_derivatives(values, times, k, r, free)
                ratio = cls._yaw_rate_ratio(kd, times, k, limits)
                c = float(ratio.max())
                if c > 1.0:
                    times = times * c
                    kd = kd / c ** np.arange(k // 2)[None, :, None]
        if enforce_limits:
            c = cls._dynamics_ratio(kd, times, k, limits)
            if c > 1.0:
                times = times * c
                kd = kd / c ** np.arange(k // 2)[None, :, None]
        return cls(times, kd, r, waypoints=w)

    @staticmethod
    def _dynamics_ratio(kd: np.ndarray, times: np.ndarray, k: int, limits: Limits) -> float:
        """max(peak ‖v‖ / v_max, √(peak ‖a‖ / a_max)) on the grid: the uniform stretch that meets both."""
        coef = segment_coefficients(kd[:, :, :3], times, k)  # (S, k, 3)
        _, v1, v2, _ = rate_grid(k)
        scale = 2.0 / times[:, None]
        speed = np.linalg.norm(np.matmul(v1, coef), axis=2) * scale  # (S, G)
        accel = np.linalg.norm(np.matmul(v2, coef), axis=2) * scale**2
        return float(max(speed.max() / limits.v_max, np.sqrt(accel.max() / limits.a_max)))

    @staticmethod
    def _yaw_rate_ratio(kd: np.ndarray, times: np.ndarray, k: int, limits: Limits) -> np.ndarray:
        coef = segment_coefficients(kd[:, :, 3:], times, k)[:, :, 0]
        # dψ/dt = (2/T)·dq/du, so the limit on |dq/du| in segment s is yaw_rate_max·Tₛ/2.
        threshold = 0.5 * times * limits.yaw_rate_max
        return peak_rates(coef, threshold) / threshold

    # ------------------------------------------------------------------ evaluation
    def _locate(self, t: np.ndarray, segment: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        if segment is None:
            t = np.clip(t, 0.0, self.duration)
            segment = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.segment_times) - 1)
        else:
            segment = np.broadcast_to(np.asarray(segment, dtype=np.intp), t.shape)
            if np.any(segment < 0) or np.any(segment >= len(self.segment_times)):
                raise ValueError(f"segment must lie in [0, {len(self.segment_times) - 1}], got {segment}")
        u = 2.0 * (t - self.times[segment]) / self.segment_times[segment] - 1.0
        return segment, u

    def _evaluate(self, segment: np.ndarray, u: np.ndarray, order: int, powers: np.ndarray | None = None) -> np.ndarray:
        basis = derivative_basis(u, self.coefficients.shape[1], order, powers)  # (T, k)
        values = np.matmul(basis[:, None, :], self.coefficients[segment])[:, 0]
        return values * (2.0 / self.segment_times[segment][:, None]) ** order

    def evaluate(self, t: np.ndarray | float, order: int = 0, segment: np.ndarray | int | None = None) -> np.ndarray:
        """The ``order``-th time derivative of (x, y, z, unwrapped yaw) at times ``t`` (T,) → (T, 4).

        ``t`` is clipped to [0, duration] unless ``segment`` (int or (T,)) is given, which evaluates that
        segment's polynomial as is (for left/right limits at a knot).
        """
        order = checks.count("order", order, 0)
        t_arr = np.asarray(t, dtype=float)
        flat = np.atleast_1d(t_arr).ravel()
        if not np.all(np.isfinite(flat)):
            raise ValueError("t must be finite")
        seg, u = self._locate(flat, None if segment is None else np.atleast_1d(segment).ravel())
        out = self._evaluate(seg, u, order)
        return out[0] if t_arr.ndim == 0 else out

    def sample(self, t: np.ndarray | float) -> TrajectorySample:
        """Position, velocity, acceleration (…, 3), yaw in (−π, π] and yaw rate (…) at ``t`` (float or
        (T,)), vectorised; ``t`` clipped to [0, duration]."""
        t_arr = np.asarray(t, dtype=float)
        flat = np.atleast_1d(t_arr).ravel()
        if not np.all(np.isfinite(flat)):
            raise ValueError("t must be finite")
        seg, u = self._locate(flat, None)
        powers = np.vander(u, self.coefficients.shape[1], increasing=True)
        p, v, a = (self._evaluate(seg, u, o, powers) for o in (0, 1, 2))
        out = TrajectorySample(
            np.clip(flat, 0.0, self.duration), p[:, :3], v[:, :3], a[:, :3], wrap_angle(p[:, 3]), v[:, 3]
        )
        if t_arr.ndim == 0:
            return TrajectorySample(*(x[0] for x in out))
        return out

    def measurement_poses(self, frequency: float, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Measurement times (M,) and poses (M, 4) [x, y, z, yaw] every 1/``frequency`` s from ``t0``
        up to and including ``duration`` (paper §IV-D.1: measurements at a constant frequency).

        A mission continues the measurement clock on the next trajectory with
        ``t0 = times[-1] + 1/frequency − duration`` (or ``t0 − duration`` if no pose fell in this one).
        """
        f = checks.positive("frequency", frequency, "Hz")
        t0 = checks.non_negative("t0", t0, "s")
        period = 1.0 / f
        count = int(math.floor((self.duration - t0) / period + 1e-9)) + 1 if t0 <= self.duration + 1e-12 else 0
        times = t0 + period * np.arange(max(count, 0))
        times = np.minimum(times, self.duration)
        if times.size == 0:
            return times, np.empty((0, 4))
        s = self.sample(times)
        return times, np.column_stack([s.position, s.yaw])

    def dense_positions(self, spacing: float | None = None, n: int | None = None) -> np.ndarray:
        """Positions (K, 3) for collision checks: ``n`` samples uniform in time, or (with ``spacing`` in m)
        samples about ``spacing`` apart along the path (arc-length resampling of a 64-per-segment polyline;
        gaps within ~2 % of ``spacing``), both ends included."""
        if (spacing is None) == (n is None):
            raise ValueError("give exactly one of spacing or n")
        if n is not None:
            n = checks.count("n", n, 2)
            return self.sample(np.linspace(0.0, self.duration, n)).position
        spacing = checks.positive("spacing", spacing, "m")
        k = self.coefficients.shape[1]
        u = np.linspace(-1.0, 1.0, 65)
        grid = np.matmul(np.vander(u, k, increasing=True), self.coefficients[:, :, :3])  # (S, 65, 3)
        pos = np.concatenate([grid[:, :-1].reshape(-1, 3), grid[-1:, -1]])
        base = (self.times[:-1, None] + self.segment_times[:, None] * (u[:-1] + 1.0) / 2.0).ravel()
        base = np.append(base, self.duration)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
        count = max(2, int(math.ceil(arc[-1] / spacing - 1e-9)) + 1)
        times = np.interp(np.linspace(0.0, arc[-1], count), arc, base) if arc[-1] > 0 else base[[0, -1]]
        seg, uu = self._locate(times, None)
        return self._evaluate(seg, uu, 0)[:, :3]

    def path_length(self, samples: int = 1024) -> float:
        """Arc length in m of the position path, as a polyline through ``samples`` time-uniform samples."""
        samples = checks.count("samples", samples, 2)
        pos = self.sample(np.linspace(0.0, self.duration, samples)).position
        return float(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum())

    def cost(self) -> np.ndarray:
        """The QP objective Σ_s ∫ (d^r q/dt^r)² dt per dimension (4,) [x, y, z, yaw], from H."""
        k = self.coefficients.shape[1]
        h = cost_matrix(k, self.derivative)
        lay = layout(k, self.derivative, len(self.segment_times))
        blocks = h * self.segment_times[:, None, None] ** lay.exponent
        ends = np.concatenate([self.knot_derivatives[:-1], self.knot_derivatives[1:]], axis=1)  # (S, 2m, 4)
        return np.einsum("sid,sij,sjd->d", ends, blocks, ends)

    def __repr__(self) -> str:
        return (
            f"Trajectory(waypoints={len(self.times)}, duration={self.duration:.3f} s, "
            f"coefficients={self.coefficients.shape[1]}, derivative={self.derivative})"
        )
