"""Motion models (paper section 5): the stochastic model.

``KeyframeMotion(s) --learn--> StochasticModel --generate(seed)--> key frames``

>>> import numpy as np
>>> from mscript.models import learn, generate
>>> a, b = np.zeros(3), np.full(3, 2.0)
>>> model = learn([(np.arange(4.0), np.array([a, b, a, b]))], vigilance=0.5, gamma=0.5)
>>> model.k, model.transitions.tolist()
(2, [[0.0, 1.0], [1.0, 0.0]])
>>> times, postures, ids = generate(model, 3.0, seed=1)
>>> times.tolist(), ids.tolist()
([0.0, 1.0, 2.0, 3.0], [0, 1, 0, 1])
"""

from mscript.models.gaussian_art import Clusters, GaussianART
from mscript.models.stochastic import (DEAD_END_POLICIES, DEFAULT_GAMMA, DEFAULT_MAX_VERBATIM, DEFAULT_VIGILANCE,
                                       Generated, merge_repeats, verbatim_run,
                                       StochasticModel, generate, generate_motion, learn, resolve_seed)

__all__ = ["GaussianART", "Clusters", "StochasticModel", "Generated", "learn", "generate", "generate_motion",
           "resolve_seed", "merge_repeats", "verbatim_run", "DEFAULT_VIGILANCE", "DEFAULT_GAMMA",
           "DEFAULT_MAX_VERBATIM", "DEAD_END_POLICIES"]
