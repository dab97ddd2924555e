"""A fleet sharing one map, and the mission loop with in-flight learning (issue 16).

:func:`run_fleet` generalises :func:`ipp.mission.run_mission` to N UAVs (``fleet.size``) and to hyperparameters
learned in flight (``prior.learn``, :mod:`ipp.learn`); with one UAV and no learning it gives exactly
``run_mission``'s records (tests/test_fleet.py), and the sweep then calls ``run_mission`` itself.

- **Starts** (``fleet.start``): UAV 0 takes off where a single UAV would (:func:`ipp.mission.default_start`, or
  ``fleet.starts``); ``nearest``: each next UAV at the library pose nearest UAV 0's start that is at least
  ``fleet.spacing`` m from every start so far (take-off side by side); ``spread``: the library pose farthest from
  every start so far (farthest-point sampling). ``fleet.starts=[[x, y, z, yaw], ...]`` overrides the rule.
- **Clock and budget**: every UAV flies in the same window [0, B] (each has the flight-time budget B), images on
  the mission's clock (``mission.clock``) and has its images fused into the one shared map in time order (ties:
  lower UAV index first), as they are taken.
- **Sequential allocation**: a UAV replans when its trajectory ends (ties: lower index first), on the shared map
  with every image taken so far fused, plus the others' committed, not yet flown images fused as covariance-only
  updates (Eq. 4 needs no values): its candidates are scored by their information gain given what the others
  will image. So the first UAV to replan at t = 0 plans alone and each next one around the plans before it.
- **Separation** (``fleet.separation`` d): before a plan is flown, the distance to every other UAV is checked at
  every :data:`SEPARATION_STEP` s from now until the last commitment ends; a UAV whose trajectory has ended is
  where it ended (it replans there at once, or has finished). The check asks for d plus the distance the two can
  close between samples, (v_a + v_b)·Δt/2 with their sampled peak speeds, so the separation holds between
  samples too. A plan that fails is replanned (``fleet.retries`` times, the planner's next random draw); a replan
  that repeats a rejected plan exactly (coverage: its plan is a function of the pose) is no alternative and ends
  the retries. Then the UAV **waits only as long as the conflict lasts**: it hovers where it is for the shortest wait
  (a multiple of :data:`WAIT_STEP` s) after which one of its rejected plans keeps the separation, and flies that plan
  (one commitment: hover, then the plan, checked as a whole). A planner without an alternative (a retry repeated a
  plan) waits as long as it must (up to the last other commitment's end: beyond it the others stand still and waiting
  changes nothing); one with random draws waits at most one camera period, beyond which hovering that period and
  drawing afresh is the better bet. If no wait helps it hovers until another UAV replans next (at least
  :data:`WAIT_STEP`, at most one camera period, and one camera period if it hovered at its last replan too: two UAVs
  each standing in the other's way take turns in periods, not in WAIT_STEPs; safe by construction: every other plan
  was checked against this UAV waiting there) and replans; a hover that fails raises :class:`SeparationError`
  rather than fly it. ``min_separation`` (trial metadata) is the closest approach over the mission, resampled
  independently of the check every :data:`AUDIT_STEP` s.
- **Fallbacks, counted where they happen**: ``planner_notes`` (the trial's ``fallbacks``) holds the notes of the
  plans flown only (the planner's, the collision repair's) plus one ``fleet:`` line per replan that did not fly its
  first plan at once (flew a retry, waited, or hovered). A plan the separation check rejected and that is never
  flown is counted apart: one line each in ``rejected_plan_notes`` (with the notes it carried) and their number in
  ``rejected_plans`` (trial metadata, :attr:`FleetResult.meta`). A UAV whose planner returns a plan of at most
  :data:`ipp.mission.MIN_PROGRESS` s ends its flight early with budget left: a counted note
  (:func:`ipp.mission.early_end`), as the single UAV's mission.
- **Coverage** splits its viewpoint set (⌊N·B·f⌋ for ``budgeted``: the fleet's images) by a balanced partition of
  the tour: the tour from UAV 0's start cut into N consecutive pieces, each assigned to a UAV, minimising the
  longest (approach from that UAV's start to the nearer end of its piece + the piece's length); each UAV then
  tours its own piece as coverage does. **Random** and **ipp** fly one planner copy per UAV.
- **Learning**: before every replan the learner may re-estimate σ_f² and l (its schedule) from every reading
  fused so far; the map is then rebuilt from the new prior with every reading re-fused (:func:`ipp.learn.refit_map`).

Records: :func:`ipp.mission.run_mission`'s, plus ``uav`` (which UAV took the image), ``variance_hat`` and
``lengthscale_hat`` (the hyperparameters of the map the image was fused into; NaN without learning) and ``learn_s``
(wall time of the re-estimate and re-fusion before the replan that planned this trajectory; NaN without
learning). ``replan`` counts each UAV's own replans; ``plan_s`` excludes the learning.
"""

from __future__ import annotations

import copy
import functools
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ipp.frames import Frames
from ipp.map import from_prior
from ipp.mission import MIN_PROGRESS, PATH_STEP, TRACES, MissionResult, _arc_lengths, default_start, early_end
from ipp.planners.base import Planner, World
from ipp.planners.coverage import CoveragePlanner, sight_graph, spiral_order, tour_order
from ipp.trajectory import Trajectory

START_RULES = ("nearest", "spread")
SEPARATION_STEP = 0.05  # s between the separation check's samples
AUDIT_STEP = 0.01  # s between the samples of the recorded closest approach (independent of the check)
WAIT_STEP = 0.25  # s: waits for a conflict to pass are multiples of this (1/20 of the paper's camera period)


class SeparationError(RuntimeError):
    """No plan keeps the separation, not even hovering: the mission stops rather than fly it."""


@dataclass(frozen=True)
class FleetSettings:
    """The ``fleet`` config node: ``size`` N UAVs, ``separation`` d (m), the ``start`` rule
    (:data:`START_RULES`), ``spacing`` (m between starts for ``nearest``), explicit ``starts`` (N × 4 or None)
    and ``retries`` (replans of a plan that breaks the separation before hovering)."""

    size: int = 1
    separation: float = 2.0
    start: str = "nearest"
    spacing: float = 4.0
    starts: tuple | None = None
    retries: int = 2

    def __post_init__(self):
        if isinstance(self.size, bool) or not isinstance(self.size, int | np.integer) or self.size < 1:
            raise ValueError(f"fleet.size={self.size!r}, expected a positive integer (UAVs)")
        for label in ("separation", "spacing"):
            value = getattr(self, label)
            if isinstance(value, bool) or not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"fleet.{label}={value!r}, expected a positive distance in m")
        if self.start not in START_RULES:
            raise ValueError(f"fleet.start={self.start!r}, expected one of {', '.join(START_RULES)}")
        if isinstance(self.retries, bool) or not isinstance(self.retries, int | np.integer) or self.retries < 0:
            raise ValueError(f"fleet.retries={self.retries!r}, expected an integer >= 0")
        if self.starts is not None:
            try:
                starts = np.asarray(self.starts, dtype=float)
            except (TypeError, ValueError):  # a string, ragged lists: not poses
                starts = np.empty(0)
            if starts.shape != (self.size, 4) or not np.isfinite(starts).all():
                raise ValueError(f"fleet.starts={self.starts!r}, expected {self.size} poses [x, y, z, yaw] "
                                 "(fleet.size)")


def start_poses(world: World, settings: FleetSettings, first: np.ndarray | None = None) -> np.ndarray:
    """(N, 4) start poses by ``settings``' rule (module docstring); UAV 0 at ``first`` (default: the single
    UAV's start). Every start is checked against the separation."""
    if settings.starts is not None:
        starts = np.asarray(settings.starts, dtype=float)
    else:
        starts = [default_start(world) if first is None else np.asarray(first, dtype=float)]
        positions = world.library.positions
        for _ in range(1, settings.size):
            gaps = np.min([np.linalg.norm(positions - s[:3], axis=1) for s in starts], axis=0)
            if settings.start == "spread":
                pick = int(np.argmax(gaps))
            else:
                allowed = np.flatnonzero(gaps >= settings.spacing)
                if len(allowed) == 0:
                    raise ValueError(f"fleet.spacing={settings.spacing!r}: no library pose that far from the other "
                                     f"{len(starts)} starts, expected a smaller spacing or fleet.start=spread")
                pick = int(allowed[np.argmin(np.linalg.norm(positions[allowed] - starts[0][:3], axis=1))])
            starts.append(world.library.poses[pick].copy())
        starts = np.array(starts)
    gaps = [np.linalg.norm(a[:3] - b[:3]) for a, b in itertools.combinations(starts, 2)]
    if gaps and min(gaps) < settings.separation:
        raise ValueError(f"fleet: two start poses are {min(gaps):.2f} m apart, expected at least fleet.separation="
                         f"{settings.separation!r} m")
    return starts


@dataclass
class CoverageShare(CoveragePlanner):
    """One UAV's coverage: its ``share`` (K, 4) of the fleet's viewpoints, toured as :class:`CoveragePlanner`
    tours its whole set (the spiral about ``centre`` for a ring, else a tour)."""

    share: np.ndarray | None = None
    centre: np.ndarray | None = None

    def choose(self, world: World, budget: float) -> tuple[np.ndarray, np.ndarray]:
        return self.share, self.centre


def balanced_partition(legs: np.ndarray, approach: np.ndarray) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Cut a tour of K viewpoints into N = ``len(approach)`` consecutive non-empty pieces and assign them to UAVs,
    minimising the longest ``approach[u][piece] + length(piece)``, by exhaustive search (K ≤ a few hundred, N ≤ 3
    in practice: C(K−1, N−1)·N! candidates).

    ``legs`` (K−1,) lengths between consecutive viewpoints; ``approach`` (N, K) the path length from each UAV's
    start to each viewpoint (a piece is entered at its nearer end). Returns (cut indices, UAV of each piece)."""
    n, k = approach.shape
    if k < n:
        raise ValueError(f"coverage fleet: {k} viewpoints for {n} UAVs, expected at least one each")
    cumulative = np.concatenate([[0.0], np.cumsum(legs)])
    best, answer = math.inf, ((), tuple(range(n)))
    for cuts in itertools.combinations(range(1, k), n - 1):
        bounds = (0, *cuts, k)
        pieces = [(bounds[i], bounds[i + 1]) for i in range(n)]
        for owners in itertools.permutations(range(n)):
            cost = max(min(approach[u, a], approach[u, b - 1]) + cumulative[b - 1] - cumulative[a]
                       for (a, b), u in zip(pieces, owners, strict=True))
            if cost < best - 1e-12:
                best, answer = cost, (cuts, owners)
    return answer


def coverage_shares(world: World, planner: CoveragePlanner, starts: np.ndarray, budget: float) -> list[CoverageShare]:
    """One :class:`CoverageShare` per start: ``planner``'s viewpoint set for the fleet (its choice for a budget of
    N·B, so ``budgeted`` takes ⌊N·B·f⌋ viewpoints), ordered as ``planner`` orders it from UAV 0's start, split by
    :func:`balanced_partition` on collision-free path lengths."""
    n = len(starts)
    candidates, centre = planner.choose(world, budget * n)
    unobservable = planner.unobservable
    nodes = np.vstack([starts, candidates, world.library.poses])  # detours through the library
    lengths, _ = sight_graph(world, nodes)
    views = np.arange(n, n + len(candidates))
    order = ("spiral" if planner.viewpoints == "ring" else "tour") if planner.order == "auto" else planner.order
    if order == "spiral":
        sequence = views[spiral_order(candidates[:, :3], centre, starts[0], planner.band)]
    else:
        local = np.concatenate([[0], views])
        sequence = local[tour_order(lengths[np.ix_(local, local)])]
    legs = lengths[sequence[:-1], sequence[1:]]
    cuts, owners = balanced_partition(legs, lengths[np.ix_(np.arange(n), sequence)])
    pieces = np.split(sequence, cuts)
    shares: list[CoverageShare] = [None] * n  # type: ignore[list-item]
    for piece, owner in zip(pieces, owners, strict=True):
        share = CoverageShare(viewpoints=planner.viewpoints, order=planner.order, band=planner.band,
                              share=nodes[piece], centre=centre)
        share.unobservable = unobservable
        shares[owner] = share
    return shares


def fleet_planners(world: World, planner: Planner, starts: np.ndarray, budget: float) -> list[Planner]:
    """One planner per UAV: coverage's balanced shares (:func:`coverage_shares`), else copies of ``planner``."""
    if len(starts) > 1 and isinstance(planner, CoveragePlanner):
        return coverage_shares(world, planner, starts, budget)
    return [planner] + [copy.deepcopy(planner) for _ in range(len(starts) - 1)]


def hover(world: World, pose: np.ndarray, duration: float) -> Trajectory:
    """A trajectory holding ``pose`` (4,) for ``duration`` s (at rest throughout)."""
    knots = np.zeros((2, world.coefficients // 2, 4))
    knots[:, 0] = pose
    return Trajectory(np.array([duration]), knots, world.derivative, waypoints=np.array([pose, pose]))


def wait_then(trajectory: Trajectory, wait: float) -> Trajectory:
    """``trajectory`` flown after holding its start pose for ``wait`` s: one hover segment prepended (its two knots
    are the start knot, at rest: every trajectory here starts at rest, rest-to-rest or a hover)."""
    knots = trajectory.knot_derivatives
    if np.any(knots[0, 1:] != 0):
        raise ValueError("wait_then: the trajectory does not start at rest, expected derivatives 1.. zero at t = 0")
    return Trajectory(np.append(wait, trajectory.segment_times), np.concatenate([knots[:1], knots]),
                      trajectory.derivative, waypoints=np.vstack([trajectory.waypoints[:1], trajectory.waypoints]))


def _same(a: Trajectory, b: Trajectory) -> bool:
    """Whether two plans are the same trajectory exactly (a replan that is no alternative)."""
    return (np.array_equal(a.segment_times, b.segment_times) and np.array_equal(a.knot_derivatives, b.knot_derivatives))


@dataclass
class _Commitment:
    """A trajectory flown from mission time ``t0`` for ``until`` s; before t0 and after t0 + until the UAV is at
    its start / end pose."""

    trajectory: Trajectory
    t0: float
    until: float

    @property
    def end(self) -> float:
        return self.t0 + self.until

    def positions(self, times: np.ndarray) -> tuple[np.ndarray, float]:
        """Positions (T, 3) at mission ``times`` (T,) and the peak sampled speed (m/s) among them."""
        sample = self.trajectory.sample(np.clip(times - self.t0, 0.0, self.until))
        return sample.position, float(np.linalg.norm(sample.velocity, axis=1).max(initial=0.0))


def closest_approach(mine: _Commitment, others: list[_Commitment], start: float, stop: float,
                     step: float) -> tuple[float, float]:
    """(smallest sampled distance − the closing allowance (v_a + v_b)·step/2, smallest sampled distance) between
    ``mine`` and each of ``others`` at ``start``, ``start + step``, … and ``stop``."""
    if not others or stop < start:
        return math.inf, math.inf
    times = np.append(np.arange(start, stop, step), stop)
    here, speed = mine.positions(times)
    worst, raw = math.inf, math.inf
    for other in others:
        there, other_speed = other.positions(times)
        distance = float(np.linalg.norm(here - there, axis=1).min())
        raw = min(raw, distance)
        worst = min(worst, distance - (speed + other_speed) * step / 2)
    return worst, raw


@dataclass
class FleetResult(MissionResult):
    """:class:`MissionResult` (``path``: UAV 0's; ``planner_notes``: the flown fallbacks) plus every UAV's flown
    ``paths`` ((K, 5) each), the ``starts`` (N, 4), the closest approach ``min_separation`` (m, inf for one UAV),
    the learner's ``learned`` history and the ``rejected`` plans (notes, never flown; module docstring)."""

    paths: list[np.ndarray] = field(default_factory=list)
    starts: np.ndarray | None = None
    min_separation: float = math.inf
    learned: list = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)  # one line per plan the separation check rejected, never flown

    @property
    def meta(self) -> dict:
        """What the trial metadata records about the fleet and the learning."""
        fits = [{"variance": f.variance, "lengthscale": f.lengthscale, "log_likelihood": f.log_likelihood,
                 "n_facets": f.n_facets, "visited": f.visited} for f in self.learned]
        return {"fleet_starts": None if self.starts is None else self.starts.tolist(),
                "min_separation": self.min_separation if math.isfinite(self.min_separation) else None,
                "learned": fits, "rejected_plans": len(self.rejected), "rejected_plan_notes": list(self.rejected)}


@dataclass
class _Image:
    t: float
    uav: int
    pose: np.ndarray
    path: float
    clearance: float
    plan_s: float
    learn_s: float
    replan: int


def run_fleet(world: World, planner: Planner, prior, truth: np.ndarray, budget: float,
              noise_rng: np.random.Generator, planner_rng: np.random.Generator,
              settings: FleetSettings | None = None, start: np.ndarray | None = None, trace: str = "mapped",
              learner=None) -> FleetResult:
    """Fly N UAVs on one map (module docstring); ``learner`` an :class:`ipp.learn.Learner` or None."""
    settings = FleetSettings() if settings is None else settings
    if not budget > 0:
        raise ValueError(f"budget={budget!r}, expected a positive flight time in s")
    if trace not in TRACES:
        raise ValueError(f"metrics.trace={trace!r}, expected one of {', '.join(TRACES)}")
    camera, scene, imaging = world.camera, world.scene, world.imaging
    starts = start_poses(world, settings, start)
    n = len(starts)
    planners = fleet_planners(world, planner, starts, budget)
    gmap = from_prior(prior, scene.mapped)
    records: list[dict] = []
    snapshots: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}
    paths: list[list[np.ndarray]] = [[] for _ in range(n)]
    notes: list[str] = []  # the flown fallbacks
    rejected: list[str] = []  # plans the separation check rejected, never flown
    observed = np.zeros(scene.n_facets, dtype=bool)
    n_mapped = int(np.count_nonzero(scene.mapped))
    frames = Frames()
    readings: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # every fused reading, for re-fusion
    pending: list[_Image] = []  # committed, not yet fused images of every UAV
    hat = (math.nan, math.nan) if learner is None else (learner.variance, learner.lengthscale)
    nan = math.nan if learner is None else 0.0

    def image(shot: _Image) -> None:
        reading = camera.measure(scene, truth, shot.pose, noise_rng)
        gmap.fuse(reading.facets, reading.values, reading.variances)
        readings.append((reading.facets, reading.values, reading.variances))
        observed[reading.facets] = True
        frames.add(shot.t, reading.facets, gmap)
        at = shot.pose
        records.append({"t": shot.t, "x": at[0], "y": at[1], "z": at[2], "yaw": at[3], "n_seen": len(reading),
                        "observed_fraction": np.count_nonzero(observed & scene.mapped) / max(n_mapped, 1),
                        "trace": gmap.trace() if trace == "mapped" else gmap.trace_all(),
                        "rmse": gmap.rmse(truth), "nll": gmap.nll(truth),
                        "path_length": shot.path, "clearance": shot.clearance, "plan_s": shot.plan_s,
                        "replan": shot.replan, "uav": shot.uav, "variance_hat": hat[0], "lengthscale_hat": hat[1],
                        "learn_s": shot.learn_s})
        if not snapshots or shot.t <= budget / 2 + 1e-9:
            snapshots["middle" if snapshots else "start"] = (shot.t, gmap.mean.copy(), gmap.variance)

    def fuse_until(now: float) -> None:
        """Fuse the pending images taken by ``now``, in time order (ties: lower UAV index)."""
        due = sorted((s for s in pending if s.t <= now + 1e-9), key=lambda s: (s.t, s.uav))
        for shot in due:
            pending.remove(shot)
            image(shot)

    poses = [np.asarray(s, dtype=float) for s in starts]
    commitments = [_Commitment(hover(world, pose, MIN_PROGRESS), 0.0, 0.0) for pose in poses]  # at the start
    ready = [0.0] * n  # when each UAV replans (its trajectory ends)
    active = [True] * n
    flown = [0.0] * n
    replans = [0] * n
    stuck = [False] * n  # whether a UAV's last replan ended in a hover (no plan kept the separation)
    for k, pose in enumerate(poses):
        pending.append(_Image(0.0, k, imaging.oriented(pose, world.yaws)[0], 0.0, float(world.esdf(pose[:3])[0]),
                              0.0, nan, 0))
    audit: list[tuple[int, _Commitment]] = []  # every flown (UAV, commitment), for the closest approach
    while True:
        candidates = [k for k in range(n) if active[k] and budget - ready[k] > MIN_PROGRESS]
        if not candidates:
            break
        k = min(candidates, key=lambda j: (ready[j], j))
        now = ready[k]
        fuse_until(now)
        replans[k] += 1
        tag = f"replan {replans[k]}" if n == 1 else f"uav {k} replan {replans[k]}"  # run_mission's notes for one UAV
        learn_s = nan
        if learner is not None:
            started = time.perf_counter()
            data = [np.concatenate(part) for part in zip(*readings, strict=True)]
            rebuilt = learner.maybe_refit(*data)
            if rebuilt is not None:
                from ipp.learn import refit_map

                gmap = refit_map(rebuilt, scene.mapped, *data)
                hat = (learner.variance, learner.lengthscale)
            learn_s = time.perf_counter() - started
        started = time.perf_counter()
        planning = _planning_map(world, gmap, [s for s in pending if s.uav != k])
        others = [commitments[j] for j in range(n) if j != k]
        propose = functools.partial(_propose, world, planners[k], planning, poses[k], now, budget, planner_rng, tag)
        # after a hover, a UAV still in the way hovers a whole camera period (two UAVs each standing in the other's
        # way would otherwise take turns in WAIT_STEPs until the budget ends)
        next_replan = math.inf if stuck[k] else min([ready[j] for j in candidates if j != k] + [math.inf])
        trajectory, flown_notes, rejected_notes, stuck[k] = _separated(world, propose, poses[k], others, now,
                                                                       budget, settings, tag, next_replan)
        notes.extend(flown_notes)
        rejected.extend(rejected_notes)
        plan_s = time.perf_counter() - started
        until = min(trajectory.duration, budget - now)
        if until <= MIN_PROGRESS:  # budget is left (the candidates' test): a counted note, not a silent end
            notes.append(f"{tag}: {early_end(trajectory.duration, budget - now)}")
            active[k] = False
            continue
        times, shots = imaging.images(trajectory, camera.frequency, imaging.first_image(now, camera.period),
                                      world.yaws)
        keep = times <= until + 1e-9
        times, shots = times[keep], shots[keep]
        *lengths, flown_here = _arc_lengths(trajectory, np.append(times, until), until)
        clearance = world.clearance(trajectory, until)
        for t, at, length in zip(times, shots, lengths, strict=True):
            pending.append(_Image(now + t, k, at, flown[k] + length, clearance, plan_s, learn_s, replans[k]))
        sampled = trajectory.sample(np.arange(0.0, until, PATH_STEP))
        paths[k].append(np.column_stack([now + sampled.time, sampled.position, sampled.yaw]))
        commitments[k] = _Commitment(trajectory, now, until)
        audit.append((k, commitments[k]))
        end = trajectory.sample(until)
        poses[k] = np.append(end.position, end.yaw)
        flown[k] += flown_here
        ready[k] = now + until
    fuse_until(math.inf)
    for k in range(n):
        paths[k].append(np.array([[ready[k], *poses[k]]]))
    snapshots.setdefault("middle", snapshots["start"])
    snapshots["end"] = (records[-1]["t"], gmap.mean.copy(), gmap.variance)
    flown_paths = [np.vstack(p) for p in paths]
    result = FleetResult(records, snapshots, flown_paths[0], gmap, notes, len(notes), frames, paths=flown_paths,
                         starts=starts, min_separation=_audit(audit, starts, budget),
                         learned=[] if learner is None else list(learner.history), rejected=rejected)
    return result


def _propose(world: World, planner: Planner, planning, pose: np.ndarray, now: float, budget: float,
             rng: np.random.Generator, tag: str) -> tuple[Trajectory, list[str]]:
    """``planner``'s next plan from ``pose`` at ``now`` on the ``planning`` map, made safe (the mission's flight
    check), and its notes (flown fallbacks if it is flown, else carried by its rejection line)."""
    candidate = planner.plan(world, planning, pose, now, budget - now, rng)
    own = [f"{tag}: {note}" for note in getattr(planner, "notes", ())]
    candidate, note = world.ensure_safe(candidate)
    return candidate, own + ([f"{tag}: mission: {note}"] if note else [])


def _separated(world: World, propose, pose: np.ndarray, others: list[_Commitment], now: float, budget: float,
               settings: FleetSettings, tag: str, next_replan: float) -> tuple[Trajectory, list[str], list[str], bool]:
    """The trajectory a UAV at ``pose`` (4,) flies from mission time ``now`` that keeps ``settings.separation``
    from ``others`` (module docstring, "Separation": the first plan, a retry, a wait then a rejected plan, or a
    hover), its notes (the flown fallbacks), one note per rejected plan that is not flown, and whether it hovers.
    ``propose()`` gives the planner's next plan and its notes; ``next_replan`` the time another UAV replans next
    (inf if none will)."""
    d, period = settings.separation, world.camera.period
    horizon = max([c.end for c in others] + [now])

    def check(trajectory: Trajectory) -> tuple[float, float]:
        mine = _Commitment(trajectory, now, min(trajectory.duration, budget - now))
        return closest_approach(mine, others, now, min(max(horizon, mine.end), budget), SEPARATION_STEP)

    tried: list[tuple[Trajectory, list[str], float]] = []  # rejected plans: (plan, its notes, closest approach)
    repeated = False
    for attempt in range(1, settings.retries + 2):
        candidate, own = propose()
        if any(_same(candidate, plan) for plan, _, _ in tried):
            repeated = True  # the planner has no other plan from here: waiting is the alternative
            break
        margin, raw = check(candidate)
        if margin >= d:
            flown = [f"{tag}: fleet: flew plan {attempt}: {_why(tried, d)}"] if tried else []
            return candidate, own + flown, _rejections(tried, range(len(tried)), d, tag), False
        tried.append((candidate, own, raw))
    limit = min(budget - now if repeated else period, horizon - now + WAIT_STEP, budget - now - MIN_PROGRESS)
    for step in range(1, int(math.floor(limit / WAIT_STEP + 1e-9)) + 1):
        wait = step * WAIT_STEP  # shortest first; ties: the earliest plan
        for j, (candidate, own, _) in enumerate(tried):
            delayed = wait_then(candidate, wait)
            if check(delayed)[0] >= d:
                flown = [f"{tag}: fleet: waited {wait:g} s, then flew plan {j + 1}: {_why(tried, d)}"]
                return delayed, own + flown, _rejections(tried, [i for i in range(len(tried)) if i != j], d, tag), False
    # No wait for the plans in hand helps: what can change is another UAV's next plan (it may stand in the way
    # only until it replans) or, for a planner with random draws, its own next draw.
    held = min(period, max(WAIT_STEP, next_replan - now))
    waiting = hover(world, pose, held)
    margin, raw = check(waiting)
    if margin < d:
        raise SeparationError(f"{tag} at t = {now:.2f} s: hovering comes within {raw:.2f} m of another UAV, "
                              f"expected at least fleet.separation={d:g} m; refusing to fly")
    flown = [f"{tag}: fleet: hovered {held:g} s: {_why(tried, d)}, and no wait up to {max(limit, 0):g} s helped"]
    return waiting, flown, _rejections(tried, range(len(tried)), d, tag), True


def _why(tried: list[tuple[Trajectory, list[str], float]], separation: float) -> str:
    """Why a UAV did not fly its first plan at once: how many plans broke the separation and how closely."""
    closest = min(raw for _, _, raw in tried)
    return (f"{len(tried)} plan(s) came within {closest:.2f} m of another UAV (separation {separation:g} m)")


def _rejections(tried: list[tuple[Trajectory, list[str], float]], which, separation: float, tag: str) -> list[str]:
    """One line per rejected, never-flown plan of ``tried`` (indices ``which``), with the notes it carried."""
    lines = []
    for i in which:
        _, own, raw = tried[i]
        carried = f"; its notes: {' | '.join(own)}" if own else ""
        lines.append(f"{tag}: fleet: plan {i + 1} not flown: it comes within {raw:.2f} m of another UAV "
                     f"(separation {separation:g} m){carried}")
    return lines


def _planning_map(world: World, gmap, committed: list[_Image]):
    """The map a UAV plans on: ``gmap`` itself, or a copy with the others' ``committed`` images fused as
    covariance-only updates (their facets and noise from the camera model; no values needed)."""
    if not committed:
        return gmap
    planning = gmap.copy()
    views = world.camera.views(world.scene, np.array([s.pose for s in committed]))
    planning.fuse_covariance(views.facets, world.camera.noise_var(views.distances))
    return planning


def _audit(flown: list[tuple[int, _Commitment]], starts: np.ndarray, budget: float) -> float:
    """The closest approach (m) of any two UAVs over [0, B], every :data:`AUDIT_STEP` s, from the flown
    (UAV, commitment) pairs (a UAV between commitments is where its last one ended)."""
    n = len(starts)
    if n < 2:
        return math.inf
    times = np.append(np.arange(0.0, budget, AUDIT_STEP), budget)
    tracks = np.repeat(np.asarray(starts, dtype=float)[:, None, :3], len(times), axis=1)  # (N, T, 3)
    for k, c in flown:  # in the order flown: a later commitment overwrites the hold after an earlier one
        after = times >= c.t0 - 1e-12
        tracks[k, after] = c.trajectory.sample(np.clip(times[after] - c.t0, 0.0, c.until)).position
    return float(min(np.linalg.norm(tracks[a] - tracks[b], axis=1).min()
                     for a, b in itertools.combinations(range(n), 2)))


def fleet_settings(node) -> FleetSettings:
    """:class:`FleetSettings` from the ``fleet`` config node (ValueError naming the bad key)."""
    from omegaconf import OmegaConf

    plain = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else dict(node)
    unknown = sorted(set(plain) - set(FleetSettings.__dataclass_fields__))
    if unknown:
        raise ValueError(f"fleet.{unknown[0]}: no such setting, expected one of "
                         f"{', '.join(FleetSettings.__dataclass_fields__)}")
    starts = plain.get("starts")
    if isinstance(starts, list) and all(isinstance(pose, list) for pose in starts):  # hashable, for the dataclass
        plain["starts"] = tuple(tuple(pose) for pose in starts)  # anything else: FleetSettings names it
    return FleetSettings(**plain)


def learner_for(cfg, scene=None):
    """The :class:`ipp.learn.Learner` of ``prior.learn*`` (None when ``prior.learn=false``), checked: the prior must
    be the mGP prior (``ipp.learn.LEARNABLE``) on the dense map. Without ``scene`` only the settings are checked."""
    from ipp.learn import LEARNABLE, GeodesicMatern, Learner, LearnError

    node = cfg.prior
    if not isinstance(node.learn, bool):
        raise LearnError(f"prior.learn={node.learn!r}, expected true or false")
    if not node.learn:
        return None
    name = str(node._target_).rsplit(".", 1)[-1]
    if name not in LEARNABLE:
        raise LearnError(f"prior.learn=true with prior={name}, expected prior={' or '.join(LEARNABLE)} "
                         "(the mesh kernel)")
    if str(cfg.map.kind) != "dense":
        raise LearnError(f"prior.learn=true with map={cfg.map.kind}, expected map=dense (the prior is rebuilt F×F)")
    kernel = GeodesicMatern(scene, node.mean, cfg.cache_dir, node.geodesic_method) if scene is not None else None
    return Learner(kernel, float(node.variance), float(node.lengthscale), every=node.learn_every,
                   variance_bounds=tuple(node.learn_variance), lengthscale_bounds=tuple(node.learn_lengthscale),
                   per_octave=node.learn_per_octave)


def check(cfg) -> None:
    """Pre-flight: the ``fleet`` node and the ``prior.learn*`` keys (ValueError naming the bad key)."""
    fleet_settings(cfg.fleet)
    learner_for(cfg)


def fly(cfg, world: World, planner: Planner, prior, truth: np.ndarray, streams: dict, trace: str = "mapped"):
    """The sweep's mission: :func:`ipp.mission.run_mission` for one UAV without learning (the paper's), else
    :func:`run_fleet` with ``cfg.fleet`` and ``cfg.prior.learn*``."""
    from ipp.mission import run_mission

    settings = fleet_settings(cfg.fleet)
    learner = learner_for(cfg, world.scene)
    budget = float(cfg.budget)
    if settings.size == 1 and learner is None:
        return run_mission(world, planner, prior, truth, budget, streams["noise"], streams["planner"], trace=trace)
    return run_fleet(world, planner, prior, truth, budget, streams["noise"], streams["planner"], settings=settings,
                     trace=trace, learner=learner)
