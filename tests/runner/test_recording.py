"""The Rerun helpers log the entities a user looks at; read back from real .rrd files with Rerun's own reader."""

import argparse
import math

import numpy as np
import pytest

pytest.importorskip("pyarrow", reason="rerun.chunk.RrdReader needs pyarrow (dev extra)")

from rerun.chunk import RrdReader  # noqa: E402

from cpod_common.runner import recording as R  # noqa: E402
from cpod_common.world import scenarios  # noqa: E402
from cpod_common.wire.messages import Control, Decision, PlannerStats  # noqa: E402
from cpod_common.world.truth import World  # noqa: E402


@pytest.fixture(scope="module")
def t_junction():
    sc = scenarios.load("t_junction")
    return sc, World(sc, sc.draw(0))


def saved(tmp_path, service="test", blueprint=None):
    return R.open_recording(service, "unit", tmp_path, record=True, blueprint=blueprint)


def texts(rows, path):
    return [r["TextLog:text"][0] for r in rows.get(path, [])]


def logged(rows, path):
    """The rows of an entity on the timelines (not its static style)."""
    return [r for r in rows[path] if not r["static"]]


def test_world_logs_the_scene_static_roads_and_every_vehicle_by_role(tmp_path, t_junction):
    sc, w = t_junction
    rec = saved(tmp_path, "world")
    wr = R.WorldRecording(rec, sc, [("iov", "ego")])
    truth = w.truth()
    wr.scene(truth, hidden_from_ego=["hidden"], clearance=w.clearance("ego", "iov"), collisions=[])
    wr.command(truth, -1.5, late=["hidden"])
    R.close_recording(rec)
    rows = R.read_rows(tmp_path / "world.rrd")

    assert rows["/world/roads"][0]["static"] and rows["/world/buildings"][0]["static"]
    assert len(rows["/world/roads"][0]["LineStrips3D:strips"]) == len(sc.network.lanes)
    assert rows["/world/buildings"][0]["LineStrips3D:labels"] == [b.id for b in sc.network.buildings]
    labels = {vid: rows[f"/world/vehicles/{vid}"][0]["Boxes3D:labels"][0] for vid in ("ego", "iov", "hidden")}
    assert labels == {"ego": "ego (ego)", "iov": "iov (iov)", "hidden": "hidden (obstacle, hidden from ego)"}
    colors = {vid: rows[f"/world/vehicles/{vid}"][0]["Boxes3D:colors"][0] for vid in ("ego", "iov", "hidden")}
    assert len(set(colors.values())) == 3  # by role, and the hidden one dimmed
    ego = next(v for v in truth.vehicles if v.id == "ego")
    ring = np.asarray(rows["/world/ego_sensing/range"][0]["LineStrips3D:strips"][0])
    assert np.allclose(np.hypot(ring[:, 0] - ego.x, ring[:, 1] - ego.y), sc.sensor.range_m, atol=1e-3)
    assert "/world/ego_sensing/shadow" in rows  # the corner buildings are in range of the ego's start
    assert logged(rows, "/plots/clearance/ego_iov")[0]["Scalars:scalars"][0] == pytest.approx(w.clearance("ego", "iov"))
    assert logged(rows, "/plots/motion/ego_acc")[0]["Scalars:scalars"][0] == pytest.approx(-1.5)
    assert logged(rows, "/plots/motion/ego_acc")[0]["tick"] == 0
    assert any("hidden is hidden from the ego" in t for t in texts(rows, "/events/world"))
    assert any("no Control from hidden" in t for t in texts(rows, "/events/world"))
    assert rows["/plots/v2v/iov_to_ego"][0]["static"]  # the series' style


def test_belief_cubes_stand_in_the_papers_colours_with_heights_proportional_to_the_belief():
    cubes = R.belief_cubes(10.0, -5.0, (0.1, 0.2, 0.6, 0.1))
    heights = 2 * cubes["half_sizes"][:, 2]
    assert heights / heights.sum() == pytest.approx([0.1, 0.2, 0.6, 0.1])
    assert cubes["colors"] == [(135, 206, 235), (150, 75, 0), (255, 221, 0), (128, 0, 160)]  # sky blue, brown, yellow, purple
    assert cubes["class_ids"] == [0, 1, 2, 3]  # the annotation context names them in the viewer
    assert np.all(cubes["centers"][:, 2] - cubes["half_sizes"][:, 2] == pytest.approx(R.CUBE_BASE_Z))


@pytest.mark.parametrize("heading", [0.0, math.pi / 2, 2.5])
def test_belief_cubes_stand_beside_their_vehicle_clear_of_its_footprint_and_label(heading):
    x, y = 10.0, -5.0
    cubes = R.belief_cubes(x, y, (0.25, 0.25, 0.25, 0.25), heading)
    rel = cubes["centers"][:, :2] - (x, y)
    left = np.array([-math.sin(heading), math.cos(heading)])
    lateral = rel @ left
    assert lateral == pytest.approx(np.full(4, R.CUBE_OFFSET))  # a row along the heading, on the vehicle's left
    # the nearest edge of a cube is well clear of a 1.8 m-wide car and of the label at its centre
    assert lateral.min() - R.CUBE_SIDE / 2 > 1.8 / 2 + 3.0
    assert R.CUBE_SIDE >= 3.0  # about 12 px a side from the default camera, 70 m off, at 1600 px for a 60° view


def decision(tick, a_acc, a_cpod, beliefs, iov="iov"):
    return Decision("ego", tick, tick * 0.1, a_acc, a_cpod, iov, beliefs, PlannerStats(5, 0.01, 1.5, 1.0, 2.0))


def test_ego_logs_a_cube_set_per_tracked_vehicle_and_the_decision_in_colour(tmp_path, t_junction):
    sc, w = t_junction
    frame = w.sensor_frames()["ego"]
    seen = {o.id for o in frame.map.objects}
    assert "iov" in seen and "hidden" not in seen
    rec = saved(tmp_path, "ego")
    er = R.EgoRecording(rec, sc)
    beliefs = {"iov": (0.1, 0.2, 0.6, 0.1), "hidden": (0.25, 0.25, 0.25, 0.25)}
    er.tick(frame, Control("ego", 0, 0.0, 0.0), decision(0, "DECELERATE", "ACTIVE", beliefs), frame.map)
    frame5 = w.sensor_frames()["ego"]  # no decision this tick: only the time moves
    er.tick(frame5, Control("ego", 0, 0.0, 0.0), None, None)
    R.close_recording(rec)
    rows = R.read_rows(tmp_path / "ego.rrd")

    cubes = rows["/world/beliefs/iov"][0]
    assert len(cubes["Boxes3D:centers"]) == 4
    assert [2 * h[2] for h in cubes["Boxes3D:half_sizes"]] == pytest.approx([b * R.CUBE_MAX_HEIGHT for b in beliefs["iov"]])
    assert "/world/beliefs/hidden" not in rows  # never seen by the ego: no position to put its cubes at
    assert logged(rows, "/plots/beliefs/hidden/NORMAL")[0]["Scalars:scalars"][0] == pytest.approx(0.25)
    assert texts(rows, "/ego/decision") == ["DECELERATE ACTIVE iov=iov"]
    assert rows["/ego/decision"][0]["tick"] == 0
    assert rows["/world/ego_view/decision/acc"][0]["Points3D:labels"] == ["a_acc: DECELERATE"]
    assert rows["/world/ego_view/decision/cpod"][0]["Points3D:labels"] == ["CPoD ACTIVE: buying iov's map"]
    red, green = (0xE6 << 24) | (0x28 << 16) | (0x28 << 8) | 0xFF, (0x28 << 24) | (0xC8 << 16) | (0x3C << 8) | 0xFF
    assert rows["/ego/decision"][0]["TextLog:color"] == [red]
    assert rows["/world/ego_view/decision/cpod"][0]["Points3D:colors"] == [green]
    assert logged(rows, "/plots/cpod/active")[0]["Scalars:scalars"] == [1.0]
    assert logged(rows, "/plots/cpod/iov_normal")[0]["Scalars:scalars"] == [pytest.approx(0.6)]
    assert logged(rows, "/plots/planner/trials")[0]["Scalars:scalars"] == [5.0]
    assert "IOV iov" in rows["/world/ego_view/iov"][0]["LineStrips3D:labels"]
    assert sorted(rows["/world/ego_view/map"][0]["Boxes3D:labels"]) == sorted(seen)
    assert any("ACTIVE" in t for t in texts(rows, "/events/ego"))


def test_the_recorded_agent_logs_what_the_agent_decided_and_changes_nothing(tmp_path, t_junction):
    sc, w = t_junction

    class Agent:
        vehicle_id = "ego"
        calls = 0

        def extended_map(self, frame):
            return frame.map

        def act(self, frame, v2v=None):
            self.calls += 1
            self.last_decision = decision(frame.tick, "CONSTANT", "DEACTIVE", {"iov": (0.0, 0.0, 1.0, 0.0)})
            self.extended_map(frame)
            return Control("ego", frame.tick, 0.5, 0.0)

        def v2v_sources(self):
            return ()

    inner = Agent()
    rec = saved(tmp_path, "ego")
    agent = R.RecordedAgent(inner, R.EgoRecording(rec, sc))
    frame = w.sensor_frames()["ego"]
    assert agent.act(frame, {}) == Control("ego", frame.tick, 0.5, 0.0)
    assert agent.vehicle_id == "ego" and agent.v2v_sources() == () and agent.last_decision is inner.last_decision
    assert not hasattr(R.RecordedAgent(object(), None), "last_decision")  # a driver agent stays one
    R.close_recording(rec)
    rows = R.read_rows(tmp_path / "ego.rrd")
    assert texts(rows, "/ego/decision") == ["CONSTANT DEACTIVE iov=iov"]
    assert "/world/beliefs/iov" in rows


def test_the_bridge_logs_bytes_per_link_and_tick(tmp_path):
    rec = saved(tmp_path, "v2v_bridge")
    R.log_link_bytes(rec, 3, 0.3, {("iov", "ego"): 412, ("ego", "iov"): 0})
    R.close_recording(rec)
    rows = R.read_rows(tmp_path / "v2v_bridge.rrd")
    assert logged(rows, "/plots/v2v/iov_to_ego")[0]["Scalars:scalars"] == [412.0]
    assert logged(rows, "/plots/v2v/ego_to_iov")[0]["Scalars:scalars"] == [0.0]
    assert logged(rows, "/plots/v2v/iov_to_ego")[0]["tick"] == 3


def test_every_process_logs_to_the_runs_recording_id_and_only_one_sends_a_blueprint(tmp_path, t_junction):
    sc, _ = t_junction
    world = R.open_recording("world", "run-7", tmp_path, blueprint=R.blueprint(sc, "hidden"))
    ego = R.open_recording("ego", "run-7", tmp_path)
    for rec in (world, ego):
        R.set_time(rec, 0, 0.0)
        R.log_event(rec, "x", "hello")
        R.close_recording(rec)
    w, e = RrdReader(str(tmp_path / "world.rrd")), RrdReader(str(tmp_path / "ego.rrd"))
    assert [r.recording_id for r in w.recordings()] == [r.recording_id for r in e.recordings()] == ["cpod-run-7"]
    assert len(w.blueprints()) == 1 and e.blueprints() == []


def test_no_sink_means_no_recording_and_flags_beat_variables(tmp_path, monkeypatch):
    assert R.open_recording("world", "r", tmp_path, record=False) is None
    assert R.open_recording("world", "r", None, record=True) is None
    assert not list(tmp_path.iterdir())
    p = argparse.ArgumentParser()
    R.add_recording_args(p)
    monkeypatch.setenv("CPOD_RECORD", "1")
    monkeypatch.setenv("CPOD_RERUN_CONNECT", "rerun+http://127.0.0.1:1/proxy")
    assert R.recording_options(p.parse_args([])) == (True, "rerun+http://127.0.0.1:1/proxy")
    assert R.recording_options(p.parse_args(["--rerun-connect", "rerun+http://h:2/proxy"]))[1] == "rerun+http://h:2/proxy"
    monkeypatch.delenv("CPOD_RECORD")
    assert R.recording_options(p.parse_args([]))[0] is False


def test_a_shadow_lies_behind_the_building_from_the_observer():
    square = np.array([[-5.0, 10.0], [5.0, 10.0], [5.0, 20.0], [-5.0, 20.0]])
    pairs = R.shadow_region((0.0, 0.0), square, 50.0)
    near, far = pairs[:, 0], pairs[:, 1]
    assert np.allclose(np.hypot(*far.T), 50.0)
    assert np.all(np.hypot(*near.T) < np.hypot(*far.T))
    bearings = np.arctan2(far[:, 1], far[:, 0])
    assert bearings.min() == pytest.approx(math.atan2(10, 5)) and bearings.max() == pytest.approx(math.atan2(10, -5))
    assert R.shadow_region((0.0, 0.0), square, 8.0) is None  # out of range
    assert R.shadow_region((0.0, 15.0), square, 50.0) is None  # inside it


def _run_folder(tmp_path, recording_bytes=None, results=None):
    """A run folder with results.json and a recording.rrd logged on the tick timeline (or the given bytes)."""
    import json

    run = tmp_path / "run"
    run.mkdir()
    (run / "results.json").write_text(results if results is not None else json.dumps(
        {"scenario": "t_junction", "decisions": [{"tick": 5, "a_cpod": "ACTIVE"}]}))
    rec = R.open_recording("world", "shot", run, record=True)
    for k in range(20):
        R.set_time(rec, k, 0.1 * k)
        rec.log("plots/clearance/ego_iov", R.rr.Scalars(float(k)))
    R.close_recording(rec)
    (run / "world.rrd").rename(run / R.MERGED_FILE)
    if recording_bytes is not None:
        (run / R.MERGED_FILE).write_bytes(recording_bytes((run / R.MERGED_FILE).read_bytes()))
    return run


def _screenshot(run, *args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "cpod_common.runner.recording", "screenshot", str(run),
                           str(run / "shot.png"), *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("case, problem", [
    ("truncated", "recording.rrd: not a whole Rerun recording (Missing RRD footer"),
    ("not_rrd", "recording.rrd: not a whole Rerun recording"),
    ("no_tick", "recording.rrd: no 'tick' timeline: not the recording of a cpod run"),
    ("no_results", "results.json: cannot read: No such file or directory"),
    ("bad_results", "results.json: not the results.json of a cpod run"),
    ("no_recording", "recording.rrd: no such recording"),
])
def test_a_screenshot_of_a_bad_run_folder_is_one_line_exit_2(tmp_path, case, problem):
    run = _run_folder(tmp_path, recording_bytes={"truncated": lambda b: b[: len(b) // 2],
                                                 "not_rrd": lambda b: b"garbage\n"}.get(case))
    if case == "no_tick":
        rec = R.rr.RecordingStream("cpod", recording_id="other")
        rec.save(str(run / R.MERGED_FILE))
        rec.log("note", R.rr.TextLog("a recording, but not one of a cpod run"))
        R.close_recording(rec)
    elif case == "no_results":
        (run / "results.json").unlink()
    elif case == "bad_results":
        (run / "results.json").write_text("{\"decisions\": [")
    elif case == "no_recording":
        (run / R.MERGED_FILE).unlink()
    r = _screenshot(run)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("screenshot: error: ") and problem in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "timeline 'tick' does not exist" not in r.stderr


def test_the_viewer_shows_a_legend_of_the_colours_and_labels(tmp_path, t_junction):
    sc, _ = t_junction
    rec = R.open_recording("world", "legend", tmp_path, blueprint=R.blueprint(sc, "hidden"))
    R.WorldRecording(rec, sc)
    R.close_recording(rec)
    rows = R.read_rows(tmp_path / "world.rrd")
    (doc,) = rows["/legend"]
    text = doc["TextDocument:text"][0]
    assert doc["static"] and all(i.name in text for i in R.Intention)
    assert "ACTIVE (the ego receives and pays for the IOV's map)" in text and "DEACTIVE (no map, no bytes)" in text
    labels = rows["/world/beliefs"][0]["AnnotationContext:context"][0]
    assert [c["class_description"]["info"]["label"] for c in labels] == [i.name for i in R.Intention]
    views = [r for rs in R.read_rows(tmp_path / "world.rrd", blueprint=True).values() for r in rs
             if r.get("ViewBlueprint:class_identifier")]
    assert any(v["ViewBlueprint:class_identifier"] == ["TextDocument"] and v["ViewBlueprint:space_origin"] == [R.LEGEND]
               for v in views), views
