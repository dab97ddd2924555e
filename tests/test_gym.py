"""ipp.gym (issue 28 item 4): ``ipp/Surface-v0`` passes gymnasium's checker; an episode is the sweep's mission (the
random policy on the planner stream flies RandomPlanner(waypoints=2)'s mission record for record); seeded episodes
repeat; rewards are the Tr(P) drops (each the one-step gain, summing to the records' drop); the mask is the
reachability rule and an unreachable action has its counted consequence; the trial file an episode writes is read by
claims and the report with a sweep's trial beside it."""

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pandas as pd
import pytest
from gymnasium.utils.env_checker import check_env

import ipp.gym  # noqa: F401 (registers ipp/Surface-v0)
from ipp import records
from ipp.geometry import line_of_sight_many
from ipp.mission import run_mission
from ipp.planners import RandomPlanner
from ipp.trial import build_truth_and_prior, trial_streams

pytestmark = pytest.mark.usefixtures("one_blas_thread")
ROOT = Path(__file__).resolve().parents[1]
COARSE = ("scene.facets=400", "library.yaw_spacing=3.0", "library.n_yaws=12")
BUDGET = 20.0
RTOL = 1e-9  # the fast gain vs the fused map's trace drop, and sums of ~5 rewards: round-off is ~1e-14 relative


def _policies():
    spec = importlib.util.spec_from_file_location("gym_policies", ROOT / "examples" / "gym_policies.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def env():
    made = gymnasium.make("ipp/Surface-v0", budget=BUDGET, overrides=COARSE)
    yield made
    made.close()


def _run(env, actions):
    """Fly ``actions(env, info)`` until the episode ends: (rewards, infos, observations)."""
    rewards, infos, observations = [], [], []
    done, info = False, env.unwrapped._info(None)
    while not done:
        observation, reward, done, truncated, info = env.step(actions(env, info))
        assert not truncated
        rewards.append(reward), infos.append(info), observations.append(observation)
    return rewards, infos, observations


def test_the_env_passes_gymnasiums_checker(env):
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space["mean"].shape == (env.unwrapped.scene.n_facets,)
    assert env.action_space.n == len(env.unwrapped.world.library)


def test_the_random_policy_on_the_planner_stream_flies_the_random_planners_mission(env):
    """The same mission underneath: RandomPlanner(waypoints=2) draws rng.choice(reachable) from the planner stream;
    the env driven by the same draws gives the same records (every column, bit for bit)."""
    seed, trial = 4, 2
    rng = trial_streams(seed, trial)["planner"]
    env.reset(seed=seed, options={"trial": trial})
    rewards, infos, _ = _run(env, lambda e, info: int(rng.choice(np.flatnonzero(info["action_mask"]))))
    world, cfg = env.unwrapped.world, env.unwrapped.cfg
    streams = trial_streams(seed, trial)
    truth, prior = build_truth_and_prior(cfg, env.unwrapped.scene, streams)
    reference = run_mission(world, RandomPlanner(waypoints=2), prior, truth, BUDGET, streams["noise"],
                            streams["planner"])
    got = infos[-1]["records"]
    assert len(got) == len(reference.records) > 3
    for mine, theirs in zip(got, reference.records, strict=True):
        assert set(mine) == set(theirs)
        for key in mine:
            if key != "plan_s":  # wall time
                np.testing.assert_array_equal(mine[key], theirs[key], err_msg=key)
    assert infos[-1]["fallbacks"] == reference.fallbacks == 0


def test_a_seeded_episode_repeats_and_another_trial_differs(env):
    def episode(seed, trial):
        env.reset(seed=seed, options={"trial": trial})
        rng = np.random.default_rng(7)  # the agent's own draws, the same each time
        return _run(env, lambda e, info: int(rng.choice(np.flatnonzero(info["action_mask"]))))

    first, again, other = episode(1, 0), episode(1, 0), episode(1, 1)
    assert first[0] == again[0]
    for a, b in zip(first[2], again[2], strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    assert first[2][-1]["mean"].tolist() != other[2][-1]["mean"].tolist()  # another field and noise


def test_rewards_are_the_one_step_gains_and_sum_to_the_trace_drop(env):
    """Greedy: each reward equals the fast Eq. 5 gain of the action it took (Objective, computed before the step),
    and the rewards sum to the records' Tr(P) at the start image minus the last."""
    env.reset(seed=0)
    gains = []

    def greedy(e, info):
        action = _policies().greedy_policy(e)
        gains.append(e.unwrapped.one_step_gains()[action])
        return action

    rewards, infos, _ = _run(env, greedy)
    np.testing.assert_allclose(rewards, gains, rtol=RTOL)
    trace = [record["trace"] for record in infos[-1]["records"]]
    np.testing.assert_allclose(sum(rewards), trace[0] - trace[-1], rtol=RTOL)
    assert all(reward > 0 for reward in rewards) and infos[-1]["unreachable_actions"] == 0


def test_the_mask_is_the_reach_rule_and_an_unreachable_action_is_a_counted_substitute(env):
    """The mask at each decision is brute-force reachability from where the UAV ended (the flown viewpoint):
    within 16 m (inclusive, 1e-9 m) and in line of sight, the pose itself left out. Always choosing the
    farthest unreachable viewpoint flies to the reachable one nearest it, and each is a planner note."""
    world = env.unwrapped.world
    positions = world.library.positions

    def brute(position):
        mask = np.zeros(len(positions), dtype=bool)
        for i, other in enumerate(positions):
            distance = np.linalg.norm(other - position)
            mask[i] = 1e-6 < distance <= 16.0 + 1e-9 and line_of_sight_many(world.esdf, position, other[None],
                                                                            world.radius)[0]
        return mask

    env.reset(seed=0)
    done, info, here, steps = False, env.unwrapped._info(None), env.unwrapped._decision.pose[:3], []
    while not done:
        mask = info["action_mask"].astype(bool)
        np.testing.assert_array_equal(mask, brute(here))
        far = np.flatnonzero(~mask)
        action = int(far[np.argmax(np.linalg.norm(positions[far] - here, axis=1))])
        _, _, done, _, info = env.step(action)
        assert info["flown"] != action and mask[info["flown"]]
        nearest = np.flatnonzero(mask)[np.argmin(np.linalg.norm(positions[mask] - positions[action], axis=1))]
        assert info["flown"] == nearest
        here = positions[info["flown"]]
        steps.append(action)
    assert info["unreachable_actions"] == len(steps) > 1
    notes = [note for note in info["planner_notes"] if "unreachable" in note]
    assert len(notes) == len(steps) and info["fallbacks"] == len(info["planner_notes"]) >= len(steps)
    strict = gymnasium.make("ipp/Surface-v0", budget=BUDGET, overrides=COARSE, unreachable="raise")
    _, info = strict.reset(seed=0)
    with pytest.raises(ValueError, match="expected an action of info"):
        strict.step(int(np.flatnonzero(info["action_mask"] == 0)[0]))
    strict.close()


def test_a_policy_drawing_from_numpys_global_rng_fails_the_guard(env):
    """The guard watches the global state across plan(), where the mission waits for the policy's action."""
    from ipp.guard import ProtocolError

    _, info = env.reset(seed=0)
    np.random.random()  # noqa: NPY002 (the breach under test)
    with pytest.raises(ProtocolError, match="numpy's global RNG"):
        env.step(int(np.flatnonzero(info["action_mask"])[0]))
    with pytest.raises(RuntimeError, match="expected reset"):
        env.step(0)


def test_an_abandoned_episode_writes_nothing_and_leaves_no_thread(tmp_path):
    import threading

    made = gymnasium.make("ipp/Surface-v0", budget=BUDGET, overrides=COARSE, results_dir=tmp_path)
    _, info = made.reset(seed=0)
    made.step(int(np.flatnonzero(info["action_mask"])[0]))
    made.reset(seed=0)  # the first mission is abandoned mid-flight
    made.close()
    assert not list(tmp_path.rglob("*")) and not [t for t in threading.enumerate() if t.name.startswith("ipp.gym")]


def test_bad_input_is_one_line():
    with pytest.raises(ValueError, match="unreachable='skip'"):
        ipp.gym.EnvPlanner(unreachable="skip")
    with pytest.raises(ValueError, match="fleet.size=2"):
        gymnasium.make("ipp/Surface-v0", overrides=(*COARSE, "fleet.size=2"))


def _greedy_episode(results: Path) -> dict:
    greedy = gymnasium.make("ipp/Surface-v0", budget=BUDGET, overrides=COARSE, policy="greedy", results_dir=results)
    _, info = _policies().episode(greedy, "greedy", 0, 0)
    with pytest.raises(ValueError, match="already a complete trial"):
        greedy.reset(seed=0)
    greedy.close()
    assert info["file"].name.startswith("default-cylinder-heat-mgp-gym-greedy-seed0-trial000-")
    return info


def _claims(results: Path, rival: str, capsys) -> None:
    from analysis import claims

    assert claims.main([str(results), "--times", "10", "20"]) == 0
    out = capsys.readouterr().out
    assert re.search(rf"{rival} < gym-greedy +Tr\(P\) +@10 s", out) and "gym-greedy falls" in out, out


def test_an_episodes_trial_file_has_a_trials_metadata_and_claims_pair_it(tmp_path, capsys):
    """Beside a trial run_trial wrote in this process (labels from the planner's class, outside Hydra's app)."""
    from ipp.trial import run_trial

    results = tmp_path / "results"
    assert run_trial(ipp.gym.compose(["planner=random", f"budget={BUDGET}", f"results_dir={results}",
                                      *COARSE])).status == "ok"
    info = _greedy_episode(results)
    (other,) = [p for p in results.glob("*.parquet") if p != info["file"]]
    mine, theirs = records.read_metadata(info["file"]), records.read_metadata(other)
    assert set(mine) == set(theirs) and mine["config"]["planner"]["_target_"] == "ipp.gym.EnvPlanner"
    assert all(len(meta["load"][k]) == 3 for meta in (mine, theirs) for k in ("start", "end"))  # os.getloadavg
    assert mine["fallbacks"] == len(mine["planner_notes"]) and records.is_complete(info["file"])
    assert set(pd.read_parquet(info["file"])["planner"]) == {"gym-greedy"}
    rival = gymnasium.make("ipp/Surface-v0", budget=BUDGET, overrides=COARSE, policy="random", results_dir=results)
    _policies().episode(rival, "random", 0, 0)
    rival.close()
    _claims(results, "RandomPlanner", capsys)
    from analysis import claims

    claims.main([str(results), "--times", "10"])
    assert re.search(r"gym-greedy < gym-random +Tr\(P\) +@10 s", capsys.readouterr().out)  # policies pair too


@pytest.mark.slow
def test_an_episodes_trial_file_is_read_by_claims_and_the_report_beside_a_sweeps(tmp_path, capsys):
    """Beside a trial of `python -m ipp.sweep` (17 s on the loaded 2-core machine: the sweep's process, the report)."""
    results = tmp_path / "results"
    done = subprocess.run([sys.executable, "-m", "ipp.sweep", f"results_dir={results}", "planner=random", "trials=1",
                           f"budget={BUDGET}", "n_jobs=1", *COARSE], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    info = _greedy_episode(results)
    versions = {records.read_metadata(path)["code_version"] for path in results.glob("*.parquet")}
    assert len(versions) == 1, f"ipp's source changed during the test (code versions {versions}): never paired"
    assert info["file"].exists()
    _claims(results, "random", capsys)
    from analysis import report

    report.main([str(results), "--out", str(tmp_path / "report")])
    page = (tmp_path / "report" / "index.html").read_text()
    assert "gym-greedy" in page and "random" in page
