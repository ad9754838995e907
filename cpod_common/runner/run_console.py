"""The line per simulated second that ``cpod run`` prints, the same for both engines: where every vehicle is,
the ego–IOV gap, and what the ego decides (its a_acc and a_cpod, and its belief that the IOV drives NORMAL).
"""

from __future__ import annotations

import math

from ..world.intention import Intention
from ..wire.messages import Decision

NONE = "-"  # no decision yet, or an ego on the driver model (no planner)


def header(ids) -> str:
    return ("   t[s]  " + "  ".join(f"{v:>16s}" for v in ids)
            + f"   ego-iov gap[m]  {'a_acc':10s}  {'a_cpod':8s}  P(iov NORMAL)")


def line(t: float, world, ids, gap: float | None, decision: Decision | None) -> str:
    """One line at time ``t`` [s]; ``decision``: the ego's decision in force (None without a planner)."""
    cells = "  ".join(f"s={world.s[v]:6.1f} v={world.states[v].speed:4.1f}" for v in ids)
    gap = math.nan if gap is None else gap
    if decision is None:
        acts = f"{NONE:10s}  {NONE:8s}  {NONE}"
    else:
        belief = decision.beliefs.get(decision.iov) if decision.iov else None
        normal = f"{belief[Intention.NORMAL]:.2f}" if belief is not None else NONE
        acts = f"{decision.a_acc:10s}  {decision.a_cpod:8s}  {normal}"
    return f"  {t:5.1f}  {cells}   {gap:14.1f}  {acts}"
