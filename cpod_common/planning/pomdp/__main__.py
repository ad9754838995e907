"""`python -m cpod_common.planning.pomdp`: compile the solver's kernels and the benchmark problems' now, into numba's cache
(``make venv`` does), so that no search and no timed benchmark step pays for a first compile."""

import numpy as np

from . import tree_kernels
from .belief import ParticleBelief
from .despot import Despot, DespotConfig
from .problems import LaserTag, RockSample, Tag

tree_kernels.warm_up()
for model in (RockSample(4, 4), Tag(), LaserTag()):
    belief = ParticleBelief.from_model(model, np.random.default_rng(0))
    Despot(model, DespotConfig(num_scenarios=8, search_depth=5, max_trials=3)).search(belief)
