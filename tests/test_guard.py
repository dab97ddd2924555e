"""The planner protocol guard (ipp.guard, issue 25): one small planner per breach, each caught before its plan is
flown with a one-line error naming the planner and the breach (the map as the planner left it, nothing fused after);
an honest planner that experiments on a copy of the map passes; and in a real sweep a breaking plug-in's trial fails
while the others complete."""

import json
import os
import random
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from ipp.fields import heat
from ipp.geometry import departure_clearance, line_of_sight_many
from ipp.guard import ProtocolError, out_of_reach
from ipp.map.dense import GaussianMap
from ipp.map.lowrank import LowRankMap
from ipp.mission import run_mission
from ipp.planners import World
from ipp.priors import mgp
from ipp.trajectory import Trajectory

pytestmark = pytest.mark.usefixtures("one_blas_thread")


@pytest.fixture(scope="module")
def setup(small_tank):
    return World.build(small_tank), mgp(small_tank), heat(small_tank, 0)


def hop(world, start):
    """A good plan: straight, at rest at both ends, to the first library viewpoint in sight within 16 m."""
    target = world.library.poses[np.flatnonzero(world.reachable(start, 16.0))[0]]
    return world.straight_trajectory(np.array([start, target]))


def near_wall(world, start):
    """A point on the way from ``start`` to the tank's axis whose clearance is between the UAV radius and
    :func:`departure_clearance` (bisection on the ESDF): safe to fly to, impossible to leave by line of sight."""
    goal = (world.radius + departure_clearance(world.radius)) / 2
    axis = np.array([0.0, 0.0, start[2]])
    low, high = 0.0, 1.0  # fraction of the way to the axis: clearance above the goal at low, below at high
    for _ in range(60):
        middle = (low + high) / 2
        low, high = (middle, high) if world.esdf(start[:3] + middle * (axis - start[:3]))[0] > goal else (low, middle)
    return start[:3] + low * (axis - start[:3])


def mutate_mean(world, gmap, start, rng):
    gmap.mean[:] = gmap.mean + 0.1
    return hop(world, start)


def fuse_into_map(world, gmap, start, rng):
    gmap.fuse_covariance(np.array([0, 1]), np.array([0.01, 0.01]))
    return hop(world, start)


def numpy_global(world, gmap, start, rng):
    np.random.random()  # noqa: NPY002 (the breach under test)
    return hop(world, start)


def random_module(world, gmap, start, rng):
    random.random()
    return hop(world, start)


def nan_waypoints(world, gmap, start, rng):
    good = hop(world, start)
    return Trajectory(good.segment_times, good.knot_derivatives, good.derivative, waypoints=np.full((2, 4), np.nan))


def wrong_shape(world, gmap, start, rng):
    good = hop(world, start)
    return Trajectory(good.segment_times, good.knot_derivatives, good.derivative, waypoints=np.zeros((2, 3)))


def not_a_trajectory(world, gmap, start, rng):
    return np.array([start, start + [0.0, 0.0, 1.0, 0.0]])


def teleport(world, gmap, start, rng):
    return hop(world, world.library.poses[0])


def collide(world, gmap, start, rng):
    return world.trajectory(np.array([start, [-start[0], -start[1], start[2], start[3]]]))  # through the tank


def dead_end(world, gmap, start, rng):
    return world.straight_trajectory(np.array([start, [*near_wall(world, start), start[3]]]))


BREACHES = {
    mutate_mean: "it mutated the map (mean or covariance changed during plan(); planners read the map, never write it)",
    fuse_into_map: "it mutated the map (mean or covariance changed during plan(); planners read the map, never write "
                   "it)",
    numpy_global: "it drew from numpy's global RNG (np.random) during plan(), expected draws from the rng passed in "
                  "only",
    random_module: "it drew from the random module's RNG during plan(), expected draws from the rng passed in only",
    nan_waypoints: "its waypoints hold NaN/inf, expected finite numbers",
    wrong_shape: r"its waypoints have shape (2, 3), expected (N, 4) [x, y, z, yaw] with N >= 2",
    not_a_trajectory: "plan() returned a ndarray, expected an ipp.trajectory.Trajectory",
    teleport: "its trajectory starts at ",
    collide: "its trajectory collides: clearance ",
    dead_end: "where no library viewpoint is in line of sight (the next replan could not leave)",
}


class Breaking:
    """A test planner: plans ``good`` times well (a hop), then returns ``breach(world, gmap, start, rng)``; it keeps
    the map it was given and the map's mean and variance before and after the breach."""

    def __init__(self, breach, good: int = 0):
        self.breach, self.good, self.calls, self.notes, self.name = breach, good, 0, [], "breaking"

    def plan(self, world, gmap, start, elapsed, remaining, rng):
        self.calls += 1
        if self.calls <= self.good:
            return hop(world, start)
        self.gmap, self.before = gmap, (gmap.mean.copy(), gmap.variance)
        plan = self.breach(world, gmap, start, rng)
        self.after = (gmap.mean.copy(), gmap.variance)
        return plan


@pytest.mark.parametrize("breach", list(BREACHES), ids=[b.__name__ for b in BREACHES])
def test_each_breach_is_caught_in_one_line_and_never_flown(setup, breach, monkeypatch):
    """On the code before the guard none of these raise ProtocolError (it did not exist; the mission repaired the
    colliding plan, flew the others or failed with a multi-line numpy error). The process is taken as the
    one-thread host the random module's check needs (a pytest-xdist worker runs execnet's thread beside the
    tests); test_another_threads_draws_from_random_are_not_the_planners tests the rule for other threads."""
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    world, prior, truth = setup
    planner = Breaking(breach)
    with pytest.raises(ProtocolError) as caught:
        run_mission(world, planner, prior, truth, 15.0, np.random.default_rng(1), np.random.default_rng(2))
    message = str(caught.value)
    head = "planner 'breaking' broke the planner protocol at replan 1 (t = 0.00 s): "
    assert "\n" not in message and message.startswith(head) and message.endswith("; its plan was not flown")
    assert BREACHES[breach] in message[len(head):]
    assert planner.calls == 1  # not asked again, nothing flown: the map is as the planner left it
    np.testing.assert_array_equal(planner.gmap.mean, planner.after[0])
    np.testing.assert_array_equal(planner.gmap.variance, planner.after[1])
    if breach not in (mutate_mean, fuse_into_map):
        np.testing.assert_array_equal(planner.gmap.mean, planner.before[0])
        np.testing.assert_array_equal(planner.gmap.variance, planner.before[1])


def test_a_breach_mid_mission_names_its_replan_and_time(setup):
    """Two good hops are flown and fused; the third plan collides: the error names replan 3 and its start time, and
    nothing is fused after it."""
    world, prior, truth = setup
    planner = Breaking(collide, good=2)
    with pytest.raises(ProtocolError, match=r"^planner 'breaking' broke the planner protocol at replan 3 \(t = "
                                            r"(\d+\.\d\d) s\): its trajectory collides") as caught:
        run_mission(world, planner, prior, truth, 60.0, np.random.default_rng(1), np.random.default_rng(2))
    t = float(str(caught.value).split("(t = ")[1].split(" s)")[0])
    first = hop(world, world.scene.start)
    end = first.sample(first.duration)
    second = hop(world, np.append(end.position, end.yaw))
    assert t == pytest.approx(round(first.duration + second.duration, 2), abs=1e-9)
    np.testing.assert_array_equal(planner.gmap.mean, planner.before[0])


def test_the_precondition_of_the_dead_end_and_the_flight_box(setup):
    """The dead end's hop passes the flight check (so it is the reach that fails), and its end is a true dead end:
    no segment to a library pose is clear. A point outside the flight box is out of reach by the box."""
    world, _, _ = setup
    start = np.asarray(world.scene.start, dtype=float)
    plan = dead_end(world, None, start, None)
    end = plan.sample(plan.duration).position
    assert world.is_safe(plan) and world.radius <= world.esdf(end)[0] < departure_clearance(world.radius)
    assert not line_of_sight_many(world.esdf, end, world.library.positions, world.radius).any()
    low, high = world.esdf.box
    assert out_of_reach(world, high + [0.0, 0.0, 1.0]).startswith(f"it ends at {np.round(high + [0, 0, 1], 2).tolist()}"
                                                                  ", outside the flight box")
    assert out_of_reach(world, world.library.positions[0]) == ""


class Honest:
    """Reads everything it may: fuses into a copy of the map, reads numpy's global state, draws from its rng."""

    name, notes = "honest", []

    def plan(self, world, gmap, start, elapsed, remaining, rng):
        trial = gmap.copy()
        trial.fuse(np.array([0, 1]), np.array([0.3, 0.4]), np.array([0.01, 0.02]))
        np.random.get_state()  # noqa: NPY002 (reading is no draw)
        rng.standard_normal(3)
        plan = hop(world, start)
        start[0] += 100.0  # its own copy: the mission's pose (and the guard's) is unchanged
        return plan


def test_an_honest_planner_passes_and_the_fingerprints_are_exact(setup):
    world, prior, truth = setup
    result = run_mission(world, Honest(), prior, truth, 15.0, np.random.default_rng(1), np.random.default_rng(2))
    assert result.records[-1]["t"] > 5.0 and result.fallbacks == 0
    rng = np.random.default_rng(0)
    dense = GaussianMap(prior.mean, prior.cov)
    basis = rng.standard_normal((50, 8))
    lowrank = LowRankMap(np.zeros(50), basis, np.eye(8), residual=np.full(50, 0.1))
    for gmap in (dense, lowrank):
        twin = gmap.copy()
        assert twin.fingerprint() == gmap.fingerprint()
        twin.fuse_covariance(np.array([3]), np.array([0.05]))
        assert twin.fingerprint() != gmap.fingerprint()
        twin = gmap.copy()
        twin.mean[7] = np.nextafter(twin.mean[7], np.inf)  # one ulp of one entry
        assert twin.fingerprint() != gmap.fingerprint()


def test_another_threads_draws_from_random_are_not_the_planners(setup):
    """A host thread drawing from the random module while the planner plans (a Dask worker's event loop does) is no
    breach: with other threads running the random module is not checked (on the code before this fix every plan of
    an honest planner failed under the Dask launcher); numpy's global state still is."""

    world, prior, truth = setup
    stop = threading.Event()

    def jitter():
        while not stop.is_set():
            random.random()

    host = threading.Thread(target=jitter, daemon=True)
    host.start()
    try:
        result = run_mission(world, Honest(), prior, truth, 15.0, np.random.default_rng(1), np.random.default_rng(2))
        assert result.records[-1]["t"] > 5.0
        with pytest.raises(ProtocolError, match="it drew from numpy's global RNG"):
            run_mission(world, Breaking(numpy_global), prior, truth, 15.0, np.random.default_rng(1),
                        np.random.default_rng(2))
    finally:
        stop.set()
        host.join()


PLUGIN = '''
"""A plug-in planner that breaks the protocol: the random planner, drawing its viewpoints from numpy's global RNG."""
from dataclasses import dataclass, field

import numpy as np

from ipp.planners.random import RandomPlanner


@dataclass
class GlobalDraw:
    waypoints: int = 4
    max_range: float = 16.0
    name: str = "globaldraw"
    notes: list = field(default_factory=list, init=False, repr=False)

    def plan(self, world, gmap, start, elapsed, remaining, rng):
        inner = RandomPlanner(self.waypoints, self.max_range)
        plan = inner.plan(world, gmap, start, elapsed, remaining, np.random.default_rng(np.random.randint(1 << 30)))
        self.notes = inner.notes
        return plan
'''


def test_a_breaking_plugin_fails_its_trials_and_the_sweep_goes_on(tmp_path):
    """A real sweep (Hydra, one worker) of planner=random,globaldraw from a plug-in folder outside the repository:
    the random trials complete, each globaldraw trial is recorded failed with the guard's one line, exit status 1."""
    plugins = tmp_path / "plugins"
    (plugins / "planner").mkdir(parents=True)
    (plugins / "globaldraw.py").write_text(textwrap.dedent(PLUGIN))
    (plugins / "planner" / "globaldraw.yaml").write_text("_target_: globaldraw.GlobalDraw\nwaypoints: 4\n"
                                                         "max_range: 16.0\n")
    out = tmp_path / "results"
    command = [sys.executable, "-m", "ipp.sweep", "experiment=smoke", "planner=random,globaldraw", "trials=2",
               "budget=10", f"results_dir={out}", f"cache_dir={tmp_path / 'cache'}", "n_jobs=1"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "IPP_PLUGINS": str(plugins)})
    assert done.returncode == 1, done.stderr[-3000:]
    assert sorted(p.name.split("-")[4] for p in out.glob("*.parquet")) == ["random", "random"]
    failures = sorted((out / "_failed").glob("*.json"))
    assert [f.name.split("-")[4] for f in failures] == ["globaldraw", "globaldraw"]
    for failure in failures:
        error = json.loads(failure.read_text())["error"]
        assert error == ("ProtocolError: planner 'globaldraw' broke the planner protocol at replan 1 (t = 0.00 s): it "
                         "drew from numpy's global RNG (np.random) during plan(), expected draws from the rng passed "
                         "in only; its plan was not flown")
