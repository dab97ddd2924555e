"""How a result folder's run was made, as its results page says it (:mod:`analysis.docs_results`): from the trials'
metadata (:mod:`ipp.provenance`), each field once when every trial agrees, else every value with its count."""

from __future__ import annotations

import statistics
from collections import Counter
from collections.abc import Sequence
from datetime import datetime, timedelta

from .numbers import format_number


def _counted(values: Sequence, unit: str = "trials") -> str:
    """``a`` when all trials agree, else ``a (3 trials); b (1 trial)``, most common first."""
    counts = Counter(values).most_common()
    if len(counts) == 1:
        return str(counts[0][0])
    return "; ".join(f"{value} ({count} {unit if count != 1 else unit.rstrip('s')})" for value, count in counts)


def inline_code(text: str) -> str:
    """``text`` as inline code on a page."""
    return f"`{text}`"


def duration_text(seconds: float) -> str:
    """``950 s (15.8 min)``: seconds to 3 significant digits (:func:`format_number`), minutes beside them."""
    text = f"{format_number(seconds)} s"
    return text + (f" ({format_number(seconds / 60)} min)" if seconds >= 60 else "")


def wall_times(metas: Sequence[dict]) -> str:
    """Trials' own wall time (sum and median) and the sweep's span, first start to last end (``started_utc``)."""
    walls = [float(meta["wall_s"]) for meta in metas if isinstance(meta.get("wall_s"), int | float)]
    text = (f"{duration_text(sum(walls))} in {len(walls)} trials (median {duration_text(statistics.median(walls))})"
            if walls else "not recorded")
    spans = _spans(metas)
    if spans:
        first = min(start for start, _ in spans)
        text += (f"; the sweep's span {duration_text(sweep_span(metas))}, from {first:%Y-%m-%d %H:%M} UTC"
                 f"{'' if len(spans) == len(metas) else f' ({len(spans)} of {len(metas)} trials record a start)'}")
    return text


def _spans(metas: Sequence[dict]) -> list[tuple[datetime, float]]:
    return [(datetime.fromisoformat(meta["started_utc"]), float(meta["wall_s"])) for meta in metas
            if meta.get("started_utc") and isinstance(meta.get("wall_s"), int | float)]


def sweep_span(metas: Sequence[dict]) -> float | None:
    """Seconds from the first trial's start to the last trial's end (``started_utc`` + ``wall_s``); None when no
    trial records a start. Several sweeps into one folder span the time between them too."""
    spans = _spans(metas)
    if not spans:
        return None
    first = min(start for start, _ in spans)
    return (max(start + timedelta(seconds=wall) for start, wall in spans) - first).total_seconds()


def machine_load(metas: Sequence[dict], when: str = "the trials' starts and ends") -> str:
    """``1-min load average at the trials' starts and ends: median 2.1, max 9.6 (2 CPUs)``: how shared the
    machine was while the wall times were measured (``load``, :func:`ipp.provenance.machine_load`; ``when``
    says at which moments)."""
    values = [float(ends[0]) for meta in metas for ends in ((meta.get("load") or {}).get(k) for k in ("start", "end"))
              if isinstance(ends, list) and ends]
    if not values:
        return "not recorded"
    cpus = sorted({(meta.get("machine") or {}).get("cpus") for meta in metas} - {None})
    where = f" ({'/'.join(map(str, cpus))} CPUs)" if cpus else ""
    recorded = sum(bool((meta.get("load") or {}).get("start")) for meta in metas)
    some = "" if recorded == len(metas) else f"; {recorded} of {len(metas)} trials record it"
    return (f"1-min load average at {when}: median {format_number(statistics.median(values))}, "
            f"max {format_number(max(values))}{where}{some}")


def machine_text(machine: dict | None) -> str:
    """A recorded machine (``ipp.provenance.machine()``) as one line: CPU, CPUs, memory, system, Python."""
    if not machine:
        return "not recorded"
    memory = f", {machine['memory_gb']} GB" if machine.get("memory_gb") is not None else ""
    return f"{machine['cpu']}, {machine['cpus']} CPUs{memory}, {machine['system']}, Python {machine['python']}"


def cache_state(metas: Sequence[dict]) -> str:
    """``cold in 2 of 90 trials (computed: geodesic ×1, prior ×1; waited: ...), warm in 88; one-off time 75 s``."""
    states = Counter((meta.get("cache") or {}).get("state", "not recorded") for meta in metas)
    outcomes: dict[str, Counter] = {"computed": Counter(), "waited": Counter()}
    for meta in metas:
        for kind, counts in ((meta.get("cache") or {}).get("lookups") or {}).items():
            for outcome, tally in outcomes.items():
                tally[kind] += counts.get(outcome, 0)
    parts = []
    for state in ("cold", "warm", "none", "not recorded"):
        if states[state]:
            detail = ""
            if state == "cold":
                detail = "; ".join(f"{outcome}: " + ", ".join(f"{kind} ×{n}" for kind, n in sorted(tally.items()) if n)
                                   for outcome, tally in outcomes.items() if sum(tally.values()))
                detail = f" ({detail})" if detail else ""
            label = {"none": "no cache look-up", "not recorded": "cache state not recorded"}.get(state, state)
            parts.append(f"{label} in {states[state]} of {len(metas)} trials{detail}")
    one_off = sum(float((meta.get("cache") or {}).get("one_off_s") or 0.0) for meta in metas)
    return ", ".join(parts) + (f"; one-off precomputations {duration_text(one_off)}" if one_off else "")


def mixing_warnings(metas: Sequence[dict]) -> list[str]:
    """One sentence per way the folder's trials differ where a result's last digits can: numeric environments
    (``numeric_env_id``) and package versions (``versions``: each package recorded in more than one version). The
    tables pool such trials (a summary group holds one code version and one configuration, not one numeric
    environment), so the page says so first, loudly."""
    found = []
    environments = [inline_code(meta.get("numeric_env_id") or "unrecorded") for meta in metas]
    if len(set(environments)) > 1:
        found.append(f"{len(set(environments))} numeric environments: {_counted(environments)}")
    packages: dict[str, list[str]] = {}
    for meta in metas:
        for package, version in sorted((meta.get("versions") or {}).items()):
            packages.setdefault(package, []).append(version)
    for package, found_versions in sorted(packages.items()):
        missing = len(metas) - len(found_versions)
        found_versions = found_versions + ["not recorded"] * missing
        if len(set(found_versions)) > 1:
            found.append(f"{len(set(found_versions))} versions of {package}: {_counted(found_versions)}")
    return [f"The {len(metas)} trials mix {text}; the tables pool them, and their last digits may differ by "
            "environment (`ipp dispatch` compares two folders)." for text in found]


def _short_machine(machine: dict | None) -> str:
    return f"{machine['cpu']} ({machine['cpus']} CPUs)" if machine else "a machine not recorded"


def run_line(metas: Sequence[dict], name: str) -> str:
    """One line on the run beside a headline table: the folder's trials, commit, machine, wall time and span, cache
    states (their details, like everything else, on the page)."""
    commits = sorted({(meta.get("git_sha") or "unknown")[:12] for meta in metas})
    states = Counter((meta.get("cache") or {}).get("state", "not recorded") for meta in metas)
    cache = ", ".join(f"{state} in {n}" for state, n in sorted(states.items()))
    return (f"Run: the {len(metas)} trials of `{name}` at commit {', '.join(map(inline_code, commits))} on "
            f"{_counted([_short_machine(meta.get('machine')) for meta in metas])}; wall time {wall_times(metas)}; "
            f"cache {cache}.")


def provenance_lines(metas: Sequence[dict]) -> list[str]:
    """The "How it was made" list of a page: every field from the trials' metadata, with counts where they differ."""
    commands = [meta.get("command") or "not recorded" for meta in metas]
    numeric = [inline_code(meta.get("numeric_env_id") or "unrecorded") for meta in metas]
    packages: dict[str, list[str]] = {}
    for meta in metas:
        for package, version in (meta.get("versions") or {}).items():
            packages.setdefault(package, []).append(version)
    return [f"- **Command**: {_counted([inline_code(c) if c != 'not recorded' else c for c in commands])}",
            f"- **Commit**: {_counted([inline_code(meta.get('git_sha') or 'unknown') for meta in metas])}",
            f"- **Code version**: {inline_code(metas[0].get('code_version') or 'unrecorded')} (hash of the ipp "
            "package's source)",
            f"- **Machine**: {_counted([machine_text(meta.get('machine')) for meta in metas])}",
            f"- **Wall time**: {wall_times(metas)}",
            f"- **Machine load**: {machine_load(metas)}",
            f"- **Numeric environment**: {_counted(numeric)}",
            f"- **Cache**: {cache_state(metas)}",
            "- **Packages**: " + ", ".join(f"{name} {_counted(found)}" for name, found in sorted(packages.items()))]
