"""docs/scenarios.md, generated from the schema the loader checks, so that the reference cannot drift.

    python -m cpod_common.runner.scenario_reference            print the reference
    python -m cpod_common.runner.scenario_reference --write    rewrite docs/scenarios.md
    python -m cpod_common.runner.scenario_reference --check    exit 1 when docs/scenarios.md is stale

Every table and key comes from :data:`cpod_common.world.scenarios.SCHEMA`, which the loader reads each key through.
A table whose keys belong to a dataclass (``[driver]``: DriverParams; ``[planner]``: the planner's
PlannerConfig, CpodConfig and BeliefConfig) lists that dataclass's fields, with the unit and meaning of the
comment on each field's line, and, for the planner, exactly the keys its own validator accepts (each one is
put to it).
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import math
import re
import sys
from pathlib import Path

from ..world.scenarios import DIST, SCHEMA, Field, TableSpec

DOC = Path(__file__).resolve().parents[2] / "docs" / "scenarios.md"
FIELD_LINE = re.compile(r"^\s+(\w+)\s*:[^#]*#\s*(.*?)\s*$")
UNIT = re.compile(r"^(.*?)\s*\[([^\]]*)\]\s*$")  # "desired time gap to the vehicle ahead [s]" -> meaning, unit
PLANNER_TABLES = (("planner", None), ("planner.model", "model"), ("planner.belief", "belief"))
SUFFIX_UNITS = (("_mps", "m/s"), ("_ms", "ms"), ("_deg", "deg"), ("_m", "m"), ("_s", "s"))
# the meaning of a field whose line carries no comment of its own (a comment above it, or none)
MEANINGS = {
    "driver.max_accel": "the firmest acceleration",
    "driver.comfort_decel": "the usual braking (speed tracking, a lower limit ahead)",
    "driver.max_decel": "the firmest braking (to keep a gap, to stop before giving way)",
    "planner.rollout_depth": "default-policy rollouts stop at this depth and take the model's tail value",
    "planner.max_rollout_work": "with the trial budget, the search also stops once its rollouts have stepped this "
                                "many particle-steps (a deterministic bound on a decision's cost; 0: none)",
    "planner.xi": "DESPOT's target gap ratio ξ: a trial stops where the gap is below ξ times the root's",
    "planner.discount": "the discount per planning step",
    "planner.occlusion": 'the model of what the ego does not see: "paper" (only what is seen) or "hypotheses" '
                         '(occluded traffic from [[traffic]], docs/occlusion.md)',
    "planner.model.ego_length": "the ego's length in the model",
    "planner.model.ttc_threshold_s": "the ego–IOV time to collision under which r_ttc pays for ACTIVE",
    "planner.model.speed_gain": "an obstacle's P gain of speed tracking",
    "planner.model.max_accel": "an obstacle's firmest acceleration",
    "planner.model.time_headway": "an obstacle's desired time gap to the vehicle ahead",
    "planner.model.yield_margin_s": "the time a zone must stay free after a vehicle clears it",
    "planner.model.speed_bin": "the width of a speed bin of the discretised observation",
    "planner.model.intention_switch": "with occlusion \"hypotheses\", a vehicle's chance a planning step to change "
                                      "its intention (unset: the tracker's switch_prob, 0.02); the paper's model "
                                      "keeps intentions constant (0)",
    "planner.model.brake_hold_s": "how long a vehicle seen braking goes on braking in the prediction, on average "
                                  "(inf: until it stands; 0: not at all, the paper's speed-only state; "
                                  "docs/prediction.md)",
}


def field_notes(cls) -> dict[str, tuple[str, str]]:
    """Per dataclass field, (meaning, unit) from the comment at the end of its line; ("", "") without one."""
    notes = {}
    for line in inspect.getsource(cls).splitlines():
        m = FIELD_LINE.match(line)
        if m and m.group(1) in cls.__dataclass_fields__:
            text = m.group(2)
            u = UNIT.match(text)
            notes[m.group(1)] = (u.group(1), u.group(2)) if u else (text, "")
    return {name: notes.get(name, ("", "")) for name in cls.__dataclass_fields__}


def note(path: str, key: str, meaning: str, unit: str) -> tuple[str, str]:
    """(meaning, unit) of a key: its own text, else MEANINGS; the unit of its name's suffix when none is given."""
    if unit in ("", "-"):
        unit = next((u for suffix, u in SUFFIX_UNITS if key.endswith(suffix)), "")
    return meaning or MEANINGS.get(f"{path}.{key}", ""), unit


def _num(x: float) -> str:
    return f"{x:g}" if math.isfinite(x) else ("∞" if x > 0 else "−∞")


def _range(f: Field) -> str:
    if f.choices:
        return ", ".join(f"`{c}`" for c in f.choices)
    if f.lo == -math.inf and f.hi == math.inf:
        return ""
    return f"{'(' if f.lo_open else '['}{_num(f.lo)}, {_num(f.hi)}]"


def _default(f: Field) -> str:
    if f.required:
        return "**required**"
    if f.default_text:
        return f.default_text
    if f.default is None:
        return "—"
    if isinstance(f.default, bool):
        return "true" if f.default else "false"
    if isinstance(f.default, str):
        return f'`"{f.default}"`' if f.default else '`""`'
    return f"`{_num(float(f.default))}`" if isinstance(f.default, (int, float)) else f"`{f.default}`"


def _kind(f: Field) -> str:
    if f.kind in ("table", "array of tables"):
        return f"{f.kind}, see [{SCHEMA[f.table].path}](#{_anchor(SCHEMA[f.table].path)})"
    if f.kind == DIST:
        return f"number or distribution"
    return f.kind


def _anchor(path: str) -> str:
    return re.sub(r"[^a-z0-9 _-]", "", _title(path).lower()).replace(" ", "-")


def _title(path: str) -> str:
    if path == DIST:
        return "distributions"
    return "the top level" if not path else f"[[{path[:-2]}]]" if path.endswith("[]") else f"[{path}]"


def _row(cells) -> str:
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


HEADER = ("key", "type", "unit", "default", "range", "meaning")


def _table(spec: TableSpec, fields: list[Field], notes: dict | None = None) -> list[str]:
    lines = [_row(HEADER), _row(["---"] * len(HEADER))]
    for f in fields:
        meaning, unit = note(spec.path, f.key, *(notes or {}).get(f.key, (f.meaning, f.unit)))
        lines.append(_row([f"`{f.key}`", _kind(f), unit, _default(f), _range(f), meaning]))
    return lines


def planner_tables() -> list[tuple[str, str, list[tuple[str, str, str, str]]]]:
    """(table path, owner class name, rows of (key, default, unit, meaning)) of the keys the planner accepts."""
    from ..planning.planner_config import PlannerConfig

    def accepted(sub: str | None, key: str, default) -> bool:
        value = 1 if isinstance(default, bool) or not isinstance(default, (int, float)) else default
        table = {key: value} if sub is None else {sub: {key: value}}
        try:
            PlannerConfig.from_table(table)
        except (ValueError, TypeError) as e:
            return "unknown key" not in str(e)
        return True

    out = []
    base = PlannerConfig()
    for path, sub in PLANNER_TABLES:
        obj = base if sub is None else getattr(base, sub)
        cls = type(obj)
        notes = field_notes(cls)
        rows = []
        for f in dataclasses.fields(cls):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value) or not accepted(sub, f.name, value):
                continue
            meaning, unit = note(path, f.name, *notes[f.name])
            shown = "none (wall time)" if value is None else f"`{value:g}`" if isinstance(value, float) else f"`{value}`"
            rows.append((f.name, shown, unit, meaning))
        out.append((path, cls.__name__, rows))
    return out


def render() -> str:
    lines = [
        "# Scenario files: the reference",
        "",
        "<!-- Generated by `python -m cpod_common.runner.scenario_reference --write` from the schema the loader checks",
        "     (cpod_common/world/scenarios.py, SCHEMA); do not edit by hand: tests/runner/test_scenario_reference.py fails when",
        "     this file is stale. -->",
        "",
        "A scenario is a TOML file. `cpod scenarios` lists the ones found by name (those shipped with cpod, and",
        "every `*.toml` in the folders of `$CPOD_SCENARIO_PATH`); `--scenario` takes a name or a path. The",
        "shipped `t_junction.toml` is commented. The loader is strict: a wrong type, a value out of range, a",
        "missing required key or a key it does not know is refused with one line naming the file, the key and the",
        "problem (and, for a typo, the key meant). Each trial draws the vehicles' starts, speeds, intentions and",
        "all noise from its seed, so a seed gives the same trial on every machine.",
        "",
        "Units are in the key names: `_m` metres, `_s` seconds, `_mps` metres per second, `_deg` degrees.",
        "Coordinates are metres, x east, y north.",
        "",
        "Tables: " + ", ".join(f"[{_title(p)}](#{_anchor(p)})" for p in SCHEMA),
        "",
    ]
    for path, spec in SCHEMA.items():
        lines += [f"## {_title(path)}", "", spec.meaning, ""]
        if path == "planner":
            for sub, owner, rows in planner_tables():
                lines += [f"### [{sub}]", "", f"Keys of `{owner}` (the planner's own validator accepts exactly "
                                              f"these).", "",
                          _row(("key", "default", "unit", "meaning")), _row(["---"] * 4)]
                lines += [_row((f"`{k}`", d, u, m)) for k, d, u, m in rows] + [""]
            continue
        notes = field_notes(spec.owner) if spec.owner is not None else None
        lines += _table(spec, list(spec.fields), notes) + [""]
    return "\n".join(lines).rstrip() + "\n"


def main(argv=None) -> int:
    from ..command_line import OneLineParser

    p = OneLineParser(prog="python -m cpod_common.runner.scenario_reference", description=__doc__.splitlines()[0])
    g = p.add_mutually_exclusive_group()
    g.add_argument("--write", action="store_true", help=f"rewrite {DOC}")
    g.add_argument("--check", action="store_true", help="exit 1 when the file is stale")
    args = p.parse_args(argv)
    text = render()
    if args.write:
        DOC.write_text(text)
        print(f"wrote {DOC}")
        return 0
    if args.check:
        current = DOC.read_text() if DOC.is_file() else ""
        if current != text:
            print(f"{DOC} is stale: run python -m cpod_common.runner.scenario_reference --write", file=sys.stderr)
            return 1
        return 0
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
