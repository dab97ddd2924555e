"""Tests for ipp.trajectory (paper §IV-D.1; Richter, Bry & Roy 2016).

Oracles kept here on purpose: a naive equality-constrained QP (KKT system on raw monomial coefficients,
floating-point cost matrices) for the solution, and Gauss–Legendre quadrature of the sampled r-th
derivative for the cost.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipp.trajectory import Limits, Trajectory, segment_times, wrap_angle

LIMITS = Limits()
SETTINGS = [(12, 4), (12, 2), (8, 4), (10, 3), (16, 4), (4, 2)]  # (coefficients, derivative)


def random_waypoints(rng: np.random.Generator, n: int = 4, scale: float = 1.0) -> np.ndarray:
    """Waypoints (n, 4) in the cylinder scene's flight box (x, y ∈ [−14, 14], z ∈ [2, 30]), random yaw."""
    xyz = np.column_stack([rng.uniform(-14, 14, (n, 2)), rng.uniform(2, 30, n)]) * scale
    return np.column_stack([xyz, rng.uniform(-np.pi, np.pi, n)])


def unwrapped_values(w: np.ndarray) -> np.ndarray:
    out = w.copy()
    out[1:, 3] = w[0, 3] + np.cumsum(wrap_angle(np.diff(w[:, 3])))
    return out


# ------------------------------------------------------------------------------------- naive oracles
def naive_qp(values: np.ndarray, times: np.ndarray, k: int, r: int) -> np.ndarray:
    """Coefficients (S, k, D) on τ ∈ [0, 1] of the min-∫(q⁽ʳ⁾)² spline, from the full KKT system."""
    n_seg, m = len(times), k // 2

    def f(i: int, j: int) -> int:
        return math.perm(i, j) if j <= i else 0

    def row(s: int, tau: float, j: int) -> np.ndarray:
        a = np.zeros(n_seg * k)
        a[s * k : (s + 1) * k] = [f(i, j) * tau ** (i - j) if i >= j else 0.0 for i in range(k)]
        return a / times[s] ** j

    zero = np.zeros(values.shape[1])
    rows, rhs = [], []
    for j in range(m):  # at rest at both ends
        rows += [row(0, 0.0, j), row(n_seg - 1, 1.0, j)]
        rhs += [values[0] if j == 0 else zero, values[-1] if j == 0 else zero]
    for n in range(1, n_seg):  # interior: position on both sides, derivatives 1..m-1 continuous
        rows += [row(n - 1, 1.0, 0), row(n, 0.0, 0)]
        rhs += [values[n], values[n]]
        for j in range(1, m):
            rows.append(row(n - 1, 1.0, j) - row(n, 0.0, j))
            rhs.append(zero)
    a, b = np.array(rows), np.array(rhs)
    q = np.zeros((n_seg * k, n_seg * k))
    qs = np.array(
        [[f(i, r) * f(j, r) / (i + j - 2 * r + 1) if min(i, j) >= r else 0.0 for j in range(k)] for i in range(k)]
    )
    for s in range(n_seg):
        q[s * k : (s + 1) * k, s * k : (s + 1) * k] = qs * times[s] ** (1 - 2 * r)
    kkt = np.block([[2 * q, a.T], [a, np.zeros((len(a), len(a)))]])
    sol = np.linalg.solve(kkt, np.concatenate([np.zeros((n_seg * k, values.shape[1])), b]))
    return sol[: n_seg * k].reshape(n_seg, k, -1)


def quadrature_cost(tr: Trajectory, order: int) -> np.ndarray:
    """Σ_s ∫ (d^order q/dt^order)² dt per dimension (4,), by Gauss–Legendre on the sampled derivative."""
    nodes, weights = np.polynomial.legendre.leggauss(24)  # exact to degree 47
    total = np.zeros(4)
    for s, (t0, dt) in enumerate(zip(tr.times[:-1], tr.segment_times, strict=True)):
        t = t0 + 0.5 * dt * (nodes + 1.0)
        values = tr.evaluate(t, order, segment=s)
        total += 0.5 * dt * (weights[:, None] * values**2).sum(axis=0)
    return total


# ------------------------------------------------------------------------------------- time allocation
def test_authors_rule_matches_the_formula_and_the_4_19_s_case():
    assert segment_times(np.array([2.0]), LIMITS, "authors")[0] == pytest.approx(4.188, abs=5e-4)
    d = np.array([0.0, 0.3, 2.0, 7.5, 25.0])
    v, a = 4.0, 3.0
    expected = 2 * d / v * (1 + 6.5 * (v / a) * np.exp(-2 * d / v))
    np.testing.assert_allclose(segment_times(d, LIMITS), expected, rtol=1e-14)  # "authors" is the default


def test_ramp_rule_both_branches():
    v, a = 4.0, 3.0  # ramp distance v²/a = 5.333 m
    d = np.array([2.0, 5.0, 10.0, 30.0])
    t = segment_times(d, LIMITS, "ramp")
    assert t[0] == pytest.approx(2 * math.sqrt(2.0 / a))  # accelerate-brake: 1.633 s
    assert t[1] == pytest.approx(2 * math.sqrt(5.0 / a))
    assert t[2] == pytest.approx(2 * v / a + (10.0 - v * v / a) / v)  # cruise: 3.833 s
    assert t[3] == pytest.approx(2 * v / a + (30.0 - v * v / a) / v)
    edge = v * v / a  # the branches meet continuously at d = v²/a (t = 2v/a)
    below, above = segment_times(np.array([edge * (1 - 1e-12), edge]), LIMITS, "ramp")
    assert below == pytest.approx(2 * v / a) and above == pytest.approx(2 * v / a)


def test_yaw_and_minimum_time_floors():
    t = segment_times(np.zeros(3), LIMITS, yaw_changes=np.array([0.0, np.pi / 2, -np.pi]), min_time=0.25)
    np.testing.assert_allclose(t, [0.25, 1.0, 2.0])
    tr = Trajectory.through([[1, 2, 3, 0.0], [1, 2, 3, 0.0]], min_segment_time=0.4)  # nothing moves
    assert tr.duration == pytest.approx(0.4)


# ------------------------------------------------------------------------------------- the QP solution
@pytest.mark.parametrize(("k", "r"), SETTINGS)
def test_passes_through_every_waypoint(k, r):
    rng = np.random.default_rng(1)
    for _ in range(20):
        w = random_waypoints(rng, n=int(rng.integers(2, 7)))
        tr = Trajectory.through(w, coefficients=k, derivative=r)
        at_knots = tr.evaluate(tr.times)
        np.testing.assert_allclose(at_knots, unwrapped_values(w), rtol=0, atol=1e-9)
        s = tr.sample(tr.times)
        np.testing.assert_allclose(s.position, w[:, :3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.cos(s.yaw - w[:, 3]), 1.0, atol=1e-12)


@pytest.mark.parametrize(("k", "r"), SETTINGS)
def test_derivatives_continuous_at_interior_knots(k, r):
    """Left and right limits at the knots agree for orders 0..k/2−1 (relative 1e-8, i.e. |Δ| ≤ 1e-8·max(1, |q|))."""
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(20):
        tr = Trajectory.through(random_waypoints(rng, n=5), coefficients=k, derivative=r)
        knots = tr.times[1:-1]
        left_seg, right_seg = np.arange(len(knots)), np.arange(1, len(knots) + 1)
        for order in range(k // 2):
            left = tr.evaluate(knots, order, segment=left_seg)
            right = tr.evaluate(knots, order, segment=right_seg)
            worst = max(worst, float((np.abs(left - right) / np.maximum(1.0, np.abs(left))).max()))
    print(f"k={k} r={r}: worst relative jump of derivatives 0..{k // 2 - 1} at knots {worst:.1e}")
    assert worst < 1e-8


@pytest.mark.parametrize(("k", "r"), SETTINGS)
def test_starts_and_ends_at_rest(k, r):
    rng = np.random.default_rng(3)
    tr = Trajectory.through(random_waypoints(rng), coefficients=k, derivative=r)
    for order in range(1, k // 2):
        ends = tr.evaluate(np.array([0.0, tr.duration]), order)
        np.testing.assert_allclose(ends, 0.0, atol=1e-9)


@pytest.mark.parametrize(("k", "r"), [s for s in SETTINGS if s[0] <= 12])  # float KKT breaks down beyond
def test_matches_naive_kkt_solution(k, r):
    rng = np.random.default_rng(4)
    for _ in range(5):
        w = random_waypoints(rng, n=5)
        tr = Trajectory.through(w, coefficients=k, derivative=r)
        coef = naive_qp(unwrapped_values(w), tr.segment_times, k, r)
        t = np.linspace(0.0, tr.duration, 777)
        seg = np.clip(np.searchsorted(tr.times, t, side="right") - 1, 0, len(tr.segment_times) - 1)
        tau = (t - tr.times[seg]) / tr.segment_times[seg]
        naive = np.einsum("tk,tkd->td", tau[:, None] ** np.arange(k), coef[seg])
        # the naive float KKT is the imprecise side (≈1e-7 m for k = 12, r = 2)
        np.testing.assert_allclose(tr.evaluate(t), naive, rtol=0, atol=1e-5)


@pytest.mark.parametrize(("k", "r"), [(12, 4), (12, 2), (8, 4), (10, 3)])
def test_optimal_against_perturbed_free_derivatives(k, r):
    """The cost (by quadrature) equals Trajectory.cost(), and any perturbation of the free knot derivatives
    raises it, with no first-order term (J(+ε) − J(−ε) ≈ 0)."""
    rng = np.random.default_rng(5)
    tr = Trajectory.through(random_waypoints(rng, n=5), coefficients=k, derivative=r)
    best = quadrature_cost(tr, r)
    np.testing.assert_allclose(best, tr.cost(), rtol=1e-8)
    kd = tr.knot_derivatives
    typical = np.sqrt((kd[1:-1, 1:] ** 2).mean(axis=0, keepdims=True)) + 1e-3  # per order and dimension
    for eps in (1e-3, 1e-1, 1.0):
        for _ in range(10):
            delta = np.zeros_like(kd)
            delta[1:-1, 1:] = rng.standard_normal(kd[1:-1, 1:].shape) * typical * eps
            plus = quadrature_cost(Trajectory(tr.segment_times, kd + delta, r), r)
            minus = quadrature_cost(Trajectory(tr.segment_times, kd - delta, r), r)
            assert np.all(plus >= best * (1 - 1e-12)) and np.all(minus >= best * (1 - 1e-12))
            curvature = plus + minus - 2 * best  # = 2 δᵀRδ > 0
            assert np.all(curvature > 0)
            assert np.all(np.abs(plus - minus) <= 1e-5 * curvature + 1e-9 * best)


def test_uniform_time_scaling_is_the_time_scaled_solution():
    """The solution for times c·T is p(t/c): the fact the yaw-rate stretch relies on."""
    rng = np.random.default_rng(6)
    w = random_waypoints(rng, n=5)
    tr = Trajectory.through(w)
    kd = tr.knot_derivatives
    c = 1.7
    scaled = naive_qp(unwrapped_values(w), c * tr.segment_times, 12, 4)
    t = np.linspace(0, tr.duration, 101)
    seg = np.clip(np.searchsorted(tr.times, t, side="right") - 1, 0, len(tr.segment_times) - 1)
    tau = (t - tr.times[seg]) / tr.segment_times[seg]
    np.testing.assert_allclose(
        np.einsum("tk,tkd->td", tau[:, None] ** np.arange(12), scaled[seg]), tr.evaluate(t), atol=1e-5
    )
    stretched = Trajectory(c * tr.segment_times, kd / c ** np.arange(6)[None, :, None], 4)
    np.testing.assert_allclose(stretched.evaluate(c * t), tr.evaluate(t), atol=1e-9)


def test_zero_length_segment():
    w = np.array([[0, 0, 5, 0.0], [4, 0, 5, 0.0], [4, 0, 5, 0.0], [4, 6, 7, 0.0]])
    tr = Trajectory.through(w)
    assert tr.segment_times[1] == pytest.approx(0.1)
    np.testing.assert_allclose(tr.sample(tr.times).position, w[:, :3], atol=1e-9)
    s = tr.sample(np.linspace(0, tr.duration, 5001))
    assert np.all(np.isfinite(s.position)) and np.abs(s.position - w[1, :3]).max() < 20


# ------------------------------------------------------------------------------------- dynamic limits
def _peaks(tr: Trajectory, samples: int = 4001) -> tuple[float, float, float]:
    s = tr.sample(np.linspace(0.0, tr.duration, samples))
    return (
        float(np.linalg.norm(s.velocity, axis=1).max() / LIMITS.v_max),
        float(np.linalg.norm(s.acceleration, axis=1).max() / LIMITS.a_max),
        float(np.abs(s.yaw_rate).max() / LIMITS.yaw_rate_max),
    )


# Worst sampled (speed / v_max, |acc| / a_max) over 200 random N = 4 sets in the flight box (zero yaw,
# seed 8) were authors/snap (1.77, 0.89), ramp/snap (2.56, 1.88), authors/acc (0.96, 0.85), ramp/acc
# (1.57, 1.68): the time rules are estimates, not guarantees — a min-snap profile peaks well above d/T.
# The bounds below record that finding with a small margin.
OBSERVED_BOUND = {
    ("authors", 4): (1.9, 1.0),
    ("ramp", 4): (2.7, 2.0),
    ("authors", 2): (1.0, 1.0),
    ("ramp", 2): (1.7, 1.8),
}


@pytest.mark.parametrize("rule", ["authors", "ramp"])
@pytest.mark.parametrize("r", [4, 2])
def test_speed_and_acceleration_against_limits(rule, r):
    rng = np.random.default_rng(8)
    worst_v = worst_a = 0.0
    for _ in range(200):
        w = random_waypoints(rng)
        w[:, 3] = 0.0
        v, a, _ = _peaks(Trajectory.through(w, rule=rule, derivative=r, enforce_limits=False), 2001)
        worst_v, worst_a = max(worst_v, v), max(worst_a, a)
    print(f"rule={rule} derivative={r}: worst speed/v_max {worst_v:.3f}, worst |acc|/a_max {worst_a:.3f}")
    bound_v, bound_a = OBSERVED_BOUND[(rule, r)]
    assert worst_v < bound_v and worst_a < bound_a


def test_authors_rule_gives_unbounded_acceleration_on_short_hops():
    """Honest finding: t ≈ 4.8·d s for small d (linear in d), so the acceleration grows like 1/d."""
    peaks = []
    for d in (2.0, 0.5, 0.1):
        tr = Trajectory.through([[0, 0, 5, 0.0], [d, 0, 5, 0.0]], derivative=2, enforce_limits=False)
        peaks.append(_peaks(tr)[1])
    print("authors' rule, single hop of 2 / 0.5 / 0.1 m: |acc|/a_max =", np.round(peaks, 3))
    t = segment_times(np.array([2.0, 0.1]), LIMITS)  # rest-to-rest: q = d·h(t/T), so a_peak ∝ d / T²
    assert peaks[0] < 1.0 < peaks[2]
    assert peaks[2] / peaks[0] == pytest.approx((0.1 / t[1] ** 2) / (2.0 / t[0] ** 2), rel=1e-3)


@pytest.mark.parametrize("rule", ["authors", "ramp"])
@pytest.mark.parametrize("r", [4, 2])
def test_enforce_limits_meets_speed_and_acceleration(rule, r):
    rng = np.random.default_rng(9)
    worst = 0.0
    for i in range(40):
        w = random_waypoints(rng, scale=1.0 if i % 2 else rng.uniform(0.01, 0.3))
        plain = Trajectory.through(w, rule=rule, derivative=r, enforce_limits=False)
        tr = Trajectory.through(w, rule=rule, derivative=r, enforce_limits=True)
        v, a, y = _peaks(tr, 8001)
        worst = max(worst, v, a)
        assert v <= 1.003 and a <= 1.003 and y <= 1 + 1e-6
        assert tr.duration >= plain.duration * (1 - 1e-12)
    print(f"enforce_limits rule={rule} derivative={r}: worst ratio {worst:.5f}")


def test_yaw_rate_limit_holds():
    rng = np.random.default_rng(10)
    worst = 0.0
    for i in range(100):
        w = random_waypoints(rng, n=int(rng.integers(2, 6)), scale=1.0 if i % 3 else 0.05)
        for k, r in ((12, 4), (12, 2), (8, 4)):
            tr = Trajectory.through(w, coefficients=k, derivative=r)
            _, _, y = _peaks(tr, 8001)
            worst = max(worst, y)
            assert y <= 1 + 1e-6
            dpsi = np.abs(wrap_angle(np.diff(w[:, 3])))
            assert np.all(tr.segment_times >= dpsi / LIMITS.yaw_rate_max)
    print(f"worst sampled |yaw rate| / limit: {worst:.9f}")
    # rotating in place: the yaw rule alone decides the time
    tr = Trajectory.through([[0, 0, 5, 0.0], [0, 0, 5, np.pi / 2]])
    assert _peaks(tr, 20001)[2] == pytest.approx(1.0, abs=1e-6)
    assert tr.duration > 1.0  # |Δψ| / ω = 1 s is only the floor: the smooth profile peaks above its mean


def test_yaw_takes_the_short_way_round():
    tr = Trajectory.through([[0, 0, 5, np.radians(170)], [3, 0, 5, np.radians(-170)]])
    t = np.linspace(0, tr.duration, 2001)
    s = tr.sample(t)
    assert np.all(s.yaw > -np.pi) and np.all(s.yaw <= np.pi)
    through = np.degrees(np.unwrap(s.yaw))
    assert through[0] == pytest.approx(170) and through[-1] == pytest.approx(190)
    assert np.all(np.diff(through) >= -1e-9) and through.max() <= 190 + 1e-6  # a 20° turn through 180°
    assert np.all(s.yaw_rate >= -1e-9)
    np.testing.assert_allclose(wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi, 0.0])), [np.pi, np.pi, np.pi, 0.0])


# ------------------------------------------------------------------------------------- sampling helpers
def test_sample_shapes_and_clipping():
    tr = Trajectory.through(random_waypoints(np.random.default_rng(11)))
    one = tr.sample(1.0)
    assert one.position.shape == (3,) and one.yaw.shape == () and one.velocity.shape == (3,)
    many = tr.sample(np.array([-1.0, 0.0, 1.0, tr.duration, tr.duration + 5]))
    assert many.position.shape == (5, 3) and many.yaw.shape == (5,) and many.acceleration.shape == (5, 3)
    np.testing.assert_allclose(many.position[0], many.position[1])
    np.testing.assert_allclose(many.position[-1], many.position[-2])
    np.testing.assert_allclose(many.position[2], one.position)
    np.testing.assert_allclose(many.time, [0.0, 0.0, 1.0, tr.duration, tr.duration])
    # derivatives are those of the position (central differences)
    t, h = np.linspace(0.5, tr.duration - 0.5, 9), 1e-4
    fd = (tr.sample(t + h).position - tr.sample(t - h).position) / (2 * h)
    np.testing.assert_allclose(tr.sample(t).velocity, fd, atol=1e-6)


def test_measurement_poses_spacing_and_clock_continuation():
    rng = np.random.default_rng(12)
    f = 0.2
    first, second = (Trajectory.through(random_waypoints(rng)) for _ in range(2))
    times, poses = first.measurement_poses(f)
    assert times[0] == 0.0 and np.allclose(np.diff(times), 1 / f) and times[-1] <= first.duration
    assert first.duration - times[-1] < 1 / f
    s = first.sample(times)
    np.testing.assert_allclose(poses, np.column_stack([s.position, s.yaw]))
    t0 = times[-1] + 1 / f - first.duration
    times2, _ = second.measurement_poses(f, t0=t0)
    mission = np.concatenate([times, first.duration + times2])
    np.testing.assert_allclose(np.diff(mission), 1 / f, atol=1e-9)  # one clock across both trajectories
    # up to and including the duration
    tr = Trajectory(np.array([2.0, 3.0]), np.zeros((3, 6, 4)))
    t_inc, p_inc = tr.measurement_poses(1.0, t0=0.0)
    np.testing.assert_allclose(t_inc, [0, 1, 2, 3, 4, 5])
    assert p_inc.shape == (6, 4)
    t_late, p_late = tr.measurement_poses(1.0, t0=7.0)
    assert t_late.shape == (0,) and p_late.shape == (0, 4)


def test_path_length_and_dense_positions():
    tr = Trajectory.through([[0, 0, 5, 0.0], [6, 8, 5, 1.0]])  # rest-to-rest on a line: 10 m
    assert tr.path_length() == pytest.approx(10.0, rel=1e-6)
    pts = tr.dense_positions(spacing=0.5)
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert gaps.max() <= 0.5 * 1.02 and len(pts) == 21
    np.testing.assert_allclose(pts[[0, -1]], [[0, 0, 5], [6, 8, 5]], atol=1e-9)
    curvy = Trajectory.through(random_waypoints(np.random.default_rng(13)))
    pts = curvy.dense_positions(spacing=0.5)
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert gaps.max() <= 0.5 * 1.02 and pts.shape[1] == 3
    assert curvy.dense_positions(n=17).shape == (17, 3)


# ------------------------------------------------------------------------------------- bad input
GOOD = np.array([[0, 0, 5, 0.0], [3, 0, 5, 1.0]])


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Limits(v_max=0), r"Limits\.v_max=0, expected a positive finite number in m/s"),
        (lambda: Limits(a_max=-3.0), r"Limits\.a_max=-3\.0, expected a positive finite number in m/s²"),
        (lambda: Limits(yaw_rate_max=float("nan")),
         r"Limits\.yaw_rate_max=nan, expected a positive finite number in rad/s"),
        (lambda: Limits(v_max="fast"), r"Limits\.v_max='fast', expected a positive finite number"),
        (lambda: Trajectory.through(GOOD[:1]), r"waypoints must have shape \(N, 4\).*N >= 2, got shape \(1, 4\)"),
        (lambda: Trajectory.through(np.zeros((3, 3))), r"waypoints must have shape \(N, 4\).*got shape \(3, 3\)"),
        (lambda: Trajectory.through(np.zeros(4)), r"got shape \(4,\)"),
        (lambda: Trajectory.through([[0, 0, 0, 0], [1, np.nan, 0, 0]]), r"waypoints must be finite.*row\(s\) \[1\]"),
        (lambda: Trajectory.through([["a", 0, 0, 0], [1, 0, 0, 0]]), r"waypoints must be a numeric \(N, 4\)"),
        (lambda: Trajectory.through(GOOD, coefficients=11), r"coefficients must be even.*got 11"),
        (lambda: Trajectory.through(GOOD, coefficients=6, derivative=4), r">= 2\*derivative = 8.*got 6"),
        (lambda: Trajectory.through(GOOD, coefficients=40), r"<= 20, got 40"),
        (lambda: Trajectory.through(GOOD, coefficients=12.0), r"coefficients=12\.0, expected an integer >= 2"),
        (lambda: Trajectory.through(GOOD, derivative=0), r"derivative=0, expected a positive integer"),
        (lambda: Trajectory.through(GOOD, rule="fastest"), r"rule must be one of \('authors', 'ramp'\), got 'fastest'"),
        (lambda: Trajectory.through(GOOD, limits=(4, 3)), r"limits must be a Limits instance"),
        (lambda: Trajectory.through(GOOD).measurement_poses(-0.2),
         r"frequency=-0\.2, expected a positive finite number in Hz"),
        (lambda: Trajectory.through(GOOD).measurement_poses(0),
         r"frequency=0, expected a positive finite number in Hz"),
        (lambda: Trajectory.through(GOOD).measurement_poses(0.2, t0=-1),
         r"t0=-1, expected a non-negative finite number in s"),
        (lambda: Trajectory.through(GOOD).dense_positions(), r"exactly one of spacing or n"),
        (lambda: Trajectory.through(GOOD).dense_positions(spacing=-1),
         r"spacing=-1, expected a positive finite number in m"),
        (lambda: Trajectory.through(GOOD).sample(np.nan), r"t must be finite"),
        (lambda: segment_times(np.array([1.0, -2.0])), r"distances must be finite and >= 0"),
        (lambda: segment_times(np.ones((2, 2))), r"distances must have shape \(S,\), got shape \(2, 2\)"),
        (lambda: segment_times(np.ones(2), rule="nfabian"), r"rule must be one of"),
        (lambda: segment_times(np.ones(2), yaw_changes=np.ones(3)), r"yaw_changes must be finite"),
        (lambda: Trajectory(np.array([1.0, 0.0]), np.zeros((3, 6, 4))), r"segment_times must be finite and > 0"),
        (lambda: Trajectory(np.ones(2), np.zeros((2, 6, 4))), r"knot_derivatives \(S\+1, m, 4\)"),
        (lambda: Trajectory(np.ones(1), np.zeros((2, 2, 4)), derivative=4), r">= 2\*derivative = 8 .*got 4"),
    ],
)
def test_bad_input_raises_value_error(make, match):
    with pytest.raises(ValueError, match=match):
        make()
