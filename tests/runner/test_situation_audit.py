"""The shipped scenarios pose the paper's question (DESIGN §6-7): over 20 drawn trials of each (development seeds),
the IOV sees the obstacle at least 1.5 s before the ego's own sensors do (or the ego never sees it), the IOV
brakes for it only once it has seen it, and every trial has that event. Read from the situation audit that
every run records."""

import pytest

from cpod_common.runner.evaluation import run_in_process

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
