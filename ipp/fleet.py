"""The fleet policy (issues 16 and 25): N UAVs (``fleet.size``) sharing one map, flown by the one mission loop
:func:`ipp.mission.run_mission`, which :class:`FleetPolicy` plugs into (starts, one planner per UAV, the map each
plans on, what each flies); one UAV is the same loop with :class:`ipp.mission.Solo`. :func:`fly` is the sweep's
mission: ``Solo`` for one UAV without learning (the paper's), else ``FleetPolicy`` with ``cfg.fleet`` and the
learner of ``cfg.prior.learn*`` (:mod:`ipp.learn`); with one UAV the two give the same records
(tests/test_fleet.py).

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
  ``rejected_plans`` (trial metadata, :meth:`FleetPolicy.meta`). A UAV whose planner returns a plan of at most
  :data:`ipp.mission.MIN_PROGRESS` s ends its flight early with budget left: a counted note
  (:func:`ipp.mission.early_end`), as the single UAV's mission.
- **Coverage** splits its viewpoint set (⌊N·B·f⌋ for ``budgeted``: the fleet's images) by a balanced partition of
  the tour (:func:`ipp.planners.coverage.coverage_shares`): the tour from UAV 0's start cut into N consecutive
  pieces, each assigned to a UAV, minimising the longest (approach from that UAV's start to the nearer end of its
  piece + the piece's length); each UAV then tours its own piece as coverage does. **Random** and **ipp** fly one
  planner copy per UAV.
- **Learning**: before every replan the learner may re-estimate σ_f² and l (its schedule) from every reading
  fused so far; the map is then rebuilt from the new prior with every reading re-fused (:func:`ipp.learn.refit_map`).

Records: :func:`ipp.mission.run_mission`'s (``uav``, ``variance_hat``, ``lengthscale_hat``, ``learn_s`` included);
``replan`` counts each UAV's own replans. Trial metadata: :meth:`FleetPolicy.meta`.
"""

from __future__ import annotations

import copy
import itertools
import math
from dataclasses import dataclass

import numpy as np

from ipp import mission  # fly looks up mission.run_mission when called (tests/test_sweep.py wraps it)
from ipp.mission import MIN_PROGRESS, Shot, default_start
from ipp.planners.base import Planner, World
from ipp.planners.coverage import CoveragePlanner, coverage_shares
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


class FleetPolicy:
    """The fleet policy of ``settings`` for :func:`ipp.mission.run_mission` (module docstring; one object per
    mission): :func:`start_poses`, :func:`fleet_planners`, sequential allocation (:func:`_planning_map`), the
    separation check with its retries, waits and hovers (:func:`_separated`) against every other UAV's commitment,
    and the closest approach over the mission (:func:`_audit`). ``rejected`` holds one line per plan the separation
    check rejected and that was never flown."""

    def __init__(self, settings: FleetSettings | None = None):
        self.settings = FleetSettings() if settings is None else settings
        self.commitments: list[_Commitment] = []  # each UAV's current (last flown) commitment
        self.history: list[tuple[int, _Commitment]] = []  # every flown (UAV, commitment), for the closest approach
        self.stuck: list[bool] = []  # whether a UAV's last replan ended in a hover (no plan kept the separation)
        self.rejected: list[str] = []
        self.first: np.ndarray | None = None

    def starts(self, world: World, first: np.ndarray | None) -> np.ndarray:
        self.first = start_poses(world, self.settings, first)
        self.commitments = [_Commitment(hover(world, pose, MIN_PROGRESS), 0.0, 0.0) for pose in self.first]
        self.stuck = [False] * len(self.first)
        return self.first

    def planners(self, world: World, planner: Planner, starts: np.ndarray, budget: float) -> list[Planner]:
        return fleet_planners(world, planner, starts, budget)

    def planning_map(self, world: World, gmap, others: list[Shot]):
        return _planning_map(world, gmap, others)

    def commit(self, world: World, k: int, propose, pose: np.ndarray, now: float, budget: float, tag: str,
               next_replan: float) -> tuple[Trajectory, list[str]]:
        others = [c for j, c in enumerate(self.commitments) if j != k]
        # after a hover, a UAV still in the way hovers a whole camera period (two UAVs each standing in the other's
        # way would otherwise take turns in WAIT_STEPs until the budget ends)
        trajectory, flown, rejected, self.stuck[k] = _separated(world, propose, pose, others, now, budget,
                                                                self.settings, tag,
                                                                math.inf if self.stuck[k] else next_replan)
        self.rejected.extend(rejected)
        return trajectory, flown

    def flown(self, k: int, trajectory: Trajectory, t0: float, until: float) -> None:
        self.commitments[k] = _Commitment(trajectory, t0, until)
        self.history.append((k, self.commitments[k]))

    def meta(self, budget: float) -> dict:
        """``fleet_starts``, ``min_separation`` (m, None for one UAV), ``learned`` (filled by the mission when it
        learns), ``rejected_plans`` and ``rejected_plan_notes``."""
        closest = _audit(self.history, self.first, budget)
        return {"fleet_starts": self.first.tolist(), "min_separation": closest if math.isfinite(closest) else None,
                "learned": [], "rejected_plans": len(self.rejected), "rejected_plan_notes": list(self.rejected)}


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


def _planning_map(world: World, gmap, committed: list[Shot]):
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
    """The sweep's mission: :func:`ipp.mission.run_mission` with :class:`ipp.mission.Solo` for one UAV without
    learning (the paper's), else with :class:`FleetPolicy` of ``cfg.fleet`` and the learner of ``cfg.prior.learn*``."""
    settings = fleet_settings(cfg.fleet)
    learner = learner_for(cfg, world.scene)
    policy = None if settings.size == 1 and learner is None else FleetPolicy(settings)
    return mission.run_mission(world, planner, prior, truth, float(cfg.budget), streams["noise"], streams["planner"],
                               trace=trace, policy=policy, learner=learner)


def run_fleet(world: World, planner: Planner, prior, truth: np.ndarray, budget: float,
              noise_rng: np.random.Generator, planner_rng: np.random.Generator,
              settings: FleetSettings | None = None, start: np.ndarray | None = None, trace: str = "mapped",
              learner=None) -> mission.MissionResult:
    """:func:`ipp.mission.run_mission` with :class:`FleetPolicy` of ``settings`` (kept for older callers)."""
    return mission.run_mission(world, planner, prior, truth, budget, noise_rng, planner_rng, start=start, trace=trace,
                               policy=FleetPolicy(settings), learner=learner)
