"""Random baseline (paper §V-A): each replan flies through N − 1 library viewpoints drawn at random,
each in line of sight of the previous one."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ipp.map import SurfaceMap
from ipp.planners.base import World, short_route_note, stranded
from ipp.trajectory import Trajectory

REVISIT_ATOL = 1e-6
"""m: a library pose this close to the UAV is the pose it is at (:func:`candidates`, ``revisit_current``)."""


def candidates(world: World, pose: np.ndarray, max_range: float, revisit_current: bool) -> np.ndarray:
    """Indices of the library poses a greedy or random step may pick next from ``pose`` (4,): those within
    ``max_range`` and in line of sight (:meth:`World.reachable`, which leaves out the pose itself), and with
    ``revisit_current`` also the library pose the UAV is at (the authors' rule: distance 0 is within range and in
    line of sight, so their random baseline re-picks its own pose ~1/13 of the time, a zero-length segment)."""
    eligible = world.reachable(pose, max_range)
    if revisit_current:
        eligible |= np.linalg.norm(world.library.positions - np.asarray(pose)[:3], axis=1) <= REVISIT_ATOL
    return np.flatnonzero(eligible)


@dataclass
class RandomPlanner:
    """Random planner: ``waypoints`` N including the start; candidates within ``max_range`` m and in line
    of sight of the previous waypoint, as for the ipp planner's greedy search, the pose it is at among them with
    ``revisit_current`` (:func:`candidates`). A route that cannot go on (no candidate from its last waypoint) is
    flown shorter, with one line of ``notes`` saying so."""

    waypoints: int = 4
    max_range: float = 16.0
    revisit_current: bool = False
    name: str = "random"
    notes: list[str] = field(default_factory=list, init=False, repr=False)  # the last plan's fallbacks

    def __post_init__(self):
        if self.waypoints < 2:
            raise ValueError(f"random planner: waypoints={self.waypoints!r}, expected at least 2 (start + 1)")
        if not self.max_range > 0:
            raise ValueError(f"random planner: max_range={self.max_range!r}, expected a positive number")

    def plan(self, world: World, gmap: SurfaceMap, start: np.ndarray, elapsed: float, remaining: float,
             rng: np.random.Generator) -> Trajectory:
        route, self.notes = [np.asarray(start, dtype=float)], []
        for _ in range(self.waypoints - 1):
            eligible = candidates(world, route[-1], self.max_range, self.revisit_current)
            if len(eligible) == 0:
                if len(route) < 2:
                    raise stranded("random", start, self.max_range)
                self.notes.append(short_route_note("random", route[-1], len(route), self.waypoints, self.max_range))
                break
            route.append(world.library.poses[rng.choice(eligible)])
        trajectory, note = world.safe_trajectory(np.array(route))
        self.notes += [note] if note else []
        return trajectory
