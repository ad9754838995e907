"""``cpod report DIR`` of a ``cpod sweep`` folder: heat maps over the grid, written next to the data.

- ``heat_cpw_vs_cpwo.png``: cpw − cpwo, the paired BOC and MOC differences: does sharing help here?
- ``heat_cpod_vs_cpw.png``: cpod − cpw: does sharing on demand keep up with sharing always?
- ``heat_bytes_share.png``: cpod's mean V2V bytes as a share of cpw's.
- ``heat_situation.png``: the situation audit: the median information lead (the ego's own first sight of the
  obstacle minus the IOV's), and in how many trials the IOV stopped or gave way for it (the question posed).

Each cell holds its value; a difference whose 95 % interval excludes 0 is printed bold with a star. The first
varied key runs along x, the second along y; any further one gets a row of panels per value.
"""

from __future__ import annotations

import csv
import itertools
import math
from pathlib import Path

import numpy as np

from .report import ReportError, _pyplot, _read_json

FIGURES = ("heat_cpw_vs_cpwo.png", "heat_cpod_vs_cpw.png", "heat_bytes_share.png", "heat_situation.png")
KB = 1000.0


def is_sweep(folder: Path) -> bool:
    return (Path(folder) / "sweep.json").is_file()


def _read_csv(path: Path) -> list[dict]:
    if not path.is_file():
        raise ReportError(f"{path.parent}: the sweep has not finished (no {path.name}): run it again with --resume")
    try:
        with open(path, newline="") as f:
            return list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ReportError(f"{path}: cannot read: {e}") from None


def _float(text: str) -> float:
    return float(text) if text != "" else math.nan


class Layout:
    """Where each point goes: the first axis along x, the second along y, the others one row of panels each."""

    def __init__(self, axes: list[dict]):
        self.axes = axes
        self.x = axes[0]
        self.y = axes[1] if len(axes) > 1 else None
        self.facets = list(itertools.product(*(a["values"] for a in axes[2:])))

    def cell(self, values: tuple) -> tuple[int, int, int]:
        """(facet, row, column) of a point by its axis values."""
        col = self.x["values"].index(values[0])
        row = self.y["values"].index(values[1]) if self.y else 0
        facet = self.facets.index(tuple(values[2:]))
        return facet, row, col

    def shape(self) -> tuple[int, int]:
        return (len(self.y["values"]) if self.y else 1), len(self.x["values"])

    def facet_title(self, k: int) -> str:
        return ", ".join(f"{a['keys'][0]} = {v:g}" for a, v in zip(self.axes[2:], self.facets[k]))


def _label(axis: dict) -> str:
    keys = axis["keys"]
    return keys[0] + (f"\n(with {', '.join(keys[1:])})" if len(keys) > 1 else "")


def _grids(layout: Layout, rows: list[dict], value, text) -> list[tuple[np.ndarray, list]]:
    """Per facet, the matrix of ``value(row)`` and the cell texts ``text(row)``, NaN where no row is."""
    out = [(np.full(layout.shape(), math.nan), [[""] * layout.shape()[1] for _ in range(layout.shape()[0])])
           for _ in layout.facets]
    for r in rows:
        f, i, j = layout.cell(r["_values"])
        out[f][0][i, j] = value(r)
        out[f][1][i][j] = text(r)
    return out


def _heat(plt, layout: Layout, panels: list[tuple[str, list, str, tuple | None]], title: str, path: Path) -> Path:
    """One figure: a column per panel (title, per-facet grids, colormap, (vmin, vmax) or None to centre on 0)."""
    nrow, ncol = len(layout.facets), len(panels)
    h, w = layout.shape()
    fig, axes = plt.subplots(nrow, ncol, figsize=(max(4.2, 1.05 * w + 2.2) * ncol, max(3.2, 0.8 * h + 2.0) * nrow),
                             squeeze=False)
    for c, (name, grids, cmap, limits) in enumerate(panels):
        finite = np.concatenate([g[0][np.isfinite(g[0])] for g in grids]) if grids else np.array([])
        if limits is None:
            span = float(np.max(np.abs(finite))) if finite.size else 1.0
            limits = (-span or -1.0, span or 1.0)
        for f, (matrix, texts) in enumerate(grids):
            ax = axes[f][c]
            im = ax.imshow(np.ma.masked_invalid(matrix), origin="lower", cmap=cmap, vmin=limits[0], vmax=limits[1],
                           aspect="auto")
            for i in range(h):
                for j in range(w):
                    t = texts[i][j]
                    r, g, b, _ = im.cmap(im.norm(matrix[i, j])) if np.isfinite(matrix[i, j]) else (1, 1, 1, 1)
                    ax.text(j, i, t.replace("*", ""), ha="center", va="center", fontsize=8,
                            color="white" if 0.299 * r + 0.587 * g + 0.114 * b < 0.5 else "black",
                            fontweight="bold" if "*" in t else "normal")
            ax.set_xticks(range(w), [f"{v:g}" for v in layout.x["values"]])
            ax.set_xlabel(_label(layout.x), fontsize=8)
            if layout.y:
                ax.set_yticks(range(h), [f"{v:g}" for v in layout.y["values"]])
                ax.set_ylabel(_label(layout.y), fontsize=8)
            else:
                ax.set_yticks([])
            ax.set_title(name + (f"\n{layout.facet_title(f)}" if len(layout.facets) > 1 else ""), fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.85)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _diff_text(r: dict, metric: str, scale: float = 1.0, digits: int = 2) -> str:
    m, lo, hi = (_float(r[f"{metric}_diff{s}"]) / scale for s in ("", "_lo", "_hi"))
    if not math.isfinite(m):
        return "n/a"
    star = "*" if math.isfinite(lo) and (lo > 0 or hi < 0) else ""
    return f"{m:+.{digits}f}{star}\n[{lo:+.{digits}f}, {hi:+.{digits}f}]" if math.isfinite(lo) else f"{m:+.{digits}f}"


def _with_values(rows: list[dict], axes: list[dict]) -> list[dict]:
    for r in rows:
        r["_values"] = tuple(float(r[a["keys"][0]]) for a in axes)
    for a in axes:
        a["values"] = [float(v) for v in a["values"]]
    return rows


def report(folder: Path) -> list[Path]:
    """Draw every heat map of a ``cpod sweep`` folder; returns the PNG paths."""
    folder = Path(folder)
    plt = _pyplot()
    meta = _read_json(folder / "sweep.json", "sweep.json of a `cpod sweep`")
    if not isinstance(meta, dict) or not isinstance(meta.get("axes"), list) or not meta["axes"]:
        raise ReportError(f"{folder / 'sweep.json'}: not the sweep.json of a `cpod sweep` (no axes)")
    axes = meta["axes"]
    try:
        points = _with_values(_read_csv(folder / "points.csv"), axes)
        pairs = _with_values(_read_csv(folder / "pairs.csv"), axes)
        layout = Layout(axes)
        where = (f"{meta.get('scenario_name', '')}: {meta.get('points')} points × {meta.get('trials')} paired trials "
                 f"(seeds {meta.get('seeds', ['?', '?'])[0]}–{meta.get('seeds', ['?', '?'])[1]})")
        out = []
        for (a, b), name in ((("cpw", "cpwo"), FIGURES[0]), (("cpod", "cpw"), FIGURES[1])):
            rs = [r for r in pairs if r["pair"] == f"{a}-{b}"]
            if not rs:
                continue
            panels = [(f"{metric.split('_')[0].upper()}: {a} − {b} [m]", _grids(layout, rs,
                       lambda r, m=metric: _float(r[f"{m}_diff"]), lambda r, m=metric: _diff_text(r, m)), "RdBu", None)
                      for metric in ("boc_m", "moc_m")]
            panels.append((f"V2V: {a} − {b} [kB/trial]", _grids(layout, rs, lambda r: _float(r["v2v_bytes_diff"]) / KB,
                           lambda r: _diff_text(r, "v2v_bytes", KB, 1)), "PuOr", None))
            out.append(_heat(plt, layout, panels, f"{where}: {a} − {b}, paired (bold*: 95% interval excludes 0)",
                             folder / name))
        by = {(r["point"], r["mode"]): r for r in points}
        cpod = [r for r in points if r["mode"] == "cpod" and (r["point"], "cpw") in by]
        if cpod:
            def share(r):
                cpw = _float(by[(r["point"], "cpw")]["v2v_bytes"])
                return _float(r["v2v_bytes"]) / cpw if cpw > 0 else math.nan

            panels = [("cpod's V2V bytes / cpw's", _grids(layout, cpod, share, lambda r: f"{share(r):.0%}"), "viridis",
                       (0.0, 1.0)),
                      ("cpod's ACTIVE share", _grids(layout, cpod, lambda r: _float(r["active_share"]),
                                                     lambda r: f"{_float(r['active_share']):.2f}"), "viridis", (0.0, 1.0))]
            out.append(_heat(plt, layout, panels, f"{where}: what on-demand sharing pays", folder / FIGURES[2]))
        first = [r for r in points if r["mode"] == meta["modes"][0]]

        def lead(r):
            x = _float(r["info_lead_s_median"])
            return x if math.isfinite(x) else math.nan

        panels = [("median information lead [s]", _grids(layout, first, lead, lambda r: f"{lead(r):.2f}"
                                                          if math.isfinite(lead(r)) else "never"), "magma", None),
                  ("trials where the IOV stopped or gave way", _grids(
                      layout, first, lambda r: int(r["iov_event_trials"]) / int(r["trials"]),
                      lambda r: f"{r['iov_event_trials']}/{r['trials']}"), "cividis", (0.0, 1.0))]
        lo = min((lead(r) for r in first if math.isfinite(lead(r))), default=0.0)
        hi = max((lead(r) for r in first if math.isfinite(lead(r))), default=1.0)
        panels[0] = (*panels[0][:3], (min(0.0, lo), max(hi, lo + 1e-6)))
        out.append(_heat(plt, layout, panels, f"{where}: the situation ({meta['modes'][0]} trials)", folder / FIGURES[3]))
    except (KeyError, IndexError, TypeError, ValueError) as e:
        raise ReportError(f"{folder}: cannot draw the sweep's heat maps ({type(e).__name__}: {e})") from None
    return out
