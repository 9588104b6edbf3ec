"""JSON compared as parsed values: numbers within a tolerance, everything else exactly.

A file that another environment wrote (the regression data) agrees with a fresh run in its
structure, its strings, its integers and its booleans, but its floats only to the last bits
that numpy, scipy, OpenCV and the BLAS kernel move (STYLE.md, "Tests").
"""

from __future__ import annotations

import math


def assert_json_close(got, want, *, rtol: float, atol: float, where: str = "$") -> None:
    """Raise AssertionError at the first place where ``got`` and ``want`` differ.

    Floats (and an int against a float) agree when ``|got - want| <= atol + rtol |want|``;
    NaN agrees with NaN. Keys, list lengths, strings, booleans and ints must be equal.
    """
    if isinstance(want, bool) or isinstance(got, bool):
        assert got is want, f"{where}: {got!r} != {want!r}"
    elif isinstance(want, float) or isinstance(got, float):
        assert isinstance(got, (int, float)) and isinstance(want, (int, float)), \
            f"{where}: {got!r} != {want!r}"
        if math.isnan(want):
            assert math.isnan(got), f"{where}: {got!r} is not NaN"
        else:
            assert abs(got - want) <= atol + rtol * abs(want), \
                f"{where}: {got!r} != {want!r} (rtol {rtol}, atol {atol})"
    elif isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), \
            f"{where}: keys {sorted(got) if isinstance(got, dict) else got!r} != {sorted(want)}"
        for k in want:
            assert_json_close(got[k], want[k], rtol=rtol, atol=atol, where=f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), \
            f"{where}: {len(got) if isinstance(got, list) else got!r} items != {len(want)}"
        for i, (g, w) in enumerate(zip(got, want)):
            assert_json_close(g, w, rtol=rtol, atol=atol, where=f"{where}[{i}]")
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"
