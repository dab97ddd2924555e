"""A fleet sharing one map (ipp.fleet.FleetPolicy in the one mission loop): with one UAV it flies as ipp.mission.Solo
bit for bit; the shared map is every UAV's images
fused in time order; sequential allocation plans on the others' committed images; the separation is never broken
over a real multi-trial sweep; coverage's balanced partition of the tour."""

import glob
import itertools
import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from analysis import load, view
from ipp.fields import heat
from ipp.fleet import (
    FleetSettings,
    _Commitment,
    _planning_map,
    closest_approach,
    hover,
    run_fleet,
    start_poses,
)
from ipp.map import from_prior
from ipp.mission import Shot, run_mission
from ipp.planners import World
from ipp.planners.coverage import CoveragePlanner, balanced_partition, coverage_shares
from ipp.planners.informative import InformativePlanner
from ipp.planners.random import RandomPlanner
from ipp.priors import mgp
from ipp.records import read_metadata

pytestmark = pytest.mark.usefixtures("one_blas_thread")


@pytest.fixture(scope="module")
def setup(small_tank):
    return World.build(small_tank), mgp(small_tank), heat(small_tank, 1)


PLANNERS = {"ipp": lambda: InformativePlanner(iterations=3), "random": RandomPlanner, "coverage": CoveragePlanner}


@pytest.mark.parametrize("name", list(PLANNERS))
def test_one_uav_is_run_mission_bit_for_bit(setup, name):
    """FleetPolicy with one UAV (the sweep's policy when it learns) flies as Solo (run_mission's default): the same
    records, path, notes, map, frames and snapshots, bit for bit."""
    world, prior, truth = setup
    a = run_mission(world, PLANNERS[name](), prior, truth, 25.0, np.random.default_rng(1), np.random.default_rng(2))
    b = run_fleet(world, PLANNERS[name](), prior, truth, 25.0, np.random.default_rng(1), np.random.default_rng(2))
    assert len(a.records) == len(b.records) > 3
    for ra, rb in zip(a.records, b.records, strict=True):
        exact = [k for k in ra if k not in ("plan_s", "variance_hat", "lengthscale_hat", "learn_s")]
        assert set(ra) == set(rb) and {k: ra[k] for k in exact} == {k: rb[k] for k in exact}
        assert rb["uav"] == 0 and np.isnan(rb["variance_hat"]) and np.isnan(rb["learn_s"])
    assert np.array_equal(a.path, b.path) and a.planner_notes == b.planner_notes
    assert np.array_equal(a.final_map.mean, b.final_map.mean)
    assert np.array_equal(a.final_map.variance, b.final_map.variance)
    assert all(np.array_equal(x, y) for x, y in zip(a.frames.mean, b.frames.mean, strict=True))
    for label in ("start", "middle", "end"):
        assert a.snapshots[label][0] == b.snapshots[label][0]
        assert np.array_equal(a.snapshots[label][1], b.snapshots[label][1])


def test_shared_map_is_every_uavs_images_fused_in_time_order(setup):
    """Refuse the records' images (pose, in (t, uav) order) into a fresh map with the same noise stream: the
    same map after every image (trace to 1e-9) and at the end (mean and variances to 1e-12)."""
    world, prior, truth = setup
    result = run_fleet(world, RandomPlanner(), prior, truth, 25.0, np.random.default_rng(3), np.random.default_rng(4),
                       settings=FleetSettings(size=2))
    records = result.records
    assert {r["uav"] for r in records} == {0, 1}
    assert [(r["t"], r["uav"]) for r in records] == sorted((r["t"], r["uav"]) for r in records)
    gmap, noise = from_prior(prior, world.scene.mapped), np.random.default_rng(3)
    for record in records:
        reading = world.camera.measure(world.scene, truth, np.array([record[k] for k in "xyz"] + [record["yaw"]]),
                                       noise)
        gmap.fuse(reading.facets, reading.values, reading.variances)
        assert gmap.trace() == pytest.approx(record["trace"], rel=1e-9)
    np.testing.assert_allclose(gmap.mean, result.final_map.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(gmap.variance, result.final_map.variance, rtol=0, atol=1e-12)


def test_planning_map_holds_the_others_committed_images(setup):
    """The map a UAV plans on is the shared map with the others' committed images' covariance update (batch
    formula P − P Hᵀ (H P Hᵀ + R)⁻¹ H P over their readings), the mean untouched; with none, the map itself."""
    world, prior, _ = setup
    gmap = from_prior(prior, world.scene.mapped)
    assert _planning_map(world, gmap, []) is gmap
    poses = world.library.poses[[0, 7]]
    committed = [Shot(5.0 * (i + 1), 1, pose, 0.0, 1.0, 0.0, np.nan, 1) for i, pose in enumerate(poses)]
    planning = _planning_map(world, gmap, committed)
    views = world.camera.views(world.scene, poses)
    h, noise = views.facets, world.camera.noise_var(views.distances)
    cross = prior.cov[:, h]
    expected = prior.cov - cross @ np.linalg.solve(prior.cov[np.ix_(h, h)] + np.diag(noise), cross.T)
    np.testing.assert_allclose(planning.variance, np.diagonal(expected), rtol=0, atol=1e-10)
    assert np.array_equal(planning.mean, gmap.mean) and np.array_equal(gmap.variance, np.diagonal(prior.cov))


def test_closest_approach_of_crossing_uavs_is_the_closed_form(setup):
    """Two straight rest-to-rest flights crossing at right angles, one 1 m above the other: the sampled minimum
    is at least the exact 1 m, and minus the closing allowance it is a lower bound of it (what the check uses)."""
    world, _, _ = setup
    a = world.straight_trajectory(np.array([[-5.0, 0, 10, 0], [5.0, 0, 10, 0]]))
    b = world.straight_trajectory(np.array([[0, -5.0, 11, 0], [0, 5.0, 11, 0]]))
    assert a.duration == pytest.approx(b.duration)
    margin, raw = closest_approach(_Commitment(a, 0.0, a.duration), [_Commitment(b, 0.0, b.duration)], 0.0,
                                   a.duration, 0.05)
    assert 1.0 <= raw < 1.05 and margin <= 1.0 < raw
    # a UAV that finished waits where it ended: a later flight through that point is caught
    parked = _Commitment(hover(world, np.array([5.0, 0, 10, 0]), 1e-6), 0.0, 1e-6)
    _, raw = closest_approach(_Commitment(a, 0.0, a.duration), [parked], 0.0, a.duration, 0.05)
    assert raw == pytest.approx(0.0, abs=1e-9)


def test_starts_keep_their_rule_and_the_separation(setup):
    world, _, _ = setup
    near = start_poses(world, FleetSettings(size=3, spacing=4.0))
    far = start_poses(world, FleetSettings(size=3, start="spread"))
    for starts in (near, far):
        gaps = [np.linalg.norm(a[:3] - b[:3]) for a, b in itertools.combinations(starts, 2)]
        assert min(gaps) >= 4.0 - 1e-9
    assert np.max(np.linalg.norm(near[1:, :3] - near[0, :3], axis=1)) < np.min(np.linalg.norm(far[1:, :3] - far[0, :3],
                                                                                               axis=1))
    with pytest.raises(ValueError, match="two start poses are 0.00 m apart, expected at least fleet.separation"):
        start_poses(world, FleetSettings(size=2, starts=((0, 0, 5, 0), (0, 0, 5, 0))))
    with pytest.raises(ValueError, match="fleet.size=0, expected a positive integer"):
        FleetSettings(size=0)


def test_balanced_partition_is_the_best_split_on_a_line():
    """Viewpoints at x = 0..9 on a line, UAV 0 at x = −1 and UAV 1 at x = 10: the halves, each to the near UAV;
    checked against every split and assignment by hand-rolled brute force."""
    x = np.arange(10.0)
    starts = np.array([-1.0, 10.0])
    approach = np.abs(starts[:, None] - x[None, :])
    cuts, owners = balanced_partition(np.diff(x), approach)
    assert cuts == (5,) and owners == (0, 1)
    best = min(max(min(approach[u, a], approach[u, b - 1]) + x[b - 1] - x[a] for (a, b), u in
                   zip([(0, c), (c, 10)], order, strict=True)) for c in range(1, 10) for order in ((0, 1), (1, 0)))
    assert best == pytest.approx(5.0)


def test_coverage_shares_split_the_fleets_viewpoints(setup):
    world, _, _ = setup
    planner = CoveragePlanner()
    starts = start_poses(world, FleetSettings(size=2))
    shares = coverage_shares(world, planner, starts, 20.0)
    chosen, _ = CoveragePlanner().choose(world, 40.0)  # ⌊N·B·f⌋ viewpoints for the fleet
    union = np.vstack([s.share for s in shares])
    assert len(shares) == 2 and all(len(s.share) for s in shares) and len(union) == len(chosen)
    assert {tuple(p) for p in union.round(9)} == {tuple(p) for p in chosen.round(9)}


def test_separation_is_never_broken_over_a_real_sweep(tmp_path):
    """The real sweep (Hydra, Parquet): 2 UAVs starting 3.5 m apart with a 3 m separation, the random planner (the
    least careful), 3 trials of 15 s (jobs in the main process: n_jobs=1). Every trial's recorded closest approach
    (flown trajectories resampled every 0.01 s) keeps the separation, and the check had work to do (some plan was
    replaced)."""
    out = tmp_path / "fleet"
    command = [sys.executable, "-m", "ipp.sweep", "experiment=smoke", "planner=random",
               "fleet.size=2", "fleet.separation=3.0", "fleet.spacing=3.5", "trials=3",
               "budget=15", f"results_dir={out}", "n_jobs=1"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, env={**os.environ})
    assert done.returncode == 0, done.stderr[-2000:]
    metas = [read_metadata(path) for path in glob.glob(str(out / "*.parquet"))]
    assert len(metas) == 3
    closest = [m["min_separation"] for m in metas]
    print("closest approaches:", np.round(closest, 2), "fleet notes:",
          sum("fleet:" in note for m in metas for note in m["planner_notes"]))
    assert min(closest) >= 3.0
    assert any("fleet:" in note for m in metas for note in m["planner_notes"])
    assert all(len(m["fleet_starts"]) == 2 for m in metas) and json.dumps(metas[0]["learned"]) == "[]"
    for path in sorted(out.glob("*.parquet")):  # _aux keeps every UAV's flown path, for the figures and viewer
        flown, starts = load.read_path(out / "_aux" / f"{path.stem}.path.parquet"), read_metadata(path)["fleet_starts"]
        assert sorted(flown["uav"].unique()) == [0, 1]
        for uav, track in flown.groupby("uav"):
            np.testing.assert_allclose(track[["x", "y", "z"]].iloc[0], starts[uav][:3], atol=1e-9)
        # independent of the planner's check: both tracks on one 0.05 s grid (linear between 0.5 s samples, so
        # chords: 0.05 m slack) stay the separation apart
        grid = np.arange(0.0, min(track["t"].max() for _, track in flown.groupby("uav")), 0.05)
        a, b = ([np.interp(grid, track["t"], track[c]) for c in "xyz"] for _, track in flown.groupby("uav"))
        assert np.linalg.norm(np.subtract(a, b), axis=0).min() >= 3.0 - 0.05
    data = view.viewer_data(out, path.stem)
    assert set(data["path"]["uav"]) == {0, 1} and set(view._payload(data)["image_uav"]) == {0, 1}


def test_fleet_and_learn_claims_pair_the_right_arms():
    """analysis.claims on hand-made records: 2 UAVs with B/2 against 1 UAV with B at the end of each mission, and
    learned against fixed, paired per (seed, trial); the differences are the hand-computed ones."""
    from scipy import stats as st

    from analysis import claims

    rows = []

    def trial(stem, config, budget, uavs, learned, trial, trace_end, rmse_end):
        # the loader's pair keys (analysis.load.PAIR_DIMENSIONS): the settings without fleet.size and budget, and
        # without prior.learn: "one" pairs with "two" (fleet) and with "learn" (learning), "two" never with "learn"
        pair_fleet, pair_learn = ("learns" if learned else "fixed"), (f"{uavs} × {budget:g}")
        for t, trace, rmse in ((0.0, 200.0, 0.5), (budget, trace_end, rmse_end)):
            for uav in range(uavs):
                rows.append({"experiment": "e", "scene": "s", "field": "f", "prior": "mgp", "planner": "ipp",
                             "pair_fleet": pair_fleet, "pair_learn": pair_learn,
                             "config": config, "seed": 0, "trial": trial, "stem": f"{stem}{trial}", "budget": budget,
                             "t": t, "trace": trace, "rmse": rmse, "nll": rmse * 2, "uav": uav, "replan": 1,
                             "variance_hat": 1.0 if learned else np.nan})

    for i, d in enumerate((-9.0, -10.0, -11.0)):
        trial("one", "budget=120, fleet.size=1", 120.0, 1, False, i, 100.0, 0.2)
        trial("two", "budget=60, fleet.size=2", 60.0, 2, False, i, 100.0 + d, 0.2)
        trial("learn", "budget=120, fleet.size=1, prior.learn=true", 120.0, 1, True, i, 100.0, 0.2 + d / 100)
    table = pd.DataFrame(claims.beyond_claims(pd.DataFrame(rows), (30.0,), 0.95))
    fleet = table[(table["figure"] == "Fleet") & (table["metric"] == "trace")]
    assert list(fleet["claim"]) == ["2 UAVs × B/2 < 1 UAV × B"] and list(fleet["stat"]) == ["end"]
    half = st.t.ppf(0.975, 2) * 1.0 / np.sqrt(3)
    assert fleet["mean"].iloc[0] == pytest.approx(-10.0) and fleet["half"].iloc[0] == pytest.approx(half)
    assert claims.verdict(fleet["mean"].iloc[0], fleet["half"].iloc[0]) == "holds"
    learn = table[(table["figure"] == "Learn") & (table["metric"] == "rmse") & (table["stat"] == "average")]
    # time-average over [0, 120] of a step from 0.5 to 0.2 + d/100 at t = 120: only t = 0's 0.5 counts
    assert len(learn) == 1 and learn["mean"].iloc[0] == pytest.approx(0.0, abs=1e-12)
    value = table[(table["figure"] == "Learn") & (table["metric"] == "rmse") & (table["stat"] == "value")]
    assert value["t"].tolist() == [30.0] and value["mean"].iloc[0] == pytest.approx(0.0, abs=1e-12)


def test_fleet_table_and_figure_from_hand_made_records(tmp_path):
    """analysis.beyond on hand-made records of 2 planners × (1 UAV with 120 s, 2 UAVs with 60 s) × 3 trials. The
    replan time counts each (trial, UAV, replan) once although records repeat it on every image (per row the median
    would be 1.0 s, per replan it is 5.0 s); the closest approach is the smallest over the trials' metadata; the
    fallbacks are per trial, not per row; rejected plans are summed over the trials' metadata ("—" where
    a trial does not record them); Tr(P) at the end is the mean ± Student-t half-width. The figure has one
    column per planner, the B/N arm dashed in the colour of its number of UAVs."""
    from scipy import stats as st

    from analysis import beyond

    rows, meta = [], []
    for planner, (config, budget, uavs), i in itertools.product(
            ("coverage", "ipp"), (("budget=120, fleet.size=1", 120.0, 1), ("budget=60, fleet.size=2", 60.0, 2)),
            range(3)):
        stem = f"{planner}-{uavs}-{i}"
        images = [(0.0, 0, 0, np.nan), (10.0, 0, 1, 1.0), (15.0, 0, 1, 1.0), (20.0, 0, 1, 1.0)]
        images += [(20.0, uavs - 1, 1 + (uavs == 1), 5.0), (budget, uavs - 1, 2 + (uavs == 1), 6.0)]
        for t, uav, replan, plan_s in images:
            rows.append({"experiment": "e", "scene": "s", "field": "f", "prior": "mgp", "planner": planner,
                         "pair_fleet": "p", "pair_learn": config,  # the loader's pair keys (analysis.load)
                         "config": config, "seed": 0, "trial": i, "stem": stem, "budget": budget, "t": t,
                         "trace": 200.0 if t < budget else 100.0 + i, "rmse": 0.5 if t < budget else 0.1,
                         "uav": uav, "replan": replan, "plan_s": plan_s, "fallbacks": 2.0})
        meta.append({"stem": stem, "meta": {"min_separation": (3.0, 2.5, 4.0)[i], "rejected_plans": i}
                     if uavs > 1 else {}})  # the one-UAV trials record no count: the column says "—"
    records, meta = pd.DataFrame(rows), pd.DataFrame(meta)
    table = beyond.fleet_table(records, meta).set_index(["planner", "UAVs"])
    half = st.t.ppf(0.975, 2) * 1.0 / np.sqrt(3)
    for planner in ("coverage", "ipp"):
        one, two = table.loc[(planner, 1)], table.loc[(planner, 2)]
        assert (one["n"], one["B per UAV (s)"], two["B per UAV (s)"], two["total (s)"]) == (3, "120", "60", "120")
        assert two["Tr(P) @end"] == f"101 ± {half:.0f}" and two["RMSE @end"] == "0.100 ± 0.000"
        assert two["Tr(P) @120"] == "—" and one["Tr(P) @30"] == "200 ± 0"
        assert two["replan s (median / max)"] == "5.00 / 6.00"
        assert one["replan s (median / max)"] == "5.00 / 6.00"
        assert two["closest approach (m)"] == "2.50" and one["closest approach (m)"] == "—"
        assert one["fallbacks"] == 6 and two["fallbacks"] == 6
        assert two["rejected plans"] == 0 + 1 + 2 and one["rejected plans"] == "—"  # summed per trial; unknown: —
    figure = beyond._fleet_curves(records, tmp_path / "fleet.png", "fleet")
    assert (tmp_path / "fleet.png").stat().st_size > 0
    assert len(figure.axes) == 4 and [axis.get_title() for axis in figure.axes[:2]] == ["coverage", "ipp"]
    for axis in figure.axes:
        lines = {line.get_label(): line for line in axis.get_lines() if not line.get_label().startswith("_")}
        assert set(lines) == {"1 × 120 s", "2 × 60 s"}
        assert lines["1 × 120 s"].get_linestyle() == "-" and lines["2 × 60 s"].get_linestyle() == "--"
        assert lines["1 × 120 s"].get_color() != lines["2 × 60 s"].get_color()


class ScriptedPlanner:
    """A test planner: from a start within 1e-6 m of a key of ``script`` it flies straight to the next target of that
    key's list (one note per plan naming it), from anywhere else (or when the list is used up) it hovers for the rest
    of the budget, without a note. ``repeat``: the same target at every call from a start (a plan that is a function
    of the pose, as coverage's), else the list is consumed. ``calls`` counts the plans per start key."""

    name = "scripted"

    def __init__(self, script: dict, repeat: bool = False):
        self.script, self.repeat, self.notes, self.calls = script, repeat, [], {}

    def plan(self, world, gmap, start, elapsed, remaining, rng):
        key = next((k for k in self.script if np.linalg.norm(np.subtract(k, start[:3])) < 1e-6), None)
        targets = self.script.get(key, [])
        used = self.calls.get(key, 0)
        self.calls[key] = used + 1
        index = 0 if self.repeat else used
        if key is None or index >= len(targets):
            self.notes = []
            return hover(world, np.asarray(start, dtype=float), remaining)
        target = np.array([*targets[index], start[3]])
        self.notes = [f"scripted to {targets[index]}"]
        return world.straight_trajectory(np.array([start, target]))


def test_rejected_plans_are_counted_apart_from_the_flown_fallbacks(setup):
    """UAV 0 flies (−10, −10, 10) → (−10, 0, 10) and stays; UAV 1's first plan, (−10, 10, 10) → (−10, 1, 10), would
    end 1.00 m from it (separation 2 m): rejected, never flown. Its note is not among the flown fallbacks (on the old
    code it was, with a 'replanned' line); the retry, to (−10, 12, 10), is flown; the counts are exact: 3 flown
    fallbacks (two planners' notes and one fleet line), 1 rejected plan carrying its note."""
    world, prior, truth = setup
    script = {(-10.0, -10.0, 10.0): [(-10.0, 0.0, 10.0)],
              (-10.0, 10.0, 10.0): [(-10.0, 1.0, 10.0), (-10.0, 12.0, 10.0)]}
    settings = FleetSettings(size=2, starts=((-10.0, -10.0, 10.0, 0.0), (-10.0, 10.0, 10.0, 0.0)))
    result = run_fleet(world, ScriptedPlanner(script), prior, truth, 12.0, np.random.default_rng(1),
                       np.random.default_rng(2), settings=settings)
    assert result.planner_notes == [
        "uav 0 replan 1: scripted to (-10.0, 0.0, 10.0)",
        "uav 1 replan 1: scripted to (-10.0, 12.0, 10.0)",
        "uav 1 replan 1: fleet: flew plan 2: 1 plan(s) came within 1.00 m of another UAV (separation 2 m)"]
    assert result.fallbacks == 3
    assert result.meta["rejected_plan_notes"] == [
        "uav 1 replan 1: fleet: plan 1 not flown: it comes within 1.00 m of another UAV (separation 2 m); its notes: "
        "uav 1 replan 1: scripted to (-10.0, 1.0, 10.0)"]
    assert result.meta["rejected_plans"] == 1
    flown = result.paths[1]  # UAV 1 never went below y = 10 (the rejected plan was not flown)
    assert flown[:, 2].min() == pytest.approx(10.0, abs=1e-9) and flown[-1, 2] == pytest.approx(12.0, abs=1e-9)
    assert result.meta["min_separation"] >= 2.0


def test_wait_then_holds_the_start_then_flies_the_plan(setup):
    world, _, _ = setup
    from ipp.fleet import wait_then

    plan = world.straight_trajectory(np.array([[-10.0, 0, 10, 0], [-10.0, 5, 12, 0.3]]))
    delayed = wait_then(plan, 1.75)
    assert delayed.duration == pytest.approx(plan.duration + 1.75, abs=1e-12)
    held = delayed.sample(np.linspace(0.0, 1.75, 8))
    np.testing.assert_allclose(held.position, np.tile([-10.0, 0, 10], (8, 1)), rtol=0, atol=1e-12)
    np.testing.assert_allclose(held.velocity, 0.0, rtol=0, atol=1e-12)
    after = np.linspace(0.0, plan.duration, 50)
    np.testing.assert_allclose(delayed.sample(after + 1.75).position, plan.sample(after).position, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="does not start at rest"):
        wait_then(plan.__class__(plan.segment_times, plan.knot_derivatives + 0.1, plan.derivative), 1.0)


def test_a_plan_without_alternative_waits_only_as_long_as_the_conflict(setup):
    """UAV 0 flies along x = −10 from y = −3 to y = 3; UAV 1's one plan (the same at every call from its pose, as
    coverage's) crosses that line at y = 0 from (−13, 0, 10) to (−7, 0, 10), as long a hop: both would be there
    at once. The old code replanned the identical plan twice and hovered 5 s (three 'fleet:' notes); now the repeat
    ends the retries and UAV 1 waits the shortest multiple of WAIT_STEP that the check accepts, then flies the plan:
    one flown fallback, no rejected plan (it was flown).
    Against a brute-force resample every 1 ms: the wait keeps the separation, and one step less would not have."""
    world, prior, truth = setup
    a0, a1, b0, b1 = (-10.0, -3.0, 10.0), (-10.0, 3.0, 10.0), (-13.0, 0.0, 10.0), (-7.0, 0.0, 10.0)
    planner = ScriptedPlanner({a0: [a1], b0: [b1]}, repeat=True)
    settings = FleetSettings(size=2, starts=((*a0, 0.0), (*b0, 0.0)))
    result = run_fleet(world, planner, prior, truth, 20.0, np.random.default_rng(1), np.random.default_rng(2),
                       settings=settings)
    fleet_notes = [note for note in result.planner_notes if "fleet:" in note]
    assert len(fleet_notes) == 1 and fleet_notes[0].startswith("uav 1 replan 1: fleet: waited ")
    assert result.meta["rejected_plan_notes"] == [] and result.fallbacks == 3  # the two plans' notes and the wait
    from ipp.fleet import WAIT_STEP  # (after the behaviour: on the old code the asserts above fail first)

    wait = float(fleet_notes[0].split("waited ")[1].split(" s")[0])
    assert wait / WAIT_STEP == pytest.approx(round(wait / WAIT_STEP), abs=1e-9) and 0 < wait < 5.0
    first = world.straight_trajectory(np.array([[*a0, 0.0], [*a1, 0.0]]))
    cross = world.straight_trajectory(np.array([[*b0, 0.0], [*b1, 0.0]]))

    def closest(delay):  # brute force: both flights every 1 ms over the window, UAV 1 held at its start until delay
        t = np.arange(0.0, 20.0, 0.001)
        here = first.sample(np.clip(t, 0.0, first.duration)).position
        there = cross.sample(np.clip(t - delay, 0.0, cross.duration)).position
        return float(np.linalg.norm(here - there, axis=1).min())

    assert closest(wait) >= 2.0 and closest(0.0) < 2.0
    assert closest(wait - WAIT_STEP) < 2.0  # the shortest safe wait on the grid
    flown = result.paths[1]  # held at the start for the wait, then the plan
    assert np.allclose(flown[flown[:, 0] <= wait + 1e-9, 1:4], b0, atol=1e-9)
    assert flown[-1, 1:4] == pytest.approx(b1, abs=1e-9) and result.meta["min_separation"] >= 2.0


class _Brief:
    """A test planner: one straight hop of 2 m along +x, then a plan of 1e-7 s (at most MIN_PROGRESS)."""

    name = "brief"
    notes: list = []

    def __init__(self):
        self.calls = 0

    def plan(self, world, gmap, start, elapsed, remaining, rng):
        self.calls += 1
        if self.calls == 1:
            return world.straight_trajectory(np.array([start, start + np.array([2.0, 0, 0, 0])]))
        return hover(world, np.asarray(start, dtype=float), 1e-7)


def test_a_flight_that_ends_with_budget_left_is_a_counted_note(setup):
    """The planner's second plan lasts 1e-7 s: the mission ends after the first hop with the rest of the budget
    unflown. It used to end silently (no note, 0 fallbacks); now one counted note says how much was left, in
    run_mission and in run_fleet (one UAV: the same note, bit for bit; two: that UAV stops, the other flies on)."""
    world, prior, truth = setup
    hop = world.straight_trajectory(np.array([world.scene.start, world.scene.start + np.array([2.0, 0, 0, 0])]))
    left = 25.0 - hop.duration
    note = (f"replan 2: mission: the plan lasts 1e-07 s (at most 1e-06 s), the flight ended with {left:.3g} s of "
            "the budget left")
    single = run_mission(world, _Brief(), prior, truth, 25.0, np.random.default_rng(1), np.random.default_rng(2))
    assert single.planner_notes == [note] and single.fallbacks == 1
    assert single.path[-1, 0] == pytest.approx(hop.duration, abs=1e-12)
    one = run_fleet(world, _Brief(), prior, truth, 25.0, np.random.default_rng(1), np.random.default_rng(2))
    assert one.planner_notes == [note] and [r["t"] for r in one.records] == [r["t"] for r in single.records]
    starts = ((-10.0, -10.0, 10.0, 0.0), (-10.0, 10.0, 10.0, 0.0))
    planner = ScriptedPlanner({starts[0][:3]: [(-10.0, -6.0, 10.0)] * 50})  # UAV 0 hops on, UAV 1 stops at once
    two = run_fleet(world, planner, prior, truth, 25.0, np.random.default_rng(1), np.random.default_rng(2),
                    settings=FleetSettings(size=2, starts=starts))
    assert two.planner_notes == ["uav 0 replan 1: scripted to (-10.0, -6.0, 10.0)"]  # the hover lasts the rest
    brief = run_fleet(world, _Brief(), prior, truth, 25.0, np.random.default_rng(1), np.random.default_rng(2),
                      settings=FleetSettings(size=2, starts=starts))
    ends = [n for n in brief.planner_notes if "the flight ended with" in n]
    assert len(ends) == 2 and brief.fallbacks == 2  # each UAV's copy: one hop, then the brief plan
    assert ends[0].startswith("uav 0 replan 2: mission: the plan lasts 1e-07 s")
    assert f"ended with {25.0 - hop.duration:.3g} s" in ends[0]


def test_two_uavs_in_each_others_way_hover_short_then_whole_periods(setup):
    """UAV 0 at (−10, −3, 10) would fly to (−10, 3, 10) through UAV 1's start (−10, 1, 10), UAV 1 to (−10, −5, 10)
    through UAV 0's: each plan the same at every call, no wait helps. Each UAV first hovers only until the other
    replans (WAIT_STEP: the other may be gone by then), then, still stuck, a whole camera period (5 s; on the old
    code every hover was 5 s). Near the end of the 16 s budget UAV 1's plan, cut at the budget, stops short of UAV 0:
    it waits 3.75 s and flies it; UAV 0 then flies its own. Every hover is a flown fallback, every plan not flown is
    counted once per replan (the repeat is not), and the separation holds."""
    from ipp.fleet import WAIT_STEP

    world, prior, truth = setup
    a0, a1, b0, b1 = (-10.0, -3.0, 10.0), (-10.0, 3.0, 10.0), (-10.0, 1.0, 10.0), (-10.0, -5.0, 10.0)
    planner = ScriptedPlanner({a0: [a1], b0: [b1]}, repeat=True)
    result = run_fleet(world, planner, prior, truth, 16.0, np.random.default_rng(1), np.random.default_rng(2),
                       settings=FleetSettings(size=2, starts=((*a0, 0.0), (*b0, 0.0))))
    hovers = [note for note in result.planner_notes if "fleet: hovered" in note]
    held = [(note.split(" replan")[0], float(note.split("hovered ")[1].split(" s")[0])) for note in hovers]
    first, then = [("uav 0", WAIT_STEP), ("uav 1", WAIT_STEP)], [("uav 0", 5.0), ("uav 1", 5.0)]
    assert held == first + then * 2 + [("uav 0", 5.0)]
    assert result.planner_notes[len(hovers):] == [
        "uav 1 replan 4: scripted to (-10.0, -5.0, 10.0)",
        "uav 1 replan 4: fleet: waited 3.75 s, then flew plan 1: 1 plan(s) came within 0.07 m of another UAV "
        "(separation 2 m)",
        "uav 0 replan 5: scripted to (-10.0, 3.0, 10.0)"]
    assert len(result.meta["rejected_plan_notes"]) == len(hovers) == 7 and result.meta["rejected_plans"] == 7
    assert result.meta["min_separation"] >= 2.0
