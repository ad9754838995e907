"""What the IOV's map is worth to the model at one decision: the value of information that DESPOT weighs against
R_comm.

``value_of_the_map`` searches the decision's own particles again with R_comm = 0 and returns the best ACTIVE root
action's lower bound less the best DEACTIVE one's. It is 0 where ACTIVE shows the search nothing that changes
the decisions that follow, and above the price ``-r_comm`` where the search would buy the map for what it
reveals. ``python -m cpod_common.runner.map_value`` prints it at every decision of a trial.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from .cpod_model import ACTIVE, DEACTIVE, CpodModel, action_of
from .pomdp.despot import Despot, DespotConfig


class SearchInputs(NamedTuple):
    """What one decision's search started from (``EgoAgent.last_search``)."""
    model: CpodModel
    particles: np.ndarray
    weights: np.ndarray | None
    config: DespotConfig


def value_of_the_map(search: SearchInputs, trials: int | None = None) -> float:
    """max_a Q(ACTIVE, a) - max_a Q(DEACTIVE, a) of a search with R_comm = 0 (``trials``: its budget, else the
    decision's own); 0 where the root's bounds meet before any trial (nothing is left to decide). A pinned model
    (cpwo, cpw, rule, or cpod with no IOV to ask) decides no sharing: an error."""
    m = search.model
    if m.pinned is not None:
        raise ValueError("value_of_the_map: the model's a_cpod is pinned, so the search never weighs the map")
    free = CpodModel(m.ctx, m.tables, dataclasses.replace(m.cfg, r_comm=0.0), m.discount, pinned_cpod=None)
    config = search.config if trials is None else dataclasses.replace(search.config, max_trials=trials)
    solver = Despot(free, config)
    solver.search_particles(search.particles, search.weights)
    if solver.root.children is None:  # the root's bounds met before any trial: no choice left for a map to change
        return 0.0
    q = {c.action: c.lower for c in solver.root.children}
    return max(q[action_of(ACTIVE, a)] for a in range(3)) - max(q[action_of(DEACTIVE, a)] for a in range(3))
