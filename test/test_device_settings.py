"""What a parameter change would make of actuator_node's model and settings
(pfh_ros/device_settings.py's ``proposed``), without DDS: each part changes only when a name of
its own changes, to the value given, and a bad value or a model that cannot be stepped is a
ConfigError naming it, as a start refuses it."""

from __future__ import annotations

import pytest

from pfh_ros.config import ACTUATOR_NODE, ConfigError, package_parameters
from pfh_ros.device_settings import DEVICE_SPECS, DeviceSettings, proposed
from pfh_ros.model.params import load_params
from pfh_ros.servo import load_servo_settings


@pytest.fixture(scope="module")
def current():
    values = package_parameters("actuator.yaml", ACTUATOR_NODE)
    settings = DeviceSettings.from_mapping({k: values[k] for k in DEVICE_SPECS})
    return load_params(), settings, load_servo_settings()


def test_nothing_of_its_own_changes_nothing(current):
    assert proposed(*current, {}) == (None, None, None)
    assert proposed(*current, {"clock.publish": True, "lockstep.topics": ["x"]}) == (
        None,
        None,
        None,
    )


def test_a_model_parameter_changes_the_model_only(current):
    params, settings, servo = proposed(*current, {"model.psa_mass": 2.5})
    assert settings is None and servo is None
    assert params.psa_mass == 2.5
    assert params.replace(psa_mass=current[0].psa_mass) == current[0]


def test_a_setting_changes_the_settings_only(current):
    params, settings, servo = proposed(*current, {"rate_hz": 2000.0, "v_max": 120.0})
    assert params is None and servo is None
    assert (settings.rate_hz, settings.v_max) == (2000.0, 120.0)
    assert settings.replace(rate_hz=current[1].rate_hz, v_max=current[1].v_max) == current[1]


def test_a_servo_setting_changes_the_servo_only(current):
    params, settings, servo = proposed(*current, {"servo.enabled": not current[2].enabled})
    assert params is None and settings is None
    assert servo.enabled is not current[2].enabled
    assert servo.replace(enabled=current[2].enabled) == current[2]


@pytest.mark.parametrize(
    ("changes", "named"),
    [
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"v_max": -100.0}, "v_max"),  # below v_min: the check between fields
        ({"model.psa_mass": -1.0}, "model.psa_mass"),
        ({"model.psa_stiffness": 1e308}, "model"),  # overflows when discretised
    ],
)
def test_a_bad_value_is_refused_naming_it(current, changes, named):
    with pytest.raises(ConfigError) as caught:
        proposed(*current, changes)
    assert caught.value.key.startswith(named)
