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

from ipp.geometry import ESDF, UAV_RADIUS, line_of_sight_many
from ipp.mapping import GaussianMap, InformationGain
from ipp.scenes import Scene
from ipp.sensors import Camera
from ipp.trajectory import ENFORCE_LIMITS, Limits, Trajectory, segment_times, wrap_angle
from ipp.viewpoints import YAW_SPACING, Library, YawTable, build_library, build_yaw_table

COLLISION_SPACING = 0.25  # m between trajectory samples checked against the ESDF (half a voxel)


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
    radius: float = UAV_RADIUS

    @classmethod
    def build(cls, scene: Scene, camera: Camera | None = None, cache=None, library: dict | None = None,
              yaw_spacing: float = YAW_SPACING, **settings) -> World:
        """The world of ``scene``: ESDF, library and best-yaw table from the cache (built on a miss)."""
        camera = Camera() if camera is None else camera
        esdf = ESDF.build(scene, directory=cache)
        lib = build_library(scene, camera, esdf, directory=cache, **(library or {}))
        yaws = build_yaw_table(scene, camera, esdf, yaw_spacing, directory=cache)
        if len(lib) == 0:
            raise ValueError(f"scene {scene.name!r}: the viewpoint library is empty, expected poses that see "
                             "mapped facets (is the flight box too tight?)")
        return cls(scene=scene, camera=camera, esdf=esdf, library=lib, yaws=yaws, **settings)

    def trajectory(self, waypoints: np.ndarray) -> Trajectory:
        """The polynomial through ``waypoints`` (N, 4) [x, y, z, yaw] with this world's settings."""
        return Trajectory.through(waypoints, self.limits, self.coefficients, self.derivative, self.time_rule,
                                  enforce_limits=self.enforce_limits)

    def safe_trajectory(self, waypoints: np.ndarray, refinements: int = 4) -> Trajectory:
        """Like :meth:`trajectory`, but where the polynomial bulges into an obstacle between waypoints in
        line of sight, a midpoint is inserted in each colliding segment (up to ``refinements`` rounds) so
        it hugs the straight line there; the other segments keep their timing."""
        waypoints = np.asarray(waypoints, dtype=float)
        trajectory = self.trajectory(waypoints)
        for _ in range(refinements):
            times = np.arange(0.0, trajectory.duration, COLLISION_SPACING / self.limits.v_max)
            hits = times[self.esdf(trajectory.sample(times).position) < self.radius]
            if len(hits) == 0:
                break
            colliding = np.unique(np.searchsorted(trajectory.times, hits, side="right") - 1)
            waypoints = _with_midpoints(waypoints, colliding)
            trajectory = self.trajectory(waypoints)
        return trajectory

    def travel_time(self, start: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """(K,) rest-to-rest time from pose ``start`` (4,) to each of ``ends`` (K, 4) (the greedy's TIME)."""
        distances = np.linalg.norm(ends[:, :3] - start[:3], axis=1)
        yaw_changes = wrap_angle(ends[:, 3] - start[3])
        return segment_times(distances, self.limits, self.time_rule, yaw_changes=yaw_changes)

    def reachable(self, start: np.ndarray, max_range: float) -> np.ndarray:
        """(L,) bool: library poses in line of sight of ``start`` and within ``max_range`` m (§IV-D.4)."""
        positions = self.library.positions
        distances = np.linalg.norm(positions - start[:3], axis=1)
        near = (distances <= max_range) & (distances > 1e-6)  # not the pose itself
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


def next_measurement_offset(elapsed: float, period: float) -> float:
    """Seconds from ``elapsed`` to the next image of a clock that fires at 0, period, 2·period, ...

    Strictly after ``elapsed``: the image at ``elapsed`` itself was taken at the end of the last trajectory.
    """
    return period * (math.floor(elapsed / period + 1e-9) + 1) - elapsed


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

    def __init__(self, world: World, gmap: GaussianMap, elapsed: float, remaining: float,
                 collision_weight: float):
        self.world = world
        self.gain = InformationGain(gmap)
        self.first_image = next_measurement_offset(elapsed, world.camera.period)
        self.remaining = remaining
        self.collision_weight = collision_weight

    def images(self, trajectory: Trajectory) -> np.ndarray:
        """(M, 4) poses of the images taken along ``trajectory`` within the remaining budget."""
        times, poses = trajectory.measurement_poses(self.world.camera.frequency, self.first_image)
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
            collisions = int(np.count_nonzero(distances < self.world.radius))
            utility = gain / max(trajectory.duration, 1e-9) - self.collision_weight * collisions
            out.append(Evaluation(utility, gain, trajectory.duration, collisions, float(distances.min())))
        return out


class Planner(Protocol):
    """Plan the next trajectory from ``start`` (4,) given the map; never mutates ``gmap``."""

    name: str

    def plan(self, world: World, gmap: GaussianMap, start: np.ndarray, elapsed: float, remaining: float,
             rng: np.random.Generator) -> Trajectory: ...
