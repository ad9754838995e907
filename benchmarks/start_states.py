"""Start-state files: the first state of each game, one a line, in the problem's own coordinates.

Two solvers that play the games of one file play the same games (issue 19: before, each drew its own start
states, and on RockSample(7,8) ours had 3.1 good rocks a run where the reference had 4.6). The coordinates
are the problem's, not our state encoding, so that any solver can read them:

    # cpod start states: rocksample(7,8)
    # rover_x rover_y good_rocks   (x east, y north; bit i of good_rocks = rock i of the reference layout)
    0 3 181

Tag and LaserTag lines are ``robot_x robot_y opponent_x opponent_y`` on their maps (rows y = 0 up); Tiger's
is the tiger's side (0 left, 1 right). Lines starting with ``#`` are comments; the first names the problem,
and :func:`read` refuses a file written for another one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpod_common.planning.pomdp.model import BatchPOMDP
from cpod_common.planning.pomdp.problems import LaserTag, RockSample, Tag, Tiger

HEADER = "# cpod start states: "


def columns(model: BatchPOMDP) -> str:
    """The names of a line's fields, for the file's second comment."""
    if isinstance(model, RockSample):
        return "rover_x rover_y good_rocks   (x east, y north; bit i of good_rocks = rock i of the reference layout)"
    if isinstance(model, (Tag, LaserTag)):
        return "robot_x robot_y opponent_x opponent_y   (x east, y north; y = 0 is the map's first row)"
    if isinstance(model, Tiger):
        return "tiger_side   (0 left, 1 right)"
    raise TypeError(f"no start-state format for {type(model).__name__}")


def to_fields(model: BatchPOMDP, state: np.ndarray) -> list[int]:
    """A start state as the integers of its line."""
    if isinstance(model, RockSample):
        cell, mask = int(state[0]), int(state[1])
        return [cell % model.size, cell // model.size, mask]
    if isinstance(model, (Tag, LaserTag)):
        (rx, ry), (ox, oy) = model.floor.cells[int(state[0])], model.floor.cells[int(state[1])]
        return [rx, ry, ox, oy]
    if isinstance(model, Tiger):
        return [int(state[0])]
    raise TypeError(f"no start-state format for {type(model).__name__}")


def from_fields(model: BatchPOMDP, fields: list[int]) -> np.ndarray:
    """The state row of a line's integers; ``ValueError`` where they name no state of ``model``."""
    if isinstance(model, RockSample):
        x, y, mask = fields
        if not (0 <= x < model.size and 0 <= y < model.size and 0 <= mask < 1 << model.num_rocks):
            raise ValueError(f"no RockSample({model.size},{model.num_rocks}) state: {fields}")
        return np.array([y * model.size + x, mask], dtype=np.int64)
    if isinstance(model, (Tag, LaserTag)):
        rx, ry, ox, oy = fields
        try:
            rob, opp = model.floor.cell_at(rx, ry), model.floor.cell_at(ox, oy)
        except KeyError:
            raise ValueError(f"not two free cells of the map: {fields}") from None
        if isinstance(model, LaserTag):
            return model.start_state(rob, opp)
        return np.array([rob, opp], dtype=np.int64)
    if isinstance(model, Tiger):
        (side,) = fields
        if side not in (0, 1):
            raise ValueError(f"the tiger's side is 0 or 1, not {side}")
        return np.array([side], dtype=np.int64)
    raise TypeError(f"no start-state format for {type(model).__name__}")


def write(path: str | Path, problem: str, model: BatchPOMDP, states: list[np.ndarray]) -> None:
    lines = [HEADER + problem, "# " + columns(model)]
    lines += [" ".join(str(v) for v in to_fields(model, s)) for s in states]
    Path(path).write_text("\n".join(lines) + "\n")


def read(path: str | Path, problem: str, model: BatchPOMDP) -> list[np.ndarray]:
    """The start states of a file written for ``problem``; ``ValueError`` on another problem or a bad line."""
    text = Path(path).read_text().splitlines()
    if not text or not text[0].startswith(HEADER):
        raise ValueError(f"{path}: not a start-state file (its first line must be {HEADER!r} and the problem)")
    written_for = text[0][len(HEADER):].strip()
    if written_for != problem:
        raise ValueError(f"{path}: start states of {written_for}, not of {problem}")
    states = []
    for number, line in enumerate(text[1:], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            states.append(from_fields(model, [int(v) for v in line.split()]))
        except ValueError as e:
            raise ValueError(f"{path}:{number}: {e}") from None
    if not states:
        raise ValueError(f"{path}: no start state")
    return states
