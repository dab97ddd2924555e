"""How result numbers are written: ONE rule for the sweep report and the docs' results pages.

The rule: a mean to three significant digits; its confidence interval (half-width, or bounds) rounded to the
same decimal place as the mean; fixed-point always (never ``1.2e+02``); no sign on a value that rounds to zero
(``0.00``, not ``-0.00``); an undefined value (NaN, missing) is ``–``. Three significant digits because 30 trials
rarely resolve a fourth; the interval at the mean's place so that both read on one scale.

    >>> format_mean_ci(123.456, 4.56)
    '123 ± 5'
    >>> format_mean_ci(-0.001595, 0.000213)
    '-0.00160 ± 0.00021'
"""

from __future__ import annotations

import math
from collections.abc import Sequence

SIGNIFICANT = 3
"""Significant digits of a mean (the rule above)."""
MISSING = "–"
"""An undefined number (NaN, None, ±inf)."""


def _finite(x) -> bool:
    """A real, finite number (numpy scalars too); False for NaN, ±inf, None, pandas' NA."""
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def places(x: float, significant: int = SIGNIFICANT) -> int:
    """Decimal places that show ``x`` to ``significant`` digits; negative means rounding left of the point
    (``places(123456) == -3``: 123000). Counted after rounding, so 999.6 → 1000 (place of the tens, not 1000.0)."""
    if not _finite(x) or x == 0:
        return significant - 1  # a zero has no magnitude: show it as 0.00 (three digits' worth of places)
    p = significant - 1 - math.floor(math.log10(abs(x)))
    rounded = round(x, p)
    if rounded != 0 and math.floor(math.log10(abs(rounded))) > math.floor(math.log10(abs(x))):
        p -= 1  # rounding carried into a new digit (999.6 → 1000): one place fewer keeps `significant` digits
    return p


def fixed(x: float, at: int) -> str:
    """``x`` rounded at decimal place ``at`` (negative: left of the point), fixed-point, no "-" on a zero."""
    if not _finite(x):
        return MISSING
    value = round(float(x), at)
    text = f"{value:.{max(at, 0)}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def format_number(x: float, significant: int = SIGNIFICANT) -> str:
    """A single number to ``significant`` digits, fixed-point: 1.2e+02 → "120", -0.001595 → "-0.00160"."""
    return fixed(x, places(x, significant)) if _finite(x) else MISSING


def mean_places(mean: float, half: float) -> int:
    """The decimal place of a mean ± CI pair: the mean's three significant digits, or, when the mean is zero
    (every paired difference zero), the half-width's."""
    if _finite(mean) and mean != 0:
        return places(mean)
    return places(half) if _finite(half) and half != 0 else SIGNIFICANT - 1


def format_mean_ci(mean: float, half: float) -> str:
    """"mean ± half" by the rule (half at the mean's decimal place); the mean alone when there is no interval
    (n < 2: half is NaN); "–" when the mean is undefined."""
    if not _finite(mean):
        return MISSING
    at = mean_places(mean, half)
    return f"{fixed(mean, at)} ± {fixed(abs(half), at)}" if _finite(half) else fixed(mean, at)


def format_interval(mean: float, lo: float, hi: float) -> str:
    """"[lo, hi]" of a mean's interval (e.g. a bootstrap CI), both at the mean's decimal place."""
    if not (_finite(lo) and _finite(hi)):
        return MISSING
    at = mean_places(mean, max(abs(lo), abs(hi)))
    return f"[{fixed(lo, at)}, {fixed(hi, at)}]"


def markdown_table(head: Sequence[str], rows: Sequence[Sequence]) -> list[str]:
    """The lines of a Markdown (MyST) table: ``head`` and ``rows`` of cells, ``|`` in a cell escaped."""
    def cells(values) -> str:
        return "| " + " | ".join(str(value).replace("|", "\\|") for value in values) + " |"
    return [cells(head), "|" + "---|" * len(head), *(cells(row) for row in rows)]
