"""`python -m benchmarks` (or `make bench`): every benchmark in turn, at settings that finish in minutes.

Each one also runs alone, with more options: `python -m benchmarks.<name> --help`. `benchmarks.reference`
(the reference C++ DESPOT on our start states) needs a checkout of it, so it runs only alone.
"""

import sys

from . import despot, distributed, evaluation, planner, sensing, sweep

RUNS = [
    ("sensing with occlusion per tick", sensing.main, []),
    ("DESPOT on RockSample(7,8), 1 s per step", despot.main,
     ["--problem", "rocksample", "--size", "7", "--rocks", "8", "--runs", "5", "--seconds", "1"]),
    ("DESPOT on Tag, 1 s per step", despot.main, ["--problem", "tag", "--runs", "5", "--seconds", "1"]),
    ("DESPOT on LaserTag, 1 s per step", despot.main, ["--problem", "lasertag", "--runs", "5", "--seconds", "1"]),
    ("CPoD planner per decision", planner.main, ["--seeds", "2"]),
    ("distributed lockstep", distributed.main, []),
    ("evaluation wall time", evaluation.main, []),
    ("sweep: local pool and Dask LocalCluster", sweep.main, ["--trials", "2"]),
]

if __name__ == "__main__":
    for title, fn, args in RUNS:
        print(f"== {title}", flush=True)
        fn(args)
    sys.exit(0)
