"""One source of truth for every default (issue 12, item 5): each value in ``ipp/conf`` whose key is a parameter
of its ``_target_`` equals the default in the Python signature, and the top-level ``trajectory`` / ``library``
blocks equal the defaults of ``Limits``, ``World``, ``Trajectory.through`` and ``build_library``.

Floats must be equal exactly, not within a tolerance: the conf carries the repr of the code constant (e.g.
``variance: 1.822118800390509`` for ``exp(0.3)²``), because the value is part of cache keys: a conf value
1e-8 away from the code's would make a second mGP cache entry (and a second O(F³) repair) for "the same"
prior.
"""

from __future__ import annotations

import inspect
import math
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.utils import get_object
from omegaconf import DictConfig, ListConfig, OmegaConf

CONF = Path(__file__).resolve().parents[1] / "ipp" / "conf"
GROUPS = ("scene", "field", "prior", "sensor", "planner")


def composed(*overrides: str) -> DictConfig:
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def _plain(value):
    """OmegaConf containers as Python lists/dicts, sequences as tuples (a YAML list vs a code tuple)."""
    if isinstance(value, (ListConfig, DictConfig)):
        value = OmegaConf.to_container(value, resolve=True)
    return tuple(_plain(item) for item in value) if isinstance(value, (list, tuple)) else value


def same(conf_value, code_value) -> bool:
    """Equal values, exactly; a bool is never equal to a number (YAML ``1`` is not ``True``)."""
    conf_value, code_value = _plain(conf_value), _plain(code_value)
    if isinstance(conf_value, tuple) or isinstance(code_value, tuple):
        return (isinstance(conf_value, tuple) and isinstance(code_value, tuple) and len(conf_value) == len(code_value)
                and all(same(a, b) for a, b in zip(conf_value, code_value, strict=True)))
    if isinstance(conf_value, bool) or isinstance(code_value, bool):
        return type(conf_value) is type(code_value) and conf_value == code_value
    return conf_value == code_value


def mismatches(node: DictConfig, target, label: str, keys: dict[str, str] | None = None) -> list[str]:
    """Lines ``label.key: conf X, code default Y`` for every key of ``node`` that is a parameter of
    ``target`` with a default and differs from it; also keys the target does not take. ``keys`` renames conf
    keys to parameter names (``time_rule`` -> ``rule``); keys mapped to None are skipped."""
    parameters = inspect.signature(target).parameters
    takes_anything = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values())
    found = []
    for key in node:
        if key == "_target_" or OmegaConf.is_missing(node, key):
            continue
        name = (keys or {}).get(key, key)
        if name is None:
            continue
        if name not in parameters:
            if not takes_anything:
                found.append(f"{label}.{key}: not a parameter of {getattr(target, '__qualname__', target)}")
            continue
        default = parameters[name].default
        if default is inspect.Parameter.empty:
            continue  # required (e.g. a stream the sweep fills in): nothing to agree with
        if not same(node[key], default):
            found.append(f"{label}.{key}: conf {_plain(node[key])!r}, code default {default!r} "
                         f"({getattr(target, '__qualname__', target)})")
    return found


def options(group: str) -> list[str]:
    return sorted(path.stem for path in (CONF / group).glob("*.yaml"))


@pytest.mark.parametrize(("group", "option"), [(g, o) for g in GROUPS for o in options(g)])
def test_every_group_value_is_its_targets_default(group, option):
    from ipp.sweep import SWEEP_KEYS

    node = composed(f"{group}={option}")[group]
    # keys the sweep reads itself (field.fixed) are not the target's: ipp.sweep.SWEEP_KEYS, the one list of them
    found = mismatches(node, get_object(node._target_), group, keys=dict.fromkeys(SWEEP_KEYS.get(group, ())))
    assert not found, f"{group}={option}: conf and code disagree:\n" + "\n".join(found)


def test_sweep_level_keys_are_in_every_option_and_not_taken_by_any_target():
    """``SWEEP_KEYS`` is exact: each such key is in every option's node (config.yaml merges it) with the
    default the sweep assumes, and no option's target takes it (else the sweep would hide a real parameter)."""
    from ipp.sweep import SWEEP_KEYS

    for group, keys in SWEEP_KEYS.items():
        for option in options(group):
            node = composed(f"{group}={option}")[group]
            parameters = inspect.signature(get_object(node._target_)).parameters
            for key in keys:
                assert key in node and key not in parameters, (group, option, key)
    assert composed().field.fixed is False


def test_mission_and_metrics_blocks_are_the_code_defaults():
    from ipp.imaging import Imaging
    from ipp.mission import run_mission

    found = mismatches(composed().mission, Imaging, "mission")
    found += mismatches(composed().metrics, run_mission, "metrics")
    assert not found, "\n".join(found)


def test_trajectory_block_is_the_code_default():
    from ipp.planners import World
    from ipp.trajectory import ENFORCE_LIMITS, EndConstraints, Limits, Trajectory

    block = composed().trajectory
    limits = Limits()
    ends = {"end_constraints": None}  # a node, compared field by field below
    found = mismatches(block, World, "trajectory", keys={"v_max": None, "a_max": None, "yaw_rate_max_deg": None,
                                                         **ends})
    found += mismatches(block, Trajectory.through, "trajectory",
                        keys={"time_rule": "rule", "v_max": None, "a_max": None, "yaw_rate_max_deg": None, **ends})
    found += mismatches(block, Limits, "trajectory", keys={"yaw_rate_max_deg": None, "coefficients": None,
                                                           "derivative": None, "time_rule": None,
                                                           "enforce_limits": None, **ends})
    found += mismatches(block.end_constraints, EndConstraints, "trajectory.end_constraints")
    if math.radians(block.yaw_rate_max_deg) != limits.yaw_rate_max:
        found.append(f"trajectory.yaw_rate_max_deg: conf {block.yaw_rate_max_deg!r}° is not Limits().yaw_rate_max "
                     f"= {limits.yaw_rate_max!r} rad/s")
    if block.enforce_limits is not ENFORCE_LIMITS:
        found.append(f"trajectory.enforce_limits: conf {block.enforce_limits!r}, ENFORCE_LIMITS {ENFORCE_LIMITS!r}")
    assert not found, "\n".join(found)


def test_library_block_is_the_code_default():
    from ipp.planners import World
    from ipp.viewpoints import build_library, build_yaw_table

    block = composed().library
    found = mismatches(block, build_library, "library", keys={"yaw_spacing": None, "kind": None})
    found += mismatches(block, World.build, "library", keys={"spacing": None, "band": None, "n_yaws": None,
                                                             "kind": "library_kind"})
    found += mismatches(block, build_yaw_table, "library", keys={"yaw_spacing": "spacing", "spacing": None,
                                                                 "band": None, "kind": None})
    assert not found, "\n".join(found)


def test_one_enforce_limits_default():
    """``Trajectory.through`` and ``World`` take their default from the one constant."""
    from ipp.planners import World
    from ipp.trajectory import ENFORCE_LIMITS, Trajectory

    assert ENFORCE_LIMITS is True
    assert inspect.signature(Trajectory.through).parameters["enforce_limits"].default is ENFORCE_LIMITS
    assert inspect.signature(World).parameters["enforce_limits"].default is ENFORCE_LIMITS


def test_flight_box_margin_default_is_the_cameras_range():
    from ipp.scenes import CAMERA_MAX_RANGE, airliner, cylinder_tank, from_file
    from ipp.sensors import Camera

    assert CAMERA_MAX_RANGE == Camera().max_range == composed().sensor.max_range
    for scene in (cylinder_tank, airliner, from_file):
        assert inspect.signature(scene).parameters["margin"].default == CAMERA_MAX_RANGE


def test_prior_hyperparameters_are_the_code_constants_in_every_prior():
    """identity and spd match the trace of the mGP prior with their own variance / lengthscale: those must
    default to mgp's, or the baselines would be scaled to another prior than the one they are compared with."""
    from ipp.priors import LENGTHSCALE, VARIANCE

    for option in ("mgp", "identity", "spd", "lbmatern"):
        prior = composed(f"prior={option}").prior
        assert prior.variance == VARIANCE and prior.lengthscale == LENGTHSCALE, option


def test_the_comparison_fails_and_names_the_key():
    """The checker itself can fail: a rounded float (the old mgp.yaml), a flipped bool, a renamed key."""
    from ipp.priors import mgp
    from ipp.trajectory import Trajectory

    rounded = OmegaConf.create({"_target_": "ipp.priors.mgp", "variance": 1.8221188, "lengthscale": 3.6692967,
                                "mean": 0.5})
    found = mismatches(rounded, mgp, "prior")
    assert [line.split(":")[0] for line in found] == ["prior.variance", "prior.lengthscale"]
    flipped = OmegaConf.create({"enforce_limits": False, "derivative": 4})
    assert [line.split(":")[0] for line in mismatches(flipped, Trajectory.through, "trajectory")] == [
        "trajectory.enforce_limits"]
    unknown = OmegaConf.create({"_target_": "ipp.priors.mgp", "varaince": 1.0})
    assert "prior.varaince: not a parameter" in mismatches(unknown, mgp, "prior")[0]
    assert not same(1, True) and not same([3.0, 5.0], (3.0, 5.5)) and same([3.0, 5.0], (3.0, 5.0))
