"""The recipes in experiments/ (shell) on a stand-in `ipp` command and `python` that log each call and exit with a
chosen code for the sweeps: a sweep with failed trials (1) still gets its figures and reports and makes the recipe
exit 1; bad input (2) stops the recipe before anything is drawn. The recipes call the `ipp` command only (`ipp sweep`,
`ipp figures`, ...: from any folder), besides the ablation's driver and `python -c` arithmetic."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
RECIPES = sorted(p.name for p in (REPO / "experiments").glob("*.sh") if p.name != "sweep.sh")

# analysis steps (`ipp figures|claims|beyond|ablation ...`) succeed; `python -c` (a recipe's arithmetic) runs for
# real; every other call (`ipp sweep`, the ablation driver `python experiments/ablation.py`) exits with $FAKE_CODE
FAKE_IPP = """#!/usr/bin/env bash
printf 'ipp %s\\n' "$*" >> "$FAKE_LOG"
[ "$1" = sweep ] && exit "$FAKE_CODE"
exit 0
"""
FAKE_PYTHON = """#!/usr/bin/env bash
[ "$1" = -c ] && exec "$REAL_PYTHON" "$@"
printf 'python %s\\n' "$*" >> "$FAKE_LOG"
exit "$FAKE_CODE"
"""


def is_analysis(call: str) -> bool:
    return call.startswith("ipp ") and not call.startswith("ipp sweep ")


def run_recipe(recipe, code, tmp_path):
    """Run experiments/RECIPE on tmp_path/out with the stand-ins; (exit code, the logged calls)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    for name, script in (("ipp", FAKE_IPP), ("python", FAKE_PYTHON)):
        (bin_dir / name).write_text(script)
        (bin_dir / name).chmod(0o755)
    log = tmp_path / f"calls-{code}.log"
    env = dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}", FAKE_LOG=str(log), FAKE_CODE=str(code),
               REAL_PYTHON=sys.executable)
    done = subprocess.run(["bash", str(REPO / "experiments" / recipe), str(tmp_path / "out")], env=env,
                          capture_output=True, text=True, timeout=60)
    calls = log.read_text().splitlines() if log.exists() else []
    return done.returncode, calls


def test_every_recipe_is_covered():
    assert {"fig4_planners.sh", "fig6_priors.sh", "fig8_airliner.sh", "paper.sh", "ablation.sh", "fleet.sh",
            "learn.sh", "large_mesh.sh", "rivals.sh"} <= set(RECIPES)


@pytest.mark.parametrize("recipe", RECIPES)
def test_failed_trials_are_still_drawn_and_the_recipe_exits_1(recipe, tmp_path):
    code, calls = run_recipe(recipe, 1, tmp_path)
    sweeps = [c for c in calls if not is_analysis(c)]
    drawn = [c for c in calls if is_analysis(c)]
    assert code == 1, calls
    assert sweeps and drawn, calls
    # the step after each sweep ran: the last call is an analysis step, not the failing sweep
    assert is_analysis(calls[-1]), calls


@pytest.mark.parametrize("recipe", RECIPES)
def test_bad_input_stops_the_recipe_before_anything_is_drawn(recipe, tmp_path):
    code, calls = run_recipe(recipe, 2, tmp_path)
    assert code == 2 and len(calls) == 1 and not is_analysis(calls[0]), calls


@pytest.mark.parametrize("recipe", RECIPES)
def test_a_clean_run_exits_0_with_the_same_steps_as_a_failed_one(recipe, tmp_path):
    clean_code, clean_calls = run_recipe(recipe, 0, tmp_path)
    _, failed_calls = run_recipe(recipe, 1, tmp_path)
    assert clean_code == 0 and clean_calls == failed_calls


@pytest.mark.parametrize("recipe", RECIPES)
def test_recipes_call_the_ipp_command_not_python_m(recipe, tmp_path):
    _, calls = run_recipe(recipe, 0, tmp_path)
    assert all(c.startswith("ipp ") or c.startswith(f"python {REPO / 'experiments'}/") for c in calls), calls
    assert any(c.startswith("ipp sweep ") for c in calls) or recipe == "ablation.sh", calls
