"""Per-image frames of a mission: what each image saw and the map after fusing it (for the trial viewer).

For every image k of a mission :class:`Frames` keeps its time, the facets it saw and the map after fusing it
(mean and variance as float32 (F,) each). In memory that is 8·F bytes per image, less than the map itself
holds. On disk a trial keeps at most :func:`frame_cap` of the map frames (``records.frames`` = all | N,
bounded by ``records.frames_mb``), evenly spaced in time (:meth:`Frames.spaced`), and the facets seen by
every image as a ragged array (all images' facet ids concatenated, cut by offsets).

It reads only ``gmap.mean`` and ``gmap.variance`` of a map, so any map class with those two (F,) arrays works.
"""

from __future__ import annotations

import numpy as np

BYTES_PER_FACET = 8  # float32 mean + float32 variance per facet and frame


def frame_cap(frames, frames_mb: float, n_facets: int) -> int:
    """How many map frames a trial keeps on disk: ``frames`` ("all" or an int N ≥ 2), bounded by ``frames_mb``
    (MB of raw float32 mean + variance, 8·F bytes per frame; at least 2 frames: the first and the final map).

    Raises ValueError naming the bad setting."""
    if isinstance(frames_mb, bool) or not isinstance(frames_mb, int | float) or not 0 < frames_mb < np.inf:
        raise ValueError(f"records.frames_mb={frames_mb!r}, expected a positive finite number of MB")
    by_size = max(2, int(frames_mb * 1e6 // (BYTES_PER_FACET * max(int(n_facets), 1))))
    if frames == "all":
        return by_size
    if isinstance(frames, bool) or not isinstance(frames, int | np.integer) or frames < 2:
        raise ValueError(f"records.frames={frames!r}, expected 'all' or an int >= 2 (map frames kept per trial)")
    return min(int(frames), by_size)


class Frames:
    """Every image of one mission: ``times`` (K,) s; ``seen`` list of K int32 arrays (unique facet ids each
    image saw); ``mean``, ``variance`` lists of K float32 (F,) arrays, the map after fusing that image."""

    def __init__(self):
        self.times: list[float] = []
        self.seen: list[np.ndarray] = []
        self.mean: list[np.ndarray] = []
        self.variance: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.times)

    def add(self, t: float, facets: np.ndarray, gmap) -> None:
        """Record an image at ``t`` (s) that saw ``facets`` (m,), and the map ``gmap`` after fusing it."""
        self.times.append(float(t))
        self.seen.append(np.unique(np.asarray(facets, dtype=np.int64)).astype(np.int32))
        self.mean.append(np.asarray(gmap.mean, dtype=np.float32).copy())
        self.variance.append(np.asarray(gmap.variance, dtype=np.float32).copy())

    def ragged(self) -> tuple[np.ndarray, np.ndarray]:
        """``(seen (S,) int32, offsets (K + 1,) int64)``: image k saw ``seen[offsets[k]:offsets[k + 1]]``."""
        lengths = [len(s) for s in self.seen]
        offsets = np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)]).astype(np.int64)
        return (np.concatenate(self.seen) if self.seen else np.zeros(0, np.int32)), offsets

    def spaced(self, cap: int) -> np.ndarray:
        """(M,) sorted image indices, M ≤ ``cap``: all images if there are at most ``cap``, else for each of
        ``cap`` evenly spaced times from the first to the last image the last image at or before it (so the
        first and the final map are always kept)."""
        times = np.asarray(self.times)
        if len(times) <= cap:
            return np.arange(len(times))
        targets = np.linspace(times[0], times[-1], int(cap))
        picked = np.searchsorted(times, targets + 1e-9, side="right") - 1
        picked[-1] = len(times) - 1
        return np.unique(np.clip(picked, 0, len(times) - 1))
