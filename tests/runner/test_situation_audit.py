"""The shipped scenarios pose the paper's question (DESIGN §6-7): over 20 drawn trials of each (development seeds),
the IOV sees the obstacle at least 1.5 s before the ego's own sensors do (or the ego never sees it), the IOV
brakes for it only once it has seen it, and every trial has that event. Read from the situation audit that
every run records."""

import math
import statistics

import pytest

from cpod_common.runner.evaluation import run_in_process
from cpod_common.world import scenarios

LEAD_S = 1.5


def audits(scenario, mode, seeds):
    return [run_in_process(scenario, mode, seed, with_trace=False)[0]["situation"] for seed in seeds]


@pytest.mark.parametrize("name", ["t_junction", "single_lane"])
def test_every_trial_poses_the_question(name, request):
    scenario = request.getfixturevalue(name)
    obstacle = "hidden" if name == "t_junction" else "front"
    drivers = audits(scenario, "driver", range(20))  # the ego on the driver model
    planners = audits(scenario, "cpwo", range(20, 24))  # and planning without the IOV's map
    for seed, a in zip([*range(20), *range(20, 24)], drivers + planners):
        where = f"{name} seed {seed}: {a}"
        assert a["obstacle"] == obstacle, where
        assert a["iov_first_sight_s"] is not None and a["info_lead_s"] >= LEAD_S, where
        assert a["iov_event_s"] is not None, where  # the IOV stops or gives way for it
        assert a["iov_brake_onset_s"] >= a["iov_first_sight_s"], where
    if name == "t_junction":  # the IOV first drives on at its normal speed, seeing nothing for seconds
        assert min(a["iov_first_sight_s"] for a in drivers) >= 4.0
    else:  # the IOV hides the front vehicle from the ego for the whole trial
        assert all(a["ego_first_sight_s"] is None for a in drivers + planners)


# Scenarios where the IOV's own motion does not signal the hazard (cpod issue 25): there the IOV must see it
# first, and must not react to it before the ego's own sensors see it, or its motion would tell the ego what
# its map does. Checked on the IOV's true speed over that window, from the trace, and on the audit's onset.
SILENT_IOV = {"cut_out": "stopped", "blind_junction": "hidden", "give_way_violator": "violator",
              "pedestrian": "pedestrian"}  # its parked van is scenery (hazard = false), never the obstacle
REACTION_MPS = 1.0  # a drop of the IOV's speed this large within the window is a reaction [m/s]


def largest_drop(speeds):
    """The largest fall of a speed series below its running maximum [m/s]."""
    top, drop = -math.inf, 0.0
    for v in speeds:
        top = max(top, v)
        drop = max(drop, top - v)
    return drop


@pytest.mark.parametrize("name", sorted(SILENT_IOV))
def test_the_iov_sees_the_hazard_first_and_does_not_show_it(name):
    scenario = scenarios.load(name)
    dt = scenario.sim.dt
    leads = []
    for seed in range(20):  # development seeds, the ego on the driver model
        metrics, trace = run_in_process(scenario, "driver", seed)
        a = metrics["situation"]
        where = f"{name} seed {seed}: {a}"
        assert a["obstacle"] == SILENT_IOV[name], where
        assert a["iov_first_sight_s"] is not None and a["info_lead_s"] > 0, where  # the IOV saw it first
        ego_sight = a["ego_first_sight_s"]
        assert a["iov_brake_onset_s"] is None or (ego_sight is not None and a["iov_brake_onset_s"] >= ego_sight), where
        # the IOV's true speed at ticks 0, 1, ...: its start, then after every step
        speeds = [trace["initial"]["iov"]["speed_mps"], *trace["ticks"]["iov_speed_mps"]]
        first, last = round(a["iov_first_sight_s"] / dt), len(speeds) if ego_sight is None else round(ego_sight / dt)
        assert largest_drop(speeds[first:last + 1]) < REACTION_MPS, where
        leads.append(a["info_lead_s"])
    assert statistics.median(leads) >= LEAD_S, (name, leads)
