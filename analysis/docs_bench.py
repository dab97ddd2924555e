"""Benchmark pages of ``ipp docs-results``: a folder holding the files of ``python -m ipp.bench --out DIR``
(``bench.json``, with ``--full`` its scale curve; ``offline.json``; ``geodesics.json``) becomes a page with how each
run was made (the file's ``run`` record: :func:`ipp.bench.cli.run_record`) and the tables the run printed (its
``printed`` record: :func:`ipp.bench.cli.shown`), so no timing is typed by hand.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from .docs_provenance import duration_text, inline_code, machine_load, machine_text

RUN_KEY, PRINTED_KEY = "run", "printed"  # ipp.bench.cli's keys (analysis reads the files; it never imports ipp)
TITLES = {"quick": "Benchmarks (ipp bench)", "scale": "Scale curve (ipp bench --full)",
          "offline": "The global planner's whole-mission plan (ipp bench --offline)",
          "geodesics": "Geodesic errors of the heat method (ipp bench --geodesics)"}
"""The sections a benchmark file's ``printed`` record holds, and their titles on the page."""


FILES = ("bench.json", "offline.json", "geodesics.json")
"""What ``python -m ipp.bench`` writes into its ``--out`` folder (plain, ``--offline``, ``--geodesics``)."""


class BenchError(ValueError):
    """A benchmark folder cannot make a page: one line, exit 2 (``ipp docs-results`` reports it)."""


@dataclass
class Bench:
    """One benchmark folder as its page sees it: the page ``name`` and each benchmark file's parsed content."""

    path: Path
    name: str
    files: dict[str, dict]

    @property
    def tokens(self) -> set[str]:
        """``bench.json:scale``, ...: what :data:`analysis.docs_index.EXPERIMENTS` recognises a benchmark by."""
        return {f"{file}:{key}" for file, data in self.files.items() for key in data}


def bench_folders(root: Path) -> list[Path]:
    """Folders under ``root`` (``root`` included) that hold a benchmark file (:data:`FILES`), sorted."""
    if not root.is_dir():
        return []
    return sorted({path.parent for file in FILES for path in root.rglob(file) if path.parent.name != "_figures"})


def read_bench(path: Path, name: str) -> Bench:
    """The folder's benchmark files, checked: valid JSON with the run record every ``ipp bench`` run now writes."""
    files = {}
    for file in FILES:
        if not (path / file).is_file():
            continue
        try:
            data = json.loads((path / file).read_text())
        except json.JSONDecodeError as error:
            raise BenchError(f"{path / file}: not JSON ({error}), expected a file python -m ipp.bench wrote") from None
        if not isinstance(data, dict) or not all(isinstance(data.get(k), dict) for k in (RUN_KEY, PRINTED_KEY)):
            raise BenchError(f"{path / file}: no '{RUN_KEY}' or '{PRINTED_KEY}' record (written before benchmarks "
                             "recorded how they were made), expected a file of python -m ipp.bench at this code: "
                             "run it again")
        files[file] = data
    return Bench(path, name, files)


def printed(bench: Bench) -> list[tuple[str, str, str]]:
    """The tables the benchmark printed, as its files record them: (file, title, text) per section."""
    return [(file, TITLES.get(section, section), text) for file, data in bench.files.items()
            for section, text in data[PRINTED_KEY].items()]


RUNS = "the run's start and end"  # when its load was recorded


def _start(started: str | None) -> str:
    """``2026-12-25 05:34 UTC`` of the recorded ISO start, or that it was not recorded."""
    try:
        return f"{datetime.fromisoformat(started):%Y-%m-%d %H:%M} UTC"
    except (TypeError, ValueError):  # None, or not ISO
        return "an unrecorded start"


def run_lines(run: dict) -> list[str]:
    """The "How it was made" list of one benchmark file, from its run record."""
    packages = ", ".join(f"{name} {version}" for name, version in sorted((run.get("versions") or {}).items()))
    wall = run.get("wall_s")
    return [f"- **Command**: {inline_code(run.get('command') or 'not recorded')}",
            f"- **Commit**: {inline_code(run.get('git_sha') or 'unknown')}",
            f"- **Code version**: {inline_code(run.get('code_version') or 'unrecorded')} (hash of the ipp package's "
            "source)",
            f"- **Machine**: {machine_text(run.get('machine'))}",
            f"- **Wall time**: {duration_text(float(wall))} from {_start(run.get('started_utc'))}"
            if isinstance(wall, int | float) else "- **Wall time**: not recorded",
            f"- **Machine load**: {machine_load([run], RUNS)}",
            f"- **Numeric environment**: {inline_code(run.get('numeric_env_id') or 'unrecorded')}",
            f"- **Packages**: {packages or 'not recorded'}"]


def bench_page(bench: Bench, generated: str) -> str:
    """The page: per benchmark file how it was made, then each of its printed sections in a text block."""
    sections = printed(bench)
    if not sections:
        raise BenchError(f"{bench.path}: no benchmark table in {', '.join(bench.files) or 'it'}, expected the files "
                         "of python -m ipp.bench")
    text = [generated, "", f"# {bench.name}: benchmarks", "",
            f"Generated from the benchmark files of `{bench.name}` by `ipp docs-results`: the tables are re-printed "
            "from the files by the code that printed them; regenerate, never edit."]
    for file in bench.files:
        text += ["", f"## {file}: how it was made", "", *run_lines(bench.files[file][RUN_KEY])]
        for _, title, body in (s for s in sections if s[0] == file):
            text += ["", f"### {title}", "", "```text", body, "```"]
    return "\n".join(text) + "\n"
