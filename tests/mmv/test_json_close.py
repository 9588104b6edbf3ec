import pytest

from .json_close import assert_json_close


def test_numbers_within_the_tolerance_agree():
    assert_json_close({"a": [1.0000000000001, 2, "x"], "b": float("nan")},
                      {"a": [1.0, 2, "x"], "b": float("nan")}, rtol=1e-12, atol=0.0)


@pytest.mark.parametrize("got,want,match", [
    ({"a": 1.001}, {"a": 1.0}, r"\$\.a: 1\.001 != 1\.0"),
    ({"a": [1, 2]}, {"a": [1, 2, 3]}, r"\$\.a: 2 items != 3"),
    ({"a": 1}, {"b": 1}, "keys"),
    ([True], [1], r"\$\[0\]"),
    (["x"], ["y"], r"\$\[0\]: 'x' != 'y'"),
    ([3], [4], r"\$\[0\]: 3 != 4"),
    ([1.0], [float("nan")], "is not NaN"),
])
def test_a_difference_is_named_where_it_is(got, want, match):
    with pytest.raises(AssertionError, match=match):
        assert_json_close(got, want, rtol=1e-9, atol=1e-12)
