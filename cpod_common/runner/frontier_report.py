"""``cpod report DIR`` of a ``cpod frontier`` folder: ``frontier.png``, safety against V2V bytes per policy.

Two panels share the x axis, the mean V2V bytes per trial (kB; linear below 1 kB, logarithmic above, so cpwo's 0
and cpw's full stream both fit): (a) the share of trials with an ego collision (Wilson 95 % interval), (b) the
hazard clearance (the least footprint gap to the hazard; mean, 95 % interval). One curve per policy family
through its settings in order (cpod by price r_comm, rule by its NORMAL belief threshold, periodic by its
period n), each point labelled with its setting; cpwo and cpw are single points. Error bars in both directions.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from .report import MODE_COLORS, MODE_MARKERS, ReportError, _pyplot, _read_json

FIGURE = "frontier.png"
KB = 1000.0
CURVES = (("cpod", "cpod by price r_comm"), ("rule", "rule by NORMAL belief threshold"),
          ("periodic", "periodic by period n (decisions)"), ("cpwo", "cpwo"), ("cpw", "cpw"))
# a family's points in the order of its setting: cpod from the cheapest sharing to the dearest
ORDER = {"cpod": -1.0, "rule": 1.0, "periodic": 1.0}
OFFSETS = {"cpod": (4, 5, "left"), "rule": (4, -11, "left"), "periodic": (-4, 5, "right")}  # labels' [points]


def is_frontier(folder: Path) -> bool:
    return (Path(folder) / "frontier.json").is_file()


def _float(text: str) -> float:
    return float(text) if text not in ("", None) else math.nan


def read_rows(folder: Path) -> list[dict]:
    path = Path(folder) / "frontier.csv"
    if not path.is_file():
        raise ReportError(f"{folder}: the frontier has not finished (no frontier.csv): run it again with --resume")
    try:
        with open(path, newline="") as f:
            return list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ReportError(f"{path}: cannot read: {e}") from None


def _err(r: dict, key: str, scale: float = 1.0) -> tuple[float, float, float]:
    """(mean, below, above) of ``key`` for an error bar; no bar where the interval is undefined."""
    m, lo, hi = (_float(r[f"{key}{s}"]) / scale for s in ("", "_lo", "_hi"))
    if not math.isfinite(lo) or not math.isfinite(hi):
        return m, 0.0, 0.0
    return m, max(m - lo, 0.0), max(hi - m, 0.0)


def label(r: dict) -> str:
    if r["setting"] == "":
        return ""
    v = _float(r["setting"])
    return f"n={int(v)}" if r["policy"] == "periodic" else f"{v:g}"


def _grouped(ax, points: list[tuple[float, float, str]], apart_px: tuple[float, float] = (40.0, 10.0)):
    """A family's labels, those of neighbouring settings drawn within ``apart_px`` (x, y) of the first of them joined
    into one ("0.2, 0.35" or "0.2…0.65"), at that first one."""
    out, group, first = [], [], None
    for x, y, text in points + [(math.nan, math.nan, "")]:
        here = ax.transData.transform((x, y)) if math.isfinite(x) else None
        if group and (here is None or abs(here[0] - first[0]) > apart_px[0] or abs(here[1] - first[1]) > apart_px[1]):
            texts = [t for _, _, t in group]
            joined = texts[0] if len(texts) == 1 else ", ".join(texts) if len(texts) == 2 else f"{texts[0]}…{texts[-1]}"
            out.append((group[0][0], group[0][1], joined))
            group = []
        if here is not None:
            if not group:
                first = here
            group.append((x, y, text))
    return out


def draw(plt, rows: list[dict], meta: dict, path: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharex=True)
    panels = ((axes[0], "ego_collision_share", "trials with an ego collision (share)", "(a) collisions"),
              (axes[1], "hazard_clearance_m", "hazard clearance: least footprint gap [m]", "(b) hazard clearance"))
    top = max([_float(r["v2v_bytes"]) / KB for r in rows if math.isfinite(_float(r["v2v_bytes"]))] + [1.0])
    marks = []  # (axes, mode, colour, [(x, y, label)]) of every family, labelled once the axes have their scales
    for k, (mode, name) in enumerate(CURVES):
        rs = [r for r in rows if r["policy"] == mode]
        if not rs:
            continue
        if mode in ORDER:
            rs.sort(key=lambda r: ORDER[mode] * _float(r["setting"]))
        color, marker = MODE_COLORS.get(mode, f"C{k}"), MODE_MARKERS.get(mode, "o")
        for ax, key, _, _ in panels:
            xs = [_err(r, "v2v_bytes", KB) for r in rs]
            ys = [_err(r, key) for r in rs]
            ax.errorbar([x[0] for x in xs], [y[0] for y in ys], xerr=[[x[1] for x in xs], [x[2] for x in xs]],
                        yerr=[[y[1] for y in ys], [y[2] for y in ys]], fmt=f"{marker}-" if len(rs) > 1 else marker,
                        color=color, capsize=3, markersize=6, lw=1.2, elinewidth=0.8, alpha=0.9,
                        label=f"{name} (n={rs[0]['trials']})")
            marks.append((ax, mode, color, [(x[0], y[0], label(r)) for r, x, y in zip(rs, xs, ys)
                                            if label(r) and math.isfinite(x[0]) and math.isfinite(y[0])]))
    for ax, key, ylabel, title in panels:
        ax.set_xscale("symlog", linthresh=1.0, linscale=0.5)
        ax.set_xlim(-0.1, top * 1.6)
        ax.set_xlabel("V2V bytes received by the ego per trial [kB] (linear below 1, log above)")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.03, 1.03)
    for ax, mode, color, points in marks:
        ax.autoscale_view()
        dx, dy, ha = OFFSETS.get(mode, (4, 4, "left"))
        for x, y, text in _grouped(ax, points):
            ax.annotate(text, (x, y), textcoords="offset points", xytext=(dx, dy), fontsize=7, color=color, ha=ha)
    axes[1].legend(fontsize=7, loc="best")
    seeds = meta.get("seeds") or ["?", "?"]
    fig.suptitle(f"{meta.get('scenario_name', '')}: safety against V2V bytes per sharing policy, "
                 f"{meta.get('trials', '?')} paired trials (seeds {seeds[0]}–{seeds[1]}); mean, 95% CI", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def report(folder: Path) -> list[Path]:
    """Draw ``frontier.png`` of a ``cpod frontier`` folder; returns its path in a list."""
    folder = Path(folder)
    plt = _pyplot()
    meta = _read_json(folder / "frontier.json", "frontier.json of a `cpod frontier`")
    if not isinstance(meta, dict) or meta.get("kind") != "cpod frontier":
        raise ReportError(f"{folder / 'frontier.json'}: not the frontier.json of a `cpod frontier` (its kind is "
                          f"{meta.get('kind') if isinstance(meta, dict) else None!r})")
    rows = read_rows(folder)
    try:
        return [draw(plt, rows, meta, folder / FIGURE)]
    except (KeyError, IndexError, TypeError, ValueError) as e:
        raise ReportError(f"{folder / 'frontier.csv'}: cannot draw the frontier ({type(e).__name__}: {e})") from None
