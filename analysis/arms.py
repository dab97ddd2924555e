"""The arms of a comparison: which planners (or priors) a folder holds, their order, their colours, their pairs.

Nothing here names a planner as special beyond its place: the arms are the values the records hold. The built-in
ones keep the paper's order and their colours (ipp, coverage, random; mgp, identity, spd, lbmatern), so the paper's
figures and claims look as they always have; any other name (a user's planner or prior) follows them in sorted-name
order and takes the next colours of one fixed palette. Every pair of arms is compared, the earlier in this order
first: the claim "a < b" (lower Tr(P), RMSE or NLL is better; its verdict says which side the data are on).
"""

from __future__ import annotations

from collections.abc import Iterable

BUILT_IN = {"planner": ("ipp", "coverage", "random"), "prior": ("mgp", "identity", "spd", "lbmatern")}
"""The built-in arms per compared config group, in the paper's order (its claimed better arm first)."""
COMPARED = tuple(BUILT_IN)
"""The config groups whose values are compared pairwise (the records' ``planner`` and ``prior`` columns)."""
N_COLORS = 10
"""Size of the palette (matplotlib's default cycle C0..C9; analysis.report uses the same ten colours)."""
_FIRST_FREE = max(len(names) for names in BUILT_IN.values())
"""The first colour no built-in arm of any group takes: others start there, so a user's arm never looks like one."""


def _check(by: str) -> None:
    if by not in BUILT_IN:
        raise ValueError(f"by={by!r}, expected one of {', '.join(COMPARED)}")


def rank(name: str, by: str) -> tuple[int, int, str]:
    """Sort key of one arm: the built-in ones by their place in :data:`BUILT_IN`, then any other by name."""
    _check(by)
    built_in = BUILT_IN[by]
    return (0, built_in.index(name), "") if name in built_in else (1, 0, str(name))


def order(names: Iterable[str], by: str) -> list[str]:
    """The distinct ``names`` (values of ``by``) in comparison order (:func:`rank`)."""
    return sorted(set(names), key=lambda n: rank(n, by))


def pairs(names: Iterable[str], by: str) -> list[tuple[str, str]]:
    """Every pair (a, b) of distinct arms, a before b in :func:`order`: the claim "a < b" (a lower)."""
    arms = order(names, by)
    return [(a, b) for i, a in enumerate(arms) for b in arms[i + 1:]]


def color_index(name: str, names: Iterable[str], by: str) -> int:
    """A palette index that stays with a built-in arm in every figure (ipp and mgp are always 0); any other arm gets
    the next free colours in sorted-name order among the other arms of ``names`` (those of one figure)."""
    _check(by)
    if name in BUILT_IN[by]:
        return BUILT_IN[by].index(name)
    others = [n for n in order([*names, name], by) if n not in BUILT_IN[by]]
    return (_FIRST_FREE + others.index(name)) % N_COLORS
