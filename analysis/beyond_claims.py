"""Beyond the paper (issue 16): the Fleet and Learn claims of :mod:`analysis.claims`, paired arm against arm.

- Fleet — N UAVs (``fleet.size``, the records' ``uav`` column) against one, every other setting equal, paired per
  trial: with the same budget B per UAV ("N UAVs < 1 UAV"), and with the same total flight time, N UAVs with B/N
  each against one with B, each at the end of its own mission ("N UAVs × B/N < 1 UAV × B").
- Learn — hyperparameters learned in flight (``prior.learn=true``) against fixed, every other setting equal, in
  RMSE and NLL at the requested times and their time-average over [0, T].

A Tr(P) claim that cannot fail is marked ``by_construction`` (:func:`sees_more`; see :mod:`analysis.claims`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from . import load, stats

FLEET, LEARN = "Fleet", "Learn"
IMAGE_POSE = ["x", "y", "z", "yaw"]
POSE_DECIMALS = 9  # m and rad: equal poses are bit-equal here (one code path computes both); rounding only merges


def without_arm_keys(config: str, keys: Sequence[str]) -> str:
    """A settings label ("budget=60, fleet.size=2, x=1") without ``keys`` ("x=1"): for legends that show the arm
    keys otherwise; labels never group trials (the loader's GROUP does)."""
    parts = [p for p in str(config or "").split(", ") if p]
    return ", ".join(p for p in parts if p.split("=", 1)[0] not in keys)


def trial_arms(records: pd.DataFrame) -> pd.DataFrame:
    """One row per trial: CHOICES, config, seed, trial, stem, ``budget``, ``pair_fleet`` and ``pair_learn`` (the
    settings without what those comparisons vary, :data:`analysis.load.PAIR_DIMENSIONS`), ``uavs`` (1 + the
    largest ``uav``; 1 for records without the column) and ``learned`` (any ``variance_hat`` recorded)."""
    keys = [*load.CHOICES, "config", "seed", "trial", "stem", "budget", "pair_fleet", "pair_learn"]
    frame = records.assign(uav=records["uav"] if "uav" in records else 0,
                           variance_hat=records["variance_hat"] if "variance_hat" in records else np.nan)
    trials = frame.groupby(keys, sort=True, dropna=False).agg(uavs=("uav", "max"), learned=("variance_hat", "count"))
    trials = trials.reset_index()
    trials["uavs"] = trials["uavs"].fillna(0).astype(int) + 1
    trials["learned"] = trials["learned"] > 0
    return trials


def _trial_value(trial: pd.DataFrame, metric: str, stat: str, t: float) -> float:
    series_t, series_y = trial["t"].to_numpy(), trial[metric].to_numpy()
    if stat == "area":
        return stats.normalised_area(series_t, series_y, t)
    if stat == "average":
        return stats.zoh_mean(series_t, series_y, t)
    return float(stats.zoh(series_t, series_y, [t])[0])


def sees_more(a: pd.DataFrame, b: pd.DataFrame, t_a: float, t_b: float) -> bool:
    """Whether trial ``a``'s images up to ``t_a`` include (as a multiset of poses x, y, z, yaw) trial ``b``'s up to
    ``t_b``: then, with fixed hyperparameters, Tr(P) of ``a`` at ``t_a`` is at most ``b``'s at ``t_b`` whatever the
    planners (module docstring). False when a record lacks a pose."""
    def poses(trial: pd.DataFrame, t: float) -> pd.Series:
        if any(c not in trial for c in IMAGE_POSE):
            return pd.Series(dtype="int64")
        rows = trial.loc[trial["t"] <= t, IMAGE_POSE].round(POSE_DECIMALS)
        return rows.value_counts() if not rows.isna().any(axis=None) else pd.Series(dtype="int64")

    mine, theirs = poses(a, t_a), poses(b, t_b)
    return len(theirs) > 0 and bool((mine.reindex(theirs.index, fill_value=0) >= theirs).all())


def _arm_rows(records, pairs, figure, claim, metrics, points, level, config_a, config_b, baseline,
              learning=False) -> list[dict]:
    """Claims from ``pairs`` [(stem A, stem B)]: for each metric and (stat, t_A, t_B) of ``points``, the mean paired
    difference A − B with its Student-t half-width; a Tr(P) claim is ``by_construction`` when neither arm learns
    (``learning``) and every A trial :func:`sees_more` than its B trial up to those times (the whole horizon t_A
    for the normalised area)."""
    by_stem = dict(tuple(records.groupby("stem", sort=False)))
    out = []
    for metric in metrics:
        for stat, t_a, t_b in points:
            diffs = np.array([_trial_value(by_stem[a], metric, stat, t_a) - _trial_value(by_stem[b], metric, stat, t_b)
                              for a, b in pairs])
            diffs = diffs[np.isfinite(diffs)]
            if len(diffs) == 0:
                continue
            half = stats.ci_halfwidth(diffs, level) if len(diffs) > 1 else float("nan")
            construction = metric == "trace" and not learning and all(
                sees_more(by_stem[a], by_stem[b], t_a, t_b) for a, b in pairs)
            out.append({"figure": figure, "claim": claim, "metric": metric, "stat": stat, "t": float(t_a),
                        "mean": float(diffs.mean()), "half": float(half), "n": len(diffs), "config": config_a,
                        "baseline": baseline, "baseline_config": config_b, "by_construction": construction})
    return out


def _points(times: Sequence[float], horizon: float, last: str) -> list[tuple[str, float, float]]:
    return [("value", float(t), float(t)) for t in times if t <= horizon + 1e-9] + [(last, horizon, horizon)]


def _matched(a: pd.DataFrame, b: pd.DataFrame, dimension: str) -> list[tuple[str, str]]:
    """(stem A, stem B) of the trials of arms A and B with equal seed, trial and ``pair_<dimension>`` (every
    setting equal but what the comparison varies)."""
    joined = a.merge(b, on=["seed", "trial", f"pair_{dimension}"], suffixes=("_a", "_b"))
    return list(zip(joined["stem_a"], joined["stem_b"], strict=True))


def beyond_claims(records: pd.DataFrame, times: Sequence[float], level: float) -> list[dict]:
    """The Fleet and Learn claims of the module docstring, rows as :func:`evaluate` builds them (GROUP keys of the
    claimed arm A). Arms are the loader's groups (every setting): a fleet group pairs with a one-UAV group whose
    settings differ only in ``fleet.size`` and ``budget`` (``pair_fleet``), a learning group with a fixed one whose
    settings differ only in ``prior.learn`` (``pair_learn``), trial by trial (seed, trial)."""
    arms = trial_arms(records)
    out = []
    for key, group in arms.groupby(load.CHOICES, sort=True):
        base = dict(zip(load.CHOICES, key, strict=True))
        single = group[group["uavs"] == 1]
        for (config, uavs, budget, learns), fleet in group[group["uavs"] > 1].groupby(
                ["config", "uavs", "budget", "learned"], sort=True):
            for (other, one_budget), one in single.groupby(["config", "budget"], sort=True):
                if np.isclose(one_budget, budget):
                    claim, points, name = f"{uavs} UAVs < 1 UAV", _points(times, budget, "area"), "1 UAV"
                elif np.isclose(one_budget, uavs * budget):
                    claim, points, name = f"{uavs} UAVs × B/{uavs} < 1 UAV × B", [("end", budget, one_budget)], \
                        "1 UAV × B"
                else:
                    continue
                if pairs := _matched(fleet, one, "fleet"):
                    out += [{**base, **r} for r in _arm_rows(records, pairs, FLEET, claim, ("trace", "rmse"), points,
                                                              level, config, other, name, learning=learns)]
        for config, learned in group[group["learned"]].groupby("config", sort=True):
            for other, fixed in group[~group["learned"]].groupby("config", sort=True):
                if pairs := _matched(learned, fixed, "learn"):
                    budget = float(learned["budget"].iloc[0])
                    out += [{**base, **r} for r in _arm_rows(records, pairs, LEARN, "learned < fixed",
                                                              ("rmse", "nll"), _points(times, budget, "average"),
                                                              level, config, other, "fixed", learning=True)]
    return out
