"""Provenance (issue 24, items 1, 6 and 13): what a result depends on is in its key or its record.

- Cache entries are keyed on the code computing them (:func:`ipp.cache.code_key`): editing the ESDF's module in a
  copy of the package misses the cache, editing an unrelated module does not; no hand-bumped version is left.
- Records name the numeric environment (numpy's SIMD dispatch, the BLAS kernels, threads): a process with
  AVX-512 dispatch turned off, or another OpenBLAS kernel, records another ``numeric_env_id``.
- The configuration hash covers input files by content: editing the STL or the CSV reruns the trials.
- Every part of a trial's file name is one plain name: hostile names are refused through the real command line
  (exit 2, one line), with nothing written anywhere.
"""

from __future__ import annotations

import hashlib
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
import trimesh
from hydra import compose, initialize_config_module

from ipp import cache, records, sweep
from ipp.records import read_metadata

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "ipp" / "conf"


def composed(*overrides):
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def run(args, cwd, env=None, source=ROOT, timeout=600):
    """A python process as a user would run it, with the ``ipp`` package from ``source``."""
    environment = {**os.environ, **(env or {}), "PYTHONPATH": str(source)}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=environment, capture_output=True, text=True,
                          timeout=timeout)


# -- cache entries keyed on the code ------------------------------------------------------------------------

ESDF_PROBE = """
import json, sys
from ipp import geometry, viewpoints, priors, geodesic
from ipp.scenes import cylinder_tank
esdf = geometry.ESDF.build(cylinder_tank(facets=300), directory=sys.argv[1])
print(json.dumps({"esdf": geometry.ESDF_VERSION, "library": viewpoints.LIBRARY_VERSION,
                  "yaw": viewpoints.YAW_TABLE_VERSION, "mgp": priors.MGP_VERSION, "geodesic": geodesic.ALGORITHM,
                  "entry": esdf.key}))
"""


def test_an_edit_of_the_esdf_code_misses_the_cache_and_an_unrelated_edit_does_not(tmp_path):
    """Three runs of ESDF.build on one cache folder, from a copy of the package: as is, after a code edit of
    ipp/geometry.py (a new function: no constant touched), after an edit of ipp/fleet.py (not imported by the
    ESDF's code). The edit of geometry.py must give a new entry; the fleet edit must read that entry back."""
    package = tmp_path / "install" / "ipp"
    shutil.copytree(ROOT / "ipp", package, ignore=shutil.ignore_patterns("__pycache__"))
    store = tmp_path / "cache"
    (tmp_path / "probe.py").write_text(ESDF_PROBE)

    def probe() -> dict:
        done = run([str(tmp_path / "probe.py"), str(store)], cwd=tmp_path, source=package.parent)
        assert done.returncode == 0, done.stderr[-2000:]
        return json.loads(done.stdout)

    def entries() -> set[str]:
        return {path.stem for path in (store / "esdf").glob("*.npz")}

    first = probe()
    assert entries() == {first["entry"]}
    geometry = package / "geometry.py"
    geometry.write_text(geometry.read_text() + "\n\ndef _an_edit():\n    return 0\n")
    edited = probe()
    assert edited["esdf"] != first["esdf"] and edited["entry"] != first["entry"]
    assert entries() == {first["entry"], edited["entry"]}  # a miss: computed and stored anew
    # the keys of the code that imports geometry (directly or through other modules) move too, the others not
    users = {"library": "ipp.viewpoints", "yaw": "ipp.viewpoints", "mgp": "ipp.priors", "geodesic": "ipp.geodesic"}
    for name, module in users.items():
        assert (edited[name] != first[name]) == ("ipp.geometry" in cache.code_modules(module)), name
    assert edited["library"] != first["library"]  # the viewpoint library is built on the ESDF: it must move

    fleet = package / "fleet.py"
    assert "ipp.fleet" not in cache.code_modules("ipp.geometry")
    fleet.write_text(fleet.read_text() + "\n\ndef _unrelated():\n    return 0\n")
    unrelated = probe()
    assert unrelated == edited and entries() == {first["entry"], edited["entry"]}  # a hit


def test_code_modules_follow_imports_transitively_at_any_depth():
    """geometry imports scenes at module level and scenes imports _airliner: both are covered; sweep imports
    fleet inside a function: covered too (a missed dependency would serve stale entries)."""
    modules = cache.code_modules("ipp.geometry")
    assert {"ipp.geometry", "ipp.scenes", "ipp._airliner", "ipp.cache", "ipp.checks"} <= set(modules)
    assert "ipp.fleet" in cache.code_modules("ipp.sweep")  # via ipp.trial: `from ipp.fleet import fly` in run_trial
    assert cache.code_modules("ipp.map") == sorted(cache.code_modules("ipp.map"))
    with pytest.raises(ValueError, match=r"^code_key: name='numpy', expected an ipp module"):
        cache.code_key("numpy")


def test_code_key_is_a_hash_of_the_modules_sources():
    """The key, recomputed naively: SHA-256 over (module name, source bytes) of the covered modules, sorted."""
    digest = hashlib.sha256()
    for module in cache.code_modules("ipp.viewpoints"):
        path = ROOT.joinpath(*module.split(".")).with_suffix(".py")
        path = path if path.is_file() else ROOT.joinpath(*module.split("."), "__init__.py")
        digest.update(module.encode() + b"\x00" + path.read_bytes() + b"\x00")
    assert cache.code_key("ipp.viewpoints") == digest.hexdigest()


def test_no_hand_bumped_cache_version_is_left():
    """Every *_VERSION constant of ipp/ is a code key, and no cache key names a literal version ("-v2")."""
    constants = re.compile(r"^(\w*VERSION|\w*ALGORITHM)\s*=\s*(.+)$", re.MULTILINE)
    literal = re.compile(r"""content_hash\(\s*["'][\w-]*-v\d+["']""")
    found = {}
    for path in (ROOT / "ipp").rglob("*.py"):
        text = path.read_text()
        found.update({f"{path.name}:{name}": value for name, value in constants.findall(text)})
        assert not literal.search(text), f"{path}: a literal version in a cache key"
    assert found and all("code_key(__name__)" in value for value in found.values()), found


# -- the numeric environment ---------------------------------------------------------------------------------

PROVENANCE_PROBE = "import json; from ipp.records import numeric_provenance; print(json.dumps(numeric_provenance()))"


def provenance(tmp_path, **env) -> dict:
    done = run(["-c", PROVENANCE_PROBE], cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout)


def test_numeric_env_is_the_contract_and_its_id_names_it(tmp_path):
    env = records.numeric_env()
    assert set(env) == {"numpy_simd", "npy_disable_cpu_features", "blas", "openblas_coretype"}
    assert set(env["numpy_simd"]) == {"baseline", "found"}
    assert env["numpy_simd"] == {k: v for k, v in np.show_config(mode="dicts")["SIMD Extensions"].items()
                                 if k in ("baseline", "found")}
    assert env["blas"] and all(set(b) == {"internal_api", "version", "architecture", "num_threads", "filepath"}
                               for b in env["blas"])
    assert all("/" not in b["filepath"] for b in env["blas"])  # the file's name, not where it is installed
    json.dumps(env)  # JSON-able as recorded
    hand = ("+".join(env["numpy_simd"]["baseline"] + env["numpy_simd"]["found"]) + "|"
            + ", ".join(f"{b['internal_api']} {b['version']} {b['architecture']}" for b in env["blas"]))
    assert records.numeric_env_id(env).startswith(hand + "|")
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        assert records.numeric_provenance()["numeric_env_id"].endswith("|1 thread")


def test_numeric_env_id_changes_without_avx512_dispatch(tmp_path):
    """The issue's case: this CPU dispatches X86_V4 / AVX512_ICL (numpy.show_runtime()); a process with
    NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL" records another id, and says what was disabled."""
    own = provenance(tmp_path)
    found = own["numeric_env"]["numpy_simd"]["found"]
    if not {"X86_V4", "AVX512_ICL"} <= set(found):
        pytest.fail(f"this CPU does not dispatch X86_V4 and AVX512_ICL (found {found}): the test cannot show "
                    "that the id follows the dispatch here")
    off = provenance(tmp_path, NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL")
    assert off["numeric_env_id"] != own["numeric_env_id"]
    assert not {"X86_V4", "AVX512_ICL"} & set(off["numeric_env"]["numpy_simd"]["found"])
    assert off["numeric_env"]["npy_disable_cpu_features"] == "X86_V4 AVX512_ICL"
    assert off["numeric_env"]["blas"] == own["numeric_env"]["blas"]  # only the dispatch differs


def test_numeric_env_id_changes_with_the_openblas_kernel(tmp_path):
    own = provenance(tmp_path)
    kernels = {b["architecture"] for b in own["numeric_env"]["blas"]}
    other = "Haswell" if kernels != {"Haswell"} else "Sandybridge"
    forced = provenance(tmp_path, OPENBLAS_CORETYPE=other)
    assert {b["architecture"] for b in forced["numeric_env"]["blas"]} == {other}
    assert forced["numeric_env"]["openblas_coretype"] == other
    assert forced["numeric_env_id"] != own["numeric_env_id"]


TINY = ("planner=random", "trials=1", "budget=5", "scene.facets=300", "n_jobs=1")


def test_trial_records_name_the_numeric_environment_settings_and_packages(tmp_path):
    """Two real sweeps of one trial, the second without AVX-512 dispatch: each record carries the contract's
    keys, and the ids differ where the dispatch did."""
    ids = {}
    for label, env in (("own", {}), ("off", {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL"})):
        results = tmp_path / label
        done = run(["-m", "ipp.sweep", f"results_dir={results}", f"cache_dir={tmp_path / 'cache'}", *TINY],
                   cwd=tmp_path, env=env)
        assert done.returncode == 0, done.stderr[-3000:]
        (path,) = results.glob("*.parquet")
        meta = read_metadata(path)
        assert meta["not_settings"] == list(sweep.NOT_SETTINGS)
        assert set(meta["versions"]) == set(sweep.PACKAGES)
        assert "missing" not in meta["versions"].values()
        assert meta["numeric_env_id"] == records.numeric_env_id(meta["numeric_env"])
        assert meta["numeric_env_id"].endswith("|1 thread")  # the sweep's one BLAS thread per job
        ids[label] = meta["numeric_env_id"]
    assert ids["own"] != ids["off"]


def test_not_settings_is_the_hash_exclusions_and_the_seed():
    assert sweep.NOT_SETTINGS == (*sweep.HASH_EXCLUDED, "seed")


def test_packages_cover_every_third_party_import_of_ipp():
    """Audit: every third-party top-level module ipp imports is recorded by its distribution (those that
    cannot change a result are listed here as such)."""
    import ast
    from importlib import metadata

    modules = set()
    for path in (ROOT / "ipp").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_bytes())):
            if isinstance(node, ast.Import):
                modules |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and not node.level:
                modules.add(node.module.split(".")[0])
    third_party = modules - set(sys.stdlib_module_names) - {"ipp", "__future__"}
    distributions = metadata.packages_distributions()

    def canonical(name: str) -> str:
        return name.lower().replace("_", "-")

    recorded = {canonical(d) for m in third_party for d in distributions.get(m, [m])}
    cannot_change = {"gymnasium"}  # ipp.gym's spaces and registry: the mission's numbers never pass through it
    assert recorded and recorded - cannot_change <= set(sweep.PACKAGES), recorded - cannot_change - set(sweep.PACKAGES)
    for name in ("manifold3d", "potpourri3d", "robust-laplacian", "threadpoolctl", "rtree", "networkx"):
        assert name in sweep.PACKAGES


# -- the config hash covers input files ----------------------------------------------------------------------

def old_config_hash(cfg) -> str:
    """The hash as it was, naively: JSON of the recorded config without the excluded keys."""
    plain = sweep.recorded_config(cfg)
    plain.pop(sweep.INPUT_DIGESTS, None)
    for key in sweep.HASH_EXCLUDED:
        plain.pop(key, None)
    return hashlib.sha256(json.dumps(plain, sort_keys=True, default=str).encode()).hexdigest()


def test_the_hash_of_a_configuration_without_files_is_unchanged():
    """No file named: no digest added, the hash is the one existing results folders were written with."""
    for overrides in ((), ("planner=coverage", "prior=identity"), ("experiment=airliner",)):
        cfg = composed(*overrides)
        assert sweep.input_files(sweep.recorded_config(cfg)) == {}
        assert sweep.config_hash(cfg) == old_config_hash(cfg)


def test_input_files_are_every_path_setting_of_the_groups():
    """Every path-valued key of conf/ (grep: ``path:``) is found by the rule; folders (results_dir, cache_dir)
    are not inputs."""
    declared = {f"{file.parent.name}.{key}" for file in CONF.rglob("*.yaml") if "hydra" not in file.parts
                for key in re.findall(r"^\s*(\w*path):", file.read_text(), re.MULTILINE)}
    assert declared == {"scene.path", "field.path"}
    cfg = composed("scene=file", "scene.path=part.stl", "field=csv", "field.path=temps.csv")
    assert sweep.input_files(sweep.recorded_config(cfg)) == {"scene.path": "part.stl", "field.path": "temps.csv"}


def test_the_hash_follows_the_files_contents(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "temps.csv").write_text("x,y,z,value\n0,0,0,1\n")
    cfg = composed("field=csv", "field.path=temps.csv")
    before = sweep.config_hash(cfg)
    recorded = sweep.recorded_config(cfg)
    assert recorded[sweep.INPUT_DIGESTS] == {"field.path": hashlib.sha256(b"x,y,z,value\n0,0,0,1\n").hexdigest()}
    (tmp_path / "temps.csv").write_text("x,y,z,value\n0,0,0,2\n")
    assert sweep.config_hash(cfg) != before
    (tmp_path / "temps.csv").write_text("x,y,z,value\n0,0,0,1\n")
    assert sweep.config_hash(cfg) == before  # the contents, not the time of the edit


def part_files(folder: Path) -> tuple[Path, Path]:
    """A box part (mm) as STL and its nodal temperatures as CSV, as in tests/test_sweep.py."""
    part = trimesh.creation.box((6000.0, 4000.0, 5000.0))
    part.apply_translation([0, 0, 2500.0])
    part = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(part.vertices, part.faces, max_edge=1800.0))
    part.export(folder / "part.stl")
    nodes, _ = trimesh.remesh.subdivide_to_size(part.vertices, part.faces, max_edge=500.0)
    pd.DataFrame({"x": nodes[:, 0], "y": nodes[:, 1], "z": nodes[:, 2], "value": 20 + nodes[:, 2] / 100}).to_csv(
        folder / "temps.csv", index=False)
    return folder / "part.stl", folder / "temps.csv"


def test_editing_the_mesh_or_the_field_file_reruns_the_trials(tmp_path):
    """sweep, edit the CSV, sweep: the trial runs again (the old code reported it complete); the same for the
    STL; an unchanged rerun is complete. The records say which contents they read."""
    mesh, field = part_files(tmp_path)
    args = ["-m", "ipp.sweep", f"results_dir={tmp_path / 'results'}", f"cache_dir={tmp_path / 'cache'}",
            "scene=file", f"scene.path={mesh}", "scene.scale=0.001", "scene.unmapped_below=0.01", "field=csv",
            f"field.path={field}", "field.scale=0.001", "planner=random", "trials=1", "budget=10", "n_jobs=1"]

    def swept() -> str:
        done = run(args, cwd=tmp_path)
        assert done.returncode == 0, done.stderr[-3000:]
        return done.stdout

    assert "1 trials: 1 ran, 0 already complete" in swept()
    assert "1 trials: 0 ran, 1 already complete" in swept()
    table = pd.read_csv(field)
    table["value"] = 100 - table["value"]
    table.to_csv(field, index=False)
    assert "1 trials: 1 ran, 0 already complete" in swept()
    mesh.write_bytes(trimesh.load(mesh).apply_translation([0, 0, 1.0]).export(file_type="stl"))
    assert "1 trials: 1 ran, 0 already complete" in swept()
    digests = [read_metadata(p)["config"][sweep.INPUT_DIGESTS] for p in (tmp_path / "results").glob("*.parquet")]
    assert len(digests) == 3 and len({d["field.path"] for d in digests}) == 2
    assert len({d["scene.path"] for d in digests}) == 2
    assert {"scene.path": hashlib.sha256(mesh.read_bytes()).hexdigest(),
            "field.path": hashlib.sha256(field.read_bytes()).hexdigest()} in digests


# -- nothing written outside results_dir ---------------------------------------------------------------------

def hostile_configs(folder: Path) -> Path:
    """A config search path with group options whose names are not plain file names: ``sub/evil`` (a path
    separator) for scene, field, prior and planner, ``a..b`` for planner, and an experiment preset naming the
    experiment with a NUL (argv cannot carry one)."""
    for group, source in (("scene", "cylinder"), ("field", "heat"), ("prior", "identity"), ("planner", "random")):
        (folder / group / "sub").mkdir(parents=True)
        shutil.copy(CONF / group / f"{source}.yaml", folder / group / "sub" / "evil.yaml")
    shutil.copy(CONF / "planner" / "random.yaml", folder / "planner" / "a..b.yaml")
    (folder / "experiment").mkdir()
    (folder / "experiment" / "nul.yaml").write_text('# @package _global_\nexperiment_name: "a\\0b"\n')
    return folder


SLOW = pytest.mark.slow  # a process each (~5 s CPU): one case per part of a stem stays in the default run
HOSTILE = [("experiment_name", "experiment_name=../../evil", "'../../evil'"),
           pytest.param("experiment_name", "experiment_name=a/b", "'a/b'", marks=SLOW),
           pytest.param("experiment_name", "experiment_name=..", "'..'", marks=SLOW),
           pytest.param("experiment_name", "experiment_name=.hidden", "'.hidden'", marks=SLOW),
           pytest.param("experiment_name", "experiment=nul", r"'a\x00b'", marks=SLOW),
           ("scene", "scene=sub/evil", "'sub/evil'"),
           ("field", "field=sub/evil", "'sub/evil'"),
           ("prior", "prior=sub/evil", "'sub/evil'"),
           ("planner", "planner=sub/evil", "'sub/evil'"),
           pytest.param("planner", "planner=random,a..b", "'a..b'", marks=SLOW)]


def listing(folder: Path) -> set[str]:
    return {str(path.relative_to(folder)) for path in folder.rglob("*")}


@pytest.mark.parametrize(("key", "override", "shown"), HOSTILE)
def test_a_hostile_name_in_any_part_of_a_stem_is_refused_with_nothing_written(tmp_path, key, override, shown):
    search = hostile_configs(tmp_path / "search")
    before = listing(tmp_path)
    results = tmp_path / "a" / "b" / "results"  # "../../x" from here would still land under tmp_path
    done = run(["-m", "ipp.sweep", f"results_dir={results}", f"cache_dir={tmp_path / 'cache'}",
                f"hydra.searchpath=[file://{search}]", "trials=1", "budget=5", "scene.facets=300", override],
               cwd=tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {key}={shown}, expected a name of letters, digits"), lines
    assert "file names in results_dir" in lines[0]
    assert listing(tmp_path) == before  # nothing anywhere: no results_dir, no cache, no Hydra folder


def test_a_stem_part_is_checked_where_the_stem_is_made():
    """Not only the pre-flight: trial_stem itself refuses (a run_trial called from Python)."""
    cfg = composed("experiment_name=../x")
    with pytest.raises(ValueError, match=r"^experiment_name='\.\./x', expected a name"):
        sweep.trial_stem(cfg, "0" * 64)
    assert sweep.trial_stem(composed(), "abcdef0123" + "0" * 54).startswith("default-scene-field-prior-planner")


def test_git_sha_of_an_installed_copy_is_the_working_checkout_holding_that_code(tmp_path):
    """``pip install .`` copies the package out of its clone; the recipes run from the clone. The commit is the
    clone's HEAD when its ``ipp/`` is the installed code with no edit since HEAD, else "unknown"."""
    def copy(to: Path) -> None:
        shutil.copytree(ROOT / "ipp", to / "ipp", ignore=shutil.ignore_patterns("__pycache__"))

    site, clone, elsewhere = tmp_path / "site", tmp_path / "clone", tmp_path / "elsewhere"
    copy(site)
    copy(clone)
    elsewhere.mkdir()
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false"]
    subprocess.run(["git", "init", "-q", str(clone)], check=True)
    subprocess.run([*git, "-C", str(clone), "add", "ipp"], check=True)
    subprocess.run([*git, "-C", str(clone), "commit", "-q", "-m", "c"], check=True)
    head = subprocess.run(["git", "-C", str(clone), "rev-parse", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()

    def sha(cwd: Path) -> str:
        code = "from ipp import provenance; print(provenance.git_sha())"
        # -P: the installed copy, not the clone's ipp/ from the working folder (as the console script `ipp` runs)
        done = subprocess.run([sys.executable, "-P", "-c", code], cwd=cwd, capture_output=True, text=True, timeout=60,
                              env={**os.environ, "PYTHONPATH": str(site)})
        assert done.returncode == 0, done.stderr[-2000:]
        return done.stdout.strip()

    assert sha(clone) == head
    assert sha(elsewhere) == "unknown"  # no checkout here
    (clone / "ipp" / "ties.py").write_text((clone / "ipp" / "ties.py").read_text() + "\n# an edit\n")
    assert sha(clone) == "unknown"  # the checkout no longer holds the code that runs
