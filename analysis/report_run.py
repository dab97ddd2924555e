"""The sweep report's run sections, from the records: the exact commands that reproduce the folder (the git
commit and the sweep command line every trial recorded, each trial's own overrides), the problems a reader
must see first (failed trials, skipped files, mixed provenance), and the run's metadata (sweeps, code and
package versions, the settings that differ between groups)."""

from __future__ import annotations

import html
import json
import shlex
from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from . import load
from .numbers import format_number
from .report_tables import esc, group, table

CHOICE_NODES = ("experiment_name", "scene.", "field.", "prior.", "planner.", "options.")
"""Settings that follow from the config-group choices (a planner's own keys): the group columns show those."""


# --- reproduce ------------------------------------------------------------------------------------------------


def sweep_commands(results_dir: Path) -> list[tuple[str, str]]:
    """[(sweep folder, command)] of each sweep that wrote into results_dir, rebuilt from the overrides Hydra
    recorded in its ``_hydra/<sweep>/multirun.yaml`` (launcher choices too), shell-quoted: the fallback for trials
    recorded before the records carried their sweep's ``command`` (commit e4f944a)."""
    out = []
    for path in sorted((results_dir / "_hydra").glob("*/multirun.yaml")):
        overrides = OmegaConf.to_container(OmegaConf.load(path).hydra.overrides)
        words = [*overrides.get("hydra", []), *overrides.get("task", [])]
        out.append((path.parent.name, "ipp sweep " + " ".join(shlex.quote(str(w)) for w in words)))
    return out


def recorded_commands(meta: pd.DataFrame) -> tuple[pd.Series, int]:
    """The sweep command lines the trials recorded (``command``: :data:`ipp.provenance.COMMAND_ENV`) with their
    trial counts, in first-seen order; and the number of trials that recorded none."""
    commands = meta["meta"].map(lambda m: m.get("command") if isinstance(m.get("command"), str) else None)
    return commands.dropna().value_counts(sort=False), int(commands.isna().sum())


def trial_commands(meta: pd.DataFrame, records: pd.DataFrame) -> list[tuple[str, str]]:
    """[(group, command)] that reruns trial 0 of each group alone: ``python -m ipp.sweep`` with the trial's own
    recorded Hydra overrides (``job_overrides``); groups whose trial recorded none are left out."""
    firsts = records.sort_values(["trial", "seed"]).drop_duplicates(load.GROUP).sort_values(load.GROUP)
    by_stem = dict(zip(meta["stem"], meta["meta"], strict=True))
    out = []
    for _, r in firsts.iterrows():
        words = by_stem.get(r["stem"], {}).get("job_overrides")
        if words:
            label = " · ".join(str(r[c]) for c in load.GROUP if r[c])
            out.append((label, "python -m ipp.sweep " + " ".join(shlex.quote(str(w)) for w in words)))
    return out


def reproduce_html(results_dir: Path, meta: pd.DataFrame, out: Path, records: pd.DataFrame | None = None) -> str:
    """The commands, in order: check out the recorded commit(s), install, run each sweep as the trials recorded
    its command line (``command``; rebuilt from ``_hydra/*/multirun.yaml`` for trials that recorded none, said and
    counted), build this report; then, collapsed, the command of trial 0 of each group alone (its
    ``job_overrides``). A missing record is said, not guessed."""
    shas = meta["git_sha"].map(lambda v: v if isinstance(v, str) and v else None).value_counts()
    versions = meta["code_version"].map(lambda v: str(v)[:12] if isinstance(v, str) else "unknown").value_counts()
    lines = []
    if len(shas):
        lines += [f"git checkout {sha}   # recorded by {n} of {len(meta)} trials" for sha, n in shas.items()]
    else:
        lines.append("# no git commit recorded in the trials: check out the code whose ipp source hash is "
                     + ", ".join(versions.index))
    lines.append("pip install -e '.[test]'")
    commands, unrecorded = recorded_commands(meta)
    lines += [f"{command}   # recorded by {n} trials" for command, n in commands.items()]
    if unrecorded:
        sweeps = sweep_commands(results_dir)
        lines.append(f"# {unrecorded} trials recorded no sweep command; rebuilt from _hydra/*/multirun.yaml:")
        lines += [f"{command}   # sweep {name}" for name, command in sweeps] or \
            ["# no sweep command recorded (no _hydra/*/multirun.yaml in the results folder)"]
    lines.append(f"ipp report {shlex.quote(str(results_dir))} --out {shlex.quote(str(out))}")
    note = (f"<p>From the records: the commit every trial file names (git), the sweep command line each trial "
            f"recorded (<code>command</code>), and this report's own command. ipp source hash: "
            f"{esc(', '.join(f'{v} ({n} trials)' for v, n in versions.items()))}.</p>")
    one = trial_commands(meta, records) if records is not None else []
    single = group("One trial alone: its own recorded overrides (job_overrides)",
                   "<p>A finished trial in the same results folder is kept, not rerun: point "
                   "<code>results_dir=</code> at a new folder to run it again.</p>"
                   f'<pre class="commands">{html.escape(chr(10).join(f"{c}   # {g}" for g, c in one))}</pre>',
                   open_=False) if one else ""
    return note + f'<pre class="commands">{html.escape(chr(10).join(lines))}</pre>' + single


# --- problems -------------------------------------------------------------------------------------------------


def problems_html(results_dir: Path, records: pd.DataFrame, n_files: int) -> str:
    """Failed trials (with their tracebacks, collapsed), skipped files and the loader's warnings, in a red box; a
    green line when there is none."""
    failed = load.failed_trials(results_dir)
    skipped = records.attrs.get("skipped", [])
    notes = load.notes(records)
    if not failed and not skipped and not notes:
        return (f'<p class="ok">All {n_files} trial files loaded; no failed trial (<code>_failed/</code> is empty), '
                "no skipped file, no warning.</p>")
    parts = []
    if failed:
        items = [group(f"{f['stem']}: {f.get('error', '?')}", f"<pre>{esc(str(f.get('traceback', ''))[-4000:])}</pre>",
                       open_=False) for f in failed]
        parts.append(f"<p><b>{len(failed)} failed trial(s), not in the statistics:</b></p>" + "\n".join(items))
    if skipped:
        parts.append(f"<p><b>{len(skipped)} skipped trial file(s), not in the statistics:</b></p><ul>"
                     + "".join(f"<li><code>{esc(s.file)}</code>: {esc(s.error)}</li>" for s in skipped) + "</ul>")
    parts += [f'<p class="warning"><b>warning:</b> {esc(note)}</p>' for note in notes]
    return f'<div class="problems">{"".join(parts)}</div>'


# --- run metadata ---------------------------------------------------------------------------------------------


def differing_settings(meta: pd.DataFrame) -> pd.DataFrame:
    """The settings (`load.settings`, dotted keys) whose value differs between the trials, beyond those that
    follow from the config-group choices (:data:`CHOICE_NODES`), with their values."""
    flats = [load.settings(m) for m in meta["meta"]]
    keys = sorted({k for f in flats for k in f if not k.startswith(CHOICE_NODES)})
    rows = []
    for key in keys:
        values = sorted({f.get(key, "(unset)") for f in flats})
        if len(values) > 1:
            rows.append({"setting": key, "values": ", ".join(v[:60] for v in values[:8])})
    return pd.DataFrame(rows, columns=["setting", "values"])


def sweep_runs(results_dir: Path) -> pd.DataFrame:
    """The sweeps that wrote into results_dir (their `_hydra/*/progress.json`): host, start, wall time, trials."""
    rows = []
    for state in sorted((results_dir / "_hydra").glob("*/progress.json")):
        try:
            s = json.loads(state.read_text())
        except (OSError, ValueError):
            rows.append({"sweep": state.parent.name, "host": "progress.json unreadable"})
            continue
        wall = s.get("finished", np.nan) - s.get("started", np.nan) if "finished" in s else np.nan
        rows.append({"sweep": state.parent.name, "host": s.get("host", "not recorded"), "trials": s.get("total"),
                     "wall_min": wall / 60, "one_off_s": s.get("one_off_s", np.nan)})
    return pd.DataFrame(rows, columns=["sweep", "host", "trials", "wall_min", "one_off_s"])


SWEEP_HEADS = {"wall_min": "wall [min]", "one_off_s": "one-offs [s]"}


def metadata_html(results_dir: Path, records: pd.DataFrame, meta: pd.DataFrame) -> str:
    """Trial counts and wall times, the sweeps, code and package versions, the groups and differing settings."""
    def short(column: str, missing: str) -> pd.Series:  # an all-missing column reads as float NaN: no str fill
        return meta[column].map(lambda v: str(v)[:12] if isinstance(v, str) else missing).value_counts()

    versions, shas = short("code_version", load.UNKNOWN_VERSION), short("git_sha", "unknown")
    packages = meta["meta"].iloc[0].get("versions", {}) if len(meta) else {}
    wall = meta["wall_s"].astype(float)
    labels = records.drop_duplicates(load.GROUP)[load.GROUP].rename(columns={"config": "settings label"})
    parts = [f"<p>{len(meta)} trial files, {records['stem'].nunique()} loaded; trial wall time: total "
             f"{format_number(wall.sum() / 60)} min (CPU-serial), median {format_number(wall.median())} s, max "
             f"{format_number(wall.max())} s.</p>",
             "<h3>Sweeps</h3>", table(sweep_runs(results_dir).rename(columns=SWEEP_HEADS)),
             "<h3>Code versions</h3><p>ipp source hash: " + esc(", ".join(f"{k} ({v} trials)" for k, v in
                                                                          versions.items()))
             + "; git: " + esc(", ".join(f"{k} ({v})" for k, v in shas.items())) + "</p>",
             "<p>packages: " + esc(", ".join(f"{k} {v}" for k, v in packages.items())) + "</p>",
             "<h3>Groups and the settings that differ</h3><p>Groups (the loader's settings label, "
             "<code>analysis.load</code>), then the settings that differ between trials beyond the config-group "
             "choices.</p>", table(labels),
             table(differing) if len(differing := differing_settings(meta)) else
             "<p>No other setting differs: one setting per group.</p>"]
    return "\n".join(parts)
