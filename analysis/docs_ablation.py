"""The ablation's results page (``ipp docs-results``): a result folder holding the ablation's manifest
(:data:`analysis.ablation.MANIFEST`, written by ``experiments/ablation.sh``) becomes a page of its own, computed from
the trials like every page and never typed: how it was made, the verdicts each switch changes, the ablation table
(:func:`analysis.ablation.table`: every pair of planners under every configuration) and each switch's own effect on
each planner (:func:`analysis.ablation.effects`: switched − base per trial), which says for example how much of
ipp's lead over coverage comes from flying the better of the greedy and the CMA-ES plan.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import pandas as pd

from . import ablation, load
from .docs_index import GENERATED

LEVEL = 0.95


def changed_lines(rows: pd.DataFrame) -> list[str]:
    """One line per configuration and pair of planners with a verdict that differs from the base's."""
    lines = []
    for (label, planner, baseline), part in rows[rows["changed"]].groupby(["label", "planner", "baseline"],
                                                                          sort=False):
        cells = [f"{ablation.column(r.metric, r.t).removeprefix('Δ')} "
                 f"{ablation.MARKS[int(r.base_direction)]} → {ablation.MARKS[int(r.direction)]}"
                 for r in part.itertuples()]
        lines.append(f"- `{label}`, {planner} − {baseline}: {'; '.join(cells)}")
    return lines or ["- none: every verdict of every configuration is its base's"]


def page(folder, run_lines: Sequence[str]) -> str:
    """The page of an ablation folder (:class:`analysis.docs_results.Folder`; ``run_lines``: how it was made)."""
    records, metadata = load.load_results(folder.path), load.load_metadata(folder.path)
    switches = ablation.read_manifest(folder.path)
    rows, notes = ablation.table(records, metadata, switches, level=LEVEL)
    effects = ablation.effects(records, metadata, switches, level=LEVEL)
    n = "/".join(map(str, sorted(set(rows["n"]))))
    extra = json.loads((folder.path / ablation.MANIFEST).read_text()).get("extra", [])  # read_manifest checked it
    text = [GENERATED, "", f"# {folder.name}: the ablation of every paper/authors difference", "",
            f"Generated from the result folder `{folder.name}` by `ipp docs-results`; regenerate, never edit.", "",
            f"The two bases (`protocol=authors`, `protocol=paper`) and, from each, every one of the {len(switches)} "
            "switches of `ipp.protocol.switches()` set to the other protocol's value, one at a time "
            f"(`experiments/ablation.sh RESULTS_DIR {' '.join(extra)}`); n = {n} trials per planner and "
            "configuration.", "",
            "## How it was made", "", *run_lines, "",
            "## Verdicts a switch changes", "", *changed_lines(rows), "",
            "## Every pair of planners under every configuration", "", ablation.markdown(rows, LEVEL, notes).rstrip(),
            "", "## Each switch's effect on each planner", "",
            "Compare a planner's effect with its lead in the base's rows above: ipp's effect of "
            "`planners.ipp.flown` is how much of its lead comes from flying the better of the greedy and the "
            "CMA-ES plan.", "", ablation.effects_markdown(effects, LEVEL).rstrip()]
    return "\n".join(text) + "\n"
