"""One sweep under two numeric environments, on the docs' results pages (issue 24 item 1).

``ipp docs-results`` pages each result folder on its own; two of its folders are **twins** when they hold the same
trial files (the same names: experiment, scene, field, prior, planner, seed, trial and config hash) made by one code
version under two numeric environments (``numeric_env_id``: numpy's SIMD dispatch, the BLAS kernel, threads), as
``NPY_DISABLE_CPU_FEATURES=...`` or ``OPENBLAS_CORETYPE=...`` make them. Each twin's page then gets a section
comparing it with the other: per (prior, planner), the trials that made identical decisions and the paired mean
difference of Tr(P) and RMSE at the summary's times with its 95 % CI (:func:`analysis.dispatch.compare`), and every
claim whose verdict differs between the two. Nothing here is typed: it is computed from the two folders.
"""

from __future__ import annotations

from collections.abc import Sequence

from . import cli, dispatch, load
from .numbers import format_mean_ci, markdown_table

CLAIM_KEY = ("figure", "claim", "metric", "stat", "t", "experiment", "scene", "field", "prior", "planner", "config",
             "baseline", "baseline_config")
"""What names a claim across two folders of one sweep (claims.json's fields; its numbers are what may differ)."""


def _stems(folder) -> frozenset[str]:
    return frozenset(path.name for path in load.trial_files(folder.path) if path.parent == folder.path)


def _one(metas: Sequence[dict], key: str) -> str | None:
    values = {str(meta.get(key)) for meta in metas}
    return values.pop() if len(values) == 1 else None


def twins(folders: Sequence) -> dict[str, list]:
    """``{page name: [its twins]}`` over ``folders`` (:class:`analysis.docs_results.Folder`), for every folder that
    has one: same trial file names and one code version, another single numeric environment."""
    keyed = [(f, _stems(f), _one(f.metas, "code_version"), _one(f.metas, "numeric_env_id")) for f in folders]
    found: dict[str, list] = {}
    for folder, stems, code, env in keyed:
        found[folder.name] = [other for other, o_stems, o_code, o_env in keyed
                              if other is not folder and o_stems == stems and code is not None and o_code == code
                              and env is not None and o_env is not None and o_env != env]
    return {name: others for name, others in found.items() if others}


def _times(folder) -> list[float]:
    summary = folder.summary
    return sorted(float(t) for t in summary.loc[summary["stat"] == "value", "t"].unique())


def verdict_changes(a: Sequence[dict], b: Sequence[dict]) -> tuple[int, list[str]]:
    """(claims in both, a line for each whose verdict differs or that only one folder makes)."""
    index_a = {tuple(str(c.get(k)) for k in CLAIM_KEY): c for c in a}
    index_b = {tuple(str(c.get(k)) for k in CLAIM_KEY): c for c in b}
    lines = []
    for key in sorted(set(index_a) | set(index_b)):
        va, vb = (index.get(key, {}).get("verdict", "absent") for index in (index_a, index_b))
        if va != vb:
            name = index_a.get(key) or index_b[key]
            lines.append(f"{name['figure']} {name['claim']} ({name['metric']} {name['stat']} @{float(name['t']):g} s):"
                         f" {va} here, {vb} there")
    return len(set(index_a) & set(index_b)), lines


def _cell(row) -> str:
    """A paired difference by the number rule, or ``round-off`` when it and its interval are within
    :data:`analysis.dispatch.ROUND_OFF` of the value (fixed-point digits of 1e-13 say nothing)."""
    floor = dispatch.ROUND_OFF * row["level"]
    if abs(row["mean"]) <= floor and not row["half"] > floor:
        return "round-off"
    return format_mean_ci(row["mean"], row["half"]) + ("" if row["zero_inside"] else " **≠ 0**")


def section(folder, twin) -> list[str]:
    """The page lines comparing ``folder`` (A) with its ``twin`` (B)."""
    times = _times(folder)
    try:
        table, provenance = dispatch.compare(folder.path, twin.path, times)
    except ValueError as error:  # a folder holding one trial key twice: one line, exit 2, nothing written
        raise cli.InputError(f"twin pages {folder.name} and {twin.name}: {error}") from None
    head = ["prior", "planner", "setting", "identical decisions", "largest rel. diff (identical)"]
    head += [f"{label} A − B @{t:g} s" for label in ("Tr(P)", "RMSE") for t in times]
    rows = []
    for (prior, planner, setting), group in table.groupby(["prior", "planner", "setting"], sort=True):
        first = group.iloc[0]
        cells = [prior, planner, setting or "", f"{first.identical} of {first.n}",
                 "—" if first.identical == 0 else f"{first.max_rel_diff:.1e}"]
        for metric in ("trace", "rmse"):
            for t in times:
                row = group[(group.metric == metric) & (group.t == t)].iloc[0]
                cells.append(_cell(row))
        rows.append(cells)
    if not any(row[2] for row in rows):  # one setting per planner: no column for it
        head, rows = [h for i, h in enumerate(head) if i != 2], [[c for i, c in enumerate(r) if i != 2] for r in rows]
    shared, changed = verdict_changes(folder.claims, twin.claims)
    verdicts = (f"All {shared} claims made by both have the same verdict." if not changed else
                f"**{len(changed)} of {shared + len(changed)} claims differ in verdict:**")
    return ["", "## Under another numeric environment", "",
            f"The same trials were run by the same code under numeric environment `{provenance['B'][1]}` "
            f"([{twin.name}]({twin.name}.md)); this page's is `{provenance['A'][1]}`. Paired by seed and trial "
            f"(`ipp dispatch {folder.name} {twin.name}`, A = this page): identical decisions = the same image times, "
            "poses within 1e-9 and planner notes; A − B is the paired mean difference with its 95 % Student-t CI, "
            "**≠ 0** where the interval excludes 0, round-off where both are within 1e-9 of the value.", "",
            *markdown_table(head, rows), "", verdicts,
            *(f"- {line}" for line in changed)]
