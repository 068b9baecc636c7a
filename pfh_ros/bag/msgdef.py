"""Message definitions and type hashes of ROS types, from the installed interface files.

:func:`message_definition` builds the schema of a type exactly as rosbag2's
``LocalMessageDefinitionSource::get_full_text`` does (rosbag2_cpp, Jazzy). Encoding ``ros2msg``:
the top-level ``.msg`` file verbatim, then, depth first, each dependency not seen before,
preceded by a newline, a line of 80 ``=`` and a line ``MSG: pkg/Name``. The dependencies of one
file are found with rosbag2's regular expression and visited in sorted (``std::set``) order; a
type written without a package gets the package of the file it appears in. When some type of the
tree has no ``.msg`` file (service events, for example), rosbag2 starts again with the ``.idl``
files: encoding ``ros2idl``, every definition (the top-level one too) preceded by the delimiter
with ``IDL: pkg/msg/Name``, dependencies taken from the ``#include`` lines.

:func:`type_hash` reads the ``RIHS01_...`` hash from the ``.json`` type description that
rosidl installs next to each ``.msg``.

Packages are found like ``ament_index``: the first prefix in ``AMENT_PREFIX_PATH`` holding
``share/ament_index/resource_index/packages/<pkg>``, and the running interpreter's prefix (the
venv of the PyPI wheels is an ament prefix) after those.
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

from pfh_ros.bag.errors import BagError

DELIMITER = "=" * 80 + "\n"
MAX_DEPTH = 50

# rosbag2_cpp's MSG_FIELD_TYPE_REGEX: the type of each field ("foo_msgs/Bar" in
# "foo_msgs/Bar[] bar").
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
# rosbag2_cpp's IDL_FIELD_TYPE_REGEX: "foo_msgs/msg/Bar" in '#include "foo_msgs/msg/Bar.idl"'.
_IDL_INCLUDE = re.compile(r"""(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)""")
_PRIMITIVES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
    }
)
_ROS_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$")


class _NoDefinition(BagError):
    """One interface file of a type tree is not installed."""


def _prefixes() -> list[str]:
    """The install prefixes searched for ROS packages: AMENT_PREFIX_PATH, then the venv."""
    entries = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    entries.append(sys.prefix)
    return entries


def share_directory(package: str) -> Path:
    """The ``share/<package>`` directory of an installed ROS package; a
    :class:`~pfh_ros.bag.errors.BagError` if no ament prefix holds the package."""
    for prefix in _prefixes():
        marker = Path(prefix, "share", "ament_index", "resource_index", "packages", package)
        if marker.is_file():
            return Path(prefix, "share", package)
    raise _NoDefinition(
        f"ROS package {package!r} is not installed (looked in AMENT_PREFIX_PATH and {sys.prefix})"
    )


def split_type(type_name: str) -> tuple[str, str, str]:
    """``(package, namespace, name)`` of ``pkg/msg/Name`` or ``pkg/Name`` (namespace ``msg``);
    a :class:`~pfh_ros.bag.errors.BagError` for anything else."""
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise BagError(
            f"invalid ROS type name {type_name!r}: expected 'pkg/msg/Name' or 'pkg/Name'"
        )
    package, namespace, name = match.groups()
    return package, namespace or "msg", name


def _interface_file(type_name: str, suffix: str) -> Path:
    """The installed interface file (``.msg``, ``.idl``, ``.json``) of a type."""
    package, namespace, name = split_type(type_name)
    path = share_directory(package) / namespace / f"{name}{suffix}"
    if not path.is_file():
        raise _NoDefinition(f"no {suffix} file for ROS type {type_name!r} (looked for {path})")
    return path


@functools.cache
def _definition_file(type_name: str, suffix: str) -> str:
    """The text of a type's ``.msg`` or ``.idl`` file, every byte kept."""
    # rosbag2 reads the whole file into a std::string: every byte is kept, newlines included.
    return _interface_file(type_name, suffix).read_bytes().decode("utf-8")


def _msg_dependencies(text: str, package: str) -> set[str]:
    """The types of a ``.msg`` file's fields, a bare name taken in ``package``."""
    found = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type not in _PRIMITIVES:
            found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return found


def _idl_dependencies(text: str, package: str) -> set[str]:
    """The types an ``.idl`` file includes."""
    return {match.group(1) for match in _IDL_INCLUDE.finditer(text)}


_FORMATS = {"msg": (".msg", "MSG", _msg_dependencies), "idl": (".idl", "IDL", _idl_dependencies)}


def _full_text(root: str, fmt: str) -> str:
    """The definition of ``root`` with its dependencies, depth first, in ``fmt`` (msg, idl)."""
    suffix, tag, dependencies_of = _FORMATS[fmt]
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"reached the maximum recursion depth resolving {root!r}")
        text = _definition_file(name, suffix)
        # std::set<std::string> iterates in byte order; sorted() on ASCII names does the same.
        for dependency in sorted(dependencies_of(text, split_type(name)[0])):
            if dependency not in seen:
                seen.add(dependency)
                text += "\n" + DELIMITER + f"{tag}: {dependency}\n" + append(dependency, depth - 1)
        return text

    return append(root, MAX_DEPTH)


@functools.cache
def message_definition(type_name: str) -> tuple[str, str]:
    """``(encoding, text)``: the schema of a message type (``pkg/msg/Name`` as in the bag, or
    ``pkg/Name``) as rosbag2 writes it into an MCAP bag.

    ``("ros2msg", text)``, or ``("ros2idl", text)`` when a ``.msg`` file of the tree is missing
    but the ``.idl`` files are there; a :class:`~pfh_ros.bag.errors.BagError` if the name is
    invalid or neither form of the definition is installed.
    """
    split_type(type_name)
    try:
        return "ros2msg", _full_text(type_name, "msg")
    except _NoDefinition as msg_error:
        try:
            return "ros2idl", DELIMITER + f"IDL: {type_name}\n" + _full_text(type_name, "idl")
        except _NoDefinition:
            raise BagError(f"no message definition for {type_name!r}: {msg_error}") from None


@functools.cache
def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type description hash of a message type, from its installed
    ``.json``; a :class:`~pfh_ros.bag.errors.BagError` if the description is missing or does
    not hold the type's hash."""
    package, namespace, name = split_type(type_name)
    full_name = f"{package}/{namespace}/{name}"
    path = _interface_file(type_name, ".json")
    try:
        hashes = json.loads(path.read_text())["type_hashes"]
        return next(h["hash_string"] for h in hashes if h["type_name"] == full_name)
    except (ValueError, KeyError, TypeError, StopIteration):
        raise BagError(f"{path} holds no type hash for {full_name}") from None
