"""Packaging: every importable folder is a listed package (no setuptools "Package would be ignored"), the Hydra
configs ship as package data, and analysis/ installs as ``ipp_analysis`` (a name no user module clashes with) while
it stays ``analysis`` at the repository root — so its imports are relative.

References: the source tree itself (folders, files) and the built wheel's file list.
"""

import ast
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CODE = ("ipp", "hydra_plugins")  # the trees that ship under their own names (analysis/ ships as ipp_analysis)


def setuptools_config() -> dict:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    return tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]


def importable_folders() -> set[str]:
    """Dotted names of the folders under CODE that hold a .py or .yaml file (Python imports such a folder as a
    namespace package even without __init__.py)."""
    out = set()
    for root in CODE:
        for folder in [REPO / root, *(p for p in (REPO / root).rglob("*") if p.is_dir())]:
            if "__pycache__" in folder.parts or folder.name.startswith("."):
                continue
            if any(f.suffix in (".py", ".yaml") for f in folder.iterdir() if f.is_file()):
                out.add(".".join(folder.relative_to(REPO).parts))
    return out


def test_every_importable_folder_is_a_listed_package():
    config = setuptools_config()
    listed = set(config["packages"])
    assert listed - {"ipp_analysis"} == importable_folders()
    assert config["package-dir"] == {"ipp_analysis": "analysis"} and "ipp_analysis" in listed
    assert "*.yaml" in config["package-data"]["*"]


def test_analysis_imports_itself_relatively():
    """From the repository root it is `analysis`, installed it is `ipp_analysis`: an absolute `analysis` import would
    load a second copy (or a user's own `analysis`)."""
    absolute = []
    for path in sorted((REPO / "analysis").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
            absolute += [f"{path.name}: {n}" for n in names if n == "analysis" or n.startswith("analysis.")]
    assert absolute == []


def test_ipp_analysis_imports_from_any_folder(tmp_path):
    """Installed (`pip install -e .` or a wheel), the analysis is importable outside the repository, and a user's own
    `analysis` module in the working folder does not shadow it."""
    (tmp_path / "analysis.py").write_text("raise SystemExit('the user module was imported')\n")
    code = ("import ipp_analysis.claims, ipp_analysis.figures, ipp_analysis.report, ipp_analysis.view, "
            "ipp_analysis.ablation, ipp_analysis.beyond, ipp_analysis.dispatch; print(ipp_analysis.claims.__file__)")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr + "\n(pip install -e . --no-deps installs ipp_analysis)"
    assert proc.stdout.strip().endswith("claims.py")


@pytest.mark.slow
def test_wheel_holds_ipp_analysis_and_every_config_without_packaging_warnings(tmp_path):
    """`pip wheel` from a copy of the tree (an in-tree build would write build/ into the shared checkout)."""
    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".git", "results", "__pycache__", "build", "*.egg-info",
                                                             ".pytest_cache", ".ruff_cache"))
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "-w", str(tmp_path / "whl"), "--no-deps",
                           "-v"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "would be ignored" not in proc.stdout + proc.stderr
    (wheel,) = (tmp_path / "whl").glob("ipp-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"ipp_analysis/{p.name}" for p in (REPO / "analysis").glob("*.py")}
    expected |= {f"ipp_analysis/{p.name}" for p in (REPO / "analysis").glob("*.css")}  # the report's stylesheet
    expected |= {str(p.relative_to(REPO)) for p in (REPO / "ipp" / "conf").rglob("*.yaml")}
    assert expected <= names and not any(n.startswith("analysis/") for n in names)
