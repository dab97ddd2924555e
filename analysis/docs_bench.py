"""Benchmark pages of ``ipp docs-results``: a folder holding ``bench.json`` (``python -m ipp.bench --out DIR``,
with ``--full`` its scale curve) becomes a page with how the run was made (the file's ``run`` record:
:func:`ipp.bench.cli.run_record`) and the tables the benchmark printed, re-printed from the file by the same code
(:func:`ipp.bench.quick.report`, :func:`ipp.bench.scale_report.report_scale`), so no timing is typed by hand.
"""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import dataclass
from pathlib import Path

from .docs_provenance import _code, _duration, _machine, machine_load

FILE = "bench.json"
RUN_KEY = "run"  # ipp.bench.cli.RUN_KEY (analysis reads the file, and imports ipp only to re-print it)


class BenchError(ValueError):
    """A benchmark folder cannot make a page: one line, exit 2 (``ipp docs-results`` reports it)."""


@dataclass
class Bench:
    """One benchmark folder as its page sees it: the page ``name`` and the parsed ``bench.json``."""

    path: Path
    name: str
    data: dict

    @property
    def run(self) -> dict:
        return self.data[RUN_KEY]


def bench_folders(root: Path) -> list[Path]:
    """Folders under ``root`` (``root`` included) that hold a ``bench.json``, sorted."""
    return sorted({path.parent for path in root.rglob(FILE)}) if root.is_dir() else []


def read_bench(path: Path, name: str) -> Bench:
    """``path/bench.json``, checked: valid JSON with the run record every ``ipp bench`` run now writes."""
    try:
        data = json.loads((path / FILE).read_text())
    except json.JSONDecodeError as error:
        raise BenchError(f"{path / FILE}: not JSON ({error}), expected the file python -m ipp.bench wrote") from None
    if not isinstance(data, dict) or not isinstance(data.get(RUN_KEY), dict):
        raise BenchError(f"{path / FILE}: no '{RUN_KEY}' record (written before benchmarks recorded how they were "
                         "made), expected a file of python -m ipp.bench at this code: run it again")
    return Bench(path, name, data)


def printed(data: dict) -> dict[str, str]:
    """The benchmark's tables as it printed them, by section: ``quick`` and/or ``scale``."""
    from ipp.bench.quick import report
    from ipp.bench.scale_report import report_scale

    sections = {}
    for section, keys, show in (("quick", ("foundation", "sensing", "objective"), report),
                                ("scale", ("scale",), lambda d: report_scale(d["scale"]))):
        if all(k in data for k in keys):
            with contextlib.redirect_stdout(io.StringIO()) as out:
                show(data)
            sections[section] = out.getvalue().rstrip("\n")
    return sections


def run_lines(run: dict) -> list[str]:
    """The "How it was made" list of a benchmark page, from its run record."""
    packages = ", ".join(f"{name} {version}" for name, version in sorted((run.get("versions") or {}).items()))
    return [f"- **Command**: {_code(run.get('command') or 'not recorded')}",
            f"- **Commit**: {_code(run.get('git_sha') or 'unknown')}",
            f"- **Code version**: {_code(run.get('code_version') or 'unrecorded')} (hash of the ipp package's source)",
            f"- **Machine**: {_machine(run.get('machine'))}",
            f"- **Wall time**: {_duration(float(run['wall_s']))} from {run.get('started_utc', '?')} UTC"
            if isinstance(run.get("wall_s"), int | float) else "- **Wall time**: not recorded",
            f"- **Machine load**: {machine_load([run])}",
            f"- **Numeric environment**: {_code(run.get('numeric_env_id') or 'unrecorded')}",
            f"- **Packages**: {packages or 'not recorded'}"]


def bench_page(bench: Bench, generated: str) -> str:
    """The page: how it was made, then each printed section in a text block."""
    titles = {"quick": "Benchmarks (ipp bench)", "scale": "Scale curve (ipp bench --full)"}
    sections = printed(bench.data)
    if not sections:
        raise BenchError(f"{bench.path / FILE}: neither quick benchmarks nor a scale curve in it, expected the file "
                         "of python -m ipp.bench [--full]")
    text = [generated, "", f"# {bench.name}: benchmarks", "",
            f"Generated from `{bench.name}/{FILE}` by `ipp docs-results`: the tables are re-printed from the file by "
            "the code that printed them; regenerate, never edit.", "", "## How it was made", "", *run_lines(bench.run)]
    for section, body in sections.items():
        text += ["", f"## {titles[section]}", "", "```text", body, "```"]
    return "\n".join(text) + "\n"
