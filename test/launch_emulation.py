"""``ros2 launch`` emulated for the tests: launch and launch_ros do not install here, so the
launch file is loaded against stand-ins of the classes it uses, and each node's command line is
built as launch_ros builds it, to be run as launch runs it.

Followed, at ros2/launch_ros and ros2/launch branch ``jazzy``:

- ``launch_ros/launch_ros/actions/node.py`` lines 200-220 (``Node.__init__``: the executable in
  the package, ``arguments``, then ``--ros-args`` and ``-r __node:=<name>``) and 383-470
  (``_perform_substitutions``: each parameter file as ``--params-file <path>``, each dict
  written by ``_create_params_file_from_dict`` (366-375) to a temporary file under
  ``{<node name>: {ros__parameters: ...}}``, then the remappings as ``-r from:=to``).
- ``launch_ros/launch_ros/utilities/evaluate_parameters.py`` lines 43-110: a dict value made
  of substitutions is the substituted text read as YAML (``'true'`` becomes True).
- ``launch_ros/launch_ros/actions/lifecycle_node.py``: a LifecycleNode is a Node with a
  mandatory namespace (its command line is the Node's).
- ``launch/launch/actions/execute_local.py`` lines 545-580: every process is started at once,
  in launch's process group, with launch's environment; on Ctrl-C the terminal signals the
  group and launch sends each process SIGINT, then SIGTERM after ``sigterm_timeout`` (5 s).
- ``launch/launch/conditions/if_condition.py`` / ``unless_condition.py``: ``condition=`` skips
  the action when the launch argument's text is false (``true``/``1`` are true, as
  ``evaluate_condition_expression`` reads them).
"""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


class LaunchConfiguration:
    def __init__(self, name: str, default: Any = None):
        self.name, self.default = name, default


class DeclareLaunchArgument:
    def __init__(self, name: str, default_value: str | None = None, **kwargs: Any):
        self.name, self.default_value = name, default_value


class _Condition:
    def __init__(self, predicate: Any):
        self.predicate = predicate


class IfCondition(_Condition):
    expected = True


class UnlessCondition(_Condition):
    expected = False


class Node:
    def __init__(
        self,
        *,
        executable: str,
        package: str | None = None,
        name: str | None = None,
        namespace: str | None = None,
        parameters: list[Any] | None = None,
        remappings: list[tuple[Any, Any]] | None = None,
        arguments: list[Any] | None = None,
        condition: _Condition | None = None,
        **kwargs: Any,
    ):
        self.executable, self.package, self.name = executable, package, name
        self.namespace = namespace
        self.parameters = parameters or []
        self.remappings = remappings or []
        self.arguments = arguments or []
        self.condition = condition


class LifecycleNode(Node):
    def __init__(self, *, name: str, namespace: str, **kwargs: Any):
        super().__init__(name=name, namespace=namespace, **kwargs)


class LaunchDescription:
    def __init__(self, entities: list[Any]):
        self.entities = entities


@dataclass
class LaunchedNode:
    """One node as launch would start it: its name and command line."""

    name: str
    command: list[str]
    files: list[Path] = field(default_factory=list)


def _stand_ins() -> dict[str, types.ModuleType]:
    modules = {}
    for name, members in {
        "launch": {"LaunchDescription": LaunchDescription},
        "launch.actions": {"DeclareLaunchArgument": DeclareLaunchArgument},
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration},
        "launch.conditions": {"IfCondition": IfCondition, "UnlessCondition": UnlessCondition},
        "launch_ros": {},
        "launch_ros.actions": {"Node": Node, "LifecycleNode": LifecycleNode},
    }.items():
        module = types.ModuleType(name)
        module.__dict__.update(members)
        modules[name] = module
    return modules


def load(launch_file: Path, prefix: Path) -> LaunchDescription:
    """``generate_launch_description()`` of ``launch_file`` with the package installed under
    ``prefix`` (a colcon install's ``install/pfh_ros``)."""
    saved = {n: sys.modules.get(n) for n in _stand_ins()}
    old_prefix = os.environ.get("AMENT_PREFIX_PATH")
    sys.modules.update(_stand_ins())
    os.environ["AMENT_PREFIX_PATH"] = str(prefix)
    try:
        spec = importlib.util.spec_from_file_location("launch_file", launch_file)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module.generate_launch_description()
    finally:
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module
        if old_prefix is None:
            os.environ.pop("AMENT_PREFIX_PATH", None)
        else:
            os.environ["AMENT_PREFIX_PATH"] = old_prefix


def _text(value: Any, arguments: dict[str, str]) -> str:
    if isinstance(value, LaunchConfiguration):
        return arguments[value.name]
    if isinstance(value, list | tuple):
        return "".join(_text(v, arguments) for v in value)
    return str(value)


def _value(value: Any, arguments: dict[str, str]) -> Any:
    """evaluate_parameter_dict: a substitution's text read as YAML; plain values as given."""
    if isinstance(value, LaunchConfiguration):
        text = _text(value, arguments)
        parsed = yaml.safe_load(text if text else "''")
        return list(parsed) if isinstance(parsed, list) else parsed
    if isinstance(value, dict):
        return {k: _value(v, arguments) for k, v in value.items()}
    return value


def _true(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("true", "1"):
        return True
    if lowered in ("false", "0"):
        return False
    raise ValueError(f"condition {text!r} is not a boolean")


def commands(
    description: LaunchDescription, prefix: Path, given: dict[str, str] | None = None
) -> list[LaunchedNode]:
    """The nodes the description starts with the launch arguments ``given``, each with the
    command line launch_ros builds for it."""
    arguments = {
        e.name: e.default_value
        for e in description.entities
        if isinstance(e, DeclareLaunchArgument)
    }
    unknown = set(given or {}) - set(arguments)
    if unknown:
        raise ValueError(f"launch arguments {sorted(unknown)} are not declared")
    arguments.update(given or {})
    launched = []
    for node in description.entities:
        if not isinstance(node, Node):
            continue
        if node.condition is not None:
            if _true(_text(node.condition.predicate, arguments)) != node.condition.expected:
                continue
        command = [str(prefix / "lib" / node.package / node.executable)]
        command += [_text(a, arguments) for a in node.arguments]
        command += ["--ros-args", "-r", f"__node:={node.name}"]
        namespace = _text(node.namespace, arguments).strip("/") if node.namespace else ""
        if namespace:
            command += ["-r", f"__ns:=/{namespace}"]
        files = []
        full_name = f"/{namespace}/{node.name}" if namespace else f"/{node.name}"
        for parameters in node.parameters:
            if isinstance(parameters, dict):
                with tempfile.NamedTemporaryFile(
                    mode="w", prefix="launch_params_", delete=False
                ) as stream:
                    yaml.dump(
                        {full_name: {"ros__parameters": _value(parameters, arguments)}},
                        stream,
                        default_flow_style=False,
                    )
                files.append(Path(stream.name))
                command += ["--params-file", stream.name]
            else:
                command += ["--params-file", os.path.abspath(_text(parameters, arguments))]
        for source, target in node.remappings:
            command += ["-r", f"{_text(source, arguments)}:={_text(target, arguments)}"]
        launched.append(LaunchedNode(node.name, command, files))
    return launched
