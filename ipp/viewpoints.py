"""Viewpoint library and best yaw (paper §IV-D.2, §IV-E.1).

The greedy search (Alg. 1) picks viewpoints from a predefined library; the authors' library for the tank
is a ring lattice: 8 azimuths at radius 10 m (4 m from the 6 m wall) × heights 4…24 m step 4, 48 poses
(:func:`ipp.scenes.tank_lattice`), yaw facing the axis. A scene that has such rings keeps them in ``Scene.info``
(``"lattice"``: the greedy's library, ``"coverage_lattice"``: the coverage sweep's ring; the tank has both,
a file scene those configured as ``scene.lattice`` / ``scene.coverage_lattice``), and
:func:`lattice_library` turns one into a :class:`Library`. A ring is tank-specific, so the default library
here is built from any scene's geometry (:func:`shell_positions`):

1. candidates are the ESDF grid nodes (0.5 m apart) whose distance to the MESH lies in a band (default
   [3, 5] m, inside the camera's [2, 8] m range; the authors' 4 m is the middle) and whose clearance to
   every obstacle (mesh, ground, flight-box faces) is at least the UAV radius plus a margin;
2. they are thinned to a Poisson-disk set ``spacing`` apart (default 4 m), taking the candidates nearest
   to the band's middle first, so the library is a shell of viewpoints about ``spacing`` apart lying on the
   offset surface at 4 m where that surface is free, and elsewhere in the band.

A cubic lattice filtered by the band was rejected: on the tank a 4 m lattice happens to have no node at
all between 3 and 5 m from the wall (its nodes sit at horizontal radii 8.9 and 11.3 m), so the result
depends on the lattice's alignment. For the tank the shell gives 76 poses at radii ≈ 10 m all around
the wall, heights 3…25 m, plus a few above the dome (the authors: 48 on the ring); for the airliner (3616
facets) about 240 candidates of which about 190 see a mapped facet.

Each position gets the best yaw (§IV-E.1): among ``n_yaws`` yaws (default 36, 10° apart) the one whose
pose sees the most MAPPED facets, evaluated for all (position × yaw) poses in one batched
:meth:`Camera.views` call; ties go to the first yaw of the grid. Positions that see no mapped facet are
dropped. The library keeps each pose's visibility (a :class:`~ipp.sensors.Views`), and is cached on disk
with the scene.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ipp import checks, ties
from ipp.cache import cached, code_key, content_hash
from ipp.geometry import ESDF, UAV_RADIUS
from ipp.scenes import Scene, tank_lattice
from ipp.sensors import Camera, Views

SPACING = 4.0  # m between library viewpoints (the authors' lattice: 4 m in height, 7.9 m around)
BAND = (3.0, 5.0)  # m from the mesh: around the authors' 4 m from the wall, inside the camera's [2, 8] m
N_YAWS = 36  # yaw candidates, 10° apart
MARGIN = 0.4  # m of clearance beyond the UAV radius: library poses are safely free, not just touching
LIBRARY_VERSION = code_key(__name__)  # the code computing the library (ipp.cache.code_key): part of its cache key
YAW_SPACING = 1.5  # m between nodes of the best-yaw table
YAW_TABLE_VERSION = code_key(__name__)  # the code computing the best-yaw table, likewise


def yaw_grid(n_yaws: int = N_YAWS) -> np.ndarray:
    """(n_yaws,) candidate yaws in radians, ``-π + 2π k / n_yaws``: evenly spaced over [-π, π)."""
    n_yaws = checks.count("n_yaws", n_yaws)
    return -math.pi + 2 * math.pi * np.arange(n_yaws) / n_yaws


# ----------------------------------------------------------------------------------------------------
# Best yaw (§IV-E.1)
# ----------------------------------------------------------------------------------------------------

def _mapped_counts(scene: Scene, views: Views) -> np.ndarray:
    """(P,) number of mapped facets each pose of ``views`` sees."""
    pose_of_entry = np.repeat(np.arange(len(views)), views.counts)
    return np.bincount(pose_of_entry, weights=scene.mapped[views.facets], minlength=len(views)).astype(np.int64)


def _yaw_counts(scene: Scene, camera: Camera, positions: np.ndarray, n_yaws: int) -> np.ndarray:
    """(K, n_yaws) mapped facets seen from every position and yaw of :func:`yaw_grid`: the counts of
    ``camera.views`` of the K × n_yaws poses, computed by :meth:`~ipp.sensors.Camera.yaw_counts` (the range
    join and the occlusion rays shared by a position's yaws: 6.7× faster on a 20k-facet tank)."""
    return camera.yaw_counts(scene, positions, yaw_grid(n_yaws), scene.mapped).astype(np.int64)


def best_yaw(scene: Scene, camera: Camera, positions, n_yaws: int = N_YAWS) -> np.ndarray:
    """(K,) best yaws (radians, from :func:`yaw_grid`) for positions (K, 3) or (3,) (§IV-E.1).

    The yaw whose pose sees the most mapped facets; the first of the grid (-π) if none sees any. One
    batched visibility call for all K × n_yaws poses: about 30 ms for K = 10 on the tank.
    """
    positions = checks.points("positions", positions)
    n_yaws = checks.count("n_yaws", n_yaws)
    counts = _yaw_counts(scene, camera, positions, n_yaws)
    return yaw_grid(n_yaws)[counts.argmax(axis=1)] if len(positions) else np.zeros(0)


@dataclass(frozen=True, eq=False)
class YawTable:
    """The paper's "best yaw angle library" (§IV-E.1): the best yaw precomputed at every node of a grid
    over the flight box, read at the nearest node, so that planning (CMA-ES moves waypoints freely) looks
    a yaw up instead of searching it. Nodes too far from the surface to see anything hold -π.

    Attributes: ``origin`` (3,) of node (0, 0, 0), ``spacing`` in m, ``yaws`` (nx, ny, nz) radians.
    """

    origin: np.ndarray
    spacing: float
    yaws: np.ndarray

    def __call__(self, positions) -> np.ndarray:
        """(K,) yaws at positions (K, 3) (nearest node; positions outside the grid take the edge's)."""
        positions = checks.points("positions", positions)
        index = np.rint((positions - self.origin) / self.spacing).astype(np.int64)
        index = np.clip(index, 0, np.array(self.yaws.shape) - 1)
        return self.yaws[index[:, 0], index[:, 1], index[:, 2]]


def build_yaw_table(scene: Scene, camera: Camera, esdf: ESDF, spacing: float = YAW_SPACING,
                    n_yaws: int = N_YAWS, directory=None) -> YawTable:
    """:class:`YawTable` of ``scene`` over ``esdf.box``, cached on disk with the scene.

    Only nodes within the camera's range of the mesh are searched (:func:`best_yaw`, in one batch).
    """
    spacing = checks.positive("build_yaw_table: spacing", spacing, "m")
    n_yaws = checks.count("n_yaws", n_yaws)
    low, high = esdf.box
    shape = tuple(int(n) for n in np.floor((high - low) / spacing).astype(np.int64) + 1)
    key = content_hash("yaw-table", scene.key, esdf.box, camera.sight, spacing, n_yaws, YAW_TABLE_VERSION)

    def compute() -> dict[str, np.ndarray]:
        axes = [low[d] + spacing * np.arange(shape[d]) for d in range(3)]
        nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        yaws = np.full(len(nodes), -math.pi)
        near = np.abs(esdf.mesh_distance(nodes)) <= camera.max_range
        yaws[near] = best_yaw(scene, camera, nodes[near], n_yaws)
        return {"yaws": yaws.reshape(shape)}

    table = cached("yaw-table", key, compute, directory=directory, keys=("yaws",), size=int(np.prod(shape)))
    return YawTable(origin=np.asarray(low, dtype=np.float64), spacing=spacing, yaws=table["yaws"])


# ----------------------------------------------------------------------------------------------------
# Candidate positions
# ----------------------------------------------------------------------------------------------------

def _band(band) -> tuple[float, float]:
    try:
        low, high = (float(b) for b in band)
    except (TypeError, ValueError):
        raise ValueError(f"band={band!r}, expected (d_min, d_max) distances in m") from None
    if not (math.isfinite(low) and math.isfinite(high) and 0 <= low < high):
        raise ValueError(f"band={band!r}, expected finite distances 0 <= d_min < d_max in m")
    return low, high


def shell_positions(esdf: ESDF, spacing: float = SPACING, band=BAND, radius: float = UAV_RADIUS,
                    margin: float = MARGIN) -> np.ndarray:
    """(M, 3) scene-generic viewpoint positions: ESDF nodes in the distance band, free by radius + margin,
    thinned to a Poisson-disk set ``spacing`` apart, nearest to the band's middle first (module docstring).

    Deterministic: ties in distance (up to :data:`ipp.ties.LENGTH_ATOL`) are taken in node order, and the band
    and clearance tests are inclusive up to it.
    """
    spacing = checks.positive("spacing", spacing, "m")
    low, high = _band(band)
    nodes = esdf.nodes()
    distance = esdf.values.ravel().astype(np.float64)
    free = ties.at_least(np.minimum(distance, esdf.obstacle_distance(nodes)), _clearance_needed(radius, margin))
    keep = ties.at_least(distance, low) & ties.at_most(distance, high) & free
    pool, distance = nodes[keep], distance[keep]
    order = np.argsort(ties.sort_key(np.abs(distance - (low + high) / 2)), kind="stable")
    return pool[_poisson_disk(pool, order, spacing)]


def _poisson_disk(points: np.ndarray, order: np.ndarray, spacing: float) -> np.ndarray:
    """Indices of points (N, 3) taken greedily in ``order``, skipping any closer than ``spacing`` to one
    already taken (points exactly ``spacing`` apart may both be taken)."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    tree = cKDTree(points)
    blocked = np.zeros(len(points), dtype=bool)
    taken = []
    for index in order:
        if not blocked[index]:
            taken.append(index)
            blocked[tree.query_ball_point(points[index], spacing * (1 - 1e-9))] = True
    return np.array(taken, dtype=np.int64)


def _clearance_needed(radius, margin) -> float:
    return checks.non_negative("radius", radius, "m") + checks.non_negative("margin", margin, "m")


# ----------------------------------------------------------------------------------------------------
# Library
# ----------------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Library:
    """Viewpoint library with best yaws and precomputed visibility (paper §IV-D.2, §IV-E.1).

    Attributes:
        poses: (L, 4) ``[x, y, z, yaw]``, collision-free (clearance >= radius + margin), each seeing at
            least one mapped facet.
        views: visibility of the L poses (:class:`~ipp.sensors.Views`: every facet seen, mapped or not,
            with distances), exactly as ``camera.views(scene, poses)``.
        seen: (L,) number of mapped facets each pose sees.
        source: (L,) index of each pose's position among the candidate positions it was built from.
    """

    poses: np.ndarray
    views: Views
    seen: np.ndarray
    source: np.ndarray

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def positions(self) -> np.ndarray:
        """(L, 3)."""
        return self.poses[:, :3]

    @property
    def yaws(self) -> np.ndarray:
        """(L,) radians."""
        return self.poses[:, 3]


def build_library(scene: Scene, camera: Camera | None = None, esdf: ESDF | None = None, *, positions=None,
                  spacing: float = SPACING, band=BAND, n_yaws: int = N_YAWS, radius: float = UAV_RADIUS,
                  margin: float = MARGIN, directory=None) -> Library:
    """The viewpoint library of ``scene`` (paper §IV-D.2, §IV-E.1), cached on disk with the scene.

    Args:
        scene: the surface; camera: default :class:`Camera()`; esdf: default ``ESDF.build(scene)``.
        positions: candidate positions (K, 3), e.g. :func:`tank_lattice`; default :func:`shell_positions`
            with ``spacing`` (m) and ``band`` (d_min, d_max) in m from the mesh.
        n_yaws: yaw candidates per position (:func:`yaw_grid`).
        radius, margin: candidates with clearance below ``radius + margin`` (m) are dropped.
        directory: cache folder (default ``$IPP_CACHE_DIR`` or ``~/.cache/ipp``).
    """
    camera = Camera() if camera is None else camera
    esdf = ESDF.build(scene, directory=directory) if esdf is None else esdf
    n_yaws = checks.count("n_yaws", n_yaws)
    needed = _clearance_needed(radius, margin)
    if positions is None:
        spacing, band = checks.positive("spacing", spacing, "m"), _band(band)
    else:  # the shell's settings do not apply: keep them out of the cache key
        positions = checks.points("positions", positions) if np.size(positions) else np.empty((0, 3))
        spacing = band = None
    key = content_hash("library", scene.key, scene.box, esdf.key, camera.sight, positions, spacing,
                       band, n_yaws, needed, LIBRARY_VERSION)

    def compute() -> dict[str, np.ndarray]:
        candidates = shell_positions(esdf, spacing, band, radius, margin) if positions is None else positions
        return _library_arrays(scene, camera, esdf, candidates, n_yaws, needed)

    arrays = cached("library", key, compute, directory=directory, keys=_LIBRARY_KEYS, size=scene.n_facets)
    views = Views(indptr=arrays["indptr"], facets=arrays["facets"], distances=arrays["distances"],
                  n_facets=scene.n_facets)
    return Library(poses=arrays["poses"], views=views, seen=arrays["seen"], source=arrays["source"])


_LIBRARY_KEYS = ("poses", "indptr", "facets", "distances", "seen", "source")


def _library_arrays(scene: Scene, camera: Camera, esdf: ESDF, candidates: np.ndarray, n_yaws: int,
                    needed: float) -> dict[str, np.ndarray]:
    """Best-yaw poses of the free candidates (K, 3) that see a mapped facet, with their visibility rows."""
    source = np.flatnonzero(ties.at_least(esdf(candidates), needed)) if len(candidates) else np.zeros(0, np.int64)
    counts = _yaw_counts(scene, camera, candidates[source], n_yaws)
    best = counts.argmax(axis=1) if len(source) else np.zeros(0, np.int64)
    seen = counts[np.arange(len(source)), best]
    keep = seen > 0
    source, best, seen = source[keep], best[keep], seen[keep]
    poses = np.column_stack([candidates[source], yaw_grid(n_yaws)[best]])
    chosen = camera.views(scene, poses)  # rows are independent of the other poses: only the chosen yaws
    return {"poses": poses, "indptr": chosen.indptr, "facets": chosen.facets, "distances": chosen.distances,
            "seen": seen, "source": source.astype(np.int64)}


def _take(views: Views, rows: np.ndarray) -> Views:
    """The CSR rows ``rows`` (R,) of ``views`` as a new :class:`Views`."""
    counts = views.counts[rows]
    indptr = np.zeros(len(rows) + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    entries = np.repeat(views.indptr[rows] - indptr[:-1], counts) + np.arange(indptr[-1])
    return Views(indptr=indptr, facets=views.facets[entries], distances=views.distances[entries],
                 n_facets=views.n_facets)


# ----------------------------------------------------------------------------------------------------
# The authors' ring lattices
# ----------------------------------------------------------------------------------------------------

LATTICES = ("lattice", "coverage_lattice")
"""The ring lattices a scene may keep in ``Scene.info``: the greedy's library and the coverage sweep's ring."""


def lattice_poses(lattice: dict) -> np.ndarray:
    """(K, 4) poses of a ring lattice in the ``Scene.info`` form (``{"center": (x, y), "radius": r,
    "n_azimuths": n, "heights": (...)}``, :func:`ipp.scenes.check_lattice`): the :func:`tank_lattice`
    positions, height-major, each with the yaw facing the ring's axis, ``atan2(c_y − y, c_x − x)`` (the
    authors' yaw; not the best yaw)."""
    positions = tank_lattice(**lattice)
    center = np.asarray(lattice.get("center", (0.0, 0.0)), dtype=np.float64)
    yaw = np.arctan2(center[1] - positions[:, 1], center[0] - positions[:, 0])
    return np.column_stack([positions, yaw])


def lattice_library(scene: Scene, camera: Camera | None = None, which: str = "lattice", esdf: ESDF | None = None,
                    *, radius: float = UAV_RADIUS, margin: float = MARGIN, directory=None) -> Library:
    """The scene's ring lattice ``scene.info[which]`` (``which`` in :data:`LATTICES`) as a :class:`Library`:
    :func:`lattice_poses` (yaw facing the axis) with ``views = camera.views(scene, poses)`` rows.

    For ``library=lattice`` call it with ``which="lattice"`` (the tank: the authors' 48 poses); for the
    coverage ring ``which="coverage_lattice"`` (the tank: 32 poses). Not cached: one batched visibility call.

    A pose whose clearance (``esdf``, default ``ESDF.build(scene, directory=directory)``) is below
    ``radius + margin`` raises (a ring through an obstacle is a wrong configuration, not something to thin
    out); a pose that sees no mapped facet is dropped with a warning, and ``source`` gives each kept pose's
    index among the ring's.
    """
    if which not in LATTICES:
        raise ValueError(f"lattice_library: which={which!r}, expected one of {', '.join(LATTICES)}")
    lattice = scene.info.get(which)
    if lattice is None:
        raise ValueError(f"lattice_library: scene {scene.name!r} has no ring lattice info[{which!r}], expected a "
                         f"scene with one (scene=file: set scene.{which}={{center: [x, y], radius: , azimuths: , "
                         "heights: [...]}})")
    camera = Camera() if camera is None else camera
    esdf = ESDF.build(scene, directory=directory) if esdf is None else esdf
    poses = lattice_poses(lattice)
    needed = _clearance_needed(radius, margin)
    clearance = esdf(poses[:, :3])
    blocked = np.flatnonzero(~ties.at_least(clearance, needed))
    if len(blocked):
        raise ValueError(f"lattice_library: {len(blocked)} of {len(poses)} poses of scene {scene.name!r}'s "
                         f"{which} have clearance below {needed:g} m, e.g. {poses[blocked[0], :3].round(3).tolist()} "
                         f"at {clearance[blocked[0]]:.3f} m, expected every ring pose collision-free")
    views = camera.views(scene, poses)
    seen = _mapped_counts(scene, views)
    source = np.flatnonzero(seen > 0)
    if len(source) < len(poses):
        warnings.warn(f"lattice_library: {len(poses) - len(source)} of {len(poses)} poses of scene "
                      f"{scene.name!r}'s {which} see no mapped facet and are dropped", stacklevel=2)
    return Library(poses=poses[source], views=_take(views, source), seen=seen[source], source=source)
