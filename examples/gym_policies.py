"""Two policies flying ``ipp/Surface-v0`` (ipp.gym): random (a reachable viewpoint at random) and greedy (the
reachable viewpoint of largest one-step Tr(P) reduction, ties to the lower index). Each flies one episode per
(seed, trial) and writes its trial file, which ``ipp claims`` and ``ipp report`` read like any planner's::

    python examples/gym_policies.py RESULTS_DIR [--budget 20] [--trials 1] [--coarse]

``--coarse``: the 400-facet tank and a coarse best-yaw table (a quick run); default: the paper's tank. One BLAS
thread, as a sweep's jobs (the numeric environment the trial files record)."""

from __future__ import annotations

import argparse
import time

import gymnasium
import numpy as np
from threadpoolctl import threadpool_limits

import ipp.gym  # noqa: F401 (registers ipp/Surface-v0)
from ipp import ties
from ipp.trial import trial_streams

COARSE = ("scene.facets=400", "library.yaw_spacing=3.0", "library.n_yaws=12")


def random_policy(env, rng: np.random.Generator) -> int:
    """A viewpoint drawn uniformly from the reachable ones (``info["action_mask"]``)."""
    return int(rng.choice(np.flatnonzero(env.unwrapped.action_masks())))


def greedy_policy(env) -> int:
    """The reachable viewpoint of largest one-step gain (:meth:`ipp.gym.SurfaceEnv.one_step_gains`), ties (within
    :data:`ipp.ties.SCORE_RTOL`) to the lower index."""
    return ties.argbest(env.unwrapped.one_step_gains())


def episode(env, policy: str, seed: int, trial: int) -> tuple[float, dict]:
    """One episode of ``policy`` ("random": its draws from the trial's planner stream; "greedy"); returns the sum
    of its rewards and the last step's info."""
    rng = trial_streams(seed, trial)["planner"]
    env.reset(seed=seed, options={"trial": trial})
    total, done, info = 0.0, False, {}
    while not done:
        action = random_policy(env, rng) if policy == "random" else greedy_policy(env)
        _, reward, done, _, info = env.step(action)
        total += reward
    return total, info


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results_dir")
    parser.add_argument("--budget", type=float, default=20.0, help="flight budget in s (default 20)")
    parser.add_argument("--trials", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--coarse", action="store_true", help="the 400-facet tank, a coarse yaw table")
    args = parser.parse_args(argv)
    with threadpool_limits(limits=1):
        for policy in ("random", "greedy"):
            env = gymnasium.make("ipp/Surface-v0", budget=args.budget, policy=policy, results_dir=args.results_dir,
                                 overrides=COARSE if args.coarse else ())
            for trial in range(args.trials):
                started = time.perf_counter()
                total, info = episode(env, policy, args.seed, trial)
                print(f"gym-{policy} trial {trial}: Tr(P) reduced by {total:.4g} over {len(info['records'])} images "
                      f"({info['fallbacks']} fallbacks) in {time.perf_counter() - started:.1f} s -> {info['file']}")
            env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
