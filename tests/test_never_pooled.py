"""Issue 24 items 2, 3, 7 and the provenance warnings, on constructed trial files written as the sweep writes them.

One folder holds two configurations per arm of every comparison: ipp and random at options.max_range=12 and 16
(coverage records only options.viewpoints), priors mgp and identity at prior.variance=1 and 2, fleets of 2 UAVs
and single UAVs at fleet.start=nearest and spread, learned and fixed hyperparameters at two truths' length scales.
Every trial's Tr(P) is ``LEVEL[arm] + OFFSET[k] − t/2`` so a paired difference is known exactly: a correct pair
differs by the two arms' levels, a wrong one by another number. References are plain loops over this construction.
"""

from __future__ import annotations

import html
import json
import math

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy import stats as sps

from analysis import beyond, claims, figures, load, report, stats

TRIALS, SEED, BUDGET = 4, 3, 60.0
TIMES = np.arange(0.0, BUDGET + 1e-9, 10.0)
OFFSET = np.array([0.3, -0.1, 0.4, -0.2])  # per trial, the same in every arm (common random numbers)
NOT_SETTINGS = ["trial", "trials", "results_dir", "cache_dir", "n_jobs", "rerun_stale", "records", "seed"]


def config(planner="ipp", prior="mgp", max_range=16.0, variance=1.0, size=1, start="nearest", learn=False,
           lengthscale=3.0, budget=BUDGET, trial=0):
    """The recorded config of one trial, as ipp.sweep.recorded_config writes it (options: only those it reads)."""
    options = {"coverage": {"viewpoints": "budgeted"}}.get(planner, {"max_range": max_range})
    planner_node = {"_target_": f"ipp.planners.{planner}",
                    **({"max_range": max_range, "waypoints": 4} if planner != "coverage" else {})}
    return {"experiment_name": "e", "budget": budget, "seed": SEED, "trial": trial, "trials": TRIALS,
            "results_dir": "/r", "cache_dir": None, "n_jobs": 1, "rerun_stale": False, "records": {"frames": "all"},
            "planner": planner_node, "prior": {"_target_": f"ipp.priors.{prior}", "variance": variance,
                                               "learn": learn},
            "options": options, "fleet": {"size": size, "start": start},
            "field": {"_target_": "ipp.fields.gp", "lengthscale": lengthscale}}


def level(cfg) -> float:
    """Tr(P) level of an arm: a distinct number per configuration, so a wrong pair shows in the mean."""
    return (10.0 * ["ipp", "coverage", "random"].index(cfg["planner"]["_target_"].rsplit(".", 1)[1])
            + cfg["options"].get("max_range", 0.0) + 100.0 * ["mgp", "identity"].index(
                cfg["prior"]["_target_"].rsplit(".", 1)[1]) + 3.0 * cfg["prior"]["variance"]
            + 50.0 * cfg["fleet"]["size"] + 7.0 * (cfg["fleet"]["start"] == "spread")
            + 5.0 * cfg["prior"]["learn"] + 0.5 * cfg["field"]["lengthscale"] + cfg["budget"] / 1000)


def trial_frame(cfg, k) -> pd.DataFrame:
    """Records of trial k: Tr(P) = level + OFFSET[k] − t/2; RMSE = level/1000 + 0.001·k − t/1e4; one image every
    10 s, by UAV (i mod size), each at its own pose."""
    t = TIMES[TIMES <= cfg["budget"]]
    size, learned = cfg["fleet"]["size"], cfg["prior"]["learn"]
    pose = np.array([(float(i), level(cfg), 1.0, 0.0) for i in range(len(t))])
    names = {"planner": cfg["planner"]["_target_"].rsplit(".", 1)[1],
             "prior": cfg["prior"]["_target_"].rsplit(".", 1)[1]}
    return pd.DataFrame({
        "experiment": "e", "scene": "tank", "field": "gp", **names, "trial": np.int64(k), "seed": np.int64(SEED),
        "t": t, "trace": level(cfg) + OFFSET[k] - t / 2, "rmse": level(cfg) / 1000 + 0.001 * k - t / 1e4,
        "nll": -level(cfg) / 100 + 0.01 * k - t / 1e3, "x": pose[:, 0], "y": pose[:, 1], "z": pose[:, 2],
        "yaw": pose[:, 3], "uav": np.arange(len(t)) % size, "replan": np.arange(len(t)) // 2,
        "plan_s": 0.1, "clearance": 2.0, "learn_s": 0.2 if learned else np.nan,
        "variance_hat": 1.5 if learned else np.nan, "lengthscale_hat": 3.1 if learned else np.nan})


def write(root, cfg, k, frame=None, **meta):
    """Trial k of ``cfg`` into root as the sweep writes it (records ``frame``, default :func:`trial_frame`)."""
    root.mkdir(parents=True, exist_ok=True)
    cfg = {**cfg, "trial": k}
    digest = json.dumps({key: v for key, v in cfg.items() if key not in NOT_SETTINGS}, sort_keys=True)
    record = {"config": cfg, "config_hash": str(abs(hash(digest))), "code_version": "c0de", "status": "ok",
              "budget": cfg["budget"], "fallbacks": 0, "not_settings": NOT_SETTINGS,
              "numeric_env_id": "X86_V4|openblas 0.3.30 Haswell|1 thread", "versions": {"numpy": "2.4.1"}, **meta}
    name = f"{abs(hash(digest)):x}-t{k}.parquet"
    table = pa.Table.from_pandas(trial_frame(cfg, k) if frame is None else frame, preserve_index=False)
    pq.write_table(table.replace_schema_metadata({b"ipp": json.dumps(record).encode()}), root / name)
    return root / name


PLANNER_ARMS = [config(p, max_range=r) for p in ("ipp", "random") for r in (12.0, 16.0)] + [config("coverage")]
PRIOR_ARMS = [config("ipp", prior, variance=v) for prior in ("mgp", "identity") for v in (1.0, 2.0)]


def build(root, arms) -> pd.DataFrame:
    for cfg in arms:
        for k in range(TRIALS):
            write(root, cfg, k)
    return load.load_results(root)


def unique(arms):
    return list({json.dumps(a, sort_keys=True): a for a in arms}.values())


@pytest.fixture(scope="module")
def paired(tmp_path_factory):
    return build(tmp_path_factory.mktemp("pairs") / "r", unique(PLANNER_ARMS + PRIOR_ARMS))


def test_planner_pairs_match_every_setting_both_arms_record(paired):
    """ipp[12] pairs with random[12] only (the old pair key dropped options: also with random[16]); coverage
    records no max_range, so both ipp arms pair with it."""
    values = stats.trial_values(paired[paired["prior"] == "mgp"], [30.0])
    diffs = stats.paired_differences(values[values["metric"] == "trace"], "ipp", ["coverage", "random"])
    got = {(r.config, r.baseline, r.baseline_config, r.stat): (r.n, r.mean) for r in diffs.itertuples()}
    at30 = {k[:3]: v for k, v in got.items() if k[3] == "value"}
    label = "options.max_range={r:g}, planner.max_range={r:g}"  # ipp also has prior.variance=2 trials
    expected = {}
    for r in (12.0, 16.0):
        ipp, rival = label.format(r=r) + ", prior.variance=1", label.format(r=r)
        expected[ipp, "random", rival] = level(config("ipp", max_range=r)) - level(config("random", max_range=r))
        expected[ipp, "coverage", ""] = level(config("ipp", max_range=r)) - level(config("coverage"))
    assert set(at30) == set(expected)
    for key, diff in expected.items():
        assert at30[key][0] == TRIALS and at30[key][1] == pytest.approx(diff, abs=1e-12), key


def test_arms_agree_compares_shared_leaves_only():
    a = json.dumps({"planner._target_": '"ipp"', "planner.max_range": "12.0", "options.max_range": "12.0",
                    "options.greedy_time": '"nfabian"'})
    same = json.dumps({"planner._target_": '"random"', "planner.max_range": "12.0", "options.max_range": "12.0"})
    other = json.dumps({"planner._target_": '"random"', "planner.max_range": "16.0", "options.max_range": "16.0"})
    cover = json.dumps({"planner._target_": '"coverage"', "options.viewpoints": '"budgeted"'})
    assert load.arms_agree(a, same, "planner") and load.arms_agree(a, cover, "planner")
    assert not load.arms_agree(a, other, "planner")
    with pytest.raises(ValueError, match="dimension='fleet': arms_agree compares config groups"):
        load.arms_agree(a, same, "fleet")


def test_prior_pairs_match_the_shared_prior_settings(paired):
    values = stats.trial_values(paired[paired["planner"] == "ipp"], [30.0])
    values = values[(values["metric"] == "trace") & (values["stat"] == "value")]
    diffs = stats.paired_differences(values, "mgp", ["identity"], by="prior")
    got = {(r.config, r.baseline_config): (r.n, r.mean) for r in diffs.itertuples()}
    # mgp flew max_range 12 and 16 at variance 1, and 16 at variance 2; identity 16 at variance 1 and 2: each
    # identity group pairs with the mgp group of its variance at 16 m, and mgp at 12 m pairs with none.
    assert sorted(got) == [(f"options.max_range=16, planner.max_range=16, prior.variance={v}", f"prior.variance={v}")
                           for v in (1, 2)]
    for (config_a, _), (n, mean) in got.items():
        v = 1.0 if "variance=1" in config_a else 2.0
        assert n == TRIALS
        assert mean == pytest.approx(level(config("ipp", "mgp", 16.0, v)) - level(config("ipp", "identity", 16.0, v)))


def test_fig4_fig6_claims_summary_and_figures_keep_the_configurations_apart(paired, tmp_path):
    table = claims.evaluate(paired, [30.0])[0]
    fig4 = table[(table["figure"] == "Fig.4") & (table["metric"] == "trace") & (table["stat"] == "value")]
    random = fig4[(fig4["planner"] == "ipp") & (fig4["baseline"] == "random")]
    # per max_range (random flew only the mgp prior at variance 1): never 12 with 16
    assert len(random) == 2 and all(("max_range=12" in a) == ("max_range=12" in b)
                                        for a, b in zip(random["config"], random["baseline_config"], strict=True))
    assert (fig4["n"] == TRIALS).all()
    # every pair of planners: coverage records no max_range, so it pairs with random at 12 m and at 16 m
    assert sorted(fig4.loc[fig4["planner"] == "coverage", "baseline_config"]) == [
        "options.max_range=12, planner.max_range=12", "options.max_range=16, planner.max_range=16"]
    fig6 = table[(table["figure"] == "Fig.6") & (table["stat"] == "value")]
    assert len(fig6) == 2 and (fig6["n"] == TRIALS).all()
    assert all(b in a for a, b in zip(fig6["config"], fig6["baseline_config"], strict=True))  # prior.variance=v
    summary = stats.summary_table(paired, [30.0])
    rows = summary[(summary["planner"] == "ipp") & (summary["baseline"] == "random") & (summary["metric"] == "trace")
                   & (summary["stat"] == "value")]
    assert sorted(zip(rows["config"], rows["baseline_config"], strict=True)) == sorted(
        zip(random["config"], random["baseline_config"], strict=True))
    groups = summary[summary["baseline"] == ""]
    assert (groups.groupby([*load.GROUP, "metric", "stat", "t"])["n"].max() == TRIALS).all()
    bands = stats.band(stats.resample(paired))
    for _, fig, _ in figures.curve_figures(bands, paired, "planner"):
        legend = [t.get_text() for t in fig.legends[0].get_texts()]
        assert len(legend) == len(set(legend)) and all("(n=4)" in x for x in legend)
    (ipp_mgp,) = [f for name, f, _ in figures.curve_figures(bands, paired, "planner") if name.endswith("mgp")]
    assert len(ipp_mgp.legends[0].get_texts()) == 3 + 2 + 1  # ipp 12 + 16 m (variance 1), 16 m (2); random 2; coverage


FLEET_ARMS = [config("ipp", size=n, start=s, budget=b) for n in (1, 2) for s in ("nearest", "spread")
              for b in (BUDGET, BUDGET / 2)] + [config("ipp", size=1, start=s, budget=2 * BUDGET)
                                                 for s in ("nearest", "spread")]
LEARN_ARMS = [config("ipp", learn=learn, lengthscale=ls, budget=BUDGET) for learn in (False, True)
              for ls in (2.0, 4.0)]


@pytest.fixture(scope="module")
def beyond_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("beyond") / "r"
    build(root, unique(FLEET_ARMS + LEARN_ARMS))
    return root


@pytest.fixture(scope="module")
def beyond_records(beyond_root):
    return load.load_results(beyond_root)


def test_fleet_claims_pair_only_equal_other_settings(beyond_records):
    table = claims.evaluate(beyond_records, [30.0])[0]
    fleet = table[(table["figure"] == claims.FLEET) & (table["metric"] == "trace")]
    assert len(fleet) and (fleet["n"] == TRIALS).all()
    for r in fleet.itertuples():
        start_a = "spread" if "fleet.start=spread" in r.config else "nearest"
        start_b = "spread" if "fleet.start=spread" in r.baseline_config else "nearest"
        assert start_a == start_b, (r.config, r.baseline_config)  # the old label-stripping key pooled them
    same = fleet[(fleet["claim"] == "2 UAVs < 1 UAV") & (fleet["stat"] == "value")]
    # per start and per budget (30 s and 60 s fleets each have a 1-UAV arm of the same budget)
    assert len(same) == 2 * 2
    for r in same.itertuples():
        start = "spread" if "spread" in r.config else "nearest"
        budget = BUDGET / 2 if "budget=30" in r.config else BUDGET
        want = level(config("ipp", size=2, start=start, budget=budget)) - level(
            config("ipp", size=1, start=start, budget=budget))
        assert r.mean == pytest.approx(want, abs=1e-12)
    total = fleet[fleet["claim"] == "2 UAVs × B/2 < 1 UAV × B"]
    assert len(total) == 2 * 2  # B = 60 (fleet 30 s) and B = 120 (fleet 60 s), per start


def test_learn_claims_pair_each_truth_with_its_own(beyond_records):
    table = claims.evaluate(beyond_records, [30.0])[0]
    learn = table[(table["figure"] == claims.LEARN) & (table["metric"] == "rmse") & (table["stat"] == "value")]
    assert len(learn) == 2 and (learn["n"] == TRIALS).all()
    for r in learn.itertuples():
        ls = 2.0 if "field.lengthscale=2" in r.config else 4.0
        assert f"field.lengthscale={ls:g}" in r.baseline_config
        want = (level(config("ipp", learn=True, lengthscale=ls)) - level(config("ipp", lengthscale=ls))) / 1000
        assert r.mean == pytest.approx(want, abs=1e-12)
    assert not table.loc[table["figure"] == claims.LEARN, "by_construction"].any()


def test_fleet_and_learn_tables_have_a_row_per_group(beyond_root, beyond_records):
    groups = beyond_records.drop_duplicates(load.GROUP)[load.GROUP]
    fleet = beyond.fleet_table(beyond_records, load.load_metadata(beyond_root))
    assert len(fleet) == len(groups) and (fleet["n"] == TRIALS).all()
    assert set(fleet["config"]) == set(groups["config"])
    learn = beyond.learn_table(beyond_records)
    assert len(learn) == len(groups) and set(learn["config"]) == set(groups["config"])
    one = learn[learn["config"] == groups["config"].iloc[0]].iloc[0]
    trials = beyond_records[beyond_records["config"] == one["config"]]
    at30 = trials[trials["t"] == 30.0]["rmse"].to_numpy()
    half = sps.t.ppf(0.975, TRIALS - 1) * at30.std(ddof=1) / math.sqrt(TRIALS)
    assert one["RMSE @30"] == f"{at30.mean():.3f} ± {half:.3f}"


# --- item 3: claims that cannot fail -------------------------------------------------------------------------


def test_a_fleet_claim_while_uav0_flies_the_single_path_is_by_construction(tmp_path):
    """UAV 0 of the fleet takes the single UAV's images until 30 s (the same poses at the same times), UAV 1 adds
    others: with fixed hyperparameters Tr(P) at 10 and 30 s cannot be higher, whatever the numbers say (listed
    apart); from 40 s UAV 0 leaves the path: Tr(P) at 60 s and the area are verdicts, and RMSE always is."""
    single, fleet = config("ipp", size=1), config("ipp", size=2)
    for k in range(TRIALS):
        one = trial_frame(single, k)
        uav0 = one.assign(uav=0, trace=one["trace"] - 1.0, x=np.where(one["t"] <= 30.0, one["x"], one["x"] + 0.5))
        uav1 = one.assign(uav=1, trace=one["trace"] - 1.0, y=one["y"] + 9.0)
        write(tmp_path, single, k, one)
        write(tmp_path, fleet, k, pd.concat([uav0, uav1], ignore_index=True))
    records = load.load_results(tmp_path)
    table = claims.evaluate(records, [10.0, 30.0, 60.0])[0]
    rows = table[(table["figure"] == claims.FLEET)].set_index(["metric", "stat", "t"])
    assert rows.loc[("trace", "value", 10.0), "verdict"] == claims.BY_CONSTRUCTION
    assert rows.loc[("trace", "value", 30.0), "verdict"] == claims.BY_CONSTRUCTION
    assert rows.loc[("trace", "value", 60.0), "verdict"] == "holds"
    assert rows.loc[("trace", "area", BUDGET), "verdict"] == "holds"
    assert not rows.xs("rmse")["by_construction"].any()
    by_stem = dict(tuple(records.groupby("stem")))
    (a,) = [s for s, g in by_stem.items() if g["uav"].max() == 1 and g["trial"].iloc[0] == 0]
    (b,) = [s for s, g in by_stem.items() if g["uav"].max() == 0 and g["trial"].iloc[0] == 0]
    for t_a, t_b in ((30.0, 30.0), (40.0, 30.0), (40.0, 40.0), (60.0, 0.0), (0.0, 10.0)):
        assert claims.sees_more(by_stem[a], by_stem[b], t_a, t_b) == sees_more_reference(by_stem[a], by_stem[b],
                                                                                          t_a, t_b), (t_a, t_b)


def sees_more_reference(a, b, t_a, t_b):
    """Plain loop: every image of b up to t_b takes an unused equal pose among a's images up to t_a."""
    pool = [tuple(r) for r in a.loc[a["t"] <= t_a, ["x", "y", "z", "yaw"]].to_numpy()]
    for r in b.loc[b["t"] <= t_b, ["x", "y", "z", "yaw"]].to_numpy():
        if tuple(r) not in pool:
            return False
        pool.remove(tuple(r))
    return True


def test_fig8_falls_is_a_verdict_only_with_learned_hyperparameters(beyond_records):
    table = claims.evaluate(beyond_records, [30.0])[0]
    falls = table[(table["figure"] == "Fig.8") & (table["metric"] == "trace")]
    learning = falls["config"].str.contains("prior.learn=true")
    assert learning.any() and (~learning).any()
    assert (falls.loc[~learning, "verdict"] == claims.BY_CONSTRUCTION).all()
    assert (falls.loc[learning, "verdict"] != claims.BY_CONSTRUCTION).all()
    rmse = table[(table["figure"] == "Fig.8") & (table["metric"] == "rmse")]
    assert not rmse["by_construction"].any()  # RMSE can rise: always a verdict
    line = claims.footer(table)
    assert f"{(falls['verdict'] == claims.BY_CONSTRUCTION).sum()} more hold by construction" in line
    assert line.startswith(f"{(table['verdict'] != claims.BY_CONSTRUCTION).sum()} claims testable")


# --- item 7 and the provenance warnings ----------------------------------------------------------------------


def test_skipped_files_are_counted_per_folder_and_group_everywhere(tmp_path, capsys):
    root = tmp_path / "r"
    arms = [config("ipp"), config("coverage")]
    for cfg in arms:
        for k in range(TRIALS):
            write(root, cfg, k)
    broken = write(root / "more", config("ipp"), 3)  # a damaged file whose metadata still names its settings
    data = broken.read_bytes()
    meta_only = pa.Table.from_pandas(pd.DataFrame({"t": [0.0]}), preserve_index=False)  # no trace column
    pq.write_table(meta_only.replace_schema_metadata(pq.read_schema(broken).metadata), broken)
    (root / "more" / "garbage.parquet").write_bytes(data[:100])  # truncated: nothing readable
    records = load.load_results(root)
    assert len(records.attrs["skipped"]) == 2
    (line,) = load.skipped_lines(records)
    assert line == ("skipped 2 unreadable trial file(s) in more/ (not in any statistic): e · tank · gp · mgp · ipp: 1; "
                    "metadata unreadable: 1")
    outputs = {
        "summary": stats.summary_markdown(stats.summary_table(records, [30.0]), load.notes(records)),
        "claims": claims.markdown(*claims.evaluate(records, [30.0]), load.notes(records)),
    }
    for name, text in outputs.items():
        assert f"**warning:** {line}" in text, name
    out = tmp_path / "figs"
    assert figures.main([str(root), "--out", str(out), "--no-3d"]) == 0
    log = capsys.readouterr().out
    assert f"warning: {line}" in log and line in (out / "summary.md").read_text() and \
        line in (out / "claims.md").read_text()
    assert claims.main([str(root)]) == 0 and f"warning: {line}" in capsys.readouterr().out
    index = report.build(root, tmp_path / "report", times=[30.0])
    assert index.read_text().count(html.escape(line)) == 3  # the run section, the summary, the claims


def test_mixed_numeric_environments_and_packages_are_warned(tmp_path, capsys):
    root = tmp_path / "r"
    for k in range(TRIALS):  # ipp: two environments in one group; coverage: uniform, but another numpy
        write(root, config("ipp"), k, numeric_env_id="AVX512" if k < 2 else "AVX2")
        write(root, config("coverage"), k, numeric_env_id="AVX512", versions={"numpy": "2.4.0"})
    for k in range(TRIALS):  # random: an old file without provenance, the rest recorded
        write(root, config("random"), k, **({"numeric_env_id": None, "versions": None} if k == 0 else {}))
    records = load.load_results(root)
    lines = records.attrs["warnings"]
    assert ("e · tank · gp · mgp · ipp: its 4 trials mix numeric environments AVX2 (2), AVX512 (2): its statistics "
            "pool results that may differ in the last bits (and in near-tie decisions)") in lines
    assert any(x.startswith("e · tank · gp · mgp · random: its 4 trials mix numeric environments "
                            "X86_V4|openblas 0.3.30 Haswell|1 thread (3), unrecorded (1); numpy 2.4.1 (3), "
                            "unrecorded (1)") for x in lines)
    assert not any(x.startswith("e · tank · gp · mgp · coverage") for x in lines)
    (across,) = [x for x in lines if x.startswith("e · tank · gp:")]  # coverage is uniform, but not like ipp
    assert across == ("e · tank · gp: the groups compared here mix numeric environments AVX2 (2), AVX512 (6), "
                      "X86_V4|openblas 0.3.30 Haswell|1 thread (3), unrecorded (1); numpy 2.4.0 (4), 2.4.1 (7), "
                      "unrecorded (1): their differences include the environments'")
    assert all(f"warning: {x}" in capsys.readouterr().err for x in lines[:1])
    text = stats.summary_markdown(stats.summary_table(records, [30.0]), load.notes(records))
    assert all(f"**warning:** {x}" in text for x in lines)


def test_a_setting_each_arm_holds_at_its_own_default_does_not_unpair_them(tmp_path):
    """ipp and random each record planner.iterations at one value of their own (as ipp's 45 and the global
    planner's 20 CMA-ES iterations): the arms pair (the rivals run lost every ipp-vs-global claim when any shared
    leaf had to be equal); a leaf both arms sweep still pairs like with like (the test above)."""
    arms = []
    for planner, iterations in (("ipp", 45), ("random", 20)):
        cfg = config(planner)
        arms.append({**cfg, "planner": {**cfg["planner"], "iterations": iterations}})
    records = build(tmp_path / "r", arms)
    values = stats.trial_values(records, [30.0])
    diffs = stats.paired_differences(values[values["metric"] == "trace"], "ipp", ["random"])
    at30 = diffs[diffs["stat"] == "value"]
    assert list(at30["n"]) == [TRIALS]
    assert float(at30["mean"].iloc[0]) == pytest.approx(level(arms[0]) - level(arms[1]), abs=1e-12)
    swept = json.dumps({"planner._target_": '"a"', "planner.iterations": "45"})
    assert not load.arms_agree(swept, json.dumps({"planner._target_": '"b"', "planner.iterations": "20"}),
                               "planner", {"planner.iterations"})
    assert load.arms_agree(swept, json.dumps({"planner._target_": '"b"', "planner.iterations": "20"}), "planner", set())
