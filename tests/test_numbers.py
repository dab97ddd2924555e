"""analysis.numbers, the one number rule of the report and the results pages, against hand-worked cases: a mean
to three significant digits, its interval at the same decimal place, fixed-point, no "-0", "–" when undefined."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.numbers import MISSING, fixed, format_interval, format_mean_ci, format_number, places


@pytest.mark.parametrize(("x", "expected"), [
    (123.456, "123"), (1.2e2, "120"), (-0.001595, "-0.00160"), (0.001595, "0.00160"), (1234.5, "1230"),
    (123456.0, "123000"), (1.0, "1.00"), (0.5, "0.500"), (2.0 / 3.0, "0.667"), (-866.4, "-866"),
    (999.6, "1000"), (0.0009996, "0.00100"), (9.996, "10.0"), (0.0, "0.00"), (-1e-20, "-0.0000000000000000000100"),
    (np.float32(0.25), "0.250"), (np.int64(42), "42.0"), (7, "7.00"),
])
def test_three_significant_digits_fixed_point(x, expected):
    assert format_number(x) == expected
    assert "e" not in format_number(x)


@pytest.mark.parametrize("x", [math.nan, math.inf, -math.inf, None, "abc"])
def test_undefined_numbers_are_a_dash(x):
    assert format_number(x) == MISSING


@pytest.mark.parametrize(("mean", "half", "expected"), [
    (123.456, 4.56, "123 ± 5"),
    (-0.001595, 0.000213, "-0.00160 ± 0.00021"),
    (1234.5, 47.0, "1230 ± 50"),
    (0.5123, 0.0004, "0.512 ± 0.000"),      # narrower than the mean's precision: shown as zero at that place
    (2.5, 12.0, "2.50 ± 12.00"),            # wider than the mean: still at the mean's place
    (-866.44, 47.2, "-866 ± 47"),
    (0.0, 0.0213, "0.0000 ± 0.0213"),  # a zero mean takes the half-width's three digits
    (0.0, 0.0, "0.00 ± 0.00"),
    (1.5, math.nan, "1.50"),                # n < 2: no interval
    (math.nan, 0.1, MISSING),
    (-0.0004, 0.01, "-0.000400 ± 0.010000"),
    (0.001, -0.0002, "0.00100 ± 0.00020"),  # the half-width's sign is dropped
])
def test_mean_and_its_interval_at_the_same_place(mean, half, expected):
    assert format_mean_ci(mean, half) == expected


def test_interval_bounds_at_the_means_place():
    assert format_interval(12.345, 11.02, 13.97) == "[11.0, 14.0]"
    assert format_interval(-0.001595, -0.0019, -0.0012) == "[-0.00190, -0.00120]"
    assert format_interval(0.0, -0.0213, 0.0213) == "[-0.0213, 0.0213]"
    assert format_interval(1.0, math.nan, 2.0) == MISSING


def test_places_and_fixed():
    assert places(123456.0) == -3 and places(0.001595) == 5 and places(999.6) == -1 and places(0.0) == 2
    assert fixed(-0.004, 2) == "0.00" and fixed(-0.006, 2) == "-0.01" and fixed(1555.0, -1) == "1560"
    assert fixed(math.nan, 2) == MISSING
