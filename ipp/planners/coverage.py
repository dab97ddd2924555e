"""Coverage baseline (paper §V-A): viewpoints chosen once, regardless of the map, flown in one sweep.

Three viewpoint sets (``planner.viewpoints``), the first two drawn from the same library as the ipp
planner (``World.library``: the shell, or the ring with ``library=lattice``), so that any advantage of
ipp over coverage comes from adaptivity, not from seeing more:

- ``cover``: a greedy set cover of every mapped facet the library sees (:func:`set_cover`), toured;
- ``budgeted``: the ⌊B·f⌋ viewpoints (as many as the budget B has images at f Hz after the start's) that
  image the most mapped AREA (:func:`max_coverage`, greedy), toured;
- ``ring``: every pose of the scene's sweep ring ``scene.info["coverage_lattice"]`` (the tank: the
  authors' 32 poses, yaw facing the axis), in the authors' spiral order.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse.csgraph import shortest_path

from ipp import ties
from ipp.geometry import line_of_sight_many
from ipp.map import SurfaceMap
from ipp.planners.base import World, require_ring
from ipp.sensors import Views
from ipp.trajectory import Trajectory
from ipp.viewpoints import lattice_library

ORDERS = ("auto", "spiral", "tour")
VIEWPOINTS = ("cover", "budgeted", "ring")


def _mapped_sets(views: Views, mapped: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Each pose's mapped facets (list of index arrays) and the (F,) mask of mapped facets any pose sees."""
    sets = [np.unique(facets[mapped[facets]]) for facets in views.split()]
    observable = np.zeros(len(mapped), dtype=bool)
    for facets in sets:
        observable[facets] = True
    return sets, observable


def set_cover(views: Views, mapped: np.ndarray) -> tuple[np.ndarray, int]:
    """Greedy set cover of the ``mapped`` (F,) facets by the poses' ``views``: (chosen pose indices,
    mapped facets no pose sees). Each step takes the pose that sees the most still-uncovered mapped
    facets (ties: lowest index).
    """
    sets, observable = _mapped_sets(views, mapped)
    uncovered, chosen = observable.copy(), []
    while uncovered.any():
        gains = np.array([np.count_nonzero(uncovered[facets]) for facets in sets])
        best = int(np.argmax(gains))
        chosen.append(best)
        uncovered[sets[best]] = False
    return np.array(chosen, dtype=np.int64), int(np.count_nonzero(mapped & ~observable))


def max_coverage(views: Views, mapped: np.ndarray, areas: np.ndarray, count: int) -> np.ndarray:
    """Greedy weighted max-coverage: up to ``count`` pose indices whose views together see the largest
    mapped area (``areas`` (F,) m²). Each step takes the pose adding the most still-unseen mapped area, areas
    within :data:`ipp.ties.SCORE_RTOL` of the most counting as tied (ties: lowest index; on the symmetric tank
    congruent views add mathematically equal areas whose float sums differ in the last bits); it stops early
    once every mapped facet the poses can see is seen (more poses add nothing), so fewer than ``count`` come
    back only then. Greedy reaches at least (1 − 1/e) of the optimum (Nemhauser, Wolsey & Fisher 1978); exact
    on instances such as tests/test_coverage.py's.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise ValueError(f"max_coverage: count={count!r}, expected a non-negative integer")
    areas = np.asarray(areas, dtype=float)
    if areas.shape != mapped.shape or not (np.isfinite(areas).all() and (areas >= 0).all()):
        raise ValueError(f"max_coverage: areas of shape {areas.shape}, expected {mapped.shape} finite areas >= 0")
    sets, observable = _mapped_sets(views, mapped)
    unseen, chosen = np.where(observable, areas, 0.0), []
    while len(chosen) < count and unseen.any():
        gains = np.array([unseen[facets].sum() for facets in sets])
        best = ties.argbest(gains)
        if not gains[best] > 0:
            break  # only zero-area facets left: nothing more to image
        chosen.append(best)
        unseen[sets[best]] = 0.0
    return np.array(chosen, dtype=np.int64)


def unseen_by(views: Views, chosen: np.ndarray, mapped: np.ndarray) -> int:
    """Number of mapped facets that none of the poses ``chosen`` sees."""
    seen = np.zeros(len(mapped), dtype=bool)
    for pose in chosen:
        seen[views[int(pose)][0]] = True
    return int(np.count_nonzero(mapped & ~seen))


def spiral_order(positions: np.ndarray, centre: np.ndarray, start: np.ndarray, band: float) -> np.ndarray:
    """Indices (K,) of ``positions`` (K, 3) sweeping height bands of ``band`` m from the start's (3,) height
    outward, each band by increasing azimuth about ``centre`` (2,), starting at the start's azimuth and each
    next band at the azimuth where the last one ended (the authors' ring on the tank: 225° on the 6 m band
    first, the pose above the start).

    A pose at the heading's azimuth (within :data:`ipp.ties.ANGLE_ATOL`) comes first in its band, not last:
    (az − heading) mod 2π of a pose a few ulps behind the heading is 2π − ε.
    """
    bands = np.round((positions[:, 2] - start[2]) / band).astype(int)
    azimuth = np.arctan2(positions[:, 1] - centre[1], positions[:, 0] - centre[0])
    heading = np.arctan2(start[1] - centre[1], start[0] - centre[0])
    order = []
    for level in sorted(set(bands), key=lambda b: (abs(b), b)):
        members = np.flatnonzero(bands == level)
        ahead = (azimuth[members] - heading + ties.ANGLE_ATOL) % (2 * np.pi)
        members = members[np.argsort(ahead, kind="stable")]
        order.extend(members)
        heading = azimuth[members[-1]]
    return np.array(order, dtype=np.int64)


def tour_order(distances: np.ndarray) -> np.ndarray:
    """Open tour from node 0 over all nodes: nearest neighbour, then 2-opt until no move shortens it.

    ``distances`` (n, n) symmetric. Returns the visiting order of nodes 1..n−1 (node 0 is the start).
    """
    n = len(distances)
    tour, left = [0], list(range(1, n))  # ascending: ties within SCORE_RTOL go to the lowest node
    while left:
        nearest = left[ties.argleast(distances[tour[-1], left])]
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
                if after < before - ties.LENGTH_ATOL:  # round-off never counts as shorter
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
    """Coverage planner (paper §V-A): the ``viewpoints`` set (module docstring: ``cover``, ``budgeted``,
    ``ring``), ordered as a ``spiral`` sweep (height bands of ``band`` m from the start's height, azimuth
    order about the ring's axis or the box's centre) or a short ``tour`` (nearest neighbour + 2-opt on
    collision-free path lengths), flown as one polynomial trajectory with detours through library poses
    where two consecutive viewpoints are not in line of sight; if the budget outlasts the sweep it starts
    again from where it ended. ``order="auto"``: the spiral for ``ring`` (the authors'), else the tour.

    Default ``budgeted``: chosen as the lowest mean Tr(P) and RMSE over the budget of the three on the tank (120 s)
    and the airliner (240 s; it has no ring), 30 trials each (the sweeps: docs/design/baselines.md).

    ``budgeted`` needs the mission budget B: it is ``elapsed + remaining`` of :meth:`plan` (the same at
    every call; at the first, elapsed = 0 and B = remaining), so the set has ⌊B·f⌋ viewpoints (f the
    camera's frequency; fewer only if that many already see every mapped facet the library sees).

    ``unobservable`` (the records' ``unobservable_facets``): mapped facets the chosen viewpoints can never
    see (for ``cover``: those the whole library cannot see).
    """

    viewpoints: str = "budgeted"
    order: str = "auto"
    band: float = 6.0
    name: str = "coverage"
    unobservable: int = field(default=0, init=False)
    notes: list[str] = field(default_factory=list, init=False, repr=False)  # the last plan's fallbacks

    def __post_init__(self):
        if self.viewpoints not in VIEWPOINTS:
            raise ValueError(f"coverage planner: viewpoints={self.viewpoints!r}, expected one of "
                             f"{', '.join(VIEWPOINTS)}")
        if self.order not in ORDERS:
            raise ValueError(f"coverage planner: order={self.order!r}, expected one of {', '.join(ORDERS)}")
        if not self.band > 0:
            raise ValueError(f"coverage planner: band={self.band!r}, expected a positive height in m")

    def choose(self, world: World, budget: float) -> tuple[np.ndarray, np.ndarray]:
        """The viewpoint set of ``self.viewpoints`` for a mission of ``budget`` s: (poses (K, 4), the centre
        (2,) the spiral turns about). Sets ``self.unobservable``."""
        scene, centre = world.scene, world.scene.box.mean(axis=0)[:2]
        if self.viewpoints == "ring":
            require_ring(scene, "coverage_lattice", "planner.viewpoints=ring")
            ring = lattice_library(scene, world.camera, "coverage_lattice", world.esdf)
            chosen = np.arange(len(ring))
            self.unobservable = unseen_by(ring.views, chosen, scene.mapped)
            return ring.poses, np.asarray(scene.info["coverage_lattice"].get("center", centre), dtype=float)
        views = world.library.views
        if self.viewpoints == "cover":
            chosen, _ = set_cover(views, scene.mapped)
        else:
            if not (math.isfinite(budget) and budget > 0):
                raise ValueError(f"coverage planner: budget={budget!r} (elapsed + remaining), expected a positive "
                                 "flight time in s")
            count = int(math.floor(budget * world.camera.frequency + 1e-9))
            if count == 0:
                raise ValueError(f"coverage planner: viewpoints='budgeted' with budget={budget!r} s has no image "
                                 f"after the start's, expected a budget of at least 1/f = {world.camera.period:g} s")
            chosen = max_coverage(views, scene.mapped, scene.areas, count)
        self.unobservable = unseen_by(views, chosen, scene.mapped)
        return world.library.poses[chosen], centre

    def route(self, world: World, start: np.ndarray, budget: float = math.inf) -> np.ndarray:
        """Waypoints (n, 4): the start, then the chosen viewpoints in sweep order (:meth:`choose`), with
        collision-free detours through library poses where two consecutive ones are not in line of sight.
        ``budget`` (s) is the mission's, needed by ``budgeted`` only."""
        candidates, centre = self.choose(world, budget)
        # Graph nodes: 0 = the start, 1..K the viewpoints, then the library poses (for detours only).
        poses = np.vstack([start, candidates, world.library.poses])
        lengths, predecessors = sight_graph(world, poses)
        order = ("spiral" if self.viewpoints == "ring" else "tour") if self.order == "auto" else self.order
        if order == "spiral":
            sequence = spiral_order(candidates[:, :3], centre, start, self.band) + 1
        else:
            nodes = np.arange(len(candidates) + 1)
            sequence = nodes[tour_order(lengths[np.ix_(nodes, nodes)])]
        route, here = [0], 0
        skipped = 0
        for node in sequence:
            detour = _path(predecessors, here, int(node))
            if detour:  # unreachable viewpoints are skipped rather than flown into
                route.extend(detour)
                here = int(node)
            else:
                skipped += 1
        if skipped:
            self.notes.append(f"coverage: {skipped} of {len(sequence)} viewpoints unreachable from "
                              f"{np.round(start, 2).tolist()} without a collision, skipped")
        return poses[route]

    def plan(self, world: World, gmap: SurfaceMap, start: np.ndarray, elapsed: float, remaining: float,
             rng: np.random.Generator) -> Trajectory:
        self.notes = []
        route = self.route(world, np.asarray(start, dtype=float), elapsed + remaining)
        if len(route) < 2:
            raise RuntimeError(f"coverage planner: no viewpoint reachable from {np.round(start, 2)}")
        trajectory, note = world.safe_trajectory(route)
        self.notes += [note] if note else []
        return trajectory


# -- a fleet's coverage (ipp.fleet.FleetPolicy): the tour split among the UAVs ------------------------------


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
