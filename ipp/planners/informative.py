"""The paper's planner (§IV-D): sequential greedy viewpoint search (Alg. 1), then CMA-ES over the
free waypoints' positions, flying whichever of the two scores higher (``flown=best_seen``) or, as the authors'
code, CMA-ES's result always (``flown=last_generation``)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ipp import ties
from ipp.map import SurfaceMap
from ipp.planners.base import Evaluation, Objective, World, short_route_note, stranded
from ipp.planners.objective import ObjectiveRules, SwitchedObjective
from ipp.planners.random import candidates
from ipp.trajectory import Trajectory


def _pycma():
    """pycma, imported on first use: it imports matplotlib.pyplot and scipy.stats (about 1.5 s), which every process
    that only composes configs, analyses results or flies coverage and random would otherwise pay."""
    import cma

    return cma


GREEDY_TIMES = ("nfabian", "authors")
"""The greedy's TIME(c_prev, c) (Alg. 1): ``nfabian`` max(the world's rest-to-rest segment time, 1/f);
``authors`` max(d / v_max, 1/f), d the straight distance (the authors' code: max(d / v_max, 5 s))."""
FLOWN = ("best_seen", "last_generation")
"""Which plan a replan flies (``flown``): ``best_seen`` the best CMA-ES candidate ever evaluated if it beats the greedy
plan, else the greedy plan (ours); ``last_generation`` the best of CMA-ES's last generation, always, even below the
greedy plan (the authors' code: their cmaes.m's first output, ``xmin``, flown by ``mGP_cmaes_full_function``)."""


@dataclass
class PlanReport:
    """What the last replan did, for the records: objective of each stage and wall times (s)."""

    greedy: Evaluation | None = None
    optimized: Evaluation | None = None
    chosen: str = ""
    evaluations: int = 0
    greedy_s: float = 0.0
    cmaes_s: float = 0.0
    fallback: str = ""  # why CMA-ES was abandoned for the greedy plan (also a line of the planner's notes), else ""
    nonfinite: int = 0  # CMA-ES evaluations whose objective was NaN/inf (ranked last, never chosen)


@dataclass(frozen=True)
class Candidate:
    """A CMA-ES candidate: its waypoints (N, 4), the start first, and their score."""

    waypoints: np.ndarray
    evaluation: Evaluation


@dataclass
class InformativePlanner:
    """Informative path planning (paper §IV-D, Alg. 1 + continuous optimisation).

    Settings: ``waypoints`` N control waypoints including the start (paper: 4); ``max_range`` of the
    greedy's candidates (authors: 12 m in the Fig. 4 commit, 16 m later); ``greedy_time`` the greedy's TIME
    (:data:`GREEDY_TIMES`); CMA-ES ``iterations`` (45), ``sigma`` (5 m per axis),
    ``population`` (None: pycma's default, 10 for 9-D); ``optimize_yaw`` adds the waypoints' yaws to the
    search (else they come from the best-yaw library); ``collision_weight`` w_coll per colliding sample;
    ``optimize=False`` flies the greedy plan (ablation); ``revisit_current`` makes the pose the UAV is at a
    candidate of the greedy's steps (:func:`ipp.planners.random.candidates`); ``flown`` (:data:`FLOWN`) which plan a
    replan flies; the six ``objective_*`` settings the objective's rules
    (:class:`ipp.planners.objective.ObjectiveRules`: ours by default, each one the authors' on its own).
    """

    waypoints: int = 4
    max_range: float = 16.0
    iterations: int = 45
    sigma: float = 5.0
    population: int | None = None
    optimize_yaw: bool = False
    collision_weight: float = 100.0
    optimize: bool = True
    greedy_time: str = "nfabian"
    revisit_current: bool = False
    flown: str = "best_seen"
    objective_period_floor: bool = False
    objective_collision: str = "paper"
    objective_max_images: int | None = None
    objective_outside_box: str = "collision"
    objective_past_budget: str = "dropped"
    objective_gain_facets: str = "mapped"
    name: str = "ipp"
    report: PlanReport = field(default_factory=PlanReport, repr=False)
    notes: list[str] = field(default_factory=list, init=False, repr=False)  # the last plan's fallbacks

    def __post_init__(self):
        if self.waypoints < 2:
            raise ValueError(f"ipp planner: waypoints={self.waypoints!r}, expected at least 2 (start + 1)")
        for label in ("max_range", "sigma"):
            if not getattr(self, label) > 0:
                raise ValueError(f"ipp planner: {label}={getattr(self, label)!r}, expected a positive number")
        if self.greedy_time not in GREEDY_TIMES:
            raise ValueError(f"ipp planner: greedy_time={self.greedy_time!r}, expected one of "
                             f"{', '.join(GREEDY_TIMES)}")
        if self.flown not in FLOWN:
            raise ValueError(f"ipp planner: flown={self.flown!r}, expected one of {', '.join(FLOWN)}")
        if self.iterations < 0:
            raise ValueError(f"ipp planner: iterations={self.iterations!r}, expected >= 0")
        if self.population is not None and not self.population >= 2:  # 0 would silently mean pycma's default
            raise ValueError(f"ipp planner: population={self.population!r}, expected null or at least 2")
        _pycma()  # import it here, not inside the first replan: its time is not the planner's
        if not self.collision_weight >= 0:
            raise ValueError(f"ipp planner: collision_weight={self.collision_weight!r}, expected >= 0")
        self.rules = ObjectiveRules(**{name.removeprefix("objective_"): getattr(self, name)
                                       for name in ObjectiveRules.names()})

    # -- Alg. 1 ---------------------------------------------------------------------------------------

    def greedy(self, world: World, objective: Objective, start: np.ndarray) -> np.ndarray:
        """Alg. 1: waypoints (n, 4), the start first, each next one the library pose of highest
        ``I(c) / TIME(c_prev, c)`` in line of sight of the previous one and within ``max_range``.

        ``I(c)`` is the gain of all images chosen so far plus c's, minus that of those chosen so far, on
        the map at planning time: the batch update is order-free, so this equals the paper's gain on a
        map copy updated after each choice, without copying the F×F covariance. Scores within
        :data:`ipp.ties.SCORE_RTOL` of the best tie, and the tie goes to the lowest library index. A route that
        cannot go on (no library pose reachable from its last waypoint) is flown shorter, with one line of
        ``self.notes`` saying so.
        """
        library, views = world.library, world.library.views
        noise = world.camera.noise_var(views.distances)
        chosen_facets, chosen_noise = np.empty(0, np.int64), np.empty(0)
        base_gain, route = 0.0, [np.asarray(start, dtype=float)]
        gain_of = getattr(objective, "greedy_gain", objective.gain)  # objective_gain_facets: the greedy's own facets
        for _ in range(self.waypoints - 1):
            eligible = candidates(world, route[-1], self.max_range, self.revisit_current)
            if len(eligible) == 0:  # a shorter plan, counted (plan() raises if not even one waypoint is left)
                if len(route) > 1:
                    self.notes.append(short_route_note("ipp greedy", route[-1], len(route), self.waypoints,
                                                       self.max_range))
                break
            scores = np.empty(len(eligible))
            times = self.greedy_times(world, route[-1], library.poses[eligible])
            for k, c in enumerate(eligible):
                span = slice(views.indptr[c], views.indptr[c + 1])
                gain = gain_of(np.concatenate([chosen_facets, views.facets[span]]),
                                      np.concatenate([chosen_noise, noise[span]]))
                scores[k] = (gain - base_gain) / times[k]
            best = eligible[ties.argbest(scores)]  # gains of congruent views tie up to round-off: lowest index
            span = slice(views.indptr[best], views.indptr[best + 1])
            chosen_facets = np.concatenate([chosen_facets, views.facets[span]])
            chosen_noise = np.concatenate([chosen_noise, noise[span]])
            base_gain = gain_of(chosen_facets, chosen_noise)
            route.append(library.poses[best])
        return np.array(route)

    def greedy_times(self, world: World, start: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """(K,) Alg. 1's TIME from pose ``start`` (4,) to each of ``ends`` (K, 4), never below one camera
        period 1/f (a viewpoint reached sooner still waits for its image): ``greedy_time`` selects the
        world's segment-time rule (yaw included) or the authors' d / v_max."""
        if self.greedy_time == "authors":
            travel = np.linalg.norm(ends[:, :3] - start[:3], axis=1) / world.limits.v_max
        else:
            travel = world.travel_time(start, ends)
        return np.maximum(travel, world.camera.period)

    # -- continuous optimisation ----------------------------------------------------------------------

    def _decode(self, world: World, start: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Waypoints (N, 4) from the search vector: free positions (and yaws if optimised)."""
        width = 4 if self.optimize_yaw else 3
        free = np.asarray(x, dtype=float).reshape(-1, width)
        poses = free if self.optimize_yaw else world.with_best_yaw(free)
        return np.vstack([start, poses])

    def optimize_waypoints(self, world: World, objective: Objective, start: np.ndarray, initial: np.ndarray,
                           rng: np.random.Generator) -> tuple[Candidate, Candidate | None, int]:
        """CMA-ES (pycma ask/tell) maximising U over the free waypoints, started at ``initial`` (n, 4): the best
        candidate ever evaluated, the best of the last generation (None if none of it was finite) and the number
        of evaluations. Ties go to the earlier candidate.

        Randomness comes only from ``rng`` (pycma's ``randn`` option; with it pycma never touches
        ``np.random``'s global state); ``verbose=-9`` and ``verb_log=0`` keep it silent and off disk.

        Numerical guards: a candidate whose objective is NaN/inf is ranked last and never returned (counted
        in ``report.nonfinite``); a non-finite candidate, or no finite objective at all, raises
        ``FloatingPointError``, which :meth:`plan` turns into the greedy plan with ``report.fallback`` set.
        """
        width = 4 if self.optimize_yaw else 3
        lower, upper = world.esdf.box
        if self.optimize_yaw:
            lower, upper = np.append(lower, -np.pi), np.append(upper, np.pi)
        x0 = np.clip(initial[1:, :width], lower, upper).ravel()
        options = {
            "bounds": [np.tile(lower, len(initial) - 1).tolist(), np.tile(upper, len(initial) - 1).tolist()],
            "maxiter": self.iterations, "seed": np.nan, "randn": lambda *shape: rng.standard_normal(shape),
            "verbose": -9, "verb_log": 0, "verb_disp": 0, "tolfun": 0, "tolx": 0,
        }
        if self.population:
            options["popsize"] = self.population
        strategy = _pycma().CMAEvolutionStrategy(x0, self.sigma, options)
        best, last, evaluations = None, None, 0
        while not strategy.stop():
            batch = strategy.ask()
            if not np.all(np.isfinite(batch)):  # a degenerate search distribution: nothing left to trust
                raise FloatingPointError(f"CMA-ES proposed a non-finite candidate after {evaluations} evaluations")
            trajectories = [world.trajectory(self._decode(world, start, x)) for x in batch]
            scores, last = [], None
            for x, evaluation in zip(batch, objective.evaluate_many(trajectories), strict=True):
                evaluations += 1
                if not np.isfinite(evaluation.utility):
                    self.report.nonfinite += 1
                    scores.append(1e300)  # ranked last; never the answer
                    continue
                scores.append(-evaluation.utility)
                if last is None or ties.beats(evaluation.utility, last.evaluation.utility):
                    last = Candidate(self._decode(world, start, x), evaluation)
                if best is None or ties.beats(evaluation.utility, best.evaluation.utility):  # in evaluation order
                    best = Candidate(self._decode(world, start, x), evaluation)
            strategy.tell(batch, scores)
        if best is None:
            raise FloatingPointError(f"CMA-ES found no finite objective in {evaluations} evaluations")
        return best, last, evaluations

    def plan(self, world: World, gmap: SurfaceMap, start: np.ndarray, elapsed: float, remaining: float,
             rng: np.random.Generator) -> Trajectory:
        """Greedy waypoints (Alg. 1), made safe to fly (:meth:`World.safe_trajectory`), then CMA-ES. Flies the
        CMA-ES plan of ``flown`` (:data:`FLOWN`; ``best_seen`` only if it scores higher than the greedy plan) if it
        passes the flight check AND ends where line of sight can leave (a library viewpoint within ``max_range``
        and in line of sight of its end), else the greedy one. Every fallback (collision repair of the greedy plan
        when flown, CMA-ES abandoned) is one line of ``self.notes``."""
        started = time.perf_counter()
        start = np.asarray(start, dtype=float)
        objective = SwitchedObjective(world, gmap, elapsed, remaining, self.collision_weight, self.rules)
        self.report, self.notes = PlanReport(), []
        route = self.greedy(world, objective, start)
        if len(route) < 2:
            raise stranded("ipp", start, self.max_range)
        greedy_trajectory, repair = world.safe_trajectory(route)

        def greedy() -> Trajectory:  # a repair of the greedy plan is a fallback when that plan is flown
            if repair:
                self.notes.append(f"greedy plan: {repair}")
            return greedy_trajectory

        self.report.greedy = objective(greedy_trajectory)
        self.report.greedy_s = time.perf_counter() - started
        self.report.chosen = "greedy"
        if not self.optimize or self.iterations == 0:
            return greedy()
        try:
            best, last, count = self.optimize_waypoints(world, objective, start, route, rng)
        except (np.linalg.LinAlgError, FloatingPointError) as error:
            # Only the expected numerical failures: a failed Cholesky in the objective, NaN from CMA-ES. Any
            # other error (a shape bug's ValueError, ...) is a programming error and fails the trial.
            self._abandon(f"{type(error).__name__}: {error}")
            self.report.cmaes_s = time.perf_counter() - started - self.report.greedy_s
            return greedy()
        self.report.cmaes_s = time.perf_counter() - started - self.report.greedy_s
        self.report.evaluations = count
        if self.flown == "last_generation":
            if last is None:  # every candidate of the last generation was NaN/inf: nothing to fly
                self._abandon("no candidate of its last generation has a finite objective")
                return greedy()
            chosen = last
        else:
            greedy_utility = self.report.greedy.utility if np.isfinite(self.report.greedy.utility) else -np.inf
            if not ties.beats(best.evaluation.utility, greedy_utility):  # a tie up to round-off flies the greedy
                self.report.optimized = best.evaluation
                return greedy()
            chosen = best
        self.report.optimized = chosen.evaluation
        optimized = world.trajectory(chosen.waypoints)
        clearance = world.clearance(optimized)
        # scored at the objective's coarser samples, it may collide at the flight check's
        if not ties.at_least(clearance, world.radius):
            self._abandon(f"its plan fails the flight check (clearance {clearance:.2f} m < radius "
                          f"{world.radius:.2f} m)")
        elif not world.reachable(chosen.waypoints[-1], self.max_range).any():
            # CMA-ES moves the last waypoint too: to a box corner beyond max_range of the library, or to
            # within geometry.departure_clearance of an obstacle, where line of sight cannot leave
            self._abandon(f"its plan ends at {np.round(chosen.waypoints[-1, :3], 2)}, where no library viewpoint is "
                          f"within max_range {self.max_range:g} m and in line of sight (the next replan could "
                          "not leave it)")
        else:
            self.report.chosen = "cmaes"
            return optimized
        return greedy()

    def _abandon(self, why: str) -> None:
        """Record a CMA-ES fallback to the greedy plan (``report.fallback`` and one line of ``notes``)."""
        self.report.fallback = f"CMA-ES abandoned, flew the greedy plan: {why}"
        self.notes.append(self.report.fallback)
