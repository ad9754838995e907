"""Closed-loop DESPOT benchmark on Tiger, RockSample(n, k) and Tag.

Each run draws a true start state from a seeded generator, then for at most
``--steps`` real steps (the reference evaluator's ``sim_len`` = 90): search,
execute the action in the simulated world, update the particle belief with
the observation.  Prints the mean total discounted reward +- standard error
over runs, the mean wall time per step, the mean trials per step and trials
per second of search time.

    python -m benchmarks.despot --problem rocksample --size 7 --rocks 8 --runs 50 --seconds 1
    python -m benchmarks.despot --problem tag --runs 20 --trials 200
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from cpod_common.pomdp.belief import ParticleBelief
from cpod_common.pomdp.despot import Despot, DespotConfig
from cpod_common.pomdp.model import BatchPOMDP

REFERENCE_TRIALS_PER_SECOND = {"rocksample": 304 / 1.0, "tag": 191 / 1.0}  # C++ DESPOT, 1 s CPU per step


def make_model(args: argparse.Namespace) -> tuple[BatchPOMDP, float]:
    """Model and its reference pruning constant lambda."""
    if args.problem == "tiger":
        from cpod_common.pomdp.problems.tiger import Tiger

        return Tiger(), 0.0
    if args.problem == "rocksample":
        from cpod_common.pomdp.problems.rocksample import RockSample

        return RockSample(args.size, args.rocks), 0.0
    from cpod_common.pomdp.problems.tag import TAG_PRUNING_CONSTANT, Tag

    return Tag(), TAG_PRUNING_CONSTANT


def run_episode(model: BatchPOMDP, config: DespotConfig, seed: int, max_steps: int) -> dict:
    """One simulated episode; returns discounted / undiscounted return, steps, trials, times."""
    world_rng = np.random.default_rng([seed, 0])  # true state and world noise
    belief_rng = np.random.default_rng([seed, 1])  # belief update draws
    state = model.sample_initial_state(world_rng)[None, :]
    belief = ParticleBelief.from_model(model, belief_rng)
    solver = Despot(model, DespotConfig(**{**config.__dict__, "seed": seed}))
    discounted = undiscounted = 0.0
    trials = 0
    search_time = step_time = 0.0
    steps = 0
    for t in range(max_steps):
        t0 = time.perf_counter()
        result = solver.search(belief)
        nxt, reward, obs, terminal = model.step(state, result.action, world_rng.random(1))
        discounted += model.discount**t * float(reward[0])
        undiscounted += float(reward[0])
        steps += 1
        trials += result.trials
        search_time += result.wall_time
        if terminal[0]:
            step_time += time.perf_counter() - t0
            break
        state = nxt
        belief.update(result.action, int(obs[0]), belief_rng)
        step_time += time.perf_counter() - t0
    return dict(discounted=discounted, undiscounted=undiscounted, steps=steps, trials=trials,
                search_time=search_time, step_time=step_time, recoveries=belief.num_recoveries)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.despot", description=__doc__.splitlines()[0])
    parser.add_argument("--problem", choices=("tiger", "rocksample", "tag"), default="rocksample")
    parser.add_argument("--size", type=int, default=7, help="RockSample grid size n")
    parser.add_argument("--rocks", type=int, default=8, help="RockSample number of rocks k")
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=1.0, help="wall-time budget per step")
    parser.add_argument("--trials", type=int, default=None, help="trial budget per step (deterministic)")
    parser.add_argument("--steps", type=int, default=90, help="maximum real steps per run")
    parser.add_argument("--scenarios", type=int, default=500, help="K")
    parser.add_argument("--depth", type=int, default=90, help="D")
    parser.add_argument("--lam", type=float, default=None, help="pruning constant (default: reference's)")
    parser.add_argument("--seed", type=int, default=0, help="seed of run 0; run i uses seed + i")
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
    ]
    for ok, message in checks:
        if not ok:
            parser.error(message)
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    model, reference_lambda = make_model(args)
    config = DespotConfig(
        num_scenarios=args.scenarios, search_depth=args.depth, time_per_move=args.seconds,
        max_trials=args.trials, pruning_constant=reference_lambda if args.lam is None else args.lam,
    )
    name = args.problem if args.problem != "rocksample" else f"rocksample({args.size},{args.rocks})"
    budget = f"{args.trials} trials" if args.trials is not None else f"{args.seconds:g} s"
    print(f"DESPOT on {name}: {args.runs} runs, {budget} per step, K={config.num_scenarios}, "
          f"D={config.search_depth}, lambda={config.pruning_constant:g}", flush=True)
    results = []
    for i in range(args.runs):
        r = run_episode(model, config, args.seed + i, args.steps)
        results.append(r)
        if args.verbose:
            print(f"  run {i:3d}: discounted {r['discounted']:8.3f}  steps {r['steps']:3d}  "
                  f"trials/step {r['trials'] / r['steps']:7.1f}  recoveries {r['recoveries']}", flush=True)
    disc = np.array([r["discounted"] for r in results])
    steps = sum(r["steps"] for r in results)
    trials = sum(r["trials"] for r in results)
    search = sum(r["search_time"] for r in results)
    wall = sum(r["step_time"] for r in results)
    sem = disc.std(ddof=1) / np.sqrt(len(disc)) if len(disc) > 1 else float("nan")
    tps = trials / search if search > 0 else float("nan")
    print(f"discounted reward: {disc.mean():.2f} +- {sem:.2f} (s.e.)")
    print(f"undiscounted reward: {np.mean([r['undiscounted'] for r in results]):.2f}")
    print(f"wall time per step: {wall / steps:.3f} s   steps per run: {steps / len(results):.1f}")
    print(f"trials per step: {trials / steps:.1f}   trials per second: {tps:.1f}")
    if args.problem in REFERENCE_TRIALS_PER_SECOND:
        print(f"trials/s ratio to reference C++ ({REFERENCE_TRIALS_PER_SECOND[args.problem]:.0f}/s): "
              f"{tps / REFERENCE_TRIALS_PER_SECOND[args.problem]:.2f}")
    print(f"belief recoveries: {sum(r['recoveries'] for r in results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
