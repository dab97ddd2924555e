"""Global planner (issue 28 item 1, ``planner=global``; ``global`` is a Python keyword, hence ``tour``): the whole
remaining budget planned before take-off, then flown without replanning (``replan_every=null``).

Two stages, over the same library, clock, flight check and trajectory model as the ipp planner (§IV-D):

1. **Orienteering by simulated annealing** (:class:`Orienteering`) over sequences of library viewpoints from the
   start, each in line of sight of the previous one within ``max_range`` (:meth:`World.reachable`), with the
   greedy's hop time TIME = max(rest-to-rest segment time, 1/f) (Alg. 1, ``greedy_time=nfabian``) and the arrival
   at the last viewpoint within the remaining budget. A sequence scores the fast trace gain (Eq. 5) of the library
   views of all its viewpoints together (the greedy's ``I(c)``, for the whole sequence at once). The anneal starts
   from the chained greedy (Alg. 1's step repeated until the budget is spent) and returns the best sequence it
   evaluated, so its score is never below the chained greedy's.
2. **CMA-ES over the whole trajectory** (pycma, :meth:`InformativePlanner.optimize_waypoints`): the free positions
   of every waypoint, scored by :class:`WholeObjective` (the images the mission's clock takes within the remaining
   budget, Eq. 5, the same :class:`Objective` as ipp's, not divided by the duration). It is flown if it beats the
   sequence's own trajectory, passes the flight check, lasts the budget and ends where a replan could leave;
   otherwise the sequence's trajectory is, with a counted note.

**When the offline plan is exact.** With fixed hyperparameters (``protocol=paper``, ``prior.learn=false``) the
posterior covariance after any set of images depends on the poses and their noise variances (a function of the
distance) only, never on the measured values (Eq. 4), so Tr(P) at every time of the mission is known before
take-off and the plan's predicted gain is the gain the flight realises. It is not exact under ``prior.learn=true``:
a refit of (σ_f², l) changes P by values measured in flight; without ``replan_every`` the planner never sees the refit
(the mission fits only before a replan) and flies the plan made on the initial prior; with ``replan_every`` it plans
the rest again on the refitted map. ``planners.ipp.objective_gain_facets=authors`` (the gain over facets of mean
>= 0) is a setting of the ipp planner only: this planner always scores the mapped facets, a value-independent
objective, so under that switch ipp's objective depends on the measurements and this one's does not.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np

from ipp import ties
from ipp.map import SurfaceMap, information_gain
from ipp.planners.base import Evaluation, Objective, World, short_route_note, stranded
from ipp.planners.informative import InformativePlanner
from ipp.trajectory import Trajectory

TIME_ATOL = 1e-9
"""s: an arrival this close past the remaining budget is within it (as :meth:`Objective.images`)."""
COOLING = 1e-3
"""The anneal's final temperature as a fraction of its first (geometric cooling over ``anneal_steps``)."""
MOVES = ("insert", "remove", "replace", "swap", "reverse")
"""The anneal's moves on a sequence, drawn uniformly (``reverse``: a stretch flown backwards, 2-opt); after each the
sequence is cut to the budget and its slack filled with random reachable viewpoints (:meth:`Orienteering.fill`)."""
ATTEMPTS = 20
"""Draws per anneal step before it skips the step (no feasible move, a sequence in line of sight, was drawn)."""


class WholeObjective(Objective):
    """The whole-mission score of a trajectory: the gain (Eq. 5) of the images the mission's clock takes within the
    remaining budget (:meth:`Objective.images`), minus ``penalty`` per colliding sample and once if the trajectory
    ends before the budget (it would need a replan). ``penalty`` = 2 Tr(P) over the mapped facets exceeds any gain,
    so fewer collisions, then lasting the budget, then the gain decide, in that order."""

    def __init__(self, world: World, gmap: SurfaceMap, elapsed: float, remaining: float):
        self.penalty = 2.0 * max(gmap.trace(), 1.0)
        super().__init__(world, gmap, elapsed, remaining, self.penalty)

    def evaluate_many(self, trajectories: list[Trajectory]) -> list[Evaluation]:
        out = []
        for trajectory, e in zip(trajectories, super().evaluate_many(trajectories), strict=True):
            short = trajectory.duration < self.remaining - TIME_ATOL
            out.append(Evaluation(e.gain - self.penalty * (e.collisions + short), e.gain, e.duration, e.collisions,
                                  e.clearance))
        return out


class Orienteering:
    """The discrete problem over the library's L viewpoints from ``start`` (4,) within ``remaining`` s.

    ``reach`` (L, L) and ``start_reach`` (L,): line of sight within ``max_range``; ``hop`` (L, L) and ``start_hop``
    (L,): the greedy's TIME (never below 1/f). A sequence is a list of library indices; its :meth:`score` is the
    fast gain of its viewpoints' library views (readings of a viewpoint seen twice count twice)."""

    def __init__(self, world: World, gmap: SurfaceMap, start: np.ndarray, remaining: float, max_range: float):
        library, period = world.library, world.camera.period
        self.gmap, self.gain, self.remaining = gmap, information_gain(gmap), remaining
        self.reach = np.array([world.reachable(pose, max_range) for pose in library.poses]).reshape(len(library), -1)
        self.start_reach = world.reachable(start, max_range)
        self.hop = np.array([np.maximum(world.travel_time(pose, library.poses), period) for pose in library.poses])
        self.start_hop = np.maximum(world.travel_time(start, library.poses), period)
        views = library.views
        noise = world.camera.noise_var(views.distances)
        self.views = [(views.facets[a:b], noise[a:b]) for a, b in pairwise(views.indptr)]
        self.evaluations = 0
        self._scores: dict[tuple, float] = {}

    def arrivals(self, sequence) -> np.ndarray:
        """(K,) arrival time at each viewpoint of ``sequence`` (K,) along its hops (s)."""
        if len(sequence) == 0:
            return np.empty(0)
        s = np.asarray(sequence)
        return np.cumsum(np.concatenate([[self.start_hop[s[0]]], self.hop[s[:-1], s[1:]]]))

    def connected(self, sequence) -> bool:
        """Whether each viewpoint of ``sequence`` is in line of sight and range of the previous (the start first)."""
        s = np.asarray(sequence, dtype=np.int64)
        return len(s) == 0 or bool(self.start_reach[s[0]] and self.reach[s[:-1], s[1:]].all())

    def within_budget(self, sequence) -> list[int]:
        """``sequence`` cut after its last viewpoint reached within the remaining budget."""
        arrivals = self.arrivals(sequence)
        return list(sequence[:int(np.count_nonzero(arrivals <= self.remaining + TIME_ATOL))])

    def readings(self, sequence) -> tuple[np.ndarray, np.ndarray]:
        """Facets (m,) and noise variances (m,) of the library views of ``sequence``'s viewpoints."""
        if len(sequence) == 0:
            return np.empty(0, np.int64), np.empty(0)
        return tuple(np.concatenate(part) for part in zip(*(self.views[c] for c in sequence), strict=True))

    def score(self, sequence) -> float:
        """Fast gain (Eq. 5) of the library views of ``sequence``'s viewpoints, all fused together (cached)."""
        key = tuple(int(c) for c in sequence)
        if key not in self._scores:
            self.evaluations += 1
            self._scores[key] = self.gain(*self.readings(key)) if key else 0.0
        return self._scores[key]

    def posterior(self, sequence) -> SurfaceMap:
        """A copy of the map with the library views of ``sequence`` fused (values 0: the covariance, all the gain
        reads, does not depend on them, Eq. 4)."""
        work = self.gmap.copy()
        facets, noise = self.readings(sequence)
        if len(facets):
            work.fuse(facets, np.zeros(len(facets)), noise)
        return work

    def step(self, sequence: list[int], budget: float, posterior: SurfaceMap) -> int | None:
        """Alg. 1's next viewpoint after ``sequence``: the reachable one of highest marginal gain / TIME whose
        arrival is within ``budget`` s (ties within :data:`ipp.ties.SCORE_RTOL` to the lowest index); None if none.
        The marginal gain of c is the fast gain of c's view on ``posterior`` (:meth:`posterior` of ``sequence``):
        the gain of the union minus that of ``sequence`` (the update is order-free), at one |V_c|-sized Cholesky."""
        last = sequence[-1] if sequence else None
        reach = self.start_reach if last is None else self.reach[last]
        hop = self.start_hop if last is None else self.hop[last]
        arrival = self.arrivals(sequence)[-1] if sequence else 0.0
        eligible = np.flatnonzero(reach & (arrival + hop <= budget + TIME_ATOL))
        if len(eligible) == 0:
            return None
        gain = posterior.information_gain()
        self.evaluations += len(eligible)
        return int(eligible[ties.argbest([gain(*self.views[c]) / hop[c] for c in eligible])])

    def chain(self, sequence: list[int], budget: float, lasting=None) -> list[int]:
        """``sequence`` with Alg. 1's steps appended while one arrives within ``budget`` s, or (``lasting``: a test
        of a sequence) until ``lasting(sequence)`` holds; each step fuses its view into one working copy."""
        sequence, posterior = list(sequence), None
        while not (lasting is not None and lasting(sequence)):
            posterior = self.posterior(sequence) if posterior is None else posterior
            nxt = self.step(sequence, budget, posterior)
            if nxt is None:
                break
            sequence.append(nxt)
            posterior.fuse(self.views[nxt][0], np.zeros(len(self.views[nxt][0])), self.views[nxt][1])
        return sequence

    def greedy(self) -> list[int]:
        """The chained greedy: Alg. 1's step repeated from the start until no viewpoint arrives within the budget."""
        return self.chain([], self.remaining)

    def neighbour(self, sequence: list[int], rng: np.random.Generator) -> list[int] | None:
        """A random feasible move of ``sequence`` (:data:`MOVES`), cut to the budget; None after :data:`ATTEMPTS`
        draws without one."""
        n = len(self.reach)
        for _ in range(ATTEMPTS):
            move, k = MOVES[rng.integers(len(MOVES))], len(sequence)
            new = list(sequence)
            if move == "insert":
                new.insert(int(rng.integers(k + 1)), int(rng.integers(n)))
            elif move == "remove" and k:
                del new[int(rng.integers(k))]
            elif move == "replace" and k:
                new[int(rng.integers(k))] = int(rng.integers(n))
            elif move == "swap" and k >= 2:
                i, j = rng.choice(k, 2, replace=False)
                new[i], new[j] = new[j], new[i]
            elif move == "reverse" and k >= 2:
                i, j = sorted(rng.choice(k + 1, 2, replace=False))
                new[i:j] = new[i:j][::-1]
            else:
                continue
            if new != sequence and self.connected(new):
                return self.fill(self.within_budget(new), rng)
        return None

    def fill(self, sequence: list[int], rng: np.random.Generator) -> list[int]:
        """``sequence`` with random viewpoints appended, each reachable from the last and arriving within the budget,
        until none does."""
        sequence = list(sequence)
        arrival = self.arrivals(sequence)[-1] if sequence else 0.0
        while True:
            last = sequence[-1] if sequence else None
            reach = self.start_reach if last is None else self.reach[last]
            hop = self.start_hop if last is None else self.hop[last]
            eligible = np.flatnonzero(reach & (arrival + hop <= self.remaining + TIME_ATOL))
            if len(eligible) == 0:
                return sequence
            sequence.append(int(rng.choice(eligible)))
            arrival += hop[sequence[-1]]

    def anneal(self, initial: list[int], steps: int, temperature: float, rng: np.random.Generator) -> list[int]:
        """Simulated annealing from ``initial`` for ``steps`` moves: a move of score change Δ is accepted if Δ >= 0
        or with probability exp(Δ / T), T falling geometrically from ``temperature`` × the initial score to
        :data:`COOLING` of that. Returns the best sequence evaluated (ties keep the earlier)."""
        current = best = list(initial)
        current_score = best_score = self.score(initial)
        first = temperature * max(current_score, ties.SCORE_FLOOR)
        for k in range(steps):
            new = self.neighbour(current, rng)
            if new is None:  # no feasible move drawn this step: the next step draws again
                continue
            score = self.score(new)
            t = first * COOLING ** (k / max(steps - 1, 1))
            delta = score - current_score
            if delta >= 0 or (t > 0 and rng.random() < math.exp(delta / t)):
                current, current_score = new, score
                if ties.beats(score, best_score):
                    best, best_score = new, score
        return best


@dataclass
class GlobalReport:
    """What the last plan did: the chained greedy's and the anneal's sequences (library indices) and scores, the
    CMA-ES evaluations, which plan was flown (``"tour"`` or ``"cmaes"``), and wall times (s)."""

    greedy: list[int] = field(default_factory=list)
    greedy_score: float = 0.0
    tour: list[int] = field(default_factory=list)
    tour_score: float = 0.0
    route: np.ndarray | None = None  # (N, 4) the waypoints of the tour's trajectory, the start first
    tour_evaluation: Evaluation | None = None
    optimized: Evaluation | None = None
    chosen: str = ""
    evaluations: int = 0
    search_s: float = 0.0
    cmaes_s: float = 0.0


@dataclass
class GlobalPlanner:
    """The global planner (see the module docstring).

    Settings: ``max_range`` (m) of the hops, as ipp's greedy; ``anneal_steps`` moves of the anneal (0: the chained
    greedy) and its ``temperature`` (a fraction of the chained greedy's score); CMA-ES ``iterations``, ``sigma`` (m
    per axis) and ``population`` (None: pycma's default) over the whole trajectory's free positions (yaws from the
    best-yaw table); ``optimize=False`` flies the tour's trajectory; ``replan_every`` None (never replan) or s of
    flight after which it plans the rest again (it flies the planned trajectory's waypoints up to the first reached
    at or after ``replan_every`` s, then replans from there).
    """

    max_range: float = 16.0
    anneal_steps: int = 100
    temperature: float = 0.01
    iterations: int = 20
    sigma: float = 1.5
    population: int | None = None
    optimize: bool = True
    replan_every: float | None = None
    name: str = "global"
    report: GlobalReport = field(default_factory=GlobalReport, repr=False)
    notes: list[str] = field(default_factory=list, init=False, repr=False)  # the last plan's fallbacks

    def __post_init__(self):
        def fail(setting, expected):
            raise ValueError(f"global planner: {setting}={getattr(self, setting)!r}, expected {expected}")

        for setting in ("max_range", "sigma"):
            if isinstance(getattr(self, setting), bool) or not getattr(self, setting) > 0:
                fail(setting, "a positive number")
        for setting in ("anneal_steps", "iterations"):
            value = getattr(self, setting)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                fail(setting, "an integer >= 0")
        if isinstance(self.temperature, bool) or not (math.isfinite(self.temperature) and self.temperature >= 0):
            fail("temperature", "a finite number >= 0")
        if self.replan_every is not None and (isinstance(self.replan_every, bool) or not self.replan_every > 0
                                              or not math.isfinite(self.replan_every)):
            fail("replan_every", "null (never replan) or a positive number of seconds")
        # the CMA-ES stage is ipp's: its checks of population and its pycma import
        self._cmaes = InformativePlanner(iterations=self.iterations, sigma=self.sigma, population=self.population)

    def plan(self, world: World, gmap: SurfaceMap, start: np.ndarray, elapsed: float, remaining: float,
             rng: np.random.Generator) -> Trajectory:
        """The tour (anneal from the chained greedy), extended until its trajectory lasts the budget, made safe,
        then CMA-ES over the whole trajectory; cut at ``replan_every`` if set. Every fallback is a line of notes."""
        started = time.perf_counter()
        start = np.asarray(start, dtype=float)
        self.report, self.notes = GlobalReport(), []
        objective = WholeObjective(world, gmap, elapsed, remaining)
        problem = Orienteering(world, gmap, start, remaining, self.max_range)
        report = self.report
        report.greedy = problem.greedy()
        report.greedy_score = problem.score(report.greedy)
        report.tour = problem.anneal(report.greedy, self.anneal_steps, self.temperature, rng)
        report.tour_score = problem.score(report.tour)
        route = self._lasting(world, problem, start, report.tour)
        report.route = route
        tour, repair = world.safe_trajectory(route)
        report.tour_evaluation = objective(tour)
        report.search_s = time.perf_counter() - started
        report.evaluations = problem.evaluations
        chosen = self._refined(world, objective, start, tour, rng) if self.optimize and self.iterations else None
        if chosen is None:
            report.chosen, chosen = "tour", tour
            self.notes += [f"tour: {repair}"] if repair else []
        report.cmaes_s = time.perf_counter() - started - report.search_s
        return self._cut(world, chosen)

    def _lasting(self, world: World, problem: Orienteering, start: np.ndarray, tour: list[int]) -> np.ndarray:
        """Waypoints (N, 4): the start and ``tour``'s viewpoints, with Alg. 1's steps (no budget limit) appended
        until the trajectory through them lasts the remaining budget (flown through, a route is faster than its
        TIMEs). A route that cannot go on is flown shorter, with a counted note; none at all raises."""
        def route_of(sequence):
            return np.vstack([start, world.library.poses[sequence]]) if sequence else start[None]

        def lasting(sequence):
            route = route_of(sequence)
            return len(route) >= 2 and world.trajectory(route).duration >= problem.remaining - TIME_ATOL

        sequence = problem.chain(tour, math.inf, lasting)
        route = route_of(sequence)
        if not lasting(sequence):
            if not sequence:
                raise stranded("global", start, self.max_range)
            self.notes.append(short_route_note("global", route[-1], len(route), len(route) + 1, self.max_range)
                              + f"; its trajectory ends before the remaining budget {problem.remaining:g} s")
        return route

    def _refined(self, world: World, objective: WholeObjective, start: np.ndarray, tour: Trajectory,
                 rng: np.random.Generator) -> Trajectory | None:
        """CMA-ES from ``tour``'s waypoints: its best candidate if it beats ``tour`` (:func:`ipp.ties.beats`) and
        passes the flight check and ends where a replan can leave, else None (a counted note when it beat the tour
        but cannot be flown)."""
        report = self.report
        try:
            best, _, evaluations = self._cmaes.optimize_waypoints(world, objective, start, tour.waypoints, rng)
        except FloatingPointError as error:
            self.notes.append(f"global: CMA-ES abandoned, flew the tour: {error}")
            return None
        report.evaluations += evaluations
        report.optimized = best.evaluation
        if not ties.beats(best.evaluation.utility, report.tour_evaluation.utility):
            return None
        optimized = world.trajectory(best.waypoints)
        clearance = world.clearance(optimized)
        if not ties.at_least(clearance, world.radius):
            why = f"its plan fails the flight check (clearance {clearance:.2f} m < radius {world.radius:.2f} m)"
        elif not world.reachable(best.waypoints[-1], self.max_range).any():
            why = (f"its plan ends at {np.round(best.waypoints[-1, :3], 2)}, where no library viewpoint is within "
                   f"max_range {self.max_range:g} m and in line of sight")
        else:
            report.chosen = "cmaes"
            return optimized
        self.notes.append(f"global: CMA-ES abandoned, flew the tour: {why}")
        return None

    def _cut(self, world: World, trajectory: Trajectory) -> Trajectory:
        """``trajectory``, or with ``replan_every`` set the trajectory through its waypoints up to the first one
        reached at or after ``replan_every`` s (made safe; a repair is a counted note)."""
        if self.replan_every is None:
            return trajectory
        reached = np.flatnonzero(trajectory.times >= self.replan_every - TIME_ATOL)
        if len(reached) == 0 or reached[0] == len(trajectory.times) - 1:
            return trajectory
        prefix, repair = world.safe_trajectory(trajectory.waypoints[:reached[0] + 1])
        self.notes += [f"replan_every prefix: {repair}"] if repair else []
        return prefix
