"""Where the package's YAML files live, and how a ROS 2 parameter file is read without ROS.

Every default of the project lives in ``config/*.yaml``. They are found, in this order, in
the source tree beside the package (a checkout or an editable install) and in
``<prefix>/share/pfh_ros/config`` (``pip install`` into a venv, or ``colcon build``).
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import yaml

PACKAGE = "pfh_ros"


class ConfigError(ValueError):
    """A configuration value or file that cannot be used; the message names the key."""

    def __init__(self, key: str, reason: str):
        super().__init__(f"{key}: {reason}" if key else reason)
        self.key = key
        self.reason = reason

    def in_file(self, path: str | Path) -> ConfigError:
        """The same error, its key prefixed with the file it came from."""
        return ConfigError(f"{path}: {self.key}" if self.key else str(path), self.reason)


def config_dirs(kind: str = "config") -> list[Path]:
    """The folders searched for the package's files of a kind (``config``, ``urdf``), most
    specific first."""
    package_dir = Path(__file__).parent
    candidates = [package_dir.resolve().parent / kind]
    if len(package_dir.parents) > 3:  # <prefix>/lib/pythonX.Y/site-packages/pfh_ros
        candidates.append(package_dir.parents[3] / "share" / PACKAGE / kind)
    candidates.append(Path(sys.prefix) / "share" / PACKAGE / kind)
    return [c for c in candidates if c.is_dir()]


def config_path(name: str, kind: str = "config") -> Path:
    """The installed or source copy of ``<kind>/<name>`` (``config/`` unless told)."""
    for folder in config_dirs(kind):
        path = folder / name
        if path.is_file():
            return path
    raise ConfigError(
        "", f"{kind} file {name!r} not found in any of {[str(d) for d in config_dirs(kind)]}"
    )


def parse_yaml(text: bytes | str, source: str) -> Any:
    """Parse YAML text from ``source`` (a file name, for the message); anything that is not
    YAML (binary bytes, a syntax error, nesting too deep to parse) is a one-line ConfigError."""
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ConfigError(
                source, f"not a YAML text file (byte {exc.start} is not UTF-8)"
            ) from None
    try:
        return yaml.safe_load(text)
    except RecursionError:
        raise ConfigError(source, "not valid YAML: nested too deeply to parse") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = " ".join(str(exc.problem or exc.context or "").split())
        raise ConfigError(source, f"not valid YAML{where}: {problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, f"not valid YAML: {' '.join(str(exc).split())}") from None


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; a missing, unreadable or malformed file is a one-line ConfigError
    naming it (see :func:`parse_yaml`)."""
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise ConfigError(str(path), f"cannot read: {exc.strerror}") from None
    return parse_yaml(text, str(path))


#: The key under a node name that holds its parameters (rcl takes any key beginning so).
PARAMS_KEY = "ros__parameters"
_TRUE = frozenset("Y y yes Yes YES true True TRUE on On ON".split())
_FALSE = frozenset("N n no No NO false False FALSE off Off OFF".split())
_SPACE = r"[ \t\n\v\f\r]*"
_INTEGER = re.compile(_SPACE + r"([+-]?)(?:0[xX]([0-9a-fA-F]+)|(0[0-7]*)|([1-9][0-9]*))")
_FLOAT = re.compile(
    _SPACE + r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
    r"|0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][+-]?[0-9]+)?"
    r"|inf(?:inity)?|nan(?:\([0-9A-Za-z_]*\))?)",
    re.IGNORECASE,
)
_YAML_SPECIALS = {".nan", ".NaN", ".NAN"} | {
    sign + inf for sign in ("", "+", "-") for inf in (".inf", ".Inf", ".INF")
}
_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_WILDCARDS = ("*", "**")


#: The nodes' default names: a parameter file is read for a node by its name, and the offline
#: tools read each file for the node that takes it (the actuator's files for actuator_node).
ACTUATOR_NODE = "actuator_node"
WAVEFORM_NODE = "waveform_node"
RECORDER_NODE = "recorder_node"
REPLAY_NODE = "replay_node"
FOXGLOVE_NODE = "foxglove_node"


class NodeParameters(NamedTuple):
    """The parameters parameter files give one node: flat (dotted) names to values, the file
    each value came from, and the files read (for messages)."""

    values: dict[str, Any]
    origin: dict[str, Path]
    files: tuple[Path, ...] = ()

    def under(self, prefix: str) -> dict[str, Any]:
        """The values whose names begin with ``prefix``, the prefix taken off."""
        return {k[len(prefix) :]: v for k, v in self.values.items() if k.startswith(prefix)}

    def located(self, error: ConfigError) -> ConfigError:
        """``error`` naming the file that gave its key (the last file read when none of them
        gave it: a condition between keys, or a default), or as it is when no file was read."""
        path = self.origin.get(error.key.split("[")[0], self.files[-1] if self.files else None)
        return error.in_file(path) if path is not None else error


def package_parameters(file_name: str, node: str) -> dict[str, Any]:
    """The parameters the package's ``config/<file_name>`` gives ``node``: its defaults."""
    return read_parameter_files([config_path(file_name)], node).values


def node_parameters(file_name: str, paths: Iterable[str | Path], node: str) -> NodeParameters:
    """What ``node`` runs with when started with ``paths`` as ``--params-file`` arguments: the
    defaults of ``config/<file_name>`` (as the node declares them) with what the files give
    it over them (:func:`read_parameter_files`); ``origin`` holds only the files' keys."""
    given = read_parameter_files(paths, node)
    return given._replace(values={**package_parameters(file_name, node), **given.values})


def read_parameter_files(paths: Iterable[str | Path], node: str) -> NodeParameters:
    """The parameters ROS 2 gives the node ``node`` from parameter files, read without ROS.

    ``node`` is a name, or ``/ns/name`` for one in a namespace; ``paths`` are read as
    ``--params-file`` arguments in turn are, by rcl's rules:

    - a file maps node names to ``ros__parameters``; keys above the node name are namespaces
      (``ns: {node: {ros__parameters: ...}}`` is ``/ns/node``); names without a leading ``/``
      get one; nested mappings under ``ros__parameters`` are dotted names;
    - a node name matches the node's fully qualified name with ``/*`` standing for one
      ``/token`` and ``/**`` for any number (``/**`` every node, ``/*`` every node outside a
      namespace, ``/**/name`` ``name`` in any namespace);
    - every file is parsed into one table of node names, each name in the place where it
      first appears; a name given again (in the same file or a later one) updates its values
      there. The node takes the matching names' values in that order, later over earlier: a
      later file's value wins over an earlier file's under the same name, and a later name's
      over an earlier name's (with rcl's quirks where one parameter is given values of
      several types, or both nested and dotted: see :class:`_NodeEntry`);
    - scalars are typed as rcl types them: quoted ones are strings; ``true``, ``yes``, ``on``,
      ``y`` (and their other spellings) are booleans, as are the ``false`` ones; then what C's
      ``strtol`` reads whole (``0x1f``, octal ``017``) is an integer and what ``strtod`` reads
      whole (``1e3``, ``inf``) a float; the rest is a string. A list has one type.

    The rules are those of ros2/rcl's ``rcl_yaml_param_parser/src/parse.c`` (``get_value``,
    ``parse_key``, ``find_node``, ``__validate_name``), ``src/namespace.c`` and rclpy's
    ``_populate_node_parameters_from_rcl_params`` (``rclpy/src/rclpy/node.cpp``), which matches
    the names; ``test/test_parameter_files.py`` holds this reader against rclpy itself.
    A file rcl refuses (a value or list outside ``ros__parameters``, an invalid node name, an
    alias, an empty value, a list of mixed types) is a ConfigError naming the file.
    """
    fqn = node if node.startswith("/") else "/" + node
    files = tuple(map(Path, paths))
    table: dict[str, _NodeEntry] = {}
    for path in files:
        try:
            text = path.read_bytes()
        except OSError as exc:
            raise ConfigError(str(path), f"cannot read: {exc.strerror}") from None
        try:
            for name, parameters in _parameter_sections(text):
                entry = table.setdefault(name, _NodeEntry())
                for key, value, nested in parameters:
                    entry.set(key, value, nested, path)
        except ConfigError as exc:
            raise exc.in_file(path) from None
    values: dict[str, Any] = {}
    origin: dict[str, Path] = {}
    for name, entry in table.items():
        pattern = ("" if name.startswith("/") else "/") + name
        if re.fullmatch(pattern.replace("/*", r"(/\w+)"), fqn, re.ASCII):
            for key, slots in entry.parameters:
                values[key], origin[key] = slots[min(slots, key=_SLOTS.index)]
    return NodeParameters(values, origin, files)


#: The types of rcl's variant in the order rclpy reads them (``_parameter_from_rcl_variant``).
_SLOTS = ("bool", "int", "float", "str", "bool[]", "int[]", "float[]", "str[]")


class _NodeEntry:
    """One node name's parameters as rcl keeps them (``find_parameter``): a list of named
    variants, each holding the last value of each type it was given. A name written in full
    directly under ``ros__parameters`` updates the first variant of that name; a name made by
    nesting (``servo: {kp: ...}``) adds a new variant. The node takes, for each name, the last
    variant of that name, and of it the first type in :data:`_SLOTS`."""

    def __init__(self) -> None:
        self.parameters: list[tuple[str, dict[str, tuple[Any, Path]]]] = []
        self._first: dict[str, dict[str, tuple[Any, Path]]] = {}

    def set(self, name: str, value: Any, nested: bool, path: Path) -> None:
        slots = None if nested else self._first.get(name)
        if slots is None:
            slots = {}
            self.parameters.append((name, slots))
            self._first.setdefault(name, slots)
        slots[_slot(value)] = (value, path)


def _slot(value: Any) -> str:
    if isinstance(value, list):
        return type(value[0]).__name__ + "[]"
    return type(value).__name__


def _parameter_sections(text: bytes) -> list[tuple[str, list]]:
    """The ``(node name, flat parameters)`` sections of one parameter file, in file order."""
    try:
        decoded = text.decode("utf-8")
        documents = list(yaml.compose_all(decoded))
        aliases = any(isinstance(e, yaml.AliasEvent) for e in yaml.parse(decoded))
    except (UnicodeDecodeError, yaml.YAMLError, RecursionError):
        parse_yaml(text, "")  # raises the one-line ConfigError that says what is wrong
        raise
    if aliases:
        raise ConfigError("", "aliases are not allowed in a parameter file (rcl refuses them)")
    sections: list[tuple[str, list]] = []
    for document in documents:
        if document is None:
            continue
        if not isinstance(document, yaml.MappingNode):
            raise ConfigError("", f"expected node names mapped to {PARAMS_KEY}")
        _node_sections(document, [], sections)
    return sections


def _node_sections(
    mapping: yaml.MappingNode, names: list[str], sections: list[tuple[str, list]]
) -> None:
    for key_node, value in mapping.value:
        key = _key(key_node)
        if key.startswith(PARAMS_KEY):
            if not names:
                raise ConfigError(key, "no node name before it")
            name = _join_names(names)
            _check_node_name(name)
            if not isinstance(value, yaml.MappingNode):
                raise ConfigError(f"{name}: {key}", "expected a mapping of parameters")
            parameters: list[tuple[str, Any, bool]] = []
            _parameters(value, "", parameters)
            sections.append((name, parameters))
        elif isinstance(value, yaml.MappingNode):
            _node_sections(value, [*names, key], sections)
        else:
            raise ConfigError(
                _join_names([*names, key]), f"expected a node name holding {PARAMS_KEY}"
            )


def _strtod(text: str) -> float | None:
    """What ``strtod`` gives for a text of :data:`_FLOAT`; None where it sets ERANGE (the
    value overflows, or underflows below the smallest normal double)."""
    lower = text.lower()
    if "inf" in lower or "nan" in lower:
        return float(lower.split("(")[0])
    hexadecimal = "x" in lower
    number = float.fromhex(text) if hexadecimal else float(text)
    mantissa = re.split("p" if hexadecimal else "e", lower)[0]
    nonzero = re.search("[1-9a-f]" if hexadecimal else "[1-9]", mantissa.split("x")[-1])
    if math.isinf(number) or (nonzero and abs(number) < sys.float_info.min):
        return None
    return number


def _join_names(names: list[str]) -> str:
    """Node-name keys joined as rcl joins them: by ``/``, none doubled after a trailing one."""
    joined = names[0]
    for name in names[1:]:
        joined += name if joined.endswith("/") else "/" + name
    return joined


def _check_node_name(name: str) -> None:
    """The names rcl refuses: split at the last ``/``, each token of the namespace and the
    node name must be a wildcard (``*``, ``**``) or a ROS name token (letters, digits and
    ``_``, not beginning with a digit); a namespace has no empty token."""
    namespace, slash, node = name.rpartition("/")
    tokens = namespace.split("/")[1:] if namespace.startswith("/") else namespace.split("/")
    if (
        slash
        and namespace
        and not all(t in _WILDCARDS or _NAME_TOKEN.fullmatch(t) for t in tokens)
    ):
        raise ConfigError(name, "not a valid node namespace (rcl refuses it)")
    if node not in _WILDCARDS and not _NAME_TOKEN.fullmatch(node):
        raise ConfigError(name, "not a valid node name (rcl refuses it)")


def _key(node: yaml.Node) -> str:
    if not isinstance(node, yaml.ScalarNode) or node.value == "":
        raise ConfigError("", f"a key at line {node.start_mark.line + 1} is not a name")
    return node.value


def _parameters(mapping: yaml.MappingNode, prefix: str, out: list[tuple[str, Any, bool]]) -> None:
    """``(name, value, nested)`` of every parameter under ``mapping``, in file order."""
    for key_node, value in mapping.value:
        name = prefix + _key(key_node)
        if isinstance(value, yaml.MappingNode):
            _parameters(value, name + ".", out)
        elif isinstance(value, yaml.SequenceNode):
            items = [_scalar(v, name) for v in value.value]
            if not items:
                raise ConfigError(name, "an empty list: rcl gives it no type (give one element)")
            if len({type(v) for v in items}) > 1:
                raise ConfigError(name, f"{items!r}: the elements of a list have one type")
            out.append((name, items, bool(prefix)))
        else:
            out.append((name, _scalar(value, name), bool(prefix)))


def _scalar(node: yaml.Node, name: str) -> bool | int | float | str:
    """A value typed as rcl's ``get_value`` types it."""
    if not isinstance(node, yaml.ScalarNode):
        raise ConfigError(name, "a list holds values, not lists or mappings")
    text, quoted = node.value, node.style in ("'", '"')
    if quoted:
        return text
    if text == "":
        raise ConfigError(name, f"no value (line {node.start_mark.line + 1})")
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    match = _INTEGER.fullmatch(text)
    if match:
        sign, hexadecimal, octal, decimal = match.groups()
        number = int(hexadecimal, 16) if hexadecimal else int(octal, 8) if octal else int(decimal)
        number = -number if sign == "-" else number
        if -(2**63) <= number < 2**63:
            return number
    if text in _YAML_SPECIALS:
        return float(text.replace(".", ""))
    if _FLOAT.fullmatch(text):
        number = _strtod(text.strip(" \t\n\v\f\r"))
        if number is not None:
            return number
    return text


@dataclass(frozen=True)
class ParamSpec:
    """One typed, documented parameter: the single declaration that the core validates
    against and that a node turns into a ROS parameter descriptor.

    ``kind`` is ``float``, ``int``, ``bool`` or ``str``. Numbers may carry a range
    (each bound exclusive when its ``exclusive_*`` flag is set); strings may carry ``choices``.
    A list parameter has ``kind=list`` and the type of its elements in ``item``; the range or
    the choices then hold for each element, and ``min_length`` is the fewest elements allowed.
    """

    name: str
    kind: type
    description: str
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False
    choices: tuple[str, ...] = ()
    item: type | None = None
    min_length: int = 0

    def __post_init__(self) -> None:
        if (self.kind is list) != (self.item is not None):
            raise TypeError(f"{self.name}: item is given with kind=list, and only then")

    def range_text(self) -> str:
        """The allowed values in words, e.g. ``> 0.0 kg``, ``one of zoh, foh`` or
        ``a non-empty list of floats, each >= 0.0 V``."""
        if self.kind is list:
            each = self._element_range_text()
            size = "a non-empty list" if self.min_length == 1 else "a list"
            if self.min_length > 1:
                size += f" of at least {self.min_length}"
            return f"{size} of {_PLURALS[self.item]}" + ("" if each is None else f", each {each}")
        return self._element_range_text() or f"any finite {self.kind.__name__}"

    def _element_range_text(self) -> str | None:
        """The choices or the range of one value (an element for a list), None for any."""
        unit = f" {self.unit}" if self.unit else ""
        if self.choices:
            return "one of " + ", ".join(self.choices)
        parts = []
        if self.minimum is not None:
            parts.append(f"{'>' if self.exclusive_minimum else '>='} {self.minimum!r}{unit}")
        if self.maximum is not None:
            parts.append(f"{'<' if self.exclusive_maximum else '<='} {self.maximum!r}{unit}")
        return " and ".join(parts) if parts else None

    def check(self, value: Any, key: str | None = None) -> Any:
        """``value`` if it is of this kind and in range, else a ConfigError naming the key.

        Integers are refused for float parameters, as ROS 2 refuses ``100`` for a double:
        a file that the offline tools accept must also start the nodes.
        """
        key = key or self.name
        if self.kind is list:
            return self._check_list(value, key)
        return self._check_one(value, self.kind, key)

    def _check_list(self, value: Any, key: str) -> tuple[Any, ...]:
        """A list parameter (any sequence but a string, as ROS and YAML give it) as a tuple,
        each element checked; an element's error names it as ``key[i]``."""
        if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
            raise ConfigError(key, f"{value!r} is not a list of {_PLURALS[self.item]}")
        values = tuple(value)
        if len(values) < self.min_length:
            count = "one" if self.min_length == 1 else str(self.min_length)
            raise ConfigError(
                key, f"{list(values)!r} is too short: give at least {count} ({self.range_text()})"
            )
        return tuple(self._check_one(v, self.item, f"{key}[{i}]") for i, v in enumerate(values))

    def _check_one(self, value: Any, kind_type: type, key: str) -> Any:
        """One value of type ``kind_type`` against the choices or the range."""
        kind = kind_type.__name__
        if type(value) is not kind_type:
            hint = (
                f" (write {float(value)!r})" if kind_type is float and type(value) is int else ""
            )
            raise ConfigError(
                key, f"{value!r} is a {type(value).__name__}, expected a {kind}{hint}"
            )
        if self.choices and value not in self.choices:
            raise ConfigError(
                key, f"{value!r} is not allowed: must be {self._element_range_text()}"
            )
        if kind_type in (float, int):
            if not math.isfinite(value):
                raise ConfigError(key, f"{value!r} is not a finite number")
            low_bad = self.minimum is not None and (
                value <= self.minimum if self.exclusive_minimum else value < self.minimum
            )
            high_bad = self.maximum is not None and (
                value >= self.maximum if self.exclusive_maximum else value > self.maximum
            )
            if low_bad or high_bad:
                raise ConfigError(
                    key, f"{value!r} is out of range: must be {self._element_range_text()}"
                )
        return value


#: How :meth:`ParamSpec.range_text` names the elements of a list parameter.
_PLURALS = {float: "floats", int: "integers", bool: "booleans", str: "strings"}


def check_mapping(
    specs: Mapping[str, ParamSpec],
    values: Mapping[str, Any],
    prefix: str = "",
    optional: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Check a whole mapping against its specs: every key known, none missing (but
    ``optional``), each value valid. Returns the checked values; raises on the first fault."""
    unknown = sorted(set(values) - set(specs))
    if unknown:
        raise ConfigError(
            prefix + unknown[0], f"unknown parameter; known: {', '.join(sorted(specs))}"
        )
    missing = [k for k in specs if k not in values and k not in optional]
    if missing:
        raise ConfigError(prefix + missing[0], "missing")
    return {k: specs[k].check(v, prefix + k) for k, v in values.items()}
