"""The servo's settings (ROS parameters ``servo.*``), pure: :class:`ServoSettings`, their
specs and :func:`load_servo_settings`, which reads them from actuator parameter files. Their
defaults are in ``config/actuator.yaml`` (designed by ``pfh-tune`` on the paper's model) and
``config/actuator_realistic.yaml`` (by ``pfh-tune`` on the realistic preset)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pfh_ros.compensation import FRICTIONS
from pfh_ros.config import ACTUATOR_NODE, ConfigError, node_parameters
from pfh_ros.model.names import STAGES
from pfh_ros.settings import Settings, param

SECTION = "servo"
PREFIX = SECTION + "."
FEEDFORWARDS: tuple[str, ...] = ("none", "static", "hysteresis")
ANTI_WINDUPS: tuple[str, ...] = ("reach", "conditional", "none")


@dataclass(frozen=True)
class ServoSettings(Settings):
    """The servo's settings (ROS parameters ``servo.*``), validated."""

    enabled: bool = param("servo mode at start: the target is a position, not a voltage")
    stage: str = param("the stage whose position is servoed", choices=STAGES)
    kp: float = param(
        "proportional gain: metres asked of the plant per metre of error",
        minimum=0.0,
        maximum=100.0,
    )
    ki: float = param(
        "integral gain: metres per second asked per metre of error",
        "1/s",
        minimum=0.0,
        maximum=100000.0,
    )
    kd: float = param(
        "derivative gain on the measurement: metres asked per metre/second",
        "s",
        minimum=0.0,
        maximum=1.0,
    )
    derivative_filter: float = param(
        "time constant of the derivative's first-order filter", "s", minimum=0.0, maximum=1.0
    )
    anti_windup: str = param(
        "conditional: the integrator stops while the output is limited and the error "
        "drives it further; reach: and the friction feed-forward stops learning, and once the "
        "reference turns back from beyond where the limited drive left the stage the loop "
        "holds that position until the reference returns to it; none: a plain integrator",
        choices=ANTI_WINDUPS,
    )
    feedforward: str = param(
        "none: feedback only; static: the reference through the inverse static gain; "
        "hysteresis: and through the inverse hysteresis where a hysteresis model is on",
        choices=FEEDFORWARDS,
    )
    inverse_dynamics: bool = param(
        "the feed-forward also inverts the model's lowest mode (velocity and acceleration "
        "of the reference)"
    )
    max_velocity: float = param(
        "velocity limit of the motion profile toward a position target; 0 = none",
        "m/s",
        minimum=0.0,
        maximum=1000.0,
    )
    max_acceleration: float = param(
        "acceleration limit of the motion profile; 0 = none (both 0: a step)",
        "m/s^2",
        minimum=0.0,
        maximum=1.0e6,
    )
    friction: str = param(
        "none: no friction compensation; coulomb: the seal's Coulomb friction fed forward "
        "along the reference's velocity (where the model has it)",
        choices=FRICTIONS,
    )
    friction_velocity_band: float = param(
        "small-velocity band of the friction feed-forward's smooth sign",
        "m/s",
        minimum=1e-9,
        maximum=10.0,
    )
    friction_adaptation: float = param(
        "rate at which the friction feed-forward learns the friction from the error along the "
        "motion; 0 = as configured",
        "1/s",
        minimum=0.0,
        maximum=10000.0,
    )
    friction_error_gain: float = param(
        "the tracking error times this is added to the reference's velocity in the friction "
        "feed-forward's sign: at rest it pushes toward the target",
        "1/s",
        minimum=0.0,
        maximum=100000.0,
    )
    mode_filter_damping: float = param(
        "damping ratio of the mode filter's poles at the model's lowest mode, on the feedback; "
        "0 = no filter",
        minimum=0.0,
        maximum=2.0,
    )
    allow_nonzero_velocity_at_trajectory_end: bool = param(
        "joint_trajectory_controller's rule: take a trajectory whose last point moves "
        "(false: it is refused)"
    )
    interpolate_from_desired_state: bool = param(
        "joint_trajectory_controller's rule: a trajectory starts from the reference "
        "(false: from the measured position and velocity)"
    )
    max_trajectory_points: int = param(
        "the most points a joint_trajectory may have; a longer one is refused unread",
        minimum=1,
        maximum=1_000_000,
    )

    @property
    def stage_index(self) -> int:
        """Index of the servoed stage in :data:`~pfh_ros.model.names.STAGES`."""
        return STAGES.index(self.stage)


#: The servo's settings by name (derived from :class:`ServoSettings`).
SERVO_SPECS = ServoSettings.specs()


def load_servo_settings(*paths: str | Path, node: str = ACTUATOR_NODE) -> ServoSettings:
    """The ``servo.*`` settings that actuator parameter files give ``node``, read as rcl reads
    them (:func:`~pfh_ros.config.read_parameter_files`) over the defaults of
    ``config/actuator.yaml`` (a file without them, as ``actuator_realistic.yaml``, leaves the
    defaults), validated; an error names the file that gave the key."""
    given = node_parameters("actuator.yaml", paths, node)
    try:
        return ServoSettings.from_mapping(given.under(PREFIX), PREFIX)
    except ConfigError as exc:
        raise given.located(exc) from None
