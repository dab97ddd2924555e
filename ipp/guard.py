"""The planner protocol guard (issue 25): every plan of every planner, a user's plug-in or a built-in, is checked
before it is flown. A plan that breaks the protocol (:class:`ipp.planners.base.Planner`) is never flown: the mission
raises :class:`ProtocolError`, one line naming the planner, the replan and the breach, and the sweep records the trial
as failed and goes on.

The breaches, checked in this order (the first found is the one named):

1. **mutated map**: the map's :meth:`fingerprint` (CRC-32 of the arrays that define its distribution: the mean and
   the covariance, or the low-rank map's coefficients) differs after ``plan()`` from before;
2. **global RNG**: numpy's legacy global state (``np.random.get_state()``) or the ``random`` module's state moved
   during ``plan()`` (randomness must come from the ``rng`` passed in, or trials stop being reproducible). The
   ``random`` module is checked only when the process runs one Python thread: in a multi-threaded host (a Dask
   worker's event loop draws from it for its timing jitter) a move cannot be attributed to the planner;
3. **malformed plan**: not an :class:`ipp.trajectory.Trajectory`, waypoints not (N, 4) with N >= 2, or NaN/inf in
   its waypoints, segment times, knot derivatives or coefficients, or a non-positive segment time;
4. **teleport**: the trajectory does not start at the UAV's position (more than :data:`START_ATOL` m from it);
5. **collision**: the trajectory fails the flight check (:meth:`ipp.planners.base.World.is_safe`: clearance below
   the UAV radius at some flight-check sample; the mission never repairs a planner's plan, the planner does, e.g.
   with :meth:`World.safe_trajectory`);
6. **out of reach**: the trajectory ends where the next replan could not leave: its end position (the trajectory
   at its duration) lies outside the flight box ``World.esdf.box`` (closed, up to :data:`ipp.ties.LENGTH_ATOL`), or
   no library viewpoint (other than the end itself) is in line of sight of it with the UAV radius
   (:func:`ipp.geometry.line_of_sight_many`, as :meth:`World.reachable` without its range limit).

Costs per replan: two fingerprints (:func:`ipp.map.dense.fingerprint`: for the dense map two integer passes over
the F×F covariance), the flight check (which the mission ran before as well) and one line-of-sight query to the
library. Measured on the 2224-facet tank (one BLAS thread, a loaded 2-core machine): fingerprint 19 ms, reach 7 ms,
the rest < 0.1 ms, i.e. ~45 ms per replan against 60 ms for one random-planner plan and ~1 s for an ipp plan.
"""

from __future__ import annotations

import random
import threading

import numpy as np

from ipp import ties
from ipp.geometry import line_of_sight_many
from ipp.trajectory import Trajectory

START_ATOL = 1e-6  # m: a trajectory starting farther than this from the UAV's position teleports it


class ProtocolError(RuntimeError):
    """A planner broke the planner protocol; its plan was not flown (one line: the planner, the replan, the breach)."""


def planner_name(planner) -> str:
    """The planner's ``name`` (the built-ins' and the config's), else its class name."""
    name = getattr(planner, "name", None)
    return name if isinstance(name, str) and name else type(planner).__name__


def _global_states() -> tuple:
    """numpy's legacy global RNG state and the ``random`` module's state (None with other Python threads running,
    module docstring), compared by :func:`_moved`."""
    kind, keys, position, has_gauss, gauss = np.random.get_state()  # noqa: NPY002 (reading it is the check)
    python = random.getstate() if threading.active_count() == 1 else None
    return (kind, keys.copy(), position, has_gauss, gauss), python


def _moved(before: tuple, after: tuple) -> str:
    """Which global RNG moved between two :func:`_global_states` ("" when neither)."""
    (kind, keys, *rest), python = before
    (kind_after, keys_after, *rest_after), python_after = after
    moved = []
    if kind != kind_after or not np.array_equal(keys, keys_after) or rest != rest_after:
        moved.append("numpy's global RNG (np.random)")
    if python is not None and python_after is not None and python != python_after:
        moved.append("the random module's RNG")
    return " and ".join(moved)


def malformed(plan) -> str:
    """Why ``plan`` is not a well-formed trajectory ("" when it is)."""
    if not isinstance(plan, Trajectory):
        return f"plan() returned a {type(plan).__name__}, expected an ipp.trajectory.Trajectory"
    waypoints = np.asarray(plan.waypoints)
    if waypoints.ndim != 2 or waypoints.shape[1] != 4 or len(waypoints) < 2:
        return f"its waypoints have shape {waypoints.shape}, expected (N, 4) [x, y, z, yaw] with N >= 2"
    for label, values in (("waypoints", waypoints), ("segment times", plan.segment_times),
                          ("knot derivatives", plan.knot_derivatives), ("coefficients", plan.coefficients)):
        if not np.issubdtype(np.asarray(values).dtype, np.number) or not np.isfinite(values).all():
            return f"its {label} hold NaN/inf, expected finite numbers"
    if not (np.asarray(plan.segment_times) > 0).all():
        return f"its segment times {np.asarray(plan.segment_times).tolist()} are not all > 0"
    return ""


def out_of_reach(world, end: np.ndarray) -> str:
    """Why a plan ending at position ``end`` (3,) is out of reach (module docstring, breach 6; "" when it is not)."""
    low, high = world.esdf.box
    if not (ties.at_least(end, low).all() and ties.at_most(end, high).all()):
        return (f"it ends at {np.round(end, 2).tolist()}, outside the flight box {np.round(low, 2).tolist()} .. "
                f"{np.round(high, 2).tolist()}")
    positions = world.library.positions
    others = positions[np.linalg.norm(positions - end, axis=1) > ties.LENGTH_ATOL]
    if not line_of_sight_many(world.esdf, end, others, world.radius).any():
        return (f"it ends at {np.round(end, 2).tolist()}, where no library viewpoint is in line of sight (the next "
                "replan could not leave)")
    return ""


def breach(world, gmap, start: np.ndarray, plan, fingerprint, states: tuple) -> str:
    """The first breach of the protocol (module docstring) by ``plan``, made from ``start`` (4,) on ``gmap`` whose
    fingerprint and global RNG states before ``plan()`` were ``fingerprint`` and ``states`` ("" when none)."""
    if gmap.fingerprint() != fingerprint:
        return "it mutated the map (mean or covariance changed during plan(); planners read the map, never write it)"
    moved = _moved(states, _global_states())
    if moved:
        return f"it drew from {moved} during plan(), expected draws from the rng passed in only"
    why = malformed(plan)
    if why:
        return why
    first = plan.sample(0.0).position
    if np.linalg.norm(first - start[:3]) > START_ATOL:
        return (f"its trajectory starts at {np.round(first, 2).tolist()}, {np.linalg.norm(first - start[:3]):.3g} m "
                f"from the UAV at {np.round(start[:3], 2).tolist()}")
    clearance = world.clearance(plan)
    if not ties.at_least(clearance, world.radius):
        return (f"its trajectory collides: clearance {clearance:.2f} m < the UAV radius {world.radius:.2f} m at the "
                "flight check (World.is_safe; World.safe_trajectory makes a plan safe)")
    return out_of_reach(world, plan.sample(plan.duration).position)


def checked_plan(planner, world, gmap, start: np.ndarray, elapsed: float, remaining: float,
                 rng: np.random.Generator, where: str) -> Trajectory:
    """``planner.plan(world, gmap, start, elapsed, remaining, rng)``, guarded: the plan if it keeps the protocol,
    else :class:`ProtocolError` naming the planner, ``where`` (e.g. "replan 3") and the breach. The planner gets a
    copy of ``start`` (4,), so the mission's own pose cannot be changed by it."""
    start = np.array(start, dtype=float)
    fingerprint, states = gmap.fingerprint(), _global_states()
    plan = planner.plan(world, gmap, start.copy(), elapsed, remaining, rng)
    why = breach(world, gmap, start, plan, fingerprint, states)
    if why:
        raise ProtocolError(f"planner {planner_name(planner)!r} broke the planner protocol at {where} "
                            f"(t = {elapsed:.2f} s): {why}; its plan was not flown")
    return plan
