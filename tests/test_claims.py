"""analysis.claims (the paper's claims with verdicts), claims.md from analysis.figures, and the ablation
(analysis.ablation's plan and table, experiments/ablation.py's commands) on constructed records.

References are independent of analysis.stats: per-trial differences written into the constructed curves, CI
half-widths from scipy.stats.t.ppf by hand.
"""

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy import stats as sps

from analysis import ablation, claims, docs_results, figures, load, report, stats

REPO = Path(__file__).resolve().parents[1]
BUDGET, TRIALS, SEED = 120.0, 5, 7
TIMES = np.arange(0.0, BUDGET + 1e-9, 10.0)  # one record every 10 s
NOISE = np.array([0.1, -0.2, 0.3, 0.0, -0.1])  # ipp's per-trial Tr(P) offset: ipp − coverage = NOISE − 10
TIE = np.array([0.01, -0.01, 0.02, -0.02, 0.0])  # coverage's RMSE offset: ipp − coverage RMSE = −TIE, mean 0
MINE = "nearest"  # a planner that is not built in (a user's plug-in): compared like the built-ins


def write_parquet(path, df, meta):
    table = pa.Table.from_pandas(df, preserve_index=False)
    pq.write_table(table.replace_schema_metadata({b"ipp": json.dumps(meta).encode()}), path)


def curves(planner, prior, k):
    """Tr(P) and RMSE of trial k: ipp beats coverage in Tr(P) (by 10, noisy), ties it in RMSE (offsets TIE of mean
    0); random beats ipp in Tr(P) (by 10, noisy: ipp < random fails) and is worse in RMSE (by 0.05 + 0.002 t); its
    RMSE rises over the mission (Fig. 8 fails). mGP beats identity in RMSE by 0.03, ties spd."""
    t = TIMES
    trace = 100.0 - 0.5 * t + NOISE[k]
    rmse = 0.3 - 0.001 * t
    if planner == "coverage":
        trace, rmse = trace - NOISE[k] + 10.0, rmse + TIE[k]
    elif planner == "random":
        trace, rmse = trace - 20.0 + 0.5 * NOISE[k] ** 2, 0.35 + 0.001 * t
    elif planner == MINE:  # a user's planner: 5 below ipp in Tr(P) (noisy), 0.02 above it in RMSE
        trace, rmse = trace - 5.0 + 10.0 * TIE[k], rmse + 0.02
    if prior == "identity":
        rmse = rmse + 0.03
    elif prior == "spd":
        rmse = rmse + TIE[::-1][k]
    return trace, rmse


def records(planner, prior, k, field="heat", experiment="planners"):
    trace, rmse = curves(planner, prior, k)
    return pd.DataFrame({"experiment": experiment, "scene": "cylinder", "field": field, "prior": prior,
                         "planner": planner, "trial": np.int64(k), "seed": np.int64(SEED), "t": TIMES,
                         "trace": trace, "rmse": rmse, "clearance": 2.0})


def meta(planner, prior, k, budget=BUDGET, extra=None):
    """Metadata as the sweep writes it (resolved config with the keys that are not settings)."""
    config = {"experiment_name": "planners", "budget": budget, "seed": SEED, "trial": k, "trials": TRIALS,
              "results_dir": "/x", "planner": {"_target_": f"ipp.planners.{planner}"},
              "prior": {"_target_": f"ipp.priors.{prior}"}, **(extra or {})}
    return {"config": config, "config_hash": f"{planner}{prior}{budget}{extra}", "code_version": "c0de",
            "status": "ok", "budget": budget, "fallbacks": 0}


def build(root, arms=(("ipp", "mgp"), ("coverage", "mgp"), ("random", "mgp"), ("ipp", "identity"),
                      ("ipp", "spd")), budget=BUDGET):
    root.mkdir(parents=True, exist_ok=True)
    for planner, prior in arms:
        for k in range(TRIALS):
            df = records(planner, prior, k)
            df = df[df["t"] <= budget]
            write_parquet(root / f"planners-cylinder-heat-{prior}-{planner}-b{budget:g}-t{k}.parquet", df,
                          meta(planner, prior, k, budget))
    return root


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    return build(tmp_path_factory.mktemp("claims") / "results")


@pytest.fixture(scope="module")
def table(results):
    return claims.evaluate(load.load_results(results))[0]


def pick(table, figure, claim, metric, stat, t=None):
    rows = table[(table["figure"] == figure) & (table["claim"] == claim) & (table["metric"] == metric)
                 & (table["stat"] == stat)]
    if t is not None:
        rows = rows[rows["t"] == t]
    assert len(rows) == 1, (figure, claim, metric, stat, t, len(rows))
    return rows.iloc[0]


def t_half(x, level=0.95):
    """Hand computation: t.ppf((1 + level)/2, n − 1) · sd(x, ddof=1) / √n."""
    x = np.asarray(x, float)
    return sps.t.ppf(0.5 + level / 2, len(x) - 1) * np.std(x, ddof=1) / math.sqrt(len(x))


def test_win_loss_tie_verdicts(table):
    for t in (30.0, 60.0, 120.0):
        win = pick(table, "Fig.4", "ipp < coverage", "trace", "value", t)
        assert win["verdict"] == "holds" and win["mean"] == pytest.approx(NOISE.mean() - 10) and win["n"] == TRIALS
        loss = pick(table, "Fig.4", "ipp < random", "trace", "value", t)
        assert loss["verdict"] == "fails" and loss["mean"] == pytest.approx(20 - 0.5 * (NOISE**2).mean())
        tie = pick(table, "Fig.4", "ipp < coverage", "rmse", "value", t)
        assert tie["verdict"] == "inconclusive" and tie["mean"] == pytest.approx(0.0, abs=1e-12)
        assert tie["lo"] < 0 < tie["hi"]
        assert pick(table, "Fig.4", "ipp < random", "rmse", "value", t)["verdict"] == "holds"
        # Fig. 6: mGP beats identity by 0.03 in every trial (half-width 0), ties spd.
        fig6 = pick(table, "Fig.6", "mgp < identity", "rmse", "value", t)
        assert fig6["verdict"] == "holds" and fig6["mean"] == pytest.approx(-0.03) and fig6["half"] < 1e-12
        assert pick(table, "Fig.6", "mgp < spd", "rmse", "value", t)["verdict"] == "inconclusive"
    # Fig. 8: Tr(P) falls by 60 for every planner — by construction (fixed hyperparameters: fusion only subtracts
    # variance), so not a verdict; random's RMSE rises by 0.12 (RMSE can rise: a verdict).
    falls = table[(table["figure"] == "Fig.8") & (table["metric"] == "trace")]
    assert len(falls) == 5 and np.allclose(falls["mean"], -60.0)
    assert (falls["verdict"] == claims.BY_CONSTRUCTION).all() and falls["by_construction"].all()
    assert not table.loc[table["figure"] != "Fig.8", "by_construction"].any()
    assert (falls["t"] == BUDGET).all()
    rises = pick(table, "Fig.8", "random falls", "rmse", "change")
    assert rises["verdict"] == "fails" and rises["mean"] == pytest.approx(0.12)
    ipp = table[(table["figure"] == "Fig.8") & (table["claim"] == "ipp falls") & (table["metric"] == "rmse")]
    assert sorted(ipp["prior"]) == ["identity", "mgp", "spd"] and (ipp["verdict"] == "holds").all()
    assert np.allclose(ipp["mean"], -0.12)


def test_claims_count_and_no_claim_without_both_arms(table):
    # Fig. 4: every pair of 3 planners (3) × 2 metrics × (3 times + area); Fig. 6: every pair of 3 priors (3) × RMSE
    # × 4; Fig. 8: 5 groups × 2 metrics.
    assert (table["figure"] == "Fig.4").sum() == 24
    assert (table["figure"] == "Fig.6").sum() == 12
    assert (table["figure"] == "Fig.8").sum() == 10
    assert set(table.loc[table["figure"] == "Fig.4", "prior"]) == {"mgp"}  # identity/spd have no coverage arm
    assert set(table.loc[table["figure"] == "Fig.6", "planner"]) == {"ipp"}
    assert set(table["verdict"]) <= {*claims.VERDICTS, claims.BY_CONSTRUCTION}


def test_half_width_equals_hand_computation(table):
    win = pick(table, "Fig.4", "ipp < coverage", "trace", "value", 30.0)
    assert win["half"] == pytest.approx(t_half(NOISE - 10), rel=1e-12)
    tie = pick(table, "Fig.4", "ipp < coverage", "rmse", "value", 60.0)
    assert tie["half"] == pytest.approx(t_half(-TIE), rel=1e-9)


def test_level_changes_the_half_width(results):
    t90 = claims.evaluate(load.load_results(results), level=0.9)[0]
    win = pick(t90, "Fig.4", "ipp < coverage", "trace", "value", 30.0)
    assert win["half"] == pytest.approx(t_half(NOISE - 10, 0.9), rel=1e-12) and win["level"] == 0.9


def test_verdict_and_direction_edges():
    assert claims.verdict(-1.0, 0.5) == "holds" and claims.verdict(1.0, 0.5) == "fails"
    assert claims.verdict(-1.0, 1.0) == "inconclusive"  # CI touches 0: includes it
    assert claims.verdict(-1.0, float("nan")) == "inconclusive"  # n < 2: no CI
    assert claims.verdict(-1.0, 0.0) == "holds"  # every pair the same negative difference
    assert claims.direction(2.0, 1.0) == 1 and claims.direction(0.0, 0.0) == 0


def test_times_beyond_the_horizon_are_skipped(tmp_path):
    root = build(tmp_path / "r", arms=(("ipp", "mgp"), ("coverage", "mgp")), budget=100.0)
    table = claims.evaluate(load.load_results(root))[0]
    values = table[(table["figure"] == "Fig.4") & (table["stat"] == "value")]
    assert sorted(values["t"].unique()) == [30.0, 60.0]  # no 120 s, and no 120 s clipped to 100 s
    assert set(table.loc[table["stat"] == "area", "t"]) == {100.0}


def test_configs_are_never_pooled(tmp_path):
    root = build(tmp_path / "r", arms=(("ipp", "mgp"), ("coverage", "mgp")))
    build(root, arms=(("ipp", "mgp"), ("coverage", "mgp")), budget=60.0)
    table = claims.evaluate(load.load_results(root))[0]
    at30 = table[(table["figure"] == "Fig.4") & (table["stat"] == "value") & (table["t"] == 30.0)
                 & (table["metric"] == "trace")]
    assert sorted(at30["config"]) == ["budget=120", "budget=60"] and (at30["n"] == TRIALS).all()
    assert "{budget=60}" in claims.lines(at30)[1] or "{budget=60}" in claims.lines(at30)[0]


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "analysis.claims", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


def test_cli_lines_json_and_exit_0(results, tmp_path):
    out = tmp_path / "c" / "claims.json"
    proc = run_cli(results, "--json", out)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    claim_lines = [x for x in lines if x.split(" ", 1)[0] in claims.VERDICTS]
    assert len(claim_lines) == 41  # 46 claims, of which Fig. 8's 5 "Tr(P) falls" are listed apart
    apart = lines.index(claims.CONSTRUCTION_HEAD)
    assert lines[apart + 1:apart + 6] and all(x.startswith("by construction  Fig.8") and "Tr(P)" in x
                                              for x in lines[apart + 1:apart + 6])
    assert all(lines.index(x) < apart for x in claim_lines)
    win = next(x for x in claim_lines if "ipp < coverage" in x and "Tr(P)" in x and "@30 s" in x)
    half = t_half(NOISE - 10)
    assert win.split()[:2] == ["holds", "Fig.4"]
    assert f"Δ = {NOISE.mean() - 10:.2f} ± {half:.2f}" in win and "(n=5)" in win
    assert win.endswith("[planners cylinder heat mgp]")
    assert "41 claims testable:" in proc.stdout and "Student t" in proc.stdout
    assert "; 5 more hold by construction (listed apart, not verdicts)" in proc.stdout
    data = json.loads(out.read_text())
    assert isinstance(data, list) and len(data) == 46
    first = next(d for d in data if d["claim"] == "ipp < coverage" and d["metric"] == "trace" and d["t"] == 30)
    assert {"claim", "figure", "metric", "stat", "t", "mean", "half", "n", "verdict", "experiment", "scene",
            "field", "prior", "planner", "config", "baseline"} <= set(first)
    assert first["verdict"] == "holds" and first["n"] == 5 and first["half"] == pytest.approx(half)
    assert not list(out.parent.glob(".*tmp"))  # written atomically: no temp file left


@pytest.mark.parametrize("case", ["missing", "empty", "level", "level_text"])
def test_cli_bad_input_exit_2(results, tmp_path, case):
    args = {"missing": [tmp_path / "nothing"], "empty": [tmp_path], "level": [results, "--level", "1.5"],
            "level_text": [results, "--level", "high"]}[case]
    proc = run_cli(*args)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("error:")
    if case == "level":
        assert "1.5" in line and "(0, 1)" in line


def test_inconclusive_without_ci_for_a_single_trial(tmp_path):
    root = tmp_path / "r"
    root.mkdir()
    for planner in ("ipp", "coverage"):
        write_parquet(root / f"{planner}.parquet", records(planner, "mgp", 0), meta(planner, "mgp", 0))
    table = claims.evaluate(load.load_results(root))[0]
    verdicts = table[~table["by_construction"]]
    assert (verdicts["verdict"] == "inconclusive").all() and (table["n"] == 1).all()
    assert "(no CI)" in claims.lines(table)[0]


def test_figures_write_claims_md(results, tmp_path):
    out = tmp_path / "figs"
    assert figures.main([str(results), "--out", str(out), "--no-3d"]) == 0
    text = (out / "claims.md").read_text()
    rows = [x for x in text.splitlines() if x.startswith("| ") and x.split(" | ")[0][2:] in claims.VERDICTS]
    assert len(rows) == 41
    apart = text.split(claims.CONSTRUCTION_HEAD)[1]
    assert apart.count("| by construction | Fig.8 |") == 5 and "| holds |" not in apart
    expected = claims.markdown(claims.evaluate(load.load_results(results))[0])
    assert text == expected
    done = claims.main([str(results), "--json", str(tmp_path / "claims.json")])  # what ipp claims --json writes
    assert done == 0 and (out / "claims.json").read_text() == (tmp_path / "claims.json").read_text()
    assert "| holds | Fig.4 | ipp < coverage | Tr(P) | @30 s |" in text


def hand_verdict(mean, half):
    return "holds" if mean + half < 0 else "fails" if mean - half > 0 else "inconclusive"


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    """The three built-ins and a user's planner (MINE), one prior."""
    arms = (("ipp", "mgp"), ("coverage", "mgp"), ("random", "mgp"), (MINE, "mgp"))
    return build(tmp_path_factory.mktemp("four") / "r", arms=arms)


def test_a_fourth_planner_gets_paired_claims_with_the_built_ins(four):
    """Issue 25 item 1: claims compare every planner in a folder with every other. The user's planner sorts after
    the built-ins, so each built-in is the claimed-lower arm: "ipp < nearest" fails (nearest is 5 lower in Tr(P)),
    and holds in RMSE (nearest is 0.02 higher). Values, half-widths and verdicts from the curves by hand."""
    table = claims.evaluate(load.load_results(four))[0]
    fig4 = table[table["figure"] == "Fig.4"]
    assert sorted(set(fig4["claim"])) == sorted(f"{a} < {b}" for a, b in [
        ("ipp", "coverage"), ("ipp", "random"), ("coverage", "random"), ("ipp", MINE), ("coverage", MINE),
        ("random", MINE)])
    at = list(TIMES).index(30.0)
    for rival in ("ipp", "coverage", "random"):
        for metric, column in (("trace", 0), ("rmse", 1)):
            d = np.array([curves(rival, "mgp", k)[column][at] - curves(MINE, "mgp", k)[column][at]
                          for k in range(TRIALS)])
            row = pick(table, "Fig.4", f"{rival} < {MINE}", metric, "value", 30.0)
            assert row["n"] == TRIALS and row["mean"] == pytest.approx(d.mean(), abs=1e-12)
            assert row["half"] == pytest.approx(t_half(d), rel=1e-9, abs=1e-12)
            assert row["verdict"] == hand_verdict(d.mean(), t_half(d)) and row["baseline"] == MINE
    assert pick(table, "Fig.4", f"ipp < {MINE}", "trace", "value", 30.0)["verdict"] == "fails"
    assert pick(table, "Fig.4", f"ipp < {MINE}", "rmse", "value", 30.0)["verdict"] == "holds"
    assert pick(table, "Fig.8", f"{MINE} falls", "rmse", "change")["n"] == TRIALS
    # the built-ins' claims first, in the paper's order, then the pairs with the user's planner
    order = list(dict.fromkeys(claims.lines(table[table["figure"] == "Fig.4"])))
    claimed = [" ".join(x.split()[2:5]) for x in order]
    assert list(dict.fromkeys(claimed)) == ["ipp < coverage", "ipp < random", f"ipp < {MINE}", "coverage < random",
                                            f"coverage < {MINE}", f"random < {MINE}"]


def test_a_fourth_planner_gets_summary_rows_figure_colour_and_report_section(four, tmp_path):
    records = load.load_results(four)
    summary = stats.summary_table(records, [30.0])
    pairs = summary[summary["baseline"] != ""]
    assert set(zip(pairs["planner"], pairs["baseline"], strict=True)) == {
        ("ipp", "coverage"), ("ipp", "random"), ("coverage", "random"), ("ipp", MINE), ("coverage", MINE),
        ("random", MINE)}
    row = pairs[(pairs["planner"] == "random") & (pairs["baseline"] == MINE) & (pairs["metric"] == "trace")
                & (pairs["stat"] == "value")].iloc[0]
    at = list(TIMES).index(30.0)
    d = np.array([curves("random", "mgp", k)[0][at] - curves(MINE, "mgp", k)[0][at] for k in range(TRIALS)])
    assert row["mean"] == pytest.approx(d.mean(), abs=1e-12) and row["n"] == TRIALS
    assert f"| mgp | random | {MINE} |" in stats.summary_markdown(summary).replace("| mgp | random |  |", "")
    # only --reference restricts the pairs (the old command line keeps its old table)
    old = stats.summary_table(records, [30.0], reference="ipp", baselines=["coverage", "random"])
    assert set(old.loc[old["baseline"] != "", "baseline"]) == {"coverage", "random"}
    bands = stats.band(stats.resample(records))
    ((_, fig, _),) = figures.curve_figures(bands, records, "planner")
    colours = {line.get_label().split(" (")[0]: line.get_color() for line in fig.axes[0].get_lines()}
    assert colours == {"IPP": "C0", "coverage": "C1", "random": "C2", MINE: "C4"}  # built-ins keep theirs
    out = tmp_path / "report"
    index = report.build(four, out, times=[30.0])
    page = index.read_text()
    assert f"ipp &lt; {MINE}" in page and f"random &lt; {MINE}" in page  # the claims section
    assert f"ipp − {MINE} (n=5)" in page and f"coverage − {MINE} (n=5)" in page  # the paired-difference curves


# ---------------------------------------------------------------------------------------------------------
# the ablation
# ---------------------------------------------------------------------------------------------------------

SWITCHES = [("sensor.noise_sim", "paper", "authors"), ("trajectory.derivative", 4, 2),
            ("planner.greedy_time", "nfabian", "authors")]  # the last one only ipp records


def driver():
    spec = importlib.util.spec_from_file_location("ablation_driver", REPO / "experiments" / "ablation.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_driver_dry_run_commands(capsys):
    switches = [*SWITCHES, ("metrics.trace", "mapped", "mapped")]  # equal in both: not switched
    assert driver().main(["res", "trials=10", "--dry-run"], switches=lambda: switches) == 0
    out = capsys.readouterr().out
    commands = [x for x in out.splitlines() if " -m ipp.sweep " in x]
    assert len(commands) == 2 + 2 * 3
    assert "metrics.trace: equal in both protocols, not switched" in out
    for cmd in commands:
        assert "planner=ipp,coverage,random" in cmd and "scene=cylinder" in cmd and "experiment_name=ablation" in cmd
        assert cmd.count("trials=") == 1 and "trials=10" in cmd and "results_dir=res" in cmd
    assert commands[0].endswith("protocol=authors trials=10")
    assert any("protocol=authors trajectory.derivative=4 " in c for c in commands)
    assert any("protocol=paper planner.greedy_time=authors " in c for c in commands)
    labels = [x[2:] for x in out.splitlines() if x.startswith("# ")]
    assert labels[:4] == ["authors", "paper", "authors + sensor.noise_sim=paper", "paper + sensor.noise_sim=authors"]


def test_driver_refuses_overrides_of_switches(capsys):
    assert driver().main(["res", "trajectory.derivative=3"], switches=lambda: SWITCHES) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("error:") and "trajectory.derivative" in line
    assert driver().main(["res", "protocol=paper"], switches=lambda: SWITCHES) == 2

    def unavailable():
        raise ImportError("No module named 'ipp.protocol'")

    capsys.readouterr()
    assert driver().main(["res", "--dry-run"], switches=unavailable) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("error: the protocol switches") and "ipp.protocol" in line


def test_default_trials_are_30():
    runs = ablation.plan(SWITCHES)
    args = ablation.sweep_overrides(runs[0], "R", [], SWITCHES)
    assert "trials=30" in args and "protocol=authors" in args
    assert ablation.override_value(True) == "true" and ablation.override_value("a,b") == "'a,b'"


# Configurations written below, as (noise_sim, derivative, greedy_time) and the ipp − coverage Tr(P) offset:
# A = authors base, P = paper base, A1 = authors + sensor.noise_sim=paper (reverses ipp's advantage),
# P2 = paper + trajectory.derivative=2 (keeps it). Coverage and random record no greedy_time.
CONFIGS = {"A": (("authors", 2, "authors"), -10.0), "P": (("paper", 4, "nfabian"), -10.0),
           "A1": (("paper", 2, "authors"), 10.0), "P2": (("paper", 2, "nfabian"), -5.0)}


def ablation_results(root, planners=("ipp", "coverage", "random"), switches=SWITCHES):
    """The trials of CONFIGS; A1 and P2 differ only in ipp's greedy_time, so (as the sweep's resume would) their
    coverage and random (and MINE) trials are written once. MINE's Tr(P) is 90."""
    root.mkdir(parents=True)
    written = set()
    for name, ((noise, derivative, greedy), offset) in CONFIGS.items():
        for planner in planners:
            if planner != "ipp" and (planner, noise, derivative) in written:
                continue
            written.add((planner, noise, derivative))
            for k in range(TRIALS):
                extra = {"sensor": {"noise_sim": noise}, "trajectory": {"derivative": derivative}}
                m = meta(planner, "mgp", k, extra=extra)
                if planner == "ipp":
                    m["config"]["planner"]["greedy_time"] = greedy
                df = records(planner, "mgp", k)
                if planner == "ipp":  # ipp − coverage = offset + NOISE, ipp − random = offset + 20 + NOISE
                    df["trace"] = 100.0 + offset + NOISE[k]
                elif planner == "coverage":
                    df["trace"] = 100.0
                elif planner == "random":
                    df["trace"] = 80.0
                else:
                    df["trace"] = 90.0
                write_parquet(root / f"{name}-{planner}-t{k}.parquet", df, m)
    ablation.write_manifest(root, switches, [], [])
    return root


def test_ablation_table(tmp_path):
    root = ablation_results(tmp_path / "r")
    recs = load.load_results(root)
    rows, notes = ablation.table(recs, load.load_metadata(root), ablation.read_manifest(root))
    labels = set(rows["label"])
    assert labels == {"authors", "paper", "authors + sensor.noise_sim=paper", "paper + trajectory.derivative=2"}
    # paper + noise_sim=authors etc. were not run: said so, not silently dropped.
    assert any(n.startswith("paper + sensor.noise_sim=authors: no paired trials") for n in notes)
    assert any(n.startswith("authors + planner.greedy_time=nfabian") for n in notes)

    def cell(label, baseline, metric="trace", t=30.0, planner="ipp"):
        r = rows[(rows["label"] == label) & (rows["planner"] == planner) & (rows["baseline"] == baseline)
                 & (rows["metric"] == metric) & (rows["t"] == t)]
        assert len(r) == 1
        return r.iloc[0]

    for label, offset in [("authors", -10.0), ("paper", -10.0), ("authors + sensor.noise_sim=paper", 10.0),
                          ("paper + trajectory.derivative=2", -5.0)]:
        c = cell(label, "coverage")
        assert c["n"] == TRIALS and c["mean"] == pytest.approx(offset + NOISE.mean())
        assert c["half"] == pytest.approx(t_half(NOISE), rel=1e-9)
        assert cell(label, "random")["mean"] == pytest.approx(offset + 20 + NOISE.mean())
    flipped = cell("authors + sensor.noise_sim=paper", "coverage")
    assert (flipped["direction"], flipped["base_direction"], flipped["changed"]) == (1, -1, True)
    kept = cell("paper + trajectory.derivative=2", "coverage")
    assert (kept["direction"], kept["base_direction"], kept["changed"]) == (-1, -1, False)
    assert not rows.loc[rows["key"] == "", "changed"].any()
    text = ablation.markdown(rows, 0.95, notes)
    line = next(x for x in text.splitlines() if x.startswith("| authors + sensor.noise_sim=paper | ipp − coverage |"))
    assert "Tr(P) @30 s: < → >" in line and "| 5 |" in line
    assert next(x for x in text.splitlines() if x.startswith("| authors | ipp − coverage |")).endswith("(base) |")
    # every pair of planners: coverage − random = 100 − 80 in every configuration, in the built-ins' order
    pairs = rows[(rows["planner"] == "coverage") & (rows["baseline"] == "random") & (rows["metric"] == "trace")]
    assert set(pairs["label"]) == labels and np.allclose(pairs["mean"], 20.0) and (pairs["direction"] == 1).all()
    authors = [x.split(" | ")[1] for x in text.splitlines() if x.startswith("| authors | ")]
    assert authors == ["ipp − coverage", "ipp − random", "coverage − random"]


def test_ablation_effects_pair_each_planner_with_its_own_base(tmp_path):
    """A switch's effect on a planner: its value under the configuration minus under the base, trial k with trial
    k, against a naive loop over the trial files; a planner whose trials are the base's has no row."""
    root = ablation_results(tmp_path / "r")
    recs = load.load_results(root)
    rows = ablation.effects(recs, load.load_metadata(root), ablation.read_manifest(root))
    assert not rows["label"].str.contains("greedy_time").any()  # no configuration of that switch was run

    def at(name, t=30.0):  # the naive reference: the trial file's Tr(P) at t by zero-order hold
        df = pd.read_parquet(root / f"{name}.parquet")
        return float(df.loc[df["t"] <= t, "trace"].iloc[-1])

    for label, config, base, planner in [("authors + sensor.noise_sim=paper", "A1", "A", "ipp"),
                                         ("paper + trajectory.derivative=2", "P2", "P", "ipp"),
                                         ("authors + sensor.noise_sim=paper", "A1", "A", "coverage"),
                                         ("paper + trajectory.derivative=2", "A1", "P", "random")]:
        diffs = [at(f"{config}-{planner}-t{k}") - at(f"{base}-{planner}-t{k}") for k in range(TRIALS)]
        r = rows[(rows["label"] == label) & (rows["planner"] == planner) & (rows["metric"] == "trace")
                 & (rows["t"] == 30.0)]
        assert len(r) == 1 and r["n"].iloc[0] == TRIALS
        assert r["mean"].iloc[0] == pytest.approx(np.mean(diffs), abs=1e-12)
        assert r["half"].iloc[0] == pytest.approx(t_half(diffs), abs=1e-12)
    flipped = rows[(rows["label"] == "authors + sensor.noise_sim=paper") & (rows["planner"] == "ipp")
                   & (rows["metric"] == "trace")]
    assert np.allclose(flipped["mean"], 20.0) and (flipped["direction"] == 1).all()  # ipp's 90 + NOISE → 110 + NOISE
    text = ablation.effects_markdown(rows, 0.95)
    line = next(x for x in text.splitlines() if x.startswith("| authors + sensor.noise_sim=paper | ipp | 5 |"))
    assert "| 20.00 ± 0.00 > |" in line, line


def test_an_ablation_folder_makes_its_own_page(tmp_path):
    """``ipp docs-results`` on an ablation's folder: no summary.csv or claims.json needed; the page holds the table,
    the verdicts the switches change and each switch's effect, all computed from the trials."""
    ablation_results(tmp_path / "results" / "abl")
    files = docs_results.build([tmp_path / "results"], tmp_path / "out", None, None)
    text = files[tmp_path / "out" / "abl.md"].decode()
    assert text.startswith(docs_results.GENERATED)
    assert "- `authors + sensor.noise_sim=paper`, ipp − coverage: Tr(P) @30 s < → >" in text
    assert "| authors | ipp − coverage | 5 |" in text and "| paper + trajectory.derivative=2 | ipp | 5 |" in text
    assert "abl" in files[tmp_path / "out" / "index.md"].decode().split("```{toctree}")[1]


def test_ablation_compares_a_fourth_planner_with_every_other(tmp_path):
    """Every pair of planners in every configuration, the user's planner after the built-ins: ipp − nearest is
    offset + 10 + NOISE (authors: −10 + 10), coverage − nearest 10, random − nearest −10."""
    root = ablation_results(tmp_path / "r", planners=("ipp", "coverage", "random", MINE))
    rows, _ = ablation.table(load.load_results(root), load.load_metadata(root), ablation.read_manifest(root))
    authors = rows[(rows["label"] == "authors") & (rows["metric"] == "trace") & (rows["t"] == 30.0)]
    got = {(r.planner, r.baseline): r.mean for r in authors.itertuples()}
    assert got == pytest.approx({("ipp", "coverage"): -10 + NOISE.mean(), ("ipp", "random"): 10 + NOISE.mean(),
                                 ("coverage", "random"): 20.0, ("ipp", MINE): NOISE.mean(), ("coverage", MINE): 10.0,
                                 ("random", MINE): -10.0})
    flipped = rows[(rows["label"] == "authors + sensor.noise_sim=paper") & (rows["planner"] == "ipp")
                   & (rows["baseline"] == MINE) & (rows["metric"] == "trace") & (rows["t"] == 30.0)].iloc[0]
    assert flipped["mean"] == pytest.approx(20 + NOISE.mean()) and flipped["changed"]  # ≈ → >
    lines = ablation.markdown(rows, 0.95).splitlines()
    assert [x.split(" | ")[1] for x in lines if x.startswith("| authors | ")] == [
        "ipp − coverage", "ipp − random", f"ipp − {MINE}", "coverage − random", f"coverage − {MINE}",
        f"random − {MINE}"]
    # an ipp-only switch changes no pair without ipp: those rows are not repeated under it
    greedy = rows[rows["label"] == "paper + trajectory.derivative=2"]
    assert {p for p in zip(greedy["planner"], greedy["baseline"], strict=True)} >= {("coverage", MINE)}
    only_ipp = rows[rows["label"].str.contains("greedy_time")]
    assert only_ipp.empty or (only_ipp["planner"] == "ipp").all()


def test_ablation_reads_the_registry_names_of_planner_settings(tmp_path):
    """The sweep's one name per planner setting (planners.NAME.KEY; planners.all.KEY for every planner that has it)
    is recorded as planner.KEY by a trial of that planner: the table is the same as with the recorded key."""
    by_key = ablation_results(tmp_path / "a")
    registry = [(k.replace("planner.", "planners.ipp."), p, a) for k, p, a in SWITCHES]
    by_name = ablation_results(tmp_path / "b", switches=registry)
    everyone = ablation_results(tmp_path / "c", switches=[(k.replace("planner.", "planners.all."), p, a)
                                                          for k, p, a in SWITCHES])
    tables = [ablation.table(load.load_results(r), load.load_metadata(r), ablation.read_manifest(r))[0]
              for r in (by_key, by_name, everyone)]
    for other in tables[1:]:
        pd.testing.assert_frame_equal(tables[0].drop(columns=["label", "key"]), other.drop(columns=["label", "key"]))
    assert ablation.recorded_key({"planner": "coverage"}, "planners.ipp.greedy_time") is None
    assert ablation.recorded_key({"planner": "ipp"}, "planners.ipp.greedy_time") == "planner.greedy_time"
    assert ablation.recorded_key({"prior": "spd"}, "priors.spd.method") == "prior.method"
    assert ablation.recorded_key({"planner": "random"}, "planners.all.max_range") == "planner.max_range"
    assert ablation.recorded_key({}, "sensor.noise_sim") == "sensor.noise_sim"


def test_ablation_cli(tmp_path):
    root = ablation_results(tmp_path / "r")
    out = tmp_path / "ablation.md"
    proc = subprocess.run([sys.executable, "-m", "analysis.ablation", "table", str(root), "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert out.read_text() in proc.stdout and "| authors | ipp − coverage |" in out.read_text()
    (root / ablation.MANIFEST).unlink()
    proc = subprocess.run([sys.executable, "-m", "analysis.ablation", "table", str(root)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("error:") and ablation.MANIFEST in line


def test_ablation_refuses_two_configurations_of_one_arm(tmp_path):
    """Two configurations per arm in one folder (the authors' base again at budget=60): the ablation's rows never
    pool them; it stops with one line naming the two settings."""
    root = ablation_results(tmp_path / "r")
    for planner in ("ipp", "coverage"):
        for k in range(TRIALS):
            m = meta(planner, "mgp", k, budget=60.0, extra={"sensor": {"noise_sim": "authors"},
                                                            "trajectory": {"derivative": 2}})
            if planner == "ipp":
                m["config"]["planner"]["greedy_time"] = "authors"
            df = records(planner, "mgp", k)
            write_parquet(root / f"A60-{planner}-t{k}.parquet", df[df["t"] <= 60.0], m)
    recs = load.load_results(root)
    with pytest.raises(ablation.InputError, match="authors: its trials hold 4 settings beyond the switches") as err:
        ablation.table(recs, load.load_metadata(root), ablation.read_manifest(root))
    # ipp and coverage at 120 s and at 60 s, random (120 s only, so its label names no budget): the pairs of
    # settings it names (the first 3 of 4, sorted) never put 120 s with 60 s
    shown = str(err.value).split(" beyond the switches (")[1].split("); run each")[0].split("; ")
    assert len(shown) == 3
    for pair in shown:
        a, b = pair.split(" vs ")
        assert not ("budget=120" in a and "budget=60" in b) and not ("budget=60" in a and "budget=120" in b)
