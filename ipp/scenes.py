"""Surface scenes: the mesh to be mapped, which facets the map covers, and the flight box (paper §V).

A :class:`Scene` is plain data (arrays plus a name); heavy derived geometry (the trimesh object with its
ray engine) is built lazily. Built-in scenes are the paper's cylinder storage tank and a coarse
Boeing-747-like airliner; :func:`from_file` brings a user's CAD export.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh

from ipp import _tank, checks
from ipp.cache import cached, code_key, content_hash
from ipp.facets import FACET_CENTERS, FACET_DISTANCES, facet_centers

MAX_FACETS = 2_000_000
"""Largest mesh a scene accepts: a sanity cap (2M facets ≈ 100 MB of faces and ~1 GB of derived per-facet
arrays), not the map's limit. The dense map's F×F covariance has its own, much lower limit (the map
backend states it); ``map=lowrank`` takes any scene up to this size."""

CAMERA_MAX_RANGE = 8.0
"""m, the default camera's maximal range (``ipp.sensors.Camera.max_range``, paper §V): the default ``margin``
by which a flight box grows beyond the mesh; the sweep passes its camera's ``sensor.max_range`` instead."""
DOME_HEADROOM = 0.8  # m above ``margin`` over the tank's dome: the paper's box top, 30 m = 21.2 + 8 + 0.8
FLOOR_CLEARANCE = 2.0  # m above the lowest mesh point: the flight box floor of a file scene (tank: z >= 2)
DEGENERATE_AREA = 1e-12  # m², faces below this area count as degenerate


class SceneError(ValueError):
    """A mesh that cannot be used as a scene; the message names the file and the problem."""


@dataclass(frozen=True, eq=False)
class Scene:
    """A triangle surface to map.

    Attributes:
        name: scene name used in records.
        vertices: (V, 3) float64, metres, z up, ground at the lowest point.
        faces: (F, 3) int64 vertex indices, counter-clockwise seen from outside.
        mapped: (F,) bool, facets the map covers (not those resting on the ground).
        box: (2, 3) float64, flight box ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``.
        watertight: whether the mesh is closed; if not, ESDF sign and occlusion are approximate.
        start: (4,) default start pose ``[x, y, z, yaw]`` of a mission, or None to derive one.
        facet_center: :data:`FACET_CENTERS`, which point of a facet :attr:`centers` holds.
        facet_distance: :data:`FACET_DISTANCES`, how :mod:`ipp.geodesic` measures d_g between facets.

    The two rules are settings of the trial (``scene.facet_center``, ``geodesic.facet_distance``), applied to the
    built scene with :meth:`with_rules`; the default rules leave every key as it was before they existed.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    mapped: np.ndarray
    box: np.ndarray
    watertight: bool = True
    start: np.ndarray | None = None
    info: dict = field(default_factory=dict)
    facet_center: str = "centroid"
    facet_distance: str = "centroid"

    def __post_init__(self) -> None:
        for name, value, options in (("scene.facet_center", self.facet_center, FACET_CENTERS),
                                     ("geodesic.facet_distance", self.facet_distance, FACET_DISTANCES)):
            if value not in options:
                raise SceneError(f"{name}={value!r}, expected one of {', '.join(options)}")

    def with_rules(self, facet_center: str = "centroid", facet_distance: str = "centroid") -> Scene:
        """This scene with its facets' centre and distance rules (:data:`FACET_CENTERS`,
        :data:`FACET_DISTANCES`); a new object, so no cached centre of the old rule is kept (this one if the rules
        are its own)."""
        if (facet_center, facet_distance) == (self.facet_center, self.facet_distance):
            return self
        return dataclasses.replace(self, facet_center=facet_center, facet_distance=facet_distance)

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        """The trimesh object (ray casting with embreex where installed, proximity queries)."""
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @cached_property
    def centers(self) -> np.ndarray:
        """(F, 3) facet centres by :attr:`facet_center` (:func:`facet_centers`): the field value of a facet is
        that of its centre (paper §IV-B), and range, incidence and visibility are measured to it."""
        return facet_centers(self.vertices, self.faces, self.facet_center)

    @cached_property
    def normals(self) -> np.ndarray:
        """(F, 3) outward unit normals."""
        return self.mesh.face_normals

    @cached_property
    def areas(self) -> np.ndarray:
        """(F,) facet areas in m²."""
        return self.mesh.area_faces

    @property
    def n_facets(self) -> int:
        return len(self.faces)

    @cached_property
    def geometry_key(self) -> str:
        """Content hash of the surface alone (vertices and faces) and, where it is not the default, the
        facet-centre rule (priors read :attr:`centers`): the cache key of what depends only on the geometry
        (priors from geodesics, the ESDF with its box), so that changing which facets are mapped (e.g.
        ``unmapped_below``) or the flight box reuses them."""
        return content_hash(self.vertices, self.faces, *self._center_part)

    @property
    def _center_part(self) -> tuple:
        """What a key adds for the facet-centre rule: nothing for the default (keys as before the rule)."""
        return () if self.facet_center == "centroid" else (f"facet_center={self.facet_center}",)

    @cached_property
    def key(self) -> str:
        """Content hash of the geometry and the mapped mask: the key of what also depends on which facets
        are mapped (the viewpoint library and best-yaw table count mapped facets); it names the scene in
        records. Caches add the flight box where it matters."""
        return content_hash(self.vertices, self.faces, self.mapped, *self._center_part)


LATTICE_KEYS = ("center", "radius", "azimuths", "heights")
"""Keys of a ring lattice as configured (``scene.lattice={center: [x, y], radius: r, azimuths: n, heights: [...]}``);
:func:`check_lattice` turns it into the form kept in ``Scene.info`` (that of
:func:`tank_lattice`'s arguments): ``{"center": (x, y), "radius": r, "n_azimuths": n,
"heights": (h, ...)}``."""


def tank_lattice(radius: float = 10.0, n_azimuths: int = 8, heights=(4.0, 8.0, 12.0, 16.0, 20.0, 24.0),
                 center=(0.0, 0.0)) -> np.ndarray:
    """(n_azimuths · len(heights), 3) the authors' tank library positions: a ring of ``n_azimuths`` at
    horizontal ``radius`` about ``center`` (azimuths 2π k / n, so 225° holds the paper's start
    (−7.07, −7.07, 4)) at each height; height-major order. Here, with the scene, because a scene's ring
    (``Scene.info``) is checked against its flight box; :func:`ipp.viewpoints.lattice_poses` adds the yaws."""
    radius = checks.positive("tank_lattice: radius", radius, "m")
    n_azimuths = checks.count("tank_lattice: n_azimuths", n_azimuths)
    heights = np.asarray(heights, dtype=np.float64).ravel()
    if len(heights) == 0 or not np.isfinite(heights).all():
        raise ValueError(f"tank_lattice: heights={heights.tolist()!r}, expected finite heights in m")
    azimuth = 2 * math.pi * np.arange(n_azimuths) / n_azimuths
    ring = np.column_stack([center[0] + radius * np.cos(azimuth), center[1] + radius * np.sin(azimuth)])
    return np.column_stack([np.tile(ring, (len(heights), 1)), np.repeat(heights, n_azimuths)])


def check_start(name: str, start, box) -> np.ndarray:
    """(4,) float64 start pose ``[x, y, z, yaw]`` (m, rad): four finite numbers with the position inside the
    flight box (2, 3), bounds included; else a one-line :class:`SceneError`."""
    try:
        pose = np.asarray(start, dtype=np.float64)
    except (TypeError, ValueError):
        pose = np.full(1, np.nan)
    if pose.shape != (4,) or not np.isfinite(pose).all():
        raise SceneError(f"{name}: start={checks.show(start)}, expected [x, y, z, yaw]: 4 finite numbers (m, rad)")
    box = np.asarray(box, dtype=np.float64)
    if not ((pose[:3] >= box[0]).all() and (pose[:3] <= box[1]).all()):
        raise SceneError(f"{name}: start={pose.tolist()!r}, expected a position inside the flight box "
                         f"{box.tolist()!r}")
    return pose


def check_lattice(name: str, lattice, box, key: str = "lattice") -> dict:
    """A ring lattice of viewpoints (the authors' viewpoint sets, yaw facing the axis) from its configured
    form (:data:`LATTICE_KEYS`: ``center`` [x, y] m, ``radius`` m > 0, ``azimuths`` a positive integer,
    ``heights`` a non-empty list of m) to the form kept in ``Scene.info``; every ring position must lie in
    the flight box (2, 3). A one-line :class:`SceneError` names what is wrong, calling the setting ``key``."""
    expected = "{center: [x, y], radius: r > 0 m, azimuths: n >= 1, heights: [h, ...] m}"
    if not isinstance(lattice, Mapping):
        raise SceneError(f"{name}: {key}={checks.show(lattice)}, expected {expected}")
    keys = set(lattice)
    if keys != set(LATTICE_KEYS):
        missing, unknown = sorted(set(LATTICE_KEYS) - keys), sorted(keys - set(LATTICE_KEYS), key=str)
        parts = [f"missing {', '.join(missing)}"] if missing else []
        parts += [f"unknown {', '.join(map(str, unknown))}"] if unknown else []
        what = "; ".join(parts)
        raise SceneError(f"{name}: {key} has {what}, expected {expected}")
    try:
        center = np.asarray(lattice["center"], dtype=np.float64)
        heights = np.asarray(lattice["heights"], dtype=np.float64)
    except (TypeError, ValueError):
        center = heights = np.full(1, np.nan)
    if center.shape != (2,) or not np.isfinite(center).all():
        raise SceneError(f"{name}: {key} center={checks.show(lattice['center'])}, expected [x, y], "
                         "2 finite numbers in m")
    radius, azimuths = lattice["radius"], lattice["azimuths"]
    if isinstance(radius, bool) or not isinstance(radius, (int, float, np.integer, np.floating)) or not (
            np.isfinite(radius) and radius > 0):
        raise SceneError(f"{name}: {key} radius={radius!r}, expected a positive length in m")
    if isinstance(azimuths, bool) or not isinstance(azimuths, (int, np.integer)) or azimuths < 1:
        raise SceneError(f"{name}: {key} azimuths={azimuths!r}, expected a positive integer")
    if heights.ndim != 1 or len(heights) == 0 or not np.isfinite(heights).all():
        raise SceneError(f"{name}: {key} heights={checks.show(lattice['heights'])}, expected a non-empty list of "
                         "finite heights in m")
    ring = {"center": tuple(float(c) for c in center), "radius": float(radius), "n_azimuths": int(azimuths),
            "heights": tuple(float(h) for h in heights)}
    box = np.asarray(box, dtype=np.float64)
    positions = tank_lattice(**ring)
    outside = ~((positions >= box[0]) & (positions <= box[1])).all(axis=1)
    if outside.any():
        raise SceneError(f"{name}: {key} position {positions[np.argmax(outside)].round(3).tolist()!r} "
                         f"({int(outside.sum())} of {len(positions)}) is outside the flight box {box.tolist()!r}")
    return ring


def _scene(name: str, mesh: trimesh.Trimesh, mapped: np.ndarray, box, start=None, **info) -> Scene:
    return Scene(
        name=name,
        vertices=np.asarray(mesh.vertices, dtype=np.float64),
        faces=np.asarray(mesh.faces, dtype=np.int64),
        mapped=np.asarray(mapped, dtype=bool),
        box=np.asarray(box, dtype=np.float64).reshape(2, 3),
        watertight=bool(mesh.is_watertight),
        start=None if start is None else np.asarray(start, dtype=np.float64),
        info=info,
    )


def _check_margin(name: str, margin: float) -> float:
    try:
        value = float(margin)
    except (TypeError, ValueError):
        value = np.nan
    if isinstance(margin, bool) or not (np.isfinite(value) and value > 0):
        raise SceneError(f"{name}: margin={margin!r}, expected the camera's maximal range, a positive length in m")
    return value


# ----------------------------------------------------------------------------------------------------
# Cylinder storage tank
# ----------------------------------------------------------------------------------------------------

def cylinder_tank(radius: float = 6.0, height: float = 20.0, dome_height: float = 1.2,
                  facets: int = 2190, margin: float = CAMERA_MAX_RANGE, start=None) -> Scene:
    """The paper's cylinder storage tank (§V): a closed cylinder standing on z = 0 with a spherical-cap
    dome, meshed into about ``facets`` near-equilateral triangles. Its bottom is unmapped.

    Flight box: ``margin`` (the camera's maximal range, m) beyond the wall, ``margin`` + 0.8 m above the
    dome, floor 2 m up: x, y ∈ [−14, 14], z ∈ [2, 30] for the default size and 8 m range (the paper's).
    ``start`` [x, y, z, yaw] overrides the authors' start pose (4 m off the wall at azimuth 225°, 4 m up).

    ``info`` holds the authors' two ring lattices (yaw facing the axis; :data:`LATTICE_KEYS` form):
    ``"lattice"``, the greedy's library (8 azimuths × radius + 4 m × heights 4…24 m step 4: 48 poses), and
    ``"coverage_lattice"``, the coverage sweep's (heights 6/12/18/24 m: 32 poses); heights scale with
    ``height``.
    """
    margin = _check_margin("cylinder_tank", margin)
    for label, value in (("radius", radius), ("height", height), ("dome_height", dome_height)):
        if not value > 0:
            raise SceneError(f"cylinder_tank: {label}={value!r}, expected a positive length in metres")
    if dome_height >= radius:
        raise SceneError(f"cylinder_tank: dome_height={dome_height!r}, expected less than radius={radius!r}")
    if isinstance(facets, bool) or not isinstance(facets, (int, np.integer)) or not 100 <= facets <= MAX_FACETS:
        raise SceneError(f"cylinder_tank: facets={facets!r}, expected an integer in 100..{MAX_FACETS}")
    total_area = 2 * np.pi * radius * height + np.pi * radius**2 + np.pi * (radius**2 + dome_height**2)
    ideal_edge = np.sqrt(4 * total_area / (np.sqrt(3) * facets))
    # The count is a step function of the edge length: take the closest over a fine scan (counted, not
    # built: building 41 meshes took 20 s at 100k facets).
    edges = ideal_edge * np.linspace(0.9, 1.1, 41)
    best = min((abs(_tank.tank_face_count(radius, height, e) - facets), e) for e in edges)
    mesh = _tank.tank_mesh(radius, height, dome_height, best[1])
    mapped = ~((mesh.face_normals[:, 2] < -0.99) & (mesh.triangles_center[:, 2] < 1e-9))
    # The paper's box for the default tank (x, y in [-14, 14], z in [2, 30]): 8 m (the camera's range)
    # beyond the wall, 8.8 m above the dome, a 2 m floor; other sizes and ranges keep those margins.
    half = radius + margin
    box = [[-half, -half, FLOOR_CLEARANCE], [half, half, height + dome_height + margin + DOME_HEADROOM]]
    # The authors' start: 4 m off the wall at azimuth 225°, 4 m up, facing the axis (45°).
    start = ([-(radius + 4) * np.sqrt(0.5), -(radius + 4) * np.sqrt(0.5), 4.0, np.pi / 4] if start is None
             else check_start("cylinder_tank", start, box))
    # The authors' rings, 8 azimuths 4 m off the wall (heights scaled with the height): the greedy's library
    # at 4:4:24 m and the coverage sweep at 6/12/18/24 m.
    def ring(fractions):
        return {"center": (0.0, 0.0), "radius": float(radius + 4), "n_azimuths": 8,
                "heights": tuple(float(h) for h in height * np.array(fractions))}

    return _scene("cylinder", mesh, mapped, box, start=start, radius=radius, height=height,
                  dome_height=dome_height, lattice=ring([0.2, 0.4, 0.6, 0.8, 1.0, 1.2]),
                  coverage_lattice=ring([0.3, 0.6, 0.9, 1.2]))


# ----------------------------------------------------------------------------------------------------
# Airliner
# ----------------------------------------------------------------------------------------------------

def airliner(length: float = 70.7, span: float = 64.0, height: float = 16.0, facets: int = 3616,
             margin: float = CAMERA_MAX_RANGE, start=None, cache=None) -> Scene:
    """A coarse Boeing-747-like airliner (paper §V-C, Fig. 7): fuselage with nose and tail cones, swept
    wings, tailplane and fin, unioned into one watertight mesh; the underside facing the ground is unmapped.

    The belly is 1.5 m above the ground (z = 0). Flight box: the bounds grown by ``margin`` (the camera's
    maximal range, 8 m by default), floor 2 m above the ground. The mission starts 5 m ahead of the nose,
    facing it (paper §V-C), unless ``start`` [x, y, z, yaw] (m, rad, inside the box) is given. ``cache``: the
    cache folder of a mesh above :data:`AIRLINER_CACHE_FACETS` facets (the sweep passes ``cache_dir``).
    """
    margin = _check_margin("airliner", margin)
    if isinstance(facets, bool) or not isinstance(facets, (int, np.integer)) or not facets <= MAX_FACETS:
        raise SceneError(f"airliner: facets={facets!r}, expected an integer of at most {MAX_FACETS}")
    mesh, mapped = _airliner_mesh(length, span, height, facets, cache)
    box = _grown_box(mesh.bounds, margin)
    box[0, 2] = FLOOR_CLEARANCE  # the aircraft stands on its gear: the ground is z = 0, not its belly
    # The paper's UAV "starts from the head of the airplane": 5 m ahead of the nose tip, facing it.
    nose = mesh.vertices[np.argmax(mesh.vertices[:, 0])]
    start = ([nose[0] + 5.0, nose[1], max(nose[2], FLOOR_CLEARANCE + 1.0), np.pi] if start is None
             else check_start("airliner", start, box))
    return _scene("airliner", mesh, mapped, box, start=start, length=length, span=span, height=height)


def _airliner_mesh(length: float, span: float, height: float, facets: int,
                   cache=None) -> tuple[trimesh.Trimesh, np.ndarray]:
    """:func:`ipp._airliner.airliner_mesh`, cached on disk (in ``cache``, the sweep's ``cache_dir``; None:
    ``$IPP_CACHE_DIR`` or ``~/.cache/ipp``, :func:`ipp.cache.cache_dir`) above
    :data:`AIRLINER_CACHE_FACETS` facets: its clean-up passes run in Python, 45 s at 100k facets, and every
    trial of a sweep builds its scene. The key holds the arguments and the recipe's code (:func:`ipp.cache.code_key`
    of ``ipp._airliner``: its source and that of the ipp modules it imports, the clean-up's ``ipp._cleanup``), so
    editing either rebuilds; the entry holds exactly the arrays the recipe returned."""
    from ipp import _airliner

    def build() -> dict[str, np.ndarray]:
        mesh, mapped = _airliner.airliner_mesh(length=length, span=span, height=height, facets=facets)
        return {"vertices": np.asarray(mesh.vertices), "faces": np.asarray(mesh.faces), "mapped": mapped}

    if facets <= AIRLINER_CACHE_FACETS:
        arrays = build()
    else:
        recipe = code_key(_airliner.__name__)
        key = content_hash("airliner-mesh", recipe, float(length), float(span), float(height), int(facets))
        arrays = cached("airliner-mesh", key, build, directory=cache, keys=("vertices", "faces", "mapped"))
    mesh = trimesh.Trimesh(arrays["vertices"], arrays["faces"], process=False)
    return mesh, np.asarray(arrays["mapped"], dtype=bool)


AIRLINER_CACHE_FACETS = 20_000
"""Airliners of more facets than this are read from the cache instead of rebuilt (:func:`_airliner_mesh`)."""


# ----------------------------------------------------------------------------------------------------
# User meshes
# ----------------------------------------------------------------------------------------------------

def _grown_box(bounds: np.ndarray, margin: float) -> np.ndarray:
    """Mesh bounds (2, 3) grown by ``margin`` (the camera's maximal range, m); the floor 2 m above the
    lowest mesh point."""
    low, high = np.asarray(bounds, dtype=np.float64)
    return np.array([[*(low[:2] - margin), low[2] + FLOOR_CLEARANCE], high + margin])


def _read_mesh(path: Path) -> trimesh.Trimesh:
    if not path.is_file():
        raise SceneError(f"mesh file {str(path)!r} does not exist")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as error:  # trimesh raises many types for unreadable input
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise SceneError(f"mesh file {str(path)!r} could not be read as STL/OBJ/PLY: {reason}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(getattr(loaded, "faces", ())) == 0:
        raise SceneError(f"mesh file {str(path)!r} has no faces, expected a triangle mesh")
    return loaded


def from_file(path: str | Path, scale: float = 1.0, unmapped_below: float | None = None,
              box=None, name: str | None = None, margin: float = CAMERA_MAX_RANGE, start=None, lattice=None,
              coverage_lattice=None) -> Scene:
    """A scene from a user's STL / OBJ / PLY mesh.

    Args:
        path: mesh file; coordinates times ``scale`` must be metres with z up (ground below the mesh).
        scale: factor to metres (e.g. 0.001 for a CAD export in millimetres).
        unmapped_below: facets whose centre lies below this height (m, after scaling) are not mapped,
            e.g. a base resting on the ground. ``None`` maps every facet.
        box: flight box (2, 3); default the mesh bounds grown by ``margin``, floor 2 m above the lowest point.
        name: scene name in records; default the file's stem.
        margin: the camera's maximal range (m), by which the default box grows the bounds (unused with ``box``).
        start: start pose [x, y, z, yaw] (m, rad) inside the box; None = the mission derives one.
        lattice: a ring lattice ``{center: [x, y], radius: r, azimuths: n, heights: [...]}`` (yaw facing the
            axis, every position inside the box), e.g. the authors' viewpoint library for this mesh; kept as
            ``info["lattice"]`` (:func:`check_lattice`). None = none.
        coverage_lattice: the same for the coverage sweep's ring (``info["coverage_lattice"]``); None = the
            ``lattice`` (if any).

    Duplicate vertices are merged, degenerate faces dropped and winding made consistent and outward. A
    mesh that is not watertight is accepted with a warning: the ESDF's inside/outside sign and the
    occlusion test then treat holes as see-through, so clearance inside a hole is not trustworthy.
    """
    path = Path(path)
    if not (np.isfinite(scale) and scale > 0):
        raise SceneError(f"from_file: scale={scale!r}, expected a positive factor to metres")
    margin = _check_margin("from_file", margin)
    if box is not None:
        try:
            corners = np.asarray(box, dtype=np.float64)
        except (TypeError, ValueError):
            corners = np.full(1, np.nan)
        if corners.shape != (2, 3) or not np.isfinite(corners).all() or not (corners[0] < corners[1]).all():
            raise SceneError(f"from_file: box={box!r}, expected [[xmin, ymin, zmin], [xmax, ymax, zmax]] in m, "
                             "min < max")
    mesh = _read_mesh(path)
    if not np.isfinite(mesh.vertices).all():
        bad = int((~np.isfinite(mesh.vertices)).any(axis=1).sum())
        raise SceneError(f"mesh file {str(path)!r} has {bad} vertices with NaN/inf coordinates, "
                         "expected finite coordinates")
    mesh = trimesh.Trimesh(mesh.vertices * scale, mesh.faces, process=True)  # merges duplicate vertices
    degenerate = mesh.area_faces <= DEGENERATE_AREA
    if degenerate.mean() > 0.5:
        raise SceneError(f"mesh file {str(path)!r}: {int(degenerate.sum())} of {len(degenerate)} faces are "
                         f"degenerate (zero area), expected a majority of proper triangles")
    mesh.update_faces(~degenerate)
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) > MAX_FACETS:
        raise SceneError(f"mesh file {str(path)!r} has {len(mesh.faces)} facets, expected at most "
                         f"{MAX_FACETS} (the scenes' sanity cap); decimate the mesh first")
    trimesh.repair.fix_normals(mesh)  # consistent winding, outward where the volume is closed
    if not mesh.is_watertight:
        warnings.warn(f"mesh file {str(path)!r} is not watertight: ESDF sign and occlusion treat its holes "
                      "as open space", stacklevel=2)
    mapped = np.ones(len(mesh.faces), dtype=bool)
    if unmapped_below is not None:
        mapped = mesh.triangles_center[:, 2] >= unmapped_below
    box = _grown_box(mesh.bounds, margin) if box is None else corners
    rings = {}
    if lattice is not None:
        rings["lattice"] = check_lattice("from_file", lattice, box)
    if coverage_lattice is not None:
        rings["coverage_lattice"] = check_lattice("from_file", coverage_lattice, box, "coverage_lattice")
    elif lattice is not None:
        rings["coverage_lattice"] = rings["lattice"]
    start = None if start is None else check_start("from_file", start, box)
    return _scene(name or path.stem, mesh, mapped, box, start=start, path=str(path), scale=scale, **rings)
