"""A non-myopic online rival (issue 28 item 2): Monte Carlo tree search over the library graph.

ipp's greedy (Alg. 1) picks one viewpoint at a time by ``I(c) / TIME(c_prev, c)``; a step that sees much now but
leads where nothing is left to see wins it. This planner scores whole branches of ``horizon`` library viewpoints
instead, by the same quantities over the branch: the joint fast gain (paper Eq. 5, :func:`ipp.map.information_gain`)
of all the branch's images on the map as it is, per second of the branch's greedy TIME (the same clock and
trajectory model as ipp's greedy: :meth:`ipp.planners.informative.InformativePlanner.greedy_times`). It searches
them with UCT (upper confidence bounds on trees) and flies the first ``waypoints − 1`` viewpoints of the best
branch it scored, through the flight check (:meth:`ipp.planners.base.World.safe_trajectory`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ipp import ties
from ipp.map import SurfaceMap, information_gain
from ipp.planners.base import World, short_route_note, stranded
from ipp.planners.informative import GREEDY_TIMES, InformativePlanner
from ipp.planners.random import candidates
from ipp.trajectory import Trajectory

MIN_HORIZON = 3
"""Fewest library viewpoints a branch may look ahead (``horizon``): 1 is the greedy's one step."""
BUDGET_ATOL = 1e-9
"""s: an image whose arrival time is within this of the remaining budget is within it (as the objective's)."""


@dataclass
class Node:
    """A tree node: the branch's last library index ``pose`` (-1 for the root, the UAV's pose), its ``depth``
    (viewpoints after the root), ``children`` (library indices reachable from it, ascending; None until first
    visited), the expanded child nodes by library index, visits and total reward."""

    pose: int
    depth: int
    children: np.ndarray | None = None
    expanded: dict[int, Node] = field(default_factory=dict)
    visits: int = 0
    total: float = 0.0


@dataclass
class MCTSPlanner:
    """MCTS over the library graph (see the module docstring).

    Settings: ``waypoints`` N flown including the start (as ipp and random: 4); ``horizon`` H >= 3 library
    viewpoints per branch (H >= N − 1); ``rollouts`` per replan (each one selection, expansion, random rollout to
    depth H, and one joint gain); ``exploration`` the UCT constant c of ``Q̄ / R_max + c √(ln n_parent / n_child)``
    (rewards normalised by the best reward scored so far in the replan); ``max_range`` and ``revisit_current`` of a
    node's children (:func:`ipp.planners.random.candidates`, as the greedy's); ``greedy_time`` the TIME of a
    segment (:data:`ipp.planners.informative.GREEDY_TIMES`).

    A branch's reward: G(images at its viewpoints arriving within the remaining budget) / Σ TIME. Random choices
    (the untried child expanded, the rollout's children) come only from the ``rng`` given to :meth:`plan`; UCT's
    choice goes to the lowest library index within
    :data:`ipp.ties.SCORE_RTOL` (the best of tied branches: the lexicographically lowest indices). The map is read,
    never changed.
    """

    waypoints: int = 4
    horizon: int = 4
    rollouts: int = 300
    exploration: float = 0.7
    max_range: float = 16.0
    revisit_current: bool = False
    greedy_time: str = "nfabian"
    name: str = "mcts"
    notes: list[str] = field(default_factory=list, init=False, repr=False)  # the last plan's fallbacks
    report: dict = field(default_factory=dict, init=False, repr=False)  # the last plan's search statistics

    def __post_init__(self):
        if not isinstance(self.waypoints, int) or self.waypoints < 2:
            raise ValueError(f"mcts planner: waypoints={self.waypoints!r}, expected an integer >= 2 (start + 1)")
        if not isinstance(self.horizon, int) or self.horizon < max(MIN_HORIZON, self.waypoints - 1):
            raise ValueError(f"mcts planner: horizon={self.horizon!r}, expected an integer >= {MIN_HORIZON} and >= "
                             f"waypoints - 1 = {self.waypoints - 1}")
        if not isinstance(self.rollouts, int) or self.rollouts < 1:
            raise ValueError(f"mcts planner: rollouts={self.rollouts!r}, expected an integer >= 1")
        if not (math.isfinite(self.exploration) and self.exploration >= 0):
            raise ValueError(f"mcts planner: exploration={self.exploration!r}, expected a finite number >= 0")
        if not (math.isfinite(self.max_range) and self.max_range > 0):
            raise ValueError(f"mcts planner: max_range={self.max_range!r}, expected a positive number")
        if self.greedy_time not in GREEDY_TIMES:
            raise ValueError(f"mcts planner: greedy_time={self.greedy_time!r}, expected one of "
                             f"{', '.join(GREEDY_TIMES)}")
        self._graph: tuple[World | None, dict[int, np.ndarray]] = (None, {})

    # -- the library graph and the reward ---------------------------------------------------------------

    def children(self, world: World, start: np.ndarray, node: Node) -> np.ndarray:
        """(K,) ascending library indices a greedy step may pick from ``node`` (the root: from ``start`` (4,)).
        The graph of library poses depends on the world only, so it is kept across replans of the same world."""
        if node.pose < 0:
            return candidates(world, start, self.max_range, self.revisit_current)
        if self._graph[0] is not world:
            self._graph = (world, {})
        graph = self._graph[1]
        if node.pose not in graph:
            graph[node.pose] = candidates(world, world.library.poses[node.pose], self.max_range, self.revisit_current)
        return graph[node.pose]

    def branch_times(self, world: World, start: np.ndarray, branch: tuple[int, ...]) -> np.ndarray:
        """(len(branch),) greedy TIME of each segment of ``start`` (4,) → the branch's library poses, in order."""
        poses = np.vstack([start, world.library.poses[list(branch)]])
        # the greedy's own TIME (it reads only ``greedy_time``, which this planner has too): one home for it
        return np.array([InformativePlanner.greedy_times(self, world, poses[k], poses[k + 1:k + 2])[0]
                         for k in range(len(branch))])

    def reward(self, world: World, gain, start: np.ndarray, branch: tuple[int, ...], remaining: float) -> float:
        """The branch's joint gain per second: ``gain`` (the map's fast Eq. 5 form) of the images at the branch's
        library poses (their library views, one image each, as the greedy's) that arrive within ``remaining``,
        divided by the branch's total TIME."""
        if not branch:
            return 0.0
        times = self.branch_times(world, start, branch)
        arrived = ties.at_most(np.cumsum(times), remaining, BUDGET_ATOL)
        views = world.library.views
        spans = [slice(views.indptr[c], views.indptr[c + 1]) for c, on in zip(branch, arrived, strict=True) if on]
        if not spans:
            return 0.0
        facets = np.concatenate([views.facets[s] for s in spans])
        noise = world.camera.noise_var(np.concatenate([views.distances[s] for s in spans]))
        return float(gain(facets, noise)) / float(times.sum())

    # -- the search -------------------------------------------------------------------------------------

    def _select(self, node: Node, best: float) -> Node:
        """UCT's child of a fully expanded ``node``: the highest ``Q̄ / best + c √(ln n / n_child)``, ties to the
        lowest library index."""
        kids = [node.expanded[int(c)] for c in node.children]
        scale = best if best > 0 else 1.0
        log_n = math.log(node.visits)
        scores = [kid.total / kid.visits / scale + self.exploration * math.sqrt(log_n / kid.visits) for kid in kids]
        return kids[ties.argbest(scores)]

    def search(self, world: World, gmap: SurfaceMap, start: np.ndarray, remaining: float,
               rng: np.random.Generator) -> tuple[tuple[int, ...], float]:
        """``rollouts`` UCT iterations from ``start`` (4,): the best branch scored (library indices, up to
        ``horizon``; shorter where no viewpoint can follow) and its reward; of branches whose rewards tie within
        :data:`ipp.ties.SCORE_RTOL`, the one of lowest library indices (lexicographically)."""
        gain, root = information_gain(gmap), Node(-1, 0)
        root.children = self.children(world, start, root)
        scored: dict[tuple[int, ...], float] = {}
        best_branch, best = (), -math.inf
        for _ in range(self.rollouts):
            node, path, branch = root, [root], []
            while node.depth < self.horizon:  # selection and expansion
                if node.children is None:
                    node.children = self.children(world, start, node)
                if len(node.children) == 0:
                    break
                untried = [int(c) for c in node.children if int(c) not in node.expanded]
                if untried:
                    pick = untried[int(rng.integers(len(untried)))]
                    node.expanded[pick] = node = Node(pick, node.depth + 1)
                    path.append(node)
                    branch.append(pick)
                    break
                node = self._select(node, best)
                path.append(node)
                branch.append(node.pose)
            while len(branch) < self.horizon:  # the random rollout
                options = self.children(world, start, Node(branch[-1] if branch else -1, len(branch)))
                if len(options) == 0:
                    break
                branch.append(int(options[rng.integers(len(options))]))
            key = tuple(branch)
            if key not in scored:
                scored[key] = self.reward(world, gain, start, key, remaining)
            value = scored[key]
            if ties.beats(value, best) or (not ties.beats(best, value) and key < best_branch):
                best_branch, best = key, value  # tied within SCORE_RTOL: the lexicographically lowest indices
            for visited in path:
                visited.visits += 1
                visited.total += value
        self.report = {"rollouts": self.rollouts, "branches_scored": len(scored), "best_reward": best,
                       "root_children": len(root.children)}
        return best_branch, best

    def plan(self, world: World, gmap: SurfaceMap, start: np.ndarray, elapsed: float, remaining: float,
             rng: np.random.Generator) -> Trajectory:
        """The first ``waypoints − 1`` viewpoints of :meth:`search`'s best branch, made safe to fly; a route cut
        short (the branch ends sooner) and a collision repair are one line of ``notes`` each."""
        start, self.notes = np.array(start, dtype=float), []
        branch, _ = self.search(world, gmap, start, remaining, rng)
        if not branch:
            raise stranded("mcts", start, self.max_range)
        flown = branch[:self.waypoints - 1]
        route = np.vstack([start, world.library.poses[list(flown)]])
        if len(route) < self.waypoints:
            self.notes.append(short_route_note("mcts", route[-1], len(route), self.waypoints, self.max_range))
        trajectory, note = world.safe_trajectory(route)
        self.notes += [note] if note else []
        return trajectory
