import pytest

from cpod_common.world import scenarios

# A tiny crossing, for the tests of road users other than cars: a road along y = 0 (east), a parking lane along its
# south side (y = -4), and a crosswalk across both at x = 30, walked south to north at 1.4 m/s with the right of way.
# The ego stands at the road's start (0, 0); a van parked at x = 15 on the parking lane stands on the line from the
# ego to the pedestrian waiting at the crosswalk's southern end (30, -8).
CROSSWALK = """
name = "crosswalk"

[sim]
dt_s = 0.1
max_time_s = 30.0
goal_margin_m = 5.0

[[lanes]]
id = "road"
points = [[0.0, 0.0], [80.0, 0.0]]
speed_limit_mps = 8.0

[[lanes]]
id = "kerb"
points = [[0.0, -4.0], [80.0, -4.0]]
speed_limit_mps = 8.0

[[lanes]]
id = "crosswalk"
points = [[30.0, -8.0], [30.0, 8.0]]
speed_limit_mps = 1.4
priority = 1
width_m = 3.0

[[routes]]
id = "road"
lanes = ["road"]

[[routes]]
id = "kerb"
lanes = ["kerb"]

[[routes]]
id = "walk"
lanes = ["crosswalk"]

[[vehicles]]
id = "ego"
role = "ego"
route = "road"
start = { s_m = 0.0 }
speed_mps = 0.0
intention = { STOPPING = 1.0 }

[[vehicles]]
id = "van"
role = "obstacle"
hazard = false
route = "kerb"
start = { s_m = 15.0 }
speed_mps = 0.0
intention = { STOPPING = 1.0 }

[[vehicles]]
id = "ped"
role = "obstacle"
kind = "pedestrian"
route = "walk"
start = { s_m = 0.0 }
speed_mps = 0.0
"""


@pytest.fixture
def crosswalk(tmp_path):
    """``make(old=new, ...)``: the crossing above with each text ``old`` replaced once by ``new``, loaded."""

    def make(replace: dict[str, str] | None = None, name: str = "crosswalk.toml") -> scenarios.Scenario:
        text = CROSSWALK
        for old, new in (replace or {}).items():
            assert text.count(old) == 1, old
            text = text.replace(old, new)
        path = tmp_path / name
        path.write_text(text)
        return scenarios.load(path)

    return make
