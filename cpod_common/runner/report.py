"""``cpod report DIR``: PNG figures of a ``cpod eval`` folder, written next to its data.

- ``fig6_boc_moc.png``: (a) BOC against MOC per trial and mode, (b) per-mode means with 95 % CIs (paper Fig. 6);
- ``bytes_per_mode.png``: V2V bytes per trial, mean per mode with its 95 % CI;
- ``safety_progress.png``: safety against progress: per mode, the hazard clearance (mean, 95 % CI) against the
  time to goal (or the mean speed, when no trial reached the goal), over the trials themselves;
- ``fig5_<mode>-<trial>.png``: one trial's time series (paper Fig. 5): (a) obstacle clearance, (b) the
  acceleration decision with the ego's and the IOV's speeds, (c) the CPoD decision with the IOV's NORMAL
  belief, (d) the hidden vehicle's intention belief.

Fig. 5 reads ``DIR/traces/<mode>-<trial>.json``; when the eval wrote none (``--distributed`` or
``--no-traces``) the one trial is re-run in-process from the arguments in ``summary.json`` (deterministic:
the same decisions as the run that made the CSV row) and its trace is saved there.

Needs matplotlib (``pip install cpod[plots]``); it draws with the Agg backend, no display needed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

INTENTIONS = ("STOPPING", "HESITATING", "NORMAL", "AGGRESSIVE")
INTENTION_COLORS = ("#56b4e9", "#8c564b", "#e6c700", "#9467bd")  # the paper's sky blue, brown, yellow, purple
ACC_LEVEL = {"DECELERATE": -1, "CONSTANT": 0, "ACCELERATE": 1}
MODE_COLORS = {"cpod": "#1f77b4", "cpwo": "#d62728", "cpw": "#2ca02c", "rule": "#ff7f0e", "periodic": "#9467bd"}
MODE_MARKERS = {"cpod": "o", "cpwo": "s", "cpw": "^", "rule": "D", "periodic": "v"}


SAFETY_PROGRESS = "safety_progress.png"


class ReportError(RuntimeError):
    """A report that cannot be drawn; the message is one line."""


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise ReportError("matplotlib is not installed: install cpod[plots] (pip install 'cpod[plots]')") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _load(folder: Path) -> tuple[list[dict], dict]:
    from .evaluation import read_csv

    csv_path, summary_path = folder / "trials.csv", folder / "summary.json"
    if not csv_path.is_file() or not summary_path.is_file():
        raise ReportError(f"{folder}: not a `cpod eval` folder (no trials.csv and summary.json)")
    try:
        rows = read_csv(csv_path)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ReportError(f"{csv_path}: not the trials.csv of a `cpod eval` ({_problem(e)})") from None
    summary = _read_json(summary_path, "summary.json of a `cpod eval`")
    _check_shape(summary_path, summary, SUMMARY_SHAPE, "summary.json of a `cpod eval`")
    for mode, entry in summary["modes"].items():
        _check_shape(summary_path, entry, MODE_SHAPE, "summary.json of a `cpod eval`", f"modes.{mode}.")
    return rows, summary


# what the report reads of summary.json and of a trace (a missing or mistyped one is named, not a KeyError)
SUMMARY_SHAPE = {"modes": dict, "args": dict, "args.modes": list, "args.seed": int, "args.trials": int}
MODE_SHAPE = {f"{k}{part}": kind for k in ("boc_m", "moc_m", "v2v_bytes", "hazard_clearance_m", "time_to_goal_s",
                                            "mean_speed_mps")
              for part, kind in (("", dict), (".mean", (float, int, type(None))), (".ci", list))}
TRACE_SHAPE = {"mode": str, "seed": int, "ticks": dict, "ticks.t": list, "ticks.clearance_m": list,
               "ticks.ego_speed_mps": list, "ticks.iov_speed_mps": list, "decisions": list, "metrics": dict}


def _problem(e: Exception) -> str:
    return f"missing {e}" if isinstance(e, KeyError) else " ".join(str(e).split())[:200]


def _read_json(path: Path, what: str):
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise ReportError(f"{path}: cannot read: {e.strerror or e}") from None
    except ValueError as e:  # json.JSONDecodeError, UnicodeDecodeError
        raise ReportError(f"{path}: not the {what} (not JSON: {_problem(e)})") from None


def _check_shape(path: Path, data, shape: dict, what: str, prefix: str = "") -> None:
    """Every dotted key of ``shape`` is in ``data`` with its type; else ReportError naming the first that is not."""
    for dotted, kind in shape.items():
        node = data
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                raise ReportError(f"{path}: not the {what} (no {prefix}{dotted})")
            node = node[part]
        if isinstance(node, bool) or not isinstance(node, kind):
            raise ReportError(f"{path}: not the {what} ({prefix}{dotted} is {type(node).__name__})")


def _color(mode: str, k: int) -> str:
    return MODE_COLORS.get(mode, f"C{k + 4}")


def _errbar(stat: dict) -> tuple[float, list[list[float]]]:
    m, (lo, hi) = stat["mean"], stat["ci"]
    if m is None:
        return math.nan, [[0.0], [0.0]]
    if lo is None:
        return m, [[0.0], [0.0]]
    return m, [[m - lo], [hi - m]]


def fig6(plt, rows: list[dict], summary: dict, path: Path) -> Path:
    modes = list(summary["modes"])
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.2))
    for k, m in enumerate(modes):
        rs = [r for r in rows if r["mode"] == m and math.isfinite(r["boc_m"]) and math.isfinite(r["moc_m"])]
        a.scatter([r["boc_m"] for r in rs], [r["moc_m"] for r in rs], s=22, alpha=0.7, label=f"{m.upper()} (n={len(rs)})",
                  color=_color(m, k), marker=MODE_MARKERS.get(m, "o"))
        e = summary["modes"][m]
        bx, bxerr = _errbar(e["boc_m"])
        my, myerr = _errbar(e["moc_m"])
        b.errorbar([bx], [my], xerr=bxerr, yerr=myerr, fmt=MODE_MARKERS.get(m, "o"), color=_color(m, k), capsize=4,
                   markersize=8, label=m.upper())
    for ax, title in ((a, "(a) per trial"), (b, "(b) mean, 95% CI")):
        ax.set_xlabel("BOC: braking obstacle clearance [m]")
        ax.set_ylabel("MOC: minimal obstacle clearance [m]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    args = summary.get("args", {})
    fig.suptitle(f"{args.get('scenario_name', '')}: {args.get('trials', '?')} paired trials, seeds from {args.get('seed', '?')}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def bytes_fig(plt, rows: list[dict], summary: dict, path: Path) -> Path:
    modes = list(summary["modes"])
    fig, ax = plt.subplots(figsize=(5.5, 4))
    x = np.arange(len(modes))
    means, errs = [], [[], []]
    for m in modes:
        mean, err = _errbar(summary["modes"][m]["v2v_bytes"])
        means.append(0.0 if math.isnan(mean) else mean / 1000)
        errs[0].append(err[0][0] / 1000)
        errs[1].append(err[1][0] / 1000)
    ax.bar(x, means, yerr=errs, capsize=5, color=[_color(m, k) for k, m in enumerate(modes)], alpha=0.8)
    for k, m in enumerate(modes):  # the trials themselves
        ys = [r["v2v_bytes"] / 1000 for r in rows if r["mode"] == m]
        ax.scatter(np.full(len(ys), k) + np.linspace(-0.2, 0.2, len(ys)) if ys else [], ys, s=8, color="k", alpha=0.4)
    ax.set_xticks(x, [m.upper() for m in modes])
    ax.set_ylabel("V2V bytes received by the ego per trial [kB]")
    ax.set_title("V2V traffic per mode (mean, 95% CI)")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def safety_progress_fig(plt, rows: list[dict], summary: dict, path: Path) -> Path:
    """Hazard clearance against time to goal per mode (mean, 95 % CI), the trials behind; against mean speed
    when no trial reached the goal (time to goal is then undefined everywhere)."""
    modes = list(summary["modes"])
    by_goal = any(math.isfinite(r["time_to_goal_s"]) for r in rows)
    key, label = (("time_to_goal_s", "time to goal [s] (trials that reached it)") if by_goal else
                  ("mean_speed_mps", "mean speed [m/s] (no trial reached the goal)"))
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for k, m in enumerate(modes):
        rs = [r for r in rows if r["mode"] == m and math.isfinite(r[key]) and math.isfinite(r["hazard_clearance_m"])]
        ax.scatter([r[key] for r in rs], [r["hazard_clearance_m"] for r in rs], s=14, alpha=0.35,
                   color=_color(m, k), marker=MODE_MARKERS.get(m, "o"))
        e = summary["modes"][m]
        x, xerr = _errbar(e[key])
        y, yerr = _errbar(e["hazard_clearance_m"])
        ax.errorbar([x], [y], xerr=xerr, yerr=yerr, fmt=MODE_MARKERS.get(m, "o"), color=_color(m, k), capsize=4,
                    markersize=8, label=f"{m.upper()} (n={len(rs)})")
    lows = [r["hazard_clearance_m"] for r in rows if math.isfinite(r["hazard_clearance_m"])]
    if lows and min(lows) < 1.0:  # near or below 0 the footprints met: show where; else it squeezes the spread
        ax.axhline(0.0, color="tab:red", lw=0.8, ls=":", label="footprints touch")
    ax.set_xlabel(label)
    ax.set_ylabel("hazard clearance: least footprint gap [m]")
    hazards = sorted({r["hazard"] for r in rows if r["hazard"]})
    ax.set_title(f"safety against progress (hazard {', '.join(hazards) or 'none'}; mean, 95% CI)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def load_trace(folder: Path, summary: dict, mode: str, trial: int) -> dict:
    """The trace of (mode, trial): from DIR/traces, else re-run in-process and saved there."""
    path = folder / "traces" / f"{mode}-{trial}.json"
    args = summary.get("args", {})
    if path.is_file():
        trace = _read_json(path, "trace of a `cpod eval` trial")
        _check_shape(path, trace, TRACE_SHAPE, "trace of a `cpod eval` trial")
        if trace["mode"] == mode and trace["seed"] == int(args["seed"]) + trial:
            return trace
    if mode not in args.get("modes", []):
        raise ReportError(f"--mode: {mode!r} was not evaluated in {folder} (modes: {', '.join(args.get('modes', []))})")
    if not 0 <= trial < int(args.get("trials", 0)):
        raise ReportError(f"--trial: {trial} is out of range (the eval ran trials 0..{int(args.get('trials', 0)) - 1})")
    from ..planning.planner_config import load_scenario
    from ..world import scenarios
    from .evaluation import run_in_process, trace_json

    try:
        scenario = load_scenario(args["scenario_path"])
    except (KeyError, scenarios.ScenarioError) as e:
        raise ReportError(f"cannot re-run {mode} trial {trial}: {e}") from None
    _, trace = run_in_process(scenario, mode, int(args["seed"]) + trial, with_trace=True)
    path.parent.mkdir(exist_ok=True)
    path.write_text(trace_json(trace))
    return trace


def _nan(xs) -> np.ndarray:
    return np.array([math.nan if x is None else x for x in xs], dtype=float)


def fig5(plt, trace: dict, path: Path) -> Path:
    ticks, decisions = trace["ticks"], trace["decisions"]
    t = _nan(ticks["t"])
    iov = trace.get("iov")
    obstacles = trace.get("obstacles") or []
    hidden = next((o for o in obstacles if o != iov), None)
    td = np.array([d["t"] for d in decisions], dtype=float)
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 9), sharex=True)
    a, b, c, d = axes
    a.plot(t, _nan(ticks["clearance_m"]), color="k", label="ego–IOV clearance")
    m = trace.get("metrics", {})
    if m.get("moc_m") is not None:
        a.axhline(m["moc_m"], color="grey", ls=":", lw=1, label=f"MOC {m['moc_m']:.2f} m")
    if m.get("boc_m") is not None:
        a.axhline(m["boc_m"], color="tab:red", ls="--", lw=1, label=f"BOC {m['boc_m']:.2f} m")
    a.set_ylabel("clearance [m]")
    a.set_title(f"(a) obstacle clearance — {trace['mode'].upper()}, seed {trace['seed']}", fontsize=10)
    a.legend(fontsize=8, loc="upper right")

    level = np.array([ACC_LEVEL.get(x["a_acc"], 0) for x in decisions], dtype=float)
    b.step(td, level, where="post", color="tab:purple", label="a_acc (−1 dec, 0 const, +1 acc)")
    b.set_ylabel("acceleration decision")
    b.set_yticks([-1, 0, 1], ["DEC", "CONST", "ACC"])
    b2 = b.twinx()
    b2.plot(t, _nan(ticks["ego_speed_mps"]), color="tab:blue", label="ego speed")
    b2.plot(t, _nan(ticks["iov_speed_mps"]), color="tab:orange", label="IOV speed")
    b2.set_ylabel("speed [m/s]")
    lines = b.get_legend_handles_labels(), b2.get_legend_handles_labels()
    b.legend(lines[0][0] + lines[1][0], lines[0][1] + lines[1][1], fontsize=7, loc="center right", framealpha=0.6)
    b.set_title("(b) acceleration decision, ego and IOV speeds", fontsize=10)

    active = np.array([1.0 if x["a_cpod"] == "ACTIVE" else 0.0 for x in decisions])
    c.step(td, active, where="post", color="tab:green", label="a_cpod (1 ACTIVE)")
    normal = _nan([(x["beliefs"].get(iov) or [None] * 4)[2] if iov else None for x in decisions])
    c.plot(td, normal, color=INTENTION_COLORS[2], marker=".", label="IOV NORMAL belief")
    c.set_ylim(-0.05, 1.05)
    c.set_ylabel("CPoD / belief")
    c.legend(fontsize=8, loc="lower left")
    c.set_title("(c) CPoD decision and the IOV's NORMAL belief", fontsize=10)

    if hidden is not None:
        for k, name in enumerate(INTENTIONS):
            d.plot(td, _nan([(x["beliefs"].get(hidden) or [None] * 4)[k] for x in decisions]),
                   color=INTENTION_COLORS[k], label=name)
    d.set_ylim(-0.05, 1.05)
    d.set_ylabel("belief")
    d.set_xlabel("t [s]")
    d.legend(fontsize=8, loc="upper left", ncol=4)
    d.set_title(f"(d) the hidden vehicle's ({hidden}) intention belief (absent while unobserved)", fontsize=10)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def report(folder: Path, trial: int = 0, mode: str = "cpod") -> list[Path]:
    """Draw every figure of a ``cpod eval`` folder; returns the PNG paths."""
    folder = Path(folder)
    plt = _pyplot()
    rows, summary = _load(folder)
    modes = summary.get("args", {}).get("modes", [])
    if mode not in modes:
        raise ReportError(f"--mode: {mode!r} was not evaluated in {folder} (modes: {', '.join(modes)})")
    trace = load_trace(folder, summary, mode, trial)
    trace_path = folder / "traces" / f"{mode}-{trial}.json"
    out = []
    for draw, data_file in ((lambda: fig6(plt, rows, summary, folder / "fig6_boc_moc.png"), folder / "summary.json"),
                            (lambda: bytes_fig(plt, rows, summary, folder / "bytes_per_mode.png"), folder / "summary.json"),
                            (lambda: safety_progress_fig(plt, rows, summary, folder / SAFETY_PROGRESS),
                             folder / "summary.json"),
                            (lambda: fig5(plt, trace, folder / f"fig5_{mode}-{trial}.png"), trace_path)):
        try:
            out.append(draw())
        except (KeyError, IndexError, TypeError, ValueError) as e:  # a value deeper in the file than checked
            raise ReportError(f"{data_file}: cannot draw from it ({type(e).__name__}: {_problem(e)})") from None
    return out
