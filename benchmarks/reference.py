"""The reference C++ DESPOT (AdaCompNUS/despot) on our start states: ``python -m benchmarks.reference``.

``benchmarks.despot`` compares our trials per search CPU-second with the reference's; this measures the
reference on the same games. A checkout of the reference is patched with a hook
(``reference_start_states.h``) that makes RockSample, Tag and LaserTag start from the lines of a start-state
file, built Release with its own cmake, and run one process a game (its RockSample rate falls over the life
of a process), 1 s a step, K = 500, D = 90, at most 90 steps, with its default bounds and lambda:

    python -m benchmarks.reference patch ~/despot          # hook + Release build of the three examples
    python -m benchmarks.despot --problem tag --write-start-states tag.txt --runs 50
    python -m benchmarks.reference run ~/despot --problem tag --start-states tag.txt --games 3
    python -m benchmarks.reference rate LOG...             # the figures of logs of the reference's -v 3

The figure is the reference's own: all "Trials: no." over all trial-loop CPU seconds ("Time (CPU s) ...
total", clock() around Trial and Backup) of its -v 3 search statistics.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import start_states
from .despot import make_model, problem_name

HOOK = Path(__file__).with_name("reference_start_states.h")
HOOK_CALL = "\tstd::vector<int> cpod_start;\n\tif (CpodNextStart(cpod_start))\n"
# file, the line after which the include goes, the function's first line, and the hook's return statement
PATCHES = (
    ("examples/cpp_models/rock_sample/src/base/base_rock_sample.cpp", '#include "base_rock_sample.h"\n',
     "State* BaseRockSample::CreateStartState(string type) const {\n",
     "\t\treturn new RockSampleState((1 << num_rocks_) * CoordToIndex(Coord(cpod_start[0], cpod_start[1]))\n"
     "\t\t\t+ cpod_start[2]);\n"),
    ("examples/cpp_models/tag/src/base/base_tag.cpp", '#include "base_tag.h"\n',
     "State* BaseTag::CreateStartState(string type) const {\n",
     "\t\treturn new TagState(*states_[RobOppIndicesToStateIndex(floor_.GetIndex(Coord(cpod_start[0], "
     "cpod_start[1])),\n\t\t\tfloor_.GetIndex(Coord(cpod_start[2], cpod_start[3])))]);\n"),
)
TARGETS = ("despot_rock_sample", "despot_tag", "despot_laser_tag")
SETTINGS = ["-n", "500", "-d", "90", "-s", "90", "-r", "0", "-v", "3"]

_TRIALS = re.compile(r"Trials: no\. / max length = (\d+)")
_SECONDS = re.compile(r"path / expansion / backup / total = [^\n]*/ ([0-9.eE+-]+)\s*$", re.M)
_RETURN = re.compile(r"Total discounted reward = ([0-9.eE+-]+)")


class ReferenceError(RuntimeError):
    """A reference checkout, build or log that is not what this tool expects."""


@dataclass
class Figures:
    """What one or more -v 3 logs of the reference say."""

    steps: int
    trials: int
    trial_cpu_s: float
    returns: list[float]

    @property
    def trials_per_cpu_second(self) -> float:
        return self.trials / self.trial_cpu_s if self.trial_cpu_s > 0 else float("nan")

    def __add__(self, other: Figures) -> Figures:
        return Figures(self.steps + other.steps, self.trials + other.trials, self.trial_cpu_s + other.trial_cpu_s,
                       self.returns + other.returns)


def parse_log(text: str, name: str = "log") -> Figures:
    """The search statistics and game returns of one log; ``ReferenceError`` when it has none (not -v 3?)."""
    trials = [int(m) for m in _TRIALS.findall(text)]
    seconds = [float(m) for m in _SECONDS.findall(text)]
    if not trials:
        raise ReferenceError(f"{name}: no 'Trials: no.' lines: was the reference run with -v 3?")
    if len(trials) != len(seconds):
        raise ReferenceError(f"{name}: {len(trials)} 'Trials' lines but {len(seconds)} 'Time (CPU s)' lines")
    return Figures(len(trials), sum(trials), sum(seconds), [float(m) for m in _RETURN.findall(text)])


def patch(checkout: Path) -> list[Path]:
    """Copy the hook into ``checkout/include`` and call it from the start-state functions (idempotent)."""
    if not (checkout / "include" / "despot").is_dir():
        raise ReferenceError(f"{checkout}: not a checkout of AdaCompNUS/despot (no include/despot)")
    shutil.copyfile(HOOK, checkout / "include" / "cpod_start_states.h")
    changed = []
    for rel, include_after, function, ret in PATCHES:
        path = checkout / rel
        if not path.is_file():
            raise ReferenceError(f"{path}: missing: not the reference's layout")
        text = path.read_text()
        if "CpodNextStart" in text:
            continue
        for anchor in (include_after, function):
            if text.count(anchor) != 1:
                raise ReferenceError(f"{path}: expected the line {anchor.strip()!r} once, found it "
                                     f"{text.count(anchor)} times")
        text = text.replace(include_after, include_after + "#include <cpod_start_states.h>\n")
        text = text.replace(function, function + HOOK_CALL + ret)
        path.write_text(text)
        changed.append(path)
    return changed


def build(checkout: Path, jobs: int = 2) -> Path:
    """Release build of the three examples with the reference's own cmake; returns the build folder."""
    out = checkout / "build"
    for cmd in (["cmake", "-S", str(checkout), "-B", str(out), "-DCMAKE_BUILD_TYPE=Release",
                 "-DDESPOT_BUILD_POMDPX=OFF"],
                ["cmake", "--build", str(out), "--target", *TARGETS, "-j", str(jobs)]):
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise ReferenceError(f"{' '.join(cmd)} failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return out


def command(build_dir: Path, problem: str, size: int, rocks: int) -> list[str]:
    """The reference's program and problem arguments."""
    examples = build_dir / "examples" / "cpp_models"
    if problem == "rocksample":
        return [str(examples / "rock_sample" / "despot_rock_sample"), "--size", str(size), "--number", str(rocks)]
    return [str(examples / "tag" / ("despot_tag" if problem == "tag" else "despot_laser_tag"))]


def game_lines(path: Path) -> tuple[list[str], list[str]]:
    """The comment header and the state lines of a start-state file."""
    lines = path.read_text().splitlines()
    return [ln for ln in lines if ln.startswith("#")], [ln for ln in lines if ln.strip() and not ln.startswith("#")]


def run(args: argparse.Namespace) -> int:
    checkout = Path(args.checkout)
    model, _ = make_model(argparse.Namespace(**vars(args), tag_rollout_cut=None))
    start_states.read(args.start_states, problem_name(args), model)  # refuses another problem's file, a bad line
    header, games = game_lines(Path(args.start_states))
    games = games[:args.games] if args.games else games
    prog = command(checkout / "build", args.problem, args.size, args.rocks)
    if not Path(prog[0]).is_file():
        raise ReferenceError(f"{prog[0]}: not built: run `python -m benchmarks.reference patch {checkout}`")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    total = Figures(0, 0, 0.0, [])
    for i, line in enumerate(games):
        one = out / f"game{i:03d}.txt"
        one.write_text("\n".join(header + [line]) + "\n")
        log = out / f"game{i:03d}.log"
        with log.open("w") as f:
            done = subprocess.run(prog + SETTINGS + ["-t", f"{args.seconds:g}", "--runs", "1"], stdout=f,
                                  stderr=subprocess.STDOUT, env={**os.environ, "CPOD_START_STATES": str(one)})
        if done.returncode != 0:
            raise ReferenceError(f"{log}: the reference exited with {done.returncode}")
        fig = parse_log(log.read_text(), str(log))
        total = total + fig
        print(f"  game {i:3d}: discounted {fig.returns[0] if fig.returns else float('nan'):8.3f}  steps "
              f"{fig.steps:3d}  trials per search CPU-s {fig.trials_per_cpu_second:7.1f}", flush=True)
    report(total, f"reference on {args.problem}, {len(games)} games of {args.start_states}")
    return 0


def report(fig: Figures, what: str) -> None:
    r = np.array(fig.returns, dtype=float)
    sem = r.std(ddof=1) / np.sqrt(len(r)) if len(r) > 1 else float("nan")
    print(f"{what}: {fig.steps} steps, {fig.trials} trials in {fig.trial_cpu_s:.2f} trial-loop CPU s: "
          f"{fig.trials_per_cpu_second:.1f} trials per search CPU-second; discounted return "
          f"{r.mean() if len(r) else float('nan'):.2f} +- {sem:.2f} (s.e., {len(r)} games)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.reference", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="verb", required=True)
    pa = sub.add_parser("patch", help="add the start-state hook to a checkout and build it (Release)")
    pa.add_argument("checkout")
    ru = sub.add_parser("run", help="play the games of a start-state file, one process each")
    ru.add_argument("checkout")
    ru.add_argument("--problem", choices=("rocksample", "tag", "lasertag"), required=True)
    ru.add_argument("--size", type=int, default=7)
    ru.add_argument("--rocks", type=int, default=8)
    ru.add_argument("--start-states", required=True, metavar="FILE")
    ru.add_argument("--games", type=int, default=0, help="the first N games of the file (default all)")
    ru.add_argument("--seconds", type=float, default=1.0, help="the reference's -t")
    ru.add_argument("--out", default="runs/reference", help="folder for the games' files and logs")
    ra = sub.add_parser("rate", help="the figures of reference -v 3 logs")
    ra.add_argument("logs", nargs="+")
    args = p.parse_args(argv)
    try:
        if args.verb == "patch":
            for path in patch(Path(args.checkout)):
                print(f"patched {path}")
            print(f"built {build(Path(args.checkout))}")
        elif args.verb == "run":
            return run(args)
        else:
            total = Figures(0, 0, 0.0, [])
            for log in args.logs:
                total = total + parse_log(Path(log).read_text(), log)
            report(total, f"{len(args.logs)} logs")
    except (ReferenceError, OSError, ValueError) as e:
        print(f"benchmarks.reference: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
