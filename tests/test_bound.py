"""ipp.bound: the certified lower bound on Tr(P) after n images (issue 28, item 3), against independent references:
brute force over every multiset of n images fused by a naive sequential Kalman update (kept here), scipy's SLSQP
on the information form, finite differences, and the information form on a well-conditioned case."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.optimize as so
import scipy.sparse as sp

from ipp import bound
from ipp.sensors import Camera


def matern(points: np.ndarray, length: float = 1.5, variance: float = 1.8) -> np.ndarray:
    """Matérn 3/2 covariance (F, F) of 1-D points (F,), the mGP prior's kernel on a line."""
    r = np.abs(points[:, None] - points[None, :]) * np.sqrt(3) / length
    return variance * (1 + r) * np.exp(-r)


def tiny(rng: np.random.Generator, facets: int = 6, poses: int = 4, per_pose: int = 3):
    """A tiny scene: a Matérn prior on ``facets`` points, ``poses`` candidates each reading ``per_pose`` facets
    at distances in the camera's [2, 8] m with its noise model."""
    cov = matern(np.sort(rng.uniform(0, 6, facets)))
    rows, cols, distances = [], [], []
    for i in range(poses):
        rows += [i] * per_pose
        cols += list(rng.choice(facets, per_pose, replace=False))
        distances += list(rng.uniform(2, 8, per_pose))
    precision = sp.csr_matrix((1 / Camera().noise_var(np.array(distances)), (rows, cols)), shape=(poses, facets))
    return cov, bound.Candidates(precision, np.zeros((poses, 4)), "tiny")


def sequential_trace(cov: np.ndarray, mask: np.ndarray, candidates: bound.Candidates, images) -> float:
    """Tr_M(P) after the images (pose indices), each reading fused facet by facet by the scalar Kalman update
    P ← P − P e eᵀ P / (P_ff + σ²): the naive reference, no K⁻¹."""
    P = cov.copy()
    for i in images:
        row = candidates.precision[i].tocoo()
        for f, precision in zip(row.col, row.data, strict=True):
            column = P[:, f].copy()
            P -= np.outer(column, column) / (P[f, f] + 1 / precision)
    return float(np.trace(P[np.ix_(mask, mask)]))


def information_value(cov, mask, candidates, w) -> float:
    """f(w) = tr(M (K⁻¹ + diag(Aᵀw))⁻¹) in the information form (well-conditioned K only)."""
    info = np.linalg.inv(cov) + np.diag(candidates.precision.T @ w)
    return float(np.trace(np.linalg.inv(info)[np.ix_(mask, mask)]))


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bound_is_below_every_multiset_of_n_images(n, seed):
    rng = np.random.default_rng(seed)
    cov, candidates = tiny(rng, poses=4 + seed % 2)
    mask = np.ones(len(cov), bool)
    mask[0] = False
    result = bound.solve(cov, mask, candidates, n, gap_rtol=1e-9)
    best = min(sequential_trace(cov, mask, candidates, images)
               for images in itertools.combinations_with_replacement(range(candidates.precision.shape[0]), n))
    assert result.converged and result.gap <= 1e-9 * result.primal
    assert result.bound <= best + 1e-12  # the relaxation's optimum: at most the best integer design
    assert result.bound == result.primal - result.gap - bound.ROUNDOFF_RTOL * result.primal
    assert abs(result.weights.sum() - n) <= 1e-12 * n and result.weights.min() >= 0


def test_greedy_design_is_achievable_and_above_the_bound():
    rng = np.random.default_rng(11)
    cov, candidates = tiny(rng, facets=8, poses=5, per_pose=3)
    mask = np.ones(8, bool)
    greedy = bound.greedy_traces(cov, mask, candidates, {1, 2, 3})
    singles = [sequential_trace(cov, mask, candidates, [i]) for i in range(5)]
    assert greedy[1] == pytest.approx(min(singles), rel=1e-12)  # one greedy step: the best single image
    for n in (2, 3):
        best = min(sequential_trace(cov, mask, candidates, images)
                   for images in itertools.combinations_with_replacement(range(5), n))
        assert bound.solve(cov, mask, candidates, n, gap_rtol=1e-9).bound <= best <= greedy[n] + 1e-12


def test_one_candidate_bound_equals_its_n_images():
    """With a single candidate the relaxation's only design on Σ w = n is n copies of it: bound = that Tr(P)
    within the gap (a check the bound cannot pass by being low)."""
    cov, candidates = tiny(np.random.default_rng(3), poses=1)
    mask = np.ones(len(cov), bool)
    result = bound.solve(cov, mask, candidates, 3, gap_rtol=1e-9)
    exact = sequential_trace(cov, mask, candidates, [0, 0, 0])
    assert result.primal == pytest.approx(exact, rel=1e-12)
    assert exact - result.gap - 2 * bound.ROUNDOFF_RTOL * exact <= result.bound < exact


def test_relaxed_optimum_within_the_gap_of_an_independent_solve():
    rng = np.random.default_rng(4)
    cov, candidates = tiny(rng, facets=10, poses=5, per_pose=4)
    mask = np.ones(10, bool)
    n = 3
    result = bound.solve(cov, mask, candidates, n, gap_rtol=1e-7)
    L = candidates.precision.shape[0]
    reference = so.minimize(lambda w: information_value(cov, mask, candidates, w), np.full(L, n / L), method="SLSQP",
                            bounds=[(0, None)] * L, constraints=[{"type": "ineq", "fun": lambda w: n - w.sum()}],
                            options={"ftol": 1e-15, "maxiter": 2000})
    assert reference.success
    assert result.bound <= reference.fun + 1e-10  # certified: below any feasible design's value
    assert abs(result.primal - reference.fun) <= result.gap + 1e-9


def test_gradient_against_finite_differences():
    rng = np.random.default_rng(5)
    cov, candidates = tiny(rng, facets=8, poses=5, per_pose=4)
    mask = rng.random(8) < 0.7
    w = rng.uniform(0.1, 1.5, 5)
    value, gradient = bound.value_and_gradient(cov, mask, candidates, w)
    step = 1e-5
    numeric = [(information_value(cov, mask, candidates, w + step * e) -
                information_value(cov, mask, candidates, w - step * e)) / (2 * step) for e in np.eye(5)]
    np.testing.assert_allclose(gradient, numeric, rtol=1e-6, atol=1e-9)
    assert np.all(gradient <= 0)


def test_covariance_form_equals_information_form():
    rng = np.random.default_rng(6)
    cov, candidates = tiny(rng, facets=12, poses=6, per_pose=5)
    mask = np.ones(12, bool)
    for w in (np.zeros(6), rng.uniform(0, 2, 6), np.eye(6)[2] * 4):
        value, _ = bound.value_and_gradient(cov, mask, candidates, w)
        assert value == pytest.approx(information_value(cov, mask, candidates, w), rel=1e-11)


def test_singular_prior_needs_no_inverse():
    """A rank-3 prior on 8 facets (K⁻¹ does not exist): the covariance form still bounds the brute force."""
    rng = np.random.default_rng(7)
    basis = rng.normal(size=(8, 3))
    cov = basis @ basis.T
    _, candidates = tiny(rng, facets=8, poses=4, per_pose=3)
    mask = np.ones(8, bool)
    result = bound.solve(cov, mask, candidates, 2, gap_rtol=1e-9)
    best = min(sequential_trace(cov, mask, candidates, images)
               for images in itertools.combinations_with_replacement(range(4), 2))
    assert result.bound <= best + 1e-12 and result.primal >= result.bound


def test_rank_updates_match_a_fresh_covariance_form():
    """The solver's rank-m updates between refreshes give the same design and value as refreshing every step."""
    rng = np.random.default_rng(8)
    cov, candidates = tiny(rng, facets=30, poses=12, per_pose=6)
    mask = np.ones(30, bool)
    lazy = bound.solve(cov, mask, candidates, 4, gap_rtol=1e-6, refresh=10_000)
    eager = bound.solve(cov, mask, candidates, 4, gap_rtol=1e-6, refresh=1)
    assert lazy.primal == pytest.approx(eager.primal, rel=1e-10)
    assert lazy.drift <= 1e-10 * lazy.primal


def test_line_search_is_the_exact_minimiser():
    rng = np.random.default_rng(9)
    cov, candidates = tiny(rng, facets=10, poses=3, per_pose=5)
    mask = np.ones(10, bool)
    w = np.array([1.5, 0.5, 1.0])
    direction = np.array([1.0, -1.0, 0.0])  # weight from pose 1 to pose 0, at most w[1]
    def phi(g):
        return information_value(cov, mask, candidates, w + g * direction)
    reference = so.minimize_scalar(phi, bounds=(0, w[1]), method="bounded", options={"xatol": 1e-12})
    P = np.linalg.inv(np.linalg.inv(cov) + np.diag(candidates.precision.T @ w))
    delta_row = (candidates.precision[0] - candidates.precision[1]).toarray().ravel()
    U = np.flatnonzero(delta_row)
    Q = (P @ P)[np.ix_(U, U)]
    gamma, T = bound._line_search(P[np.ix_(U, U)], Q, delta_row[U], w[1])
    assert gamma == pytest.approx(reference.x, abs=1e-6)
    after = P - gamma * P[:, U] @ T @ P[U, :]
    assert np.trace(after) == pytest.approx(phi(gamma), rel=1e-11)


def test_images_by_the_continuous_clock():
    assert [bound.images_by(t, 0.2) for t in (0, 4.9, 5, 30, 60, 120)] == [1, 1, 2, 7, 13, 25]


@pytest.mark.parametrize("call, match", [
    (lambda c, k: bound.solve(k, np.ones(6, bool), c, 0), "n=0"),
    (lambda c, k: bound.solve(k, np.ones(5, bool), c, 2), "mask of shape"),
    (lambda c, k: bound.solve(k[:5], np.ones(6, bool), c, 2), "prior covariance of shape"),
    (lambda c, k: bound.solve(k, np.zeros(6, bool), c, 2), "selects no facet"),
    (lambda c, k: bound.solve(k, np.ones(6, bool), c, 2, gap_rtol=0), "gap_rtol=0"),
    (lambda c, k: bound.value_and_gradient(k, np.ones(6, bool), c, -np.ones(4)), "weights"),
    (lambda c, k: bound.images_by(-1, 0.2), "t=-1"),
    (lambda c, k: bound.images_by(30, 0), "frequency=0"),
])
def test_bad_input_is_one_line(call, match):
    cov, candidates = tiny(np.random.default_rng(10))
    with pytest.raises(ValueError, match=match) as error:
        call(candidates, cov)
    assert "\n" not in str(error.value)


def test_command_on_a_missing_folder(tmp_path, capsys):
    assert bound.main([str(tmp_path / "nothing")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


@pytest.fixture(scope="module")
def bounded(tmp_path_factory):
    """A copy of the tiny real sweep (tests/_tiny_sweep.py: smoke tank, ipp and random, 10 s) with its bound.json
    (library and a coarse denser set, t = 5 and 10 s) and its figures folder."""
    import shutil

    from _tiny_sweep import tiny_sweep

    folder = tmp_path_factory.mktemp("bound") / "results"
    shutil.copytree(tiny_sweep(tmp_path_factory) / "results", folder, ignore=shutil.ignore_patterns("_figures"))
    assert bound.main([str(folder), "--times", "5", "10", "--spacing", "4", "--yaws", "4", "--gap-rtol", "1e-3"]) == 0
    return folder


@pytest.mark.slow  # the tiny sweep (cold, shared) and two figure runs: ~1-2 min on a loaded machine
def test_command_writes_certified_bounds(bounded):
    import json

    data = json.loads((bounded / "_figures" / "bound.json").read_text())
    (group,) = data["groups"]
    assert len(group["stems"]) == 2 and [len(s["times"]) for s in group["sets"]] == [2, 2]
    for candidate_set in group["sets"]:
        for row in candidate_set["times"]:
            assert row["n"] == bound.images_by(row["t"], 0.2) and row["converged"]
            assert row["bound"] < row["primal"] and row["gap"] <= 1e-3 * row["primal"]
        assert candidate_set["times"][1]["bound"] < candidate_set["times"][0]["bound"]  # more images, lower
    assert data["code_version"] and data["gap_rtol"] == 1e-3


@pytest.mark.slow  # the tiny sweep (cold, shared) and two figure runs: ~1-2 min on a loaded machine
def test_figures_show_the_bound_and_the_ratio(bounded):
    import pandas as pd

    from analysis import figures, load, stats

    assert figures.main([str(bounded), "--no-3d", "--times", "5", "10"]) == 0
    summary = pd.read_csv(bounded / "_figures" / "summary.csv", keep_default_na=False)
    rows = summary[summary["planner"] == "bound"]
    data = __import__("json").loads((bounded / "_figures" / "bound.json").read_text())
    library = data["groups"][0]["sets"][0]
    assert sorted(rows.loc[rows["config"] == library["candidates"], "mean"].astype(float)) == sorted(
        r["bound"] for r in library["times"])
    claims_md = (bounded / "_figures" / "claims.md").read_text()
    assert "Tr(P) / bound" in claims_md and "can fall below 1" in claims_md
    records = load.load_results(bounded)
    values = stats.trial_values(records, [10.0], ["trace"])
    ipp_trace = values[(values["planner"] == "ipp") & (values["stat"] == "value")]["value"].mean()
    ratio = ipp_trace / library["times"][1]["bound"]
    assert f"| {ratio:.3f} | {library['times'][1]['greedy']:.4g} |" in claims_md
    ratios = pd.read_csv(bounded / "_figures" / "bound_ratios.csv", keep_default_na=False)
    row = ratios[(ratios["planner"] == "ipp") & (ratios["t"] == 10.0) & (ratios["candidates"] == library["candidates"])]
    assert float(row["ratio"].iloc[0]) == pytest.approx(ratio, rel=1e-12)
    from analysis import docs_results

    text, _ = docs_results.page(docs_results.read_folder(bounded, "bounded"))
    assert "## Tr(P) / bound" in text and "can fall below 1" in text and f"| {ratio:.3g} |" in text


@pytest.mark.slow  # the tiny sweep (cold, shared) and two figure runs: ~1-2 min on a loaded machine
def test_figures_without_bound_json_are_unchanged(bounded, tmp_path):
    import shutil

    import pandas as pd

    from analysis import figures

    plain = tmp_path / "results"
    shutil.copytree(bounded, plain, ignore=shutil.ignore_patterns("_figures"))
    assert figures.main([str(plain), "--no-3d", "--times", "5", "10"]) == 0
    summary = pd.read_csv(plain / "_figures" / "summary.csv")
    assert "bound" not in set(summary["planner"])
    assert "Tr(P) / bound" not in (plain / "_figures" / "claims.md").read_text()
    assert not (plain / "_figures" / "bound_ratios.csv").exists()


def test_trials_grouped_by_the_bound_settings_and_a_random_prior_per_trial(tmp_path):
    import pandas as pd

    from ipp import records

    def trial(name, prior, trial, planner):
        config = {"prior": {"_target_": f"ipp.priors.{prior}"}, "scene": {"name": "tank"}, "seed": 0,
                  "trial": trial, "planner": {"name": planner}}
        records.write_table(tmp_path / f"{name}.parquet", pd.DataFrame({"t": [0.0]}), {"config": config})

    for k, (prior, index, planner) in enumerate([("mgp", 0, "ipp"), ("mgp", 1, "random"), ("spd", 0, "ipp"),
                                                 ("spd", 1, "ipp"), ("spd", 1, "random")]):
        trial(f"t{k}", prior, index, planner)
    groups = sorted(stems for _, stems in bound.trial_configs(tmp_path).values())
    assert groups == [["t0", "t1"], ["t2"], ["t3", "t4"]]  # mGP: one prior for every trial; SPD: one per trial
    with pytest.raises(ValueError, match="no trial Parquet files"):
        bound.trial_configs(tmp_path / "empty")


def _records_and_bounds():
    """Hand-made records of one folder: ipp and random under prior=mgp with sensor.max_range 12 and 16 (two
    bound-relevant configurations under one prior), and under prior=spd (one bound per trial); and its
    bound.json with one entry per configuration (mgp) and per trial (spd), each listing its stems."""
    import pandas as pd

    rows, entries = [], []
    for prior, ranges, trials in (("mgp", (12, 16), (0, 1)), ("spd", (12,), (0, 1, 2))):
        for max_range in ranges:
            per_trial = prior == "spd"
            for trial in trials:
                for planner in ("ipp", "random"):
                    stem = f"{prior}_{planner}_r{max_range}_t{trial}"
                    trace = 100.0 + 10 * trial + (5 if planner == "random" else 0) + max_range
                    rows += [{"experiment": "e", "scene": "tank", "field": "sin", "prior": prior, "planner": planner,
                              "config": f"sensor.max_range={max_range}" if prior == "mgp" else "", "seed": 0,
                              "trial": trial, "stem": stem, "t": t, "trace": trace - t / 10, "budget": 10.0}
                             for t in (0.0, 5.0, 10.0)]
                    settings = {"prior": prior, "sensor": {"max_range": max_range},
                                **({"trial": trial} if per_trial else {})}
                    match = [e for e in entries if e["settings"] == settings]
                    entry = match[0] if match else None
                    if entry is None:
                        value = 50.0 + max_range + (7 * trial if per_trial else 0)
                        entry = {"settings": settings, "stems": [], "sets": [{"candidates": "library (9 poses)",
                                 "times": [{"t": 10.0, "n": 3, "bound": value, "gap": 0.1, "converged": True,
                                            "greedy": value + 20}]}]}
                        entries.append(entry)
                    entry["stems"].append(stem)
    return pd.DataFrame(rows), {"groups": entries}


def test_bound_joined_per_trial_never_pooled_across_configurations():
    """Each trial is divided by the bound of the bound.json entry that lists its stem (issue 28's join): two
    max_range configurations under one prior keep their own bounds, and prior=spd's per-trial bounds give the
    mean of per-trial ratios; checked against a naive loop over the trials."""
    from analysis import bound as analysis_bound

    records, data = _records_and_bounds()
    trials = analysis_bound.per_trial(data, records)
    assert len(trials) == records["stem"].nunique()
    lookup = {s: e["sets"][0]["times"][0]["bound"] for e in data["groups"] for s in e["stems"]}
    at_10 = records[records["t"] == 10.0].set_index("stem")
    ratios = analysis_bound.ratios(trials, records, [10.0])
    assert len(ratios) == 6  # (mgp r12, mgp r16, spd) × (ipp, random)
    for _, row in ratios.iterrows():
        stems = at_10[(at_10["prior"] == row["prior"]) & (at_10["planner"] == row["planner"])
                      & (at_10["config"] == row["config"])].index
        naive = sum(at_10.loc[s, "trace"] / lookup[s] for s in stems) / len(stems)
        assert row["ratio"] == pytest.approx(naive, rel=1e-12)
        assert row["bound"] == pytest.approx(sum(lookup[s] for s in stems) / len(stems), rel=1e-12)
    table = analysis_bound.table(trials)
    mgp = table[table["prior"] == "mgp"].set_index("setting")["bound"].to_dict()
    assert mgp == {"sensor.max_range=12": 62.0, "sensor.max_range=16": 66.0}  # one line each, not pooled
    (spd,) = table[table["prior"] == "spd"].itertuples()
    assert spd.entries == 3 and spd.bound == pytest.approx((62.0 + 69.0 + 76.0) / 3, rel=1e-12)
    names = set(analysis_bound.summary_rows(table, ["planner", "config", "mean"])["config"])
    assert names == {"library (9 poses) [sensor.max_range=12]", "library (9 poses) [sensor.max_range=16]",
                     "library (9 poses) [mean of 3 trials' bounds]"}


def test_a_group_spanning_two_bound_settings_is_refused():
    from analysis import bound as analysis_bound

    records, data = _records_and_bounds()
    records.loc[records["prior"] == "mgp", "config"] = ""  # as if the two configurations were one group
    with pytest.raises(ValueError, match="hold bounds of 2 settings, expected one"):
        analysis_bound.ratios(analysis_bound.per_trial(data, records), records, [10.0])


def test_a_group_only_partly_bounded_is_refused_and_an_unbounded_one_left_out():
    """bound.json made before trials were added must not give a ratio over the old trials only."""
    from analysis import bound as analysis_bound

    records, data = _records_and_bounds()
    entry = next(e for e in data["groups"] if e["settings"].get("sensor", {}).get("max_range") == 16
                 and e["settings"]["prior"] == "mgp")
    stale = {"groups": [e if e is not entry else {**e, "stems": e["stems"][:1]} for e in data["groups"]]}
    with pytest.raises(ValueError, match=r"covers 1 of the 2 trials of group"):
        analysis_bound.ratios(analysis_bound.per_trial(stale, records), records, [10.0])
    without = {"groups": [e for e in data["groups"] if e is not entry]}  # that configuration: no bound at all
    ratios = analysis_bound.ratios(analysis_bound.per_trial(without, records), records, [10.0])
    assert len(ratios) == 4 and not ratios["config"].str.contains("max_range=16").any()
