"""The cylinder storage tank's mesh, built in code (paper §V, the first scene): a closed cylinder on z = 0
with a spherical-cap dome, near-equilateral triangles (staggered rows on the side, concentric rings on the
bottom and dome). :func:`ipp.scenes.cylinder_tank` makes the scene of it (mapped mask, flight box, start,
the authors' rings); here only the triangles."""

from __future__ import annotations

import numpy as np
import trimesh


def _ring(count: int, offset: float) -> np.ndarray:
    """(count,) angles of ``count`` evenly spaced points, shifted by ``offset`` steps."""
    return 2 * np.pi * (np.arange(count) + offset) / count


def _stitch(inner: np.ndarray, outer: np.ndarray, inner_angles: np.ndarray, outer_angles: np.ndarray):
    """Triangles joining two closed rings of vertex ids, walking both by angle (no long fans).

    Returns (n_inner + n_outer, 3) faces, counter-clockwise seen from the side ``inner -> outer`` turns
    left of (angle increasing), i.e. ``(inner_i, outer_j, outer_j+1)`` and ``(inner_i, outer_j+1, inner_i+1)``.
    """
    faces = []
    i = j = 0
    n_in, n_out = len(inner), len(outer)
    two_pi = 2 * np.pi
    # Unwrap so both rings start at the same angle and increase monotonically.
    a_in = np.unwrap(inner_angles)
    a_out = np.unwrap(outer_angles)
    a_out = a_out - two_pi * np.round((a_out[0] - a_in[0]) / two_pi)
    a_in = np.append(a_in, a_in[0] + two_pi)
    a_out = np.append(a_out, a_out[0] + two_pi)
    while i < n_in or j < n_out:
        advance_outer = j < n_out and (i >= n_in or a_out[j + 1] - a_in[i] < a_in[i + 1] - a_out[j])
        if advance_outer:
            faces.append((inner[i % n_in], outer[j % n_out], outer[(j + 1) % n_out]))
            j += 1
        else:
            faces.append((inner[i % n_in], outer[j % n_out], inner[(i + 1) % n_in]))
            i += 1
    return np.array(faces, dtype=np.int64)


def _grid(radius: float, height: float, edge: float) -> tuple[int, int, int, list[int]]:
    """The tank mesh's layout for edge length ``edge``: points per side row, side rows, cap rings, and the
    point count of cap ring k = 1..n_rings (ring 0 is the centre)."""
    n_theta = max(6, round(2 * np.pi * radius / edge))
    row_step = edge * np.sqrt(3) / 2
    n_rows = max(1, round(height / row_step))
    n_rings = max(1, round(radius / row_step))
    counts = [max(6, round(n_theta * k / n_rings)) if k < n_rings else n_theta for k in range(1, n_rings + 1)]
    return n_theta, n_rows, n_rings, counts


def tank_face_count(radius: float, height: float, edge: float) -> int:
    """Faces :func:`tank_mesh` makes, without building it: a stitch between rings of m and n points makes
    m + n triangles, the centre fan as many as ring 1 has points; two caps."""
    n_theta, n_rows, _, counts = _grid(radius, height, edge)
    cap = counts[0] + sum(a + b for a, b in zip(counts[:-1], counts[1:], strict=True))
    return 2 * n_theta * n_rows + 2 * cap


def tank_mesh(radius: float, height: float, dome_height: float, edge: float) -> trimesh.Trimesh:
    """Near-equilateral tank: staggered rows on the side, concentric rings on the bottom and dome."""
    n_theta, n_rows, n_rings, counts = _grid(radius, height, edge)
    vertices: list[np.ndarray] = []
    faces: list[np.ndarray] = []

    def add(points: np.ndarray) -> np.ndarray:
        start = sum(len(v) for v in vertices)
        vertices.append(points)
        return np.arange(start, start + len(points))

    def cap(z_of_fraction, boundary_offset: float, upward: bool) -> None:
        """Disk of rings from the centre (fraction 0) to the rim (fraction 1, shares the side's ring)."""
        rings, angles = [], []
        centre_r, centre_z = z_of_fraction(0.0)
        rings.append(add(np.array([[0.0, 0.0, centre_z]])))
        angles.append(np.array([0.0]))
        for k in range(1, n_rings + 1):
            count = counts[k - 1]
            offset = boundary_offset if k == n_rings else 0.5 * (k % 2)
            theta = _ring(count, offset)
            rho, z = z_of_fraction(k / n_rings)
            rings.append(add(np.column_stack([rho * np.cos(theta), rho * np.sin(theta), np.full(count, z)])))
            angles.append(theta)
        for k in range(1, n_rings + 1):
            if k == 1:
                ring = rings[1]
                fan = np.column_stack([np.full(len(ring), rings[0][0]), ring, np.roll(ring, -1)])
            else:
                fan = _stitch(rings[k - 1], rings[k], angles[k - 1], angles[k])
            faces.append(fan if upward else fan[:, ::-1])

    # Side: rows at z_i with alternating half-step offsets; ring i joined to ring i+1.
    side_rings = []
    for i in range(n_rows + 1):
        theta = _ring(n_theta, 0.5 * (i % 2))
        z = height * i / n_rows
        side_rings.append((add(np.column_stack([radius * np.cos(theta), radius * np.sin(theta),
                                                np.full(n_theta, z)])), theta))
    for (lower, a_low), (upper, a_up) in zip(side_rings[:-1], side_rings[1:], strict=True):
        # Outward on the side: lower -> upper is "up", angle increasing is "left" seen from outside,
        # so (lower_i, lower_i+1, upper_j) is counter-clockwise from outside; _stitch gives the mirror.
        faces.append(_stitch(lower, upper, a_low, a_up)[:, ::-1])

    sphere_r = (radius**2 + dome_height**2) / (2 * dome_height)
    max_polar = np.arcsin(radius / sphere_r)

    def dome(fraction: float):
        polar = max_polar * fraction
        return sphere_r * np.sin(polar), height + sphere_r * np.cos(polar) - (sphere_r - dome_height)

    cap(lambda fraction: (radius * fraction, 0.0), 0.0, upward=False)
    cap(dome, 0.5 * (n_rows % 2), upward=True)

    mesh = trimesh.Trimesh(np.vstack(vertices), np.vstack(faces), process=False)
    mesh.merge_vertices(digits_vertex=9)  # the caps' rims coincide with the side's end rows
    return mesh
