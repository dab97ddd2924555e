"""A fleet sharing one map (ipp.fleet): one UAV is run_mission bit for bit; the shared map is every UAV's images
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
    balanced_partition,
    closest_approach,
    coverage_shares,
    hover,
    run_fleet,
    start_poses,
)
from ipp.map import from_prior
from ipp.mission import run_mission
from ipp.planners import World
from ipp.planners.coverage import CoveragePlanner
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
    world, prior, truth = setup
    a = run_mission(world, PLANNERS[name](), prior, truth, 25.0, np.random.default_rng(1), np.random.default_rng(2))
    b = run_fleet(world, PLANNERS[name](), prior, truth, 25.0, np.random.default_rng(1), np.random.default_rng(2))
    assert len(a.records) == len(b.records) > 3
    for ra, rb in zip(a.records, b.records, strict=True):
        assert {k: v for k, v in ra.items() if k != "plan_s"} == {k: rb[k] for k in ra if k != "plan_s"}  # exact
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
    from ipp.fleet import _Image

    world, prior, _ = setup
    gmap = from_prior(prior, world.scene.mapped)
    assert _planning_map(world, gmap, []) is gmap
    poses = world.library.poses[[0, 7]]
    committed = [_Image(5.0 * (i + 1), 1, pose, 0.0, 1.0, 0.0, np.nan, 1) for i, pose in enumerate(poses)]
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
        for t, trace, rmse in ((0.0, 200.0, 0.5), (budget, trace_end, rmse_end)):
            for uav in range(uavs):
                rows.append({"experiment": "e", "scene": "s", "field": "f", "prior": "mgp", "planner": "ipp",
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
    fallbacks are per trial, not per row; Tr(P) at the end is the mean ± Student-t half-width. The figure has one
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
                         "config": config, "seed": 0, "trial": i, "stem": stem, "budget": budget, "t": t,
                         "trace": 200.0 if t < budget else 100.0 + i, "rmse": 0.5 if t < budget else 0.1,
                         "uav": uav, "replan": replan, "plan_s": plan_s, "fallbacks": 2.0})
        meta.append({"stem": stem, "meta": {"min_separation": (3.0, 2.5, 4.0)[i]} if uavs > 1 else {}})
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
    figure = beyond._fleet_curves(records, tmp_path / "fleet.png", "fleet")
    assert (tmp_path / "fleet.png").stat().st_size > 0
    assert len(figure.axes) == 4 and [axis.get_title() for axis in figure.axes[:2]] == ["coverage", "ipp"]
    for axis in figure.axes:
        lines = {line.get_label(): line for line in axis.get_lines() if not line.get_label().startswith("_")}
        assert set(lines) == {"1 × 120 s", "2 × 60 s"}
        assert lines["1 × 120 s"].get_linestyle() == "-" and lines["2 × 60 s"].get_linestyle() == "--"
        assert lines["1 × 120 s"].get_color() != lines["2 × 60 s"].get_color()
