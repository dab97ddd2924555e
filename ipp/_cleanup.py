"""Clean-up of a boolean union's triangles (the airliner, :mod:`ipp._airliner`): the union cuts part triangles
along the intersection curves into slivers; edge collapses, flips and splits on the closed manifold mesh mend
them without moving any vertex, so the facets (the map's cells) keep similar sizes and shapes."""

from __future__ import annotations

import numpy as np
import trimesh


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross over the last axis of 3-vectors, without its per-call overhead (hot in the clean-up)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def aspect(triangles: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (...) longest edge squared over area, scaled so an equilateral triangle gives 1."""
    edges = triangles - np.roll(triangles, 1, axis=-2)
    longest = np.max(np.sum(edges**2, axis=-1), axis=-1)
    area = 0.5 * np.linalg.norm(cross(edges[..., 0, :], edges[..., 1, :]), axis=-1)
    with np.errstate(divide="ignore"):
        return np.where(area > 0, np.sqrt(3) * longest / (4 * np.maximum(area, 1e-300)), np.inf)


class Cleaner:
    """Edge collapses, flips and splits on a closed manifold mesh; no vertex ever moves.

    A collapse moves a vertex onto a neighbour only if it and the vertices collapsed into it before stay
    within ``tolerance`` of the new triangles (creases such as the wing-body junction survive) and no
    face folds or grows past ``max_area``; a flip only replaces the diagonal of a near-planar quad;
    splits put new vertices on existing edges. Each step must not worsen the triangles it touches
    beyond a well-shaped aspect of 3, and mending steps must improve them, so the passes terminate.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, tolerance: float, max_area: float):
        self.v = np.asarray(vertices, dtype=float)
        self.f = np.array(faces, dtype=np.int64)
        self.alive = np.ones(len(self.f), dtype=bool)
        self.tolerance = tolerance
        self.max_area = max_area  # m², no collapse may grow a triangle beyond this (map cells stay even)
        self.vf = [set() for _ in range(len(self.v))]
        for k, face in enumerate(self.f):
            for x in face:
                self.vf[x].add(k)
        # Vertices each vertex stands for: collapsed ones must stay near the surface around it.
        self.gone = [{x} for x in range(len(self.v))]

    def neighbours(self, x: int) -> set:
        return {y for k in self.vf[x] for y in self.f[k]} - {x}

    def mesh(self) -> trimesh.Trimesh:
        mesh = trimesh.Trimesh(self.v, self.f[self.alive], process=False)
        mesh.remove_unreferenced_vertices()
        return mesh

    # -- collapses ----------------------------------------------------------------------------------

    def collapse_result(self, x: int, y: int):
        """Faces after moving ``x`` onto ``y`` as (kept face ids, new corner triples), or None if the
        collapse would pinch the surface, move it by more than the tolerance or fold a face."""
        shared = self.vf[x] & self.vf[y]
        if len(shared) != 2 or self.neighbours(x) & self.neighbours(y) != (
                {z for k in shared for z in self.f[k]} - {x, y}):
            return None  # not the link condition: the collapse would pinch the surface
        kept = sorted(self.vf[x] - shared)
        corners = np.where(self.f[kept] == x, y, self.f[kept])
        if self.deviation(self.gone[x], self.v[corners]) > self.tolerance:
            return None
        old, new = self.v[self.f[kept]], self.v[corners]
        n_old = cross(old[:, 1] - old[:, 0], old[:, 2] - old[:, 0])
        n_new = cross(new[:, 1] - new[:, 0], new[:, 2] - new[:, 0])
        cos = np.einsum("ij,ij->i", n_old, n_new) / np.maximum(
            np.linalg.norm(n_old, axis=1) * np.linalg.norm(n_new, axis=1), 1e-300)
        if np.any(cos < 0.5) or np.max(np.linalg.norm(n_new, axis=1)) > 2 * self.max_area:
            return None
        return kept, corners, shared

    def deviation(self, points: set, triangles: np.ndarray) -> float:
        """Largest distance from the vertices ``points`` to the triangles (T, 3, 3) replacing them."""
        p = self.v[sorted(points)]
        tri = np.repeat(triangles, len(p), axis=0)
        closest = trimesh.triangles.closest_point(tri, np.tile(p, (len(triangles), 1)))
        distance = np.linalg.norm(closest - np.tile(p, (len(triangles), 1)), axis=1)
        return float(distance.reshape(len(triangles), len(p)).min(axis=0).max())

    def collapse(self, x: int, y: int, result) -> None:
        kept, corners, shared = result
        self.f[kept] = corners
        for k in shared:
            self.alive[k] = False
            for z in self.f[k]:
                self.vf[z].discard(k)
        self.vf[y] |= self.vf[x]
        self.vf[x] = set()
        self.gone[y] |= self.gone[x]

    def candidate_edges(self, min_length: float, max_aspect: float) -> np.ndarray:
        """(E, 2) unique edges shorter than ``min_length`` or on a triangle worse than ``max_aspect``,
        shortest first."""
        faces = self.f[self.alive]
        bad = aspect(self.v[faces]) > max_aspect
        edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
        lengths = np.linalg.norm(self.v[edges[:, 0]] - self.v[edges[:, 1]], axis=1)
        keep = (lengths < min_length) | np.tile(bad, 3)
        edges, index = np.unique(edges[keep], axis=0, return_index=True)
        return edges[np.argsort(lengths[keep][index], kind="stable")]

    def collapse_pass(self, min_length: float, max_aspect: float) -> int:
        """Collapse short edges and edges of bad triangles, shortest first, when no triangle gets
        worse than the worst it replaces (or 3, a well-shaped triangle). Returns the number done."""
        done = 0
        for a, b in self.candidate_edges(min_length, max_aspect):
            if not self.vf[a] & self.vf[b]:
                continue  # an endpoint already went in an earlier collapse
            before = np.max(aspect(self.v[self.f[sorted(self.vf[a] | self.vf[b])]]))
            best = None
            for x, y in ((a, b), (b, a)):
                result = self.collapse_result(x, y)
                if result is not None:
                    after = np.max(aspect(self.v[result[1]]))
                    limit = max(3.0, before) if np.linalg.norm(self.v[a] - self.v[b]) < min_length \
                        else 0.95 * before  # a long edge goes only to mend a bad triangle
                    if after <= limit and (best is None or after < best[0]):
                        best = (after, x, y, result)
            if best is not None:
                self.collapse(*best[1:])
                done += 1
        return done

    # -- caps -------------------------------------------------------------------------------------

    def cap_pass(self, max_aspect: float) -> int:
        """Remove flat "cap" triangles (one angle near 180°) worse than ``max_aspect``: split the long
        edge at the foot of the opposite vertex, then collapse that vertex onto the split point. A
        crease along the long edge stays where it is. Returns the number done."""
        done = 0
        faces = np.flatnonzero(self.alive)
        for k in faces[aspect(self.v[self.f[faces]]) > max_aspect]:
            if not self.alive[k]:
                continue
            corners = self.v[self.f[k]]
            lengths = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)  # edge i -> i+1
            i = int(np.argmax(lengths))
            a, b, apex = self.f[k][i], self.f[k][(i + 1) % 3], self.f[k][(i + 2) % 3]
            t = (self.v[apex] - self.v[a]) @ (self.v[b] - self.v[a]) / lengths[i] ** 2
            if not 0.2 < t < 0.8:
                continue  # not a cap: a needle, left to the collapses
            before = np.max(aspect(self.v[self.f[sorted(self.vf[a] | self.vf[b] | self.vf[apex])]]))
            p = self.split(a, b, t)
            result = self.collapse_result(apex, p)
            if result is not None and np.max(aspect(self.v[result[1]])) < 0.95 * before:
                self.collapse(apex, p, result)
                done += 1
            else:
                self.collapse(p, a, self.collapse_result_unchecked(p, a))  # undo the split exactly
        return done

    def split_pass(self, max_area: float) -> int:
        """Halve an edge of triangles larger than ``max_area`` (the strips where a wing leaves the body
        keep large pieces of long triangles), the edge whose four new triangles are best shaped, if
        none of those is worse than aspect 3. Returns the number done."""
        done = 0
        faces = np.flatnonzero(self.alive)
        tri = self.v[self.f[faces]]
        area = 0.5 * np.linalg.norm(cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        for k in faces[area > max_area]:
            best = None
            for i in range(3):
                a, b = self.f[k][i], self.f[k][(i + 1) % 3]
                middle = (self.v[a] + self.v[b]) / 2
                opposite = [z for j in self.vf[a] & self.vf[b] for z in self.f[j] if z not in (a, b)]
                halves = np.array([[self.v[end], middle, self.v[z]] for end in (a, b) for z in opposite])
                worst = np.max(aspect(halves))
                if worst <= 3.0 and (best is None or worst < best[0]):
                    best = (worst, a, b)
            if best is not None:
                self.split(best[1], best[2], 0.5)
                done += 1
        return done

    def split(self, a: int, b: int, t: float) -> int:
        """Insert a vertex on edge a-b at fraction ``t``, splitting both faces there; returns its id."""
        p = len(self.v)
        self.v = np.vstack([self.v, self.v[a] + t * (self.v[b] - self.v[a])])
        self.vf.append(set())
        self.gone.append({p})
        new_faces = []
        for k in sorted(self.vf[a] & self.vf[b]):
            face = list(self.f[k])
            i = face.index(a)
            if face[(i + 1) % 3] != b:
                i = face.index(b)  # this face runs b -> a
            first, second, opposite = face[i], face[(i + 1) % 3], face[(i + 2) % 3]
            self.vf[second].discard(k)
            self.f[k] = (first, p, opposite)
            self.vf[p].add(k)
            new_faces.append((p, second, opposite))
        start = len(self.f)
        self.f = np.vstack([self.f, new_faces])
        self.alive = np.append(self.alive, np.ones(len(new_faces), dtype=bool))
        for k, face in enumerate(new_faces, start=start):
            for z in face:
                self.vf[z].add(k)
        return p

    def collapse_result_unchecked(self, x: int, y: int):
        shared = self.vf[x] & self.vf[y]
        kept = sorted(self.vf[x] - shared)
        return kept, np.where(self.f[kept] == x, y, self.f[kept]), shared

    # -- flips --------------------------------------------------------------------------------------

    def flip_pass(self, max_aspect: float) -> int:
        """Flip diagonals of near-planar quads where that lowers the worse triangle's aspect, trying the
        edges of triangles worse than ``max_aspect``. Returns the number done."""
        done = 0
        for a, b in self.candidate_edges(0.0, max_aspect):
            shared = sorted(self.vf[a] & self.vf[b])
            if len(shared) == 2 and self.try_flip(a, b, *shared):
                done += 1
        return done

    def try_flip(self, a: int, b: int, k1: int, k2: int) -> bool:
        f1, f2 = list(self.f[k1]), list(self.f[k2])
        if f1[(f1.index(a) + 1) % 3] != b:
            f1, f2, k1, k2 = f2, f1, k2, k1  # f1 runs a -> b, f2 runs b -> a
        c = f1[(f1.index(a) + 2) % 3]
        d = f2[(f2.index(b) + 2) % 3]
        if c == d or d in self.neighbours(c):
            return False
        plane1, plane2 = self.planes_of((a, b, c)), self.planes_of((b, a, d))
        if abs(plane1[:3] @ self.v[d] - plane1[3]) > self.tolerance or \
                abs(plane2[:3] @ self.v[c] - plane2[3]) > self.tolerance:
            return False
        new = np.array([[c, a, d], [d, b, c]])
        old_normal = plane1[:3] + plane2[:3]
        for tri in new:
            n = self.planes_of(tri)[:3]
            if n @ old_normal < 0.9 * np.linalg.norm(old_normal):
                return False  # a reflex quad: the new diagonal would fold over
        if np.max(aspect(self.v[new])) >= 0.95 * np.max(aspect(self.v[[f1, f2]])):
            return False
        for z in (a, b):
            self.vf[z] -= {k1, k2}
        self.f[k1], self.f[k2] = new
        for k, tri in ((k1, new[0]), (k2, new[1])):
            for z in tri:
                self.vf[z].add(k)
        return True

    def planes_of(self, tri) -> np.ndarray:
        p = self.v[list(tri)]
        n = cross(p[1] - p[0], p[2] - p[0])
        n /= max(np.linalg.norm(n), 1e-300)
        return np.append(n, n @ p[0])
