"""Zero flown collisions (issue 12): the flight check, its repair and replacement, the mission's refusal to
fly a colliding plan (the protocol guard, ipp.guard), and real multi-trial sweeps of every planner on the tank and
the airliner."""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh

from ipp.fields import heat
from ipp.geometry import line_of_sight
from ipp.guard import ProtocolError
from ipp.mission import run_mission
from ipp.planners import PLANNERS, World
from ipp.planners import base as planners_base
from ipp.planners.base import FLIGHT_SPACING, CollisionError
from ipp.priors import mgp

ROOT = Path(__file__).resolve().parents[1]
HIDDEN_DIP = math.sqrt(3) * FLIGHT_SPACING / 2  # the most the ESDF can dip between two flight-check samples
ESDF_ERROR = 0.1  # m: the ESDF's largest error within 1 m outside the surface (ipp.geometry's docstring)


@pytest.fixture(scope="module")
def world(small_tank):
    return World.build(small_tank)


def random_routes(world, count, seed=0):
    """Routes (4, 4) as the random planner draws them: library poses, each in line of sight of the last."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        route = [world.library.poses[rng.integers(len(world.library))]]
        while len(route) < 4:
            candidates = np.flatnonzero(world.reachable(route[-1], 16.0))
            route.append(world.library.poses[rng.choice(candidates)])
        yield np.array(route)


@pytest.fixture(scope="module")
def colliding_route(world):
    """Waypoints in line of sight pairwise whose polynomial bulges into an obstacle (the bug of issue 12)."""
    for route in random_routes(world, 2000):
        if not world.is_safe(world.trajectory(route)):
            return route
    raise AssertionError("no colliding polynomial among 2000 random routes")


def brute_clearance(world, trajectory, step=1e-3):
    """The ESDF along the trajectory sampled every ~``step`` m (a reference 20× denser than the check)."""
    peak = np.linalg.norm(trajectory.sample(np.linspace(0, trajectory.duration, 20001)).velocity, axis=1).max()
    times = np.linspace(0.0, trajectory.duration, int(trajectory.duration * peak / step) + 2)
    return world.esdf(trajectory.evaluate(times)[:, :3])


def test_flight_check_samples_densely_and_bounds_what_hides_between_samples(world, colliding_route):
    trajectories = [world.trajectory(route) for route in random_routes(world, 4, seed=1)]
    trajectories += [world.trajectory(colliding_route)]
    for trajectory in trajectories:
        times, values = world.clearances(trajectory)
        positions = trajectory.evaluate(times)[:, :3]
        assert times[0] == 0.0 and times[-1] == trajectory.duration
        assert np.linalg.norm(np.diff(positions, axis=0), axis=1).max() <= FLIGHT_SPACING
        np.testing.assert_array_equal(values, world.esdf(positions))
        reference = brute_clearance(world, trajectory).min()
        assert reference - 1e-9 <= world.clearance(trajectory) <= reference + HIDDEN_DIP
        assert world.is_safe(trajectory) == (world.clearance(trajectory) >= world.radius)
    cut = trajectories[0].duration / 2  # the part flown before the budget ends: a subset of the same samples
    times, values = world.clearances(trajectories[0])
    assert world.clearance(trajectories[0], cut) == values[times <= cut].min() >= world.clearance(trajectories[0])


def test_a_bulging_polynomial_is_repaired_through_the_same_waypoints(world, colliding_route):
    polynomial = world.trajectory(colliding_route)
    repaired, note = world.ensure_safe(polynomial)
    assert world.clearance(polynomial) < world.radius <= world.clearance(repaired)
    assert note.startswith(("trajectory repaired", "trajectory replaced"))
    assert f"clearance {world.clearance(polynomial):.2f} m < radius 0.60 m" in note
    # Every original waypoint is still visited, in order (repair adds midpoints, replacement nothing).
    visited = [int(np.flatnonzero((repaired.waypoints == w).all(axis=1))[0]) for w in colliding_route]
    assert visited == sorted(visited) and visited[0] == 0 and visited[-1] == len(repaired.waypoints) - 1
    assert world.ensure_safe(repaired) == (repaired, "")  # a safe trajectory is flown as it is


def test_straight_replacement_follows_the_segments_at_rest_at_each_waypoint(world, colliding_route, monkeypatch):
    monkeypatch.setattr(planners_base, "REPAIR_ROUNDS", 0)
    straight, note = world.ensure_safe(world.trajectory(colliding_route))
    assert note.startswith("trajectory replaced by straight rest-to-rest segments")
    assert world.is_safe(straight)
    np.testing.assert_array_equal(straight.waypoints, colliding_route)
    for a, b, t0, t1 in zip(colliding_route[:-1], colliding_route[1:], straight.times[:-1], straight.times[1:],
                            strict=True):
        assert line_of_sight(world.esdf, a[:3], b[:3], world.radius)
        inside = straight.evaluate(np.linspace(t0, t1, 101))[:, :3]
        along = (inside - a[:3]) @ (b[:3] - a[:3]) / np.sum((b[:3] - a[:3]) ** 2)
        np.testing.assert_allclose(inside, a[:3] + along[:, None] * (b[:3] - a[:3]), atol=1e-9)  # on the line
        assert np.all(np.diff(along) >= -1e-12) and along[0] == pytest.approx(0) and along[-1] == pytest.approx(1)
    np.testing.assert_allclose(straight.evaluate(straight.times, order=1), 0.0, atol=1e-9)  # at rest at each


def test_nothing_safe_raises_instead_of_flying(world):
    through = np.array([[10.0, 0.0, 8.0, 0.0], [-10.0, 0.0, 8.0, 0.0]])  # straight through the tank
    with pytest.raises(CollisionError, match=r"no collision-free trajectory through 2 waypoints: clearance -\d"):
        world.safe_trajectory(through)


class Scripted:
    """A third-party planner: flies the given waypoints once, unchecked, then short hops to the first one."""

    name = "scripted"

    def __init__(self, world, route):
        self.world, self.route = world, route

    def plan(self, world, gmap, start, elapsed, remaining, rng):
        route = self.route if len(self.route) else np.array([start, start + [0.0, 0.0, 0.5, 0.0]])
        self.route = []
        return world.trajectory(np.vstack([start, route[1:]]))


def test_mission_refuses_a_colliding_plan_in_one_line_naming_the_planner(world, colliding_route):
    """A third-party planner's colliding plan is never flown: the protocol guard's flight check (ipp.guard) fails
    the mission with one line naming the planner, the replan and the clearance. (Before issue 25 the mission
    repaired such a plan and flew it, a counted fallback; a planner makes its plans safe itself, e.g. with
    World.safe_trajectory, as the built-ins do.)"""
    prior, truth = mgp(world.scene), heat(world.scene, 0)
    rngs = [np.random.default_rng(s) for s in (1, 2)]
    through = np.array([[10.0, 0.0, 8.0, 0.0], [-10.0, 0.0, 8.0, 0.0]])  # straight through the tank
    for route in (colliding_route, through):
        clearance = world.clearance(world.trajectory(route))
        with pytest.raises(ProtocolError) as caught:
            run_mission(world, Scripted(world, route), prior, truth, 15.0, *rngs, start=route[0])
        assert str(caught.value) == (
            f"planner 'scripted' broke the planner protocol at replan 1 (t = 0.00 s): its trajectory collides: "
            f"clearance {clearance:.2f} m < the UAV radius 0.60 m at the flight check (World.is_safe; "
            "World.safe_trajectory makes a plan safe); its plan was not flown")


class Recording:
    """Wraps a planner and keeps every trajectory it returns."""

    def __init__(self, planner):
        self.planner, self.flown = planner, []
        self.name = planner.name

    @property
    def notes(self):
        return self.planner.notes

    def plan(self, *args):
        self.flown.append(self.planner.plan(*args))
        return self.flown[-1]


@pytest.mark.parametrize("name", ["ipp", "coverage", "random"])
def test_flown_trajectories_clear_the_exact_mesh_by_the_radius_less_the_esdf_error(world, name):
    """The margin in the other direction: the ESDF is a model of the mesh distance. Against the exact
    distance (trimesh closest points, the box and ground planes), no flown sample comes closer than the
    radius less the ESDF's documented error plus the dip hidden between the check's samples."""
    planner = Recording(PLANNERS[name](**({"iterations": 4} if name == "ipp" else {})))
    rngs = np.random.default_rng(3), np.random.default_rng(4)
    result = run_mission(world, planner, mgp(world.scene), heat(world.scene, 0), 40.0, *rngs)
    assert min(record["clearance"] for record in result.records) >= world.radius
    for trajectory in planner.flown:
        positions = trajectory.evaluate(world.clearances(trajectory)[0])[:, :3]
        _, mesh_distance, _ = trimesh.proximity.closest_point(world.scene.mesh, positions)
        exact = np.minimum(mesh_distance, world.esdf.obstacle_distance(positions))
        assert exact.min() >= world.radius - ESDF_ERROR - HIDDEN_DIP


def sweep(results, *overrides):
    """``python -m ipp.sweep`` as a user runs it (2 joblib workers), in its own process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-m", "ipp.sweep", f"results_dir={results}", "n_jobs=2", *overrides],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"sweep failed ({done.returncode}):\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return pd.read_parquet(results)


# Trials picked so that the code before issue 12 fails (its midpoint repair gave up after 4 rounds and the
# mission flew the result): random trial 8 flew clearance 0.50 m on the 400-facet tank at 120 s, and trial 7
# 0.35 m and 0.20 m in its first two replans on the 1000-facet airliner.
@pytest.mark.parametrize("scene", [
    ["scene.facets=400", "budget=120", "trial=5,8"],
    # slow (about 40 s alone): the Fig. 8 recipe checks the airliner's clearance over 30 trials (README)
    pytest.param(["scene=airliner", "scene.facets=1000", "budget=60", "trial=0,7"], marks=pytest.mark.slow),
], ids=["tank", "airliner"])
def test_a_real_sweep_of_every_planner_never_flies_below_the_radius(tmp_path, scene):
    table = sweep(tmp_path / "results", "planner=ipp,coverage,random", *scene)
    assert table.groupby("planner").trial.nunique().to_dict() == {p: 2 for p in ("coverage", "ipp", "random")}
    assert table.replan.max() > 3  # several replans per trial
    assert table.clearance.min() >= 0.6, table.groupby(["planner", "trial"]).clearance.min().to_dict()
