"""The receding-horizon mission (paper §IV-A): plan → fly the whole trajectory, imaging every 1/f s → fuse each
noisy image → replan from where it ended, until the flight-time budget is spent; for N >= 1 UAVs sharing one map.

One event-driven loop (:func:`run_mission`): the UAV whose trajectory ends first (ties: lower index) replans; the
images every UAV has taken by then are fused first, in time order (ties: lower UAV index); if a learner is given it
may re-estimate the prior's hyperparameters before the replan (:mod:`ipp.learn`); the planner's plan passes the
protocol guard (:mod:`ipp.guard`: a breach fails the mission, the plan is never flown) and the **policy** decides
what is flown. One UAV is the case N = 1 with the policy :class:`Solo` (the paper's mission: take off at the scene's
start, fly every plan at once); :class:`ipp.fleet.FleetPolicy` is N UAVs (start rules, coverage's balanced
partition, sequential allocation on the others' committed images, the separation check with its retries and
waits). A policy (:class:`Policy`) is one object per mission.

Switches (config keys; the paper's behaviour is the default, the authors' code the alternative):
``mission.clock`` / ``mission.yaw`` (when and with which yaw images are taken: ``World.imaging``, see
:mod:`ipp.imaging`; the planners' objective reads the same) and ``metrics.trace`` (:data:`TRACES`: Tr(P) over
the mapped facets, or over all facets including the unobservable bottom, as the authors' figures)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ipp.frames import Frames
from ipp.guard import checked_plan
from ipp.learn import refit_map
from ipp.map import SurfaceMap, from_prior
from ipp.planners.base import Planner, World
from ipp.priors import Prior
from ipp.trajectory import Trajectory

MIN_PROGRESS = 1e-6  # s: a plan shorter than this ends the UAV's flight (nothing left to fly)
PATH_STEP = 0.5  # s between samples of the flown path kept for the figures
TRACES = ("mapped", "all")  # metrics.trace: Tr(P) over the mapped facets (ours) | all facets (the authors')


@dataclass
class MissionResult:
    """One mission: ``records`` (one dict per image, see :func:`run_mission`), map ``snapshots`` after the
    first image, the image nearest mid-budget and the last (label → (t, mean (F,), variance (F,))), UAV 0's flown
    ``path`` (K, 5) ``[t, x, y, z, yaw]`` every 0.5 s, the final map, and ``frames``
    (:class:`ipp.frames.Frames`: per image the facets it saw and the map mean / variance after it, float32).

    ``planner_notes`` has one line per fallback of the plans flown ("replan k: ..." for one UAV, "uav u replan k:
    ..." for a fleet; a planner's own notes, the policy's, a flight ended early with budget left:
    :func:`early_end`) and ``fallbacks`` counts them. ``paths`` holds every UAV's flown path, ``starts`` (N, 4)
    their start poses, ``learned`` the learner's fits (empty without one) and ``meta`` what the trial metadata
    records about the policy and the learning (the policy's :meth:`Policy.meta`; empty for one UAV, nothing
    learned)."""

    records: list[dict]
    snapshots: dict[str, tuple[float, np.ndarray, np.ndarray]]
    path: np.ndarray
    final_map: SurfaceMap
    planner_notes: list[str] = field(default_factory=list)
    fallbacks: int = 0
    frames: Frames = field(default_factory=Frames)
    paths: list[np.ndarray] = field(default_factory=list)
    starts: np.ndarray | None = None
    learned: list = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.fallbacks != len(self.planner_notes):
            raise ValueError(f"MissionResult: fallbacks={self.fallbacks!r}, expected one per planner note "
                             f"({len(self.planner_notes)})")


def default_start(world: World) -> np.ndarray:
    """(4,) the scene's own start pose if it has one (the tank: the authors'), else the library pose
    nearest the flight box's low corner — a take-off at the edge of the site."""
    if world.scene.start is not None:
        return np.asarray(world.scene.start, dtype=float)
    corner = world.esdf.box[0]
    return world.library.poses[int(np.argmin(np.linalg.norm(world.library.positions - corner, axis=1)))].copy()


def early_end(duration: float, left: float) -> str:
    """The note of a flight that ends with ``left`` s of its budget unflown because its planner's plan lasts
    ``duration`` s, at most :data:`MIN_PROGRESS`."""
    return (f"mission: the plan lasts {duration:.3g} s (at most {MIN_PROGRESS:g} s), the flight ended with "
            f"{left:.3g} s of the budget left")


def _arc_lengths(trajectory: Trajectory, times: np.ndarray, until: float) -> np.ndarray:
    """Path length (m) flown from the trajectory's start to each of ``times`` (≤ ``until``)."""
    grid = np.linspace(0.0, until, max(2, int(np.ceil(until / 0.05)) + 1))
    steps = np.linalg.norm(np.diff(trajectory.sample(grid).position, axis=0), axis=1)
    return np.interp(times, grid, np.concatenate([[0.0], np.cumsum(steps)]))


@dataclass
class Shot:
    """An image committed to: mission time ``t``, the ``uav`` taking it, its ``pose`` (4,), the path length and
    clearance of its trajectory so far, and the wall times and replan index of the plan that made it."""

    t: float
    uav: int
    pose: np.ndarray
    path: float
    clearance: float
    plan_s: float
    learn_s: float
    replan: int


Propose = Callable[[], tuple[Trajectory, list[str]]]
"""The planner's next guarded plan from the UAV's pose and its notes (tagged "replan k: ..."), each call a new plan."""


class Policy(Protocol):
    """How N UAVs share a mission (the fleet policy). The loop calls :meth:`starts` and :meth:`planners` once, then
    at each replan of UAV k :meth:`planning_map` and :meth:`commit`, and :meth:`flown` when k flies what it
    committed; :meth:`meta` at the end."""

    def starts(self, world: World, first: np.ndarray | None) -> np.ndarray:
        """(N, 4) start poses; UAV 0 at ``first`` if given."""

    def planners(self, world: World, planner: Planner, starts: np.ndarray, budget: float) -> list[Planner]:
        """One planner per UAV."""

    def planning_map(self, world: World, gmap: SurfaceMap, others: list[Shot]) -> SurfaceMap:
        """The map UAV k plans on, given the ``others``' committed, not yet fused images."""

    def commit(self, world: World, k: int, propose: Propose, pose: np.ndarray, now: float, budget: float, tag: str,
               next_replan: float) -> tuple[Trajectory, list[str]]:
        """The trajectory UAV k flies from ``pose`` at ``now`` and the notes of what is flown (``next_replan``: when
        another UAV replans next, inf if none will)."""

    def flown(self, k: int, trajectory: Trajectory, t0: float, until: float) -> None:
        """UAV k flies ``trajectory`` from mission time ``t0`` for ``until`` s."""

    def meta(self, budget: float) -> dict:
        """What the trial metadata records about the policy."""


class Solo:
    """The policy of one UAV, the paper's mission: it takes off at ``first`` or :func:`default_start`, plans on the
    map itself and flies every plan at once."""

    def starts(self, world: World, first: np.ndarray | None) -> np.ndarray:
        return np.array([default_start(world) if first is None else np.asarray(first, dtype=float)])

    def planners(self, world: World, planner: Planner, starts: np.ndarray, budget: float) -> list[Planner]:
        return [planner]

    def planning_map(self, world: World, gmap: SurfaceMap, others: list[Shot]) -> SurfaceMap:
        return gmap

    def commit(self, world, k, propose, pose, now, budget, tag, next_replan) -> tuple[Trajectory, list[str]]:
        return propose()

    def flown(self, k: int, trajectory: Trajectory, t0: float, until: float) -> None:
        pass

    def meta(self, budget: float) -> dict:
        return {}


class _Fusion:
    """The shared map and what the records keep of it: each :class:`Shot` measured (the ``noise_rng`` stream, in
    the order fused), fused, recorded (a :func:`run_mission` record), kept as a frame and, at the start, mid-budget
    and the end, as a snapshot; every reading kept for a learner's re-fusion."""

    def __init__(self, world: World, gmap: SurfaceMap, truth: np.ndarray, trace: str, budget: float,
                 noise_rng: np.random.Generator, hat: tuple[float, float]):
        self.world, self.gmap, self.truth, self.trace, self.budget = world, gmap, truth, trace, budget
        self.noise_rng = noise_rng
        self.hat = hat  # the hyperparameters of the map (σ_f², l); NaN without learning
        self.records: list[dict] = []
        self.snapshots: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}
        self.frames = Frames()
        self.readings: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.observed = np.zeros(world.scene.n_facets, dtype=bool)  # facets imaged at least once so far
        self.n_mapped = int(np.count_nonzero(world.scene.mapped))
        self.pending: list[Shot] = []  # committed, not yet fused images of every UAV

    def until(self, now: float) -> None:
        """Fuse the pending images taken by ``now``, in time order (ties: lower UAV index)."""
        due = sorted((s for s in self.pending if s.t <= now + 1e-9), key=lambda s: (s.t, s.uav))
        for shot in due:
            self.pending.remove(shot)
            self.image(shot)

    def image(self, shot: Shot) -> None:
        scene, gmap, at = self.world.scene, self.gmap, shot.pose
        reading = self.world.camera.measure(scene, self.truth, at, self.noise_rng)
        gmap.fuse(reading.facets, reading.values, reading.variances)
        self.readings.append((reading.facets, reading.values, reading.variances))
        self.observed[reading.facets] = True
        self.frames.add(shot.t, reading.facets, gmap)
        self.records.append({
            "t": shot.t, "x": at[0], "y": at[1], "z": at[2], "yaw": at[3], "n_seen": len(reading),
            "observed_fraction": np.count_nonzero(self.observed & scene.mapped) / max(self.n_mapped, 1),
            "trace": gmap.trace() if self.trace == "mapped" else gmap.trace_all(),
            "rmse": gmap.rmse(self.truth), "nll": gmap.nll(self.truth), "path_length": shot.path,
            "clearance": shot.clearance, "plan_s": shot.plan_s, "replan": shot.replan, "uav": shot.uav,
            "variance_hat": self.hat[0], "lengthscale_hat": self.hat[1], "learn_s": shot.learn_s})
        if not self.snapshots or shot.t <= self.budget / 2 + 1e-9:
            self.snapshots["middle" if self.snapshots else "start"] = (shot.t, gmap.mean.copy(), gmap.variance)

    def learn(self, learner) -> float:
        """Let ``learner`` re-estimate on every reading so far (its schedule); on a refit the map is rebuilt from
        the new prior with every reading re-fused (:func:`ipp.learn.refit_map`). Returns the wall time (s)."""
        started = time.perf_counter()
        data = [np.concatenate(part) for part in zip(*self.readings, strict=True)]
        rebuilt = learner.maybe_refit(*data)
        if rebuilt is not None:
            self.gmap = refit_map(rebuilt, self.world.scene.mapped, *data)
            self.hat = (learner.variance, learner.lengthscale)
        return time.perf_counter() - started



def run_mission(world: World, planner: Planner, prior: Prior, truth: np.ndarray, budget: float,
                noise_rng: np.random.Generator, planner_rng: np.random.Generator,
                start: np.ndarray | None = None, trace: str = "mapped", policy: Policy | None = None,
                learner=None) -> MissionResult:
    """Fly one mission of the UAVs of ``policy`` (default :class:`Solo`: one UAV, taking off at ``start``); one
    record per image (each UAV's first at its start pose, t = 0). ``learner``: an :class:`ipp.learn.Learner` or None.

    Each record: ``t`` (s), image pose ``x, y, z, yaw`` (the yaw as ``world.imaging`` orients the camera),
    ``n_seen`` facets imaged, ``observed_fraction`` (of the mapped facets imaged at least once so far), the map's
    ``trace`` (``trace="mapped"``: Tr(P) over the mapped facets; ``"all"``: over every facet), ``rmse`` and
    ``nll`` after fusing it, cumulative ``path_length`` (m, of that UAV), ``clearance`` (m, of the trajectory
    being flown), ``plan_s`` (wall time of the replan that produced that trajectory, learning excluded; 0 at the
    start), ``replan`` (that UAV's replan index), ``uav``, ``variance_hat`` / ``lengthscale_hat`` (the
    hyperparameters of the map the image was fused into; NaN without learning) and ``learn_s`` (wall time of the
    re-estimate before that replan; NaN without learning). Images follow ``world.imaging`` (:mod:`ipp.imaging`).
    Every UAV flies in the window [0, B]; the last trajectory of each is cut at the budget.
    """
    if not budget > 0:
        raise ValueError(f"budget={budget!r}, expected a positive flight time in s")
    if trace not in TRACES:
        raise ValueError(f"metrics.trace={trace!r}, expected one of {', '.join(TRACES)}")
    policy = Solo() if policy is None else policy
    camera, imaging = world.camera, world.imaging
    starts = policy.starts(world, start)
    n = len(starts)
    planners = policy.planners(world, planner, starts, budget)
    hat = (math.nan, math.nan) if learner is None else (learner.variance, learner.lengthscale)
    fusion = _Fusion(world, from_prior(prior, world.scene.mapped), truth, trace, budget, noise_rng, hat)
    start_learn_s = math.nan if learner is None else 0.0
    poses = [np.asarray(s, dtype=float) for s in starts]
    for k, pose in enumerate(poses):
        fusion.pending.append(Shot(0.0, k, imaging.oriented(pose, world.yaws)[0], 0.0,
                                   float(world.esdf(pose[:3])[0]), 0.0, start_learn_s, 0))
    paths: list[list[np.ndarray]] = [[] for _ in range(n)]
    notes: list[str] = []  # the flown fallbacks
    ready, active, flown, replans = [0.0] * n, [True] * n, [0.0] * n, [0] * n  # ready: when each UAV replans
    while True:
        candidates = [k for k in range(n) if active[k] and budget - ready[k] > MIN_PROGRESS]
        if not candidates:
            break
        k = min(candidates, key=lambda j: (ready[j], j))
        now = ready[k]
        fusion.until(now)
        replans[k] += 1
        tag = f"replan {replans[k]}" if n == 1 else f"uav {k} replan {replans[k]}"
        learn_s = math.nan if learner is None else fusion.learn(learner)
        started = time.perf_counter()
        planning = policy.planning_map(world, fusion.gmap, [s for s in fusion.pending if s.uav != k])

        def propose(k=k, planning=planning, now=now, tag=tag) -> tuple[Trajectory, list[str]]:
            plan = checked_plan(planners[k], world, planning, poses[k], now, budget - now, planner_rng, tag)
            return plan, [f"{tag}: {note}" for note in getattr(planners[k], "notes", ())]

        next_replan = min([ready[j] for j in candidates if j != k] + [math.inf])
        trajectory, flown_notes = policy.commit(world, k, propose, poses[k], now, budget, tag, next_replan)
        notes.extend(flown_notes)
        plan_s = time.perf_counter() - started
        until = min(trajectory.duration, budget - now)  # the last trajectory is cut at B
        if until <= MIN_PROGRESS:  # budget is left (the candidates' test): a counted note, not a silent end
            notes.append(f"{tag}: {early_end(trajectory.duration, budget - now)}")
            active[k] = False
            continue
        times, shots = imaging.images(trajectory, camera.frequency, imaging.first_image(now, camera.period),
                                      world.yaws)
        keep = times <= until + 1e-9
        times, shots = times[keep], shots[keep]
        *lengths, flown_here = _arc_lengths(trajectory, np.append(times, until), until)  # one sampling pass
        clearance = world.clearance(trajectory, until)  # the flight check's samples of the part flown
        for t, at, length in zip(times, shots, lengths, strict=True):
            fusion.pending.append(Shot(now + t, k, at, flown[k] + length, clearance, plan_s, learn_s, replans[k]))
        sampled = trajectory.sample(np.arange(0.0, until, PATH_STEP))
        paths[k].append(np.column_stack([now + sampled.time, sampled.position, sampled.yaw]))
        policy.flown(k, trajectory, now, until)
        end = trajectory.sample(until)
        poses[k] = np.append(end.position, end.yaw)
        flown[k] += flown_here
        ready[k] = now + until
    fusion.until(math.inf)
    for k in range(n):
        paths[k].append(np.array([[ready[k], *poses[k]]]))
    snapshots, gmap = fusion.snapshots, fusion.gmap
    snapshots.setdefault("middle", snapshots["start"])
    snapshots["end"] = (fusion.records[-1]["t"], gmap.mean.copy(), gmap.variance)
    learned = [] if learner is None else list(learner.history)
    meta = policy.meta(budget)
    if learner is not None:
        meta["learned"] = [{"variance": f.variance, "lengthscale": f.lengthscale, "log_likelihood": f.log_likelihood,
                            "n_facets": f.n_facets, "visited": f.visited} for f in learned]
    flown_paths = [np.vstack(p) for p in paths]
    return MissionResult(fusion.records, snapshots, flown_paths[0], gmap, notes, len(notes), fusion.frames,
                         paths=flown_paths, starts=np.asarray(starts, dtype=float), learned=learned, meta=meta)
