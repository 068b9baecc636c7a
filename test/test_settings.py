"""Settings classes: a field made by param() is the one declaration of a setting; its spec,
the check of a mapping, replace and load follow from it."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from pfh_ros.config import ConfigError, ParamSpec
from pfh_ros.settings import Settings, param


@dataclass(frozen=True)
class Example(Settings):
    rate: float = param("loop rate", "Hz", minimum=0.0, exclusive_minimum=True)
    count: int = param("how many", maximum=10)
    name: str = param("which", choices=("a", "b"))
    enabled: bool = param("switched on")
    levels: tuple[float, ...] = param("levels", "V", minimum=0.0, min_length=1)

    def check(self, prefix: str = "") -> None:
        if self.enabled and self.count == 0:
            raise ConfigError(prefix + "count", "must be > 0 when on")


GOOD = {"rate": 1.0, "count": 2, "name": "a", "enabled": True, "levels": [1.0, 2.0]}


def test_the_specs_are_the_fields_with_kind_from_the_annotation():
    assert Example.specs() == {
        "rate": ParamSpec("rate", float, "loop rate", "Hz", minimum=0.0, exclusive_minimum=True),
        "count": ParamSpec("count", int, "how many", maximum=10),
        "name": ParamSpec("name", str, "which", choices=("a", "b")),
        "enabled": ParamSpec("enabled", bool, "switched on"),
        "levels": ParamSpec("levels", list, "levels", "V", minimum=0.0, item=float, min_length=1),
    }


def test_from_mapping_checks_every_key_and_gives_lists_as_tuples():
    settings = Example.from_mapping(GOOD)
    assert settings.levels == (1.0, 2.0)
    assert settings.as_dict() == {**GOOD, "levels": (1.0, 2.0)}


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"rate": 0.0}, "x.rate: 0.0 is out of range: must be > 0.0 Hz"),
        ({"count": 2.0}, "x.count: 2.0 is a float, expected a int"),
        ({"levels": []}, "x.levels: [] is too short"),
        ({"count": 0}, "x.count: must be > 0 when on"),
        ({"extra": 1}, "x.extra: unknown parameter; known: count, enabled, levels, name, rate"),
    ],
)
def test_a_bad_value_is_refused_naming_the_key(changes, message):
    with pytest.raises(ConfigError) as error:
        Example.from_mapping({**GOOD, **changes}, "x.")
    assert str(error.value).startswith(message)


def test_a_missing_key_is_refused():
    with pytest.raises(ConfigError, match="^rate: missing"):
        Example.from_mapping({k: v for k, v in GOOD.items() if k != "rate"})


def test_replace_validates_the_whole_again():
    settings = Example.from_mapping(GOOD)
    assert settings.replace(count=5).count == 5
    with pytest.raises(ConfigError, match="count: must be > 0 when on"):
        settings.replace(count=0)


def test_load_reads_a_file_and_overrides_what_is_given(tmp_path):
    path = tmp_path / "example.yaml"
    path.write_text("rate: 2.0\ncount: 3\nname: b\nenabled: false\nlevels: [0.5]\n")
    loaded = Example.load(path, overrides={"count": 4, "rate": None})
    assert (loaded.rate, loaded.count, loaded.name) == (2.0, 4, "b")
    path.write_text("rate: 2.0\ncount: 30\nname: b\nenabled: false\nlevels: [0.5]\n")
    with pytest.raises(ConfigError, match=f"^{path}: count: 30 is out of range"):
        Example.load(path)


def test_a_field_without_param_or_of_another_type_is_a_class_error():
    @dataclass(frozen=True)
    class Plain(Settings):
        x: float

    @dataclass(frozen=True)
    class Listy(Settings):
        x: list[float] = param("x")

    for cls in (Plain, Listy):
        with pytest.raises(TypeError):
            cls.specs()
