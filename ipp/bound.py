"""A certified lower bound on Tr(P) after n images from a candidate pose set S (issue 28, item 3).

The convex relaxation of A-optimal design: over weights w (L,) on L candidate images,

    minimise f(w) = tr(M (K⁻¹ + Σᵢ wᵢ Aᵢ)⁻¹)   subject to wᵢ ≥ 0, Σᵢ wᵢ ≤ n,

K the prior covariance (F, F), M the diagonal mask of the facets Tr(P) counts (``metrics.trace``), Aᵢ the
information of one image from pose i. An image reads single facets with independent noise (paper Eq. 3–4,
:meth:`ipp.sensors.Camera.noise_var`), so Σᵢ wᵢ Aᵢ = diag(d(w)) with d_f = Σᵢ wᵢ / σ²_{i,f}. Any n images from
S (a pose may repeat, as planners do) are an integer w with Σ w = n, so the relaxation's optimum f* is at most
the Tr(P) any planner reaches with n images from S, whatever its travel. Planners image off S (the start pose,
images in transit, CMA-ES-refined poses): their Tr(P) / bound is relative to S and can fall below 1.

K⁻¹ is never formed (the repaired mGP prior is ill-conditioned). Covariance form, V the facets some candidate
sees, s = √d on V: ``P = K − Gᵀ G`` with ``G = L⁻¹ diag(s) K_V:`` and ``L Lᵀ = I + diag(s) K_VV diag(s)``
(eigenvalues ≥ 1: a safe Cholesky). Gradient: ∂f/∂d_f = −(P M P)_ff, so ∂f/∂wᵢ = −Σ_f (P M P)_ff / σ²_{i,f}.

Solver: pairwise Frank–Wolfe (Lacoste-Julien & Jaggi 2015) on {w ≥ 0, Σ w = n} (f is non-increasing in every
wᵢ, so an optimum lies on that face), with an exact line search in closed form (:func:`_line_search`) and
rank-m updates of the rows and columns of P it reads, refreshed from the covariance form every ``refresh`` steps
and always before the certificate. Certificate: the Frank–Wolfe duality gap over the whole polytope
{w ≥ 0, Σ w ≤ n} (vertices 0 and n·eᵢ), ``gap = ∇f(w)ᵀ(w − s)`` with s the best vertex, bounds f(w) − f*;
the reported bound is ``f(w) − gap − ROUNDOFF_RTOL·f(w)`` (never the primal alone; the last term an allowance
for round-off).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.linalg.lapack import dpstrf
from threadpoolctl import threadpool_limits

GAP_RTOL = 2e-3
"""Stop when the duality gap is at most this fraction of f(w): the bound is then within 0.2 % of the primal."""
ROUNDOFF_RTOL = 1e-9
"""The bound also subtracts this fraction of f(w): an allowance for the round-off of f(w) in the covariance form
(~1e-13 relative on the tank; the Cholesky factor's condition number is at most 1 + max d · ‖K‖)."""
MAX_ITERATIONS = 3000
REFRESH = 25
"""Pairwise steps between recomputations of P's rows and columns from the covariance form (drift control)."""


@dataclass(frozen=True)
class Candidates:
    """L candidate images: ``precision`` (L, F) sparse CSR, entry (i, f) = 1 / σ²_{i,f} of facet f read from
    pose i (zero where not seen); ``poses`` (L, 4) ``[x, y, z, yaw]``; ``name`` what the set is."""

    precision: sp.csr_matrix
    poses: np.ndarray
    name: str


def candidates_from_views(views, noise_var, poses, name: str) -> Candidates:
    """:class:`Candidates` of the poses (L, 4) with visibility ``views`` (:class:`ipp.sensors.Views`) and the
    noise model ``noise_var(distances) -> variances`` (:meth:`ipp.sensors.Camera.noise_var`)."""
    variances = np.asarray(noise_var(views.distances), dtype=np.float64)
    precision = sp.csr_matrix((1.0 / variances, views.facets, views.indptr), shape=(len(views), views.n_facets))
    precision.sum_duplicates()
    return Candidates(precision=precision, poses=np.asarray(poses, dtype=np.float64).reshape(-1, 4), name=name)


@dataclass(frozen=True)
class Bound:
    """A solved relaxation: ``bound`` = ``primal`` − ``gap`` − round-off allowance ≤ f* ≤ Tr(P) of any n images
    from the candidates.

    ``weights`` (L,) the design w, ``iterations`` pairwise steps, ``seconds`` wall time, ``drift`` the largest
    change of f(w) a refresh found (round-off of the rank-m updates), ``converged`` gap ≤ ``gap_rtol``·primal."""

    n: int
    primal: float
    gap: float
    bound: float
    weights: np.ndarray
    iterations: int
    seconds: float
    drift: float
    converged: bool
    gap_rtol: float


class _State:
    """P(w) where the solver reads it: ``cols`` (|R|, |V|) = P_{R,V} with R = mapped ∪ V (facet order), and
    ``diag`` (|M|,) = diag(P) on the mapped facets; ``rows_m`` the positions of M in R, ``cols_in_r`` of V in R."""

    def __init__(self, prior_cov: np.ndarray, mask: np.ndarray, seen: np.ndarray):
        self.K = prior_cov
        self.R = np.flatnonzero(mask | seen)
        self.V = np.flatnonzero(seen)
        self.rows_m = np.flatnonzero(mask[self.R])
        self.cols_in_r = np.searchsorted(self.R, self.V)
        self.K_diag_m = np.diagonal(prior_cov)[self.R[self.rows_m]].copy()

    def refresh(self, d: np.ndarray) -> None:
        """Covariance form at information d (|V|,) ≥ 0: P = K − GᵀG, G = L⁻¹ diag(s) K_{V,R}, s = √d."""
        s = np.sqrt(d)
        K_vr = self.K[np.ix_(self.V, self.R)]
        inner = s[:, None] * K_vr[:, self.cols_in_r] * s[None, :]
        inner[np.diag_indices_from(inner)] += 1.0
        factor = sla.cholesky(inner, lower=True, check_finite=False)
        G = sla.solve_triangular(factor, s[:, None] * K_vr, lower=True, check_finite=False)  # (|V|, |R|)
        self.cols = K_vr.T - G.T @ G[:, self.cols_in_r]
        self.diag = self.K_diag_m - np.einsum("ij,ij->j", G[:, self.rows_m], G[:, self.rows_m])

    @property
    def value(self) -> float:
        return float(self.diag.sum())

    def facet_gradient(self) -> np.ndarray:
        """(|V|,) ∂f/∂d_f = −(P M P)_ff."""
        block = self.cols[self.rows_m]
        return -np.einsum("ij,ij->j", block, block)


def _line_search(P_uu: np.ndarray, Q_uu: np.ndarray, delta: np.ndarray, gamma_max: float) -> tuple[float, np.ndarray]:
    """Exact minimiser γ ∈ [0, γ_max] of φ(γ) = tr(M P(γ)), P(γ) = (P⁻¹ + γ E Δ Eᵀ)⁻¹ (a pairwise step moving
    weight γ: Δ = diag(``delta``) (m,) on facets U), and T(γ) = (I + γ Δ P_UU)⁻¹ Δ (m, m), P(γ) = P − γ P_:U T P_U:.

    With P_UU = R Rᵀ (:func:`_psd_factor`) and Rᵀ Δ R = W Λ Wᵀ, h_k = (Wᵀ Rᵀ Δ Q Δ R W)_kk
    (Q = (P M P)_UU): φ(γ) = φ(0) − γ tr(Δ Q) + γ² Σ_k h_k / (1 + γ λ_k), convex, its derivative
    −tr(ΔQ) + Σ_k h_k γ(2 + γλ_k)/(1 + γλ_k)² found by bisection (60 halvings)."""
    R = _psd_factor(P_uu)
    S = R.T @ (delta[:, None] * R)
    lam, W = np.linalg.eigh(0.5 * (S + S.T))
    DRW = (delta[:, None] * R) @ W  # Δ R W (m, m)
    h = np.einsum("ik,ik->k", DRW, Q_uu @ DRW)
    linear = float(delta @ np.diagonal(Q_uu))

    def slope(g: float) -> float:
        return -linear + float(np.sum(h * g * (2 + g * lam) / (1 + g * lam) ** 2))

    lo, hi = 0.0, gamma_max
    if slope(hi) <= 0:
        gamma = hi
    else:
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if slope(mid) <= 0 else (lo, mid)
        gamma = 0.5 * (lo + hi)
    T = delta[:, None] * np.eye(len(delta)) - gamma * DRW @ (DRW.T / (1 + gamma * lam)[:, None])
    return gamma, T


def _psd_factor(matrix: np.ndarray) -> np.ndarray:
    """R (m, r) with R Rᵀ = ``matrix`` (m, m) symmetric PSD, by LAPACK's pivoted Cholesky (dpstrf), stopped at
    the numerical rank (pivots below m·eps·max diagonal): a posterior block of the repaired mGP prior may be
    singular to round-off, where a plain Cholesky fails; a third of an eigendecomposition's cost."""
    factor, piv, rank, info = dpstrf(matrix, lower=1, tol=-1.0)
    if info < 0:
        raise ValueError(f"bound: pivoted Cholesky failed (info={info}), expected a symmetric PSD block of P")
    R = np.zeros((len(matrix), rank))
    R[piv - 1] = np.tril(factor)[:, :rank]  # row k of the factor is facet piv[k] - 1
    return R


def check_problem(prior_cov, mask, candidates: Candidates, n) -> int:
    """Validate (one-line ValueError naming the bad value); returns n as int."""
    cov = np.asarray(prior_cov)
    if cov.ndim != 2 or cov.shape[0] != cov.shape[1]:
        raise ValueError(f"bound: prior covariance of shape {cov.shape}, expected (F, F)")
    F = len(cov)
    if np.shape(mask) != (F,):
        raise ValueError(f"bound: mask of shape {np.shape(mask)}, expected ({F},) one bool per facet")
    if candidates.precision.shape[1] != F or candidates.precision.shape[0] == 0:
        raise ValueError(f"bound: candidates' precision of shape {candidates.precision.shape}, expected (L >= 1, {F})")
    if candidates.precision.nnz and not (np.all(np.isfinite(candidates.precision.data))
                                         and candidates.precision.data.min() > 0):
        raise ValueError("bound: candidate precisions must be positive and finite, expected 1 / noise variance")
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"bound: n={n!r}, expected a whole number of images >= 1")
    if not np.any(mask):
        raise ValueError("bound: mask selects no facet, expected at least one facet counted in Tr(P)")
    return int(n)


def solve(prior_cov: np.ndarray, mask: np.ndarray, candidates: Candidates, n: int, gap_rtol: float = GAP_RTOL,
          max_iterations: int = MAX_ITERATIONS, refresh: int = REFRESH) -> Bound:
    """The certified bound (module docstring) for n images from ``candidates``; ``prior_cov`` (F, F) K,
    ``mask`` (F,) bool the facets of Tr(P). Stops at gap ≤ ``gap_rtol``·f(w) or after ``max_iterations``
    pairwise steps (``converged`` False: the bound still holds, with the larger gap)."""
    n = check_problem(prior_cov, mask, candidates, n)
    if not 0 < gap_rtol < 1:
        raise ValueError(f"bound: gap_rtol={gap_rtol!r}, expected a fraction in (0, 1)")
    started = time.perf_counter()
    mask = np.asarray(mask, dtype=bool)
    A = candidates.precision.tocsc()
    seen = np.asarray(A.getnnz(axis=0) > 0)
    state = _State(np.asarray(prior_cov, dtype=np.float64), mask, seen)
    A = A[:, state.V].tocsr()  # (L, |V|)
    L = A.shape[0]
    w = np.zeros(L)
    state.refresh(np.zeros(len(state.V)))
    w[int(np.argmin(A @ state.facet_gradient()))] = n  # the first Frank-Wolfe step from w = 0 (step 1)
    state.refresh(A.T @ w)
    drift, iterations, since = 0.0, 0, 0
    while True:
        grad = A @ state.facet_gradient()
        best = int(np.argmin(grad))
        primal = state.value
        gap = max(float(grad @ w) - n * float(grad[best]), 0.0)
        if gap <= gap_rtol * primal or iterations >= max_iterations:
            break
        active = np.flatnonzero(w > 0)
        away = int(active[np.argmax(grad[active])])
        if away == best:
            break
        iterations += 1
        _pairwise_step(state, A, w, best, away)
        since += 1
        if since >= refresh:
            before = state.value
            state.refresh(A.T @ w)
            drift, since = max(drift, abs(state.value - before)), 0
    if since:  # the certificate is always computed on a fresh P(w)
        before = state.value
        state.refresh(A.T @ w)
        drift = max(drift, abs(state.value - before))
        grad = A @ state.facet_gradient()
        primal = state.value
        gap = max(float(grad @ w) - n * float(grad.min()), 0.0)
    return Bound(n=n, primal=primal, gap=gap, bound=primal - gap - ROUNDOFF_RTOL * primal, weights=w,
                 iterations=iterations,
                 seconds=time.perf_counter() - started, drift=drift, converged=gap <= gap_rtol * primal,
                 gap_rtol=gap_rtol)


def value_and_gradient(prior_cov: np.ndarray, mask: np.ndarray, candidates: Candidates,
                       weights) -> tuple[float, np.ndarray]:
    """(f(w), ∇f(w) (L,)) in the covariance form, for a design ``weights`` (L,) ≥ 0 (what the solver reads)."""
    check_problem(prior_cov, mask, candidates, 1)
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (candidates.precision.shape[0],) or not (np.all(np.isfinite(w)) and np.all(w >= 0)):
        raise ValueError(f"bound: weights of shape {w.shape}, expected ({candidates.precision.shape[0]},) finite >= 0")
    mask = np.asarray(mask, dtype=bool)
    A = candidates.precision.tocsc()
    state = _State(np.asarray(prior_cov, dtype=np.float64), mask, np.asarray(A.getnnz(axis=0) > 0))
    A = A[:, state.V].tocsr()
    state.refresh(A.T @ w)
    return state.value, A @ state.facet_gradient()


def _pairwise_step(state: _State, A: sp.csr_matrix, w: np.ndarray, best: int, away: int) -> None:
    """Move the exact line search's weight γ from atom ``away`` to vertex ``best``; update w and P in place."""
    row = (A[best] - A[away]).tocoo()
    keep = row.data != 0
    cols, delta = row.col[keep], row.data[keep]  # U (positions in V) and Δ (m,)
    block = state.cols[:, cols]  # P_{R,U}
    P_uu = block[state.cols_in_r[cols]]
    M_block = block[state.rows_m]
    gamma, T = _line_search(0.5 * (P_uu + P_uu.T), M_block.T @ M_block, delta, float(w[away]))
    w[best] += gamma
    w[away] -= gamma
    if w[away] <= 1e-12 * w.sum():  # a drop step: the atom leaves the active set exactly
        w[best] += w[away]
        w[away] = 0.0
    TB = T @ block[state.cols_in_r].T  # T P_{U,V} (m, |V|)
    state.diag -= gamma * np.einsum("ij,ji->i", M_block, T @ M_block.T)
    state.cols -= gamma * block @ TB


def greedy_traces(prior_cov: np.ndarray, mask: np.ndarray, candidates: Candidates, counts) -> dict[int, float]:
    """Tr_M(P) after the first n of the greedy multiset of images from the candidates (each step the image of
    largest fast gain, paper Eq. 5, :class:`ipp.map.dense.InformationGain`; ties to the lowest index,
    :func:`ipp.ties.argbest`), for each n of ``counts``: achievable values, so f* lies in [bound, greedy]."""
    from ipp import ties
    from ipp.map.dense import GaussianMap

    check_problem(prior_cov, mask, candidates, max(counts))
    gmap = GaussianMap(np.zeros(len(prior_cov)), prior_cov, mapped=mask)
    rows = [(candidates.precision.indices[a:b], 1.0 / candidates.precision.data[a:b])
            for a, b in zip(candidates.precision.indptr[:-1], candidates.precision.indptr[1:], strict=True)]
    out = {}
    for k in range(1, max(counts) + 1):
        gain = gmap.information_gain()
        best = ties.argbest([gain(f, v) if len(f) else 0.0 for f, v in rows])
        gmap.fuse_covariance(*rows[best])
        if k in counts:
            out[k] = gmap.trace()
    return out


def images_by(t: float, frequency: float) -> int:
    """Images the continuous mission clock (``mission.clock=continuous``, :mod:`ipp.imaging`) takes in [0, t]:
    one at t = 0, then one every 1/frequency s."""
    if not (math.isfinite(t) and t >= 0):
        raise ValueError(f"bound: t={t!r}, expected a finite time >= 0 s")
    if not (math.isfinite(frequency) and frequency > 0):
        raise ValueError(f"bound: frequency={frequency!r}, expected a positive rate in Hz")
    return math.floor(t * frequency + 1e-9) + 1


# ----------------------------------------------------------------------------------------------------
# The bound of a results folder: ``ipp bound RESULTS_DIR`` -> RESULTS_DIR/_figures/bound.json
# ----------------------------------------------------------------------------------------------------

TIMES = (30.0, 60.0, 120.0)
DENSE_SPACING = 2.0  # m between the denser set's shell positions (the library's: 4 m)
DENSE_YAWS = 12  # every yaw of a 12-yaw grid (30° apart) at each denser position (the library: the best of 36)
BOUND_KEYS = ("scene", "prior", "map", "sensor", "library", "geodesic", "metrics", "mission", "seed", "field")
"""The recorded settings the bound depends on (the field only through a random prior's stream: kept, so a
folder's groups and the bound's match one to one; the planner and the trial index never enter)."""


def problem(config: dict):
    """(world, prior covariance (F, F), mask (F,) of Tr(P)) of a trial's recorded ``config`` (its metadata's
    ``config``), rebuilt with the sweep's own builders (:mod:`ipp.trial`); a random prior draws from the
    trial's prior stream, as the trial did. ``map=lowrank`` is refused: the relaxation here is dense."""
    from omegaconf import OmegaConf

    from ipp.config import build_scene, component
    from ipp.map import MapSettings, build_prior
    from ipp.trial import build, build_world, mission_settings, trial_streams

    cfg = OmegaConf.create(config)
    if cfg.map.kind != "dense":
        raise ValueError(f"bound: map.kind={cfg.map.kind!r}, expected dense (the bound needs the F×F prior)")
    _, trace = mission_settings(cfg)
    streams = trial_streams(cfg.seed, cfg.trial, fixed_field=cfg.field.fixed)
    scene = build_scene(cfg)
    node = component(cfg, "prior")
    prior = build_prior(MapSettings(kind="dense"), scene,
                        lambda: build(node, streams["prior"], scene=scene, cache=cfg.cache_dir),
                        str(cfg.prior._target_), OmegaConf.to_container(node), cfg.cache_dir)
    world = build_world(cfg, scene)
    mask = np.ones(scene.n_facets, bool) if trace == "all" else np.asarray(scene.mapped, dtype=bool)
    return world, np.asarray(prior.cov), mask


def library_candidates(world) -> Candidates:
    """The world's viewpoint library (every planner's), as candidate images."""
    lib = world.library
    return candidates_from_views(lib.views, world.camera.noise_var, lib.poses, f"library ({len(lib)} poses)")


def dense_candidates(world, spacing: float = DENSE_SPACING, n_yaws: int = DENSE_YAWS) -> Candidates:
    """A denser set S: shell positions (:func:`ipp.viewpoints.shell_positions`, the library's band and clearance)
    ``spacing`` m apart, each with every yaw of an ``n_yaws`` grid; poses that see no facet are dropped."""
    from ipp.viewpoints import _take, shell_positions, yaw_grid

    positions = shell_positions(world.esdf, spacing)
    yaws = yaw_grid(n_yaws)
    poses = np.column_stack([np.repeat(positions, len(yaws), axis=0), np.tile(yaws, len(positions))])
    views = world.camera.views(world.scene, poses)
    keep = np.flatnonzero(views.counts > 0)
    return candidates_from_views(_take(views, keep), world.camera.noise_var, poses[keep],
                                 f"shell {spacing:g} m x {n_yaws} yaws ({len(keep)} poses)")


def trial_configs(results_dir: Path) -> dict[str, tuple[dict, list[str]]]:
    """The folder's trials grouped by the settings the bound depends on (:data:`BOUND_KEYS`, and the trial index
    when the prior draws random numbers): key → (the first trial's recorded config, the stems of its trials)."""
    from ipp.records import read_metadata
    from ipp.trial import takes_rng

    groups: dict[str, tuple[dict, list[str]]] = {}
    for path in sorted(results_dir.glob("*.parquet")):
        config = read_metadata(path).get("config")
        if not config:
            continue
        settings = {k: config.get(k) for k in BOUND_KEYS}
        if takes_rng(str(config["prior"]["_target_"])):  # a random prior (prior=spd): its own per trial
            settings["trial"] = config.get("trial")
        key = json.dumps(settings, sort_keys=True, default=str)
        groups.setdefault(key, (config, []))[1].append(path.stem)
    if not groups:
        raise ValueError(f"bound: no trial Parquet files with a recorded config in {results_dir}, expected a "
                         "results folder of ipp sweep")
    return groups


def folder_bounds(results_dir: Path, times=TIMES, gap_rtol: float = GAP_RTOL, spacing: float = DENSE_SPACING,
                  n_yaws: int = DENSE_YAWS, dense: bool = True) -> dict:
    """bound.json's content: per group of the folder's trials (:func:`trial_configs`), per candidate set (the
    library; with ``dense`` also :func:`dense_candidates`) and per time t ≤ the budget, the :class:`Bound` for
    n = :func:`images_by` (t)."""
    from ipp.provenance import code_version, git_sha

    entries = []
    for key, (config, stems) in trial_configs(results_dir).items():
        entry = {"settings": json.loads(key), "stems": stems, "sets": []}
        entries.append(entry)
        if config["mission"]["clock"] != "continuous":
            entry["skipped"] = (f"mission.clock={config['mission']['clock']!r}: the images by time t depend on "
                                "the replans, expected continuous")
            continue
        world, cov, mask = problem(config)
        sets = [library_candidates(world)] + ([dense_candidates(world, spacing, n_yaws)] if dense else [])
        at = [(t, images_by(t, world.camera.frequency)) for t in times if t <= float(config["budget"]) + 1e-9]
        for candidates in sets:
            rows = []
            greedy = greedy_traces(cov, mask, candidates, {n for _, n in at}) if at else {}
            for t, n in at:
                b = solve(cov, mask, candidates, n, gap_rtol)
                rows.append({"t": t, "n": n, "bound": b.bound, "primal": b.primal, "gap": b.gap, "greedy": greedy[n],
                             "converged": b.converged, "iterations": b.iterations, "seconds": round(b.seconds, 2),
                             "drift": b.drift, "support": int(np.count_nonzero(b.weights))})
                print(f"[ipp] bound {candidates.name} t={t:g} s n={n}: {b.bound:.6g} (primal {b.primal:.6g}, "
                      f"gap {b.gap:.3g}, {b.iterations} steps, {b.seconds:.0f} s)", file=sys.stderr, flush=True)
            entry["sets"].append({"candidates": candidates.name, "poses": len(candidates.poses), "times": rows})
    return {"what": "certified lower bound on Tr(P) after n images from the candidate set (ipp.bound): "
                    "bound = primal - duality gap; planners image off the set, so Tr(P) / bound can fall below 1",
            "gap_rtol": gap_rtol, "code_version": code_version(), "git_sha": git_sha(),
            "dense_set": {"spacing_m": spacing, "n_yaws": n_yaws} if dense else None, "groups": entries}


def main(argv=None) -> int:
    """``ipp bound RESULTS_DIR [--times 30 60 120] [--gap-rtol 0.002] [--no-dense]`` →
    ``RESULTS_DIR/_figures/bound.json`` (read by ``ipp figures``: a dashed line, rows ``bound``, the ratios)."""
    parser = argparse.ArgumentParser(prog="ipp bound", description=main.__doc__)
    parser.add_argument("results_dir", type=Path)
    parser.add_argument("--times", type=float, nargs="+", default=list(TIMES), help="mission times t, s")
    parser.add_argument("--gap-rtol", type=float, default=GAP_RTOL, help="stop at duality gap <= this x primal")
    parser.add_argument("--spacing", type=float, default=DENSE_SPACING, help="denser set: shell spacing, m")
    parser.add_argument("--yaws", type=int, default=DENSE_YAWS, help="denser set: yaws per position")
    parser.add_argument("--no-dense", action="store_true", help="the library only")
    parser.add_argument("--threads", type=int, default=1, help="BLAS threads (1: fastest on a shared machine)")
    args = parser.parse_args(argv)
    try:
        if not args.results_dir.is_dir():
            raise ValueError(f"bound: results folder {args.results_dir} does not exist, expected a folder of trials")
        with threadpool_limits(args.threads):
            data = folder_bounds(args.results_dir, args.times, args.gap_rtol, args.spacing, args.yaws,
                                 not args.no_dense)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    out = args.results_dir / "_figures" / "bound.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=float) + "\n")
    tmp.replace(out)
    print(out)
    return 0


if __name__ == "__main__":  # python -m ipp.bound
    sys.exit(main())
