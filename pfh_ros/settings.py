"""Settings declared once: a frozen dataclass whose fields carry their :class:`ParamSpec`.

A settings class is a ``@dataclass(frozen=True)`` subclass of :class:`Settings` whose fields
are made by :func:`param`: the description, unit and range are given there, the kind comes
from the field's annotation (``float``, ``int``, ``bool``, ``str``, or ``tuple[X, ...]`` for a
list parameter of ``X``). A spec that several classes hold is declared once and given to each
by :func:`shared`; a field made by :func:`part` holds another settings object. Everything else
is derived from the fields: :meth:`Settings.specs` (what the docs' tables, the nodes' ROS
descriptors and the checks use), :meth:`Settings.from_mapping` (every key checked, errors
naming the key and its range), :meth:`Settings.replace` and :meth:`Settings.load` (a tool's
own settings file in ``config/``, :attr:`Settings.FILE`).
Conditions between fields that no single range says are a class's :meth:`Settings.check`.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from pfh_ros.config import ConfigError, ParamSpec, check_mapping, config_path, read_yaml

#: The key of a field's metadata that holds its spec (without name and kind).
_SPEC = "pfh_ros.param"
_PART = "pfh_ros.part"
_KINDS = (float, int, bool, str)

S = TypeVar("S", bound="Settings")


def param(description: str, unit: str = "", **limits: Any) -> Any:
    """A settings field: the spec's description, unit and limits (``minimum``, ``maximum``,
    ``exclusive_minimum``, ``exclusive_maximum``, ``choices``, ``min_length``, as
    :class:`ParamSpec` takes them); its name and kind are the field's."""
    return dataclasses.field(metadata={_SPEC: (description, unit, limits)})


def shared(spec: ParamSpec) -> Any:
    """A settings field whose spec is declared once elsewhere, for more than one class (its
    name and kind must be the field's)."""
    return dataclasses.field(metadata={_SPEC: spec})


def part() -> Any:
    """A field that holds another settings object, a part of this one: not a setting itself."""
    return dataclasses.field(metadata={_PART: True})


@functools.cache
def _specs(cls: type) -> dict[str, ParamSpec]:
    hints = typing.get_type_hints(cls)
    specs = {}
    for f in dataclasses.fields(cls):
        where = f"{cls.__name__}.{f.name}"
        if not f.init or f.metadata.get(_PART):
            continue
        if _SPEC not in f.metadata:
            raise TypeError(f"{where}: a settings field is made by param(), shared() or part()")
        kind, item = _kind(hints[f.name], where)
        declared = f.metadata[_SPEC]
        if isinstance(declared, ParamSpec):
            if (declared.name, declared.kind, declared.item) != (f.name, kind, item):
                raise TypeError(f"{where}: the shared spec {declared.name!r} is not this field's")
            specs[f.name] = declared
            continue
        description, unit, limits = declared
        specs[f.name] = ParamSpec(f.name, kind, description, unit, item=item, **limits)
    return specs


def _kind(hint: Any, where: str) -> tuple[type, type | None]:
    """``(kind, item)`` of a ParamSpec from a field's annotation."""
    if hint in _KINDS:
        return hint, None
    args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple and len(args) == 2 and args[1] is Ellipsis:
        if args[0] in _KINDS:
            return list, args[0]
    raise TypeError(f"{where}: annotate a setting as float, int, bool, str or tuple[X, ...]")


class Settings:
    """The base of a settings dataclass (see the module's docstring)."""

    #: A tool's own settings file in ``config/`` (for :meth:`load`).
    FILE: ClassVar[str] = ""

    @classmethod
    def specs(cls) -> dict[str, ParamSpec]:
        """The spec of every field, by name, in the order of the fields."""
        return _specs(cls)

    @classmethod
    def from_mapping(cls: type[S], values: Mapping[str, Any], prefix: str = "") -> S:
        """Every field from ``values`` (no key unknown or missing), checked against its spec
        and then :meth:`check`; a ConfigError names the first bad key (``prefix`` + name)."""
        settings = cls(**check_mapping(cls.specs(), values, prefix))
        settings.check(prefix)
        return settings

    @classmethod
    def load(
        cls: type[S], path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
    ) -> S:
        """A tool's own settings file (a plain mapping; default: the package's
        ``config/<FILE>``), checked; an error names the file and the key. ``overrides`` (a
        tool's options) replace the file's values where they are not None."""
        path = Path(path) if path is not None else config_path(cls.FILE)
        try:
            settings = cls.from_mapping(read_yaml(path) or {})
        except ConfigError as exc:
            raise exc.in_file(path) from None
        given = {k: v for k, v in (overrides or {}).items() if v is not None}
        return settings.replace(**given) if given else settings

    def check(self, prefix: str = "") -> None:
        """Conditions between fields (none here); raises ConfigError naming the key."""

    def as_dict(self) -> dict[str, Any]:
        """The values by field name."""
        return {name: getattr(self, name) for name in self.specs()}

    def replace(self: S, **changes: Any) -> S:
        """A copy with ``changes`` applied, validated as a whole."""
        return type(self).from_mapping({**self.as_dict(), **changes})
