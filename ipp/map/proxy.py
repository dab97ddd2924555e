"""The planning proxy (``map.planning=proxy``, low-rank only): the objective scores candidates on patches.

Why: at 100k facets one image sees thousands of facets, and a CMA-ES replan scores ~450 candidates; the gain
of |V| readings costs O(|V| K² + K³) in the basis (:class:`ipp.map.lowrank.LowRankGain`), which grows with
the facet density. The proxy makes it grow with the surface area instead: the facets are clustered into at
most ``map.patches`` patches of similar size, a patch's basis row is the area-weighted mean of its facets'
rows Φ_p = Σ a_i Φ_i / Σ a_i, and the readings of an image fall on the patches of the facets it sees
(visibility stays full-resolution: the camera's own ray casting), precisions adding per patch:

    Σ_{i ∈ p} Φ_iᵀ Φ_i / r_i  ≈  Φ_pᵀ Φ_p Σ_{i ∈ p} 1 / r_i,

exact when Φ is constant over each patch, i.e. when a patch is small against the shortest wavelength the
basis holds (K eigenfunctions on an area A: about √(4π A / K)). The mapped trace the gain reduces
(Tr(C G), G = Φ_mᵀ Φ_m) stays exact; only the information of the readings is approximated. The map itself
(fusion, metrics) always works at full resolution: the proxy changes which trajectory is flown, never what
is recorded. Its loss against full-resolution planning: ``python -m ipp.bench.lowrank proxy`` prints it.

The gain on the proxy is :class:`ipp.map.lowrank.LowRankGain` given the patch rows and labels (a reading of
facet i is one of its patch; its merge adds the precisions per patch, and the nugget's share of a reading stays
per facet): :meth:`ipp.map.lowrank.LowRankMap.information_gain` makes it when the map carries a proxy. This
module makes only the patches, so it needs nothing of the map.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ipp.priors import farthest_points


def patch_labels(centers: np.ndarray, normals: np.ndarray, areas: np.ndarray, count: int) -> np.ndarray:
    """(F,) patch index of each facet, at most ``count`` patches: farthest-point seeds in (centre, h·normal)
    space, h = √(A / count) the patch size (so the two sides of a thin wing, near in space but opposite in
    normal, do not share a patch), each facet to its nearest seed. Deterministic; labels 0..P−1 all used."""
    count = int(min(count, len(centers)))
    size = float(np.sqrt(areas.sum() / count))
    features = np.column_stack([centers, size * normals])
    seeds = farthest_points(features, count)
    _, labels = cKDTree(features[seeds]).query(features)
    used, labels = np.unique(labels, return_inverse=True)  # a seed may lose all its facets: relabel densely
    return labels.astype(np.int64)


def patch_rows(labels: np.ndarray, areas: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """(P, K) Φ_p = Σ_{i ∈ p} a_i Φ_i / Σ_{i ∈ p} a_i for facet ``labels`` (F,) and ``basis`` (F, K)."""
    count = int(labels.max()) + 1
    weights = areas / np.bincount(labels, weights=areas, minlength=count)[labels]
    average = sp.csr_array((weights, (labels, np.arange(len(labels)))), shape=(count, len(labels)))
    return np.asarray(average @ basis)

