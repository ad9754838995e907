"""Rerun recordings of a run: the scene, the ego's belief cubes and decisions, the link's bytes, paper Fig. 4/5.

Every service of a run logs to the same recording (application ``cpod``, recording id ``cpod-<run_id>``) on
two timelines, ``sim_time`` (a duration [s]) and ``tick`` (a sequence), and saves its own
``<out>/<service>.rrd``; ``cpod run`` merges them into ``<out>/recording.rrd`` with the ``rerun`` binary of
the rerun-sdk package. Only the world sends the blueprint (one per merged file).

The functions here are pure loggers: they take our messages and state and log them to a
:class:`rerun.RecordingStream`. They draw no random numbers and change no state of the simulation, so a run
with a recording makes the same decisions as one without. Entity paths (see ``docs/recording.md``):

    world/roads, world/buildings                      static: lane centrelines, buildings (world)
    world/vehicles/<vid>                              true footprints, coloured by role, dim when hidden (world)
    world/ego_sensing/range, world/ego_sensing/shadow the ego's sensing circle, the regions behind buildings (world)
    world/ego_view/map                                the ego's extended map (ego)
    world/ego_view/iov                                the IOV highlighted (ego)
    world/ego_view/decision/acc, .../cpod             the decision as coloured labels above the ego (ego)
    world/beliefs/<vid>                               four belief cubes beside each tracked vehicle (ego)
    legend                                            what the colours and labels mean, a markdown panel (world)
    ego/decision                                      every Decision as a coloured text line (ego)
    events/<service>                                  activations, yields, collisions, late vehicles
    plots/clearance/ego_iov                           Fig. 5(a) (world)
    plots/motion/{ego_acc,ego_speed,iov_speed}        Fig. 5(b) (world)
    plots/cpod/{active,iov_normal}                    Fig. 5(c) (ego)
    plots/beliefs/<vid>/<INTENTION>                   Fig. 5(d) for the hidden vehicle; every tracked vehicle (ego)
    plots/planner/{trials,time_s,value,lower,upper}   DESPOT's figures per decision (ego)
    plots/v2v/<src>_to_<dst>                          bytes delivered per link and tick (bridge)
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..world.intention import Intention
from ..wire.messages import Control, Decision, GroundTruth, SensingMap, SensorFrame

APPLICATION_ID = "cpod"
MERGED_FILE = "recording.rrd"
TIMELINE_TIME, TIMELINE_TICK = "sim_time", "tick"
FLUSH_TIMEOUT_S = 10.0  # at shutdown: how long a sink may take to take the last data [s]

# paper Fig. 4's colours
INTENTION_COLORS = {Intention.STOPPING: (135, 206, 235), Intention.HESITATING: (150, 75, 0),
                    Intention.NORMAL: (255, 221, 0), Intention.AGGRESSIVE: (128, 0, 160)}
ACC_COLORS = {"DECELERATE": (230, 40, 40), "ACCELERATE": (40, 200, 60), "CONSTANT": (60, 110, 255)}
CPOD_COLORS = {"DEACTIVE": (230, 40, 40), "ACTIVE": (40, 200, 60)}
ACC_VALUE = {"DECELERATE": -1.0, "CONSTANT": 0.0, "ACCELERATE": 1.0}  # the decision as a number, for plots
ROLE_COLORS = {"ego": (230, 60, 60), "iov": (60, 200, 90), "obstacle": (70, 130, 255)}
OTHER_ROLE_COLOR = (200, 200, 200)
HIDDEN_COLOR = (115, 115, 130)  # a vehicle the ego cannot see: drawn dim (grey)
IOV_HIGHLIGHT = (255, 150, 0)
ROAD_COLOR, CENTRELINE_COLOR = (70, 70, 75), (235, 235, 235)
BUILDING_COLOR = (185, 160, 120)
SHADOW_COLOR = (30, 30, 45, 150)
RANGE_COLOR = (230, 60, 60)
MAP_OWN_COLOR, MAP_V2V_COLOR = (0, 230, 230), (60, 255, 60)

VEHICLE_HEIGHT = 1.5  # drawn height of a footprint box [m]
CUBE_BASE_Z = 0.1  # the belief cubes stand on the road, beside their vehicle [m]
CUBE_SIDE = 3.0  # side of one belief cube's base: readable from the default camera, ~70 m away [m]
CUBE_MAX_HEIGHT = 8.0  # a belief of 1 is this tall [m]
CUBE_OFFSET = 7.0  # the row of cubes runs along the vehicle's heading this far to its left, clear of its
# footprint and of its label, which the viewer draws at the footprint's centre [m]
LEGEND = "legend"  # the entity of the viewer's legend (a markdown text document, static)
LABEL_OFFSET = (6.0, 2.5, 3.0)  # the decision labels: right of the ego, one above the other [m]
CIRCLE_POINTS = 96


# ------------------------------------------------------------------------------------------ streams
def recording_id(run_id: str) -> str:
    """The one recording id every process of a run logs to."""
    return f"cpod-{run_id}"


def add_recording_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("recording (Rerun)")
    g.add_argument("--record", action="store_true", default=None,
                   help="save this service's Rerun recording to <out>/<service>.rrd [CPOD_RECORD=1]")
    g.add_argument("--rerun-connect", default=None, metavar="URL",
                   help="stream the recording live to a Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy "
                        "[CPOD_RERUN_CONNECT]")


def recording_options(args) -> tuple[bool, str | None]:
    """(save to a file?, the viewer's URL or None) from the flags, else the CPOD_* variables."""
    record = args.record if args.record is not None else os.environ.get("CPOD_RECORD", "") in ("1", "true", "yes", "on")
    connect = args.rerun_connect or os.environ.get("CPOD_RERUN_CONNECT") or None
    return bool(record), connect


def open_recording(service: str, run_id: str, out: Path | None, *, record: bool = True, connect: str | None = None,
                   blueprint: rrb.Blueprint | None = None) -> rr.RecordingStream | None:
    """This process's stream of the run's recording, saved to ``<out>/<service>.rrd`` and/or sent to a viewer.

    None when neither is asked for (then nothing is logged at all)."""
    sinks = []
    if record and out is not None:
        out.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(out / f"{service}.rrd")))
    if connect:
        sinks.append(rr.GrpcSink(connect))
    if not sinks:
        return None
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id(run_id))
    rec.set_sinks(*sinks, default_blueprint=blueprint)
    return rec


def set_time(rec: rr.RecordingStream, tick: int, t: float) -> None:
    rec.set_time(TIMELINE_TICK, sequence=int(tick))
    rec.set_time(TIMELINE_TIME, duration=float(t))


def close_recording(rec: rr.RecordingStream | None) -> None:
    """Flush and close every sink (the file gets its footer)."""
    if rec is None:
        return
    try:
        rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
    finally:
        rec.disconnect()


def log_event(rec: rr.RecordingStream, service: str, text: str, level: str = "INFO",
              color: Sequence[int] | None = None) -> None:
    rec.log(f"events/{service}", rr.TextLog(text, level=level, color=color))


# ------------------------------------------------------------------------------------------ geometry
def circle(x: float, y: float, r: float, z: float = 0.05, n: int = CIRCLE_POINTS) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return np.stack([x + r * np.cos(a), y + r * np.sin(a), np.full_like(a, z)], axis=1)


def _z(points2d, z: float) -> np.ndarray:
    p = np.asarray(points2d, float).reshape(-1, 2)
    return np.column_stack([p, np.full(len(p), z)])


def _is_convex(poly: np.ndarray) -> bool:
    d = np.roll(poly, -1, axis=0) - poly
    cross = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
    return bool(np.all(cross >= -1e-9) or np.all(cross <= 1e-9))


def shadow_region(observer: Sequence[float], polygon: np.ndarray, range_m: float, n: int = 24) -> np.ndarray | None:
    """The region a building hides from ``observer``, within ``range_m``: ``(n, 2, 2)`` near/far point pairs.

    The building's outline is taken by its silhouette chord (between the two vertices of extreme bearing, an
    outer bound of the building's own shadow: it includes the part of the building behind the chord). None
    when the building is out of range or holds the observer."""
    ox, oy = float(observer[0]), float(observer[1])
    p = np.asarray(polygon, float).reshape(-1, 2)
    rel = p - (ox, oy)
    dist = np.hypot(rel[:, 0], rel[:, 1])
    if dist.min() >= range_m or dist.min() < 1e-6:
        return None
    centre = np.arctan2(rel[:, 1].mean(), rel[:, 0].mean())
    bearing = (np.arctan2(rel[:, 1], rel[:, 0]) - centre + math.pi) % (2 * math.pi) - math.pi
    if bearing.max() - bearing.min() >= math.pi:  # the observer is inside the outline
        return None
    a, b = p[np.argmin(bearing)], p[np.argmax(bearing)]
    angles = centre + np.linspace(bearing.min(), bearing.max(), n)
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    # ray (o + t d) meets the chord a + u (b - a): solve for t
    ab = b - a
    oa = a - (ox, oy)
    denom = d[:, 0] * ab[1] - d[:, 1] * ab[0]
    t = (oa[0] * ab[1] - oa[1] * ab[0]) / np.where(np.abs(denom) < 1e-12, 1e-12, denom)
    t = np.clip(t, 0.0, range_m)
    near = (ox, oy) + d * t[:, None]
    far = (ox, oy) + d * max(range_m, float(t.max()))
    return np.stack([near, far], axis=1)


def _strip_mesh(pairs: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """A triangle strip between the near and far points of :func:`shadow_region`: (vertices, triangles)."""
    n = len(pairs)
    verts = np.concatenate([_z(pairs[:, 0], z), _z(pairs[:, 1], z)])
    tris = [[i, i + 1, n + i] for i in range(n - 1)] + [[i + 1, n + i + 1, n + i] for i in range(n - 1)]
    return verts, np.asarray(tris, dtype=np.uint32)


# ------------------------------------------------------------------------------------------ world
def log_scene_static(rec: rr.RecordingStream, scenario) -> None:
    """The road network (a road band and its centreline per lane) and the buildings, once, static."""
    net = scenario.network
    lanes = list(net.lanes.values())
    strips = [_z(lane.line.points, 0.0) for lane in lanes]
    rec.log("world/roads/surface", rr.LineStrips3D(strips, radii=[lane.width / 2 for lane in lanes],
                                                   colors=ROAD_COLOR), static=True)
    rec.log("world/roads", rr.LineStrips3D([s + (0, 0, 0.03) for s in strips], radii=0.08, colors=CENTRELINE_COLOR,
                                           labels=[lane.id for lane in lanes], show_labels=False), static=True)
    outlines, verts, tris = [], [], []
    for b in net.buildings:
        p = np.asarray(b.polygon, float).reshape(-1, 2)
        outlines.append(_z(np.vstack([p, p[:1]]), 0.1))
        if _is_convex(p):
            base = sum(len(v) for v in verts)
            verts.append(_z(p, 0.02))
            tris += [[base, base + i, base + i + 1] for i in range(1, len(p) - 1)]
    rec.log("world/buildings", rr.LineStrips3D(outlines, radii=0.3, colors=BUILDING_COLOR,
                                               labels=[b.id for b in net.buildings]), static=True)
    if verts:
        rec.log("world/buildings/fill", rr.Mesh3D(vertex_positions=np.concatenate(verts),
                                                  triangle_indices=np.asarray(tris, np.uint32),
                                                  albedo_factor=(*BUILDING_COLOR, 255)), static=True)


def log_vehicles(rec: rr.RecordingStream, truth: GroundTruth, hidden_from_ego: Iterable[str] = ()) -> None:
    """Each vehicle's true footprint, with its id and role; one the ego cannot see is drawn dim."""
    hidden = set(hidden_from_ego)
    for v in truth.vehicles:
        dim = v.id in hidden
        color = HIDDEN_COLOR if dim else ROLE_COLORS.get(v.role, OTHER_ROLE_COLOR)
        label = f"{v.id} ({v.role}{', hidden from ego' if dim else ''})"
        rec.log(f"world/vehicles/{v.id}", rr.Boxes3D(
            centers=[[v.x, v.y, VEHICLE_HEIGHT / 2]], half_sizes=[[v.length / 2, v.width / 2, VEHICLE_HEIGHT / 2]],
            rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=v.heading)], colors=[color],
            labels=[label], fill_mode="solid", show_labels=True))


def log_ego_sensing(rec: rr.RecordingStream, ego_xy: Sequence[float], range_m: float, buildings) -> None:
    """The ego's sensing range (a circle) and the regions its buildings hide from it (shadows)."""
    x, y = float(ego_xy[0]), float(ego_xy[1])
    rec.log("world/ego_sensing/range", rr.LineStrips3D([circle(x, y, range_m)], radii=0.15, colors=RANGE_COLOR))
    verts, tris, outlines = [], [], []
    for b in buildings:
        pairs = shadow_region((x, y), b.polygon, range_m)
        if pairs is None:
            continue
        v, t = _strip_mesh(pairs, 0.06)
        tris.append(t + sum(len(u) for u in verts))
        verts.append(v)
        outlines.append(_z(np.vstack([pairs[:, 0], pairs[::-1, 1], pairs[:1, 0]]), 0.07))
    if verts:
        rec.log("world/ego_sensing/shadow", rr.Mesh3D(vertex_positions=np.concatenate(verts),
                                                      triangle_indices=np.concatenate(tris),
                                                      albedo_factor=SHADOW_COLOR))
        rec.log("world/ego_sensing/shadow_outline", rr.LineStrips3D(outlines, radii=0.08, colors=(20, 20, 30)))
    else:
        rec.log("world/ego_sensing/shadow", rr.Clear(recursive=False))
        rec.log("world/ego_sensing/shadow_outline", rr.Clear(recursive=False))


def log_world_series(rec: rr.RecordingStream, clearance: float | None, ego_speed: float,
                     iov_speed: float | None) -> None:
    """paper Fig. 5 (a) the obstacle clearance and (b) both speeds (the command: WorldRecording.command)."""
    if clearance is not None and math.isfinite(clearance):
        rec.log("plots/clearance/ego_iov", rr.Scalars(clearance))
    rec.log("plots/motion/ego_speed", rr.Scalars(ego_speed))
    if iov_speed is not None:
        rec.log("plots/motion/iov_speed", rr.Scalars(iov_speed))


def log_series_styles(rec: rr.RecordingStream, vehicle_ids: Iterable[str], links: Iterable[tuple[str, str]] = ()
                      ) -> None:
    """Names and colours of every time series, static (the world logs them for everyone)."""
    def style(path, color, name, width=2.0):
        rec.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)

    style("plots/clearance/ego_iov", (230, 60, 60), "ego–IOV clearance [m]")
    style("plots/motion/ego_acc", (255, 150, 0), "ego acceleration command [m/s²]")
    style("plots/motion/ego_speed", ROLE_COLORS["ego"], "ego speed [m/s]")
    style("plots/motion/iov_speed", ROLE_COLORS["iov"], "IOV speed [m/s]")
    style("plots/cpod/active", CPOD_COLORS["ACTIVE"], "CPoD decision (1 = ACTIVE)")
    style("plots/cpod/iov_normal", INTENTION_COLORS[Intention.NORMAL], "IOV NORMAL belief")
    for vid in vehicle_ids:
        for i in Intention:
            style(f"plots/beliefs/{vid}/{i.name}", INTENTION_COLORS[i], f"{vid} {i.name}")
    for name, color in (("trials", (200, 200, 200)), ("time_s", (255, 150, 0)), ("value", (60, 110, 255)),
                        ("lower", (120, 120, 255)), ("upper", (40, 40, 180))):
        style(f"plots/planner/{name}", color, f"DESPOT {name}")
    for src, dst in links:
        style(f"plots/v2v/{src}_to_{dst}", (60, 200, 90) if src == "iov" else (200, 200, 60), f"{src} → {dst} [B/tick]")


SCENE_EYE = (-8.0, -50.0, 62.0)  # the camera, from the point it looks at: south of it and above [m]
SCENE_LOOK_BACK = 15.0  # the camera looks this far back along the ego's route from its first conflict zone [m]


def scene_view(scenario) -> rrb.Spatial3DView:
    """A 3D view from above and behind, on the road a little before the ego's first conflict zone."""
    route = scenario.network.routes[scenario.ego.route]
    zones = scenario.network.conflicts_on(scenario.ego.route)
    s = zones[0].on(scenario.ego.route)[0] if zones else 0.5 * route.length
    x, y, _ = (float(c) for c in route.point_at(max(s - SCENE_LOOK_BACK, 0.0)))
    return rrb.Spatial3DView(
        origin="world", name=scenario.name, background=(20, 22, 28), line_grid=False,
        eye_controls=rrb.EyeControls3D(kind="Orbital", position=(x + SCENE_EYE[0], y + SCENE_EYE[1], SCENE_EYE[2]),
                                       look_target=(x + SCENE_EYE[0], y, 0.0), eye_up=(0.0, 0.0, 1.0)))


def blueprint(scenario, hidden: str | None, play_state: str = "playing") -> rrb.Blueprint:
    """The one blueprint of a run: the scene, Fig. 5's four panels, the planner, the link, the events.

    ``play_state`` "following" keeps the time cursor on the newest data (the screenshot of a trimmed run)."""
    beliefs = f"plots/beliefs/{hidden}/**" if hidden else "plots/beliefs/**"
    series = rrb.Vertical(
        rrb.TimeSeriesView(origin="plots/clearance", name="(a) obstacle clearance [m]"),
        rrb.TimeSeriesView(origin="plots/motion", name="(b) acceleration command, speeds"),
        rrb.TimeSeriesView(origin="plots/cpod", name="(c) CPoD decision, IOV NORMAL belief"),
        rrb.TimeSeriesView(origin="plots/beliefs", contents=beliefs, name=f"(d) {hidden or 'obstacle'} intention belief"),
        rrb.Tabs(rrb.TimeSeriesView(origin="plots/v2v", name="V2V bytes per link"),
                 rrb.TimeSeriesView(origin="plots/planner", name="DESPOT")),
    )
    left = rrb.Vertical(
        scene_view(scenario),
        rrb.Horizontal(rrb.TextDocumentView(origin=LEGEND, name="legend"),
                       rrb.TextLogView(origin="events", name="events"),
                       rrb.TextLogView(origin="ego", name="decisions"), column_shares=[3, 2, 2]),
        row_shares=[3, 1])
    return rrb.Blueprint(rrb.Horizontal(left, series, column_shares=[3, 2]),
                         rrb.TimePanel(timeline=TIMELINE_TIME, state="collapsed", play_state=play_state),
                         rrb.SelectionPanel(state="collapsed"), rrb.BlueprintPanel(state="collapsed"))


class WorldRecording:
    """The world's per-tick logging, and the events it notices (yields, visibility, collisions, late vehicles)."""

    YIELD_SPEED = 0.5  # the IOV counts as stopped (giving way) under this speed [m/s]

    def __init__(self, rec: rr.RecordingStream, scenario, links: Iterable[tuple[str, str]] = ()):
        self.rec, self.scenario = rec, scenario
        self.ego = scenario.ego.id
        self.iov = next((v.id for v in scenario.vehicles if v.role == "iov"), None)
        self.hidden_seen: set[str] | None = None
        self.iov_stopped = False
        self.collisions = 0
        log_scene_static(rec, scenario)
        log_legend(rec)
        log_series_styles(rec, [v.id for v in scenario.vehicles if v.id != self.ego], links)

    def scene(self, truth: GroundTruth, hidden_from_ego: Iterable[str], clearance: float | None,
              collisions: Sequence) -> None:
        """The scene of ``truth`` (tick k, before it steps), Fig. 5's series of tick k, and new events.

        ``collisions`` is the world's list so far: only the new ones are logged."""
        rec = self.rec
        set_time(rec, truth.tick, truth.t)
        hidden = sorted(set(hidden_from_ego))
        log_vehicles(rec, truth, hidden)
        by_id = {v.id: v for v in truth.vehicles}
        ego = by_id[self.ego]
        log_ego_sensing(rec, (ego.x, ego.y), self.scenario.sensor.range_m, self.scenario.network.buildings)
        iov = by_id.get(self.iov) if self.iov else None
        log_world_series(rec, clearance, ego.speed, iov.speed if iov else None)
        if self.hidden_seen is None or set(hidden) != self.hidden_seen:
            now, before = set(hidden), self.hidden_seen or set()
            for vid in sorted(now - before):
                log_event(rec, "world", f"{vid} is hidden from the ego", "DEBUG")
            for vid in sorted(before - now):
                log_event(rec, "world", f"{vid} becomes visible to the ego")
            self.hidden_seen = now
        if iov is not None:
            stopped = iov.speed < self.YIELD_SPEED
            if stopped != self.iov_stopped:
                log_event(rec, "world", f"{self.iov} {'stops: gives way' if stopped else 'moves on'} "
                                        f"(v = {iov.speed:.1f} m/s)", "WARN" if stopped else "INFO")
                self.iov_stopped = stopped
        for k, a, b in collisions[self.collisions:]:
            log_event(rec, "world", f"tick {k}: collision {a} – {b}", "ERROR", (255, 40, 40))
        self.collisions = len(collisions)

    def command(self, truth: GroundTruth, ego_acc: float, late: Iterable[str]) -> None:
        """The ego's acceleration command applied at tick k, and the vehicles late at k."""
        set_time(self.rec, truth.tick, truth.t)
        self.rec.log("plots/motion/ego_acc", rr.Scalars(float(ego_acc)))
        for vid in late:
            log_event(self.rec, "world", f"tick {truth.tick}: no Control from {vid} in time; its last command held",
                      "WARN")

    def end(self, tick: int, t: float, reason: str) -> None:
        set_time(self.rec, tick, t)
        log_event(self.rec, "world", f"end of run at t = {t:.1f} s: {reason}")


# ------------------------------------------------------------------------------------------ ego
def belief_cubes(x: float, y: float, belief: Sequence[float], heading: float = 0.0) -> dict:
    """Four cubes in a row beside the vehicle at (x, y): along its ``heading``, :data:`CUBE_OFFSET` to its left,
    in Intention order from the back, heights proportional to the belief, in paper Fig. 4's colours."""
    p = np.clip(np.asarray(belief, float), 0.0, 1.0)
    h = np.maximum(p * CUBE_MAX_HEIGHT, 0.02)
    along = (np.arange(4) - 1.5) * CUBE_SIDE * 1.15
    fwd, left = np.array([math.cos(heading), math.sin(heading)]), np.array([-math.sin(heading), math.cos(heading)])
    xy = np.array([x, y]) + CUBE_OFFSET * left + along[:, None] * fwd
    centers = np.column_stack([xy, CUBE_BASE_Z + h / 2])
    half = np.column_stack([np.full(4, CUBE_SIDE / 2), np.full(4, CUBE_SIDE / 2), h / 2])
    return {"centers": centers, "half_sizes": half, "colors": [INTENTION_COLORS[i] for i in Intention],
            "rotation_axis_angles": [rr.RotationAxisAngle(axis=(0, 0, 1), radians=heading)] * 4,
            "class_ids": [int(i) for i in Intention],
            "labels": [f"{i.name} {p[i]:.2f}" for i in Intention]}


def legend_markdown() -> str:
    """What the colours and labels of the scene mean, for the viewer's legend panel."""
    def swatch(rgb):
        return f"<span style=\"color:#{rgb[0]:02x}{rgb[1]:02x}{rgb[2]:02x}\">■</span>"

    intents = " ".join(f"{swatch(INTENTION_COLORS[i])} {i.name}" for i in Intention)
    return "\n".join([
        "**Belief cubes** (beside each tracked vehicle, left to right along its heading): the ego's belief in "
        f"the vehicle's intention; height = probability. {intents}.",
        "",
        f"**Vehicles**: {swatch(ROLE_COLORS['ego'])} ego, {swatch(ROLE_COLORS['iov'])} IOV (the leader whose "
        f"map the ego may buy), {swatch(ROLE_COLORS['obstacle'])} obstacle, {swatch(HIDDEN_COLOR)} hidden from "
        f"the ego's own sensors; {swatch(IOV_HIGHLIGHT)} ring: the ego's current IOV.",
        "",
        f"**The ego's map**: {swatch(MAP_OWN_COLOR)} seen by its own sensors, {swatch(MAP_V2V_COLOR)} only via V2V.",
        "",
        "**Decision**, next to the ego, twice a second: a_acc "
        + ", ".join(f"{swatch(c)} {n}" for n, c in ACC_COLORS.items())
        + "; a_cpod " + f"{swatch(CPOD_COLORS['ACTIVE'])} ACTIVE (the ego receives and pays for the IOV's map), "
        f"{swatch(CPOD_COLORS['DEACTIVE'])} DEACTIVE (no map, no bytes).",
        "",
        "docs/recording.md lists every entity.",
    ])


def log_legend(rec: rr.RecordingStream) -> None:
    """The legend (static), and the intentions' class labels and colours for the cubes (hover one: its name)."""
    rec.log(LEGEND, rr.TextDocument(legend_markdown(), media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log("world/beliefs", rr.AnnotationContext([rr.AnnotationInfo(id=int(i), label=i.name,
                                                                     color=INTENTION_COLORS[i]) for i in Intention]),
            static=True)


def map_objects_world(smap: SensingMap) -> list[tuple[str, float, float, float, float, float]]:
    """(id, x, y, heading, length, width) of a sensing map's objects in the world frame."""
    from ..world.perception import perceived_objects

    return [(p.id, p.x, p.y, p.heading, o.length, o.width) for p, o in zip(perceived_objects(smap), smap.objects)]


def decision_text(d: Decision) -> str:
    """One Decision as the text line logged at ``ego/decision`` (the tests parse it back)."""
    return f"{d.a_acc} {d.a_cpod} iov={d.iov or '-'}"


def acc_label(d: Decision) -> str:
    """The label of the acceleration decision in the scene: what it is, not only its value."""
    return f"a_acc: {d.a_acc}"


def cpod_label(d: Decision) -> str:
    """The label of the sharing decision in the scene, saying what ACTIVE and DEACTIVE do."""
    return (f"CPoD ACTIVE: buying {d.iov}'s map" if d.a_cpod == "ACTIVE" and d.iov else
            f"CPoD {d.a_cpod}: {'no map, no bytes' if d.a_cpod == 'DEACTIVE' else 'no IOV'}")


def log_extended_map(rec: rr.RecordingStream, smap: SensingMap, own_ids: Iterable[str]) -> None:
    own = set(own_ids)
    objs = map_objects_world(smap)
    if not objs:
        rec.log("world/ego_view/map", rr.Clear(recursive=False))
        return
    rec.log("world/ego_view/map", rr.Boxes3D(
        centers=[[x, y, VEHICLE_HEIGHT / 2] for _, x, y, _, _, _ in objs],
        half_sizes=[[l / 2 + 0.3, w / 2 + 0.3, VEHICLE_HEIGHT / 2 + 0.3] for *_, l, w in objs],
        rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=h) for _, _, _, h, _, _ in objs],
        colors=[MAP_OWN_COLOR if o[0] in own else MAP_V2V_COLOR for o in objs],
        labels=[f"{o[0]}{'' if o[0] in own else ' (via V2V)'}" for o in objs], fill_mode="majorwireframe",
        show_labels=False))


def log_beliefs(rec: rr.RecordingStream, beliefs: Mapping[str, Sequence[float]],
                positions: Mapping[str, tuple[float, float]], iov: str | None, hidden: str | None = None) -> None:
    """The belief cubes of every tracked vehicle at its last known position, and the beliefs as series."""
    for vid, b in beliefs.items():
        if vid in positions:
            x, y, *heading = positions[vid]
            rec.log(f"world/beliefs/{vid}", rr.Boxes3D(**belief_cubes(x, y, b, *heading), fill_mode="solid",
                                                        show_labels=False))
        for i in Intention:
            rec.log(f"plots/beliefs/{vid}/{i.name}", rr.Scalars(float(b[i])))
    if iov is not None and iov in beliefs:
        rec.log("plots/cpod/iov_normal", rr.Scalars(float(beliefs[iov][Intention.NORMAL])))


def log_decision(rec: rr.RecordingStream, d: Decision, ego_xy: Sequence[float],
                 iov_xy: Sequence[float] | None) -> None:
    """The Decision: coloured labels above the ego, the IOV ringed, a text line, the planner's figures."""
    x, y = float(ego_xy[0]) + LABEL_OFFSET[0], float(ego_xy[1])
    dy, z = LABEL_OFFSET[1], LABEL_OFFSET[2]
    rec.log("world/ego_view/decision/acc", rr.Points3D([[x, y + dy, z]], radii=0.5, colors=[ACC_COLORS[d.a_acc]],
                                                       labels=[acc_label(d)], show_labels=True))
    rec.log("world/ego_view/decision/cpod", rr.Points3D([[x, y - dy, z]], radii=0.5, colors=[CPOD_COLORS[d.a_cpod]],
                                                        labels=[cpod_label(d)], show_labels=True))
    if iov_xy is not None:
        rec.log("world/ego_view/iov", rr.LineStrips3D([circle(float(iov_xy[0]), float(iov_xy[1]), 4.0, z=0.3, n=40)],
                                                      radii=0.25, colors=IOV_HIGHLIGHT, labels=[f"IOV {d.iov}"],
                                                      show_labels=True))
    else:
        rec.log("world/ego_view/iov", rr.Clear(recursive=False))
    rec.log("ego/decision", rr.TextLog(decision_text(d), level="INFO", color=ACC_COLORS[d.a_acc]))
    rec.log("plots/cpod/active", rr.Scalars(1.0 if d.a_cpod == "ACTIVE" else 0.0))
    p = d.planner
    for name, v in (("trials", p.trials), ("time_s", p.time_s), ("value", p.value), ("lower", p.lower),
                    ("upper", p.upper)):
        if math.isfinite(float(v)):
            rec.log(f"plots/planner/{name}", rr.Scalars(float(v)))


class EgoRecording:
    """The ego's logging per tick: at a decision, its extended map, belief cubes and the decision itself."""

    def __init__(self, rec: rr.RecordingStream, scenario):
        self.rec = rec
        self.positions: dict[str, tuple[float, float, float]] = {}  # last known x, y [m] and heading [rad]
        self.cpod: str | None = None
        self.iov: str | None = None

    def tick(self, frame: SensorFrame, control: Control, decision: Decision | None,
             extended_map: SensingMap | None) -> None:
        rec = self.rec
        set_time(rec, frame.tick, frame.t)
        if decision is None or decision.tick != frame.tick:
            return
        smap = extended_map if extended_map is not None else frame.map
        for vid, x, y, heading, *_ in map_objects_world(smap):
            self.positions[vid] = (x, y, heading)
        log_extended_map(rec, smap, {o.id for o in frame.map.objects})
        log_beliefs(rec, decision.beliefs, self.positions, decision.iov)
        iov_xy = self.positions[decision.iov][:2] if decision.iov in self.positions else None
        log_decision(rec, decision, (frame.own.x, frame.own.y), iov_xy)
        if decision.a_cpod != self.cpod and (self.cpod is not None or decision.a_cpod == "ACTIVE"):
            what = (f"ACTIVE: cooperative perception on, listening to {decision.iov}" if decision.a_cpod == "ACTIVE"
                    else "DEACTIVE: cooperative perception off")
            log_event(rec, "ego", f"tick {frame.tick}: {what}", "WARN" if decision.a_cpod == "ACTIVE" else "INFO",
                      CPOD_COLORS[decision.a_cpod])
        if decision.iov != self.iov:
            log_event(rec, "ego", f"tick {frame.tick}: IOV is {decision.iov or 'none'}", "DEBUG")
        self.cpod, self.iov = decision.a_cpod, decision.iov


class RecordedAgent:
    """An agent that logs each act to the ego's recording; everything else is the agent's own.

    It captures the extended map the agent builds (wrapping its ``extended_map`` method), so what is logged
    is what the agent decided on, without computing anything twice."""

    def __init__(self, agent, recording: EgoRecording):
        self._agent, self._recording = agent, recording
        self._extended: SensingMap | None = None
        inner = getattr(agent, "extended_map", None)
        if callable(inner):
            def capture(frame, _inner=inner):
                self._extended = _inner(frame)
                return self._extended
            agent.extended_map = capture

    def act(self, frame, v2v=None):
        self._extended = None
        control = self._agent.act(frame, v2v)
        self._recording.tick(frame, control, getattr(self._agent, "last_decision", None), self._extended)
        return control

    def __getattr__(self, name):
        return getattr(self._agent, name)


# ------------------------------------------------------------------------------------------ bridge
def log_link_bytes(rec: rr.RecordingStream, tick: int, t: float, bytes_tick: Mapping[tuple[str, str], int]) -> None:
    """Bytes delivered per link this tick (0 on a closed link)."""
    set_time(rec, tick, t)
    for (src, dst), n in sorted(bytes_tick.items()):
        rec.log(f"plots/v2v/{src}_to_{dst}", rr.Scalars(float(n)))


# ------------------------------------------------------------------------------------------ merging
def rerun_binary() -> str:
    """The ``rerun`` CLI shipped in the rerun-sdk package (``rerun_cli/rerun``), else one on PATH."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).resolve().parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if exe.is_file():
            return str(exe)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found:
        return found
    raise FileNotFoundError("no rerun binary: install rerun-sdk (it ships rerun_cli/rerun)")


def merge_recordings(out: Path, parts: Sequence[str], merged: str = MERGED_FILE, timeout_s: float = 120.0) -> Path:
    """``rerun rrd merge`` of ``<out>/<part>.rrd`` into ``<out>/<merged>``; raises RuntimeError on a failure."""
    files = [out / f"{p}.rrd" for p in parts]
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise RuntimeError(f"no recording from {', '.join(missing)}")
    dst = out / merged
    r = subprocess.run([rerun_binary(), "rrd", "merge", "-o", str(dst), *map(str, files)], capture_output=True,
                       text=True, timeout=timeout_s)
    if r.returncode != 0 or not dst.is_file():
        raise RuntimeError(f"rerun rrd merge failed ({r.returncode}): {r.stderr.strip()[-500:]}")
    return dst


# ------------------------------------------------------------------------------------------ reading back
def read_rows(path: Path, blueprint: bool = False) -> dict[str, list[dict]]:
    """Every row of a recording's first recording store (``blueprint``: of its blueprint), per entity path
    (``/world/beliefs/iov``), in file order.

    A row is a dict of its columns (``tick``, ``sim_time`` and ``log_time`` in ns, ``Scalars:scalars``,
    ``TextLog:text``...) plus ``static``; Rerun's own reader (:class:`rerun.chunk.RrdReader`, needs pyarrow) does the decoding."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    rows: dict[str, list[dict]] = {}
    for chunk in reader.stream(store=reader.blueprints()[0]) if blueprint else reader.stream():
        batch = chunk.to_record_batch()
        data = {name: (col.cast(pa.int64()) if pa.types.is_temporal(col.type) else col).to_pylist()
                for name, col in zip(batch.schema.names, batch.columns) if name != "rerun.controls.RowId"}
        n = chunk.num_rows
        out = rows.setdefault(chunk.entity_path, [])
        for i in range(n):
            out.append({"static": chunk.is_static, **{k: v[i] for k, v in data.items()}})
    return rows


# ------------------------------------------------------------------------------------------ screenshot
SCREENSHOT_SIZE = "1600x1000"  # the viewer's window [logical points]
XVFB_SCREEN = "7000x4400x24"  # far larger than the window (drawn at 2 px a point): Xvfb's pointer sits in the
# screen's centre, so it stays off the window and shows no hover tooltip
VULKAN_ICDS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d")
SCREENSHOT_TIMEOUT_S = 300.0


class ScreenshotUnavailable(RuntimeError):
    """What the headless screenshot needs is missing; the message says how to install it."""


class RecordingError(ValueError):
    """A run folder or a recording that cannot be shown (missing, truncated, not cpod's); one line."""


def check_recording(path: Path) -> None:
    """Raise RecordingError unless ``path`` is a whole Rerun recording (``rerun rrd verify``: a file cut short
    has no footer; one that is not a recording at all verifies as 0 files)."""
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording")
    r = subprocess.run([rerun_binary(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    text = (r.stdout + r.stderr).strip()
    if r.returncode != 0 or "1 file verified" not in text:
        why = next((line.split(": ", 1)[-1] for line in text.splitlines() if str(path) in line), "not a Rerun file")
        raise RecordingError(f"{path}: not a whole Rerun recording ({why}); record the run again")


def activation_tick(decisions: Sequence[Mapping]) -> int | None:
    """The tick of the run's first ACTIVE decision (results.json's ``decisions``), or None."""
    return next((int(d["tick"]) for d in decisions if d["a_cpod"] == "ACTIVE"), None)


def trim_recording(src: Path, last_tick: int, dst: Path) -> Path:
    """A copy of ``src`` holding only the ticks ``<= last_tick`` (``rerun rrd split`` on the tick timeline)."""
    import tempfile

    with tempfile.TemporaryDirectory(dir=dst.parent) as tmp:
        r = subprocess.run([rerun_binary(), "rrd", "split", "--output-dir", tmp, "--timeline", TIMELINE_TICK,
                            "-t", str(last_tick + 1), str(src)], capture_output=True, text=True, timeout=120)
        later = f"{src.stem}_{last_tick + 1}__"  # the split after the cut is named <stem>_<cut>__<end>.rrd
        parts = [p for p in Path(tmp).glob("*.rrd") if not p.name.startswith(later)]
        if "does not exist in the input recording" in r.stderr:  # a recording, but none of a cpod run
            raise RecordingError(f"{src}: no {TIMELINE_TICK!r} timeline: not the recording of a cpod run")
        if r.returncode != 0 or len(parts) != 1:
            raise RuntimeError(f"rerun rrd split failed ({r.returncode}): {r.stderr.strip().splitlines()[-1][-300:]}")
        shutil.move(str(parts[0]), dst)
    return dst


def check_screenshot_tools() -> str:
    """The xvfb-run binary; raises ScreenshotUnavailable naming the Debian packages when something is missing."""
    xvfb = shutil.which("xvfb-run")
    icd = any(Path(d).is_dir() and any(Path(d).glob("lvp_icd*.json")) for d in VULKAN_ICDS)
    missing = ([] if xvfb else ["xvfb"]) + ([] if icd else ["mesa-vulkan-drivers"])
    if missing:
        raise ScreenshotUnavailable(f"the headless screenshot needs {' and '.join(missing)}: "
                                    f"sudo apt-get install {' '.join(missing)}")
    return xvfb


def screenshot(recording: Path, png: Path, blueprint_file: Path | None = None, size: str = SCREENSHOT_SIZE) -> Path:
    """Render ``recording`` with the real Rerun viewer under Xvfb and Mesa's software Vulkan into ``png``."""
    xvfb = check_screenshot_tools()
    png.parent.mkdir(parents=True, exist_ok=True)
    cmd = [xvfb, "-a", "-s", f"-screen 0 {XVFB_SCREEN}", rerun_binary(), "--renderer", "vulkan",
           "--window-size", size, "--screenshot-to", str(png), str(recording)]
    if blueprint_file is not None:
        cmd.append(str(blueprint_file))
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=SCREENSHOT_TIMEOUT_S)
    if r.returncode != 0 or not png.is_file():
        raise RuntimeError(f"the viewer made no screenshot ({r.returncode}): {r.stderr.strip()[-800:]}")
    return png


def screenshot_run(run_dir: Path, png: Path, tick: int | None = None, after_ticks: int = 0) -> tuple[Path, int]:
    """A screenshot of a recorded run at ``tick`` (default: its first ACTIVE decision, plus ``after_ticks``).

    The viewer shows the newest data of what it loads, so the recording is trimmed to that tick and shown with
    a copy of the run's blueprint whose time panel follows the data."""
    import json
    import tempfile

    from ..planning.planner_config import load_scenario

    from ..world import scenarios

    results = run_dir / "results.json"
    try:
        res = json.loads(results.read_text())
        decisions, name = res.get("decisions") or [], res["scenario"]
    except OSError as e:
        raise RecordingError(f"{results}: cannot read: {e.strerror or e}") from None
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise RecordingError(f"{results}: not the results.json of a cpod run ({type(e).__name__}: {e})") from None
    check_recording(run_dir / MERGED_FILE)
    if tick is None:
        act = activation_tick(decisions)
        if act is None:
            raise RecordingError(f"{run_dir}: no ACTIVE decision in this run; pass --tick")
        tick = act + after_ticks
    try:
        scenario = load_scenario(name)
    except scenarios.ScenarioError as e:
        raise RecordingError(f"{results}: its scenario: {e}") from None
    hidden = next((v.id for v in scenario.vehicles if v.role == "obstacle"), None)
    with tempfile.TemporaryDirectory(dir=run_dir) as tmp:
        trimmed = trim_recording(run_dir / MERGED_FILE, tick, Path(tmp) / "trimmed.rrd")
        rbl = Path(tmp) / "screenshot.rbl"
        blueprint(scenario, hidden, play_state="following").save(APPLICATION_ID, str(rbl))
        screenshot(trimmed, png, rbl)
    return png, tick


def main(argv=None) -> int:
    from ..command_line import OneLineParser

    p = OneLineParser(prog="python -m cpod_common.runner.recording",
                      description="Headless screenshot of a recorded run (Xvfb + Mesa's software Vulkan).")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("screenshot", help="render DIR/recording.rrd at one tick into a PNG")
    s.add_argument("run_dir", type=Path, help="a `cpod run` folder (results.json and recording.rrd)")
    s.add_argument("png", type=Path)
    s.add_argument("--tick", type=int, default=None, help="the tick to show (default: the first ACTIVE decision)")
    s.add_argument("--after-ticks", type=int, default=0, help="with the default: this many ticks after it")
    args = p.parse_args(argv)
    try:
        png, tick = screenshot_run(args.run_dir, args.png, args.tick, args.after_ticks)
    except RecordingError as e:
        print(f"screenshot: error: {e}", file=sys.stderr)
        return 2
    except ScreenshotUnavailable as e:
        print(f"screenshot: error: {e}", file=sys.stderr)
        return 3
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as e:
        print(f"screenshot: error: {e}", file=sys.stderr)
        return 1
    print(f"screenshot: {png} (tick {tick})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
