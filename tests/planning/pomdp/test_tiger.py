"""Tiger: DESPOT listens from a uniform belief and opens the safe door after two consistent reports.

At a net count of two the true margin is small (Q(open right) = 25.08 vs
Q(listen) = 24.38 by belief-space value iteration), so a scenario sample can
flip the choice; we require a clear majority over independent seeds.
"""

import numpy as np

from cpod_common.planning.pomdp.belief import ParticleBelief
from cpod_common.planning.pomdp.despot import Despot, DespotConfig
from cpod_common.planning.pomdp.problems.tiger import HEAR_LEFT, LISTEN, OPEN_RIGHT, Tiger

SEEDS = range(5)


def plans(belief: ParticleBelief, trials: int = 60) -> list[int]:
    config = lambda seed: DespotConfig(num_scenarios=1000, max_trials=trials, seed=seed)  # noqa: E731
    return [Despot(belief.model, config(seed)).search(belief).action for seed in SEEDS]


def test_listens_from_uniform_belief():
    belief = ParticleBelief.from_model(Tiger(), np.random.default_rng(0))
    assert plans(belief) == [LISTEN] * len(SEEDS)


def test_opens_right_after_two_hear_left():
    rng = np.random.default_rng(0)
    belief = ParticleBelief.from_model(Tiger(), rng)
    belief.update(LISTEN, HEAR_LEFT, rng)
    assert plans(belief) == [LISTEN] * len(SEEDS)  # one report (p = 0.85) is not enough
    belief.update(LISTEN, HEAR_LEFT, rng)
    p_left = belief.weights[belief.states[:, 0] == 0].sum()
    assert abs(p_left - 0.85**2 / (0.85**2 + 0.15**2)) < 1e-9
    assert plans(belief).count(OPEN_RIGHT) >= len(SEEDS) - 1
