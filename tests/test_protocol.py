"""protocol=paper|authors and its switches (issue 13, items 1, 2 and 5): every switch composes with every planner
and prior, runs a trial and changes the config hash where it changes what runs; the authors' protocol is every
switch applied by hand; the mission switches do what the authors' code did, checked against independent
recounts (clock: image times from the flown trajectories; yaw: the best-yaw table; trace: the covariance's
trace; observed_fraction: Camera.visible at the recorded poses)."""

from __future__ import annotations

import functools
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from analysis.ablation import override_value
from ipp import sweep
from ipp.config import build_scene
from ipp.imaging import Imaging
from ipp.mission import run_mission
from ipp.planners import RandomPlanner
from ipp.planners.base import Objective
from ipp.priors import mgp
from ipp.protocol import leaves, switches
from ipp.records import read_metadata

PLANNERS = ("ipp", "coverage", "random")
TINY = ("scene.facets=400", "budget=10", "planner.iterations=2")  # iterations: ipp only (others get it removed)
USERS = {"planners.all.max_range": {"ipp", "random"}, "planners.all.revisit_current": {"ipp", "random"}}
"""Which planners use each ``planners.all.*`` switch (the others leave the configuration equal)."""


def users(key: str) -> set[str]:
    """The planners or priors whose configuration a switch changes: :data:`USERS` for ``planners.all.*``, NAME
    for ``planners.NAME.*`` / ``priors.NAME.*`` (a registry switch), every one for any other leaf."""
    node, name = key.split(".")[:2]
    if key in USERS:
        return USERS[key]
    return {name} if node in ("planners", "priors") else {*PLANNERS, "mgp", "spd"}


def recorded_key(key: str) -> str:
    """Where a trial records a switch: a registry key ``planners.NAME.KEY`` as its planner's ``planner.KEY``
    (``priors.NAME.KEY``: ``prior.KEY``), every other key under its own name."""
    node, _, rest = key.partition(".")
    group = {"planners": "planner", "priors": "prior"}.get(node)
    return f"{group}.{rest.partition('.')[2]}" if group else key


@functools.cache
def _composed(overrides: tuple[str, ...]):
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def composed(*overrides: str):
    """The composed configuration (a copy: cached, composing is most of this file's time)."""
    return _composed(overrides).copy()


def tiny(planner: str, *overrides: str) -> list[str]:
    return [f"planner={planner}", *(o for o in TINY if planner == "ipp" or not o.startswith("planner.")), *overrides]


def flat(node, prefix: str = "") -> dict:
    out = {}
    for key, value in node.items():
        if isinstance(value, dict) and value:
            out.update(flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def test_switches_are_exactly_the_leaves_where_the_composed_protocols_differ():
    keys = [key for key, _, _ in switches()]
    assert len(keys) == len(set(keys)) and set(leaves("paper")) == set(leaves("authors"))
    for planner in PLANNERS:
        for prior in ("mgp", "spd"):
            raw = [flat(OmegaConf.to_container(composed(f"protocol={p}", f"planner={planner}", f"prior={prior}")))
                   for p in ("paper", "authors")]
            assert {k for k in raw[0] if raw[0][k] != raw[1].get(k)} == set(keys), (planner, prior)
            # recorded, the registries are applied: a registry switch differs as its planner's or prior's leaf
            paper, authors = (flat(sweep.recorded_config(composed(f"protocol={p}", f"planner={planner}",
                                                                   f"prior={prior}"))) for p in ("paper", "authors"))
            assert not any(k.startswith(("planners.", "priors.", "options.")) for k in paper)
            assert {k for k in paper if paper[k] != authors[k]} <= {recorded_key(k) for k in keys}


def test_paper_protocol_is_the_default_configuration():
    """paper.yaml only restates the groups' and config.yaml's defaults: removing the group changes nothing."""
    for planner in PLANNERS:
        assert sweep.config_hash(composed("~protocol", f"planner={planner}")) == sweep.config_hash(
            composed(f"planner={planner}"))
    assert sweep.config_hash(composed("prior=spd", "~protocol")) == sweep.config_hash(composed("prior=spd"))


@pytest.mark.parametrize("planner", PLANNERS)
def test_authors_protocol_is_every_switch_by_hand(planner):
    by_hand = [f"{key}={override_value(authors)}" for key, _, authors in switches()]
    back = [f"{key}={override_value(paper)}" for key, paper, _ in switches()]
    for prior in ("mgp", "spd"):
        base = [f"planner={planner}", f"prior={prior}"]
        assert sweep.config_hash(composed("protocol=authors", *base)) == sweep.config_hash(composed(*base, *by_hand))
        assert sweep.config_hash(composed("protocol=authors", *base, *back)) == sweep.config_hash(composed(*base))
    assert sweep.config_hash(composed("protocol=authors", f"planner={planner}")) != sweep.config_hash(
        composed(f"planner={planner}"))


@pytest.mark.parametrize(("key", "paper", "authors"), switches())
def test_every_switch_composes_with_every_planner_and_prior_and_changes_the_hash_where_used(key, paper, authors):
    changed, pairs = set(), {(planner, prior) for planner in PLANNERS for prior in ("mgp", "spd")}
    for planner, prior in pairs:
        base = (f"planner={planner}", f"prior={prior}")
        cfg = composed(*base, f"{key}={override_value(authors)}")
        if sweep.config_hash(cfg) != sweep.config_hash(composed(*base)):
            changed.add((planner, prior))
            assert OmegaConf.select(OmegaConf.create(sweep.recorded_config(cfg)), recorded_key(key)) == authors
        else:  # a setting of another planner or prior: not recorded, the trial is reused
            assert OmegaConf.select(OmegaConf.create(sweep.recorded_config(cfg)), recorded_key(key)) != authors
    assert changed == {pair for pair in pairs if users(key) & set(pair)}


def _trial(tmp_path, *overrides):
    cfg = composed(*overrides, f"results_dir={tmp_path}", "trials=1")
    assert sweep.run_trial(cfg).status == "ok"
    (path,) = [p for p in tmp_path.glob("*.parquet") if sweep.config_hash(cfg)[:10] in p.name]
    return cfg, path


@pytest.mark.parametrize(("key", "paper", "authors"), switches())
def test_every_switch_runs_a_smoke_trial(key, paper, authors, tmp_path):
    user = sorted(users(key))[0] if key.startswith(("planners.", "priors.")) else "random"
    planner, prior = (user, "mgp") if user in PLANNERS else ("random", user)
    value = override_value(authors)
    cfg, path = _trial(tmp_path, *tiny(planner, f"prior={prior}", f"{key}={value}"))
    recorded = OmegaConf.create(read_metadata(path)["config"])
    assert OmegaConf.select(recorded, recorded_key(key)) == authors
    assert len(pd.read_parquet(path)) >= 2


@pytest.mark.parametrize("planner", PLANNERS)
def test_authors_protocol_runs_with_every_planner(planner, tmp_path):
    _, path = _trial(tmp_path, *tiny(planner, "protocol=authors"))
    table = pd.read_parquet(path)
    assert (table.t == 0).sum() == 2  # per_trajectory: the start pose imaged twice at t = 0


# -- the mission switches on a small tank ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def tank():
    cfg = composed("scene.facets=400")
    scene = build_scene(cfg)
    return cfg, scene, sweep.build_world(cfg, scene)


def _world(tank, **imaging):
    import dataclasses

    return dataclasses.replace(tank[2], imaging=Imaging(**imaging))


class Recorded(RandomPlanner):
    """The random planner, remembering (elapsed, duration) of every trajectory it returns."""

    def plan(self, world, gmap, start, elapsed, remaining, rng):
        trajectory = super().plan(world, gmap, start, elapsed, remaining, rng)
        self.flown.append((elapsed, trajectory.duration, trajectory))
        return trajectory


def _mission(world, budget=30.0, **kwargs):
    planner = Recorded()
    planner.flown = []
    scene = world.scene
    truth = np.linspace(0.0, 1.0, scene.n_facets)
    result = run_mission(world, planner, mgp(scene), truth, budget, np.random.default_rng(1),
                         np.random.default_rng(2), **kwargs)
    assert result.fallbacks == 0  # flown as planned
    return pd.DataFrame(result.records), planner.flown, result


@pytest.mark.parametrize("clock", ["continuous", "per_trajectory"])
def test_clock_image_times_from_the_flown_trajectories(tank, clock):
    world = _world(tank, clock=clock)
    budget, period = 30.0, world.camera.period
    records, flown, _ = _mission(world, budget)
    assert len(flown) >= 2
    expected = [0.0]
    for elapsed, duration, _ in flown:
        until = min(duration, budget - elapsed)
        if clock == "per_trajectory":  # each trajectory from its own t = 0, its start included
            expected += [elapsed + k * period for k in range(int(math.floor(until / period + 1e-9)) + 1)]
        else:  # one clock: the ticks k·T in (elapsed, elapsed + until]
            ticks = np.arange(0.0, budget + period, period)
            expected += [t for t in ticks if elapsed + 1e-9 < t <= elapsed + until + 1e-9]
    np.testing.assert_allclose(records.t, expected, atol=1e-9)
    assert (records.t == 0).sum() == (2 if clock == "per_trajectory" else 1)
    if clock == "per_trajectory":  # one image per replan at the start of its trajectory
        firsts = records.groupby("replan").head(1).iloc[1:]
        assert len(firsts) == len(flown)
        starts = np.array([trajectory.sample(0.0).position for _, _, trajectory in flown])
        np.testing.assert_allclose(firsts[["x", "y", "z"]].to_numpy(), starts, atol=1e-9)
        np.testing.assert_allclose(firsts.t, [elapsed for elapsed, _, _ in flown], atol=1e-9)


def test_objective_uses_the_missions_clock_and_yaw(tank):
    cfg, scene, world = tank
    from ipp.map import GaussianMap

    gmap = GaussianMap.from_prior(mgp(scene), scene.mapped)
    continuous = Objective(world, gmap, 7.3, 60.0, 100.0)
    assert continuous.first_image == pytest.approx(10.0 - 7.3)
    authors = Objective(_world(tank, clock="per_trajectory", yaw="best_per_image"), gmap, 7.3, 60.0, 100.0)
    assert authors.first_image == 0.0
    trajectory = world.trajectory(world.library.poses[:3])
    poses = authors.images(trajectory)
    np.testing.assert_array_equal(poses[:, 3], world.yaws(poses[:, :3]))
    period, duration = world.camera.period, trajectory.duration
    assert len(poses) == math.floor(duration / period + 1e-9) + 1  # from the trajectory's own t = 0
    assert len(continuous.images(trajectory)) == max(0, math.floor((duration - 2.7) / period + 1e-9) + 1)


def test_best_per_image_yaw_is_the_best_yaw_table_at_every_image(tank):
    world = _world(tank, yaw="best_per_image")
    records, _, _ = _mission(world, 20.0)
    positions = records[["x", "y", "z"]].to_numpy()
    np.testing.assert_array_equal(records.yaw, world.yaws(positions))
    plain, flown, _ = _mission(_world(tank), 20.0)  # the trajectory's yaw: not the table's everywhere
    assert not np.allclose(plain.yaw, world.yaws(plain[["x", "y", "z"]].to_numpy()))


def test_trace_all_is_the_full_covariance_trace(tank):
    world = tank[2]
    mapped = world.scene.mapped
    assert not mapped.all()  # the tank's bottom is unmapped: the two traces differ
    every, _, result = _mission(world, 10.0, trace="all")
    cov = result.final_map.cov
    assert every.trace.iloc[-1] == pytest.approx(np.trace(cov), rel=1e-12)
    ours, _, result = _mission(world, 10.0)
    assert ours.trace.iloc[-1] == pytest.approx(np.diagonal(result.final_map.cov)[mapped].sum(), rel=1e-12)
    assert every.trace.iloc[-1] > ours.trace.iloc[-1] + 1.0
    with pytest.raises(ValueError, match="metrics.trace='some'"):
        run_mission(world, RandomPlanner(), mgp(world.scene), np.zeros(world.scene.n_facets), 5.0,
                    np.random.default_rng(0), np.random.default_rng(0), trace="some")


def test_observed_fraction_is_a_recount_of_the_imaged_facets(tank):
    world = _world(tank, yaw="best_per_image")  # the recorded yaw is the image's
    records, _, _ = _mission(world, 30.0)
    mapped = world.scene.mapped
    seen = np.zeros(world.scene.n_facets, dtype=bool)
    recount = []
    for pose in records[["x", "y", "z", "yaw"]].to_numpy():
        seen[world.camera.visible(world.scene, pose)] = True
        recount.append(np.count_nonzero(seen & mapped) / np.count_nonzero(mapped))
    np.testing.assert_allclose(records.observed_fraction, recount, rtol=0, atol=1e-15)
    assert (np.diff(records.observed_fraction) >= 0).all()
    assert 0 < records.observed_fraction.iloc[0] <= records.observed_fraction.iloc[-1] <= 1


def test_field_fixed_draws_one_field_for_every_trial(tmp_path):
    truths = {}
    for fixed in (True, False):
        for trial in (0, 1):
            cfg = composed(*tiny("random"), "budget=5", f"field.fixed={str(fixed).lower()}", f"trial={trial}",
                           f"results_dir={tmp_path}")
            assert sweep.run_trial(cfg).status == "ok"
            stem = sweep.trial_stem(cfg, sweep.config_hash(cfg))
            truths[fixed, trial] = pd.read_parquet(tmp_path / "_aux" / f"{stem}.maps.parquet").truth.to_numpy()
    np.testing.assert_array_equal(truths[True, 0], truths[True, 1])
    assert not np.array_equal(truths[False, 0], truths[False, 1])
    fixed, free = sweep.trial_streams(0, 1, fixed_field=True), sweep.trial_streams(0, 1)
    assert fixed["noise"].random() == free["noise"].random()  # only the field stream changes
    with pytest.raises(TypeError, match="field.fixed='yes'"):
        sweep.trial_streams(0, 1, fixed_field="yes")


# -- the differences table (docs/design/differences.md) ----------------------------------------------------------

DIFFERENCES = Path(__file__).resolve().parents[1] / "docs" / "design" / "differences.md"
NOT_SWITCHES = {"scene.start"}
"""Settings the table names that are a scene's own, not protocol switches (ipp.protocol's docstring: the airliner's
start); everything else the table names as ``key=...`` must be a switch."""


def table_keys(text: str) -> list[str]:
    """The config keys the table's last column names: every ``a.b...=`` (and ``library=``, the leaf
    ``library.kind``) in its code spans, one entry per mention."""
    keys = []
    for line in text.splitlines():
        if not line.startswith("|") or line.startswith("|---"):
            continue
        cell = line.replace("\\|", "\0").rstrip().rstrip("|").rsplit("|", 1)[-1]
        for span in re.findall(r"`([^`]*)`", cell):
            for token in span.split():
                key = token.partition("=")[0]
                if "=" in token and "." in key:
                    keys.append(key)
                elif "=" in token and f"{key}.kind" in {k for k, _, _ in switches()}:
                    keys.append(f"{key}.kind")  # a switched group: library=lattice is library.kind
    return keys


def test_the_differences_table_lists_exactly_the_switches():
    """Issue 27: docs/design/differences.md names every switch ipp.protocol.switches() reports, each in one row,
    and no other setting as if it were one (the scene's own settings aside, :data:`NOT_SWITCHES`)."""
    keys = table_keys(DIFFERENCES.read_text(encoding="utf-8"))
    assert len(keys) == len(set(keys)), sorted(k for k in keys if keys.count(k) > 1)
    assert set(keys) - NOT_SWITCHES == {key for key, _, _ in switches()}


def test_table_keys_reads_the_last_column():
    text = ("| a | b | switch |\n|---|---|---|\n| x | `not.this=1` | `mission.clock=continuous\\|per_trajectory` |\n"
            "| y | z | `trajectory.derivative=2 trajectory.enforce_limits=false`; `library=shell\\|lattice` |\n"
            "| w | v | `ipp figures --level 0.9`; `prior=matern_euclidean` |\n")
    assert table_keys(text) == ["mission.clock", "trajectory.derivative", "trajectory.enforce_limits", "library.kind"]


# -- the ablation enumerates the switches (experiments/ablation.py, analysis.ablation) --------------------------

ISSUE_27 = ("planners.all.revisit_current", "planners.ipp.flown",
            *(f"planners.ipp.objective_{rule}" for rule in ("period_floor", "collision", "max_images", "outside_box",
                                                            "past_budget", "gain_facets")),
            "geodesic.facet_distance", "scene.facet_center",
            *(f"trajectory.end_constraints.{key}" for key in ("fixed_derivatives", "yaw_rate_limit",
                                                              "min_segment_time")))
"""Issue 27's switches: rows 4, 1, 2 (six), 3, 6 and 5 (three)."""


def test_the_ablation_switches_each_difference_one_at_a_time_both_ways():
    """The ablation driver takes its switches from ipp.protocol.switches() (issue 27's among them, none equal in
    both protocols): per switch two configurations, the authors' base with it at the paper's value and the paper's
    base with it at the authors', and each composes to exactly that value where the trial records it."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("ablation_driver", Path(__file__).resolve().parents[1] / "experiments"
                                                  / "ablation.py")
    driver = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(driver)
    runs, cmds, equal, checked = driver.commands("R", [], driver.protocol_switches())
    assert equal == [] and [tuple(s) for s in checked] == switches()
    assert set(ISSUE_27) <= {key for key, _, _ in checked} and len(runs) == 2 + 2 * len(checked)
    for key, paper, authors in checked:
        mine = [(run, cmd) for run, cmd in zip(runs, cmds, strict=True) if run.key == key]
        assert [(run.base, run.value) for run, _ in mine] == [("authors", paper), ("paper", authors)]
        for run, cmd in mine:
            assert f"protocol={run.base}" in cmd and f"{key}={override_value(run.value)}" in cmd
            if key in ISSUE_27:
                planner = sorted(users(key) & set(PLANNERS))[0] if key.startswith("planners.") else "ipp"
                cfg = OmegaConf.create(sweep.recorded_config(composed(f"planner={planner}", *run.overrides())))
                assert OmegaConf.select(cfg, recorded_key(key)) == run.value
