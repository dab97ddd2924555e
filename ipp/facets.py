"""The rules by which a facet is one point (issue 27 row 6) and two facets are one distance apart (row 3): the
settings ``scene.facet_center`` and ``geodesic.facet_distance``, and the facet centres themselves.
:class:`ipp.scenes.Scene` applies them (``Scene.centers``), :mod:`ipp.geodesic` measures by them."""

from __future__ import annotations

import numpy as np

FACET_CENTERS = ("centroid", "incenter")
"""``scene.facet_center``: the point of a facet that stands for it in range, incidence, noise, visibility and
the field value (:attr:`Scene.centers`). ``centroid`` (the paper's "centre"), ``incenter`` (the authors' code:
MATLAB ``incenter(TR)``, the centre of the inscribed circle, in every script that reads facet centres)."""
FACET_DISTANCES = ("centroid", "vertex_paths")
"""``geodesic.facet_distance``: how the prior's d_g between two facets is measured (:mod:`ipp.geodesic`).
``centroid``: the exact geodesic between the facets' centroids (whatever ``facet_center``), ``vertex_paths``:
the authors' rule, through the facets' nearest vertices (:func:`ipp.geodesic.vertex_path_rule`)."""


def facet_centers(vertices: np.ndarray, faces: np.ndarray, rule: str = "centroid") -> np.ndarray:
    """(F, 3) centres of the triangles ``vertices[faces]`` by ``rule`` (:data:`FACET_CENTERS`): the centroid
    (A + B + C) / 3, or the incenter (a A + b B + c C) / (a + b + c) with a = |BC|, b = |CA|, c = |AB| (MATLAB's
    ``incenter(TR)``). A degenerate facet (zero perimeter) has its one point as its incenter."""
    corners = vertices[faces]  # (F, 3 corners, 3)
    if rule == "centroid":
        return corners.mean(axis=1)
    if rule != "incenter":
        raise ValueError(f"scene.facet_center={rule!r}, expected one of {', '.join(FACET_CENTERS)}")
    opposite = np.linalg.norm(np.roll(corners, -1, axis=1) - np.roll(corners, -2, axis=1), axis=2)  # (F, 3)
    perimeter = opposite.sum(axis=1, keepdims=True)
    weights = np.divide(opposite, perimeter, out=np.full_like(opposite, 1.0 / 3.0), where=perimeter > 0)
    return np.einsum("fk,fkd->fd", weights, corners)
