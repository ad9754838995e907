"""The same seed, scenario and planner budget give identical decisions and results in the distributed lockstep
run and in the in-process Simulation."""

import pytest

from .support import EGO_AGENT_ERROR, strip_wall

ENGINE_ONLY = {"engine", "wall_s", "clock", "run_id", "manifest", "interrupted", "sim_s", "realtime_factor", "links", "ego_v2v",
               "world_bad_messages", "stale_controls", "rejected", "attacks_seen"}
CASES = [("t_junction", "probe-schedule"), ("single_lane", "probe-schedule"), ("t_junction", "driver")]
if EGO_AGENT_ERROR is None:
    CASES += [("t_junction", "cpod"), ("single_lane", "cpod")]


@pytest.mark.parametrize("scenario, mode", CASES)
def test_distributed_lockstep_equals_in_process(runs, scenario, mode):
    dist, ref = dict(runs.get(scenario, mode)[0]), dict(runs.get(scenario, mode, in_process=True)[0])
    assert strip_wall(dist.pop("decisions")) == strip_wall(ref.pop("decisions"))
    common = {k: v for k, v in dist.items() if k not in ENGINE_ONLY}
    assert common == {k: v for k, v in ref.items() if k not in ENGINE_ONLY}
    assert dist["controls_digest"] == ref["controls_digest"]
