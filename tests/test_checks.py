"""Tests of the shared input checks (ipp.checks): cleaned values back, one-line errors that name the bad
value and what was expected, booleans and strings never taken for numbers."""

from __future__ import annotations

import numpy as np
import pytest

from ipp import checks


def test_numbers_come_back_as_floats_and_ints():
    assert checks.real("x", 3) == 3.0 and type(checks.real("x", 3)) is float
    assert checks.real("x", np.float32(0.5)) == 0.5
    assert checks.real("x", np.array(-2.0)) == -2.0
    assert checks.positive("x", np.int64(2)) == 2.0
    assert checks.non_negative("x", 0) == 0.0
    assert checks.count("n", np.int32(3)) == 3 and type(checks.count("n", np.int32(3))) is int
    assert checks.count("n", 0, minimum=0) == 0


@pytest.mark.parametrize(("check", "value", "message"), [
    (checks.real, True, r"^x=True, expected a finite real number$"),
    (checks.real, np.bool_(False), r"^x=np\.False_, expected a finite real number$"),
    (checks.real, "4", r"^x='4', expected a finite real number$"),
    (checks.real, None, r"^x=None, expected a finite real number$"),
    (checks.real, float("inf"), r"^x=inf, expected a finite real number$"),
    (checks.real, 10**400, r"^x=1000.*\.\.\., expected a finite real number$"),
    (checks.positive, 0, r"^x=0, expected a positive finite number$"),
    (checks.positive, False, r"^x=False, expected a positive finite number$"),
    (checks.positive, float("nan"), r"^x=nan, expected a positive finite number$"),
    (checks.non_negative, -0.5, r"^x=-0\.5, expected a non-negative finite number$"),
    (checks.non_negative, [1.0], r"^x=\[1\.0\], expected a non-negative finite number$"),
    (checks.count, 0, r"^x=0, expected a positive integer$"),
    (checks.count, 2.0, r"^x=2\.0, expected a positive integer$"),
    (checks.count, True, r"^x=True, expected a positive integer$"),
])
def test_bad_scalars(check, value, message):
    with pytest.raises(ValueError, match=message):
        check("x", value)


def test_units_names_and_minimum_in_the_message():
    with pytest.raises(ValueError, match=r"^Camera: frequency=0\.0, expected a positive finite number in Hz$"):
        checks.positive("Camera: frequency", 0.0, "Hz")
    with pytest.raises(ValueError, match=r"^radius=-1, expected a non-negative finite number in m$"):
        checks.non_negative("radius", -1, unit="m")
    with pytest.raises(ValueError, match=r"^ground=nan, expected a finite height in m$"):
        checks.real("ground", float("nan"), "a finite height in m")
    with pytest.raises(ValueError, match=r"^order=-1, expected a non-negative integer$"):
        checks.count("order", -1, minimum=0)
    with pytest.raises(ValueError, match=r"^n=1, expected an integer >= 2$"):
        checks.count("n", 1, minimum=2)


def test_points_and_poses():
    np.testing.assert_array_equal(checks.points("p", [1, 2, 3]), [[1.0, 2.0, 3.0]])
    assert checks.points("p", np.zeros((5, 3))).shape == (5, 3)
    assert checks.points("p", np.zeros((0, 3))).shape == (0, 3)
    assert checks.poses("poses", [0, 0, 5, 0]).shape == (1, 4)
    assert checks.rows("w", np.zeros((2, 4)), (3, 4), "waypoints").shape == (2, 4)
    with pytest.raises(ValueError, match=r"^p\.shape=\(4, 2\), expected \(K, 3\) or \(3,\) "
                                         r"positions \[x, y, z\] in m$"):
        checks.points("p", np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"^p\[1\]=\[0\.0, nan, 3\.0\], expected finite positions \[x, y, z\] in m$"):
        checks.points("p", [[0, 0, 0], [0, np.nan, 3]])
    with pytest.raises(ValueError, match=r"^p=\[0\.0, inf, 3\.0\], expected finite positions"):
        checks.points("p", [0, np.inf, 3])
    with pytest.raises(ValueError, match=r"^p=\[\[0, 0, 'a'\]\], expected \(K, 3\) or \(3,\) numeric positions"):
        checks.points("p", [[0, 0, "a"]])
    with pytest.raises(ValueError, match=r"^poses\.shape=\(3,\), expected \(K, 4\) or \(4,\) poses \[x, y, z, yaw\]$"):
        checks.poses("poses", [0, 0, 5])
    with pytest.raises(ValueError, match=r"^w\.shape=\(2, 5\), expected "
                                         r"\(K, 3\), \(K, 4\), \(3,\) or \(4,\) waypoints$"):
        checks.rows("w", np.zeros((2, 5)), (3, 4), "waypoints")


def test_messages_stay_on_one_line():
    big = np.arange(3000.0).reshape(1000, 3)
    for call in (lambda: checks.real("x", big), lambda: checks.points("p", big[:, :2]),
                 lambda: checks.points("p", np.where(big > 2990, np.nan, big))):
        with pytest.raises(ValueError) as error:
            call()
        assert "\n" not in str(error.value) and len(str(error.value)) < 160
