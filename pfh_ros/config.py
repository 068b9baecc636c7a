"""Where the package's YAML files live, and how a ROS 2 parameter file is read without ROS.

Every default of the project lives in ``config/*.yaml``. They are found, in this order, in
the source tree beside the package (a checkout or an editable install) and in
``<prefix>/share/pfh_ros/config`` (``pip install`` into a venv, or ``colcon build``).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def ros_parameters(document: Any, source: str = "") -> dict[str, Any]:
    """The ``ros__parameters`` mapping of a ROS 2 parameter file.

    A parameter file maps node names (or ``/**``) to ``{ros__parameters: {...}}``; a file
    holding a bare mapping of parameters is taken as it is. Where several node sections
    exist, they are merged in file order, as rcl applies them to a node matching all.
    """
    if not isinstance(document, Mapping):
        raise ConfigError(source, "expected a mapping of parameters")
    sections = [
        v["ros__parameters"]
        for v in document.values()
        if isinstance(v, Mapping) and "ros__parameters" in v
    ]
    if not sections:
        return dict(document)
    merged: dict[str, Any] = {}
    for section in sections:
        if not isinstance(section, Mapping):
            raise ConfigError(source, "ros__parameters must be a mapping")
        merged.update(section)
    return merged


def flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings to ROS-style dotted names: ``{"model": {"d33": x}}`` becomes
    ``{"model.d33": x}``."""
    flat: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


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


def load_settings(
    specs: Mapping[str, ParamSpec],
    file_name: str,
    path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A tool's settings file (default: the package's ``config/<file_name>``), checked
    against ``specs``; an error names the file and the key. ``overrides`` (a tool's options)
    replace the file's values where they are not None, checked the same way."""
    path = Path(path) if path is not None else config_path(file_name)
    try:
        settings = check_mapping(specs, read_yaml(path) or {})
    except ConfigError as exc:
        raise exc.in_file(path) from None
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    return check_mapping(specs, {**settings, **given}) if given else settings
