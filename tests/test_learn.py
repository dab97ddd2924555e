"""In-flight hyperparameter learning (ipp.learn): the likelihood against a naive reference over the raw readings,
the recovery of a GP-drawn field's hyperparameters, and the re-fused map against batch GP regression."""

import math

import numpy as np
import pytest

from ipp.fields import gp
from ipp.learn import (
    GeodesicMatern,
    Learner,
    LearnError,
    fit,
    lengthscale_grid,
    log_marginal_likelihood,
    merge_readings,
    refit_map,
)
from ipp.priors import LENGTHSCALE, matern32, mgp

pytestmark = pytest.mark.usefixtures("one_blas_thread")


@pytest.fixture(scope="module")
def kernel(small_tank):
    return GeodesicMatern(small_tank, 0.5)


def _readings(scene, truth, rng, count, noise=(0.0165, 0.04)):
    """``count`` noisy readings of random facets (repeats included) of ``truth``."""
    facets = rng.integers(0, scene.n_facets, count)
    variances = rng.uniform(*noise, count)
    return facets, truth[facets] + rng.normal(0.0, np.sqrt(variances)), variances


def _naive_log_likelihood(cov, facets, values, noise_var, mean):
    """log N(y; μ0, H P Hᵀ + R) of the raw readings (H selects a facet per reading), by slogdet and solve."""
    s = cov[np.ix_(facets, facets)] + np.diag(noise_var)
    residual = values - mean
    sign, log_det = np.linalg.slogdet(s)
    assert sign > 0
    return -0.5 * residual @ np.linalg.solve(s, residual) - 0.5 * log_det - 0.5 * len(values) * math.log(2 * math.pi)


def test_the_grid_holds_the_prior_its_double_and_half():
    grid = lengthscale_grid((1.0, 15.0), 4)
    assert grid[0] >= 1.0 and grid[-1] <= 15.0 and len(grid) == 16
    for factor in (0.5, 1.0, 2.0):
        assert np.isclose(grid, factor * LENGTHSCALE, rtol=1e-12).sum() == 1
    np.testing.assert_allclose(grid[1:] / grid[:-1], 2 ** 0.25, rtol=1e-12)
    with pytest.raises(LearnError, match=r"prior.learn_lengthscale=\[5.0, 1.0\], expected \[low, high\]"):
        lengthscale_grid((5.0, 1.0))


def test_likelihood_is_the_raw_readings_likelihood_up_to_a_constant(small_tank, kernel):
    """Ours (merged repeats, eigen form, prior σ_f²·mgp(1, l)) against log N(y; μ0, H P Hᵀ + R) of the raw
    readings: differences between hyperparameters agree to 1e-7."""
    rng = np.random.default_rng(1)
    truth = 0.5 + rng.normal(0, 1, small_tank.n_facets)
    facets, values, noise = _readings(small_tank, truth, rng, 300)
    assert len(np.unique(facets)) < 300  # repeats present
    merged = merge_readings(facets, values, noise)
    thetas = [(1.8, LENGTHSCALE), (0.4, LENGTHSCALE / 2), (5.0, 2 * LENGTHSCALE)]
    ours = [log_marginal_likelihood(kernel, *merged, *theta) for theta in thetas]
    # σ_f² · mgp(1, l) is mgp(σ_f², l) (test_refit_map... checks the scaling against the distances)
    raw = [_naive_log_likelihood(theta[0] * mgp(small_tank, 1.0, theta[1]).cov, facets, values, noise, 0.5)
           for theta in thetas]
    np.testing.assert_allclose(np.diff(ours), np.diff(raw), rtol=0, atol=1e-7)


def test_learned_hyperparameters_recover_a_gp_drawn_field(small_tank, kernel):
    """Every facet of the 400-facet tank read 3 times (noise var 0.0165–0.04) of mGP draws with σ_f² = 1.82 and
    l = 0.5× and 2× the prior's, the fit started at the prior's l and σ_f² = 0.1: l within one grid step
    (±19 %) and σ_f² within ±50 % of the truth's (one draw of a 400-facet surface pins σ_f² less tightly)."""
    variance = 1.822118800390509
    for seed, factor in enumerate((0.5, 2.0)):
        truth = gp(small_tank, seed, lengthscale=factor * LENGTHSCALE)
        rng = np.random.default_rng(10 + seed)
        facets = np.repeat(np.arange(small_tank.n_facets), 3)
        noise = rng.uniform(0.0165, 0.04, len(facets))
        values = truth[facets] + rng.normal(0, np.sqrt(noise))
        result = fit(kernel, facets, values, noise, start=(0.1, LENGTHSCALE))
        print(f"l = {factor}×: σ² {result.variance:.3f}, l {result.lengthscale:.3f} m, "
              f"{result.visited} length scales visited")
        assert result.n_facets == small_tank.n_facets
        assert abs(math.log(result.lengthscale / (factor * LENGTHSCALE))) <= math.log(2) / 4 + 1e-9
        assert abs(math.log(result.variance / variance)) <= math.log(1.5)


def test_refit_map_is_batch_gp_regression_under_the_new_hyperparameters(small_tank, kernel):
    """The re-fused map (merged batch into the rebuilt prior) equals μ0 + P Hᵀ S⁻¹ (y − H μ0) and
    P − P Hᵀ S⁻¹ H P with S = H P Hᵀ + R over the raw readings (mean and variances to 1e-9), P the repaired
    geodesic Matérn 3/2 at the new values (built here from the distances, not from the cache)."""
    from ipp.geodesic import facet_distances
    from ipp.priors import nearest_psd

    rng = np.random.default_rng(4)
    truth = gp(small_tank, 5, lengthscale=2.0)
    facets, values, noise = _readings(small_tank, truth, rng, 220)
    lengthscale = 2 * LENGTHSCALE
    prior = kernel.prior(0.9, lengthscale)
    cov = nearest_psd(matern32(facet_distances(small_tank), 0.9, lengthscale))[0]
    np.testing.assert_allclose(prior.cov, cov, rtol=0, atol=1e-12)
    gmap = refit_map(prior, small_tank.mapped, facets, values, noise)
    cross = cov[:, facets]  # P Hᵀ (F, m)
    innovation = cov[np.ix_(facets, facets)] + np.diag(noise)
    mean = 0.5 + cross @ np.linalg.solve(innovation, values - 0.5)
    posterior = cov - cross @ np.linalg.solve(innovation, cross.T)
    np.testing.assert_allclose(gmap.mean, mean, rtol=0, atol=1e-9)
    np.testing.assert_allclose(gmap.variance, np.diagonal(posterior), rtol=0, atol=1e-9)


def test_learner_follows_its_schedule_and_rejects_bad_settings(small_tank, kernel):
    rng = np.random.default_rng(6)
    truth = gp(small_tank, 7)
    facets, values, noise = _readings(small_tank, truth, rng, 150)
    learner = Learner(kernel, 1.8, LENGTHSCALE, every=2)
    rebuilt = [learner.maybe_refit(facets, values, noise) is not None for _ in range(5)]
    assert rebuilt == [True, False, True, False, True] and len(learner.history) == 3
    assert learner.variance == learner.history[-1].variance
    with pytest.raises(LearnError, match="prior.learn_every=0, expected a positive integer"):
        Learner(kernel, 1.8, 3.7, every=0)
    with pytest.raises(LearnError, match=r"prior.learn_variance=\[1.0, 1.0\], expected \[low, high\]"):
        Learner(kernel, 1.8, 3.7, variance_bounds=(1.0, 1.0))


def test_learn_table_reads_the_last_estimate_and_each_replan_once():
    """analysis.beyond's learning table on hand-made records (fixed vs learned, 3 trials of 120 s): σ_f² and l at the
    end are the mean ± Student-t half-width of each trial's LAST estimate (the first ones, 9.0, would move it), the
    learning time counts each replan once (records repeat it on every image) and skips the unlearned start (NaN),
    RMSE at 30 s is the zero-order hold of the record before it, and a fixed prior has no learned columns."""
    import pandas as pd
    from scipy import stats as st

    from analysis import beyond

    rows = []
    for learned, i in ((False, 0), (False, 1), (False, 2), (True, 0), (True, 1), (True, 2)):
        config = f"field.lengthscale=1.8, prior.learn={str(learned).lower()}"
        for t, replan, rmse, l_hat, learn_s in ((0.0, 0, 0.5, 9.0, np.nan), (20.0, 1, 0.3, 9.0, 1.0),
                                                 (25.0, 1, 0.3, 9.0, 1.0), (40.0, 2, 0.2, 1.7 + 0.1 * i, 4.0),
                                                 (120.0, 3, 0.1, 1.7 + 0.1 * i, 5.0)):
            rows.append({"experiment": "e", "scene": "s", "field": "gp", "prior": "mgp", "planner": "ipp",
                         "pair_fleet": config, "pair_learn": "l=1.8",  # the loader's pair keys (analysis.load)
                         "config": config, "seed": 0, "trial": i, "stem": f"{learned}-{i}", "budget": 120.0,
                         "t": t, "trace": 1.0, "rmse": rmse + 0.01 * i, "nll": 1.0, "uav": 0, "replan": replan,
                         "plan_s": 2.0, "variance_hat": 2.0 if learned else np.nan,
                         "lengthscale_hat": l_hat if learned else np.nan, "learn_s": learn_s if learned else np.nan})
    table = beyond.learn_table(pd.DataFrame(rows)).set_index("learns")
    half = st.t.ppf(0.975, 2) * 0.1 / np.sqrt(3)
    assert table.loc["learned", "l at end (m)"] == f"1.80 ± {half:.2f}"
    assert table.loc["learned", "σ² at end"] == "2.00 ± 0.00"
    assert table.loc["learned", "learn s (median / max)"] == "4.00 / 5.00"  # per replan 1, 4, 5; per row 1, 1, 4, 5
    assert table.loc["fixed", "l at end (m)"] == "—" and table.loc["fixed", "learn s (median / max)"] == "—"
    assert table.loc["fixed", "RMSE @30"] == f"0.310 ± {st.t.ppf(0.975, 2) * 0.01 / np.sqrt(3):.3f}"
    assert (table["n"] == 3).all() and (table["plan s (median)"] == "2.00").all()


def _composed(*overrides: str):
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        return compose(config_name="config", overrides=["prior.learn=true", *overrides])


def test_the_grid_is_anchored_at_the_configured_lengthscale(small_tank):
    """Issue 24 item 5: ``prior.lengthscale=2.5`` puts 2.5·2^(k/4) on the learner's grid (k from
    ⌈4 log2(1/2.5)⌉ = −5 to ⌊4 log2(15/2.5)⌋ = 10, to 1e-12), not 3.669·2^(k/4) (the module default, which has no
    value within 1 % of 2.5); ``fit`` without a grid anchors at its start likewise."""
    from ipp.fleet import learner_for

    learner = learner_for(_composed("prior.lengthscale=2.5"))
    np.testing.assert_allclose(learner.grid, 2.5 * 2.0 ** (np.arange(-5, 11) / 4), rtol=1e-12)
    assert np.abs(np.log(lengthscale_grid() / 2.5)).min() > 0.01  # the old anchor's grid misses 2.5
    kernel = GeodesicMatern(small_tank, 0.5)
    rng = np.random.default_rng(8)
    facets, values, noise = _readings(small_tank, gp(small_tank, 9, lengthscale=2.5), rng, 200)
    result = fit(kernel, facets, values, noise, start=(1.0, 2.5))
    steps = 4 * math.log2(result.lengthscale / 2.5)
    assert abs(steps - round(steps)) < 1e-9
    with pytest.raises(LearnError, match=r"prior.lengthscale=-1.0, expected a positive number"):
        lengthscale_grid(anchor=-1.0)


def test_the_refit_uses_the_configured_geodesic_method(small_tank, tmp_path):
    """Issue 24 item 5: with ``geodesic.method=heat`` the learner's kernel is the repaired Matérn of the heat
    method's distances (built here from the distances, to 1e-12), as the map's own prior=mgp is; the exact one
    differs by more than 1e-3 on this 388-facet tank (where ``auto``, the old default, means exact)."""
    from ipp.fleet import learner_for
    from ipp.geodesic import facet_distances
    from ipp.priors import nearest_psd

    learner = learner_for(_composed("geodesic.method=heat", f"cache_dir={tmp_path}"), small_tank)
    unit = learner.kernel.unit(LENGTHSCALE).cov
    heat = nearest_psd(matern32(facet_distances(small_tank, cache=tmp_path, method="heat"), 1.0, LENGTHSCALE))[0]
    exact = nearest_psd(matern32(facet_distances(small_tank, cache=tmp_path, method="exact"), 1.0, LENGTHSCALE))[0]
    np.testing.assert_allclose(unit, heat, rtol=0, atol=1e-12)
    assert np.abs(unit - exact).max() > 1e-3
    np.testing.assert_allclose(learner.kernel.prior(0.7, LENGTHSCALE).cov, 0.7 * heat, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match=r"geodesic.method='fast', expected one of exact, heat, auto"):
        GeodesicMatern(small_tank, 0.5, tmp_path, "fast")


def test_the_learning_recipe_runs_truths_on_and_midway_between_grid_values(tmp_path):
    """Issue 24 item 5: experiments/learn.sh sweeps the truth's l at 0.5×, 1×, 2× the prior's (on the learner's
    grid) and at 2^(∓3/8)× (midway, in log, between two grid values: 3/8 of an octave is 1.5 grid steps), both
    fixed and learned; ``LEARN_TRUTHS`` runs a subset. Run on stand-ins for ``ipp`` and ``python`` that log their
    arguments."""
    import os
    import subprocess
    from pathlib import Path

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for command in ("ipp", "python"):  # the recipe calls `ipp sweep` / `ipp figures ...`
        fake = bin_dir / command
        fake.write_text('#!/usr/bin/env bash\nprintf "%s\\n" "$*" >> "$FAKE_LOG"\n')
        fake.chmod(0o755)
    recipe = Path(__file__).resolve().parents[1] / "experiments" / "learn.sh"

    def sweep_call(**env) -> list[str]:
        log = tmp_path / "calls.log"
        log.unlink(missing_ok=True)
        subprocess.run(["bash", str(recipe), str(tmp_path / "out"), "3"], check=True, timeout=60,
                       env=dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}", FAKE_LOG=str(log), **env))
        return log.read_text().splitlines()[0].split()

    call = sweep_call()
    assert call[0] == "sweep" and "prior.learn=false,true" in call and "trials=3" in call
    truths = [float(v) for v in next(a for a in call if a.startswith("field.lengthscale=")).split("=")[1].split(",")]
    np.testing.assert_allclose(truths, LENGTHSCALE * 2.0 ** np.array([-1, -3 / 8, 0, 3 / 8, 1]), rtol=1e-15)
    grid = lengthscale_grid()
    for truth in truths:
        steps = np.min(np.abs(np.log2(grid / truth))) * 4  # grid steps to the nearest grid value
        assert steps == pytest.approx(0.0, abs=1e-12) or steps == pytest.approx(0.5, abs=1e-12)
    subset = sweep_call(LEARN_TRUTHS="2.8294145212178408,4.758489056317774")
    assert "field.lengthscale=2.8294145212178408,4.758489056317774" in subset
