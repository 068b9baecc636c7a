r"""The one reader of parameter files (pfh_ros.config.read_parameter_files) held against rcl.

rcl's rules are in ros2/rcl's rcl_yaml_param_parser/src/parse.c (get_value types a scalar,
parse_key builds the node names, find_node keeps one entry per name in the order names first
appear, __validate_name refuses bad names) and rclpy's rclpy/src/rclpy/node.cpp
(_populate_node_parameters_from_rcl_params: "/*" -> "(/\\w+)", "/**" -> "(/\\w+)*", matched
against the node's fully qualified name). The check that counts is the one against rcl
itself: the same files given to real nodes as ``--ros-args --params-file A --params-file B``,
their parameters read back over the parameter services (ListParameters, GetParameters).
"""

from __future__ import annotations

import random
import threading
from pathlib import Path

import pytest
import rosutil

from pfh_ros.config import ConfigError, read_parameter_files

#: Names of the nodes the files are held against (fully qualified).
NODES = ("/actuator_node", "/other_node", "/ns/actuator_node", "/a/b/actuator_node")
#: Node-name keys: every rule of the matching, and names that match none of NODES.
KEYS = (
    "/**",
    "/*",
    "actuator_node",
    "/actuator_node",
    "/**/actuator_node",
    "other_node",
    "ns/actuator_node",
    "/ns/*",
    "/a/**",
    "/**/b/actuator_node",
    "/*/actuator_node",
    "/ns/**/actuator_node",
    "node-x",
    "/nobody",
)
#: Scalars as a file writes them, each typed by rcl in its own way.
SCALARS = (
    "1", "-7", "0x1f", "017", "08", "2.5", "1e3", "-0.0", ".inf", "inf", "true", "yes", "on",
    "Off", "n", "'1.5'", '"true"', "abc", "~", "null", "1_000", "9223372036854775808",
    "[1.0, 2.0]", "[1, 2]", "['a', b]", "[yes, false]",
)  # fmt: skip
PARAMETERS = ("gain", "servo.kp", "servo.ki", "name", "deep.a.b")


def random_file(rng: random.Random) -> str:
    """A parameter file of a few node sections, some nested as namespaces, some repeated."""
    lines = []
    for _ in range(rng.randint(1, 4)):
        key = rng.choice(KEYS)
        nested = key.startswith("ns/") and rng.random() < 0.5
        indent = "  "
        if nested:
            lines += ["ns:", f"  {key[3:]}:"]
            indent = "    "
        else:
            lines.append(f"{key}:")
        lines.append(f"{indent}ros__parameters:")
        for name in rng.sample(PARAMETERS, rng.randint(1, 3)):
            *groups, leaf = name.split(".")
            if groups and rng.random() < 0.5:
                for depth, group in enumerate(groups):
                    lines.append(f"{indent}  {'  ' * depth}{group}:")
                lines.append(f"{indent}  {'  ' * len(groups)}{leaf}: {rng.choice(SCALARS)}")
            else:
                lines.append(f"{indent}  {name}: {rng.choice(SCALARS)}")
    return "\n".join(lines) + "\n"


def rcl_parameters(paths: list[Path], nodes=NODES) -> dict[str, dict]:
    """The parameters real nodes get from ``paths`` given as --params-file, by node, read
    over their parameter services."""
    import rclpy
    from rcl_interfaces.srv import GetParameters, ListParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import parameter_value_to_python

    arguments = ["--ros-args"] + [a for p in paths for a in ("--params-file", str(p))]
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    thread = threading.Thread(target=executor.spin, daemon=True)
    made = []
    try:
        for fqn in nodes:
            namespace, _, name = fqn.rpartition("/")
            node = rclpy.create_node(
                name,
                namespace=namespace or "/",
                context=context,
                cli_args=arguments,
                use_global_arguments=False,
                automatically_declare_parameters_from_overrides=True,
            )
            made.append(node)
            executor.add_node(node)
        probe = rclpy.create_node("parameter_probe", context=context)
        made.append(probe)
        executor.add_node(probe)
        thread.start()

        def call(client, request):
            assert client.wait_for_service(timeout_sec=30.0), client.srv_name
            future = client.call_async(request)
            rosutil.wait_for(future.done, 30.0, what=client.srv_name)
            return future.result()

        result = {}
        for fqn in nodes:
            listed = call(
                probe.create_client(ListParameters, f"{fqn}/list_parameters"),
                ListParameters.Request(),
            )
            names = [
                n
                for n in listed.result.names
                if n not in ("use_sim_time", "start_type_description_service")
            ]
            values = call(
                probe.create_client(GetParameters, f"{fqn}/get_parameters"),
                GetParameters.Request(names=names),
            ).values
            result[fqn] = {
                n: _plain(parameter_value_to_python(v)) for n, v in zip(names, values, strict=True)
            }
        return result
    finally:
        executor.shutdown()
        if thread.is_alive():
            thread.join(timeout=10)
        for node in made:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def _plain(value):
    return list(value) if isinstance(value, (list, tuple)) or hasattr(value, "typecode") else value


def ours(paths: list[Path], nodes=NODES) -> dict[str, dict]:
    return {fqn: read_parameter_files(paths, fqn).values for fqn in nodes}


def write(folder: Path, texts: list[str]) -> list[Path]:
    paths = []
    for i, text in enumerate(texts):
        path = folder / f"params_{i}.yaml"
        path.write_text(text)
        paths.append(path)
    return paths


def test_node_names_wildcards_and_namespaces_pick_the_sections(tmp_path):
    (a,) = write(
        tmp_path,
        [
            "/**:\n  ros__parameters:\n    x: 1\n    y: 1\n"
            "other_node:\n  ros__parameters:\n    x: 2\n"
            "ns:\n  actuator_node:\n    ros__parameters:\n      x: 3\n"
            "/*:\n  ros__parameters:\n    y: 4\n"
        ],
    )
    assert read_parameter_files([a], "actuator_node").values == {"x": 1, "y": 4}
    assert read_parameter_files([a], "/other_node").values == {"x": 2, "y": 4}
    assert read_parameter_files([a], "/ns/actuator_node").values == {"x": 3, "y": 1}


def test_a_name_keeps_the_place_where_it_first_appeared(tmp_path):
    """Every file goes into one table of names (rcl's find_node): /** given again in a later
    file still comes before the actuator_node section of the first."""
    paths = write(
        tmp_path,
        [
            "/**:\n  ros__parameters:\n    x: 1\nactuator_node:\n  ros__parameters:\n    x: 2\n",
            "/**:\n  ros__parameters:\n    x: 3\n    y: 3\n",
        ],
    )
    read = read_parameter_files(paths, "actuator_node")
    assert read.values == {"x": 2, "y": 3}
    assert read.origin == {"x": paths[0], "y": paths[1]}


@pytest.mark.parametrize(
    "text, message",
    [
        ("x: 1\n", "x: expected a node name holding ros__parameters"),
        ("ros__parameters:\n  x: 1\n", "ros__parameters: no node name before it"),
        ("/**:\n  ros__parameters:\n    x:\n", "x: no value"),
        ("/**:\n  ros__parameters:\n    x: []\n", "x: an empty list"),
        ("/**:\n  ros__parameters:\n    x: [1, a]\n", "x: [1, 'a']: the elements of a list"),
        ("/**:\n  ros__parameters:\n    x: &v 1\n    y: *v\n", "aliases are not allowed"),
        ("1node:\n  ros__parameters:\n    x: 1\n", "1node: not a valid node name"),
        ("/n*/node:\n  ros__parameters:\n    x: 1\n", "/n*/node: not a valid node namespace"),
        ("/ns//node:\n  ros__parameters:\n    x: 1\n", "/ns//node: not a valid node namespace"),
        ("- 1\n", "expected node names mapped to ros__parameters"),
        ("/**: [\n", "not valid YAML"),
    ],
)
def test_a_file_rcl_refuses_is_refused_naming_it(tmp_path, text, message):
    (path,) = write(tmp_path, [text])
    with pytest.raises(ConfigError) as error:
        read_parameter_files([path], "actuator_node")
    assert str(error.value).startswith(f"{path}: ") and message in str(error.value)


@pytest.mark.ros
def test_rcl_gives_real_nodes_what_the_reader_gives(tmp_path):
    """A seeded matrix of files (every node-name rule, nested namespaces, repeated names,
    scalars that YAML and rcl type differently, names rcl refuses) read by real nodes and by
    the reader: the same values, or both refuse."""
    rng = random.Random(16)
    outcomes = {"same values": 0, "both refuse": 0}
    for case in range(40):
        folder = tmp_path / str(case)
        folder.mkdir()
        paths = write(folder, [random_file(rng) for _ in range(rng.randint(1, 3))])
        texts = [p.read_text() for p in paths]
        try:
            expected = ours(paths)
        except ConfigError:
            with pytest.raises(Exception, match="(?i)pars"):
                rcl_parameters(paths)
            outcomes["both refuse"] += 1
            continue
        assert expected == rcl_parameters(paths), texts
        outcomes["same values"] += 1
    assert outcomes["same values"] >= 20, outcomes


@pytest.mark.ros
@pytest.mark.parametrize(
    "text",
    [
        "1node:\n  ros__parameters:\n    x: 1\n",
        "/n*/node:\n  ros__parameters:\n    x: 1\n",
        "/ns//node:\n  ros__parameters:\n    x: 1\n",
        "node-x:\n  ros__parameters:\n    x: 1\n",
        "/**:\n  ros__parameters:\n    x: [1, a]\n",
        "/**:\n  ros__parameters:\n    x: &v 1\n    y: *v\n",
        "/**:\n  ros__parameters:\n    x:\n",
    ],
)
def test_rcl_refuses_what_the_reader_refuses(tmp_path, text):
    import rclpy

    paths = write(tmp_path, [text])
    with pytest.raises(ConfigError):
        read_parameter_files(paths, "actuator_node")
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(Exception, match="(?i)pars"):
            rclpy.create_node(
                "actuator_node",
                context=context,
                cli_args=["--ros-args", "--params-file", str(paths[0])],
                use_global_arguments=False,
            )
    finally:
        rclpy.try_shutdown(context=context)


#: Actuator parameter files as users combine them: every node-name rule, another node's
#: section, a name given again in the later file.
ACTUATOR_FILES = (
    "/**:\n  ros__parameters:\n    rate_hz: 2000.0\n"
    "    model: {d33: 3.0e-10}\n    servo: {kp: 0.5, stage: apa}\n"
    "other_node:\n  ros__parameters:\n    rate_hz: 500.0\n"
    "    model: {d33: 9.0e-10, psa_damping: 9.0}\n    servo: {kp: 0.9}\n"
    "/*:\n  ros__parameters:\n    servo: {ki: 50.0}\n    v_max: 120.0\n",
    "/**/actuator_node:\n  ros__parameters:\n    model: {psa_damping: 120.0}\n"
    "    servo: {kp: 0.2}\n"
    "/**:\n  ros__parameters:\n    rate_hz: 4000.0\n    servo:\n      kp: 0.3\n"
    "ns:\n  actuator_node:\n    ros__parameters:\n      v_max: 80.0\n",
)


@pytest.fixture(scope="module")
def actuator_files(tmp_path_factory):
    return write(tmp_path_factory.mktemp("actuator"), list(ACTUATOR_FILES))


@pytest.fixture(scope="module")
def actuator_node_parameters(actuator_files):
    """What actuator_node runs with, started with the files, read over its service."""
    from rcl_interfaces.srv import GetParameters, ListParameters
    from rclpy.parameter import parameter_value_to_python

    arguments = [a for p in actuator_files for a in ("--params-file", str(p))]
    node = rosutil.start([rosutil.executable("actuator_node"), "--ros-args", *arguments])
    try:
        with rosutil.spinning_node("parameter_files_probe") as probe:

            def call(kind, service, request):
                client = probe.create_client(kind, f"/actuator_node/{service}")
                assert client.wait_for_service(timeout_sec=60.0), "actuator_node did not start"
                future = client.call_async(request)
                rosutil.wait_for(future.done, 30.0, what=service)
                return future.result()

            names = call(ListParameters, "list_parameters", ListParameters.Request()).result.names
            values = call(GetParameters, "get_parameters", GetParameters.Request(names=names))
    finally:
        status, _, err = rosutil.stop(node)
    assert status == 0 and "Traceback" not in err, err
    return {n: parameter_value_to_python(v) for n, v in zip(names, values.values, strict=True)}


def held_against(node: dict, params, device, servo) -> None:
    """Every model.*, servo.* and device setting the node runs with is the tool's."""
    for prefix, settings in (("model.", params), ("servo.", servo), ("", device)):
        for name in settings.specs():
            assert node[prefix + name] == getattr(settings, name), prefix + name


@pytest.mark.ros
def test_the_actuator_loaders_read_what_actuator_node_runs_with(
    actuator_files, actuator_node_parameters
):
    from pfh_ros.device_settings import load_actuator_file
    from pfh_ros.model.params import load_params
    from pfh_ros.servo import load_servo_settings

    node = actuator_node_parameters
    assert (node["servo.kp"], node["rate_hz"], node["model.d33"]) == (0.2, 4000.0, 3.0e-10)
    params, device = load_actuator_file(*actuator_files)
    held_against(node, params, device, load_servo_settings(*actuator_files))
    assert load_params(*actuator_files) == params


@pytest.mark.ros
def test_pfh_sim_reads_what_actuator_node_runs_with(
    actuator_files, actuator_node_parameters, monkeypatch
):
    from pfh_ros.cli import sim as sim_cli

    seen = {}

    def capture(params, servo, shape, duration, rate, device, hold):
        seen.update(params=params, servo=servo, device=device)
        raise SystemExit(0)

    monkeypatch.setattr(sim_cli, "simulate_servo", capture)
    with pytest.raises(SystemExit):
        sim_cli.main(["--servo", *(a for p in actuator_files for a in ("--params", str(p)))])
    held_against(actuator_node_parameters, seen["params"], seen["device"], seen["servo"])


@pytest.mark.ros
def test_pfh_fit_reads_what_actuator_node_runs_with(
    actuator_files, actuator_node_parameters, monkeypatch
):
    from pfh_ros.cli import fit as fit_cli
    from pfh_ros.model.params import ActuatorParams

    seen = {}

    def capture(samples, base, *args, **kwargs):
        seen["base"] = base
        raise SystemExit(0)

    monkeypatch.setattr(fit_cli, "load_samples", lambda *args: None)
    monkeypatch.setattr(fit_cli, "fit", capture)
    with pytest.raises(SystemExit):
        fit_cli.main(["bag", *(a for p in actuator_files for a in ("--params", str(p)))])
    node = actuator_node_parameters
    assert isinstance(seen["base"], ActuatorParams)
    for name in ActuatorParams.specs():
        assert node["model." + name] == getattr(seen["base"], name), name


@pytest.mark.ros
def test_pfh_experiment_reads_foxglove_nodes_files_as_rcl(tmp_path):
    """pfh-experiment passes the nodes' files to them as --params-file; the one it reads
    itself, foxglove_node's, for the address it prints, it reads as rcl gives them."""
    from pfh_ros.cli.experiment import live_endpoint
    from pfh_ros.config import package_parameters

    paths = write(
        tmp_path,
        [
            "/**:\n  ros__parameters:\n    port: 9001\n"
            "actuator_node:\n  ros__parameters:\n    host: 10.0.0.1\n",
            "/**/foxglove_node:\n  ros__parameters:\n    host: 127.0.0.2\n"
            "/**:\n  ros__parameters:\n    port: 9002\n"
            "other_node:\n  ros__parameters:\n    port: 9003\n",
        ],
    )
    rcl = {
        **package_parameters("foxglove.yaml", "foxglove_node"),
        **rcl_parameters(paths, ["/foxglove_node"])["/foxglove_node"],
    }
    assert live_endpoint(paths) == (rcl["host"], rcl["port"]) == ("127.0.0.2", 9002)
