"""The parameter set: Tables 1 and 2 of the paper, and every kind of bad value refused by name."""

import math

import pytest
import yaml

from pfh_ros.config import ConfigError, config_path
from pfh_ros.model.params import ActuatorParams, load_params


@pytest.fixture
def table_values():
    """The model mapping of config/actuator.yaml as a plain dict."""
    document = yaml.safe_load(config_path("actuator.yaml").read_text())
    return dict(document["/**"]["ros__parameters"]["model"])


def test_default_file_holds_the_papers_tables():
    p = load_params()
    # Table 2 (SI) and Table 1.
    assert p.psa_mass == pytest.approx(3.8e-3)
    assert p.psa_stiffness == pytest.approx(50e6)
    assert p.psa_damping == pytest.approx(150.0)
    assert p.psa_capacitance == pytest.approx(1.55e-6)
    assert p.d33 == pytest.approx(0.1334e-6)
    assert p.flexure_stiffness == pytest.approx(28.903e6)
    assert p.flexure_gain == pytest.approx(6.39)
    assert p.hydraulic_gain == pytest.approx(79.02)
    assert (p.input_piston_diameter, p.output_piston_diameter) == pytest.approx((40e-3, 4.5e-3))
    assert (p.chamber_diameter, p.chamber_depth) == pytest.approx((41e-3, 4e-3))
    assert p.flexure_loading is False
    # Derived figures of docs/model.md.
    assert p.transformer_ratio == pytest.approx(6.67)
    assert p.transformer_ratio * 150.0 == pytest.approx(1000.5)


def test_hydraulic_gain_derived_from_diameters(table_values):
    del table_values["hydraulic_gain"]
    p = ActuatorParams.from_mapping(table_values)
    assert p.hydraulic_gain == pytest.approx((40.0 / 4.5) ** 2)
    assert p.hydraulic_gain == pytest.approx(79.012, abs=5e-4)


def test_replacing_a_diameter_rederives_the_gain():
    p = load_params().replace(output_piston_diameter=8e-3)
    assert p.hydraulic_gain == pytest.approx(25.0)


def test_params_are_immutable():
    p = load_params()
    with pytest.raises(AttributeError):
        p.psa_mass = 1.0


@pytest.mark.parametrize(
    "key, value, fragment",
    [
        ("psa_mass", -3.8e-3, "must be >= 1e-06 kg"),
        ("psa_mass", 0.0, "must be >= 1e-06 kg"),
        ("psa_stiffness", 0.0, "must be >= 1000.0 N/m"),
        ("flexure_stiffness", -1.0, "must be >= 1000.0 N/m"),
        ("flexure_gain", 0.0, "must be >= 0.01"),
        ("hydraulic_gain", -79.02, "must be >= 0.01"),
        ("psa_damping", -1.0, "must be >= 0.0 N*s/m"),
        ("d33", math.nan, "not a finite number"),
        ("psa_stiffness", math.inf, "not a finite number"),
        ("psa_damping", 150, "is a int, expected a float (write 150.0)"),
        ("psa_mass", "3.8 g", "is a str, expected a float"),
        ("flexure_loading", 1.0, "is a float, expected a bool"),
        ("hydraulic_gain", 60.0, "disagrees with the piston diameters"),
    ],
)
def test_bad_values_are_refused_by_name(table_values, key, value, fragment):
    table_values[key] = value
    with pytest.raises(ConfigError) as info:
        ActuatorParams.from_mapping(table_values)
    assert info.value.key == f"model.{key}"
    assert fragment in str(info.value)
    assert str(info.value).startswith(f"model.{key}: ")


def test_missing_key_is_named(table_values):
    del table_values["psa_damping"]
    with pytest.raises(ConfigError, match=r"model\.psa_damping: missing"):
        ActuatorParams.from_mapping(table_values)


def test_unknown_key_is_named(table_values):
    table_values["psa_mas"] = 3.8e-3
    with pytest.raises(ConfigError, match=r"model\.psa_mas: unknown parameter; known: .*psa_mass"):
        ActuatorParams.from_mapping(table_values)


def test_a_refused_replace_keeps_the_old_set():
    p = load_params()
    with pytest.raises(ConfigError, match="psa_mass"):
        p.replace(psa_mass=-1.0)
    assert p.psa_mass == pytest.approx(3.8e-3)


def test_file_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError, match="nope.yaml: cannot read"):
        load_params(missing)
    broken = tmp_path / "broken.yaml"
    broken.write_text("model: [unclosed\n")
    with pytest.raises(ConfigError, match="broken.yaml: not valid YAML"):
        load_params(broken)
    bare = tmp_path / "bare.yaml"
    bare.write_text("model:\n  psa_mass: 1.0\n")  # no node name: rcl refuses it
    with pytest.raises(ConfigError, match="bare.yaml: model.psa_mass: expected a node name"):
        load_params(bare)


def test_an_error_names_the_file_and_the_key(tmp_path, table_values):
    table_values["chamber_depth"] = -4e-3
    path = tmp_path / "full.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"model": table_values}}}))
    with pytest.raises(ConfigError) as info:
        load_params(path)
    assert str(info.value).startswith(f"{path}: model.chamber_depth: -0.004 is out of range")


def section(node: str, text: str) -> str:
    return f"{node}:\n  ros__parameters:\n    model:\n" + "".join(
        f"      {line}\n" for line in text.splitlines()
    )


def test_files_are_laid_over_the_defaults_in_order(tmp_path):
    first, second = tmp_path / "first.yaml", tmp_path / "second.yaml"
    first.write_text(section("actuator_node", "psa_damping: 100.0\npsa_mass: 4.0e-3"))
    second.write_text(section("/**", "psa_damping: 200.0") + section("other_node", "d33: 1.0"))
    p = load_params(first, second)
    assert (p.psa_damping, p.psa_mass) == (200.0, 4.0e-3)
    assert p.psa_stiffness == 50.0e6  # Table 2, from config/actuator.yaml
    assert p.d33 == load_params().d33  # other_node's section is not actuator_node's
    bad = tmp_path / "bad.yaml"
    bad.write_text(section("/**", "chamber_depth: -4.0e-3"))
    with pytest.raises(ConfigError) as info:
        load_params(first, bad, second)
    assert str(info.value).startswith(f"{bad}: model.chamber_depth: -0.004 is out of range")
