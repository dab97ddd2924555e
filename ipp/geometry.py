"""Collision geometry (paper §IV-D.4): a Euclidean signed distance field (ESDF) over the flight box, line of
sight between viewpoints, and the clearance of a sampled trajectory.

The ESDF grid holds the signed distance to the MESH (positive outside, negative inside) at nodes spaced
``resolution`` apart covering the flight box plus one node beyond each face (and the mesh within
``GRID_REACH`` of the box, e.g. the tank's bottom below the box floor). It is built as follows:

1. Near the surface it is exact: every node of a voxel that the surface passes through, and the nodes one
   step further (26-neighbourhood), get the exact distance to the mesh from a closest-point query
   (``trimesh``'s rtree ``nearest.on_surface``). Trilinear interpolation inside any voxel touching the
   surface thus uses exact corner values, which keeps the interpolated distance within a few cm of the
   truth where collisions are decided (the plain EDT of a voxel occupancy is only good to ~one voxel).
2. Elsewhere it is propagated: ``scipy.ndimage.distance_transform_edt`` (with ``return_indices``) gives
   every node its nearest exact node, whose closest surface point becomes the node's candidate (done for
   the whole band and for its nodes within half a voxel diagonal of the surface; the nearer candidate
   wins), then jump-flooding passes let each node try its neighbours' candidates 4, 2 and 1 nodes away.
   Every candidate is a point of the surface, so the result is an upper bound of the true distance.
   The plain EDT of a voxel occupancy would be good to ~one voxel only. Measured against
   ``trimesh.proximity.signed_distance`` at 3000 random points of the box, the interpolated field errs by
   a mean of 0.008 m and at most 0.09 m on the tank (59×59×63 nodes, ~1 s to build) and a mean of 0.01 m,
   at most 0.15 m on the airliner (177×163×51 nodes, ~4 s); within 1 m outside the surface at most 0.1 m
   (the largest errors are interpolation across sharp edges and the creases of the field inside).
3. The sign comes from ``mesh.contains`` (embree ray parity) on all nodes. A mesh that is not watertight
   makes that test unreliable, so the field is then UNSIGNED: everything counts as outside and the
   distance is |distance| (a UAV inside a hollow of an open mesh is not detected as in collision).

What a query returns (:meth:`ESDF.__call__`) is the clearance to every obstacle:
``min(mesh distance, height above the ground, distance to the nearest flight-box face)``. The ground and
the box are analytic planes, exact at every point: points below the ground or outside the box get a
negative clearance (the box term is ``min(p − lo, hi − p)`` over the axes, negative outside). The ground
height is ``min(0, lowest mesh point)``: z = 0 is the ground of the built-in scenes (the tank stands on
it, the airliner's wheels do while its lowest mesh point is 1.5 m higher), and a user mesh that dips below
z = 0 is taken to stand on its lowest point. Since the box's floor lies above the ground in every built-in
scene, the ground only matters for user boxes reaching lower. Because the grid covers the box, every point
outside the grid is outside the box and so "in collision".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ipp import checks, ties
from ipp.cache import cached, code_key, content_hash
from ipp.scenes import Scene

RESOLUTION = 0.5  # m, the voxel size of the authors' ESDF (hai-zhu/mGP_planner)
UAV_RADIUS = 0.6  # m, paper §V: a pose is collision-free when its clearance is >= the UAV radius
FINE_STEP = 0.02  # m, line of sight's second look at segments near the radius (the flight check's spacing)
ESDF_VERSION = code_key(__name__)  # the code computing the ESDF (ipp.cache.code_key): part of its cache key
MAX_NODES = 16_000_000
"""Largest grid accepted: building peaks at ~320 bytes per node (positions, candidate closest points, EDT
indices, the inside test), about 5 GB at this size; the airliner at 0.5 m has 1.5 M nodes (0.5 GB)."""
_PAD = 1  # grid nodes beyond each box face, so interpolation right at a face uses real values
GRID_REACH = 8.0
"""m: the grid also covers the mesh where it lies outside the box by up to this much (the tank's bottom below
the box floor, the airliner's belly), so that distances to those parts are as exact as to the rest; mesh
farther out is ignored, which only affects clearances beyond this reach."""
_JUMPS = (4, 2, 1)  # node offsets of the closest-point exchange passes (jump flooding)
_SAMPLES_PER_VOXEL = 2  # surface samples per voxel edge when marking the voxels the surface crosses


def ground_height(scene: Scene) -> float:
    """The ground plane's height: ``min(0, lowest mesh point)`` (see the module docstring)."""
    return float(min(0.0, scene.vertices[:, 2].min()))


@dataclass(frozen=True, eq=False)
class ESDF:
    """Euclidean signed distance field of a scene over its flight box (paper §IV-D.4).

    Attributes:
        values: (nx, ny, nz) float32 signed distance to the mesh at the grid nodes, metres (positive
            outside, negative inside; unsigned if ``signed`` is False).
        origin: (3,) position of node (0, 0, 0); node (i, j, k) is at ``origin + resolution · (i, j, k)``.
        resolution: node spacing in metres.
        box: (2, 3) flight box ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``; its faces are obstacles.
        ground: height of the ground plane (an obstacle), metres.
        signed: whether the mesh was watertight, so that inside points are negative.
        key: content hash of what the field depends on (used by caches of derived data).
    """

    values: np.ndarray
    origin: np.ndarray
    resolution: float
    box: np.ndarray
    ground: float
    signed: bool
    key: str

    @classmethod
    def build(cls, scene: Scene, resolution: float = RESOLUTION, ground: float | None = None,
              directory=None) -> ESDF:
        """The field of ``scene`` at node spacing ``resolution`` (m), cached on disk with the scene.

        ``ground`` overrides the ground height (default :func:`ground_height`); ``directory`` is the cache
        folder (default ``$IPP_CACHE_DIR`` or ``~/.cache/ipp``).
        """
        resolution = checks.positive("ESDF.build: resolution", resolution, "m")
        ground = ground_height(scene) if ground is None else checks.real("ESDF.build: ground", ground,
                                                                         "a finite height in m")
        box = np.asarray(scene.box, dtype=np.float64)
        origin, shape = _grid(box, np.asarray(scene.mesh.bounds), resolution)
        key = content_hash("esdf", scene.geometry_key, box, resolution, ground, ESDF_VERSION)  # not the mapped mask

        def compute() -> dict[str, np.ndarray]:
            return {"values": _mesh_sdf(scene, origin, shape, resolution)}

        values = cached("esdf", key, compute, directory=directory, keys=("values",), size=int(np.prod(shape)))["values"]
        return cls(values=values.astype(np.float32, copy=False), origin=origin, resolution=resolution,
                   box=box, ground=ground, signed=bool(scene.watertight), key=key)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape)

    def nodes(self) -> np.ndarray:
        """(nx·ny·nz, 3) node positions in C order (matching ``values.ravel()``)."""
        return _nodes(self.origin, self.shape, self.resolution)

    def mesh_distance(self, points) -> np.ndarray:
        """(K,) trilinearly interpolated signed distance to the mesh only, at points (K, 3) or (3,).

        Outside the grid the nearest boundary value is used; :meth:`__call__` is negative there anyway.
        """
        return _trilinear(self.values, self.origin, self.resolution, checks.points("points", points))

    def __call__(self, points) -> np.ndarray:
        """(K,) clearance at points (K, 3) or (3,): min(mesh distance, height above ground, box distance).

        Negative means in collision: inside the mesh, below the ground or outside the flight box.
        """
        points = checks.points("points", points)
        return np.minimum(self.mesh_distance(points), self.obstacle_distance(points))

    def obstacle_distance(self, points) -> np.ndarray:
        """(K,) exact distance to the ground plane and the flight-box faces (negative outside the box)."""
        points = checks.points("points", points)
        to_box = np.minimum(points - self.box[0], self.box[1] - points).min(axis=1)
        return np.minimum(to_box, points[:, 2] - self.ground)

    def clearance(self, points) -> float:
        """Smallest clearance over points (K, 3): a sampled trajectory's clearance; +inf for K = 0."""
        values = self(np.empty((0, 3)) if np.size(points) == 0 else points)
        return float(values.min()) if len(values) else math.inf


def clearance(esdf: ESDF, points) -> float:
    """Clearance of a trajectory sampled densely at points (K, 3): ``min ESDF(points)`` (§IV-D.4)."""
    return esdf.clearance(points)


def check_waypoints(esdf: ESDF, waypoints, radius: float = UAV_RADIUS) -> None:
    """Reject waypoints (N, 3) ``[x, y, z]`` or (N, 4) ``[x, y, z, yaw]`` that cannot be flown to.

    Raises a one-line ValueError for the first waypoint (in order) that lies outside the flight box
    ``esdf.box`` (faces included in the box), or whose distance to the MESH (:meth:`ESDF.mesh_distance`)
    is below ``radius`` (m): inside the structure or too close to it. The message names the waypoint's
    index, its position to 0.01 m, and the box or the clearance found and the radius required. The ground
    and the box faces are not held to ``radius``: only the structure is. On an unsigned field (mesh not
    watertight) a waypoint deep inside a hollow is not detected (see the module docstring).
    """
    w = checks.rows("waypoints", waypoints, (3, 4), "waypoints [x, y, z] or [x, y, z, yaw]")
    radius = checks.non_negative("check_waypoints: radius", radius, "m")
    positions = w[:, :3]
    outside = ~((positions >= esdf.box[0]) & (positions <= esdf.box[1])).all(axis=1)
    distance = esdf.mesh_distance(positions) if len(positions) else np.zeros(0)
    bad = np.flatnonzero(outside | ~ties.at_least(distance, radius))
    if len(bad) == 0:
        return
    i = int(bad[0])
    where = f"waypoints[{i}]=({', '.join(f'{c:.2f}' for c in positions[i])})"
    if outside[i]:
        box = ", ".join("[" + ", ".join(f"{c:.2f}" for c in corner) + "]" for corner in esdf.box)
        raise ValueError(f"{where} is outside the flight box, expected a position within [{box}]")
    state = "inside the structure" if distance[i] < 0 else "too close to the structure"
    raise ValueError(f"{where} is {state} (clearance {distance[i]:.2f} m), "
                     f"expected a clearance >= {radius:.2f} m")


# ----------------------------------------------------------------------------------------------------
# Construction
# ----------------------------------------------------------------------------------------------------

def _grid(box: np.ndarray, bounds: np.ndarray, resolution: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Origin (3,) and shape of a grid covering ``box`` and the mesh ``bounds`` (2, 3) as far as they lie
    within ``GRID_REACH`` of the box, with ``_PAD`` extra nodes beyond each side."""
    if not (np.isfinite(box).all() and (box[1] > box[0]).all()):
        raise ValueError(f"ESDF: box={box.tolist()!r}, expected [[xmin, ymin, zmin], [xmax, ymax, zmax]] "
                         "with min < max")
    low = np.minimum(box[0], np.maximum(bounds[0], box[0] - GRID_REACH))
    high = np.maximum(box[1], np.minimum(bounds[1], box[1] + GRID_REACH))
    counts = np.ceil((high - low) / resolution - 1e-9).astype(np.int64) + 1 + 2 * _PAD
    if np.prod(counts) > MAX_NODES:
        raise ValueError(f"ESDF: resolution={resolution!r} gives a {'×'.join(map(str, counts))} grid, "
                         f"expected at most {MAX_NODES} nodes; use a coarser resolution")
    return low - _PAD * resolution, tuple(int(c) for c in counts)


def _nodes(origin: np.ndarray, shape: tuple[int, int, int], resolution: float) -> np.ndarray:
    axes = [origin[d] + resolution * np.arange(shape[d]) for d in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _surface_samples(scene: Scene, spacing: float) -> np.ndarray:
    """(S, 3) points on every facet, at most ``spacing`` apart along each edge (barycentric lattice)."""
    triangles = scene.vertices[scene.faces]
    edges = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)
    orders = np.maximum(1, np.ceil(edges / spacing)).astype(np.int64)
    samples = []
    for order in np.unique(orders):
        i, j = np.meshgrid(np.arange(order + 1), np.arange(order + 1), indexing="ij")
        keep = i + j <= order
        weights = np.column_stack([i[keep], j[keep], order - i[keep] - j[keep]]) / order
        samples.append(np.einsum("mc,fcd->fmd", weights, triangles[orders == order]).reshape(-1, 3))
    return np.vstack(samples)


def _near_surface(samples: np.ndarray, origin: np.ndarray, shape, resolution: float) -> np.ndarray:
    """(nx, ny, nz) bool: corners of the voxels holding surface samples (S, 3), grown by one node (26
    neighbours) so that sampling gaps in a voxel the surface crosses are covered."""
    # A sample on a voxel face (the tank's flat bottom and top on grid planes) goes to the upper voxel whatever
    # the last bits of its coordinates (ties.LENGTH_ATOL).
    voxels = np.floor((samples - origin + ties.LENGTH_ATOL) / resolution).astype(np.int64)
    inside = ((voxels >= 0) & (voxels <= np.array(shape) - 2)).all(axis=1)
    voxels = np.unique(voxels[inside], axis=0)
    marked = np.zeros(shape, dtype=bool)
    for corner in np.ndindex(2, 2, 2):
        shifted = voxels + np.array(corner)
        marked[shifted[:, 0], shifted[:, 1], shifted[:, 2]] = True
    return ndimage.binary_dilation(marked, structure=np.ones((3, 3, 3), dtype=bool))


def _propagate(nodes: np.ndarray, shape, seeds: np.ndarray, closest: np.ndarray):
    """Closest point (N, 3) of the nearest seed node of every node, and the distance to it (N,).

    ``seeds`` (N,) bool marks nodes whose exact closest surface points are ``closest`` (n_seeds, 3).
    """
    nearest = ndimage.distance_transform_edt(~seeds.reshape(shape), return_distances=False,
                                             return_indices=True)
    slot = np.cumsum(seeds) - 1  # position of a seed node among the seeds
    points = closest[slot[np.ravel_multi_index(tuple(nearest), shape).ravel()]]
    return points, np.linalg.norm(nodes - points, axis=1)


def _exchange(nodes: np.ndarray, shape, points: np.ndarray, distance: np.ndarray) -> None:
    """Jump-flooding passes: each node tries the closest points of the nodes ``_JUMPS`` steps away along
    each axis, keeping whichever surface point is nearer (in place). Every candidate is a point of the
    surface, so the distance stays an upper bound while it approaches the true one."""
    grid_nodes, grid_points, grid_distance = (a.reshape(*shape, -1) for a in (nodes, points, distance))
    for jump in _JUMPS:
        for axis in range(3):
            for sign in (1, -1):
                src, dst = [slice(None)] * 3, [slice(None)] * 3
                src[axis], dst[axis] = (slice(0, -jump), slice(jump, None))[::sign]
                src, dst = tuple(src), tuple(dst)
                candidate = grid_points[src].copy()
                d = np.linalg.norm(grid_nodes[dst] - candidate, axis=-1, keepdims=True)
                better = d < grid_distance[dst]
                grid_distance[dst] = np.where(better, d, grid_distance[dst])
                grid_points[dst] = np.where(better, candidate, grid_points[dst])


def _mesh_sdf(scene: Scene, origin: np.ndarray, shape, resolution: float) -> np.ndarray:
    """(nx, ny, nz) float32 signed distance to the mesh at the nodes (steps 1-3 of the module docstring)."""
    nodes = _nodes(origin, shape, resolution)
    samples = _surface_samples(scene, resolution / _SAMPLES_PER_VOXEL)
    near = _near_surface(samples, origin, shape, resolution).ravel()
    closest, near_distance, _ = scene.mesh.nearest.on_surface(nodes[near])
    # Two seed sets: the whole exact band, and its nodes within half a voxel diagonal of the surface (the
    # band's jagged outer edge can lure a far node to a laterally offset seed; the thin layer cannot).
    points, distance = _propagate(nodes, shape, near, closest)
    thin = ties.at_most(near_distance, resolution * math.sqrt(3) / 2)
    thin_nodes = np.zeros_like(near)
    thin_nodes[np.flatnonzero(near)[thin]] = True
    thin_points, thin_distance = _propagate(nodes, shape, thin_nodes, closest[thin])
    better = thin_distance < distance
    points[better], distance[better] = thin_points[better], thin_distance[better]
    _exchange(nodes, shape, points, distance)
    if scene.watertight:
        distance[scene.mesh.contains(nodes)] *= -1.0
    return distance.reshape(shape).astype(np.float32)


# ----------------------------------------------------------------------------------------------------
# Queries
# ----------------------------------------------------------------------------------------------------

def _trilinear(values: np.ndarray, origin: np.ndarray, resolution: float, points: np.ndarray) -> np.ndarray:
    """(K,) trilinear interpolation of node values at points (K, 3); clamped to the grid outside it
    (``scipy.ndimage.map_coordinates``, order 1: one C loop instead of eight numpy passes)."""
    grid = ((points - origin) / resolution).T
    return ndimage.map_coordinates(values, grid, order=1, mode="nearest", output=np.float64)


def _step(esdf: ESDF, step) -> float:
    """Sampling step along a segment: at most half a voxel by default (§IV-D.4)."""
    return esdf.resolution / 2 if step is None else checks.positive("line_of_sight: step", step, "m")


def _sample_counts(lengths: np.ndarray, step: float) -> np.ndarray:
    """Samples per segment, both ends included, so that consecutive samples are <= ``step`` apart."""
    return np.maximum(1, np.ceil(lengths / step - 1e-9)).astype(np.int64) + 1


def line_of_sight(esdf: ESDF, a, b, radius: float = UAV_RADIUS, step: float | None = None) -> bool:
    """Whether the segment a (3,) → b (3,) stays at clearance >= ``radius`` everywhere (paper §IV-D.4): see
    :func:`line_of_sight_many`, of which this is the one-segment case."""
    return bool(line_of_sight_many(esdf, a, checks.points("b", b), radius, step)[0])


def departure_clearance(radius: float = UAV_RADIUS) -> float:
    """Smallest clearance (m) of a point that :func:`line_of_sight` can leave by any segment: its second look at
    a segment asks every sample, the start included, to clear ``radius`` by √3·FINE_STEP/2. A plan must not end
    closer (the next replan could not leave its end)."""
    return radius + math.sqrt(3) * FINE_STEP / 2


def line_of_sight_many(esdf: ESDF, a, ends, radius: float = UAV_RADIUS, step: float | None = None) -> np.ndarray:
    """(K,) bool: whether each segment from one start a (3,) to ends (K, 3) stays at clearance >= ``radius``
    everywhere along it, in one ESDF query (the greedy search, §IV-D.2, checks the current viewpoint against the
    whole library at once).

    Each segment is sampled every ``step`` (default half a voxel), both ends included. The interpolated ESDF
    changes by at most √3 m per m (see ``World.clearances``), so between samples ``step`` apart it can dip
    √3·step/2 below them: a segment whose samples clear ``radius`` by that slack passes, one whose samples are
    below ``radius`` fails, and the few in between are sampled again every ``FINE_STEP`` and must clear the
    radius by that spacing's slack. So a straight flight along a passing segment passes the flight check
    at any sampling (the planners' straight rest-to-rest replacement relies on it).
    """
    a = checks.points("a", a)[0]
    ends = checks.points("ends", ends) if np.size(ends) else np.empty((0, 3))
    radius, step = checks.non_negative("line_of_sight: radius", radius, "m"), _step(esdf, step)
    if len(ends) == 0:
        return np.zeros(0, dtype=bool)
    lowest = _segment_minima(esdf, a, ends, step)
    # Thresholds up to ties.LENGTH_ATOL: a clearance a few ulps off an exact threshold decides the same everywhere.
    clear = ties.at_least(lowest, radius + math.sqrt(3) * step / 2)
    marginal = np.flatnonzero(~clear & ties.at_least(lowest, radius))
    if len(marginal) and step > FINE_STEP:
        clear[marginal] = ties.at_least(_segment_minima(esdf, a, ends[marginal], FINE_STEP),
                                        departure_clearance(radius))
    return clear


def _segment_minima(esdf: ESDF, a: np.ndarray, ends: np.ndarray, step: float) -> np.ndarray:
    """(K,) smallest ESDF value over samples at most ``step`` apart of each segment a → ends[k]."""
    counts = _sample_counts(np.linalg.norm(ends - a, axis=1), step)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    segment = np.repeat(np.arange(len(ends)), counts)
    t = (np.arange(counts.sum()) - starts[segment]) / (counts[segment] - 1)
    return np.minimum.reduceat(esdf(a + t[:, None] * (ends[segment] - a)), starts)
