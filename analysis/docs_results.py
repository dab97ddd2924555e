"""Results pages that write themselves: ``ipp docs-results RESULTS_ROOT... [--out docs/results] [--readme README.md]``.

Every result folder under each RESULTS_ROOT (a folder holding trial Parquet files, as ``ipp sweep`` writes them;
RESULTS_ROOT itself when it is one) becomes one MyST page ``OUT/<name>.md``, ``<name>`` its path under its RESULTS_ROOT
with ``/`` as ``-`` (a RESULTS_ROOT that is a result folder: its own name). A page holds, all read from the folder
and nothing typed by hand:

- how the run was made, from the trials' metadata (:mod:`ipp.provenance`): the sweep's command, commit, code
  version, packages, machine, wall time (the trials' own and the sweep's span), numeric environment and cache state
  (cold: some cache entry was computed during the trial; warm: every look-up read one from disk), failed trials;
- the claims from ``_figures/claims.json`` (``ipp claims DIR --json DIR/_figures/claims.json``);
- the Fig. 4 tables (each planner comparison: one prior, several planners; each with a line on the run), the Fig. 6
  tables (one planner, several priors) and every summary table from ``_figures/summary.csv`` (``ipp figures DIR``),
  every mean ± CI cell by :func:`analysis.numbers.format_mean_ci`;
- the figures: each ``_figures/*.png`` copied to ``OUT/<name>/`` (one over :data:`MAX_FIGURE_BYTES` is downscaled).

An ablation's folder (``experiments/ablation.sh``) gets the page of :mod:`analysis.docs_ablation` instead.

``OUT/index.md`` lists the pages and every experiment of :data:`analysis.docs_index.EXPERIMENTS` with its pages
(commit, the sweep's span) or the command that makes it and "not yet generated on this code". With ``--readme`` the
README's headline Fig. 4 table, between :data:`FIG4_START` and :data:`FIG4_END`, is replaced by the headline page's
(:func:`headline_name`), and its experiments table, between :data:`analysis.docs_index.RUNS_START` and ``RUNS_END``,
by the index's.

Pages never pool code versions (a folder of several stops the command: one line, exit 2); configurations stay apart
as summary.csv keeps them (its groups include the settings label ``config``); trials of several numeric environments
or package versions, which a summary group does pool, get a warning at the top of the page, in its Fig. 4 table (so
in the README too) and on the index (:func:`analysis.docs_provenance.mixing_warnings`).

Nothing is half-written: every page, figure and the README are built in memory and checked first, then each file
is published with an atomic rename; pages this command wrote before whose folder is gone are removed.
"""

from __future__ import annotations

import io
import json
import os
import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from . import ablation, arms, bound, claims, cli, docs_ablation, docs_bench, load, stats
from .docs_dispatch import section as twin_section
from .docs_dispatch import twins
from .docs_index import FIG4_EXPERIMENT, GENERATED, RUNS_END, RUNS_START, index_page, runs_table, tokens
from .docs_provenance import mixing_warnings, provenance_lines, run_line
from .numbers import format_mean_ci, format_number, markdown_table
from .tables import _column, _fallback_cell  # one home for the summary's column labels and fallback cells

FIGURES = "_figures"
MAX_FIGURE_BYTES = 2_000_000
"""No tracked file is larger: a bigger PNG is downscaled until it fits."""
FIG4_START, FIG4_END = "<!-- results:fig4:start -->", "<!-- results:fig4:end -->"


class DocsError(cli.InputError):
    """A result folder cannot make a page (several code versions, stale or missing tables): one line, exit 2."""


@dataclass
class Folder:
    """One result folder as its page sees it: ``metas`` of its trial files, ``summary`` (summary.csv), ``claims``
    (claims.json), its ``figures`` (PNG paths), ``failed`` trials and ``unreadable`` trial files."""

    path: Path
    name: str
    metas: list[dict]
    summary: pd.DataFrame
    claims: list[dict]
    figures: list[Path]
    failed: list[dict] = field(default_factory=list)
    unreadable: list[str] = field(default_factory=list)
    ratios: pd.DataFrame | None = None  # _figures/bound_ratios.csv (ipp bound, then ipp figures), if any
    ablated: bool = False  # an ablation's folder: its page is analysis.docs_ablation's, from the trials alone


def result_folders(root: Path) -> list[Path]:
    """Folders under ``root`` (``root`` included) that hold trial files directly, sorted; a result folder inside
    another is refused (its trials would be counted twice). A root with neither trial files nor a benchmark file
    (:func:`analysis.docs_bench.bench_folders`) is refused."""
    if not root.is_dir():
        raise DocsError(f"RESULTS_ROOT {root}: not a folder, expected a folder of result folders (ipp sweep's)")
    found = sorted({path.parent for path in load.trial_files(root)})
    for inner in found:
        outer = [other for other in found if other != inner and other in inner.parents]
        if outer:
            raise DocsError(f"{inner}: a result folder inside another ({outer[0]}), expected them side by side")
    if not found and not docs_bench.bench_folders(root):
        raise DocsError(f"RESULTS_ROOT {root}: no trial files in it, expected the folder of an ipp sweep (or of "
                        "python -m ipp.bench)")
    return found


def page_name(folder: Path, root: Path) -> str:
    """``tank`` for RESULTS_ROOT/tank, ``a-b`` for RESULTS_ROOT/a/b; RESULTS_ROOT itself is named after itself."""
    relative = folder.relative_to(root).as_posix()
    return (relative if relative != "." else root.resolve().name).replace("/", "-")


def _newer_trials(output: Path, trials: Sequence[Path]) -> int:
    made = output.stat().st_mtime
    return sum(path.stat().st_mtime > made for path in trials)


def _fresh(output: Path, trials: Sequence[Path], command: str) -> None:
    if not output.is_file():
        raise DocsError(f"{output}: missing, expected it from `{command}`")
    newer = _newer_trials(output, trials)
    if newer:
        raise DocsError(f"{output} is older than {newer} trial file(s) of its folder: run `{command}` again")


def read_folder(path: Path, name: str) -> Folder:
    """The folder's metadata, tables and figures, checked: one code version, summary.csv and claims.json newer than
    every trial file, summary.csv's group sizes adding up to the trial files. An ablation's folder (its manifest)
    needs no tables: its page is computed from the trials."""
    trials = [trial for trial in load.trial_files(path) if trial.parent == path]
    metas, unreadable = [], []
    for trial in trials:
        try:
            metas.append(load.read_metadata(trial))
        except load.UNREADABLE as error:  # listed on the page, left out of every count there
            unreadable.append(f"{trial.name}: {error}")
    versions = Counter(meta.get("code_version") or "unrecorded" for meta in metas)
    if len(versions) > 1:
        listed = ", ".join(f"{version[:12]} ({count} trial{'s' * (count != 1)})"
                           for version, count in sorted(versions.items()))
        raise DocsError(f"{path}: trials of {len(versions)} code versions ({listed}), expected one per page: rerun "
                        "the sweep with rerun_stale=true or split the folder")
    if (path / ablation.MANIFEST).is_file():
        return Folder(path, name, metas, pd.DataFrame(), [], [], load.failed_trials(path), unreadable, ablated=True)
    figures = path / FIGURES
    _fresh(figures / "summary.csv", trials, f"ipp figures {path}")
    _fresh(figures / "claims.json", trials, f"ipp claims {path} --json {figures / 'claims.json'}")
    labels = ("config", "baseline", "baseline_config")  # text, "" when unset (read as NaN, an empty field)
    summary = pd.read_csv(figures / "summary.csv", keep_default_na=False, na_values=[""],
                          dtype=dict.fromkeys(labels, str))
    summary[list(labels)] = summary[list(labels)].fillna("")
    groups = summary[summary["baseline"] == ""].groupby(load.GROUP, sort=False)["n"].max()
    if int(groups.sum()) != len(metas):
        raise DocsError(f"{figures / 'summary.csv'}: its groups hold {int(groups.sum())} trials, the folder "
                        f"{len(metas)} readable trial files: run `ipp figures {path}` again")
    with open(figures / "claims.json") as handle:
        claimed = json.load(handle)
    ratios = None
    if (figures / bound.RATIOS_FILE).exists():
        _fresh(figures / bound.RATIOS_FILE, trials, f"ipp figures {path}")
        ratios = pd.read_csv(figures / bound.RATIOS_FILE, keep_default_na=False, na_values=[""],
                             dtype={"config": str}).fillna({"config": ""})
    return Folder(path, name, metas, summary, claimed, sorted(figures.glob("*.png")), load.failed_trials(path),
                  unreadable, ratios)


# -- tables -------------------------------------------------------------------------------------------------------


def _rank(column: str, value) -> tuple:
    """Rows in the paper's order: planners and priors by :func:`analysis.arms.rank`, anything else by value."""
    by = {"planner": "planner", "baseline": "planner", "prior": "prior"}.get(column)
    return arms.rank(str(value), by) if by else (0, 0, str(value))


def summary_block(part: pd.DataFrame, index: Sequence[str], diff: bool) -> list[str]:
    """One summary table: a row per group (or pair), a column per (metric, stat, t) as ``ipp figures``' summary.md
    names them, each cell ``format_mean_ci(mean, half)``; the group rows end with their fallbacks."""
    index = [c for c in index if c not in ("config", "baseline_config") or (part[c] != "").any()]
    part = part.assign(col=[_column(m, s, t, diff) for m, s, t in zip(part["metric"], part["stat"], part["t"],
                                                                      strict=True)])
    order = list(dict.fromkeys(part.sort_values(["metric", "stat", "t"], ascending=[False, False, True])["col"]))
    rows = []
    for key, group in part.groupby(index, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        cells = {row["col"]: format_mean_ci(row["mean"], row["half"]) for _, row in group.iterrows()}
        row = [*key, int(group["n"].max()), *(cells.get(col, "–") for col in order)]
        if not diff:
            first = group.iloc[0]
            row.append(_fallback_cell(float(first["fallbacks"]), float(first["fallback_trials"]),
                                      int(group["n"].max())))
        rows.append((tuple(_rank(c, v) for c, v in zip(index, key, strict=True)), row))
    head = [*index, "n", *order, *([] if diff else ["fallbacks"])]
    return markdown_table(head, [row for _, row in sorted(rows, key=lambda pair: pair[0])])


COMPARISONS = {"Fig. 4": ("planner", "prior"), "Fig. 6": ("prior", "planner")}
"""The paper's two comparisons: (what varies, what is fixed besides experiment, scene and field)."""


def comparison_blocks(summary: pd.DataFrame, name: str, figure: str) -> list[list[str]]:
    """The ``figure`` tables of a summary (:data:`COMPARISONS`): per (experiment, scene, field, fixed arm) holding
    several of the varied arm (planners for Fig. 4, priors for Fig. 6), a row per arm (and settings label) with
    Tr(P) and RMSE at each time and the fallbacks, after a caption line."""
    varied, fixed = COMPARISONS[figure]
    rows = summary[(summary["baseline"] == "") & (summary["stat"] == "value")]
    blocks = []
    for (experiment, scene, field_, arm), part in rows.groupby(["experiment", "scene", "field", fixed], sort=True):
        if part[varied].nunique() < 2:
            continue
        labelled = part.assign(**{varied: [v if not c else f"{v} [{c}]"
                                           for v, c in zip(part[varied], part["config"], strict=True)]})
        level = float(part["level"].iloc[0])
        caption = (f"{figure} · {experiment} · {scene} · field {field_} · {fixed} {arm}: mean ± {level:.0%} CI "
                   f"(Student t, n − 1 dof) per {varied}, from `{name}/{FIGURES}/summary.csv`; three significant "
                   "digits, the interval at the mean's decimal place.")
        blocks.append([caption, "", *summary_block(labelled.assign(config=""), [varied], diff=False)])
    return blocks


def claims_lines(claimed: list[dict]) -> list[str]:
    """The claims table (verdicts, then those that hold by construction) and the count line."""
    if not claimed:
        return ["No claim is testable on these records."]
    table = pd.DataFrame(claimed)
    head = ["verdict", "figure", "claim", "metric", "stat", "Δ (mean ± CI)", "n", "group"]

    def rows(part: pd.DataFrame) -> list[list]:
        return [[r["verdict"], r["figure"], r["claim"], stats.METRIC_LABELS.get(r["metric"], r["metric"]),
                 claims.stat_label(r["stat"], r["t"]), format_mean_ci(r["mean"], r["half"]), r["n"],
                 claims.group_label(r)] for _, r in part.iterrows()]

    apart = table["verdict"] == claims.BY_CONSTRUCTION
    text = markdown_table(head, rows(table[~apart]))
    if apart.any():
        text += ["", claims.CONSTRUCTION_HEAD, "", *markdown_table(head, rows(table[apart]))]
    return [*text, "", claims.footer(table)]


def bound_lines(folder: Folder) -> list[str]:
    """The bound's section (``ipp bound``): each planner group's Tr(P) / bound from bound_ratios.csv, with the
    caveat that the bound is relative to its candidate set; [] without one."""
    if folder.ratios is None or folder.ratios.empty:
        return []
    rows = [[r["prior"], r["planner"] + (f" [{r['config']}]" if r["config"] else ""), r["candidates"],
             f"{r['t']:g}", format_number(r["trace"]), format_number(r["bound"]), f"{r['ratio']:.3g}",
             format_number(r["greedy"])] for _, r in folder.ratios.iterrows()]
    return ["", "## Tr(P) / bound", "", f"The certified lower bound on Tr(P) after the n images the clock allows by "
            f"t, from the candidate set S (`ipp bound`; the summary's rows with planner `bound`), {bound.CAVEAT}. "
            "Tr(P) / bound is the mean over a group's trials of each trial's Tr(P) over its own bound; greedy from "
            f"S is achievable (not a bound). From `{folder.name}/{FIGURES}/{bound.RATIOS_FILE}`: a ratio shown, not "
            "a verdict.", "",
            *markdown_table(["prior", "planner", "S", "t [s]", "mean Tr(P)", "bound", "Tr(P) / bound",
                             "greedy from S"], rows)]


# -- figures, pages, index ----------------------------------------------------------------------------------------


def figure_bytes(path: Path) -> tuple[bytes, str]:
    """The PNG's bytes, downscaled (each side × 0.7 per step) while over :data:`MAX_FIGURE_BYTES`; and a note."""
    data = path.read_bytes()
    if len(data) <= MAX_FIGURE_BYTES:
        return data, ""
    from PIL import Image

    with Image.open(path) as image:
        width, height, scale = image.width, image.height, 1.0
        while len(data) > MAX_FIGURE_BYTES:
            scale *= 0.7
            buffer = io.BytesIO()
            image.resize((max(1, round(width * scale)), max(1, round(height * scale)))).save(buffer, "PNG")
            data = buffer.getvalue()
    return data, f" (downscaled from {width}×{height} px: the file was over {MAX_FIGURE_BYTES // 10**6} MB)"


def run_lines(folder: Folder) -> list[str]:
    """The trials, failed and unreadable files of a folder, then :func:`analysis.docs_provenance.provenance_lines`."""
    lines = [f"- **Trials**: {len(folder.metas)} trial files in `{folder.name}`"
             + (f"; {len(folder.failed)} failed (in `_failed/`, not in the tables)" if folder.failed else "")
             + (f"; {len(folder.unreadable)} unreadable" if folder.unreadable else ""),
             *provenance_lines(folder.metas)]
    lines += [f"- **Failed**: `{f['stem']}`: {f.get('error', 'no error recorded')}" for f in folder.failed]
    return lines + [f"- **Unreadable**: {text}" for text in folder.unreadable]


def page(folder: Folder, others: Sequence[Folder] = ()) -> tuple[str, dict[str, bytes]]:
    """A folder's page and its figures ``{file name: PNG bytes}``; ``others``: its twins under other numeric
    environments (:mod:`analysis.docs_dispatch`), each compared with it in a section."""
    if folder.ablated:
        return docs_ablation.page(folder, run_lines(folder)), {}
    experiments = ", ".join(sorted(folder.summary["experiment"].astype(str).unique()))
    scenes = ", ".join(sorted(folder.summary["scene"].astype(str).unique()))
    text = [GENERATED, "", f"# {folder.name}: {experiments} on {scenes}", "",
            f"Generated from the result folder `{folder.name}` by `ipp docs-results`; regenerate, never edit.", "",
            *(["```{warning}", *mixing_warnings(folder.metas), "```", ""] if mixing_warnings(folder.metas) else []),
            "## How it was made", "", *run_lines(folder), "", "## Claims", "", *claims_lines(folder.claims)]
    after = [run_line(folder.metas, folder.name), *(f"**Warning**: {line}" for line in mixing_warnings(folder.metas))]
    for block in comparison_blocks(folder.summary, folder.name, "Fig. 4"):  # the README shows one: marked
        text += ["", "## Fig. 4 table", "", FIG4_START, *block, "", *after, FIG4_END]
    for block in comparison_blocks(folder.summary, folder.name, "Fig. 6"):
        text += ["", "## Fig. 6 table", "", *block]
    level = float(folder.summary["level"].iloc[0])
    text += ["", "## Summary", "", f"Mean ± {level:.0%} CI (Student t, n − 1 dof) from `{FIGURES}/summary.csv`; area ="
             " time-average over [0, T] / value at t = 0; paired rows: per-trial planner − baseline (< 0: planner "
             "lower)."]
    is_diff = folder.summary["baseline"] != ""
    for (experiment, scene), part in folder.summary.groupby(["experiment", "scene"], sort=True):
        diff = is_diff[part.index]
        text += ["", f"### {experiment} · {scene}", "",
                 *summary_block(part[~diff], ["field", "prior", "planner", "config"], diff=False)]
        if diff.any():
            text += ["", *summary_block(part[diff], ["field", "prior", "planner", "config", "baseline",
                                                     "baseline_config"], diff=True)]
    text += bound_lines(folder)
    for twin in others:
        text += twin_section(folder, twin)
    figures = {}
    if folder.figures:
        text += ["", "## Figures"]
    for path in folder.figures:
        figures[path.name], note = figure_bytes(path)
        text += ["", f"![{path.stem}]({folder.name}/{path.name})", "", f"`{path.stem}`{note}"]
    return "\n".join(text) + "\n", figures


def between(text: str, where: str, markers: tuple[str, str] = (FIG4_START, FIG4_END)) -> list[str]:
    """The lines between the two ``markers`` lines in ``text`` (one pair expected, in order)."""
    lines, (first, last) = text.splitlines(), markers
    if lines.count(first) != 1 or lines.count(last) != 1 or lines.index(first) > lines.index(last):
        raise DocsError(f"{where}: expected one {first} line and one {last} line after it")
    return lines[lines.index(first) + 1:lines.index(last)]


def fig4_block(text: str, where: str) -> list[str]:
    """The lines between :data:`FIG4_START` and :data:`FIG4_END` in ``text`` (one pair expected)."""
    return between(text, where)


def replaced(text: str, body: list[str], where: str, markers: tuple[str, str] = (FIG4_START, FIG4_END)) -> str:
    """``text`` with the lines between its ``markers`` replaced by ``body``."""
    between(text, where, markers)  # checks the markers
    lines = text.splitlines()
    start, end = lines.index(markers[0]), lines.index(markers[1])
    return "\n".join([*lines[:start + 1], *body, *lines[end:]]) + ("\n" if text.endswith("\n") else "")


def readme_with(readme: str, block: list[str], link: str, where: str, runs: list[str] | None = None) -> str:
    """``readme`` with the lines between its fig4 markers replaced by ``block`` and a line linking the page, and,
    if it has the :data:`RUNS_START` / :data:`RUNS_END` markers, the experiments table ``runs`` between them."""
    body = [*block, "", f"Generated by `ipp docs-results`; the run, its command and provenance: [{link}]({link})."]
    text = replaced(readme, body, where)
    if runs is not None and RUNS_START in text.splitlines():
        text = replaced(text, runs, where, (RUNS_START, RUNS_END))
    return text


# -- the command --------------------------------------------------------------------------------------------------


def headline_name(folders: Sequence[Folder], pages: dict[str, str], headline: str | None) -> str:
    """The page whose Fig. 4 table the README shows: ``headline`` when given, else among the pages of exactly one
    Fig. 4 table the one holding the Fig. 4 experiment (:data:`FIG4_EXPERIMENT`), else the only one."""
    single = [name for name, text in pages.items() if text.count(FIG4_START) == 1]
    if headline is None:
        wanted = set(FIG4_EXPERIMENT[2])
        preferred = [f.name for f in folders if f.name in single and any(wanted & tokens(m) for m in f.metas)]
        headline = next(iter(c for c in (preferred, single) if len(c) == 1), [None])[0]
    if headline not in single:
        raise DocsError(f"--headline {headline or '(none given)'}: expected the page of one Fig. 4 table, one of "
                        f"{', '.join(single) or 'none here (no folder compares planners)'}")
    return headline


def all_folders(roots: Sequence[Path]) -> tuple[list[Folder], list[docs_bench.Bench]]:
    """The result folders and benchmark folders under every RESULTS_ROOT, read and checked (:func:`read_folder`,
    :func:`analysis.docs_bench.read_bench`); two of one page name are refused."""
    named = [(path, page_name(path, root)) for root in roots for path in result_folders(root)]
    benched = [(path, page_name(path, root)) for root in roots for path in docs_bench.bench_folders(root)]
    names = Counter(name for _, name in [*named, *benched])
    twice = sorted(name for name, count in names.items() if count > 1)
    if twice:
        paths = ", ".join(str(p) for p, n in [*named, *benched] if n == twice[0])
        raise DocsError(f"page name {twice[0]} twice: {paths}, expected one result or benchmark folder per name "
                        "(pass RESULTS_ROOTs whose folders differ by name)")
    try:
        benches = [docs_bench.read_bench(path, name) for path, name in benched]
    except docs_bench.BenchError as error:
        raise DocsError(str(error)) from None
    return [read_folder(path, name) for path, name in named], benches


def build(roots: Sequence[Path], out: Path, readme: Path | None, headline: str | None) -> dict[Path, bytes]:
    """Every file the command writes, ``{path: bytes}``, built and checked before any is written."""
    folders, benches = all_folders(roots)
    files: dict[Path, bytes] = {out / "index.md": index_page(folders, benches).encode()}
    for bench in benches:
        try:
            files[out / f"{bench.name}.md"] = docs_bench.bench_page(bench, GENERATED).encode()
        except docs_bench.BenchError as error:
            raise DocsError(str(error)) from None
    pages, twinned = {}, twins(folders)
    for folder in folders:
        text, figures = page(folder, twinned.get(folder.name, ()))
        pages[folder.name] = text
        files[out / f"{folder.name}.md"] = text.encode()
        files.update({out / folder.name / name: data for name, data in figures.items()})
    if readme is not None:
        name = headline_name(folders, pages, headline)
        if not readme.is_file():
            raise DocsError(f"--readme {readme}: not a file, expected the README with the fig4 markers")
        link = Path(os.path.relpath(out / f"{name}.md", readme.resolve().parent)).as_posix()
        pages_link = Path(os.path.relpath(out, readme.resolve().parent)).as_posix() + "/"
        files[readme] = readme_with(readme.read_text(), fig4_block(pages[name], name), link, str(readme),
                                    runs_table(folders, pages_link, benches)).encode()
    return files


def stale_pages(out: Path, files: dict[Path, bytes]) -> list[Path]:
    """Pages in ``out`` that this command wrote before (:data:`GENERATED`) and would not write now."""
    return [path for path in sorted(out.glob("*.md")) if path not in files
            and path.read_text(errors="replace").startswith(GENERATED)]


def parse_args(argv: Sequence[str] | None):
    p = cli.Parser(prog=cli.prog("docs_results"), description=__doc__.splitlines()[0])
    p.add_argument("results_root", type=Path, nargs="+", help="a folder of result folders (or one result folder); "
                                                               "several: the pages of all")
    p.add_argument("--out", type=Path, default=Path("docs/results"), help="pages folder (default docs/results)")
    p.add_argument("--readme", type=Path, default=None, help="also rewrite this README's Fig. 4 table")
    p.add_argument("--headline", default=None, help="the page whose Fig. 4 table the README shows (default: the "
                                                    "one page with one)")
    return p.parse_args(argv)


@cli.command
def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point: 0 when every page was written, 2 with one ``error:`` line on bad input (nothing written)."""
    args = parse_args(argv)
    files = build(args.results_root, args.out, args.readme, args.headline)
    stale = stale_pages(args.out, files)
    for path, data in files.items():
        cli.write_atomic_bytes(path, data)
    for path in stale:  # a page whose folder is gone, and its figures
        for figure in sorted((path.parent / path.stem).glob("*.png")):
            figure.unlink()
        path.unlink()
    print(f"wrote {len(files)} files under {args.out}" + (f" and {args.readme}" if args.readme else "")
          + (f"; removed {len(stale)} stale pages" if stale else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
