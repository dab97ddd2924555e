"""The ipp planner's objective under six switches: the paper's rules (ours, :class:`ipp.planners.base.Objective`)
or, one at a time, the authors' code's (hai-zhu/mGP_planner, ``planning/compute_objective_inspect.m``).

Each rule is a setting of the ipp planner, ``planners.ipp.objective_*`` (:class:`ObjectiveRules`):

- ``objective_period_floor``: the score is gain / T (false, ours) or gain / max(T, 1/f) (true, the authors'
  ``-gain / max(T, 5 s)``, minimised).
- ``objective_collision``: ``paper`` subtracts ``collision_weight`` (100) per trajectory sample 0.25 m apart whose
  clearance (mesh, ground and flight-box faces, trilinear) is below the UAV radius; ``authors`` subtracts 10 per
  sample 1 s apart (t = 0, 1, 2, ... s) whose nearest ESDF node, mesh only, is <= the radius, samples off the
  grid skipped (the authors' weight 10 is part of their rule: ``collision_weight`` weighs the paper rule only).
- ``objective_max_images``: null, or a trajectory taking more images than this scores the worst score
  :data:`WORST` (the authors: 10, ``obj = Inf``; here a finite worst score, so it is ranked last like theirs and
  is not a non-finite fallback).
- ``objective_outside_box``: ``collision`` (ours: leaving the box is a collision, its faces are obstacles of the
  clearance) or ``score_100``: a trajectory with an image outside the flight box scores −100 whatever else it
  does (the authors' ``obj = 100``, returned before the gain and in place of the collision term).
- ``objective_past_budget``: images after the remaining budget are ``dropped`` (ours) or ``counted`` (authors).
- ``objective_gain_facets``: the gain is over the ``mapped`` facets (ours, greedy and CMA-ES alike) or, ``authors``,
  the CMA-ES objective's over the facets whose current mean is >= 0 (their ``use_threshold``, ``lower_threshold =
  0``), the greedy's over all facets (their ``find_next_best_latticepoint`` uses ``trace(P)``). Dense map only.

The authors check the image count first, then the box, then score: so does :meth:`SwitchedObjective.evaluate_many`.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass, fields

import numpy as np

from ipp import ties
from ipp.map import GaussianMap, SurfaceMap
from ipp.planners.base import COLLISION_SPACING, Evaluation, Objective, World
from ipp.trajectory import Trajectory

WORST = -1e300
"""The worst finite utility: a trajectory over ``objective_max_images`` (ranked below every other candidate)."""
OUTSIDE_BOX_UTILITY = -100.0
"""``objective_outside_box=score_100``: the utility of a trajectory with an image outside the box (their obj = 100)."""
AUTHORS_COLLISION_WEIGHT = 10.0
"""``objective_collision=authors``: the authors' penalty per colliding sample."""
AUTHORS_COLLISION_PERIOD = 1.0
"""s between the samples of ``objective_collision=authors`` (their ``coll_check_frequency = 1.0``, a period)."""
CHOICES = {"collision": ("paper", "authors"), "outside_box": ("collision", "score_100"),
           "past_budget": ("dropped", "counted"), "gain_facets": ("mapped", "authors")}
"""The values of each string rule (its setting is ``objective_<rule>``)."""


@dataclass(frozen=True)
class ObjectiveRules:
    """The six ``objective_*`` settings of the ipp planner (see the module docstring); the defaults are ours."""

    period_floor: bool = False
    collision: str = "paper"
    max_images: int | None = None
    outside_box: str = "collision"
    past_budget: str = "dropped"
    gain_facets: str = "mapped"

    def __post_init__(self):
        for rule, choices in CHOICES.items():
            if getattr(self, rule) not in choices:
                raise ValueError(f"ipp planner: objective_{rule}={getattr(self, rule)!r}, expected one of "
                                 f"{', '.join(choices)}")
        if not isinstance(self.period_floor, bool):
            raise ValueError(f"ipp planner: objective_period_floor={self.period_floor!r}, expected true or false")
        if self.max_images is not None and (isinstance(self.max_images, bool) or not self.max_images >= 1):
            raise ValueError(f"ipp planner: objective_max_images={self.max_images!r}, expected null or a "
                             "positive integer")

    @property
    def ours(self) -> bool:
        """Every rule at the paper's (ipp's) value."""
        return astuple(self) == astuple(ObjectiveRules())

    @classmethod
    def names(cls) -> list[str]:
        """The planner settings, ``objective_<rule>``, in field order."""
        return [f"objective_{spec.name}" for spec in fields(cls)]


def facet_gain(gmap: SurfaceMap, facets: np.ndarray, setting: str):
    """The fast information gain (Eq. 5) of ``gmap`` summed over the facets of the mask ``facets`` (F,) instead of
    its mapped ones: a map over the same mean and covariance with that mask. The dense backend only (``setting``
    names the switch in the error)."""
    if not isinstance(gmap, GaussianMap):
        raise ValueError(f"{setting}: the gain over other facets than the mapped ones needs map=dense (the F×F "
                         f"covariance), got a {type(gmap).__name__}")
    return GaussianMap(gmap.mean, gmap.cov, mapped=facets).information_gain()


class SwitchedObjective(Objective):
    """:class:`Objective` with :class:`ObjectiveRules`: with every rule ours it is that objective exactly (the same
    code); ``greedy_gain`` is the gain the greedy search scores candidates with (Alg. 1)."""

    def __init__(self, world: World, gmap: SurfaceMap, elapsed: float, remaining: float, collision_weight: float,
                 rules: ObjectiveRules):
        super().__init__(world, gmap, elapsed, remaining, collision_weight)
        self.rules = rules
        self.greedy_gain = self.gain
        if rules.gain_facets == "authors":
            setting = "planners.ipp.objective_gain_facets=authors"
            self.gain = facet_gain(gmap, np.asarray(gmap.mean) >= 0, setting)
            self.greedy_gain = facet_gain(gmap, np.ones(len(gmap.mean), dtype=bool), setting)

    def images(self, trajectory: Trajectory) -> np.ndarray:
        """(M, 4) image poses along ``trajectory``: within the remaining budget, or all with ``past_budget=counted``."""
        if self.rules.past_budget == "dropped":
            return super().images(trajectory)
        return self.world.imaging.images(trajectory, self.world.camera.frequency, self.first_image,
                                         self.world.yaws)[1]

    def evaluate_many(self, trajectories: list[Trajectory]) -> list[Evaluation]:
        """Score each trajectory under the rules (one visibility query for all, as :meth:`Objective.evaluate_many`)."""
        if self.rules.ours:
            return super().evaluate_many(trajectories)
        poses = [self.images(trajectory) for trajectory in trajectories]
        gains = self._informations(poses)
        lower, upper = self.world.esdf.box
        floor = self.world.camera.period if self.rules.period_floor else 1e-9
        out = []
        for trajectory, images, gain in zip(trajectories, poses, gains, strict=True):
            collisions, weight, clearance = self.collisions(trajectory)
            if self.rules.max_images is not None and len(images) > self.rules.max_images:
                utility = WORST
            elif self.rules.outside_box == "score_100" and np.any((images[:, :3] < lower) | (images[:, :3] > upper)):
                utility = OUTSIDE_BOX_UTILITY
            else:
                utility = gain / max(trajectory.duration, floor) - weight * collisions
            out.append(Evaluation(utility, gain, trajectory.duration, collisions, clearance))
        return out

    def collisions(self, trajectory: Trajectory) -> tuple[int, float, float]:
        """(colliding samples, penalty per sample, smallest clearance sampled) of ``trajectory`` by the collision
        rule; ``authors``: the smallest on-grid node value (inf if every sample is off the grid)."""
        if self.rules.collision == "paper":
            distances = self.world.esdf(trajectory.dense_positions(spacing=COLLISION_SPACING))
            return (int(np.count_nonzero(~ties.at_least(distances, self.world.radius))), self.collision_weight,
                    float(distances.min()))
        values = mesh_node_values(self.world.esdf, authors_collision_samples(trajectory))
        hits = int(np.count_nonzero(values <= self.world.radius + ties.LENGTH_ATOL))
        return hits, AUTHORS_COLLISION_WEIGHT, float(values.min(initial=np.inf))


def authors_collision_samples(trajectory: Trajectory) -> np.ndarray:
    """(K, 3) positions at t = 0, 1, 2, ... s up to the duration (their ``sample_trajectory(trajectory, 1.0)``)."""
    count = int(np.floor(trajectory.duration / AUTHORS_COLLISION_PERIOD + 1e-9)) + 1
    return trajectory.evaluate(AUTHORS_COLLISION_PERIOD * np.arange(count))[:, :3]


def mesh_node_values(esdf, points: np.ndarray) -> np.ndarray:
    """(K',) the mesh-only ESDF at the node nearest each of ``points`` (K, 3), for the points whose nearest node is
    on the grid (the others are skipped, as the authors skip an index outside their grid)."""
    index = np.rint((np.asarray(points, dtype=float) - esdf.origin) / esdf.resolution).astype(np.int64)
    inside = np.all((index >= 0) & (index < np.array(esdf.values.shape)), axis=1)
    i, j, k = index[inside].T
    return esdf.values[i, j, k].astype(float)
