"""Camera sensor model (paper §IV-C): which facets a pose sees, and how noisy each reading is.

A facet is visible from a pose when (paper §IV-C, conditions i-iv)

i.   its centre lies inside the camera's field of view, a rectangular pyramid: the angles of the centre
     w.r.t. the camera's optical axis are within ±fov_h/2 horizontally and ±fov_v/2 vertically;
ii.  the distance d from the camera to the centre is within [min_range, max_range];
iii. the incidence angle α between the facet's outward normal and the ray from its centre to the camera
     is at most max_incidence (this also rejects back-facing facets);
iv.  the segment from the camera to the centre hits no other part of the mesh first (switchable: the
     authors' code skipped it).

All bounds are inclusive. Visibility is returned for every facet, mapped or not (unmapped facets still
occlude); the map layer drops the unmapped ones.

A pose is ``[x, y, z, yaw]`` (metres, radians), shape (4,), or (P, 4) for many. The camera is fixed to
the body: its optical axis is body forward (yaw about +z) pitched ``pitch_deg`` down.

Each visible facet i yields a reading with Gaussian noise of variance ``a (1 − exp(−b d_i))`` (paper
§IV-C, after Popović et al. 2020): the filter's R is always that variance. The simulated noise draws
std = √variance (``noise_sim="paper"``, the default: what the paper's text states) or std = variance
(``noise_sim="authors"``: what the authors' code, which drew the paper's figures, did; 0.017–0.04 at
2–8 m instead of 0.13–0.20).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, fields

import numpy as np
import scipy.sparse
from scipy.spatial import cKDTree

from ipp import checks, ties
from ipp.scenes import Scene

CHUNK_PAIRS = 1 << 20
"""Poses are processed in blocks of ``CHUNK_PAIRS // F`` so that the candidate pairs of one block (at most
P_block × F, each with about a dozen float64 temporaries) stay near 100 MB in the worst case."""

OCCLUSION_RTOL = 1e-6
OCCLUSION_ATOL = 1e-6  # m
"""A first hit closer than ``d − (RTOL·d + ATOL)`` occludes the facet; anything at or beyond is the facet
itself (or a coincident face), never an occluder."""

_GRAZING = 1e-12  # |cos| below which a ray lies in the hit triangle's plane

NOISE_SIMS = ("paper", "authors")
"""How :meth:`Camera.measure` draws the simulated noise: std = √variance (paper §IV-C) or std = variance
(the authors' code). The filter's R is the variance in both."""
_NOT_REAL = ("occlusion", "noise_sim")  # the fields __post_init__ does not coerce to float


@dataclass(frozen=True)
class Measurement:
    """One camera reading (paper §IV-C).

    Attributes:
        facets: (m,) int64 sorted indices of the visible facets.
        values: (m,) float64 measured field values ``truth[facets] + noise``.
        variances: (m,) float64 noise variances ``a (1 − exp(−b d))``: the diagonal of R in the
            Kalman update (§IV-B).
    """

    facets: np.ndarray
    values: np.ndarray
    variances: np.ndarray

    def __len__(self) -> int:
        return len(self.facets)


@dataclass(frozen=True, eq=False)
class Views:
    """Visibility of P poses in ragged CSR form: pose p sees ``facets[indptr[p]:indptr[p + 1]]``.

    Attributes:
        indptr: (P + 1,) int64 offsets, ``indptr[0] == 0``, ``indptr[-1] == nnz``.
        facets: (nnz,) int64 facet indices, sorted within each pose.
        distances: (nnz,) float64 camera-to-centre distances in metres, aligned with ``facets``.
        n_facets: F, the number of facets of the scene.
    """

    indptr: np.ndarray
    facets: np.ndarray
    distances: np.ndarray
    n_facets: int

    def __len__(self) -> int:
        return len(self.indptr) - 1

    def __getitem__(self, p: int) -> tuple[np.ndarray, np.ndarray]:
        """(facets (m,), distances (m,)) of pose ``p``."""
        if not -len(self) <= p < len(self):
            raise IndexError(f"pose index {p} out of range for {len(self)} poses")
        p %= len(self)
        sl = slice(self.indptr[p], self.indptr[p + 1])
        return self.facets[sl], self.distances[sl]

    @property
    def counts(self) -> np.ndarray:
        """(P,) number of facets each pose sees."""
        return np.diff(self.indptr)

    def split(self) -> list[np.ndarray]:
        """Per-pose (m_p,) int64 sorted facet arrays (views into ``facets``); [] for P = 0."""
        return np.split(self.facets, self.indptr[1:-1]) if len(self) else []

    def to_csr(self) -> scipy.sparse.csr_array:
        """(P, F) sparse matrix whose stored entries are the distances (every stored distance is > 0)."""
        return scipy.sparse.csr_array((self.distances, self.facets, self.indptr),
                                      shape=(len(self), self.n_facets))


@dataclass(frozen=True)
class Camera:
    """The UAV's body-fixed camera (paper §IV-C; values of §V).

    Attributes:
        pitch_deg: optical axis below the horizontal, degrees (positive = down), in [-90, 90].
        fov_h_deg, fov_v_deg: full horizontal / vertical field of view, degrees, in (0, 180).
        min_range, max_range: valid distances to a facet centre, metres, 0 <= min < max.
        max_incidence_deg: largest accepted incidence angle, degrees, in (0, 90].
        frequency: measurement rate along a trajectory, Hz, > 0.
        noise_a, noise_b: noise variance ``a (1 − exp(−b d))``, a in units², b in 1/m, both > 0.
        occlusion: whether condition iv (ray casting) is applied.
        noise_sim: std of the simulated noise, one of :data:`NOISE_SIMS`: ``"paper"`` √variance, ``"authors"``
            the variance itself (their code's slip); R = the variance either way.
    """

    pitch_deg: float = 15.0
    fov_h_deg: float = 60.0
    fov_v_deg: float = 60.0
    min_range: float = 2.0
    max_range: float = 8.0
    max_incidence_deg: float = 70.0
    frequency: float = 0.2
    noise_a: float = 0.05
    noise_b: float = 0.2
    occlusion: bool = True
    noise_sim: str = "paper"

    def __post_init__(self):
        if not isinstance(self.noise_sim, str) or self.noise_sim not in NOISE_SIMS:
            raise ValueError(f"Camera: noise_sim={self.noise_sim!r}, expected one of {', '.join(NOISE_SIMS)}")
        for f in fields(self):
            if f.name not in _NOT_REAL:
                # Coerce ints (and numpy scalars) to float so equal settings compare and hash equal.
                object.__setattr__(self, f.name, checks.real(f"Camera: {f.name}", getattr(self, f.name)))
        if not isinstance(self.occlusion, (bool, np.bool_)):
            raise ValueError(f"Camera: occlusion={self.occlusion!r}, expected True or False")
        object.__setattr__(self, "occlusion", bool(self.occlusion))
        if not -90.0 <= self.pitch_deg <= 90.0:
            raise ValueError(f"Camera: pitch_deg={self.pitch_deg!r}, expected degrees in [-90, 90]")
        for name in ("fov_h_deg", "fov_v_deg"):
            if not 0.0 < getattr(self, name) < 180.0:
                raise ValueError(f"Camera: {name}={getattr(self, name)!r}, expected degrees in (0, 180)")
        checks.non_negative("Camera: min_range", self.min_range, "m")
        if not self.min_range < self.max_range:
            raise ValueError(f"Camera: min_range={self.min_range!r} >= max_range={self.max_range!r}, "
                             "expected min_range < max_range")
        if not 0.0 < self.max_incidence_deg <= 90.0:
            raise ValueError(f"Camera: max_incidence_deg={self.max_incidence_deg!r}, "
                             "expected degrees in (0, 90]")
        checks.positive("Camera: frequency", self.frequency, "Hz")
        checks.positive("Camera: noise_a", self.noise_a)  # 0 would make every variance 0: fusion rejects it
        checks.positive("Camera: noise_b", self.noise_b, "1/m")

    # ------------------------------------------------------------------------------------------------
    # Geometry
    # ------------------------------------------------------------------------------------------------

    @property
    def sight(self) -> tuple:
        """The settings visibility depends on (conditions i-iv): the cache key of libraries and yaw tables,
        so that noise and rate settings (``noise_*``, ``frequency``) reuse them."""
        return (self.pitch_deg, self.fov_h_deg, self.fov_v_deg, self.min_range, self.max_range,
                self.max_incidence_deg, self.occlusion)

    @property
    def period(self) -> float:
        """Seconds between measurements, 1 / frequency."""
        return 1.0 / self.frequency

    def axes(self, yaw) -> np.ndarray:
        """Camera axes in the world frame for body yaw(s) ``yaw`` (radians, any shape S).

        Returns (*S, 3, 3): rows are forward (the optical axis, pitched ``pitch_deg`` down), left and up;
        an orthonormal right-handed frame (forward × left = up).
        """
        yaw = np.asarray(yaw, dtype=np.float64)
        cy, sy = np.cos(yaw), np.sin(yaw)
        pitch = math.radians(self.pitch_deg)
        cp, sp = math.cos(pitch), math.sin(pitch)
        zero = np.zeros_like(yaw)
        forward = np.stack([cy * cp, sy * cp, np.full_like(yaw, -sp)], axis=-1)
        left = np.stack([-sy, cy, zero], axis=-1)
        up = np.stack([cy * sp, sy * sp, np.full_like(yaw, cp)], axis=-1)
        return np.stack([forward, left, up], axis=-2)

    def _frame_tests(self, v: np.ndarray, cy, sy, facing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Conditions i–iii of §IV-C for pairs with ``v`` (N, 3) = facet centre − camera, the yaw's cosine and
        sine ``cy``, ``sy`` (scalars or (N,)) and ``facing`` (N,) = n · (o − c): (ok (N,) bool, d (N,) m).
        The one arithmetic of :meth:`views` and :meth:`yaw_counts`, so their answers are equal."""
        tan_h = math.tan(math.radians(self.fov_h_deg) / 2)
        tan_v = math.tan(math.radians(self.fov_v_deg) / 2)
        pitch = math.radians(self.pitch_deg)
        cp, sp = math.cos(pitch), math.sin(pitch)
        ahead = cy * v[:, 0] + sy * v[:, 1]  # horizontal component along body forward
        lateral = cy * v[:, 1] - sy * v[:, 0]
        depth = cp * ahead - sp * v[:, 2]
        vertical = sp * ahead + cp * v[:, 2]
        # Every boundary is inclusive up to ties.LENGTH_ATOL (all three tests compare lengths in m): on the
        # symmetric tank facets lie exactly on a frustum, range or incidence boundary, and the last bits of
        # cos/sin (SIMD-dependent) must not decide them.
        # (i) rectangular pyramid: |atan(lateral/depth)| <= fov_h/2 ⇔ |lateral| <= depth·tan(fov_h/2)
        # for depth > 0 (fov < 180° keeps the tangent finite); likewise vertically.
        ok = depth > 0.0
        ok &= ties.at_most(np.abs(lateral), depth * tan_h)
        ok &= ties.at_most(np.abs(vertical), depth * tan_v)
        # (ii) range, with the distance from the camera-frame components (one rounding path for all).
        d = np.sqrt(depth * depth + lateral * lateral + vertical * vertical)
        ok &= ties.at_least(d, self.min_range) & ties.at_most(d, self.max_range)
        # (iii) incidence: cos α = n · (o − c) / d >= cos α_max, and > 0 so that α_max = 90° still
        # rejects edge-on and back-facing facets.
        ok &= ties.at_least(facing, d * math.cos(math.radians(self.max_incidence_deg))) & (facing > 0.0)
        return ok, d

    def views(self, scene: Scene, poses) -> Views:
        """Visibility (conditions i-iv of §IV-C) of every facet from every pose, with distances.

        Args:
            scene: the surface (uses ``centers`` (F, 3), ``normals`` (F, 3), and ``mesh`` for rays).
            poses: (P, 4) or (4,) ``[x, y, z, yaw]``; a (4,) pose counts as P = 1.

        Returns:
            :class:`Views` with P rows. A KD-tree join first keeps the (pose, facet) pairs within
            max_range (exact, with round-off slack); conditions i-iii are then evaluated on all those
            pairs at once with numpy, in blocks of ``CHUNK_PAIRS // F`` poses; condition iv casts the
            surviving candidates of all poses in one batched ray query.
        """
        poses = checks.poses("poses", poses)
        centers = np.ascontiguousarray(scene.centers, dtype=np.float64)
        normals = np.ascontiguousarray(scene.normals, dtype=np.float64)
        n_facets = len(centers)
        n_poses = len(poses)
        chunk = max(1, CHUNK_PAIRS // max(1, n_facets))

        # Range pre-filter: only pairs within max_range (plus round-off slack; the exact test follows)
        # can pass (ii), and on a scene larger than the camera's range they are a small fraction of
        # P × F, so a KD-tree join is much cheaper than dense (P, F) arrays.
        reach = self.max_range * (1 + 1e-9) + 1e-9
        tree = _center_tree(scene, centers)

        pose_ids, facet_ids, dists = [], [], []
        for start in range(0, n_poses, chunk):  # no iteration (and no tree) for P = 0
            block = poses[start:start + chunk]
            pairs = cKDTree(block[:, :3]).sparse_distance_matrix(tree, reach, output_type="ndarray")
            p_idx = pairs["i"].astype(np.int64)
            f_idx = pairs["j"].astype(np.int64)
            # Camera-frame coordinates of each candidate centre: rotate c − o by −yaw about z, then by
            # the pitch about the camera's left axis (same frame as :meth:`axes`).
            v = centers[f_idx] - block[p_idx, :3]
            yaw = block[p_idx, 3]
            facing = -np.einsum("ij,ij->i", normals[f_idx], v)
            ok, d = self._frame_tests(v, np.cos(yaw), np.sin(yaw), facing)
            pose_ids.append(p_idx[ok] + start)
            facet_ids.append(f_idx[ok])
            dists.append(d[ok])

        pose_ids = np.concatenate(pose_ids) if pose_ids else np.zeros(0, np.int64)
        facet_ids = np.concatenate(facet_ids) if facet_ids else np.zeros(0, np.int64)
        dists = np.concatenate(dists) if dists else np.zeros(0)
        # The KD-tree join returns pairs in no particular order: sort by (pose, facet).
        order = np.argsort(pose_ids * n_facets + facet_ids, kind="stable")
        pose_ids, facet_ids, dists = pose_ids[order], facet_ids[order], dists[order]

        if self.occlusion and len(facet_ids):
            keep = _unoccluded(scene, poses[pose_ids, :3], facet_ids, dists, centers)
            pose_ids, facet_ids, dists = pose_ids[keep], facet_ids[keep], dists[keep]

        indptr = np.zeros(n_poses + 1, dtype=np.int64)
        np.cumsum(np.bincount(pose_ids, minlength=n_poses), out=indptr[1:])
        return Views(indptr=indptr, facets=facet_ids.astype(np.int64, copy=False),
                     distances=dists.astype(np.float64, copy=False), n_facets=n_facets)

    def yaw_counts(self, scene: Scene, positions, yaws, weights=None) -> np.ndarray:
        """(K, Y) how many facets (or the sum of ``weights`` (F,) over them) each pose ``(positions[k],
        yaws[y])`` sees: ``views`` of all K × Y poses reduced to counts, without forming them.

        Of the four conditions only the field of view (i) depends on the yaw: the range join (the KD-tree),
        and the occlusion rays (iv) are shared by the Y yaws of a position, and rays are cast only for pairs
        inside at least one yaw's field of view. Conditions i–iii use the same arithmetic as :meth:`views`
        per yaw, so the counts equal those of ``views`` (tests/test_scale.py checks it on the tank and
        the airliner); 6.7× faster than ``views`` of the K × Y poses (20k-facet tank, 300 positions × 16 yaws).

        Args: positions (K, 3) m; yaws (Y,) radians; weights (F,) or None (count every facet).
        """
        positions = checks.points("positions", positions)
        yaws = np.asarray(yaws, dtype=np.float64).reshape(-1)
        centers = np.ascontiguousarray(scene.centers, dtype=np.float64)
        normals = np.ascontiguousarray(scene.normals, dtype=np.float64)
        weights = np.ones(len(centers)) if weights is None else np.asarray(weights, dtype=np.float64)
        counts = np.zeros((len(positions), len(yaws)))
        cos_inc = math.cos(math.radians(self.max_incidence_deg))
        reach = self.max_range * (1 + 1e-9) + 1e-9
        tree = _center_tree(scene, centers)
        chunk = max(1, CHUNK_PAIRS // max(1, len(centers)))
        for start in range(0, len(positions), chunk):
            block = positions[start:start + chunk]
            pairs = cKDTree(block).sparse_distance_matrix(tree, reach, output_type="ndarray")
            p_idx, f_idx = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
            v = centers[f_idx] - block[p_idx]
            facing = -np.einsum("ij,ij->i", normals[f_idx], v)
            # Yaw-free prefilter (range floor, incidence, back faces), conservative by 1e-9 relative: the exact
            # per-yaw tests below, on the camera-frame distance, decide; this only drops pairs none can pass.
            length = np.sqrt(np.einsum("ij,ij->i", v, v))
            slack = 1e-9 * (1 + length) + ties.LENGTH_ATOL  # wider than _frame_tests' tolerance: never stricter
            near = (facing > 0.0) & (length >= self.min_range - slack) & (facing >= length * cos_inc - slack)
            p_idx, f_idx, v, facing = p_idx[near], f_idx[near], v[near], facing[near]
            seen = np.zeros((len(p_idx), len(yaws)), dtype=bool)
            any_seen = np.zeros(len(p_idx), dtype=bool)
            first_d = np.zeros(len(p_idx))
            for column, yaw in enumerate(yaws):  # as in views, with the pose's yaw
                ok, d = self._frame_tests(v, math.cos(yaw), math.sin(yaw), facing)
                fresh = ok & ~any_seen
                first_d[fresh] = d[fresh]  # the ray's length as views measures it for the first yaw seeing it
                any_seen |= ok
                seen[:, column] = ok
            candidate = np.flatnonzero(any_seen)
            if self.occlusion and len(candidate):
                hidden = ~_unoccluded(scene, block[p_idx[candidate]], f_idx[candidate], first_d[candidate], centers)
                seen[candidate[hidden]] = False
            weight = weights[f_idx]
            for column in range(len(yaws)):
                mask = seen[:, column]
                counts[start:start + len(block), column] = np.bincount(p_idx[mask], weights=weight[mask],
                                                                      minlength=len(block))
        return counts

    def visible(self, scene: Scene, pose) -> np.ndarray:
        """(m,) int64 sorted indices of the facets visible from one pose (4,) ``[x, y, z, yaw]`` (§IV-C)."""
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (4,):
            raise ValueError(f"pose.shape={pose.shape}, expected (4,) [x, y, z, yaw]")
        return self.views(scene, pose[None]).facets

    def visible_many(self, scene: Scene, poses) -> list[np.ndarray]:
        """Visible facets for each of P poses (P, 4): a list of P (m_p,) int64 sorted arrays (§IV-C).

        Evaluated at once over poses and facets; use :meth:`views` for the ragged (CSR) form with
        distances, which avoids the list.
        """
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 4:
            raise ValueError(f"poses.shape={poses.shape}, expected (P, 4) rows [x, y, z, yaw]")
        return self.views(scene, poses).split()

    # ------------------------------------------------------------------------------------------------
    # Noise and measurements
    # ------------------------------------------------------------------------------------------------

    def noise_var(self, distances) -> np.ndarray:
        """Noise variance ``a (1 − exp(−b d))`` (§IV-C) of readings at ``distances`` (metres, any shape).

        Returns float64 of the same shape: 0.0165 at 2 m and 0.040 at 8 m for the default a, b.
        """
        d = np.asarray(distances, dtype=np.float64)
        if np.any(~np.isfinite(d)) or np.any(d < 0):
            raise ValueError("noise_var: distances must be finite and non-negative metres")
        # -expm1(-x) = 1 - exp(-x) without cancellation for small b·d.
        return self.noise_a * -np.expm1(-self.noise_b * d)

    def measure(self, scene: Scene, truth, pose, rng: np.random.Generator) -> Measurement:
        """Simulated reading from one pose (4,) of the field ``truth`` (F,) (§IV-C).

        ``values = truth[facets] + rng.normal(0, std)`` with ``std = sqrt(var)`` (``noise_sim="paper"``) or
        ``std = var`` (``"authors"``); ``variances`` (R of the update) is ``var`` under both. All randomness
        comes from ``rng``; nothing is seeded globally.
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"measure: rng={rng!r}, expected a numpy.random.Generator")
        truth = np.asarray(truth, dtype=np.float64)
        if truth.shape != (scene.n_facets,):
            raise ValueError(f"measure: truth has shape {truth.shape}, expected ({scene.n_facets},)")
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (4,):
            raise ValueError(f"pose.shape={pose.shape}, expected (4,) [x, y, z, yaw]")
        facets, distances = self.views(scene, pose[None])[0]
        variances = self.noise_var(distances)
        std = np.sqrt(variances) if self.noise_sim == "paper" else variances
        values = truth[facets] + rng.normal(0.0, std)
        return Measurement(facets=facets, values=values, variances=variances)


_TREES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _center_tree(scene: Scene, centers: np.ndarray) -> cKDTree:
    """KD-tree of the facet centres, built once per scene (scenes are immutable)."""
    tree = _TREES.get(scene)
    if tree is None:
        tree = _TREES[scene] = cKDTree(centers)
    return tree


def _unoccluded(scene: Scene, origins: np.ndarray, facet_ids: np.ndarray, dists: np.ndarray,
                centers: np.ndarray) -> np.ndarray:
    """(n,) bool: condition iv for n candidate (camera, facet) pairs, in one batched ray query.

    Each ray runs from the camera toward the facet centre. The first triangle it hits is kept if it is
    the target itself, or if its hit distance is at least ``d − tol``: a hit that far is the target's
    own surface reported on a coincident or touching face (embree decides hits in float32), never a
    real occluder. A centre is strictly inside its facet, so a ray aimed at it cannot slip through the
    target's own edges. Rays with no hit at all (float32 round-off near the target) count as visible.
    Note that a ray through an occluder's shared edge is caught only as far as embree is watertight.
    """
    directions = (centers[facet_ids] - origins) / dists[:, None]
    first = scene.mesh.ray.intersects_first(origins, directions)
    ok = (first == facet_ids) | (first < 0)
    other = np.flatnonzero(~ok)
    if len(other):
        tri = first[other]
        # Hit distance in float64 from the hit triangle's plane: t = n · (v0 − o) / (n · u).
        normals = scene.normals[tri]
        v0 = scene.vertices[scene.faces[tri, 0]]
        denom = np.einsum("ij,ij->i", normals, directions[other])
        numer = np.einsum("ij,ij->i", normals, v0 - origins[other])
        grazing = np.abs(denom) < _GRAZING
        # A ray lying in the hit triangle's plane runs along it before reaching the target: occluded.
        t = np.where(grazing, 0.0, numer / np.where(grazing, 1.0, denom))
        d = dists[other]
        ok[other] = t >= d - (OCCLUSION_RTOL * d + OCCLUSION_ATOL)
    return ok
