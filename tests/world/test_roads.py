import numpy as np
import pytest

from cpod_common.world.roads import Lane, Polyline, RoadNetwork, Route, arc_points


def test_polyline_arc_length_and_projection():
    line = Polyline([[0, 0], [10, 0], [10, 10]])
    assert line.length == pytest.approx(20.0)
    x, y, h = line.point_at(15.0)
    assert (float(x), float(y), float(h)) == pytest.approx((10.0, 5.0, np.pi / 2))
    s, lat = line.project((9.0, 5.0))
    assert s == pytest.approx(15.0) and lat == pytest.approx(1.0)  # left of a northbound segment
    # past the end the last segment extends straight
    s, lat = line.project((10.0, 14.0))
    assert s == pytest.approx(24.0) and lat == pytest.approx(0.0)


def test_route_joins_lanes_and_reports_limits():
    a = Lane("a", Polyline([[0, 0], [50, 0]]), 10.0)
    b = Lane("b", Polyline([[50, 0], [80, 0]]), 5.0)
    r = Route("r", [a, b])
    assert r.length == pytest.approx(80.0)
    assert r.speed_limit(10.0) == 10.0 and r.speed_limit(60.0) == 5.0
    assert r.next_limit_change(20.0) == pytest.approx((30.0, 5.0))
    with pytest.raises(ValueError, match="starts"):
        Route("bad", [a, Lane("c", Polyline([[60, 5], [90, 5]]), 5.0)])


def test_t_junction_has_one_merge_zone_where_the_main_road_has_priority(t_junction):
    zones = t_junction.network.conflicts
    assert len(zones) == 1
    z = zones[0]
    assert z.must_yield("minor_to_east") and not z.must_yield("main_east")
    enter, exit_, *_ = z.on("minor_to_east")
    x, y, _ = t_junction.network.routes["minor_to_east"].point_at(enter)
    assert -6.0 < float(y) < 0.0  # the zone starts in the turn, as the minor road reaches the main road
    assert exit_ > enter


def test_crossing_routes_conflict_and_parallel_ones_do_not():
    ew = Lane("ew", Polyline([[-50, 0], [50, 0]]), 10.0, priority=1)
    ns = Lane("ns", Polyline([[0, -50], [0, 50]]), 10.0)
    far = Lane("far", Polyline([[-50, 20], [50, 20]]), 10.0)
    net = RoadNetwork.build([ew, ns, far], {"ew": ["ew"], "ns": ["ns"], "far": ["far"]}, [])
    pairs = {(z.route_a, z.route_b) for z in net.conflicts}
    assert ("ew", "ns") in pairs and ("far", "ns") in pairs and ("ew", "far") not in pairs
    z = next(z for z in net.conflicts if (z.route_a, z.route_b) == ("ew", "ns"))
    assert z.priority == "ew"
    assert z.enter_a < 50.0 < z.exit_a  # the crossing at the middle of both


def test_arc_points_have_the_radius():
    pts = arc_points((7.75, -7.75), 6.0, 180.0, 90.0)
    np.testing.assert_allclose(np.hypot(pts[:, 0] - 7.75, pts[:, 1] + 7.75), 6.0)
    np.testing.assert_allclose(pts[0], [1.75, -7.75], atol=1e-9)
    np.testing.assert_allclose(pts[-1], [7.75, -1.75], atol=1e-9)
