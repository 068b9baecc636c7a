"""``pfh-experiment``: the paper's experiment, logged, in one command.

(Over 500 lines: one sequence, start, wait, record, stop, analyse, for three experiments, the
paper's, --servo and --identify, on two clocks, wall and --fast. Its node processes are in
:mod:`pfh_ros.cli.processes`, the identification preset in
:mod:`pfh_ros.waveform.identification`.)

It does what ``launch/experiment.launch.py`` does on a full ROS 2 install, and then analyses
the bag: start recorder_node, actuator_node and waveform_node (the generator waiting), wait
until the recorder subscribes to every topic of the experiment and the actuator publishes,
start the waveform, record for ``duration``, wait until the recorder has the other nodes'
parameters, stop the nodes with SIGINT (the recorder last, so that it finishes the bag with
everything), then print Table 3 of the recording and write its
Fig. 2 beside the bag. With ``--identify`` the waveform is the identification drive of
:mod:`pfh_ros.waveform.identification`, recorded for its length, and the bag is for ``pfh-fit``.
With ``--live``, foxglove_node runs beside the nodes and the address to open in the Foxglove
app is printed (docs/foxglove.md).

The nodes run in the caller's ROS domain; set ``ROS_DOMAIN_ID`` to keep them apart from
another experiment. Defaults: ``config/experiment.yaml``.

The nodes never outlive it. They run in a process group of their own (a Ctrl-C at the terminal
reaches pfh-experiment alone, which stops them in order), each started through
:mod:`pfh_ros.cli.supervised`, so that the system sends it SIGTERM if pfh-experiment dies (even
by SIGKILL). SIGINT, SIGTERM or SIGHUP to pfh-experiment stops the nodes as the end of the
recording does, prints the bag's path and exits with 128 + the signal's number, without the
analysis; any exit kills what is left in the group.
"""

from __future__ import annotations

import argparse
import math
import signal
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from pfh_ros.cli.output import closed_stdout_ok
from pfh_ros.cli.processes import Interrupted, Nodes, node_command
from pfh_ros.config import (
    ACTUATOR_NODE,
    FOXGLOVE_NODE,
    ConfigError,
    config_path,
    node_parameters,
)
from pfh_ros.nodes import stopping
from pfh_ros.settings import Settings, param
from pfh_ros.waveform.identification import write_identify_preset

if TYPE_CHECKING:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node


@dataclass(frozen=True)
class ExperimentSettings(Settings):
    """pfh-experiment's own settings (``config/experiment.yaml``); the nodes take theirs
    from their own files."""

    FILE: ClassVar[str] = "experiment.yaml"

    duration: float = param(
        "recorded time of the waveform", "s", minimum=0.0, exclusive_minimum=True
    )
    output_folder: str = param("where the bag folder is created")
    startup_timeout: float = param(
        "how long the nodes may take to start and discover each other",
        "s",
        minimum=0.0,
        exclusive_minimum=True,
    )
    stop_timeout: float = param(
        "how long a node may take to exit after SIGINT", "s", minimum=0.0, exclusive_minimum=True
    )
    servo_position_pp: float = param(
        "--servo: peak to peak of the position sine of the servoed stage",
        "m",
        minimum=0.0,
        exclusive_minimum=True,
    )
    servo_position_offset: float = param("--servo: offset (mean) of the position sine", "m")
    servo_frequency: float = param(
        "--servo: frequency of the position sine", "Hz", minimum=0.0, exclusive_minimum=True
    )


#: The same by name (derived from :class:`ExperimentSettings`).
EXPERIMENT_SPECS = ExperimentSettings.specs()
#: The topics the recorder must have subscribed to before the waveform starts.
EXPERIMENT_TOPICS = (
    "/voltage_cmd",
    "/generator_output",
    "/applied_voltage",
    "/stage_displacements",
)
#: The same for the closed-loop experiment (--servo).
SERVO_TOPICS = (
    "/position_cmd",
    "/servo_reference",
    "/applied_voltage",
    "/stage_displacements",
)
RECORDER = "recorder_node"
#: --fast: where the simulated clock starts (s; actuator_node's clock.start_time).
FAST_START = 1.0
#: --fast: the subscriptions actuator_node waits for before its first sample (the recorder's to
#: stage_displacements, applied_voltage and /clock twice, its own and rclpy's; waveform_node's
#: rclpy /clock) and those waveform_node waits for before its first message (actuator_node's
#: and the recorder's to voltage_cmd, the recorder's to generator_output; --servo: no
#: generator_output).
FAST_ACTUATOR_SUBSCRIBERS = 5
FAST_WAVEFORM_SUBSCRIBERS = {False: 3, True: 2}
#: Recorded time after the identification drive ends (s): the last hold's settling.
IDENTIFY_TAIL = 0.5


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pfh-experiment",
        description="Run the paper's experiment (waveform_node -> actuator_node, recorded by "
        "recorder_node), then print Table 3 of the bag and write its Fig. 2. Options left out "
        "come from config/experiment.yaml; the nodes take their own config/ files unless "
        "given others.",
    )
    parser.add_argument(
        "--duration", type=float, metavar="S", help="recorded time (default: experiment.yaml)"
    )
    parser.add_argument(
        "--output", type=Path, metavar="DIR", help="folder for the bag (default: experiment.yaml)"
    )
    parser.add_argument("--name", help="bag name (default: the recorder's timestamped name)")
    parser.add_argument(
        "--actuator-params",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="parameter file for actuator_node (again: a further --params-file over it)",
    )
    parser.add_argument(
        "--waveform-params",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="parameter file for waveform_node (again: a further --params-file over it)",
    )
    parser.add_argument(
        "--recorder-params",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="parameter file for recorder_node (again: a further --params-file over it)",
    )
    parser.add_argument(
        "--servo",
        action="store_true",
        help="the closed-loop experiment: actuator_node in servo mode, waveform_node's sine "
        "(servo_position_* of experiment.yaml, in m) on position_cmd; the tracking is reported",
    )
    parser.add_argument(
        "--json", action="store_true", help="print Table 3 as JSON (as pfh-sim --json)"
    )
    parser.add_argument(
        "--identify",
        action="store_true",
        help="play the identification drive of config/identify.yaml (its CSV and waveform "
        "parameter file are written to the output folder) and record it for pfh-fit",
    )
    parser.add_argument(
        "--fast",
        action="store_true",
        help="run on simulated time as fast as the machine allows: actuator_node is the clock, "
        "in lockstep with waveform_node, the recorder logs simulated times; the same bag on "
        "any machine, at any load (docs/simtime.md)",
    )
    parser.add_argument(
        "--live",
        action="store_true",
        help="run foxglove_node too and print the address to open in Foxglove",
    )
    parser.add_argument(
        "--foxglove-params",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="parameter file for foxglove_node (again: a further --params-file over it)",
    )
    return parser


def live_endpoint(params: Sequence[Path] = ()) -> tuple[str, int]:
    """The host and port foxglove_node listens on with its settings: the package's
    config/foxglove.yaml, and what the files of ``params`` give the node over it (read as rcl
    reads them, :func:`~pfh_ros.config.node_parameters`); port 0: any free one."""
    settings = node_parameters("foxglove.yaml", params, FOXGLOVE_NODE).values
    return settings["host"], settings["port"]


def free_port(host: str) -> int:
    """A port free on ``host`` now, as the system picks one for port 0."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def live_address(host: str, port: int) -> str:
    """What to open in the Foxglove app to watch foxglove_node on ``host``:``port``."""
    layout = config_path("pfh_layout.json", kind="config/foxglove")
    return (
        f"live view: in Foxglove, open a connection to ws://{host}:{port}"
        f" and import the layout {layout}"
    )


def check_bag_name(name: str, output: Path) -> None:
    """A ``--name`` that is a plain name, not yet taken in ``output``; ConfigError if not."""
    if not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name:
        raise ConfigError(
            "--name", f"{name!r}: a bag name, without a path (the bag goes in --output)"
        )
    if (output / name).exists():
        raise ConfigError("--name", f"{output / name} exists already: choose another name")


def _wait_until_ready(
    node: Node,
    executor: SingleThreadedExecutor,
    deadline: float,
    nodes: Nodes,
    topics: Sequence[str] = EXPERIMENT_TOPICS,
) -> None:
    """Until the recorder subscribes to every experiment topic, the actuator publishes and the
    generator's ~/start is served; raises RuntimeError naming what is missing at the deadline."""

    def missing() -> list[str]:
        absent = [
            t
            for t in topics
            if not any(i.node_name == RECORDER for i in node.get_subscriptions_info_by_topic(t))
        ]
        return [f"the recorder's subscription to {t}" for t in absent] + (
            []
            if node.count_publishers("/stage_displacements")
            else ["actuator_node's stage_displacements"]
        )

    if not nodes.spin_until(executor, lambda: not missing(), deadline):
        raise RuntimeError("not ready: " + ", ".join(missing()))


def _trigger(
    probe: Node,
    executor: SingleThreadedExecutor,
    deadline: float,
    nodes: Nodes,
    settings: ExperimentSettings,
    service: str,
) -> Any:
    """Call the std_srvs/Trigger ``service`` once it appears (RuntimeError naming it if not by
    the deadline); its response, None if none came within ``startup_timeout``."""
    from std_srvs.srv import Trigger

    client = probe.create_client(Trigger, service)
    if not nodes.spin_until(executor, client.service_is_ready, deadline):
        node, name = service.strip("/").split("/", 1)
        raise RuntimeError(f"{node}'s ~/{name} service did not appear")
    future = client.call_async(Trigger.Request())
    nodes.spin_until(executor, future.done, time.monotonic() + settings.startup_timeout)
    return future.result()


class Reports:
    """The latest /diagnostics values of actuator_node and the recorder, as the probe hears
    them."""

    def __init__(self, probe: Node):
        from diagnostic_msgs.msg import DiagnosticArray

        self.actuator: dict[str, str] = {}
        self.recorder: dict[str, str] = {}
        probe.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name.endswith("actuator_node: actuator"):
                self.actuator.update({kv.key: kv.value for kv in status.values})
            elif status.name.endswith(f"{RECORDER}: recorder"):
                self.recorder.update({kv.key: kv.value for kv in status.values})


def _wait_for_parameters(
    executor: SingleThreadedExecutor, nodes: Nodes, settings: ExperimentSettings, reports: Reports
) -> None:
    """Until the recorder has stored the other nodes' parameters (its diagnostics'
    ``parameters_pending`` empty): a short run, --fast above all, can end before they
    answered. Past ``startup_timeout`` the bag records them as unavailable, and a line says so."""
    pending = reports.recorder.get
    if not nodes.spin_until(
        executor,
        lambda: pending("parameters_pending") == "",
        time.monotonic() + settings.startup_timeout,
    ):
        print(
            "pfh-experiment: the recorder has no parameters of "
            f"{pending('parameters_pending', 'the nodes (no diagnostics)')}; the bag says so",
            file=sys.stderr,
        )


def _run_live(
    probe: Node,
    executor: SingleThreadedExecutor,
    deadline: float,
    nodes: Nodes,
    settings: ExperimentSettings,
) -> None:
    """Start the waveform (~/start) and record for ``duration`` of wall-clock time."""
    result = _trigger(probe, executor, deadline, nodes, settings, "/waveform_node/start")
    if result is None or not result.success:
        raise RuntimeError(f"waveform_node did not start: {result and result.message}")
    print(f"pfh-experiment: recording {settings.duration:g} s", file=sys.stderr)
    nodes.spin_until(executor, lambda: False, time.monotonic() + settings.duration)


def fast_samples(duration: float, rate_hz: float) -> int:
    """The samples a --fast run of ``duration`` publishes on each topic: the first at the
    start, then one a period up to the first at or after the end (where ~/run_to stops)."""
    return math.ceil(duration * rate_hz - 1e-6) + 1


def _run_fast(
    probe: Node,
    executor: SingleThreadedExecutor,
    deadline: float,
    nodes: Nodes,
    settings: ExperimentSettings,
    reports: Reports,
    topics: Sequence[str],
    expected: int,
) -> None:
    """--fast: run actuator_node's clock to the end (~/run_to), wait until it stands there (at
    the first sample at or after it) with the last sample answered (its diagnostics say so),
    then until the recorder has the ``expected`` messages (its diagnostics)."""
    end = FAST_START + settings.duration
    state, recorder = reports.actuator, reports.recorder
    # The recorder's readers matched from their own side too: a writer can count a reader
    # that has not matched it yet, and the first samples would be lost to it.
    if not nodes.spin_until(
        executor,
        lambda: (
            recorder.get("unmatched") == ""
            and set(recorder.get("topics", "").split()).issuperset(topics)
        ),
        deadline,
    ):
        raise RuntimeError(
            "the recorder's subscriptions have not matched their publishers: "
            f"{recorder.get('unmatched', 'no diagnostics')}"
        )
    result = _trigger(probe, executor, deadline, nodes, settings, "/actuator_node/run_to")
    if result is None or not result.success:
        raise RuntimeError(f"actuator_node did not run: {result}")
    print(
        f"pfh-experiment: running {settings.duration:g} s of simulated time as fast as it can",
        file=sys.stderr,
    )
    nodes.spin_until(
        executor,
        lambda: (
            state.get("clock_state") == "paused"
            and float(state.get("simulated_time_s", "-inf")) >= end - 1e-6
        ),
        math.inf,
    )
    if not nodes.spin_until(
        executor,
        lambda: state.get("lockstep_answered") == "true",
        time.monotonic() + settings.startup_timeout,
    ):
        raise RuntimeError("waveform_node did not answer the last sample")
    # The clock never ran more than clock.max_lead ahead of the recorder; the last samples
    # may still be on their way to it: every one in the bag before the nodes stop.
    if not nodes.spin_until(
        executor,
        lambda: recorder.get("messages") == str(expected),
        time.monotonic() + settings.startup_timeout,
    ):
        raise RuntimeError(
            f"the recorder recorded {recorder.get('messages', 'no')} of the {expected} messages"
        )
    print(
        f"pfh-experiment: done at {state['achieved_real_time_factor']} times real time "
        "(the last second)",
        file=sys.stderr,
    )


def run(args: argparse.Namespace, settings: dict) -> tuple[Path | None, str | None]:
    """Run the nodes and record as ``settings`` say; returns the bag folder and, if a signal
    stopped the recording, its name (the bag folder None if the signal came before the
    recorder made one)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    output = Path(settings.output_folder).expanduser().resolve()
    output.mkdir(parents=True, exist_ok=True)
    before = {p for p in output.iterdir()}
    nodes = Nodes(settings.stop_timeout)
    recorder_overrides = [f"output_folder:={output}"] + (
        [f"bag_name:={args.name}"] if args.name else []
    )
    actuator_overrides: list[str] = []
    # The first value once actuator_node publishes (active: else it refuses the value with a
    # WARN) and the recorder takes the stage; a ~/start before it begins the run with it.
    waveform_start = ["autostart:=false", "start_topics:=[stage_displacements]"]
    waveform_overrides: list[str] = []
    remaps: list[str] = []
    topics = EXPERIMENT_TOPICS
    if args.servo:
        topics = SERVO_TOPICS
        recorder_overrides.append(
            "topics:=[" + ", ".join(f'"{t}"' for t in (*SERVO_TOPICS, "/diagnostics")) + "]"
        )
        actuator_overrides.append("servo.enabled:=true")
        # waveform_node's sine in metres, on position_cmd: gain 1, clamped to [0, 1] m
        waveform_overrides = [
            "waveform:=sine",
            f"amplitude_pp:={settings.servo_position_pp!r}",
            f"offset:={settings.servo_position_offset!r}",
            f"frequency:={settings.servo_frequency!r}",
            "amplifier_gain:=1.0",
            "out_min:=0.0",
            "out_max:=1.0",
        ]
        remaps.append("voltage_cmd:=position_cmd")
    if args.fast:
        end = FAST_START + settings.duration
        recorder_overrides += [
            "use_sim_time:=true",
            "topics:=[" + ", ".join(f'"{t}"' for t in topics) + "]",  # no /diagnostics
            "queue_depth:=10000",
            "diagnostics_period:=0.1",  # the end is seen sooner
        ]
        actuator_overrides += [
            "clock.publish:=true",
            "clock.real_time_factor:=0.0",
            "clock.period:=0.0",
            f"clock.start_time:={FAST_START!r}",
            "clock.start_paused:=true",
            f"clock.start_subscribers:={FAST_ACTUATOR_SUBSCRIBERS}",
            f"clock.run_until:={end!r}",
            "lockstep.enabled:=true",
            f"lockstep.topics:=[{'position_cmd' if args.servo else 'voltage_cmd'}]",
            "lockstep.answer_every:=1",
            f"clock.followers:=[/{RECORDER}/recorded_until]",  # never far ahead of the bag
        ]
        # the clock's start_subscribers and lockstep order the start: the device is active
        # before the clock's first sample, and the waveform answers it
        waveform_start = [
            "autostart:=true",
            "use_sim_time:=true",
            f"start_subscribers:={FAST_WAVEFORM_SUBSCRIBERS[args.servo]}",
        ]
    interrupted = None
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    probe = rclpy.create_node("pfh_experiment")
    executor = SingleThreadedExecutor()
    executor.add_node(probe)
    try:
        nodes.start(
            RECORDER, node_command("recorder_node", args.recorder_params, *recorder_overrides)
        )
        nodes.start(
            "actuator_node",
            node_command("actuator_node", args.actuator_params, *actuator_overrides),
        )
        nodes.start(
            "waveform_node",
            node_command(
                "waveform_node",
                args.waveform_params,
                *waveform_start,
                *waveform_overrides,
                remaps=remaps,
            ),
        )
        if args.live:
            host, port = live_endpoint(args.foxglove_params)
            port = port or free_port(host)
            nodes.start(
                "foxglove_node",
                node_command("foxglove_node", args.foxglove_params, f"port:={port}"),
            )
            print(f"pfh-experiment: {live_address(host, port)}", file=sys.stderr)
        reports = Reports(probe)
        deadline = time.monotonic() + settings.startup_timeout
        _wait_until_ready(probe, executor, deadline, nodes, topics)
        if args.fast:
            rate = node_parameters("actuator.yaml", args.actuator_params, ACTUATOR_NODE)
            samples = fast_samples(settings.duration, rate.values["rate_hz"])
            _run_fast(
                probe, executor, deadline, nodes, settings, reports, topics, len(topics) * samples
            )
        else:
            _run_live(probe, executor, deadline, nodes, settings)
        _wait_for_parameters(executor, nodes, settings, reports)
    except Interrupted as exc:
        interrupted = exc.reason
    except BaseException:
        _stop(nodes, executor, probe)
        raise
    return _finish(nodes, executor, probe, output, before, interrupted)


def _stop(nodes: Nodes, executor: SingleThreadedExecutor, probe: Node) -> dict[str, int]:
    """Stop the nodes (the recorder last, so that its bag has everything) and the probe."""
    import rclpy

    status = nodes.stop(first=("waveform_node", "actuator_node"))
    executor.shutdown()
    probe.destroy_node()
    rclpy.try_shutdown()
    return status


def _finish(
    nodes: Nodes,
    executor: SingleThreadedExecutor,
    probe: Node,
    output: Path,
    before: set[Path],
    interrupted: str | None,
) -> tuple[Path | None, str | None]:
    """Stop everything; the new bag and ``interrupted`` (see :func:`run`)."""
    status = _stop(nodes, executor, probe)
    created = sorted(p for p in output.iterdir() if p not in before and p.is_dir())
    if interrupted is not None:
        return (created[0] if len(created) == 1 else None), interrupted
    bad = {name: code for name, code in status.items() if code != 0}
    if bad:
        raise RuntimeError(f"nodes did not exit cleanly: {bad}")
    if len(created) != 1:
        raise RuntimeError(f"expected one new bag in {output}, found {[p.name for p in created]}")
    return created[0], None


@closed_stdout_ok
def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``pfh-experiment``: ``argv`` the arguments after the program's name
    (default: :data:`sys.argv`'s); returns the exit status (2 for bad options, 1 when the
    experiment fails)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    stopping.catch(deferred=True)
    overrides = {
        "duration": args.duration,
        "output_folder": None if args.output is None else str(args.output),
    }
    try:
        settings = ExperimentSettings.load(overrides=overrides)
        for path in (
            *args.actuator_params,
            *args.waveform_params,
            *args.recorder_params,
            *args.foxglove_params,
        ):
            if not path.is_file():
                raise ConfigError(str(path), "no such file")
        if args.name is not None:
            check_bag_name(args.name, Path(settings.output_folder).expanduser().resolve())
        if args.live:
            live_endpoint(args.foxglove_params)  # a file it cannot read fails here, not later
        if args.identify:
            if args.servo:
                raise ConfigError("--identify", "not with --servo (it drives the voltage)")
            if args.waveform_params:
                raise ConfigError("--waveform-params", "not with --identify (it plays its own)")
            folder = Path(settings.output_folder).expanduser()
            preset, length = write_identify_preset(folder)
            args.waveform_params = [preset]
            if args.duration is None:
                settings = settings.replace(duration=length + IDENTIFY_TAIL)
    except (ConfigError, OSError) as exc:
        parser.exit(2, f"pfh-experiment: error: {exc}\n")
    try:
        bag, interrupted = run(args, settings)
    except (OSError, RuntimeError) as exc:
        parser.exit(1, f"pfh-experiment: failed: {exc}\n")
    if interrupted is not None:
        where = f"bag: {bag}" if bag is not None else "no bag was made"
        print(f"pfh-experiment: stopped by {interrupted}, the nodes stopped; {where}")
        return 128 + signal.Signals[interrupted].value
    if args.identify:
        print(f"bag: {bag}\nfit it: pfh-fit {bag}")
        return 0
    from pfh_ros.cli.analyze import main as analyze

    figure = bag / "fig2.png"
    status = analyze([str(bag), "--plot", str(figure)] + (["--json"] if args.json else []))
    print(f"bag: {bag}\nFig. 2: {figure}", file=sys.stderr if args.json else sys.stdout)
    return status


if __name__ == "__main__":
    sys.exit(main())
