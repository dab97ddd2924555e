"""The objective's workload as the benchmarks meet it, and the sequential references the fast gain is timed
against: trajectories (random library routes, or the candidates CMA-ES scores in a real replan), their
views computed once, and the gain of those views by Eq. 4 or by this package's own update per image."""

from __future__ import annotations

import numpy as np


def routes(world, rng: np.random.Generator, count: int) -> list[np.ndarray]:
    """``count`` waypoint arrays (4, 4): the scene's start, then 3 distinct random library poses."""
    library = world.library.poses
    return [np.vstack([world.scene.start, library[rng.choice(len(library), 3, replace=False)]])
            for _ in range(count)]


def candidate_trajectories(world, gmap, start, count: int) -> list:
    """``count`` of the trajectories CMA-ES scores in one real replan from ``start`` (every k-th of its 450):
    the objective's workload as planning meets it. The replan's two stages run as ``InformativePlanner.plan``
    runs them (greedy route, then CMA-ES from it with the same generator) on an objective that keeps what it
    scores."""
    from ipp.planners import InformativePlanner, Objective

    class Recording(Objective):
        def __init__(self, *args):
            super().__init__(*args)
            self.seen: list = []

        def evaluate_many(self, trajectories):
            self.seen.extend(trajectories)
            return super().evaluate_many(trajectories)

    planner, start = InformativePlanner(), np.asarray(start, dtype=float)
    objective = Recording(world, gmap, 0.0, 120.0, planner.collision_weight)
    route = planner.greedy(world, objective, start)
    planner.optimize_waypoints(world, objective, start, route, np.random.default_rng(1))
    seen = objective.seen
    return seen[:: max(1, len(seen) // count)][:count]


def visibility(world, objective, paths) -> tuple[list, list]:
    """Views (CSR, one row per image) and noise variances of each trajectory's images: computed once, so the
    fast gain and the sequential references are timed on the algebra alone."""
    views = [world.camera.views(world.scene, objective.images(path)) for path in paths]
    return views, [world.camera.noise_var(v.distances) for v in views]


def eq4_gain(gmap, views, noise) -> float:
    """The authors' method written as the paper's Eq. 4: on a copy of P, one full covariance update
    ``P ← P − P Hᵀ (H P Hᵀ + R)⁻¹ H P`` per image with dense products; the drop of Tr over mapped facets.
    ``views`` (CSR, one row per image) and ``noise`` (variances) are precomputed, as for the fast gain."""
    import scipy.linalg as sla

    cov = gmap.cov.copy()
    for image in range(len(views.indptr) - 1):
        span = slice(views.indptr[image], views.indptr[image + 1])
        facets = views.facets[span]
        if len(facets):
            innovation = cov[np.ix_(facets, facets)] + np.diag(noise[span])
            cov -= cov[:, facets] @ sla.solve(innovation, cov[facets], assume_a="pos")
    return gmap.trace() - float(np.diagonal(cov)[gmap.mapped].sum())


def fused_gain(gmap, views, noise) -> float:
    """The same sequential method with this package's own update (``GaussianMap.fuse_covariance``: syrk on
    one triangle, mirrored) on a copy of the mean and covariance only."""
    from ipp.map import GaussianMap

    posterior = GaussianMap(gmap.mean, gmap.cov, gmap.mapped)
    for image in range(len(views.indptr) - 1):
        span = slice(views.indptr[image], views.indptr[image + 1])
        posterior.fuse_covariance(views.facets[span], noise[span])
    return gmap.trace() - posterior.trace()
