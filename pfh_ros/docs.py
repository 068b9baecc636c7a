"""The documentation's parameter tables, made from the ParamSpec schemas and ``config/``.

Each parameter is declared once, as a :class:`~pfh_ros.config.ParamSpec`, and given its
default once, in ``config/*.yaml``. The tables in ``docs/*.md`` are made from those two and
nothing else, between marker lines::

    <!-- params: actuator.yaml model -->
    ...
    <!-- end params -->

The diagnostics' values likewise, from their tables (:func:`diagnostics_tables`)::

    <!-- diagnostics: actuator -->
    ...
    <!-- end diagnostics -->

``python -m pfh_ros.docs`` rewrites every marked section of a checkout's ``docs/``;
``--check`` changes nothing and exits 1 naming each section that is out of date. The tables
registered here (:func:`tables`) also say which schema covers each key of each config file,
which the tests use to refuse a key without a spec.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pfh_ros.config import (
    ACTUATOR_NODE,
    FOXGLOVE_NODE,
    RECORDER_NODE,
    REPLAY_NODE,
    WAVEFORM_NODE,
    ParamSpec,
    config_path,
    package_parameters,
    read_yaml,
)

DOCS = Path(__file__).resolve().parents[1] / "docs"
SECTION = re.compile(
    r"(<!-- params: (?P<file>\S+) (?P<name>\S+) -->\n)(?P<body>.*?)(<!-- end params -->)", re.S
)
DIAGNOSTICS = re.compile(
    r"(<!-- diagnostics: (?P<name>\S+) -->\n)(?P<body>.*?)(<!-- end diagnostics -->)", re.S
)
_KIND = {float: "double", int: "integer", bool: "bool", str: "string"}


@dataclass(frozen=True)
class Table:
    """One generated table: the specs of some keys of a config file, under ``prefix``; a
    node's parameter file is read for ``node``, a tool's own file (``node`` empty) as it is."""

    file: str
    name: str
    prefix: str
    specs: Mapping[str, ParamSpec]
    node: str = ""


def tables() -> list[Table]:
    """Every generated table. The node modules are imported here, not at module load: they
    import rclpy, which the core does without."""
    from pfh_ros.analysis.fit import FIT_SPECS
    from pfh_ros.analysis.recording import ANALYZE_SPECS
    from pfh_ros.analysis.simulation import SIM_SPECS
    from pfh_ros.cli.experiment import EXPERIMENT_SPECS
    from pfh_ros.device_settings import DEVICE_SPECS
    from pfh_ros.model.params import MODEL_SPECS, NONIDEAL_SPECS, SECTION
    from pfh_ros.nodes.foxglove_node import FOXGLOVE_SPECS, SCALE_PREFIX, SCALE_SPECS
    from pfh_ros.nodes.recorder_node import RECORDER_SPECS, STORAGE_SPECS
    from pfh_ros.nodes.replay_node import REPLAY_SPECS
    from pfh_ros.nodes.waveform_node import NODE_SPECS
    from pfh_ros.servo import SERVO_SPECS
    from pfh_ros.simtime import CLOCK_SPECS, LOCKSTEP_SPECS
    from pfh_ros.tune import TUNE_SPECS
    from pfh_ros.waveform.generator import GENERATOR_SPECS
    from pfh_ros.waveform.identification import IDENTIFY_SPECS
    from pfh_ros.waveform.shapes import WAVEFORM_SPECS

    model = {k: v for k, v in MODEL_SPECS.items() if k not in NONIDEAL_SPECS}
    waveform = {**WAVEFORM_SPECS, **GENERATOR_SPECS}
    return [
        Table("actuator.yaml", "device", "", DEVICE_SPECS, ACTUATOR_NODE),
        Table("actuator.yaml", "model", f"{SECTION}.", model, ACTUATOR_NODE),
        Table("actuator.yaml", "nonideal", f"{SECTION}.", NONIDEAL_SPECS, ACTUATOR_NODE),
        Table("actuator.yaml", "servo", "servo.", SERVO_SPECS, ACTUATOR_NODE),
        Table("actuator.yaml", "clock", "clock.", CLOCK_SPECS, ACTUATOR_NODE),
        Table("actuator.yaml", "lockstep", "lockstep.", LOCKSTEP_SPECS, ACTUATOR_NODE),
        Table("waveform.yaml", "generator", "", waveform, WAVEFORM_NODE),
        Table("waveform.yaml", "node", "", NODE_SPECS, WAVEFORM_NODE),
        Table("recorder.yaml", "recorder", "", RECORDER_SPECS, RECORDER_NODE),
        Table("recorder.yaml", "storage", "storage.", STORAGE_SPECS, RECORDER_NODE),
        Table("replay.yaml", "replay", "", REPLAY_SPECS, REPLAY_NODE),
        Table("foxglove.yaml", "foxglove", "", FOXGLOVE_SPECS, FOXGLOVE_NODE),
        Table("foxglove.yaml", "visual_scale", SCALE_PREFIX, SCALE_SPECS, FOXGLOVE_NODE),
        Table("sim.yaml", "sim", "", SIM_SPECS),
        Table("experiment.yaml", "experiment", "", EXPERIMENT_SPECS),
        Table("analyze.yaml", "analyze", "", ANALYZE_SPECS),
        Table("fit.yaml", "fit", "", FIT_SPECS),
        Table("tune.yaml", "tune", "", TUNE_SPECS),
        Table("identify.yaml", "identify", "", IDENTIFY_SPECS),
    ]


def config_values(file: str, node: str = "") -> dict[str, Any]:
    """The parameters of ``config/<file>`` under ROS-style dotted names: those it gives
    ``node``, or for a tool's own file (``node`` empty) its mapping."""
    if node:
        return package_parameters(file, node)
    return dict(read_yaml(config_path(file)) or {})


def _value_text(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return f"`{value}`" if value else '`""`'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value_text(v).strip("`") for v in value) + "]"
    if isinstance(value, float) and abs(value) >= 1e6:
        return f"{value:.6g}"
    return f"{value!r}"


def _allowed_text(spec: ParamSpec) -> str:
    if spec.kind is bool:
        return "true, false"
    if spec.kind is str and not spec.choices:
        return "any"
    text = dataclasses.replace(spec, unit="").range_text()
    return text.removeprefix("one of ").replace("any finite float", "any finite")


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("*", "·")


def render(table: Table) -> str:
    """The Markdown rows of ``table``: key, type, unit, allowed values, default, meaning."""
    defaults = config_values(table.file, table.node)
    rows = [
        "| key | type | unit | allowed | default | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for name, spec in table.specs.items():
        key = table.prefix + name
        default = _value_text(defaults[key]) if key in defaults else "–"
        kind = f"{_KIND[spec.item]}[]" if spec.kind is list else _KIND[spec.kind]
        cells = (f"`{key}`", kind, spec.unit or "–", _allowed_text(spec), default)
        rows.append("| " + " | ".join(map(_cell, (*cells, spec.description))) + " |")
    return "\n".join(rows) + "\n"


def diagnostics_tables() -> dict[str, Sequence[tuple[str, str]]]:
    """Every diagnostics table: its values, ``(key, meaning)``, by name."""
    from pfh_ros.drive.diagnostics import VALUES

    return {"actuator": VALUES}


def render_diagnostics(values: Sequence[tuple[str, str]]) -> str:
    """The Markdown rows of a diagnostics table: key, meaning."""
    rows = ["| key | meaning |", "|---|---|"]
    rows += [f"| `{key}` | {_cell(meaning)} |" for key, meaning in values]
    return "\n".join(rows) + "\n"


def refresh(text: str, known: Mapping[tuple[str, str], Table]) -> str:
    """``text`` with every marked section's body made anew; an unknown marker is an error."""

    def body(match: re.Match[str]) -> str:
        table = known.get((match["file"], match["name"]))
        if table is None:
            raise KeyError(f"no table {match['file']} {match['name']}")
        return match.group(1) + render(table) + match.group(5)

    def diagnostics(match: re.Match[str]) -> str:
        values = diagnostics_tables().get(match["name"])
        if values is None:
            raise KeyError(f"no diagnostics table {match['name']}")
        return match.group(1) + render_diagnostics(values) + match.group(4)

    return DIAGNOSTICS.sub(diagnostics, SECTION.sub(body, text))


def stale(folder: Path = DOCS) -> list[str]:
    """The Markdown files of ``folder`` whose generated sections are out of date."""
    known = {(t.file, t.name): t for t in tables()}
    return [
        str(path)
        for path in sorted(folder.glob("*.md"))
        if refresh(path.read_text(), known) != path.read_text()
    ]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m pfh_ros.docs",
        description="Write the parameter tables of docs/*.md from the ParamSpecs and config/.",
    )
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if stale")
    args = parser.parse_args(argv)
    if not DOCS.is_dir():
        parser.exit(2, f"{parser.prog}: error: {DOCS}: no docs folder (run it in a checkout)\n")
    known = {(t.file, t.name): t for t in tables()}
    out_of_date = []
    for path in sorted(DOCS.glob("*.md")):
        text = path.read_text()
        new = refresh(text, known)
        if new != text:
            out_of_date.append(path)
            if not args.check:
                path.write_text(new)
    for path in out_of_date:
        print(f"{path}: {'out of date' if args.check else 'rewritten'}")
    return 1 if args.check and out_of_date else 0


if __name__ == "__main__":
    sys.exit(main())
