"""Coarse Boeing-747-like airliner mesh built in code (paper §V, the second scene)."""

from __future__ import annotations

from dataclasses import dataclass

import manifold3d
import numpy as np
import trimesh

from ipp._cleanup import Cleaner

# Reference design (metres, a 747-400 simplified): x forward, y left, z up, belly bottom at z = 0.
REF_LENGTH, REF_SPAN, REF_HEIGHT = 70.7, 64.0, 16.0
GROUND_CLEARANCE = 1.5  # m, the lowest mesh point stands this high above the ground z = 0 (landing gear)
UNMAPPED_BELOW_HORIZON_DEG = 60.0
"""A facet whose outward normal points more than this below the horizon faces the ground (the belly's
bottom, the undersides of wings and tailplane). With a flight-box floor about 2 m above the belly and the
camera pitched 15° down, such a facet is met at or beyond the 70° incidence limit, so the map leaves it
out; the lower flanks of the fuselage (normals 30°-60° below the horizon) are seen from the side and stay
mapped."""

_ROW = np.sqrt(3) / 2  # row spacing of near-equilateral staggered rows, in edge lengths


@dataclass(frozen=True)
class _Scale:
    """Per-axis factors from the reference design to the requested size."""

    x: float
    y: float
    z: float

    def apply(self, points: np.ndarray) -> np.ndarray:
        return points * np.array([self.x, self.y, self.z])


# ----------------------------------------------------------------------------------------------------
# Lofting: closed tubes of rings, stitched by shortest diagonals
# ----------------------------------------------------------------------------------------------------

def _stitch_chains(a: np.ndarray, b: np.ndarray, pa: np.ndarray, pb: np.ndarray,
                   thin: str = "") -> list[tuple]:
    """Triangles joining chains of vertex ids ``a`` and ``b`` (positions ``pa``, ``pb``) that start
    together and end together, taking the shorter diagonal so their counts may differ.

    Faces are ``(a_i, b_j, b_j+1)`` and ``(a_i, b_j, a_i+1)``: ``b`` is walked forward, ``a`` backward.
    ``thin="a"`` or ``"b"``: that chain is one side of a tip ridge, whose other side is stitched with the
    same end points; its end edges must then meet interior points of the other chain, or the two sides
    would produce the same triangle twice.
    """
    faces = []
    i = j = 0
    last_a, last_b = len(a) - 1, len(b) - 1
    while i < last_a or j < last_b:
        if i < last_a and j < last_b:
            via_b = np.linalg.norm(pb[j + 1] - pa[i]) < np.linalg.norm(pa[i + 1] - pb[j])
            if thin == "a" and j in (0, last_b - 1):
                via_b = j == 0  # leave b's first point at once, reach its last only with a's
            elif thin == "b" and i in (0, last_a - 1):
                via_b = i != 0
        else:
            via_b = j < last_b
        if via_b:
            faces.append((a[i], b[j], b[j + 1]))
            j += 1
        else:
            faces.append((a[i], b[j], a[i + 1]))
            i += 1
    return faces


def _stitch_rings(a: np.ndarray, b: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> list[tuple]:
    """:func:`_stitch_chains` for closed rings in the same rotational order, cut open at the point of
    ``b`` nearest to ``a``'s first."""
    j0 = int(np.argmin(np.linalg.norm(pb - pa[0], axis=1)))
    b, pb = np.roll(b, -j0), np.roll(pb, -j0, axis=0)
    return _stitch_chains(np.append(a, a[0]), np.append(b, b[0]), np.vstack([pa, pa[:1]]),
                          np.vstack([pb, pb[:1]]))


def _stitch_airfoils(a: np.ndarray, b: np.ndarray, pa: np.ndarray, pb: np.ndarray,
                     thin: str = "") -> list[tuple]:
    """Airfoil loops ``[LE, upper..., TE, lower...]``: upper and lower surfaces stitched apart, so the
    walk cannot cross the trailing edge where a tip ridge's two sides coincide."""
    def halves(ids, points):
        n = len(ids) // 2
        lower = np.append(np.arange(n, len(ids)), 0)
        return (ids[: n + 1], points[: n + 1]), (ids[lower], points[lower])

    (ua, upa), (la, lpa) = halves(a, pa)
    (ub, upb), (lb, lpb) = halves(b, pb)
    return _stitch_chains(ua, ub, upa, upb, thin) + _stitch_chains(la, lb, lpa, lpb, thin)


def _loft(rings: list[np.ndarray], ends: str) -> trimesh.Trimesh:
    """Closed surface through ``rings`` ((n_i, 3) points each, same rotational order).

    ``ends="apex"``: the first and last rings are single points (nose and tail tips). ``ends="ridge"``:
    the end rings are airfoil loops ``[LE, upper..., TE, lower...]`` of zero thickness, whose upper and
    lower points are merged so the surface closes in a sharp tip edge; a flat cap there would need
    slivers as thin as the airfoil. Returned outward-facing.
    """
    starts = np.cumsum([0] + [len(r) for r in rings])
    ids = [np.arange(s, s + len(r)) for s, r in zip(starts[:-1], rings, strict=True)]
    faces = []
    for k in range(len(rings) - 1):
        a, b = ids[k], ids[k + 1]
        if len(a) == 1:
            faces.append(np.column_stack([np.full(len(b), a[0]), b, np.roll(b, -1)]))
        elif len(b) == 1:
            faces.append(np.column_stack([a, np.full(len(a), b[0]), np.roll(a, -1)]))
        elif ends == "ridge":
            thin = "a" if k == 0 else "b" if k == len(rings) - 2 else ""
            faces.append(np.array(_stitch_airfoils(a, b, rings[k], rings[k + 1], thin), dtype=np.int64))
        else:
            faces.append(np.array(_stitch_rings(a, b, rings[k], rings[k + 1]), dtype=np.int64))
    faces = np.vstack(faces)
    if ends == "ridge":
        merge = np.arange(starts[-1])
        for ring in (ids[0], ids[-1]):
            n = len(ring) // 2
            merge[ring[n + 1:]] = ring[n - 1:0:-1]  # lower point k onto upper point k
        faces = merge[faces]
    mesh = trimesh.Trimesh(np.vstack(rings), faces, process=False)
    mesh.remove_unreferenced_vertices()
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _resample_closed(curve: np.ndarray, count: int, offset: float) -> np.ndarray:
    """``count`` points evenly spaced by arc length along a closed dense ``curve`` (M, d), starting
    ``offset`` steps after its first point."""
    closed = np.vstack([curve, curve[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    target = (np.arange(count) + offset) / count * arc[-1]
    return np.column_stack([np.interp(target, arc, closed[:, d]) for d in range(curve.shape[1])])


def _even_stations(lo: float, hi: float, length_of, spacing: float, dense: int = 2000) -> np.ndarray:
    """Parameters in [lo, hi] spaced evenly by the arc length ``length_of(t)`` (a vectorised cumulative
    path through dense samples), about ``spacing`` apart."""
    t = np.linspace(lo, hi, dense)
    points = length_of(t)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    count = max(1, round(arc[-1] / spacing))
    return np.interp(np.linspace(0, arc[-1], count + 1), arc, t)


# ----------------------------------------------------------------------------------------------------
# Fuselage: a lofted body with nose cone, upswept tail cone and the upper-deck hump
# ----------------------------------------------------------------------------------------------------

_BODY_HALF_WIDTH, _BODY_HALF_HEIGHT = 3.25, 3.45  # m, main deck cross-section semi-axes
_NOSE_LENGTH, _TAIL_LENGTH = 7.0, 20.0  # m, nose cone and tail cone along x
_HUMP_HEIGHT = 1.6  # m, upper deck above the main deck's crown


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _body_profile(s: np.ndarray):
    """Radius fraction, axis height and hump height at ``s`` metres aft of the nose tip (reference size)."""
    s = np.asarray(s, dtype=float)
    nose = np.clip(s / _NOSE_LENGTH, 0.0, 1.0)
    tail = np.clip((s - (REF_LENGTH - _TAIL_LENGTH)) / _TAIL_LENGTH, 0.0, 1.0)
    rho = np.sqrt(1 - (1 - nose) ** 2) * (1 - tail**1.7) ** 0.75
    axis = _BODY_HALF_HEIGHT * np.where(s < _NOSE_LENGTH, 1 - 0.5 * (1 - rho), 1 + 0.8 * (1 - rho))
    # The hump rises behind the cockpit and fairs back into the crown a third of the way aft.
    hump = _HUMP_HEIGHT * _smoothstep((s - 2.0) / 9.0) * (1 - _smoothstep((s - 22.0) / 11.0))
    return rho, axis, hump


def _body_section(s: float, scale: _Scale, dense: int = 720) -> np.ndarray:
    """(dense, 3) closed cross-section at ``s`` (scaled), from the crown turning toward +y."""
    rho, axis, hump = _body_profile(s)
    phi = 2 * np.pi * np.arange(dense) / dense
    y = rho * _BODY_HALF_WIDTH * np.sin(phi)
    z = axis + rho * _BODY_HALF_HEIGHT * np.cos(phi) + hump * np.maximum(np.cos(phi), 0.0) ** 3
    x = np.full(dense, REF_LENGTH / 2 - s)
    return scale.apply(np.column_stack([x, y, z]))


def _fuselage(scale: _Scale, edge: float) -> trimesh.Trimesh:
    """Staggered rings about ``edge`` apart, each split into arcs about ``edge`` long."""
    def meridian(s):
        rho, axis, hump = _body_profile(s)
        mean_radius = rho * (_BODY_HALF_WIDTH * scale.y + _BODY_HALF_HEIGHT * scale.z) / 2
        return np.column_stack([s * scale.x, mean_radius, axis * scale.z, hump * scale.z])

    stations = _even_stations(0.0, REF_LENGTH, meridian, edge * _ROW)
    rings = [_body_section(stations[0], scale)[:1]]  # the nose tip
    for k, s in enumerate(stations[1:-1], start=1):
        section = _body_section(s, scale)
        perimeter = np.linalg.norm(np.diff(np.vstack([section, section[:1]]), axis=0), axis=1).sum()
        rings.append(_resample_closed(section, max(6, round(perimeter / edge)), 0.5 * (k % 2)))
    rings.append(_body_section(stations[-1], scale)[:1])  # the tail tip
    return _loft(rings, ends="apex")


# ----------------------------------------------------------------------------------------------------
# Lifting surfaces: wing, tailplane, fin
# ----------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Surface:
    """A straight-tapered lifting surface in reference metres; ``span`` runs from the root station at
    ``eta = 0`` to the tip at ``eta = half_span`` (mirrored when ``mirrored``)."""

    half_span: float
    root_le: float  # m aft of the nose tip, leading edge at eta = 0
    sweep_deg: float  # leading-edge sweep
    chords: tuple  # ((eta, chord), ...) piecewise linear
    thickness: tuple  # ((eta, t/c), ...) piecewise linear
    root_z: float  # m, chord plane height at eta = 0
    dihedral_deg: float = 0.0
    vertical: bool = False  # the fin: span along +z, thickness along y
    mirrored: bool = True  # wing and tailplane: both sides in one loft through the body

    def at(self, eta):
        """Leading edge (m aft of the nose), chord-plane height, chord and t/c at span station(s)
        ``eta`` (the same on both sides of a mirrored surface)."""
        e = np.abs(eta)
        le = self.root_le + e * np.tan(np.radians(self.sweep_deg))
        chord = np.interp(e, *zip(*self.chords, strict=True))
        tc = np.interp(e, *zip(*self.thickness, strict=True))
        return le, self.root_z + e * np.tan(np.radians(self.dihedral_deg)), chord, tc


def _naca_half_thickness(xi: np.ndarray, tc) -> np.ndarray:
    """NACA 4-digit thickness with a closed trailing edge, as a fraction of the chord."""
    return 5 * tc * (0.2969 * np.sqrt(xi) - 0.1260 * xi - 0.3516 * xi**2 + 0.2843 * xi**3 - 0.1036 * xi**4)


def _surface_point(surface: _Surface, eta, xi: np.ndarray, side: np.ndarray) -> np.ndarray:
    """(N, 3) reference-size points at chord fractions ``xi`` on the upper (+1) or lower (-1) ``side``
    (0: the chord plane) of span station(s) ``eta`` (scalar or per point)."""
    eta = np.broadcast_to(np.asarray(eta, dtype=float), np.shape(xi))
    le, height, chord, tc = surface.at(eta)
    x = REF_LENGTH / 2 - (le + xi * chord)
    offset = side * chord * _naca_half_thickness(xi, tc)
    if surface.vertical:
        return np.column_stack([x, offset, height + eta])
    return np.column_stack([x, eta, height + offset])


def _airfoil_loop(surface: _Surface, eta_of, scale: _Scale, edge: float, flat: bool) -> np.ndarray:
    """(2n, 3) loop [LE, upper..., TE, lower...] with points about ``edge`` apart along the surface.

    ``eta_of(xi, side)``: span station of each chord point (sections may bend to follow the body);
    ``flat``: of zero thickness (a tip ridge).
    """
    xi_dense = (1 - np.cos(np.linspace(0, np.pi, 400))) / 2  # dense near the rounded leading edge
    upper = scale.apply(_surface_point(surface, eta_of(xi_dense, 1.0), xi_dense, np.ones(400)))
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(upper, axis=0), axis=1))])
    n = max(3, round(arc[-1] / edge))
    xi = np.interp(np.linspace(0, arc[-1], n + 1), arc, xi_dense)
    xi_loop = np.concatenate([xi, xi[-2:0:-1]])
    side = np.concatenate([np.ones(n + 1), -np.ones(n - 1)])
    eta = eta_of(xi_loop, side)
    return scale.apply(_surface_point(surface, eta, xi_loop, side * (0.0 if flat else 1.0)))


def _inside_body(points: np.ndarray) -> np.ndarray:
    """(N,) whether reference-size points lie inside the fuselage (its hump ignored: nothing joins it)."""
    rho, axis, _ = _body_profile(REF_LENGTH / 2 - points[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        r2 = (points[:, 1] / (rho * _BODY_HALF_WIDTH)) ** 2 + \
            ((points[:, 2] - axis) / (rho * _BODY_HALF_HEIGHT)) ** 2
    return r2 < 1


def _body_exits(surface: _Surface, xi: np.ndarray) -> np.ndarray:
    """(2, len(xi)) span stations where the upper and lower surface lines at chord fractions ``xi``
    leave the fuselage (bisection)."""
    side = np.repeat([1.0, -1.0], len(xi))
    xi2 = np.tile(xi, 2)
    lo, hi = np.zeros(len(xi2)), np.full(len(xi2), surface.half_span)
    for _ in range(40):
        mid = (lo + hi) / 2
        inside = _inside_body(_surface_point(surface, mid, xi2, side))
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    return hi.reshape(2, len(xi))


_FOLLOW_STATIONS = 3  # stations over which sections straighten out after following the body junction


def _span_sections(surface: _Surface, scale: _Scale, edge: float) -> list:
    """Sections about ``edge`` apart along the mid-chord line, root to tip (tip to tip if mirrored),
    as functions ``eta_of(xi, side)`` giving each chord point's span station.

    The root section lies inside the fuselage. The first outside section runs 0.6 edge beyond the line
    where the surface leaves the fuselage, bent to follow it, and the next few relax to straight
    sections: the union's cut then runs neither just beside a row of vertices (slivers) nor far from
    one (large triangles).
    """
    def mid_chord(eta):
        eta = np.asarray(eta, dtype=float)
        return scale.apply(_surface_point(surface, eta, np.full(len(eta), 0.5), np.zeros(len(eta))))

    xi_table = np.linspace(0.0, 1.0, 33)
    exits = _body_exits(surface, xi_table)
    mean_exit = float(exits.mean())
    per_eta = np.linalg.norm(np.diff(mid_chord([mean_exit, mean_exit + 1e-3]), axis=0)) / 1e-3  # m/unit
    outside = _even_stations(mean_exit + 0.6 * edge / per_eta, surface.half_span, mid_chord, edge, dense=400)

    def section(k: int):
        weight = max(0.0, 1 - k / _FOLLOW_STATIONS) if k < len(outside) - 1 else 0.0

        def eta_of(xi, side):
            exit_eta = np.where(np.asarray(side) >= 0, np.interp(xi, xi_table, exits[0]),
                                np.interp(xi, xi_table, exits[1]))
            return outside[k] + weight * (exit_eta - mean_exit)
        return eta_of

    sections = [section(k) for k in range(len(outside))]
    root = [lambda xi, side: np.zeros(np.shape(xi))]
    if not surface.mirrored:
        return root + sections
    return [lambda xi, side, f=f: -f(xi, side) for f in sections[::-1]] + root + sections


def _lifting_surface(surface: _Surface, scale: _Scale, edge: float) -> trimesh.Trimesh:
    """The surface lofted through its sections, closed in zero-thickness ridges at both ends."""
    sections = _span_sections(surface, scale, edge)
    loops = [_airfoil_loop(surface, eta_of, scale, edge, flat=k in (0, len(sections) - 1))
             for k, eta_of in enumerate(sections)]
    return _loft(loops, ends="ridge")


_WING = _Surface(half_span=REF_SPAN / 2, root_le=22.0, sweep_deg=40.0,
                 chords=((0.0, 15.0), (11.0, 9.5), (REF_SPAN / 2, 4.0)),
                 thickness=((0.0, 0.13), (11.0, 0.10), (REF_SPAN / 2, 0.08)),
                 root_z=1.6, dihedral_deg=7.0)
_TAILPLANE = _Surface(half_span=11.1, root_le=57.0, sweep_deg=38.0, chords=((0.0, 9.5), (11.1, 2.8)),
                      thickness=((0.0, 0.10), (11.1, 0.08)), root_z=4.3, dihedral_deg=7.0)
_FIN_ROOT_Z = 5.5  # m, inside the tail cone so the union cuts the fin root
_FIN = _Surface(half_span=REF_HEIGHT - _FIN_ROOT_Z, root_le=54.0, sweep_deg=45.0,
                chords=((0.0, 13.0), (REF_HEIGHT - _FIN_ROOT_Z, 4.5)),
                thickness=((0.0, 0.10), (REF_HEIGHT - _FIN_ROOT_Z, 0.08)),
                root_z=_FIN_ROOT_Z, vertical=True, mirrored=False)


# ----------------------------------------------------------------------------------------------------
# Assembly
# ----------------------------------------------------------------------------------------------------

_REF_EDGE = 1.35  # m, edge length that gives about 3616 facets at the reference size
_CLEAN_TOLERANCE = 0.1  # edges: how far the clean-up may move the surface (13 cm at the default size)
_CLEAN_MIN_EDGE = 0.4  # edges: shorter edges are collapsed
_CLEAN_MAX_AREA = 1.6  # median facet areas: no collapse makes a larger triangle, larger ones are split
MIN_FACETS = 1000  # below this the wings are a few triangles thick and the union falls apart


def _to_manifold(mesh: trimesh.Trimesh) -> manifold3d.Manifold:
    part = manifold3d.Manifold(manifold3d.Mesh64(
        vert_properties=np.ascontiguousarray(mesh.vertices, dtype=np.float64),
        tri_verts=np.ascontiguousarray(mesh.faces, dtype=np.uint64)))
    if part.status() != manifold3d.Error.NoError:
        raise RuntimeError(f"airliner part is not a closed manifold: {part.status()}")
    return part


def _union(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    merged = manifold3d.Manifold.batch_boolean([_to_manifold(p) for p in parts], manifold3d.OpType.Add)
    out = merged.to_mesh64()
    return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts), process=False)


def _clean(mesh: trimesh.Trimesh, edge: float) -> trimesh.Trimesh:
    """Collapse, flip and split away the union's slivers and oversized pieces until nothing changes
    (a few passes)."""
    median = float(np.median(mesh.area_faces))
    cleaner = Cleaner(mesh.vertices, mesh.faces, _CLEAN_TOLERANCE * edge, _CLEAN_MAX_AREA * median)
    for _ in range(10):
        changed = cleaner.collapse_pass(_CLEAN_MIN_EDGE * edge, max_aspect=3.0)
        changed += cleaner.flip_pass(max_aspect=2.5)
        changed += cleaner.cap_pass(max_aspect=3.0)
        changed += cleaner.split_pass(_CLEAN_MAX_AREA * median)
        if not changed:
            break
    return cleaner.mesh()


def _build(scale: _Scale, edge: float) -> trimesh.Trimesh:
    parts = [_fuselage(scale, edge)] + [_lifting_surface(s, scale, edge) for s in (_WING, _TAILPLANE, _FIN)]
    return _clean(_union(parts), edge)


def airliner_mesh(length: float = REF_LENGTH, span: float = REF_SPAN, height: float = REF_HEIGHT,
                  facets: int = 3616) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A coarse Boeing-747-like airliner (paper §V) as one closed triangle mesh, and its mapped facets.

    The model: a fuselage of ``length`` along x (nose toward +x) with a blunt nose cone, the 747's
    upper-deck hump and an upswept tail cone; low swept wings (40° leading edge, 7° dihedral, a
    trailing-edge kink) spanning ``span`` tip to tip along y; a swept horizontal tailplane; a vertical
    fin whose top is ``height`` above the lowest point of the mesh (the belly). No engines or gear.
    Parts are lofted with near-equilateral triangles about one edge length apart, united with
    manifold3d, and the union's slivers removed by edge collapses, flips and splits that move the
    surface by at most a tenth of an edge, so facets (the map's cells) have similar sizes and shapes
    (at the default size: longest edge² / area at most about 4 times an equilateral triangle's, largest
    facet about 1.6 times the median).

    Frame (metres): z up, the ground is z = 0 and the belly's lowest point stands at z = 1.5
    (:data:`GROUND_CLEARANCE`, the landing gear); x and y are centred on the aircraft. Proportions
    scale per axis with ``length``, ``span`` and ``height``; ``facets`` is usually met within 1 %
    (the best of up to four builds, each correcting the edge length).

    Returns:
        mesh: watertight, single-body trimesh with outward (counter-clockwise) faces; vertices (V, 3)
            float64 in metres, faces (F, 3) int64.
        mapped: (F,) bool, False for facets facing the ground: outward normal more than
            :data:`UNMAPPED_BELOW_HORIZON_DEG` (60°) below the horizon, i.e. ``normal_z < -sin 60°``
            (belly, the undersides of wings and tailplane). True elsewhere.

    Deterministic: the same arguments give the same arrays.
    """
    for label, value in (("length", length), ("span", span), ("height", height)):
        if not value > 0:
            raise ValueError(f"airliner_mesh: {label}={value!r}, expected a positive length in metres")
    if not facets >= MIN_FACETS:
        raise ValueError(f"airliner_mesh: facets={facets!r}, expected at least {MIN_FACETS}")
    scale = _Scale(length / REF_LENGTH, span / REF_SPAN, height / REF_HEIGHT)
    # Surface area grows about like the product of two scales, so the edge like their geometric mean.
    edge = _REF_EDGE * np.sqrt(3616 / facets) * np.cbrt(scale.x * scale.y * scale.z)
    best = None
    for _ in range(4):  # the count is only roughly proportional to 1 / edge²: correct and rebuild
        mesh = _build(scale, edge)
        if best is None or abs(len(mesh.faces) - facets) < abs(len(best.faces) - facets):
            best = mesh
        if abs(len(mesh.faces) - facets) <= 0.01 * facets:
            break
        edge *= np.sqrt(len(mesh.faces) / facets)
    if not (best.is_watertight and best.is_winding_consistent and best.body_count == 1):
        raise RuntimeError(f"airliner_mesh: the union is not one closed surface (facets={facets})")
    best.apply_translation([0.0, 0.0, GROUND_CLEARANCE - best.bounds[0, 2]])
    mapped = best.face_normals[:, 2] >= -np.sin(np.radians(UNMAPPED_BELOW_HORIZON_DEG))
    return best, mapped
