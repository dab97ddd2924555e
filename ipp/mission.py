"""The receding-horizon mission (paper §IV-A): plan → fly the whole trajectory, imaging every 1/f s →
fuse each noisy image → replan from where it ended, until the flight-time budget is spent.

Switches (config keys; the paper's behaviour is the default, the authors' code the alternative):
``mission.clock`` / ``mission.yaw`` (when and with which yaw images are taken: ``World.imaging``, see
:mod:`ipp.imaging`; the planners' objective reads the same) and ``metrics.trace`` (:data:`TRACES`: Tr(P) over
the mapped facets, or over all facets including the unobservable bottom, as the authors' figures)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ipp.frames import Frames
from ipp.map import SurfaceMap, from_prior
from ipp.planners.base import Planner, World
from ipp.priors import Prior
from ipp.trajectory import Trajectory

MIN_PROGRESS = 1e-6  # s: a plan shorter than this ends the mission (nothing left to fly)
PATH_STEP = 0.5  # s between samples of the flown path kept for the figures
TRACES = ("mapped", "all")  # metrics.trace: Tr(P) over the mapped facets (ours) | all facets (the authors')


@dataclass
class MissionResult:
    """One mission: ``records`` (one dict per image, see :func:`run_mission`), map ``snapshots`` after the
    first image, the image nearest mid-budget and the last (label → (t, mean (F,), variance (F,))), the
    flown ``path`` (K, 5) ``[t, x, y, z, yaw]`` every 0.5 s, the final map, and ``frames``
    (:class:`ipp.frames.Frames`: per image the facets it saw and the map mean / variance after it, float32).

    ``planner_notes`` has one line per fallback of the mission ("replan k: ..."; a collision repair or
    replacement, CMA-ES abandoned for the greedy plan, a flight ended early with budget left: :func:`early_end`)
    and ``fallbacks`` counts them."""

    records: list[dict]
    snapshots: dict[str, tuple[float, np.ndarray, np.ndarray]]
    path: np.ndarray
    final_map: SurfaceMap
    planner_notes: list[str] = field(default_factory=list)
    fallbacks: int = 0
    frames: Frames = field(default_factory=Frames)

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
    ``duration`` s, at most :data:`MIN_PROGRESS` (one home for :func:`run_mission` and :func:`ipp.fleet.run_fleet`)."""
    return (f"mission: the plan lasts {duration:.3g} s (at most {MIN_PROGRESS:g} s), the flight ended with "
            f"{left:.3g} s of the budget left")


def _arc_lengths(trajectory: Trajectory, times: np.ndarray, until: float) -> np.ndarray:
    """Path length (m) flown from the trajectory's start to each of ``times`` (≤ ``until``)."""
    grid = np.linspace(0.0, until, max(2, int(np.ceil(until / 0.05)) + 1))
    steps = np.linalg.norm(np.diff(trajectory.sample(grid).position, axis=0), axis=1)
    return np.interp(times, grid, np.concatenate([[0.0], np.cumsum(steps)]))


def run_mission(world: World, planner: Planner, prior: Prior, truth: np.ndarray, budget: float,
                noise_rng: np.random.Generator, planner_rng: np.random.Generator,
                start: np.ndarray | None = None, trace: str = "mapped") -> MissionResult:
    """Fly one mission; one record per image (the first at the start pose, t = 0).

    Each record: ``t`` (s), image pose ``x, y, z, yaw`` (the yaw as ``world.imaging`` orients the camera),
    ``n_seen`` facets imaged, ``observed_fraction`` (of the mapped facets imaged at least once so far), the map's
    ``trace`` (``trace="mapped"``: Tr(P) over the mapped facets; ``"all"``: over every facet), ``rmse`` and
    ``nll`` after fusing it, cumulative ``path_length`` (m), ``clearance`` (m, of the trajectory being flown),
    ``plan_s`` (wall time of the replan that produced that trajectory; 0 at the start) and ``replan`` (its
    index). Images follow ``world.imaging`` (:mod:`ipp.imaging`: the clock and the image yaw). The last
    trajectory is cut at the budget.
    """
    if not budget > 0:
        raise ValueError(f"budget={budget!r}, expected a positive flight time in s")
    if trace not in TRACES:
        raise ValueError(f"metrics.trace={trace!r}, expected one of {', '.join(TRACES)}")
    camera, scene, imaging = world.camera, world.scene, world.imaging
    gmap = from_prior(prior, scene.mapped)  # the backend the prior is for (ipp.map)
    pose = default_start(world) if start is None else np.asarray(start, dtype=float)
    records: list[dict] = []
    snapshots: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}
    path: list[np.ndarray] = []
    notes: list[str] = []
    observed = np.zeros(scene.n_facets, dtype=bool)  # facets imaged at least once so far
    n_mapped = int(np.count_nonzero(scene.mapped))
    frames = Frames()

    def image(t: float, at: np.ndarray, path: float, clearance: float, plan_s: float, replan: int) -> None:
        reading = camera.measure(scene, truth, at, noise_rng)
        gmap.fuse(reading.facets, reading.values, reading.variances)
        observed[reading.facets] = True
        frames.add(t, reading.facets, gmap)
        records.append({"t": t, "x": at[0], "y": at[1], "z": at[2], "yaw": at[3], "n_seen": len(reading),
                        "observed_fraction": np.count_nonzero(observed & scene.mapped) / max(n_mapped, 1),
                        "trace": gmap.trace() if trace == "mapped" else gmap.trace_all(),
                        "rmse": gmap.rmse(truth), "nll": gmap.nll(truth),
                        "path_length": path, "clearance": clearance, "plan_s": plan_s, "replan": replan})
        if not snapshots or t <= budget / 2 + 1e-9:
            snapshots["middle" if snapshots else "start"] = (t, gmap.mean.copy(), gmap.variance)

    image(0.0, imaging.oriented(pose, world.yaws)[0], 0.0, float(world.esdf(pose[:3])[0]), 0.0, 0)
    elapsed, flown, replan = 0.0, 0.0, 0
    while budget - elapsed > MIN_PROGRESS:
        replan += 1
        started = time.perf_counter()
        trajectory = planner.plan(world, gmap, pose, elapsed, budget - elapsed, planner_rng)
        notes.extend(f"replan {replan}: {note}" for note in getattr(planner, "notes", ()))
        # The mission's own flight check: a planner's colliding trajectory is repaired or replaced (a
        # fallback), and if neither is collision-free World.ensure_safe raises rather than fly it.
        trajectory, note = world.ensure_safe(trajectory)
        if note:
            notes.append(f"replan {replan}: mission: {note}")
        plan_s = time.perf_counter() - started
        until = min(trajectory.duration, budget - elapsed)  # the last trajectory is cut at B
        if until <= MIN_PROGRESS:  # budget is left (the loop's test): a counted note, not a silent end
            notes.append(f"replan {replan}: {early_end(trajectory.duration, budget - elapsed)}")
            break
        times, poses = imaging.images(trajectory, camera.frequency, imaging.first_image(elapsed, camera.period),
                                      world.yaws)
        keep = times <= until + 1e-9
        times, poses = times[keep], poses[keep]
        *lengths, flown_here = _arc_lengths(trajectory, np.append(times, until), until)  # one sampling pass
        clearance = world.clearance(trajectory, until)  # the flight check's samples of the part flown
        for t, at, length in zip(times, poses, lengths, strict=True):
            image(elapsed + t, at, flown + length, clearance, plan_s, replan)
        sampled = trajectory.sample(np.arange(0.0, until, PATH_STEP))
        path.append(np.column_stack([elapsed + sampled.time, sampled.position, sampled.yaw]))
        end = trajectory.sample(until)
        pose = np.append(end.position, end.yaw)
        flown += flown_here
        elapsed += until
    path.append(np.array([[elapsed, *pose]]))
    snapshots.setdefault("middle", snapshots["start"])
    snapshots["end"] = (records[-1]["t"], gmap.mean.copy(), gmap.variance)
    return MissionResult(records, snapshots, np.vstack(path), gmap, notes, len(notes), frames)
