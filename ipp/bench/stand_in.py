"""A graph stand-in for the geodesic distances d_g where exact MMP would take hours (the scale curve above
``--exact-limit`` facets, :mod:`ipp.bench.scale`): shortest paths over a surface graph, stored under the exact
geodesics' cache key in the size's temporary cache only, so the later stages read it as if MMP had run."""

from __future__ import annotations

import numpy as np


def stand_in_distances(scene) -> np.ndarray:
    """(F, F) graph stand-in for d_g where exact MMP would take hours: shortest paths over
    :func:`surface_graph`, whose every link is a segment inside a face, so each path lies on the surface:
    >= d_g and >= the straight line (~3 % above d_g on average on the tank). Symmetric, zero diagonal,
    ``inf`` between connected components."""

    return _stand_in(scene)[0]


def _stand_in(scene) -> tuple[np.ndarray, float]:
    """:func:`stand_in_distances` and the largest ``|D - Dᵀ|`` its symmetrisation removed."""
    from scipy.sparse.csgraph import dijkstra

    graph, n = surface_graph(scene), scene.n_facets
    distances = np.empty((n, n))
    block = max(1, 2**25 // graph.shape[0])  # sources per call: ~256 MB of rows over all graph nodes
    for start in range(0, n, block):
        sources = np.arange(start, min(start + block, n))
        distances[sources] = dijkstra(graph, directed=False, indices=sources)[:, :n]
    asymmetry = _symmetrize_min(distances)  # paths from i and from j sum the same links in other orders
    np.fill_diagonal(distances, 0.0)
    return distances, asymmetry


def surface_graph(scene):
    """Sparse (N, N) graph over facet centroids (nodes 0..F-1), mesh vertices and edge midpoints: each
    centroid linked to its face's 3 corners and 3 edge midpoints, each midpoint to its edge's 2 ends, at
    Euclidean lengths. It holds the facet-adjacency path centroid → shared edge's midpoint → centroid;
    the corners add the directions that path lacks (alone it runs ~25 % above d_g, zig-zagging)."""
    from scipy.sparse import coo_matrix

    faces, vertices = scene.faces, scene.vertices
    n_facets, n_vertices = len(faces), len(vertices)
    edges = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)  # row 3f + k: edge k of face f
    unique, owner = np.unique(edges, axis=0, return_inverse=True)
    facet, midpoint = np.repeat(np.arange(n_facets), 3), n_facets + n_vertices + owner.ravel()
    heads = np.concatenate([facet, facet, n_facets + unique.ravel()])
    tails = np.concatenate([n_facets + faces.ravel(), midpoint,
                            n_facets + n_vertices + np.repeat(np.arange(len(unique)), 2)])
    points = np.vstack([scene.centers, vertices, vertices[unique].mean(axis=1)])
    weights = np.linalg.norm(points[heads] - points[tails], axis=1)
    return coo_matrix((weights, (heads, tails)), shape=(len(points), len(points))).tocsr()


def _symmetrize_min(matrix: np.ndarray, block: int = 512) -> float:
    """Make the square ``matrix`` symmetric in place (the smaller of each pair, i.e. the shorter path), block
    by block so no second F×F array is needed; returns the largest finite ``|M - Mᵀ|`` it removed."""
    gap = 0.0
    for start in range(0, len(matrix), block):
        rows, columns = matrix[start:start + block, start:], matrix[start:, start:start + block].T
        with np.errstate(invalid="ignore"):  # inf - inf between components
            difference = np.abs(rows - columns)
        gap = max(gap, float(np.max(difference, where=np.isfinite(difference), initial=0.0)))
        smaller = np.minimum(rows, columns)
        matrix[start:start + block, start:] = smaller
        matrix[start:, start:start + block] = smaller.T
    return gap


def _geodesic_key(scene) -> str:
    from ipp.geodesic import geodesic_key

    return geodesic_key(scene)  # the key ipp.geodesic.facet_distances stores its entry under


def write_stand_in(scene, cache) -> np.ndarray:
    """Store :func:`stand_in_distances` under the exact geodesics' cache key in ``cache``, so that the later
    stages (mgp, ...) read it as if MMP had run. Refuses the user's own cache: it would poison it."""
    from ipp.cache import cache_dir, cached

    if cache is None or cache_dir(cache).resolve() == cache_dir().resolve():
        raise ValueError("write_stand_in: give a temporary cache folder, never the user's cache")

    def compute() -> dict[str, np.ndarray]:  # the keys of ipp.geodesic's own entries
        distances, asymmetry = _stand_in(scene)
        return {"distances": distances, "max_asymmetry": np.float64(asymmetry)}

    return cached("geodesic", _geodesic_key(scene), compute, directory=cache, keys=("distances",))["distances"]


def require_distances(scene, cache) -> None:
    """Fail fast if the geodesics stage left no entry: mgp would otherwise start exact MMP (hours at 16k)."""
    from ipp.cache import cache_dir

    if not (cache_dir(cache) / "geodesic" / f"{_geodesic_key(scene)}.npz").exists():
        raise RuntimeError(f"no geodesic distances in {cache}: the geodesics stage did not store them")
