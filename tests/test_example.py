"""examples/custom_planner: its inputs are what make_part.py makes, its planner follows its rule, and run.sh, copied to
a folder outside the repository and run there with an empty cache, gives the plug-in planner's trials, claims rows
pairing it with ipp and coverage, and its rows in the report."""

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "custom_planner"
PLANNER = "nearest"


def _module(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses resolves the module's annotations through sys.modules
    spec.loader.exec_module(module)
    return module


def test_the_shipped_stl_and_csv_are_what_make_part_makes(tmp_path):
    shutil.copy(EXAMPLE / "make_part.py", tmp_path)
    done = subprocess.run([sys.executable, "make_part.py"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    import trimesh

    made, shipped = (trimesh.load(folder / "part.stl") for folder in (tmp_path, EXAMPLE))
    assert len(shipped.faces) == 272 and shipped.is_watertight
    np.testing.assert_allclose(made.vertices, shipped.vertices, rtol=0, atol=1e-6)  # STL stores float32
    np.testing.assert_array_equal(made.faces, shipped.faces)
    assert (tmp_path / "field.csv").read_text() == (EXAMPLE / "field.csv").read_text()


def test_the_planner_flies_to_the_nearest_viewpoint_seeing_an_unobserved_facet(small_tank):
    """Against a brute-force reference: per hop, every reachable pose's view counted facet by facet."""
    from ipp.map import from_prior
    from ipp.planners import World
    from ipp.priors import identity

    module = _module("nearest_unseen_under_test", EXAMPLE / "nearest_unseen.py")
    world = World.build(small_tank)
    gmap = from_prior(identity(small_tank, trace=float(small_tank.n_facets)), small_tank.mapped)
    seen_first = world.library.views[0][0]
    gmap.fuse_covariance(seen_first, np.full(len(seen_first), 1e-3))  # pose 0's facets observed
    planner = module.NearestUnseenPlanner(waypoints=4, max_range=16.0)
    start = world.library.poses[0]
    before = (gmap.mean.copy(), gmap.variance.copy())
    trajectory = planner.plan(world, gmap, start, 0.0, 120.0, np.random.default_rng(3))
    np.testing.assert_array_equal(gmap.mean, before[0])  # read, never written
    np.testing.assert_array_equal(gmap.variance, before[1])
    threshold = world.camera.noise_var(np.array([world.camera.max_range]))[0]
    unseen = {f for f in range(small_tank.n_facets) if small_tank.mapped[f] and gmap.variance[f] > threshold}
    assert not unseen & set(seen_first.tolist())
    here = start
    for waypoint in trajectory.waypoints[1:]:
        reachable = np.flatnonzero(world.reachable(here, 16.0))
        useful = [p for p in reachable if unseen & set(world.library.views[p][0].tolist())]
        distances = {p: float(np.linalg.norm(world.library.positions[p] - here[:3])) for p in useful}
        chosen = [p for p in useful if np.allclose(world.library.poses[p], waypoint, rtol=0, atol=1e-12)]
        assert chosen and distances[chosen[0]] <= min(distances.values()) + 1e-9
        unseen -= set(world.library.views[chosen[0]][0].tolist())
        here = waypoint
    assert world.is_safe(trajectory) and planner.notes == []


def test_with_every_facet_observed_each_hop_is_random_and_a_counted_note(small_tank):
    from ipp.map import from_prior
    from ipp.planners import World
    from ipp.priors import identity

    module = _module("nearest_unseen_observed", EXAMPLE / "nearest_unseen.py")
    world = World.build(small_tank)
    gmap = from_prior(identity(small_tank, trace=float(small_tank.n_facets)), small_tank.mapped)
    every = np.arange(small_tank.n_facets)
    gmap.fuse_covariance(every, np.full(len(every), 1e-3))
    planner = module.NearestUnseenPlanner(waypoints=3)
    start = world.library.poses[0]
    plans = [planner.plan(world, gmap, start, 0.0, 120.0, np.random.default_rng(seed)) for seed in (1, 1, 2)]
    assert len(planner.notes) == 2 and all("a random reachable one" in note for note in planner.notes)
    np.testing.assert_array_equal(plans[0].waypoints, plans[1].waypoints)  # its own rng: reproducible
    assert not np.array_equal(plans[0].waypoints, plans[2].waypoints)


@pytest.mark.parametrize("setting", [{"waypoints": 1}, {"max_range": 0.0}, {"min_unseen": 0}])
def test_bad_settings_are_one_line_errors(setting):
    module = _module("nearest_unseen_settings", EXAMPLE / "nearest_unseen.py")
    with pytest.raises(ValueError, match=f"^nearest planner: {next(iter(setting))}="):
        module.NearestUnseenPlanner(**setting)


def _section(page: str, heading: str) -> str:
    slug = heading.lower().replace(" ", "-")
    match = re.search(rf'<h2 id="{slug}">{heading}</h2>(.*?)(<h2 |</body>)', page, re.S)
    assert match, f"no {heading} section"
    return match.group(1)


@pytest.mark.slow
def test_run_sh_from_a_copy_outside_the_repository(tmp_path):
    """Slow (about 2 min on 2 busy cores from an empty cache): 9 trials of 60 s on 2 workers, claims, report."""
    assert shutil.which("ipp"), "the ipp command is not installed (pip install -e . in the repository)"
    copy, results, cache = tmp_path / "my_study", tmp_path / "results", tmp_path / "cache"
    shutil.copytree(EXAMPLE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    cache.mkdir()
    assert ROOT not in copy.parents
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("IPP_PLUGINS", None)
    done = subprocess.run(["bash", str(copy / "run.sh"), str(results), f"cache_dir={cache}"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    planners = pd.concat(pd.read_parquet(path, columns=["planner", "trial"]).drop_duplicates()
                         for path in results.glob("*.parquet"))
    assert sorted(planners.astype(str).itertuples(index=False, name=None)) == sorted(
        (p, str(t)) for p in ("coverage", "ipp", PLANNER) for t in range(3))
    claims = json.loads((results / "claims.json").read_text())
    pairs = {frozenset(re.split(r"\s*<\s*", row["claim"])) for row in claims if row.get("figure") == "Fig.4"}
    assert {frozenset({"ipp", PLANNER}), frozenset({"coverage", PLANNER})} <= pairs
    page = (results / "_report" / "index.html").read_text()
    assert PLANNER in _section(page, "Summary") and re.search(rf"\b{PLANNER}\b", _section(page, "Claims"))
    assert PLANNER in _section(page, "Trial viewers") and PLANNER in _section(page, "Curves")
