"""The ego's planner settings: DESPOT's budget, the CPoD model's constants and the belief tracker's, read from a
scenario's ``[planner]`` table.

The world's scenario loader (cpod_common.world.scenarios) keeps that table as data, for the world does not
know the planner; :func:`checked` and :func:`load_scenario` validate it here, with the same errors
(:class:`~cpod_common.world.scenarios.ScenarioError`, naming the file and the key) that loading gave before.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

from ..world import scenarios
from ..world.scenarios import Scenario, ScenarioError
from .belief_tracker import BeliefConfig
from .cpod_model import CpodConfig

OCCLUSION = ("paper", "hypotheses")  # [planner] occlusion: the models of what the ego does not see


@dataclass(frozen=True)
class PlannerConfig:
    """DESPOT settings of the ego and its model's constants; a scenario's ``[planner]`` table overrides them."""

    num_scenarios: int = 100  # K
    search_depth: int = 20  # D: 10 s ahead at 0.5 s a step
    # default-policy rollouts stop here and take the model's tail value (brake and wait); at D they run to the
    # search depth: cut at 8 steps, that tail left the root's lower bound at half of what search finds
    rollout_depth: int = 20
    max_trials: int | None = 40  # a trial budget makes decisions deterministic; None uses wall time
    # with the trial budget, the search also stops once its rollouts have stepped this many particle-steps: the
    # deterministic bound on a decision's cost where trials run deep and nodes keep their particles (an ego that
    # waits behind a stopped car); 0: none
    max_rollout_work: int = 150_000
    time_per_move: float = 0.1  # wall budget when max_trials is None [s]
    xi: float = 0.95
    pruning_constant: float = 0.0  # lambda
    discount: float = 0.95
    relevance_m: float = 100.0  # vehicles farther than this from the ego stay out of the model
    # what the ego does not see: "paper" models only the extended map's vehicles (paper §IV-B-2); "hypotheses"
    # adds vehicles tracked but unseen now and hypotheses of unseen traffic ([[traffic]]), and observes in the
    # tree what the ego and, after an ACTIVE step, the IOV would see (cpod_common.planning.occluded_vehicles). The
    # default is "hypotheses", chosen on the development seeds 0-99 (README: Results)
    occlusion: str = "hypotheses"
    track_memory_s: float = 6.0  # "hypotheses": a tracked vehicle unseen this long leaves the model [s]
    # "hypotheses": the search's K particles are resampled from M·K candidates weighed by the IOV's behaviour
    # (sampling-importance-resampling), so that the few draws that explain its braking are not lost among K
    candidates_per_scenario: int = 1  # M; 1: the K draws and their weights go to the search as they are
    # the fixed policies of a_cpod (the ego's modes "rule" and "periodic"; the POMDP still plans a_acc). Every
    # belief keeps a floor (the tracker's min_prob), so rule_normal_below = 1 is ACTIVE whenever the IOV is seen
    rule_normal_below: float = 0.5  # "rule": ACTIVE while the IOV's NORMAL belief is under this [-]
    rule_slowing_mps: float = 0.25  # "rule": also ACTIVE while the IOV slows by more than this, decision to decision [m/s]
    periodic_every: int = 4  # "periodic": ACTIVE on decisions k = 0, n, 2n, ... (k = 0: the ego's first) [-]
    model: CpodConfig = field(default_factory=CpodConfig)
    belief: BeliefConfig = field(default_factory=BeliefConfig)

    @classmethod
    def from_table(cls, table: dict) -> "PlannerConfig":
        table = dict(table)
        model = CpodConfig.from_table(table.pop("model", {}))
        belief = _belief_config(table.pop("belief", {}))
        unknown = set(table) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"planner: unknown key {sorted(unknown)[0]!r}")
        kw = {}
        if "occlusion" in table:
            occlusion = table.pop("occlusion")
            if occlusion not in OCCLUSION:
                raise ValueError(f"planner.occlusion: {occlusion!r} is not one of {', '.join(OCCLUSION)}")
            kw["occlusion"] = occlusion
        for k, v in table.items():
            default = cls.__dataclass_fields__[k].default
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"planner.{k}: expected a number, got {v!r}")
            kw[k] = int(v) if isinstance(default, int) or k == "max_trials" else float(v)
        _check_policies(table)
        if kw.get("candidates_per_scenario", 1) < 1:
            got = kw["candidates_per_scenario"]
            raise ValueError(f"planner.candidates_per_scenario: expected at least 1, got {got}")
        if kw.get("max_trials", 1) is not None and kw.get("max_trials", 1) <= 0:
            kw["max_trials"] = None  # 0 in a file means: use the wall-time budget
        return cls(model=model, belief=belief, **kw)


def _check_policies(table: dict) -> None:
    """The fixed policies' settings (numbers already): a NORMAL belief threshold within [0, 1], a speed drop of at
    least 0 m/s, a period of a whole number of decisions, at least 1."""
    if "rule_normal_below" in table and not 0.0 <= table["rule_normal_below"] <= 1.0:
        raise ValueError(f"planner.rule_normal_below: expected a belief within [0, 1], got {table['rule_normal_below']!r}")
    if "rule_slowing_mps" in table and not 0.0 <= table["rule_slowing_mps"] < math.inf:
        raise ValueError(f"planner.rule_slowing_mps: expected a speed drop of at least 0 m/s, "
                         f"got {table['rule_slowing_mps']!r}")
    n = table.get("periodic_every", 1)
    if not (math.isfinite(n) and float(n).is_integer() and n >= 1):
        raise ValueError(f"planner.periodic_every: expected a whole number of decisions, at least 1, got {n!r}")


def _belief_config(table: dict) -> BeliefConfig:
    """A scenario's ``[planner.belief]`` table over the tracker's defaults (numbers only; unknown keys are errors)."""
    allowed = {"switch_prob", "relax_rate", "anticipation_s", "update_period_s", "max_accel_estimate"}
    unknown = set(table) - allowed
    if unknown:
        raise ValueError(f"planner.belief: unknown key {sorted(unknown)[0]!r}")
    for k, v in table.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
            raise ValueError(f"planner.belief.{k}: expected a non-negative number, got {v!r}")
    return BeliefConfig(**{k: float(v) for k, v in table.items()})


def checked(scenario: Scenario) -> Scenario:
    """``scenario``, once its ``[planner]`` table reads as a :class:`PlannerConfig`; else ScenarioError."""
    try:
        PlannerConfig.from_table(scenario.planner)
    except (ValueError, TypeError) as e:
        raise ScenarioError(f"{scenario.path}: {e}") from None
    return scenario


def load_scenario(name_or_path: str | os.PathLike) -> Scenario:
    """:func:`cpod_common.world.scenarios.load`, the ``[planner]`` table checked too: what a run loads."""
    return checked(scenarios.load(name_or_path))
