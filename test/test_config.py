"""ParamSpec's list parameters: each element checked against the spec, errors naming it."""

import array

import pytest

from pfh_ros.config import ConfigError, ParamSpec

LEVELS = ParamSpec("levels", list, "levels", "V", minimum=0.0, item=float, min_length=1)
NAMES = ParamSpec("names", list, "names", item=str, choices=("a", "b"))


def test_a_list_of_valid_elements_comes_back_as_a_tuple():
    assert LEVELS.check([1.0, 2.5]) == (1.0, 2.5)
    assert LEVELS.check(array.array("d", [3.0])) == (3.0,)  # as rclpy gives a double array
    assert NAMES.check(["b", "a", "a"]) == ("b", "a", "a")
    assert NAMES.check([]) == ()


@pytest.mark.parametrize(
    "spec, value, message",
    [
        (LEVELS, [1.0, -2.0], "levels[1]: -2.0 is out of range: must be >= 0.0 V"),
        (LEVELS, [1.0, 2], "levels[1]: 2 is a int, expected a float (write 2.0)"),
        (LEVELS, [1.0, float("nan")], "levels[1]: nan is not a finite number"),
        (LEVELS, [], "levels: [] is too short: give at least one"),
        (LEVELS, "1.0", "levels: '1.0' is not a list of floats"),
        (LEVELS, 1.0, "levels: 1.0 is not a list of floats"),
        (NAMES, ["a", "c"], "names[1]: 'c' is not allowed: must be one of a, b"),
        (NAMES, ["a", 1], "names[1]: 1 is a int, expected a str"),
    ],
)
def test_a_bad_list_names_the_element_and_the_rule(spec, value, message):
    with pytest.raises(ConfigError) as error:
        spec.check(value)
    assert str(error.value).startswith(message)


def test_range_text_says_what_a_list_holds():
    assert LEVELS.range_text() == "a non-empty list of floats, each >= 0.0 V"
    assert NAMES.range_text() == "a list of strings, each one of a, b"
    assert ParamSpec("x", float, "x", minimum=1.0).range_text() == ">= 1.0"


def test_item_goes_with_kind_list_only():
    with pytest.raises(TypeError):
        ParamSpec("x", list, "x")
    with pytest.raises(TypeError):
        ParamSpec("x", float, "x", item=float)
