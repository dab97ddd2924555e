"""``python -m ipp.bench --full``: the scale curve on tiny tanks, and the graph stand-in for geodesics."""

import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import pytest

from ipp.bench import cli, scale_report, workload
from ipp.bench import scale as scale_curve
from ipp.bench import stages as scale_stages
from ipp.bench import stand_in as graph_stand_in
from ipp.geodesic import facet_distances
from ipp.scenes import cylinder_tank


@pytest.fixture(scope="module")
def tank300():
    return cylinder_tank(facets=300)


@pytest.fixture(scope="module")
def tank300_world(tank300, tmp_path_factory):
    from ipp.planners import World
    from ipp.priors import mgp

    cache = tmp_path_factory.mktemp("cache")
    return World.build(tank300, cache=cache), mgp(tank300, cache=cache)


def test_stand_in_is_a_symmetric_upper_bound_close_to_the_geodesics(tank300, tmp_path):
    stand_in = graph_stand_in.stand_in_distances(tank300)
    exact = facet_distances(tank300, cache=tmp_path)
    off = ~np.eye(tank300.n_facets, dtype=bool)
    euclidean = np.linalg.norm(tank300.centers[:, None] - tank300.centers[None], axis=2)
    assert np.array_equal(stand_in, stand_in.T)
    assert np.all(np.diagonal(stand_in) == 0.0)
    assert np.all(stand_in >= euclidean - 1e-9)
    assert np.all(stand_in >= exact - 1e-6)  # every graph path lies on the surface
    assert np.mean(stand_in[off] / exact[off] - 1.0) < 0.15


def test_stand_in_goes_under_the_exact_key_of_a_temporary_cache_only(tank300, tmp_path, monkeypatch):
    monkeypatch.setenv("IPP_CACHE_DIR", str(tmp_path / "user"))
    with pytest.raises(ValueError, match="never the user's cache"):
        graph_stand_in.write_stand_in(tank300, None)
    with pytest.raises(ValueError, match="never the user's cache"):
        graph_stand_in.write_stand_in(tank300, tmp_path / "user")
    stored = graph_stand_in.write_stand_in(tank300, tmp_path / "temporary")
    # facet_distances reads it back instead of running MMP (which would give different numbers)
    assert np.array_equal(facet_distances(tank300, cache=tmp_path / "temporary"), stored)
    assert not (tmp_path / "user").exists()


def _fake_planning(facets: int, repeats: int) -> dict:
    """The quick mode's objective section without its three 120 s trials (minutes); report() reads these."""
    return {"facets": facets, "trajectories": 1, "images_per_trajectory": 1.0, "facets_per_trajectory": 1.0,
            "setup_s": 1.0, "fast_s": 1.0, "reference_s": 2.0, "fuse_reference_s": 2.0, "speedup": 2.0,
            "speedup_vs_fuse": 2.0, "speedup_with_setup": 2.0, "with_views_s": 1.0, "max_rel_diff": 0.0,
            "greedy_s": 1.0, "replan_s": 1.0, "trial_s": {"ipp": 1.0}}


def test_both_sequential_references_equal_the_fast_gain_on_cma_candidates(tank300_world):
    """The quick mode's objective workload: CMA-ES candidates of a real replan, scored by the fast gain, by
    Eq. 4 written out densely and by the package's own update; all three agree to 1e-9."""
    from ipp.map import GaussianMap
    from ipp.planners import Objective

    world, prior = tank300_world
    gmap = GaussianMap.from_prior(prior, world.scene.mapped)
    objective = Objective(world, gmap, 0.0, 120.0, 100.0)
    paths = workload.candidate_trajectories(world, gmap, world.scene.start, 8)
    assert len(paths) == 8
    gains = []
    for path in paths:
        views = world.camera.views(world.scene, objective.images(path))
        noise = world.camera.noise_var(views.distances)
        gains.append(objective.gain(views.facets, noise))
        assert workload.eq4_gain(gmap, views, noise) == pytest.approx(gains[-1], rel=1e-9, abs=1e-12)
        assert workload.fused_gain(gmap, views, noise) == pytest.approx(gains[-1], rel=1e-9, abs=1e-12)
    assert sum(gain > 0 for gain in gains) >= 4  # most candidates see something


@pytest.mark.slow  # CI time; python -m pytest -m slow runs it
def test_quick_objective_compares_the_same_candidates_on_every_side(capsys):
    """The quick mode's planning section, for real on a 300-facet tank (6 candidates, 2 rounds): the fast
    gain equals both sequential references to 1e-9, and each speed-up is the median of per-round ratios."""
    from ipp.bench import quick

    result = quick.planning(300, 2, trajectories=6)
    assert result["trajectories"] == 6 and result["images_per_trajectory"] > 1
    assert result["max_rel_diff"] <= 1e-9
    for key in ("fast_s", "reference_s", "fuse_reference_s", "greedy_s", "replan_s", "with_views_s"):
        assert 0 < result[key] < 60, key
    assert set(result["trial_s"]) == {"ipp", "coverage", "random"}
    # each speed-up is the median of per-round ratios (rounds interleave the sides, so a slow spell of the machine
    # hits all of them) and the per-candidate times are the rounds' medians over the candidates: checked on the
    # recorded rounds, not on the machine's timing (a ratio-of-medians bound failed under load: 65.7 vs 6.2)
    rounds = {name: np.asarray(value) for name, value in result["round_s"].items()}
    assert all(len(value) == 2 for value in rounds.values())
    assert result["speedup"] == float(np.median(rounds["eq4"] / rounds["fast"]))
    assert result["speedup_vs_fuse"] == float(np.median(rounds["fuse"] / rounds["fast"]))
    assert result["fast_s"] == float(np.median(rounds["fast"])) / 6
    assert result["reference_s"] == float(np.median(rounds["eq4"])) / 6
    assert result["fuse_reference_s"] == float(np.median(rounds["fuse"])) / 6


def test_interleaved_times_call_every_side_once_per_round():
    from ipp.bench import interleaved_times

    calls = []
    times = interleaved_times({"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}, 3)
    assert calls == ["a", "b"] * 3
    assert set(times) == {"a", "b"} and all(len(t) == 3 and np.all(t >= 0) for t in times.values())


def test_max_relative_difference_does_not_hide_a_value_against_zero():
    from ipp.bench import max_relative_difference

    assert max_relative_difference([1.0, 2.0 + 2e-9], [1.0, 2.0]) == pytest.approx(1e-9)
    assert max_relative_difference([0.0], [0.0]) == 0.0
    assert max_relative_difference([1e-12], [0.0]) > 1e9
    with pytest.raises(ValueError):
        max_relative_difference([1.0], [1.0, 2.0])  # lengths must match


@pytest.mark.slow  # CI time; python -m pytest -m slow runs it
def test_full_mode_writes_the_scale_curve(tmp_path, monkeypatch, capsys):
    user_cache, temporaries = tmp_path / "user-cache", tmp_path / "tmp"
    temporaries.mkdir()
    monkeypatch.setenv("IPP_CACHE_DIR", str(user_cache))  # the children inherit it
    monkeypatch.setattr(tempfile, "tempdir", str(temporaries))  # where the per-size caches go
    monkeypatch.setattr(cli, "sensing", lambda repeats: {})
    monkeypatch.setattr(cli, "planning", _fake_planning)
    out = tmp_path / "out"
    ballast = np.ones(100_000_000)  # 800 MB in this process: no child may report it as its own peak
    # one tiny size, tank, dense (one child per stage): the exact-geodesics path, the slopes and the memory fit
    # are checked in-process below; --full itself is the README's benchmark, not CI's
    assert cli.main(["--full", "--out", str(out), "--facets", "300", "--repeats", "1", "--sizes", "150",
                       "--trial-budget", "5", "--exact-limit", "100", "--scenes", "tank", "--maps", "dense"]) == 0
    parent_peak = scale_stages._peak_mb()
    del ballast
    results = json.loads((out / "bench.json").read_text())
    printed = capsys.readouterr().out

    assert {"machine", "foundation", "objective", "scale"} <= set(results)
    scale = results["scale"]
    assert scale["sizes"] == [150] and [row["size"] for row in scale["rows"]] == [150]
    assert scale["failures"] == []
    for row in scale["rows"]:
        assert set(row["stages"]) == set(scale_stages.SCALE_STAGES)
        assert (row["scene"], row["map"], row["prior"]) == ("tank", "dense", "mgp") and row["scene_s"] > 0
        assert row["stages"]["compare"]["status"] == "n/a"  # a dense row compares with nothing
        for stage, entry in row["stages"].items():
            if stage == "compare":
                continue
            assert entry["status"] == "ok", (row["size"], stage, entry)
            assert entry["time_s"] > 0 and 0 < entry["peak_mb"] < parent_peak - 400, (row["size"], stage, entry)
        assert row["stages"]["trial"]["images"] >= 1 and row["stages"]["replan"]["evaluations"] > 0
        shares = row["stages"]["profile"]["shares"]
        assert all(value >= 0 for value in shares.values()) and sum(shares.values()) == pytest.approx(1.0)
        assert row["stages"]["objective"]["max_rel_diff"] <= 1e-9
    (stand_in,) = scale["rows"]
    assert stand_in["geodesic_stand_in"] is True and stand_in["geodesic_extrapolated_s"] > 0
    assert stand_in["geodesic_s"] is None
    assert stand_in["stages"]["geodesics"]["heat_per_source_s"] > 0
    assert scale["memory_fit"]["largest_stage"] in scale_stages.SCALE_STAGES
    assert "stand-in" in printed and "needs two sizes" in printed
    from analysis import docs_bench  # its ipp docs-results page: how it was made, the tables re-printed from the file

    page = docs_bench.bench_page(docs_bench.read_bench(out, "bench"), "% generated")
    run = results["run"]
    assert run["command"].startswith("python -m ipp.bench --full --out") and f"`{run['command']}`" in page
    assert f"`{run['code_version']}`" in page and f"`{run['git_sha']}`" in page and run["wall_s"] > 0
    assert len(run["load"]["start"]) == len(run["load"]["end"]) == 3 and "- **Machine load**: 1-min" in page
    for section in ("### Benchmarks (ipp bench)", "### Scale curve (ipp bench --full)"):
        block = page.split(section)[1].split("```text\n")[1].split("\n```")[0]
        assert block and block in printed  # the very tables the run printed
    assert set(results["printed"]) == {"quick", "scale"}

    for size in (150,):  # the stand-in (and everything else) stayed in the removed temporary caches
        key = graph_stand_in._geodesic_key(cylinder_tank(facets=size))
        assert not (user_cache / "geodesic" / f"{key}.npz").exists()
    assert list(temporaries.iterdir()) == []


def test_geodesics_stage_measures_exact_mmp_in_full_up_to_the_exact_limit(tmp_path):
    from types import SimpleNamespace

    scene = cylinder_tank(facets=150)
    out = scale_stages.stage_geodesics(scene, SimpleNamespace(exact_limit=200, cache=str(tmp_path)))
    assert out["method"] == "exact" and out["stand_in"] is False and out["extrapolated"] is False
    assert out["measured_s"] > 0 and out["time_s"] == out["measured_s"] and out["heat_per_source_s"] > 0
    assert (tmp_path / "geodesic" / f"{graph_stand_in._geodesic_key(scene)}.npz").exists()


def _row(facets: int, seconds: float, scene: str = "tank", map_kind: str = "dense") -> dict:
    return {"scene": scene, "map": map_kind, "prior": "mgp", "facets": facets,
            "stages": {"trial": {"status": "ok", "time_s": seconds, "peak_mb": 100.0 + facets**2 * 1e-6},
                       "esdf": {"status": "shared", "time_s": seconds}}}


def test_slopes_are_least_squares_log_log_fits_per_series():
    """cost = 3 F^1.5 (tank, dense) and 2 F^0.8 (airliner, low-rank): the fitted slopes are 1.5 and 0.8, the
    memory fit of a + b F² recovers a and b, and a shared stage counts as measured."""
    rows = [_row(f, 3 * f**1.5) for f in (1000, 4000, 16000)]
    rows += [_row(f, 2 * f**0.8, "airliner", "lowrank") for f in (2000, 32000, 100000)]
    fitted = scale_curve.series_slopes(rows)
    assert set(fitted) == {"tank/dense/mgp", "airliner/lowrank/mgp"}
    assert fitted["tank/dense/mgp"]["trial"]["slope"] == pytest.approx(1.5, rel=1e-9)
    assert fitted["airliner/lowrank/mgp"]["trial"]["slope"] == pytest.approx(0.8, rel=1e-9)
    assert fitted["airliner/lowrank/mgp"]["esdf"]["sizes"] == 3
    memory = scale_curve.memory_fit(rows[:3], 24.0)["stages"]["trial"]
    assert memory["a_mb"] == pytest.approx(100.0) and memory["b_mb_per_facet2"] == pytest.approx(1e-6)


def test_a_child_that_dies_is_reported_and_its_dependents_skipped(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("IPP_CACHE_DIR", str(tmp_path / "user-cache"))
    monkeypatch.setenv("IPP_TEST_KILL", "cache:esdf/*")  # SIGKILL the ESDF child as it stores its result
    options = cli._parser().parse_args(["--sizes", "300", "--trial-budget", "5", "--repeats", "1", "--scenes", "tank",
                                        "--maps", "dense"])
    result = scale_curve.scale(options)
    scale_report.report_scale(result)
    stages = result["rows"][0]["stages"]
    assert stages["geodesics"]["status"] == stages["prior"]["status"] == "ok"
    assert stages["esdf"]["status"] == "killed" and "signal 9" in stages["esdf"]["error"]
    assert all(stages[name]["status"] == "skipped" for name in scale_stages.SCALE_STAGES[3:-1])
    assert stages["compare"]["status"] == "n/a"  # a dense row has nothing to compare with
    assert [(f["stage"], f["status"]) for f in result["failures"]][0] == ("esdf", "killed")
    assert "KILLED" in capsys.readouterr().out


def test_benchmarks_run_every_blas_on_one_thread():
    """In a fresh interpreter (numpy loaded, scipy not yet, as when ``python -m ipp.bench`` starts), the
    bench's limit reaches scipy's own OpenBLAS too, which threadpoolctl alone would miss."""
    script = ("import json\n"
              "from threadpoolctl import threadpool_info\n"
              "from ipp.bench import one_blas_thread\n"
              "with one_blas_thread():\n"
              "    import ipp.map.dense\n"
              "    print(json.dumps([i['num_threads'] for i in threadpool_info()\n"
              "                      if i['internal_api'] == 'openblas']))\n")
    env = {key: value for key, value in os.environ.items() if not key.endswith("_NUM_THREADS")}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, env=env)
    threads = json.loads(done.stdout)
    assert len(threads) >= 2  # numpy's OpenBLAS and scipy's
    assert threads == [1] * len(threads)


def test_lowrank_bench_builds_the_sweeps_mgp_prior(small_tank, tmp_path):
    """The low-rank benchmark reads conf/prior/*.yaml alone (no geodesic node): prior=mgp's method
    interpolation resolves to its default, and the prior is the low-rank map's Nyström one."""
    from ipp.bench.lowrank import _prior

    prior = _prior(small_tank, "lowrank", "mgp", str(tmp_path))
    assert prior.info["basis"] == "nystrom" and prior.basis.shape[0] == small_tank.n_facets
