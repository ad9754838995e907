"""The floor of Tag and LaserTag: a grid of free cells, the robot's moves and an opponent that evades it.

As in the reference's ``BaseTag`` (AdaCompNUS/despot, ``examples/cpp_models/tag``). The map is a list of
rows, ``y = 0`` first, ``#`` an obstacle; cells are numbered row by row (``y`` then ``x``) as the reference's
``Floor``. Actions: 0 north (+y), 1 east, 2 south, 3 west, 4 tag. A move into an obstacle or off the grid
leaves the robot in place and costs -1, as every move does; tagging earns ``tag_reward`` and ends the
episode when robot and opponent share a cell, otherwise it costs ``-tag_reward``. The opponent moves away
from the robot's current cell: along each axis it steps away with probability 0.4 (or 0.2 each way when
aligned on that axis) and stays with probability 0.2, so it moves away with total probability 0.8; a step
into an obstacle leaves it in place. A state is the pair (robot cell, opponent cell), indexed
``robot * num_cells + opponent``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

NORTH, EAST, SOUTH, WEST, TAG = 0, 1, 2, 3, 4
DIRECTIONS = ((0, 1), (1, 0), (0, -1), (-1, 0))  # reference Compass order: N, E, S, W


class TagFloor:
    """Cells, moves, the opponent's transition and floor distances of one map; see the module docstring."""

    def __init__(self, rows: tuple[str, ...], tag_reward: float = 10.0) -> None:
        self.rows = tuple(rows)
        self.height, self.width = len(rows), max(len(r) for r in rows)
        self.cells = [(x, y) for y, row in enumerate(rows) for x, ch in enumerate(row) if ch != "#"]
        self.num_cells = nc = len(self.cells)
        self.index = {c: i for i, c in enumerate(self.cells)}
        self.move = np.empty((nc, 5), dtype=np.int64)  # robot cell after each action
        for i, (x, y) in enumerate(self.cells):
            for a, (dx, dy) in enumerate(DIRECTIONS):
                self.move[i, a] = self.index.get((x + dx, y + dy), i)
            self.move[i, TAG] = i
        self._build_opponent_tables()
        self._build_step_tables(tag_reward)
        self.distance = self._distances()

    def cell_at(self, x: int, y: int) -> int:
        """Index of the free cell ``(x, y)``; ``KeyError`` for an obstacle or a point off the grid."""
        return self.index[(x, y)]

    # ------------------------------------------------------------------ tables
    def _build_opponent_tables(self) -> None:
        """Cumulative opponent move distribution per (robot, opponent) (reference ``OppTransitionDistribution``)."""
        nc = self.num_cells
        index = self.index
        self.opp_next = np.zeros((nc, nc, 5), dtype=np.int64)
        self.opp_cum = np.ones((nc, nc, 5))
        self.opp_prob = np.zeros((nc, nc, nc))  # full transition matrix for value iteration
        for r, (rx, ry) in enumerate(self.cells):
            for o, (ox, oy) in enumerate(self.cells):
                dist: dict[int, float] = {}

                def add(dx, dy, p):
                    """Add probability ``p`` to the cell at offset (dx, dy), or to staying if it is blocked."""
                    j = index.get((ox + dx, oy + dy), o)
                    dist[j] = dist.get(j, 0.0) + p

                if ox == rx:
                    add(1, 0, 0.2)
                    add(-1, 0, 0.2)
                else:
                    add(1 if ox > rx else -1, 0, 0.4)
                if oy == ry:
                    add(0, 1, 0.2)
                    add(0, -1, 0.2)
                else:
                    add(0, 1 if oy > ry else -1, 0.4)
                add(0, 0, 0.2)
                items = sorted(dist.items())  # the reference iterates a std::map
                cum = np.cumsum([p for _, p in items])
                k = len(items)
                self.opp_next[r, o, :k] = [j for j, _ in items]
                self.opp_next[r, o, k:] = items[-1][0]
                self.opp_cum[r, o, :k] = cum
                self.opp_cum[r, o, k - 1:] = np.inf  # absorb rounding: the last entry catches u ~ 1
                for j, p in items:
                    self.opp_prob[r, o, j] = p
        # every move probability is a multiple of 0.2, so the first entry with cum >= u depends
        # only on the fifth of [0, 1) that u falls in: one lookup instead of five comparisons
        mid = (np.arange(5) + 0.5) / 5
        k = (self.opp_cum.reshape(nc * nc, 5)[:, None, :] < mid[None, :, None]).sum(axis=2)
        self.opp_by_fifth = np.take_along_axis(self.opp_next.reshape(nc * nc, 5), k, axis=1).ravel()

    def _build_step_tables(self, tag_reward: float) -> None:
        """Per ``state * 5 + action``: the robot's next cell, the reward and whether the episode ends."""
        nc = self.num_cells
        rob, opp = np.divmod(np.arange(nc * nc), nc)
        caught = (rob == opp)[:, None]
        is_tag = (np.arange(5) == TAG)[None, :]
        self.next_rob_sa = self.move[rob].ravel()
        self.reward_sa = np.where(is_tag, np.where(caught, tag_reward, -tag_reward), -1.0).ravel()
        self.terminal_sa = (is_tag & caught).ravel()

    def _distances(self) -> np.ndarray:
        """All-pairs shortest-path distances on the floor (breadth-first search)."""
        nc = self.num_cells
        dist = np.full((nc, nc), np.inf)
        for s in range(nc):
            dist[s, s] = 0
            queue = deque([s])
            while queue:
                c = queue.popleft()
                for a in range(4):
                    n = self.move[c, a]
                    if dist[s, n] == np.inf:
                        dist[s, n] = dist[s, c] + 1
                        queue.append(n)
        if np.isinf(dist).any():
            raise ValueError("every free cell of the floor must be reachable from every other")
        return dist.astype(np.int64)

    def shortest_path_value(self, discount: float, tag_reward: float) -> np.ndarray:
        """``(nc, nc)``: walk straight to the opponent as if it stood still, then tag (``TagSPParticleUpperBound``)."""
        d = self.distance
        return -(1 - discount**d) / (1 - discount) + tag_reward * discount**d
