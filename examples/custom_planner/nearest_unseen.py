"""A user's own planner, outside the ipp package: fly to the nearest viewpoint that sees an unobserved facet.

``ipp sweep --plugins THIS_FOLDER planner=ipp,coverage,nearest`` runs it next to the built-ins (its config is
``planner/nearest.yaml`` beside this file). It follows the planner protocol of :mod:`ipp.plugins` (and
:class:`ipp.planners.base.Planner`): it reads the map and never writes it, draws only from the generator it is
given, and returns a trajectory made safe by the world's own flight check (:meth:`World.safe_trajectory`).

The rule, per replan from ``start`` (a frontier rule: no information gain, no optimisation):

1. A mapped facet counts as *unobserved* while its variance is above ``camera.noise_var(camera.max_range)``,
   what a single image from the camera's farthest range leaves (a facet imaged once is below it; Kalman
   update: posterior variance <= the measurement's noise variance).
2. Hop to the nearest library viewpoint reachable from the last waypoint (in line of sight, within
   ``max_range`` m: :meth:`World.reachable`) whose view holds at least ``min_unseen`` unobserved facets, ties
   within 1e-9 m broken by ``rng``; the facets it sees then count as observed for the rest of this route.
3. No such viewpoint in reach: a uniformly random reachable one (a counted note in ``notes``); none
   reachable at all: the route ends there (a note), or, from the start, the planner raises.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ipp import ties
from ipp.map import SurfaceMap
from ipp.planners.base import World, short_route_note, stranded
from ipp.trajectory import Trajectory


def unobserved(world: World, gmap: SurfaceMap) -> np.ndarray:
    """(F,) bool: mapped facets whose variance is still above one farthest-range image's noise variance."""
    camera = world.camera
    threshold = float(camera.noise_var(np.array([camera.max_range]))[0])
    return gmap.mapped & (np.asarray(gmap.variance) > threshold)


def unseen_counts(world: World, unseen: np.ndarray) -> np.ndarray:
    """(L,) number of ``unseen`` (F,) facets in the view of each library pose (its precomputed visibility)."""
    views = world.library.views
    owner = np.repeat(np.arange(len(views)), np.diff(views.indptr))  # the pose of each (pose, facet) entry
    return np.bincount(owner[unseen[views.facets]], minlength=len(views))


@dataclass
class NearestUnseenPlanner:
    """Nearest-unobserved-viewpoint planner: ``waypoints`` N including the start, hops within ``max_range`` m
    to the nearest library pose seeing at least ``min_unseen`` unobserved facets (module docstring)."""

    waypoints: int = 4
    max_range: float = 16.0
    min_unseen: int = 1
    name: str = "nearest"
    notes: list[str] = field(default_factory=list, init=False, repr=False)  # the last plan's fallbacks

    def __post_init__(self):
        if not (isinstance(self.waypoints, int) and self.waypoints >= 2):
            raise ValueError(f"nearest planner: waypoints={self.waypoints!r}, expected an integer >= 2 (start + 1)")
        if not self.max_range > 0:
            raise ValueError(f"nearest planner: max_range={self.max_range!r}, expected a positive distance in m")
        if not (isinstance(self.min_unseen, int) and self.min_unseen >= 1):
            raise ValueError(f"nearest planner: min_unseen={self.min_unseen!r}, expected an integer >= 1")

    def plan(self, world: World, gmap: SurfaceMap, start: np.ndarray, elapsed: float, remaining: float,
             rng: np.random.Generator) -> Trajectory:
        """The trajectory from ``start`` (4,) through up to ``waypoints - 1`` hops (module docstring, rule 1-3);
        ``elapsed`` and ``remaining`` (s) are not used: every hop is worth flying while budget is left."""
        unseen = unobserved(world, gmap).copy()  # our own copy: the map is read, never written
        route, self.notes = [np.asarray(start, dtype=float)], []
        for _ in range(self.waypoints - 1):
            here = route[-1]
            reachable = np.flatnonzero(world.reachable(here, self.max_range))
            if len(reachable) == 0:
                if len(route) < 2:
                    raise stranded(self.name, start, self.max_range)
                self.notes.append(short_route_note(self.name, here, len(route), self.waypoints, self.max_range))
                break
            useful = reachable[unseen_counts(world, unseen)[reachable] >= self.min_unseen]
            if len(useful):
                distances = np.linalg.norm(world.library.positions[useful] - here[:3], axis=1)
                nearest = useful[ties.at_most(distances, distances.min())]
                pick = int(rng.choice(nearest))
            else:
                self.notes.append(f"{self.name}: no viewpoint within max_range {self.max_range:g} m sees "
                                  f"{self.min_unseen} unobserved facets; a random reachable one")
                pick = int(rng.choice(reachable))
            unseen[world.library.views[pick][0]] = False
            route.append(world.library.poses[pick])
        trajectory, note = world.safe_trajectory(np.array(route))
        self.notes += [note] if note else []
        return trajectory
