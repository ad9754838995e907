"""The grid of a sweep: scenario overrides by dotted key, each grid point checked as the loader checks a file.

``--vary KEY=LO:HI:N`` gives an axis of N evenly spaced values from LO to HI; ``--vary KEY1,KEY2=LO:HI:N`` ties
several keys to one axis (they take the same value: a main road's speed limit and its vehicle's start speed).
A grid point sets one value of every axis.

A KEY is a dotted path into the scenario's TOML: a table's key (``v2v.range_m``, ``sim.max_time_s``,
``planner.max_trials``), or an entry of an array of tables by its id, then its key (``vehicles.hidden.speed_mps``,
``buildings.corner_sw.setback_m``, ``vehicles.hidden.start.eta_offset_s``, ``lanes.main_east_in.speed_limit_mps``;
a ``[[traffic]]`` entry is named by its lane). The key is looked up in the loader's own schema
(:data:`cpod_common.world.scenarios.SCHEMA`): only a number can be swept, a key the schema does not know is named
with the key meant, and every grid point's scenario is loaded by :func:`cpod_common.world.scenarios.from_data`, so a
value out of range is refused as in a file. Every error is one line that names the ``--vary`` at fault.
"""

from __future__ import annotations

import copy
import difflib
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..planning.planner_config import checked
from ..world import scenarios
from ..world.scenarios import DIST, INTEGER, NUMBER, SCHEMA, TABLE, TABLES, TYPO_CUTOFF

ENTRY_NAMES = {"traffic[]": "lane"}  # the key that names an entry of an array of tables (else its id)
# keys that a sweep's in-process trials do not model (the Simulation's link is the paper's: range only), so a
# range of them would change nothing; loss and delay are refused by value, at any point where they are not 0
IN_PROCESS_IGNORES = {"v2v.bandwidth_kbps": "the link's bandwidth"}
SWEEPABLE = (NUMBER, INTEGER, DIST)


class SweepError(ValueError):
    """A sweep that cannot run as asked; the message is one line naming the argument at fault."""


@dataclass(frozen=True)
class Axis:
    """One ``--vary``: its keys (tied: they take the same value) and its values, as given in ``text``."""

    keys: tuple[str, ...]
    values: tuple[float | int, ...]
    text: str

    @property
    def label(self) -> str:
        return self.keys[0] + (f" (+{len(self.keys) - 1} tied)" if len(self.keys) > 1 else "")


@dataclass(frozen=True)
class GridPoint:
    """One point of the grid: its index (the grid's order, the last axis fastest) and every key's value."""

    index: int
    settings: tuple[tuple[str, float | int], ...]

    def describe(self) -> str:
        return ", ".join(f"{k} = {v!r}" for k, v in self.settings)


def _number(text: str, what: str, vary: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not math.isfinite(x):
        raise SweepError(f"--vary {vary}: {what} must be a number, got {text!r}")
    return x


def parse_vary(text: str) -> tuple[tuple[str, ...], tuple[float | int, ...]]:
    """``KEY[,KEY...]=LO:HI:N`` → (keys, values). Integer values when LO and HI are written as integers."""
    keys_text, sep, rng = text.partition("=")
    keys = tuple(k.strip() for k in keys_text.split(","))
    if not sep or not all(keys):
        raise SweepError(f"--vary {text}: expected KEY=LO:HI:N (for example vehicles.hidden.speed_mps=6:14:5)")
    parts = rng.split(":")
    if len(parts) != 3:
        raise SweepError(f"--vary {text}: expected the range LO:HI:N after '=', got {rng!r}")
    lo, hi = _number(parts[0], "LO", text), _number(parts[1], "HI", text)
    try:
        n = int(parts[2])
    except ValueError:
        raise SweepError(f"--vary {text}: N must be a whole number of values, got {parts[2]!r}") from None
    if n < 1:
        raise SweepError(f"--vary {text}: N = {n}: give at least one value")
    if n == 1 and lo != hi:
        raise SweepError(f"--vary {text}: N = 1 is one value: LO and HI must be equal")
    values = [float(v) for v in np.linspace(lo, hi, n)]
    if all(p.strip().lstrip("+-").isdigit() for p in parts[:2]) and all(v.is_integer() for v in values):
        return keys, tuple(int(v) for v in values)
    return keys, tuple(values)


# ------------------------------------------------------------------------------------------ keys
@dataclass(frozen=True)
class KeyPath:
    """Where a dotted key lands in a scenario's TOML: the steps to its table (a dict key, or an index into an
    array of tables) and the schema field of its value (None in a table the planner validates itself)."""

    steps: tuple[str | int, ...]
    leaf: str
    field: scenarios.Field | None


def _unknown(key: str, part: str, spec: scenarios.TableSpec) -> SweepError:
    close = difflib.get_close_matches(part, [f.key for f in spec.fields], n=1, cutoff=TYPO_CUTOFF)
    where = spec.path or "the top level"
    return SweepError(f"--vary {key}: unknown key {part!r} in {where}" + (f"; did you mean {close[0]!r}?" if close else ""))


def locate(raw: dict, key: str, file: str) -> KeyPath:
    """Resolve a dotted ``key`` against the scenario's TOML ``raw`` and the loader's schema; SweepError when it
    names no number that the scenario could hold."""
    parts = key.split(".")
    spec, node, steps, i = SCHEMA[""], raw, [], 0
    while i < len(parts):
        part = parts[i]
        if not spec.fields:  # a table whose owner validates its keys ([planner]): any nesting, checked on load
            if i == len(parts) - 1:
                return KeyPath(tuple(steps), part, None)
            steps.append(part)
            node = node.get(part, {}) if isinstance(node, dict) else {}
            i += 1
            continue
        f = spec.field(part)
        if f is None:
            raise _unknown(key, part, spec)
        last = i == len(parts) - 1
        if f.kind == TABLE:
            if last:
                raise SweepError(f"--vary {key}: {part!r} is a table; name one of its keys ({key}.KEY)")
            steps.append(part)
            node, spec, i = node.get(part, {}), SCHEMA[f.table], i + 1
        elif f.kind == TABLES:
            entries = node.get(part, [])
            name_key = ENTRY_NAMES.get(f.table, "id")
            if last:
                raise SweepError(f"--vary {key}: {part!r} is an array of tables; name an entry by its {name_key} "
                                 f"({key}.{name_key.upper()}.KEY)")
            names = [e.get(name_key) for e in entries if isinstance(e, dict)]
            entry = parts[i + 1]
            if entry not in names:
                raise SweepError(f"--vary {key}: {file} has no {part} entry {entry!r} "
                                 f"(its {part}: {', '.join(map(str, names)) or 'none'})")
            if i + 1 == len(parts) - 1:
                raise SweepError(f"--vary {key}: name a key of {part} entry {entry!r} ({key}.KEY)")
            index = names.index(entry)
            steps += [part, index]
            node, spec, i = entries[index], SCHEMA[f.table], i + 2
        elif f.kind in SWEEPABLE:
            if not last:
                raise SweepError(f"--vary {key}: {'.'.join(parts[:i + 1])} is a number, not a table")
            return KeyPath(tuple(steps), part, f)
        else:
            raise SweepError(f"--vary {key}: a range of numbers cannot set it: it is a {f.kind}"
                             + (f" ({', '.join(f.choices)})" if f.choices else ""))
    raise SweepError(f"--vary {key}: no key")  # unreachable: the loop returns or raises


def set_value(raw: dict, where: KeyPath, value) -> None:
    """Set the key in ``raw`` (in place), making the tables on the way that the file leaves out."""
    node = raw
    for step in where.steps:
        if isinstance(step, int):
            node = node[step]
        else:
            node = node.setdefault(step, {})
    node[where.leaf] = value


def apply_settings(raw: dict, settings, file: str) -> dict:
    """A copy of the TOML ``raw`` with every ``(key, value)`` of ``settings`` set."""
    out = copy.deepcopy(raw)
    for key, value in settings:
        set_value(out, locate(out, key, file), value)
    return out


def point_scenario(raw: dict, settings, file: str) -> scenarios.Scenario:
    """The scenario of one grid point: the base TOML with its settings, loaded as a file is."""
    return checked(scenarios.from_data(apply_settings(raw, settings, file), Path(file)))


# ------------------------------------------------------------------------------------------ the grid
@dataclass(frozen=True)
class Grid:
    """The axes over a base scenario's TOML, and every point of their product."""

    file: str
    raw: dict
    axes: tuple[Axis, ...]
    paths: dict[str, KeyPath]

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(k for a in self.axes for k in a.keys)

    def points(self) -> list[GridPoint]:
        combos = itertools.product(*(a.values for a in self.axes))
        return [GridPoint(i, tuple((k, self.typed(k, v)) for a, v in zip(self.axes, combo) for k in a.keys))
                for i, combo in enumerate(combos)]

    def typed(self, key: str, value):
        """The value as the key's schema types it: an int for an integer, a float for a number."""
        f = self.paths[key].field
        if f is None:
            return value
        return int(value) if f.kind == INTEGER else float(value)

    def scenario_at(self, settings) -> scenarios.Scenario:
        return point_scenario(self.raw, settings, self.file)


def build_grid(file: str, raw: dict, varies: list[str]) -> Grid:
    """The grid of ``--vary`` texts over the scenario TOML ``raw`` read from ``file``: every key resolved, every
    value of every axis loaded on its own (errors name that --vary and value), then every point (errors name
    the point). Raises SweepError."""
    if not varies:
        raise SweepError("--vary: give at least one KEY=LO:HI:N")
    axes, paths = [], {}
    for text in varies:
        keys, values = parse_vary(text)
        for k in keys:
            if k in paths:
                raise SweepError(f"--vary {text}: {k} is varied twice")
            where = locate(raw, k, file)
            if k in IN_PROCESS_IGNORES:
                raise SweepError(f"--vary {text}: a sweep runs its trials in-process, which does not model "
                                 f"{IN_PROCESS_IGNORES[k]} (only the services' bridge does): it would change nothing")
            if where.field is not None and where.field.kind == INTEGER and not all(float(v).is_integer() for v in values):
                raise SweepError(f"--vary {text}: {k} is an integer, but the range gives {list(values)}")
            paths[k] = where
        axes.append(Axis(keys, values, text))
    grid = Grid(file, raw, tuple(axes), paths)
    for axis in grid.axes:
        for v in axis.values:
            _check(grid, tuple((k, grid.typed(k, v)) for k in axis.keys), f"--vary {axis.text}: at {v!r}")
    if len(grid.axes) > 1:
        for p in grid.points():
            _check(grid, p.settings, f"--vary: the point {p.describe()}")
    return grid


def _check(grid: Grid, settings, where: str) -> None:
    from ..world.link_model import services_only

    try:
        scenario = grid.scenario_at(settings)
    except scenarios.ScenarioError as e:
        raise SweepError(f"{where}: {e}") from None
    why = services_only(scenario.link)
    if why:
        raise SweepError(f"{where}: {why}; a sweep runs its trials in-process, where the link is the paper's "
                         f"perfect one")
