"""IOV identification at the T-junction: the connected leader, else the vehicle at the conflict zone."""

import numpy as np
import pytest

from cpod_common.planning.iov import identify_iov
from cpod_common.world.perception import perceived_objects
from cpod_common.world.truth import World

EGO_ROUTE = "minor_to_east"


def on(network, route_id, s, vid, speed):
    """A hand-made world-frame object ``(id, x, y, heading, speed)`` at ``s`` [m] along a route."""
    x, y, h = network.routes[route_id].point_at(s)
    return (vid, float(x), float(y), float(h), speed)


def connected_ids(scenario):
    return {v.id for v in scenario.vehicles if v.connected}


@pytest.mark.parametrize("seed", range(8))
def test_the_connected_leader_is_the_iov_at_the_start(t_junction, seed):
    trial = t_junction.draw(seed)
    world = World(t_junction, trial)
    objects = perceived_objects(world.sensor_frames()["ego"].map)
    iov = identify_iov(EGO_ROUTE, trial.vehicles["ego"].s, objects, t_junction.network, connected_ids(t_junction),
                       ego_id="ego")
    assert iov == "iov"


def test_nearest_connected_ahead_wins_and_unconnected_or_behind_do_not_count(t_junction):
    net = t_junction.network
    objects = [on(net, EGO_ROUTE, 120.0, "far", 5.0), on(net, EGO_ROUTE, 100.0, "near", 5.0),
               on(net, EGO_ROUTE, 95.0, "unconnected", 5.0), on(net, EGO_ROUTE, 80.0, "behind", 5.0)]
    assert identify_iov(EGO_ROUTE, 90.0, objects, net, {"far", "near", "behind"}) == "near"
    assert identify_iov(EGO_ROUTE, 90.0, objects, net, lambda vid: vid == "far") == "far"
    against = [("wrong_way", *on(net, EGO_ROUTE, 100.0, "x", 5.0)[1:3], -np.pi / 2, 5.0)]
    assert identify_iov(EGO_ROUTE, 90.0, against, net, {"wrong_way"}) is None


def test_falls_back_to_the_vehicle_at_the_conflict_zone(t_junction):
    net = t_junction.network
    zone = net.conflicts_on(EGO_ROUTE)[0]
    _, _, other, o_enter, _ = zone.on(EGO_ROUTE)
    assert other == "main_east"
    leader = on(net, EGO_ROUTE, 100.0, "leader", 5.0)  # ahead, but not connected
    fast_far = on(net, "main_east", o_enter - 50.0, "fast_far", 10.0)  # reaches the zone in 5 s
    slow_near = on(net, "main_east", o_enter - 10.0, "slow_near", 1.0)  # in 10 s
    past = on(net, "main_east", 200.0, "past", 10.0)  # already beyond the zone
    objects = [leader, fast_far, slow_near, past]
    assert identify_iov(EGO_ROUTE, 90.0, objects, net, {"ego"}) == "fast_far"  # by time to the zone
    assert identify_iov(EGO_ROUTE, 90.0, [leader, slow_near, past], net, set()) == "slow_near"
    # a connected leader comes first
    assert identify_iov(EGO_ROUTE, 90.0, objects, net, {"leader"}) == "leader"


def test_nothing_to_negotiate_gives_none(t_junction):
    net = t_junction.network
    assert identify_iov(EGO_ROUTE, 90.0, [], net, set()) is None
    # a main-road vehicle past the zone, and one too far before it, do not count
    objects = [on(net, "main_east", 200.0, "past", 10.0), on(net, "main_east", 5.0, "distant", 10.0)]
    assert identify_iov(EGO_ROUTE, 90.0, objects, net, set()) is None
    # once the ego has cleared the zone there is nobody to negotiate with
    approaching = [on(net, "main_east", 140.0, "late", 10.0)]
    assert identify_iov(EGO_ROUTE, 90.0, approaching, net, set()) == "late"
    assert identify_iov(EGO_ROUTE, 140.0, approaching, net, set()) is None
    # off-road objects are nobody
    assert identify_iov(EGO_ROUTE, 90.0, [("ghost", 40.0, 40.0, 0.0, 5.0)], net, {"ghost"}) is None


def test_accepts_a_road_context_and_excludes_the_ego(t_junction):
    class Ctx:  # anything with a .network, like RoadContext
        network = t_junction.network

    ego = on(t_junction.network, EGO_ROUTE, 100.0, "ego", 5.0)
    assert identify_iov(EGO_ROUTE, 90.0, [ego], Ctx(), {"ego"}, ego_id="ego") is None
    assert identify_iov(t_junction.network.routes[EGO_ROUTE], 90.0, [ego], Ctx(), {"ego"}) == "ego"
