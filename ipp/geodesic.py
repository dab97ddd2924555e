"""Facet-to-facet surface (geodesic) distances d_g, the metric of the prior's Matérn kernel (paper Eq. 1).

Method: exact polyhedral geodesics (Mitchell–Mount–Papadimitriou, Kirsanov's implementation wrapped by
``pygeodesic``) from every facet centre to every facet centre. pygeodesic only takes mesh *vertices* as
sources and targets, so the mesh is first refined 1-to-3 around each facet's centroid: the refined mesh is
the same polyhedral surface (every new triangle lies in its parent's plane), so MMP on it is still exact for
the original surface, and the centroids become vertices. The split makes skinny triangles (30-30-120 for an
equilateral parent); that does not affect exactness, only speed.

The polyhedral distance differs from the smooth surface's (e.g. the cylinder the mesh approximates) by the
faceting, ~0.1 % on the default tank (tests/test_geodesic.py checks <= 0.5 %).

Cost: one MMP propagation per facet, ~65 ms each for the default 2224-facet tank (≈ 2.4 min on one core;
it grows as ~F^2.6, so a 16k-facet mesh takes ~7 hours). The propagations are independent, so meshes of
more than :data:`PARALLEL_MIN_FACETS` facets spread them over the CPUs this process may use (joblib worker
processes, :func:`ipp.cache.available_cpus`; the rows are bit-identical to a single process). Results are
cached on disk under the hash of the scene's geometry alone (:func:`geodesic_key`: which facets are mapped
does not matter), so this is paid once per mesh.

Disconnected meshes: facets in different connected components (sharing no vertex path) are at infinite
geodesic distance, stored as ``np.inf``; the Matérn kernel of ``inf`` is 0, i.e. uncorrelated, which is the
intended prior for separate parts.

Methods (``geodesic.method`` in the config, the ``method`` argument here):

- ``exact``: MMP as above.
- ``heat``: the heat method (Crane, Weischedel & Wardetzky 2013) of ``potpourri3d``, on the same
  centroid-refined mesh (so sources and targets are the same points as for ``exact``), with its intrinsic
  Delaunay ("robust") Laplacian, which the refinement's obtuse 30-30-120 triangles need. One sparse
  factorisation per mesh, then two solves per source: far cheaper per source than MMP (the scale curve's
  geodesics columns, ``python -m ipp.bench --full``). Approximate: rows are not symmetric,
  :func:`facet_distances` averages D and Dᵀ; its error against MMP, largest at neighbouring facets, is printed
  by ``python -m ipp.bench --geodesics``.
- ``auto`` (default): ``exact`` up to :data:`AUTO_EXACT_MAX_FACETS` facets, ``heat`` above: the paper's
  tank and airliner keep their exact distances (and cache entries), and larger meshes stop paying MMP's
  ~F^2.6 (58 min at 8k facets, 7 h at 16k) for distances a Matérn kernel of 3.7 m length scale barely
  distinguishes from 1 %-accurate ones.

Facet distance rules (``geodesic.facet_distance``, kept on the scene: ``Scene.facet_distance``):

- ``centroid`` (default): the geodesic between the two facets' centroids, as above (whatever
  ``scene.facet_center``: the distance's name says which point it joins, and its cache entry is shared).
- ``vertex_paths``: the authors' rule (hai-zhu/mGP_planner, pre_processing/compute_face_geodesic_distance.m):
  exact geodesics g between mesh *vertices*; for facets i ≠ j the vertex pair (a of i, b of j) of least g
  (ties to the last pair in the order of the facets' vertex lists, i's outer), then
  d(i, j) = g(a, b) + ‖c_i − a‖ + ‖c_j − b‖ with c the scene's facet centres (``scene.facet_center``); computed
  for i < j and mirrored, d(i, i) = 0 (:func:`vertex_path_rule`). It is not a shortest path through the legs
  (the pair is chosen by g alone), so it is at least the centre-to-centre geodesic only approximately: on the
  tank it is longer on average. Cost: one propagation per vertex (~F/2) on the unrefined mesh.

A full F×F matrix needs 8·F² bytes: :func:`facet_distances` refuses more than
:data:`MATRIX_MAX_FACETS` facets; :func:`distances_from` (rows from a few landmark facets) has no such
limit.
"""

from __future__ import annotations

import logging
import os
import time

import numpy as np
import pygeodesic.geodesic as pygeodesic
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ipp.cache import available_cpus, cached, code_key, content_hash
from ipp.facets import facet_centers
from ipp.scenes import Scene

log = logging.getLogger(__name__)

ALGORITHM = "mmp-centroid-" + code_key(__name__)
"""Part of the exact method's cache key: its name and its code (ipp.cache.code_key), so stale entries are not reused."""
HEAT_ALGORITHM = "heat-potpourri3d-robust-centroid-" + code_key(__name__)
"""The heat method's part of the cache key (as :data:`ALGORITHM` for the exact one)."""
VERTEX_PATHS_ALGORITHM = "vertex-paths-" + code_key(__name__)
"""``facet_distance=vertex_paths``'s part of the cache key (with the method and the facet-centre rule)."""
METHODS = ("exact", "heat", "auto")
AUTO_EXACT_MAX_FACETS = 4000
"""``method="auto"``: exact MMP up to this many facets (the paper's tank, 2224, and airliner, 3616, keep their
exact distances), the heat method above."""
MATRIX_MAX_FACETS = 20_000
"""Largest mesh whose full F×F distance matrix :func:`facet_distances` builds (3.2 GB of float64 at 20k,
and the symmetrisation holds two more)."""

_UNREACHED = 1e99  # Kirsanov's GEODESIC_INF is 1e100; anything this large means "not reached"
PARALLEL_MIN_FACETS = 1000  # below this, starting worker processes costs more than the propagations


class GeodesicError(RuntimeError):
    """The exact geodesic solver failed on this mesh (e.g. degenerate or non-manifold faces)."""


def resolve_method(method: str, n_facets: int) -> str:
    """The concrete method (``exact`` or ``heat``) of ``method`` (:data:`METHODS`) on a mesh of ``n_facets``;
    a one-line ValueError for anything else."""
    if method not in METHODS:
        raise ValueError(f"geodesic.method={method!r}, expected one of {', '.join(METHODS)}")
    if method == "auto":
        return "exact" if n_facets <= AUTO_EXACT_MAX_FACETS else "heat"
    return method


def geodesic_key(scene: Scene, method: str = "auto") -> str:
    """Cache key of the scene's geodesic distances: its surface (vertices and faces), the resolved method's
    algorithm (:data:`ALGORITHM` for exact MMP, :data:`HEAT_ALGORITHM` for the heat method) and, for
    ``facet_distance=vertex_paths``, that rule and the facet-centre rule its legs start from. The default rule's
    key is what it was before the rules existed (and does not depend on ``facet_center``: centroids either way)."""
    resolved = resolve_method(method, scene.n_facets)
    surface = content_hash(scene.vertices, scene.faces)  # Scene.geometry_key of the default centre rule
    if scene.facet_distance == "vertex_paths":
        return content_hash(surface, VERTEX_PATHS_ALGORITHM, resolved, f"facet_center={scene.facet_center}")
    return content_hash(surface, ALGORITHM if resolved == "exact" else HEAT_ALGORITHM)


def facet_distances(scene: Scene, cache: str | os.PathLike | None = None, n_jobs: int | None = None,
                    method: str = "auto") -> np.ndarray:
    """Geodesic distance d_g between facet centres (paper Eq. 1), computed once per mesh and cached.

    Args:
        scene: the surface; only ``vertices`` and ``faces`` matter (the cache key is :func:`geodesic_key`).
        cache: cache folder (default ``$IPP_CACHE_DIR`` or ``~/.cache/ipp``, see :func:`ipp.cache.cache_dir`).
        n_jobs: processes for a cold computation (default: :func:`ipp.cache.available_cpus` if the mesh has
            more than :data:`PARALLEL_MIN_FACETS` facets, else 1).
        method: ``exact`` | ``heat`` | ``auto`` (module docstring).

    Returns:
        (F, F) float64, metres: symmetric, zero diagonal, non-negative; ``np.inf`` between facets in
        different connected components. The heat method's entry is stored as float32 (its error is ~1 %,
        float32 rounds at 1e-7) and returned as float64.
    """
    method = resolve_method(method, scene.n_facets)
    if scene.n_facets > MATRIX_MAX_FACETS:
        raise ValueError(f"facet_distances: {scene.n_facets} facets, expected at most {MATRIX_MAX_FACETS} for a "
                         f"full F×F matrix ({8 * scene.n_facets**2 / 1e9:.0f} GB); use distances_from (landmark rows)")
    if n_jobs is None:
        n_jobs = available_cpus() if scene.n_facets > PARALLEL_MIN_FACETS else 1
    arrays = cached("geodesic", geodesic_key(scene, method), lambda: _compute(scene, n_jobs, method),
                    directory=cache, keys=("distances",), size=scene.n_facets, variant=method, workers=n_jobs)
    return np.asarray(arrays["distances"], dtype=np.float64)


def distances_from(scene: Scene, sources: np.ndarray, n_jobs: int = 1, method: str = "auto") -> np.ndarray:
    """Uncached d_g (Eq. 1) rows: from the centres of facets ``sources`` (S,) to all F facet centres.

    ``n_jobs`` > 1 splits the sources over that many worker processes (each builds its own solver: with the
    heat method that is a sparse factorisation, ~1.4 s at 16k facets, ~30 s at 100k, so give each worker
    many sources). ``method``: ``exact`` | ``heat`` | ``auto`` (module docstring).

    Returns:
        (S, F) float64, metres, not symmetrised (row i is one MMP propagation or one heat-method solve from
        ``sources[i]``); ``np.inf`` for facets in another connected component.
    """
    method = resolve_method(method, scene.n_facets)
    rule = (scene.facet_distance, scene.facet_center)
    sources = np.asarray(sources, dtype=np.int64).reshape(-1)
    if len(sources) and not (sources.min() >= 0 and sources.max() < scene.n_facets):
        bad = sources[(sources < 0) | (sources >= scene.n_facets)][0]
        raise ValueError(f"distances_from: source facet {bad}, expected 0..{scene.n_facets - 1}")
    if n_jobs > 1 and len(sources) > 1:
        from joblib import Parallel, delayed

        # exact: a few chunks per worker even out the per-source cost; heat: one chunk per worker, since
        # each chunk pays the factorisation. "loky" explicitly, since inside a sweep's worker joblib would
        # otherwise fall back to threads, which these GIL-holding solvers cannot use.
        chunks = np.array_split(sources, min(len(sources), (4 if method == "exact" else 1) * n_jobs))
        rows = Parallel(n_jobs=n_jobs, backend="loky")(
            delayed(_distances_from)(scene.vertices, scene.faces, chunk, method, rule) for chunk in chunks)
        return np.vstack(rows)
    return _distances_from(scene.vertices, scene.faces, sources, method, rule)


def _distances_from(vertices: np.ndarray, faces: np.ndarray, sources: np.ndarray,
                    method: str = "exact", rule: tuple[str, str] = ("centroid", "centroid")) -> np.ndarray:
    """:func:`distances_from` in this process, from the mesh arrays (cheap to send to a worker); ``rule`` is
    (facet_distance, facet_center)."""
    if rule[0] == "vertex_paths":
        return vertex_path_rule(vertices, faces, facet_centers(vertices, faces, rule[1]), sources, method)
    n_facets = len(faces)
    rows = np.full((len(sources), n_facets), np.inf)
    for facets in _components(faces, len(vertices)):
        local = np.full(n_facets, -1)
        local[facets] = np.arange(len(facets))
        wanted = np.flatnonzero(local[sources] >= 0)
        if len(wanted) == 0:
            continue
        if method == "exact":
            solver, centre_ids = _refined_solver(vertices, faces[facets])
            rows[np.ix_(wanted, facets)] = _rows(solver, centre_ids, local[sources[wanted]])
        else:
            rows[np.ix_(wanted, facets)] = _heat_rows(vertices, faces[facets], local[sources[wanted]])
    return rows


def _heat_rows(vertices: np.ndarray, faces: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """(len(sources), F) heat-method distances from the centres ``sources`` (local facet indices) to all
    centres of one connected component ``faces``, on its centroid-refined mesh."""
    import potpourri3d

    points, refined, centre_ids = refine_at_centroids(vertices, faces)
    solver = potpourri3d.MeshHeatMethodDistanceSolver(points, refined)  # use_robust: intrinsic Delaunay
    rows = np.empty((len(sources), len(centre_ids)))
    for row, source in enumerate(sources):
        rows[row] = solver.compute_distance(int(centre_ids[source]))[centre_ids]
    if not np.all(np.isfinite(rows)):
        raise GeodesicError("the heat method returned non-finite distances (degenerate faces?)")
    # the heat method's distance is only approximately zero at its source; the exact one is
    rows[np.arange(len(sources)), sources] = 0.0
    return np.maximum(rows, 0.0)


def _compute(scene: Scene, n_jobs: int = 1, method: str = "exact") -> dict[str, np.ndarray]:
    start = time.perf_counter()
    distances = distances_from(scene, np.arange(scene.n_facets), n_jobs=n_jobs, method=method)
    # MMP is exact, so D and Dᵀ agree to rounding; averaging removes that last asymmetry. The heat
    # method's rows are approximate and its asymmetry is its error's size (recorded as max_asymmetry).
    with np.errstate(invalid="ignore"):  # inf - inf between components; masked out below
        gap = np.abs(distances - distances.T)
    asymmetry = float(np.max(gap, where=np.isfinite(distances), initial=0.0))
    if scene.facet_distance == "vertex_paths":  # the authors compute i < j and mirror (ties make it asymmetric)
        distances = np.triu(distances, 1)
        distances = distances + distances.T
    else:
        distances = 0.5 * (distances + distances.T)
    np.fill_diagonal(distances, 0.0)
    log.info("%s geodesic distances for %d facets in %.1f s on %d processes (max |D - D^T| = %.2e m)",
             method, scene.n_facets, time.perf_counter() - start, n_jobs, asymmetry)
    if method == "heat":
        distances = distances.astype(np.float32)
    return {"distances": distances, "max_asymmetry": np.float64(asymmetry)}


def vertex_path_rule(vertices: np.ndarray, faces: np.ndarray, centres: np.ndarray, sources: np.ndarray,
                     method: str = "exact", chunk: int = 128) -> np.ndarray:
    """(S, F) ``facet_distance=vertex_paths`` rows (module docstring) from facets ``sources`` to every facet:
    the vertex pair of least vertex geodesic g (ties to the last of the 9 pairs, source corner outer), plus the
    legs from the facets' ``centres`` (F, 3) to that pair; 0 from a facet to itself, ``np.inf`` across
    connected components. ``method``: ``exact`` (MMP) or ``heat`` for g."""
    sources = np.asarray(sources, dtype=np.int64).reshape(-1)
    g = _vertex_rows(vertices, faces, np.unique(faces[sources]), method)  # {vertex: (V,) row}
    legs = np.linalg.norm(centres[:, None, :] - vertices[faces], axis=2)  # (F, 3): centre to each corner
    rows = np.empty((len(sources), len(faces)))
    for start in range(0, len(sources), chunk):
        block = sources[start:start + chunk]
        from_corners = np.stack([g[v] for v in faces[block].ravel()]).reshape(len(block), 3, -1)  # (B, 3, V)
        pairs = from_corners[:, :, faces].transpose(0, 2, 1, 3).reshape(len(block), len(faces), 9)  # (B, F, 9)
        last = 8 - np.argmin(pairs[:, :, ::-1], axis=2)  # the authors' `<=`: the last least pair wins
        least = np.take_along_axis(pairs, last[:, :, None], axis=2)[:, :, 0]
        corner_i, corner_j = np.divmod(last, 3)
        rows[start:start + len(block)] = (least + legs[block[:, None], corner_i]
                                          + legs[np.arange(len(faces))[None, :], corner_j])
    rows[np.arange(len(sources)), sources] = 0.0
    return rows


def _vertex_rows(vertices: np.ndarray, faces: np.ndarray, sources: np.ndarray, method: str) -> dict[int, np.ndarray]:
    """{vertex: (V,) geodesic distances from it to every vertex} for the vertices ``sources`` of ``faces``
    (``np.inf`` to vertices of another connected component and to unreferenced ones)."""
    rows = {}
    for facets in _components(faces, len(vertices)):
        used, local = np.unique(faces[facets], return_inverse=True)
        local = local.reshape(-1, 3).astype(np.int32)
        mine = sources[np.isin(sources, used)]
        if len(mine) == 0:
            continue
        if method == "exact":
            solver = pygeodesic.PyGeodesicAlgorithmExact(vertices[used], local)
        else:
            import potpourri3d

            solver = potpourri3d.MeshHeatMethodDistanceSolver(vertices[used], local)
        targets = np.arange(len(used), dtype=np.int32)
        for vertex in mine:
            source = np.searchsorted(used, vertex)
            if method == "exact":
                found, _ = solver.geodesicDistances(np.array([source], dtype=np.int32), targets)
                if found is None or np.any(np.asarray(found) >= _UNREACHED):
                    raise GeodesicError(f"exact vertex geodesics did not reach every vertex from vertex {vertex}")
            else:
                found = np.maximum(solver.compute_distance(int(source)), 0.0)
                found[source] = 0.0
            row = np.full(len(vertices), np.inf)
            row[used] = found
            rows[int(vertex)] = row
    return rows


def _components(faces: np.ndarray, n_vertices: int) -> list[np.ndarray]:
    """Facet index arrays, one per connected component (facets joined through shared vertices).

    Run separately because pygeodesic cannot report unreached targets (its best-source index overflows).
    """
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices))
    _, labels = connected_components(graph, directed=False)
    face_labels = labels[faces[:, 0]]
    order = np.argsort(face_labels, kind="stable")
    splits = np.flatnonzero(np.diff(face_labels[order])) + 1
    return np.split(order, splits)


def refine_at_centroids(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split every face 1-to-3 around its centroid; the surface (hence its geodesics) is unchanged.

    Args:
        vertices: (V, 3) float64. faces: (F, 3) int vertex indices (unreferenced vertices are dropped).

    Returns:
        vertices (V' + F, 3), faces (3F, 3) int32 with the parent's orientation, and centre_ids (F,) int32:
        the refined vertex index of face f's centroid (``Scene.centers[f]`` under ``scene.facet_center=centroid``).
    """
    used, local = np.unique(faces, return_inverse=True)  # pygeodesic needs vertices numbered 0..n-1, all used
    local = local.reshape(faces.shape)
    centres = vertices[faces].mean(axis=1)
    centre_ids = np.arange(len(used), len(used) + len(faces))
    a, b, c = local.T
    refined = np.concatenate([np.column_stack([a, b, centre_ids]),
                              np.column_stack([b, c, centre_ids]),
                              np.column_stack([c, a, centre_ids])])
    return (np.vstack([vertices[used], centres]), refined.astype(np.int32), centre_ids.astype(np.int32))


def _refined_solver(vertices: np.ndarray, faces: np.ndarray):
    points, refined, centre_ids = refine_at_centroids(vertices, faces)
    return pygeodesic.PyGeodesicAlgorithmExact(points, refined), centre_ids


def _rows(solver, centre_ids: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """(len(sources), F) distances from the centres ``sources`` (local facet indices) to all centres."""
    rows = np.empty((len(sources), len(centre_ids)))
    for row, source in enumerate(sources):
        try:
            # pygeodesic prints and returns (None, None) on bad input instead of raising.
            result, _ = solver.geodesicDistances(centre_ids[source:source + 1], centre_ids)
        except OverflowError as error:  # a target the propagation never reached
            raise GeodesicError(f"exact geodesics did not reach every facet from facet {source}") from error
        if result is None:
            raise GeodesicError("pygeodesic rejected the mesh (see its message above)")
        rows[row] = result
    rows[rows >= _UNREACHED] = np.inf
    if not np.all(np.isfinite(rows)):  # within one component everything must be reachable
        raise GeodesicError("exact geodesics left facets of a connected mesh unreached")
    return rows
