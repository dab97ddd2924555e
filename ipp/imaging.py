"""When and in which pose the camera images along a trajectory: the mission's clock and image yaw
(``mission.clock``, ``mission.yaw``), one home for the mission (:func:`ipp.mission.run_mission`) and the
planners' objective (:class:`ipp.planners.base.Objective`), which both read it from ``World.imaging`` so that a
planner scores the images the mission will take.

- ``clock="continuous"`` (the paper, ours): one camera clock over the whole mission, an image every 1/f s from
  t = 0; a new trajectory's first image is the clock's next tick after the time it starts.
- ``clock="per_trajectory"`` (the authors' code): every trajectory is sampled from its own t = 0, so a
  replanning planner also images the start of every new trajectory (one extra image per replan; the start
  pose of the mission is imaged twice at t = 0).
- ``yaw="trajectory"`` (ours): an image has the trajectory's yaw at its time.
- ``yaw="best_per_image"`` (the authors' code): the best yaw (the world's best-yaw table) recomputed at every
  image's position; the UAV still flies the trajectory's yaw.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ipp.trajectory import Trajectory

CLOCKS = ("continuous", "per_trajectory")
YAWS = ("trajectory", "best_per_image")


def next_measurement_offset(elapsed: float, period: float) -> float:
    """Seconds from ``elapsed`` to the next image of a clock that fires at 0, period, 2·period, ...

    Strictly after ``elapsed``: the image at ``elapsed`` itself was taken at the end of the last trajectory.
    """
    return period * (math.floor(elapsed / period + 1e-9) + 1) - elapsed


@dataclass(frozen=True)
class Imaging:
    """The mission's camera clock and image yaw (see the module docstring); validated on construction."""

    clock: str = "continuous"
    yaw: str = "trajectory"

    def __post_init__(self):
        if self.clock not in CLOCKS:
            raise ValueError(f"mission.clock={self.clock!r}, expected one of {', '.join(CLOCKS)}")
        if self.yaw not in YAWS:
            raise ValueError(f"mission.yaw={self.yaw!r}, expected one of {', '.join(YAWS)}")

    def first_image(self, elapsed: float, period: float) -> float:
        """Seconds from the start of a trajectory begun at mission time ``elapsed`` to its first image."""
        return 0.0 if self.clock == "per_trajectory" else next_measurement_offset(elapsed, period)

    def oriented(self, poses: np.ndarray, best_yaw: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """(M, 4) image poses from the UAV's poses (M, 4): their own yaw, or ``best_yaw(positions (M, 3))``."""
        poses = np.array(poses, dtype=float).reshape(-1, 4)
        if self.yaw == "best_per_image" and len(poses):
            poses[:, 3] = best_yaw(poses[:, :3])
        return poses

    def images(self, trajectory: Trajectory, frequency: float, first: float,
               best_yaw: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Times (M,) from the trajectory's start and image poses (M, 4): every 1/``frequency`` s from
        ``first`` (:meth:`first_image`) up to the trajectory's end, oriented by :meth:`oriented`."""
        times, poses = trajectory.measurement_poses(frequency, first)
        return times, self.oriented(poses, best_yaw)
