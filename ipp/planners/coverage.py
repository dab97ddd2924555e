"""Coverage baseline (paper §V-A): viewpoints that together see every observable facet, flown in one
sweep regardless of the map."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse.csgraph import shortest_path

from ipp.geometry import line_of_sight_many
from ipp.mapping import GaussianMap
from ipp.planners.base import World
from ipp.sensors import Views
from ipp.trajectory import Trajectory
from ipp.viewpoints import tank_lattice

ORDERS = ("auto", "spiral", "tour")
CANDIDATES = ("auto", "library")


def set_cover(views: Views, mapped: np.ndarray) -> tuple[np.ndarray, int]:
    """Greedy set cover of the ``mapped`` (F,) facets by the poses' ``views``: (chosen pose indices,
    mapped facets no pose sees). Each step takes the pose that sees the most still-uncovered mapped
    facets (ties: lowest index).
    """
    sets = [facets[mapped[facets]] for facets in views.split()]
    observable = np.zeros(len(mapped), dtype=bool)
    for facets in sets:
        observable[facets] = True
    uncovered, chosen = observable.copy(), []
    while uncovered.any():
        gains = np.array([np.count_nonzero(uncovered[facets]) for facets in sets])
        best = int(np.argmax(gains))
        chosen.append(best)
        uncovered[sets[best]] = False
    return np.array(chosen, dtype=np.int64), int(np.count_nonzero(mapped & ~observable))


def spiral_order(positions: np.ndarray, centre: np.ndarray, start: np.ndarray, band: float) -> np.ndarray:
    """Indices sweeping height bands of ``band`` m from the start's height outward, each band by azimuth
    about ``centre`` (2,), continuing round in one direction from where the last band ended."""
    bands = np.round((positions[:, 2] - start[2]) / band).astype(int)
    azimuth = np.arctan2(positions[:, 1] - centre[1], positions[:, 0] - centre[0])
    heading = np.arctan2(start[1] - centre[1], start[0] - centre[0])
    order = []
    for level in sorted(set(bands), key=lambda b: (abs(b), b)):
        members = np.flatnonzero(bands == level)
        ahead = (azimuth[members] - heading) % (2 * np.pi)
        members = members[np.argsort(ahead, kind="stable")]
        order.extend(members)
        heading = azimuth[members[-1]]
    return np.array(order, dtype=np.int64)


def tour_order(distances: np.ndarray) -> np.ndarray:
    """Open tour from node 0 over all nodes: nearest neighbour, then 2-opt until no move shortens it.

    ``distances`` (n, n) symmetric. Returns the visiting order of nodes 1..n−1 (node 0 is the start).
    """
    n = len(distances)
    tour, left = [0], set(range(1, n))
    while left:
        nearest = min(left, key=lambda j: (distances[tour[-1], j], j))
        tour.append(nearest)
        left.remove(nearest)
    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                a, b = tour[i - 1], tour[i]
                c, d = tour[j], tour[j + 1] if j + 1 < n else None
                before = distances[a, b] + (distances[c, d] if d is not None else 0.0)
                after = distances[a, c] + (distances[b, d] if d is not None else 0.0)
                if after < before - 1e-9:
                    tour[i:j + 1] = tour[i:j + 1][::-1]
                    improved = True
    return np.array(tour[1:], dtype=np.int64)


def sight_graph(world: World, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shortest collision-free polyline lengths (n, n) between ``poses`` (n, 4), through the other poses
    where two are not in line of sight, and the predecessor matrix to rebuild the paths."""
    positions = poses[:, :3]
    lengths = np.linalg.norm(positions[:, None] - positions[None], axis=2)
    visible = np.array([line_of_sight_many(world.esdf, p, positions, world.radius) for p in positions])
    visible = visible & visible.T
    graph = np.where(visible, lengths, 0.0)
    return shortest_path(graph, method="D", directed=False, return_predecessors=True)


def _path(predecessors: np.ndarray, a: int, b: int) -> list[int]:
    """Nodes after ``a`` up to and including ``b`` on the shortest path (empty if unreachable)."""
    path = [b]
    while path[-1] != a:
        previous = predecessors[a, path[-1]]
        if previous < 0:
            return []
        path.append(previous)
    return path[-2::-1]


@dataclass
class CoveragePlanner:
    """Coverage planner (paper §V-A): greedy set cover of candidate viewpoints, ordered as a ``spiral``
    sweep (height bands of ``band`` m, azimuth order) or a short ``tour`` (nearest neighbour + 2-opt on
    collision-free path lengths, for a general mesh), flown as one polynomial trajectory; if the budget
    outlasts the sweep it starts again from where it ended.

    ``candidates="auto"`` uses the scene's own sweep lattice where it has one (the tank: the authors' 8
    azimuths × heights 6/12/18/24 m, ``scene.info["coverage_lattice"]``) and the viewpoint library
    otherwise; ``"library"`` always the library. ``order="auto"`` takes the scene's preference
    (``scene.info["coverage_order"]``: the tank's is the spiral), else the tour."""

    order: str = "auto"
    band: float = 6.0
    candidates: str = "auto"
    name: str = "coverage"
    unobservable: int = field(default=0, init=False)
    notes: list[str] = field(default_factory=list, init=False, repr=False)  # the last plan's fallbacks

    def __post_init__(self):
        if self.order not in ORDERS:
            raise ValueError(f"coverage planner: order={self.order!r}, expected one of {', '.join(ORDERS)}")
        if self.candidates not in CANDIDATES:
            raise ValueError(f"coverage planner: candidates={self.candidates!r}, expected one of "
                             f"{', '.join(CANDIDATES)}")
        if not self.band > 0:
            raise ValueError(f"coverage planner: band={self.band!r}, expected a positive height in m")

    def viewpoints(self, world: World) -> tuple[np.ndarray, Views]:
        """Candidate poses (K, 4) with their views: the scene's sweep lattice or the library."""
        lattice = world.scene.info.get("coverage_lattice") if self.candidates == "auto" else None
        if lattice is None:
            return world.library.poses, world.library.views
        poses = world.with_best_yaw(tank_lattice(**lattice))
        return poses, world.camera.views(world.scene, poses)

    def route(self, world: World, start: np.ndarray) -> np.ndarray:
        """Waypoints (n, 4): the start, then the cover's viewpoints in sweep order, with collision-free
        detours through library poses where two consecutive ones are not in line of sight."""
        candidates, views = self.viewpoints(world)
        chosen, self.unobservable = set_cover(views, world.scene.mapped)
        # Graph nodes: 0 = the start, 1..K the candidates, then the library poses (for detours only).
        poses = np.vstack([start, candidates, world.library.poses])
        lengths, predecessors = sight_graph(world, poses)
        order = world.scene.info.get("coverage_order", "tour") if self.order == "auto" else self.order
        if order == "spiral":
            centre = world.scene.box.mean(axis=0)[:2]
            sequence = chosen[spiral_order(candidates[chosen, :3], centre, start, self.band)] + 1
        else:
            nodes = np.concatenate([[0], chosen + 1])
            sequence = nodes[tour_order(lengths[np.ix_(nodes, nodes)])]
        route, here = [0], 0
        for node in sequence:
            detour = _path(predecessors, here, int(node))
            if detour:  # unreachable viewpoints are skipped rather than flown into
                route.extend(detour)
                here = int(node)
        return poses[route]

    def plan(self, world: World, gmap: GaussianMap, start: np.ndarray, elapsed: float, remaining: float,
             rng: np.random.Generator) -> Trajectory:
        route = self.route(world, np.asarray(start, dtype=float))
        if len(route) < 2:
            raise RuntimeError(f"coverage planner: no viewpoint reachable from {np.round(start, 2)}")
        trajectory, note = world.safe_trajectory(route)
        self.notes = [note] if note else []
        return trajectory
