"""Benchmark of ``sensing.sense`` (visibility + noise) per tick, every vehicle an observer.

Layout: a Manhattan grid of two-lane streets (100 m pitch, 12 m wide) with four buildings per block, and
vehicles on the lanes at about three per 50 m of street. Run: ``python -m benchmarks.sensing``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cpod_common.world.sensing import Fleet, Occluders, SensorConfig, sense

PITCH_M = 100.0  # street centreline spacing [m]
STREET_HALF_WIDTH_M = 6.0  # half the carriageway [m]
SETBACK_M = 3.0  # sidewalk between kerb and facade [m]
ALLEY_M = 6.0  # gap between the buildings of one block [m]
LANE_OFFSET_M = 1.75  # lane centre from the street centreline [m]
DENSITY_PER_M = 3.0 / 50.0  # vehicles per metre of street
SLOT_M = 8.0  # spacing of candidate vehicle positions along a lane [m]


def city_layout(n_vehicles: int, rng: np.random.Generator) -> tuple[Fleet, Occluders]:
    """A square street grid just big enough for ``n_vehicles`` at the target density."""
    n_streets = 2
    while 2 * n_streets * (n_streets - 1) * PITCH_M * DENSITY_PER_M < n_vehicles:
        n_streets += 1
    extent = (n_streets - 1) * PITCH_M

    # buildings: each block split into 2 x 2 footprints separated by alleys
    polygons = []
    lo = STREET_HALF_WIDTH_M + SETBACK_M
    inner = PITCH_M - 2 * lo
    side = (inner - ALLEY_M) / 2
    for bx in range(n_streets - 1):
        for by in range(n_streets - 1):
            for qx in range(2):
                for qy in range(2):
                    x0 = bx * PITCH_M + lo + qx * (side + ALLEY_M)
                    y0 = by * PITCH_M + lo + qy * (side + ALLEY_M)
                    polygons.append(np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]]))

    # candidate slots on both lanes of every street, away from the junctions
    slots = []
    along = np.arange(SLOT_M, extent - SLOT_M / 2, SLOT_M)
    along = along[np.abs((along + PITCH_M / 2) % PITCH_M - PITCH_M / 2) > 10.0]
    for k in range(n_streets):
        c = k * PITCH_M
        for sign in (+1, -1):
            # east/west-bound on horizontal street y = c, north/south-bound on vertical street x = c
            slots += [(s, c - sign * LANE_OFFSET_M, 0.0 if sign > 0 else np.pi) for s in along]
            slots += [(c + sign * LANE_OFFSET_M, s, np.pi / 2 if sign > 0 else -np.pi / 2) for s in along]
    slots = np.array(slots)
    pick = rng.choice(len(slots), size=n_vehicles, replace=False)
    chosen = slots[np.sort(pick)]
    jitter = rng.uniform(-1.5, 1.5, size=n_vehicles)  # along the lane [m]
    heading = chosen[:, 2]
    x = chosen[:, 0] + jitter * np.cos(heading)
    y = chosen[:, 1] + jitter * np.sin(heading)
    is_truck = rng.random(n_vehicles) < 0.1
    fleet = Fleet(
        ids=tuple(f"v{k:03d}" for k in range(n_vehicles)),
        x=x,
        y=y,
        heading=heading,
        speed=rng.uniform(5.0, 14.0, n_vehicles),
        length=np.where(is_truck, 10.0, 4.6),
        width=np.where(is_truck, 2.5, 1.9),
    )
    return fleet, Occluders.from_polygons(polygons)


def bench(n_vehicles: int, ticks: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    fleet, occluders = city_layout(n_vehicles, rng)
    sensor = SensorConfig()
    noise_rng = np.random.default_rng(seed + 1)
    sense(fleet, occluders, sensor, noise_rng)  # warm-up
    times, candidates, detections = [], [], []
    for _ in range(ticks):
        t0 = time.perf_counter()
        batch = sense(fleet, occluders, sensor, noise_rng)
        times.append(time.perf_counter() - t0)
        candidates.append(batch.n_candidates)
        detections.append(len(batch.target))
    ms = np.array(times) * 1e3
    return {
        "n": n_vehicles,
        "edges": len(occluders),
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "candidates": float(np.mean(candidates)),
        "detections": float(np.mean(detections)),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 200])
    args = ap.parse_args(argv)
    print(f"{'vehicles':>8} {'edges':>6} {'median ms':>10} {'p90 ms':>8} {'cand. pairs':>12} {'seen pairs':>11}")
    for n in args.sizes:
        r = bench(n, args.ticks)
        print(
            f"{r['n']:>8d} {r['edges']:>6d} {r['median_ms']:>10.2f} {r['p90_ms']:>8.2f}"
            f" {r['candidates']:>12.0f} {r['detections']:>11.0f}"
        )


if __name__ == "__main__":
    main()
