"""`cpod run` records the run: one merged recording.rrd from every process, read back with Rerun's own reader."""

import json

import pytest

pytest.importorskip("pyarrow", reason="rerun.chunk.RrdReader needs pyarrow (dev extra)")

from cpod_common.runner import recording as R  # noqa: E402

from .support import cpod, fast_scenario, needs_planner, run_id, strip_wall  # noqa: E402

WALL_FIELDS = {"wall_s", "realtime_factor", "run_id", "manifest", "decisions"}


def run(tmp_path, name, *extra):
    out = tmp_path / name
    path = fast_scenario("t_junction", tmp_path)
    r = cpod("run", "--scenario", str(path), "--ego-mode", "cpod", "--seed", "0", "--out", str(out), "--quiet",
             "--run-id", run_id(name), *extra, timeout=180)
    assert r.returncode == 0, f"cpod run failed:\n{r.stdout}\n{r.stderr}"
    return out, r, json.loads((out / "results.json").read_text())


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    return run(tmp_path_factory.mktemp("rec"), "recorded")


def logged(rows, path):
    return [r for r in rows.get(path, []) if not r["static"]]


@needs_planner
def test_the_run_merges_every_services_recording_and_prints_how_to_open_it(recorded):
    out, r, res = recorded
    for service in ("world", "ego", "v2v_bridge"):
        assert (out / f"{service}.rrd").is_file()
    merged = out / "recording.rrd"
    assert f"recording: {merged}" in r.stdout and f"rerun {merged}" in r.stdout
    # and the command that works with no display: the viewer served to a browser
    assert f"headless (no display): " in r.stdout and f"rerun --serve-web {merged}" in r.stdout
    from rerun.chunk import RrdReader

    reader = RrdReader(str(merged))
    assert [s.recording_id for s in reader.recordings()] == [R.recording_id(res["run_id"])]
    assert len(reader.blueprints()) == 1  # the world's, only


@needs_planner
def test_the_recording_holds_the_decisions_and_belief_cubes_of_the_run_tick_by_tick(recorded):
    out, _, res = recorded
    rows = R.read_rows(out / "recording.rrd")
    decisions = res["decisions"]
    assert decisions
    logged_text = {row["tick"]: row["TextLog:text"][0] for row in logged(rows, "/ego/decision")}
    assert logged_text == {d["tick"]: f"{d['a_acc']} {d['a_cpod']} iov={d['iov'] or '-'}" for d in decisions}
    active = {row["tick"]: row["Scalars:scalars"][0] for row in logged(rows, "/plots/cpod/active")}
    assert active == {d["tick"]: float(d["a_cpod"] == "ACTIVE") for d in decisions}
    tracked = set().union(*(d["beliefs"] for d in decisions))
    assert {"iov", "hidden"} <= tracked  # the hidden vehicle is tracked once CPoD brings the IOV's map
    for vid in tracked:
        cubes = logged(rows, f"/world/beliefs/{vid}")
        assert cubes and all(len(c["Boxes3D:centers"]) == 4 for c in cubes)
        first = min(d["tick"] for d in decisions if vid in d["beliefs"])
        assert min(c["tick"] for c in cubes) == first
        normal = {row["tick"]: row["Scalars:scalars"][0] for row in logged(rows, f"/plots/beliefs/{vid}/NORMAL")}
        assert normal == pytest.approx({d["tick"]: d["beliefs"][vid][2] for d in decisions if vid in d["beliefs"]})
    trials = {row["tick"]: row["Scalars:scalars"][0] for row in logged(rows, "/plots/planner/trials")}
    assert trials == {d["tick"]: float(d["planner"]["trials"]) for d in decisions}


@needs_planner
def test_both_timelines_cover_every_tick(recorded):
    out, _, res = recorded
    rows = R.read_rows(out / "recording.rrd")
    ticks = res["ticks"]
    for path in ("/world/vehicles/ego", "/plots/clearance/ego_iov", "/plots/motion/ego_acc", "/plots/v2v/iov_to_ego"):
        seen = logged(rows, path)
        got = {row["tick"] for row in seen}
        assert set(range(ticks)) <= got, path
        dt_ns = 1e8  # 0.1 s
        assert all(abs(row["sim_time"] - row["tick"] * dt_ns) < 1e3 for row in seen), path
    assert {row["tick"] for row in logged(rows, "/world/vehicles/ego")} == set(range(ticks + 1))  # and the end state
    events = [row["TextLog:text"][0] for row in logged(rows, "/events/ego")]
    assert any("ACTIVE" in e for e in events) == any(d["a_cpod"] == "ACTIVE" for d in res["decisions"])
    assert logged(rows, "/events/v2v_bridge")  # links opening and closing


@needs_planner
def test_a_run_without_recording_gives_the_same_results(recorded, tmp_path):
    _, _, res = recorded
    out, r, plain = run(tmp_path, "plain", "--no-recording")
    assert not list(out.glob("*.rrd")) and "recording:" not in r.stdout
    assert {k: v for k, v in plain.items() if k not in WALL_FIELDS} == {k: v for k, v in res.items() if k not in WALL_FIELDS}
    assert strip_wall(plain["decisions"]) == strip_wall(res["decisions"])
