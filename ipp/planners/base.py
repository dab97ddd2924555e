"""What every planner shares: the planning world, the planner protocol, and the trajectory objective.

A planner reads the map and never mutates it (paper §IV-A: plan, fly, fuse, replan). All three planners
fly polynomial trajectories (§IV-D.1) through library viewpoints and are scored by the same objective
(§IV-D.3–4), so their comparison differs only in how the waypoints are chosen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ipp import ties
from ipp.geometry import ESDF, UAV_RADIUS, line_of_sight_many
from ipp.imaging import Imaging, next_measurement_offset  # noqa: F401 (the mission clock, re-exported)
from ipp.map import SurfaceMap, information_gain
from ipp.scenes import Scene
from ipp.sensors import Camera
from ipp.trajectory import ENFORCE_LIMITS, EndConstraints, Limits, Trajectory, segment_times, wrap_angle
from ipp.viewpoints import N_YAWS, YAW_SPACING, Library, YawTable, build_library, build_yaw_table, lattice_library

COLLISION_SPACING = 0.25  # m between trajectory samples the objective scores (half a voxel, §IV-D.4)
FLIGHT_SPACING = 0.02  # m between the samples of the flight check (see World.clearances for the margin)
REPAIR_ROUNDS = 4  # rounds of midpoint insertion before a colliding trajectory is replaced by straight segments
LIBRARY_KINDS = ("shell", "lattice")
"""``library.kind``: the scene-generic shell (:func:`ipp.viewpoints.build_library`) or the scene's ring lattice
``scene.info["lattice"]`` (the authors' 48 poses on the tank, :func:`ipp.viewpoints.lattice_library`)."""


class CollisionError(RuntimeError):
    """No collision-free trajectory could be made from a plan: the mission stops rather than fly it."""


def stranded(planner: str, start: np.ndarray, max_range: float) -> RuntimeError:
    """The error of a planner whose route cannot leave ``start`` (4,): no library viewpoint within ``max_range``
    and in line of sight (:meth:`World.reachable`)."""
    return RuntimeError(f"{planner} planner: no library viewpoint within max_range {max_range:g} m and in line of "
                        f"sight of {np.round(start, 2)}")


def short_route_note(planner: str, end: np.ndarray, count: int, waypoints: int, max_range: float) -> str:
    """The counted note of a planner whose route stops at ``end`` (4,) with ``count`` of its ``waypoints``
    (start included): no library viewpoint within ``max_range`` and in line of sight of ``end``."""
    return (f"{planner}: route cut to {count} of {waypoints} waypoints, no library viewpoint within max_range "
            f"{max_range:g} m and in line of sight of {np.round(end, 2).tolist()}")


def require_ring(scene: Scene, key: str, setting: str) -> None:
    """Raise a one-line ValueError naming ``setting`` if ``scene`` has no ring lattice ``scene.info[key]``
    (``"lattice"`` for ``library=lattice``, ``"coverage_lattice"`` for ``planner.viewpoints=ring``)."""
    if scene.info.get(key) is None:
        raise ValueError(f"{setting}: scene {scene.name!r} has no ring lattice ({key}), expected scene=cylinder or "
                         f"scene=file with scene.{key}={{center: [x, y], radius: , azimuths: , heights: [...]}}")


@dataclass(frozen=True, eq=False)
class World:
    """Everything a planner may consult besides the map: the scene, the camera, the collision field,
    the viewpoint library, the best-yaw table and the trajectory settings (paper §IV-D)."""

    scene: Scene
    camera: Camera
    esdf: ESDF
    library: Library
    yaws: YawTable
    limits: Limits = field(default_factory=Limits)
    coefficients: int = 12
    derivative: int = 4
    time_rule: str = "authors"
    enforce_limits: bool = ENFORCE_LIMITS
    end_constraints: EndConstraints = field(default_factory=EndConstraints)  # trajectory.end_constraints.*
    radius: float = UAV_RADIUS
    imaging: Imaging = field(default_factory=Imaging)  # the mission's clock and image yaw (mission.*)

    @classmethod
    def build(cls, scene: Scene, camera: Camera | None = None, cache=None, library: dict | None = None,
              yaw_spacing: float = YAW_SPACING, library_kind: str = "shell", **settings) -> World:
        """The world of ``scene``: ESDF, library and best-yaw table from the cache (built on a miss).

        ``library_kind`` (:data:`LIBRARY_KINDS`): ``"shell"`` builds the library with ``library``'s settings
        (spacing, band, n_yaws); ``"lattice"`` takes the scene's ring lattice (yaw facing the axis) as THE
        library of every planner, ``library``'s spacing and band unused. The best-yaw table (``n_yaws`` yaws,
        nodes ``yaw_spacing`` m apart) is built either way (CMA-ES needs a yaw at free positions)."""
        camera = Camera() if camera is None else camera
        if library_kind not in LIBRARY_KINDS:
            raise ValueError(f"library.kind={library_kind!r}, expected one of {', '.join(LIBRARY_KINDS)}")
        esdf = ESDF.build(scene, directory=cache)
        if library_kind == "lattice":
            require_ring(scene, "lattice", "library=lattice")
            lib = lattice_library(scene, camera, "lattice", esdf)
        else:
            lib = build_library(scene, camera, esdf, directory=cache, **(library or {}))
        n_yaws = (library or {}).get("n_yaws", N_YAWS)  # the same yaw grid as the library's best yaws
        yaws = build_yaw_table(scene, camera, esdf, yaw_spacing, n_yaws, directory=cache)
        if len(lib) == 0:
            raise ValueError(f"scene {scene.name!r}: the viewpoint library is empty, expected poses that see "
                             "mapped facets (is the flight box too tight?)")
        return cls(scene=scene, camera=camera, esdf=esdf, library=lib, yaws=yaws, **settings)

    def trajectory(self, waypoints: np.ndarray) -> Trajectory:
        """The polynomial through ``waypoints`` (N, 4) [x, y, z, yaw] with this world's settings."""
        return Trajectory.through(waypoints, self.limits, self.coefficients, self.derivative, self.time_rule,
                                  enforce_limits=self.enforce_limits, end_constraints=self.end_constraints)

    def clearances(self, trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
        """The flight check's samples of ``trajectory``: times (K,) from 0 to its duration and the ESDF
        clearance (K,) there, consecutive positions at most ``FLIGHT_SPACING`` apart.

        Why it cannot hide a collision: the interpolated ESDF changes by at most √3 m per m (each partial
        derivative of the trilinear field is a convex combination of node differences / voxel, ≤ 1 for a
        distance field; the box and ground terms are exact and 1-Lipschitz), and every point of the path
        is within FLIGHT_SPACING / 2 of a sample, so the clearance between samples is at most
        √3 · FLIGHT_SPACING / 2 ≈ 0.017 m below the sampled minimum. (The ESDF itself may overstate the
        true distance to the mesh by up to ~0.1 m near sharp edges, see :mod:`ipp.geometry`; like the
        paper and the authors, the UAV radius is applied to the ESDF, the one collision model of all
        planners, the objective and the records.)
        """
        count = max(2, int(math.ceil(trajectory.duration * self.limits.v_max / FLIGHT_SPACING)) + 1)
        while True:  # uniform in time; refined until no step between samples exceeds FLIGHT_SPACING
            times = np.linspace(0.0, trajectory.duration, count)
            positions = trajectory.evaluate(times)[:, :3]
            longest = float(np.linalg.norm(np.diff(positions, axis=0), axis=1).max(initial=0.0))
            if longest <= FLIGHT_SPACING:
                return times, self.esdf(positions)
            count = int(math.ceil((count - 1) * longest / FLIGHT_SPACING * 1.05)) + 1

    def clearance(self, trajectory: Trajectory, until: float | None = None) -> float:
        """Smallest clearance (m) of the flight check's samples (:meth:`clearances`) up to ``until`` s
        (default: the whole trajectory). The samples are those of the whole trajectory, so the clearance
        of a part flown is never below that of the whole."""
        times, values = self.clearances(trajectory)
        if until is not None:
            values = values[times <= until + 1e-12]
        return float(values.min())

    def is_safe(self, trajectory: Trajectory) -> bool:
        """Whether every flight-check sample of ``trajectory`` has clearance >= the UAV radius (up to
        :data:`ipp.ties.LENGTH_ATOL`: a clearance computed a few ulps below an exact radius still passes)."""
        return bool(ties.at_least(self.clearance(trajectory), self.radius))

    def straight_trajectory(self, waypoints: np.ndarray) -> Trajectory:
        """Straight rest-to-rest segments through ``waypoints`` (N, 4): each segment is the single-segment
        polynomial :meth:`trajectory` of its two ends (at rest at both, so it follows the straight line),
        with that hop's timing (yaw-rate limit and ``enforce_limits`` included)."""
        waypoints = np.asarray(waypoints, dtype=float)
        hops = [self.trajectory(waypoints[i:i + 2]) for i in range(len(waypoints) - 1)]
        knots = np.zeros((len(waypoints), *hops[0].knot_derivatives.shape[1:]))  # at rest at every waypoint
        knots[:, 0, :3] = waypoints[:, :3]
        knots[:, 0, 3] = waypoints[0, 3] + np.concatenate([[0.0], np.cumsum(wrap_angle(np.diff(waypoints[:, 3])))])
        return Trajectory(np.array([hop.duration for hop in hops]), knots, self.derivative, waypoints=waypoints)

    def safe_trajectory(self, waypoints: np.ndarray) -> tuple[Trajectory, str]:
        """The trajectory through ``waypoints`` (N, 4) made safe to fly: see :meth:`ensure_safe`."""
        return self.ensure_safe(self.trajectory(waypoints))

    def ensure_safe(self, trajectory: Trajectory) -> tuple[Trajectory, str]:
        """``trajectory`` if it passes the flight check (:meth:`is_safe`), else a repair or a replacement
        through its waypoints, with a one-line note saying which ("" when none was needed).

        1. Repair: where the polynomial bulges into an obstacle, a midpoint is inserted in each colliding
           segment so that it hugs the straight line there (up to ``REPAIR_ROUNDS`` rounds).
        2. Replacement: straight rest-to-rest segments (:meth:`straight_trajectory`), safe whenever
           consecutive waypoints are in line of sight (which the planners' waypoints are, checked with
           the radius).

        Raises :class:`CollisionError` if neither passes: a colliding trajectory is never returned.
        """
        clearance = self.clearance(trajectory)
        if ties.at_least(clearance, self.radius):
            return trajectory, ""
        waypoints, repaired = np.array(trajectory.waypoints, dtype=float), trajectory
        for round_ in range(1, REPAIR_ROUNDS + 1):
            times, values = self.clearances(repaired)
            hits = times[~ties.at_least(values, self.radius)]
            colliding = np.unique(np.clip(np.searchsorted(repaired.times, hits, side="right") - 1, 0,
                                          len(repaired.segment_times) - 1))
            waypoints = _with_midpoints(waypoints, colliding)
            repaired = self.trajectory(waypoints)
            if self.is_safe(repaired):
                return repaired, (f"trajectory repaired: clearance {clearance:.2f} m < radius {self.radius:.2f} m,"
                                  f" {len(waypoints) - len(trajectory.waypoints)} midpoints in {round_} rounds")
        straight = self.straight_trajectory(trajectory.waypoints)
        straight_clearance = self.clearance(straight)
        if ties.at_least(straight_clearance, self.radius):
            return straight, (f"trajectory replaced by straight rest-to-rest segments: clearance "
                              f"{clearance:.2f} m < radius {self.radius:.2f} m, midpoint repair failed")
        raise CollisionError(f"no collision-free trajectory through {len(trajectory.waypoints)} waypoints: "
                             f"clearance {clearance:.2f} m (polynomial), {straight_clearance:.2f} m (straight "
                             f"segments), expected >= the UAV radius {self.radius:.2f} m; refusing to fly it")

    def travel_time(self, start: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """(K,) rest-to-rest time from pose ``start`` (4,) to each of ``ends`` (K, 4) (the greedy's TIME)."""
        distances = np.linalg.norm(ends[:, :3] - start[:3], axis=1)
        yaw_changes = wrap_angle(ends[:, 3] - start[3]) if self.end_constraints.yaw_rate_limit else None
        return segment_times(distances, self.limits, self.time_rule, yaw_changes=yaw_changes)

    def reachable(self, start: np.ndarray, max_range: float) -> np.ndarray:
        """(L,) bool: library poses in line of sight of ``start`` and within ``max_range`` m (§IV-D.4; a pose
        at exactly ``max_range``, up to :data:`ipp.ties.LENGTH_ATOL`, is within it)."""
        positions = self.library.positions
        distances = np.linalg.norm(positions - start[:3], axis=1)
        near = ties.at_most(distances, max_range) & (distances > 1e-6)  # not the pose itself
        clear = np.zeros(len(positions), dtype=bool)
        if near.any():
            clear[near] = line_of_sight_many(self.esdf, start[:3], positions[near], self.radius)
        return clear

    def with_best_yaw(self, positions: np.ndarray) -> np.ndarray:
        """(K, 4) poses: ``positions`` (K, 3) with the best-yaw table's yaw (§IV-E.1)."""
        return np.column_stack([positions, self.yaws(positions)])


def _with_midpoints(waypoints: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Waypoints (N, 4) with a midpoint inserted in each of ``segments`` (indices), yaw halfway the short
    way round."""
    turn = wrap_angle(waypoints[segments + 1, 3] - waypoints[segments, 3])
    middle = np.column_stack([(waypoints[segments, :3] + waypoints[segments + 1, :3]) / 2,
                              waypoints[segments, 3] + turn / 2])
    return np.insert(waypoints, segments + 1, middle, axis=0)


@dataclass(frozen=True)
class Evaluation:
    """A trajectory's score (§IV-D.3–4): ``utility = gain / duration − w_coll · collisions``."""

    utility: float
    gain: float
    duration: float
    collisions: int
    clearance: float


class Objective:
    """U = U_info + U_coll for trajectories planned on a fixed map (paper §IV-D.3–4).

    U_info is the information gain of the images the trajectory takes (at the mission's measurement clock,
    only those within the remaining budget) divided by its full duration, so time flown past the budget
    earns nothing; U_coll subtracts ``collision_weight`` per trajectory sample with ESDF below the radius
    (the box faces and the ground are obstacles in the ESDF, so leaving the box is a collision too).
    """

    def __init__(self, world: World, gmap: SurfaceMap, elapsed: float, remaining: float,
                 collision_weight: float):
        self.world = world
        self.gain = information_gain(gmap)  # the backend's fast form (ipp.map)
        self.first_image = world.imaging.first_image(elapsed, world.camera.period)  # the mission's clock
        self.remaining = remaining
        self.collision_weight = collision_weight

    def images(self, trajectory: Trajectory) -> np.ndarray:
        """(M, 4) poses of the images taken along ``trajectory`` within the remaining budget."""
        times, poses = self.world.imaging.images(trajectory, self.world.camera.frequency, self.first_image,
                                                 self.world.yaws)
        return poses[times <= self.remaining + 1e-9]

    def information(self, poses: np.ndarray) -> float:
        """Tr(P⁻) − Tr(P⁺) of images from ``poses`` (M, 4) (paper Eq. 5, the fast form)."""
        return self._informations([poses])[0]

    def _informations(self, batches: list[np.ndarray]) -> list[float]:
        """Gain of each batch of image poses (M_b, 4), with one visibility query for all of them."""
        poses = np.concatenate(batches) if batches else np.empty((0, 4))
        if len(poses) == 0:
            return [0.0] * len(batches)
        views = self.world.camera.views(self.world.scene, poses)
        noise = self.world.camera.noise_var(views.distances)
        ends = views.indptr[np.cumsum([0] + [len(b) for b in batches])]
        return [self.gain(views.facets[a:b], noise[a:b]) for a, b in zip(ends[:-1], ends[1:], strict=True)]

    def __call__(self, trajectory: Trajectory) -> Evaluation:
        return self.evaluate_many([trajectory])[0]

    def evaluate_many(self, trajectories: list[Trajectory]) -> list[Evaluation]:
        """Score each trajectory (as ``__call__``) with one ESDF query and one visibility query for all:
        a CMA-ES generation is scored together, so per-query overheads are paid once per generation."""
        samples = [trajectory.dense_positions(spacing=COLLISION_SPACING) for trajectory in trajectories]
        clearances = np.split(self.world.esdf(np.concatenate(samples)), np.cumsum([len(s) for s in samples])[:-1])
        gains = self._informations([self.images(trajectory) for trajectory in trajectories])
        out = []
        for trajectory, distances, gain in zip(trajectories, clearances, gains, strict=True):
            collisions = int(np.count_nonzero(~ties.at_least(distances, self.world.radius)))
            utility = gain / max(trajectory.duration, 1e-9) - self.collision_weight * collisions
            out.append(Evaluation(utility, gain, trajectory.duration, collisions, float(distances.min())))
        return out


class Planner(Protocol):
    """The planner protocol: what a planner (a built-in or a user's plug-in) is given, returns and must not do.

    **The call.** The mission calls ``plan(world, gmap, start, elapsed, remaining, rng)`` whenever the UAV's
    trajectory has ended (once at t = 0, then after every trajectory; in a fleet, for each UAV in turn):

    - ``world`` (:class:`World`): the scene (mesh, ``mapped`` facets, flight box), the camera, the collision field
      ``world.esdf``, the viewpoint library ``world.library`` (poses (L, 4), their views), the best-yaw table,
      the trajectory settings (:meth:`World.trajectory`), the flight check (:meth:`World.is_safe`,
      :meth:`World.safe_trajectory`), :meth:`World.reachable` and the mission's clock ``world.imaging``;
    - ``gmap`` (:class:`ipp.map.SurfaceMap`): the map as it is now (every image taken so far fused; in a fleet
      also the others' committed images, as covariance-only updates), READ ONLY: ``mean`` (F,), ``variance``
      (F,), ``trace()``, ``information_gain()`` (the fast Eq. 5 gain of candidate readings), ``copy()`` to
      experiment on;
    - ``start`` (4,) ``[x, y, z, yaw]``: where the UAV is (a copy: changing it changes nothing);
    - ``elapsed`` (s) flown so far and ``remaining`` (s) of the budget B (B = elapsed + remaining); images
      within ``remaining`` count, the mission cuts the trajectory at the budget;
    - ``rng`` (``np.random.Generator``): the trial's planner stream, the only randomness a planner may use.

    **The answer.** An :class:`ipp.trajectory.Trajectory` (e.g. ``world.safe_trajectory(waypoints)`` through
    waypoints (N, 4), N >= 2, the first = ``start``) that starts at ``start``, passes the flight check and ends
    where the next replan can leave. The mission images along it every 1/f s (``world.imaging``) and fuses the
    images into the map in time order; then it calls ``plan`` again from where the trajectory ended. A plan
    lasting at most :data:`ipp.mission.MIN_PROGRESS` s ends the UAV's flight (a counted note).

    **Must not**: change the map (``gmap.fuse``, writing ``gmap.mean`` / its covariance: fuse into ``gmap.copy()``
    instead), draw from numpy's global RNG (``np.random.rand`` ...) or the ``random`` module, return a colliding,
    NaN/inf, wrong-shape or teleporting trajectory, or end out of reach.

    **The guard** (:mod:`ipp.guard`) checks every plan of every planner before it is flown: the map's fingerprint
    and the global RNG states before and after ``plan()``; a Trajectory with (N, 4) finite waypoints and finite
    segment times, knot derivatives and coefficients; its start within 1e-6 m of ``start``; the flight check
    (:meth:`World.is_safe`); its end inside the flight box with a library viewpoint in line of sight. A breach is
    never flown: the trial fails with one line, ``planner 'NAME' broke the planner protocol at replan K (t = T s):
    BREACH; its plan was not flown``, and the sweep goes on with the other trials. Exceptions the planner raises
    itself fail the trial the same way (write them as one line naming the value and what was expected).

    **Notes and fallbacks.** ``notes`` holds one line per fallback of the LAST ``plan()`` call (reset it at the
    start of each call): a collision repair or replacement, a route cut short, CMA-ES abandoned. The mission
    prefixes each with "replan K: " (a fleet: "uav U replan K: ") and records the notes of the plans flown as the
    trial's ``planner_notes``; their number is the trial's ``fallbacks`` (a fleet's plans rejected by the
    separation check are counted apart, in ``rejected_plans``). ``name`` names the planner in the records and
    in the guard's errors.
    """

    name: str
    notes: list[str]

    def plan(self, world: World, gmap: SurfaceMap, start: np.ndarray, elapsed: float, remaining: float,
             rng: np.random.Generator) -> Trajectory: ...
