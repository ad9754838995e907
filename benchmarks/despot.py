"""Closed-loop DESPOT benchmark on Tiger, RockSample(n, k), Tag and LaserTag, beside the reference C++ figures.

Each run plays one game from its start state for at most ``--steps`` real steps (the reference evaluator's
``sim_len`` = 90): search, execute the action in the simulated world, update the particle belief with the
observation. Prints the mean total discounted reward +- its standard error over runs, and the speed:

* trials per search CPU-second: all trials over the CPU seconds (``time.process_time``) of the trial
  loops, the figure the reference reports (its search statistics count ``clock()`` around ``Trial`` and
  ``Backup`` only), beside the reference's and the ratio;
* the same per CPU-second of the whole search (scenario sampling and the root's bounds included) and per
  wall second of search, and the wall time per step.

The budget is, as the reference's, CPU time of the trial loop (``--clock trial_cpu``; ``--clock wall``
counts wall time from the start of the search, sampling included, as the CPoD planner does).

Start states: ``--write-start-states FILE`` writes ``--runs`` start states drawn from ``--seed`` (run ``i``
from seed ``seed + i``) and exits; ``--start-states FILE`` plays the file's games, one run each, so that
another solver (the reference, patched to read the file) plays the same ones. See ``benchmarks.start_states``.

    python -m benchmarks.despot --problem rocksample --size 7 --rocks 8 --write-start-states rs78.txt --runs 50
    python -m benchmarks.despot --problem rocksample --size 7 --rocks 8 --start-states rs78.txt
    python -m benchmarks.despot --problem tag --tag-rollout-cut 15 --runs 20 --trials 200
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from cpod_common.planning.pomdp.belief import ParticleBelief
from cpod_common.planning.pomdp.despot import Despot, DespotConfig
from cpod_common.planning.pomdp.model import BatchPOMDP

from . import start_states

# Trials per search CPU-second of the reference C++ DESPOT (AdaCompNUS/despot), measured beside this benchmark
# on one idle machine of this 2-core kind (2026-12-22), one run at a time: built Release with its own cmake
# (g++ 12), K = 500, D = 90, gamma = 0.95, xi = 0.95, 1 s a step, 90 steps at most, its default bounds and
# lambda (0.01 on Tag and LaserTag), on the first 3 games of our 50-game lists (`python -m benchmarks.reference`
# patches it to read them). Its -v 3 search statistics give, per step, "Trials: no." and the CPU seconds of its
# trial loop ("Time (CPU s) ... total": clock() around Trial and Backup); the figure is all trials over all
# those seconds, the better of two layouts: the 3 games in one process, or one process a game (its RockSample
# rate falls over the life of a process: 259 against 398 on RS(7,8)). Its rate also falls within a game
# (RS(7,8): 560-710 trials at a game's first step, 80-250 late in it), so a first step's figure overstates it.
# The constants before these (704, 497, 214, 2,400: an earlier session, another machine of this kind, their
# games not recorded) were higher on RockSample and LaserTag; 704 is what a first step of RS(7,8) gives here.
REFERENCE_TRIALS_PER_CPU_SECOND = {"rocksample(7,8)": 398.0, "rocksample(11,11)": 216.0, "tag": 215.0,
                                   "lasertag": 1336.0}


def make_model(args: argparse.Namespace) -> tuple[BatchPOMDP, float]:
    """Model and its reference pruning constant lambda."""
    if args.problem == "tiger":
        from cpod_common.planning.pomdp.problems.tiger import Tiger

        return Tiger(), 0.0
    if args.problem == "rocksample":
        from cpod_common.planning.pomdp.problems.rocksample import RockSample

        return RockSample(args.size, args.rocks), 0.0
    if args.problem == "lasertag":
        from cpod_common.planning.pomdp.problems.laser_tag import LASER_TAG_PRUNING_CONSTANT, LaserTag

        return LaserTag(), LASER_TAG_PRUNING_CONSTANT
    from cpod_common.planning.pomdp.problems.tag import TAG_PRUNING_CONSTANT, Tag

    return Tag(rollout_cut=args.tag_rollout_cut), TAG_PRUNING_CONSTANT


def problem_name(args: argparse.Namespace) -> str:
    return args.problem if args.problem != "rocksample" else f"rocksample({args.size},{args.rocks})"


def run_episode(model: BatchPOMDP, config: DespotConfig, seed: int, max_steps: int,
                start: np.ndarray | None = None) -> dict:
    """One simulated episode from ``start`` (default: drawn from ``seed``); returns discounted / undiscounted
    return, steps, trials, and the search's wall, CPU and trial-loop CPU seconds and the steps' wall seconds."""
    world_rng = np.random.default_rng([seed, 0])  # true state and world noise
    belief_rng = np.random.default_rng([seed, 1])  # belief update draws
    drawn = model.sample_initial_state(world_rng)
    state = (drawn if start is None else np.asarray(start))[None, :]
    belief = ParticleBelief.from_model(model, belief_rng)  # the reference's InitialBelief
    solver = Despot(model, DespotConfig(**{**config.__dict__, "seed": seed}))
    discounted = undiscounted = 0.0
    trials = steps = 0
    search_time = search_cpu = trial_cpu = step_time = 0.0
    for t in range(max_steps):
        t0 = time.perf_counter()
        result = solver.search(belief)
        nxt, reward, obs, terminal = model.step(state, result.action, world_rng.random(1))
        discounted += model.discount**t * float(reward[0])
        undiscounted += float(reward[0])
        steps += 1
        trials += result.trials
        search_time += result.wall_time
        search_cpu += result.cpu_time
        trial_cpu += result.extra["trial_cpu_seconds"]
        if terminal[0]:
            step_time += time.perf_counter() - t0
            break
        state = nxt
        belief.update(result.action, int(obs[0]), belief_rng)
        step_time += time.perf_counter() - t0
    return dict(discounted=discounted, undiscounted=undiscounted, steps=steps, trials=trials,
                search_time=search_time, search_cpu=search_cpu, trial_cpu=trial_cpu, step_time=step_time,
                recoveries=belief.num_recoveries)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.despot", description=__doc__.splitlines()[0])
    parser.add_argument("--problem", choices=("tiger", "rocksample", "tag", "lasertag"), default="rocksample")
    parser.add_argument("--size", type=int, default=7, help="RockSample grid size n")
    parser.add_argument("--rocks", type=int, default=8, help="RockSample number of rocks k")
    parser.add_argument("--runs", type=int, default=50, help="runs (with --start-states: the file's games)")
    parser.add_argument("--seconds", type=float, default=1.0, help="time budget per step, on --clock")
    parser.add_argument("--clock", choices=("trial_cpu", "wall"), default="trial_cpu",
                        help="what the budget counts: CPU time of the trial loop (the reference's) or wall time")
    parser.add_argument("--trials", type=int, default=None, help="trial budget per step (deterministic)")
    parser.add_argument("--steps", type=int, default=90, help="maximum real steps per run")
    parser.add_argument("--scenarios", type=int, default=500, help="K")
    parser.add_argument("--depth", type=int, default=90, help="D")
    parser.add_argument("--lam", type=float, default=None, help="pruning constant (default: reference's)")
    parser.add_argument("--tag-rollout-cut", type=int, default=None,
                        help="Tag: stop rollouts after this many steps and close them with a patrol policy's value "
                             "(default: the reference's rollouts to the search depth)")
    parser.add_argument("--seed", type=int, default=0, help="seed of run 0; run i uses seed + i")
    parser.add_argument("--start-states", metavar="FILE", help="play the start states of FILE, one run each")
    parser.add_argument("--write-start-states", metavar="FILE",
                        help="write --runs start states drawn from --seed to FILE, and exit")
    parser.add_argument("-v", "--verbose", action="store_true", help="print one line per run")
    args = parser.parse_args(argv)
    checks = [
        (args.runs >= 1, "--runs must be >= 1"),
        (args.seconds > 0, "--seconds must be > 0"),
        (args.trials is None or args.trials >= 0, "--trials must be >= 0"),
        (args.steps >= 1, "--steps must be >= 1"),
        (args.scenarios >= 1, "--scenarios must be >= 1"),
        (args.depth >= 1, "--depth must be >= 1"),
        (args.problem != "rocksample" or (args.size >= 2 and 1 <= args.rocks <= min(20, args.size**2)),
         "--size must be >= 2 and 1 <= --rocks <= min(20, size^2)"),
        (args.lam is None or args.lam >= 0, "--lam must be >= 0"),
        (args.tag_rollout_cut is None or args.tag_rollout_cut >= 1, "--tag-rollout-cut must be >= 1"),
        (args.tag_rollout_cut is None or args.problem == "tag", "--tag-rollout-cut is for --problem tag"),
        (not (args.start_states and args.write_start_states),
         "--start-states and --write-start-states exclude each other"),
    ]
    for ok, message in checks:
        if not ok:
            parser.error(message)
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    model, reference_lambda = make_model(args)
    name = problem_name(args)
    if args.write_start_states:
        drawn = [model.sample_initial_state(np.random.default_rng([args.seed + i, 0])) for i in range(args.runs)]
        start_states.write(args.write_start_states, name, model, drawn)
        print(f"{args.runs} start states of {name} (seeds {args.seed}..{args.seed + args.runs - 1}) "
              f"written to {args.write_start_states}")
        return 0
    starts = start_states.read(args.start_states, name, model) if args.start_states else [None] * args.runs
    config = DespotConfig(
        num_scenarios=args.scenarios, search_depth=args.depth, time_per_move=args.seconds, budget_clock=args.clock,
        max_trials=args.trials, pruning_constant=reference_lambda if args.lam is None else args.lam,
    )
    if args.problem == "tag":
        name += " (rollouts to D)" if args.tag_rollout_cut is None else f" (rollouts cut at {args.tag_rollout_cut})"
    budget = f"{args.trials} trials" if args.trials is not None else f"{args.seconds:g} s ({args.clock})"
    source = f"start states of {args.start_states}" if args.start_states else f"start states from seeds {args.seed}+"
    print(f"DESPOT on {name}: {len(starts)} runs, {source}, {budget} per step, K={config.num_scenarios}, "
          f"D={config.search_depth}, lambda={config.pruning_constant:g}", flush=True)
    warm = ParticleBelief.from_model(model, np.random.default_rng(0))  # compile or load every kernel first
    Despot(model, DespotConfig(num_scenarios=16, max_trials=2, pruning_constant=config.pruning_constant)).search(warm)
    results = []
    for i, start in enumerate(starts):
        r = run_episode(model, config, args.seed + i, args.steps, start)
        results.append(r)
        if args.verbose:
            print(f"  run {i:3d}: discounted {r['discounted']:8.3f}  steps {r['steps']:3d}  "
                  f"trials/step {r['trials'] / r['steps']:7.1f}  trials per search CPU-s "
                  f"{r['trials'] / max(r['trial_cpu'], 1e-12):7.1f}  recoveries {r['recoveries']}", flush=True)
    report(args, results)
    return 0


def report(args: argparse.Namespace, results: list[dict]) -> None:
    disc = np.array([r["discounted"] for r in results])
    total = {key: sum(r[key] for r in results) for key in ("steps", "trials", "search_time", "search_cpu",
                                                              "trial_cpu", "step_time", "recoveries")}
    sem = disc.std(ddof=1) / np.sqrt(len(disc)) if len(disc) > 1 else float("nan")

    def per(seconds: float) -> float:
        return total["trials"] / seconds if seconds > 0 else float("nan")

    print(f"discounted reward: {disc.mean():.2f} +- {sem:.2f} (s.e.)   undiscounted: "
          f"{np.mean([r['undiscounted'] for r in results]):.2f}")
    print(f"trials per search CPU-second: {per(total['trial_cpu']):.1f} (trial loop, the reference's measure); "
          f"per CPU-second of the whole search {per(total['search_cpu']):.1f}; per wall second of search "
          f"{per(total['search_time']):.1f}")
    reference = REFERENCE_TRIALS_PER_CPU_SECOND.get(problem_name(args))
    if reference is not None and args.lam is None and args.tag_rollout_cut is None:
        print(f"reference C++ (Release): {reference:.0f} trials per search CPU-second; "
              f"ratio {per(total['trial_cpu']) / reference:.2f}")
    print(f"wall time per step: {total['step_time'] / total['steps']:.3f} s   steps per run: "
          f"{total['steps'] / len(results):.1f}   trials per step: {total['trials'] / total['steps']:.1f}")
    print(f"belief recoveries: {total['recoveries']}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
