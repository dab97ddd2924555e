"""Input validation shared by the modules: each check returns the cleaned value or raises a ONE-LINE
``ValueError`` in the project's style ``"{name}={value!r}, expected {what}"``, naming the bad value and
what was expected (for arrays the bad part is named: ``"points.shape=(4, 2), expected ..."`` or
``"points[1]=[0.0, nan, 3.0], expected ..."``).

``name`` is what the message calls the value; callers qualify it when that helps, e.g.
``"Camera: fov_h_deg"`` or ``"line_of_sight: radius"``.

Numbers are Python or numpy reals (and 0-d numeric arrays); booleans and strings are rejected even though
``float()`` would take them, so ``True`` or ``"4"`` never silently become 1.0 or 4.0.
"""

from __future__ import annotations

import math
import numbers
import re

import numpy as np

__all__ = ["count", "file_part", "non_negative", "points", "poses", "positive", "real", "rows", "show"]

_SHOW_CHARS = 80  # longest value repr quoted in a message
FILE_PART_CHARS = 32  # longest file-name part: five of them, seed, trial and hash stay far below 255 bytes
_FILE_PART = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")  # portable file-name characters (POSIX), no leading . or -


def show(value) -> str:
    """``repr(value)`` on one line, shortened to about 80 characters (arrays' reprs span lines)."""
    text = re.sub(r"\s*\n\s*", " ", repr(value))
    return text if len(text) <= _SHOW_CHARS else text[:_SHOW_CHARS - 3] + "..."


def _unit(what: str, unit: str) -> str:
    return f"{what} in {unit}" if unit else what


def _is_real(value) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return False
    if isinstance(value, np.ndarray):
        return value.ndim == 0 and value.dtype.kind in "iuf"
    return isinstance(value, numbers.Real)


def real(name: str, value, expected: str = "a finite real number") -> float:
    """``value`` as a finite float, else ``ValueError("{name}={value!r}, expected {expected}")``.

    Rejects booleans, strings, NaN and ±inf.
    """
    try:
        number = float(value) if _is_real(value) else math.nan
    except OverflowError:  # an int beyond the float range
        number = math.nan
    if not math.isfinite(number):
        raise ValueError(f"{name}={show(value)}, expected {expected}")
    return number


def positive(name: str, value, unit: str = "") -> float:
    """``value`` as a finite float > 0 (``unit`` e.g. "m", only for the message)."""
    expected = _unit("a positive finite number", unit)
    number = real(name, value, expected)
    if not number > 0:
        raise ValueError(f"{name}={show(value)}, expected {expected}")
    return number


def non_negative(name: str, value, unit: str = "") -> float:
    """``value`` as a finite float >= 0 (``unit`` e.g. "m", only for the message)."""
    expected = _unit("a non-negative finite number", unit)
    number = real(name, value, expected)
    if number < 0:
        raise ValueError(f"{name}={show(value)}, expected {expected}")
    return number


def count(name: str, value, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum``; only Python or numpy integers (not bools, not 2.0)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < minimum:
        what = {0: "a non-negative integer", 1: "a positive integer"}.get(minimum, f"an integer >= {minimum}")
        raise ValueError(f"{name}={show(value)}, expected {what}")
    return int(value)


def rows(name: str, value, widths: int | tuple[int, ...], what: str) -> np.ndarray:
    """(K, w) finite float64 from a (K, w) or (w,) array-like (one row), for w in ``widths``.

    ``what`` describes a row for the message, e.g. "positions [x, y, z] in m".
    """
    widths = (widths,) if isinstance(widths, int) else tuple(widths)
    shapes = [f"(K, {w})" for w in widths] + [f"({w},)" for w in widths]
    shapes = ", ".join(shapes[:-1]) + " or " + shapes[-1]
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={show(value)}, expected {shapes} numeric {what}") from None
    shape, single = array.shape, array.ndim == 1
    if single:
        array = array[None]
    if array.ndim != 2 or array.shape[1] not in widths:
        raise ValueError(f"{name}.shape={shape}, expected {shapes} {what}")
    bad = ~np.isfinite(array).all(axis=1)
    if bad.any():
        index = int(np.flatnonzero(bad)[0])
        label = name if single else f"{name}[{index}]"
        raise ValueError(f"{label}={show(array[index].tolist())}, expected finite {what}")
    return array


def points(name: str, value) -> np.ndarray:
    """(K, 3) finite float64 positions from a (K, 3) or (3,) array-like."""
    return rows(name, value, 3, "positions [x, y, z] in m")


def poses(name: str, value) -> np.ndarray:
    """(P, 4) finite float64 poses from a (P, 4) or (4,) array-like."""
    return rows(name, value, 4, "poses [x, y, z, yaw]")


def file_part(name: str, value) -> str:
    """``value``, a name that becomes part of a file name (a trial's stem), checked to stay one plain name in
    its folder: letters, digits, ``_``, ``-`` and ``.``, starting with a letter or digit (no path separator,
    no ``..``, no NUL or other control character, not hidden), at most :data:`FILE_PART_CHARS` characters."""
    if not (isinstance(value, str) and _FILE_PART.fullmatch(value) and ".." not in value
            and len(value) <= FILE_PART_CHARS):
        raise ValueError(f"{name}={show(value)}, expected a name of letters, digits, '_', '-' and '.' (starting with "
                         f"a letter or digit, no '..', at most {FILE_PART_CHARS} characters): it becomes part of "
                         "file names in results_dir")
    return value
