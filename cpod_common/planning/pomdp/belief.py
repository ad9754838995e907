"""Weighted particle belief with a batched Bayes update (reference ``ParticleBelief``).

The belief holds ``(M, d)`` particle states and ``(M,)`` weights summing to 1.
After a real action and observation every particle is stepped once with a
fresh uniform, re-weighted by ``observation_likelihood`` and, if the effective
sample size drops below ``M / 2``, systematically resampled back to ``M``
equally weighted particles.

Recovery when every particle dies (all likelihoods zero, or all terminal) is
explicit and never raises:

1. ``model.recover_belief(action, obs, rng)`` if the model provides one;
2. otherwise replay the whole action/observation history from
   ``model.initial_belief`` (the reference's "initial particles consistent
   with history"), weighting by the likelihood of every recorded observation;
3. if that leaves nothing either, reset to ``model.initial_belief``.

The path taken is stored in :attr:`ParticleBelief.last_recovery`
(``None`` / ``"model"`` / ``"history"`` / ``"reset"``), counted in
:attr:`ParticleBelief.num_recoveries` and logged as a warning.
"""

from __future__ import annotations

import logging

import numpy as np

from .model import BatchPOMDP

log = logging.getLogger(__name__)


def systematic_resample(weights: np.ndarray, num: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``num`` draws by systematic (low-variance) resampling of ``weights``.

    One uniform offset in [0, 1/num), then ``num`` evenly spaced points on the
    cumulative weights (reference ``ParticleBelief::Sample``).  Each particle
    gets ``floor`` or ``ceil`` of ``num * weight`` copies.
    """
    cdf = np.cumsum(weights)
    cdf /= cdf[-1]
    points = (rng.random() + np.arange(num)) / num
    return np.minimum(np.searchsorted(cdf, points, side="left"), len(weights) - 1)


class ParticleBelief:
    """Particle belief over a :class:`BatchPOMDP`'s states.

    states: ``(M, d)`` particle array; weights: ``(M,)`` non-negative, summing
    to 1; num_particles: size kept after resampling (default ``M``).
    """

    def __init__(
        self,
        model: BatchPOMDP,
        states: np.ndarray,
        weights: np.ndarray,
        num_particles: int | None = None,
    ) -> None:
        self.model = model
        self.states = np.asarray(states)
        w = np.asarray(weights, dtype=np.float64)
        self.weights = w / w.sum()
        self.num_particles = int(num_particles or len(self.states))
        self.history: list[tuple[int, int]] = []
        self.last_recovery: str | None = None
        self.num_recoveries = 0

    @classmethod
    def from_model(cls, model: BatchPOMDP, rng: np.random.Generator, min_particles: int = 2500) -> "ParticleBelief":
        """Initial belief of ``model``, split into copies until it has at least ``min_particles``.

        Splitting by doubling follows the reference (``split`` in its
        ``ParticleBelief`` constructor) and delays particle depletion.
        """
        return cls.from_particles(model, *model.initial_belief(rng), rng, min_particles)

    @classmethod
    def from_particles(cls, model: BatchPOMDP, states: np.ndarray, weights: np.ndarray, rng: np.random.Generator,
                       min_particles: int = 2500) -> "ParticleBelief":
        """A belief of these weighted particles, split into copies as :meth:`from_model` does."""
        copies = 1
        while len(states) * copies < min_particles:
            copies *= 2
        states = np.tile(states, (copies, 1))
        weights = np.tile(weights, copies) / copies
        perm = rng.permutation(len(states))
        return cls(model, states[perm], weights[perm])

    def sample(self, num: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``num`` equally weighted particles: ``(states (num, d), weights (num,) = 1/num)``.

        Systematic resampling then a shuffle, so that scenario ``i`` is not
        correlated with the particle order.
        """
        idx = systematic_resample(self.weights, num, rng)
        rng.shuffle(idx)
        return self.states[idx], np.full(num, 1.0 / num)

    def effective_sample_size(self) -> float:
        """``1 / sum(w^2)``, between 1 and the number of particles."""
        return float(1.0 / np.dot(self.weights, self.weights))

    def update(self, action: int, obs_key: int, rng: np.random.Generator) -> None:
        """Bayes update after executing ``action`` and observing ``obs_key``.

        Steps every particle once with a fresh uniform from ``rng``, multiplies
        its weight by the observation likelihood, drops terminal and
        zero-likelihood particles, renormalises and resamples when the
        effective sample size is below half of ``num_particles``.  Never
        raises on an impossible observation (see module docstring).
        """
        self.history.append((int(action), int(obs_key)))
        self.last_recovery = None
        res = self.model.step(self.states, action, rng.random(len(self.states)))
        lik = self.model.observation_likelihood(res.next_states, action, obs_key)
        w = self.weights * np.where(res.terminal, 0.0, lik)
        keep = w > 0.0
        if not keep.any():
            self._recover(action, obs_key, rng)
            return
        self.states = res.next_states[keep]
        self.weights = w[keep] / w[keep].sum()
        if self.effective_sample_size() < self.num_particles / 2.0:
            idx = systematic_resample(self.weights, self.num_particles, rng)
            self.states = self.states[idx]
            self.weights = np.full(self.num_particles, 1.0 / self.num_particles)

    # ------------------------------------------------------------------ recovery
    def _recover(self, action: int, obs_key: int, rng: np.random.Generator) -> None:
        """Replace a dead particle set; see the module docstring for the order tried."""
        self.num_recoveries += 1
        found = self.model.recover_belief(action, obs_key, rng)
        how = "model"
        if found is None or len(found[0]) == 0 or not np.any(np.asarray(found[1]) > 0):
            found = self._replay_history(rng)
            how = "history"
        if found is None:
            found = self.model.initial_belief(rng)
            how = "reset"
        states, weights = found
        weights = np.asarray(weights, dtype=np.float64)
        idx = systematic_resample(weights, self.num_particles, rng)
        self.states = np.asarray(states)[idx]
        self.weights = np.full(self.num_particles, 1.0 / self.num_particles)
        self.last_recovery = how
        log.warning(
            "particle belief depleted after action %d, obs %d: recovered from %s (recovery #%d)",
            action, obs_key, how, self.num_recoveries,
        )

    def _replay_history(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
        """Step fresh initial particles through the recorded history; ``None`` if none survive."""
        states, weights = self.model.initial_belief(rng)
        copies = max(1, -(-self.num_particles // len(states)))
        states = np.tile(states, (copies, 1))
        log_w = np.log(np.tile(np.asarray(weights, dtype=np.float64), copies))
        for a, o in self.history:
            res = self.model.step(states, a, rng.random(len(states)))
            lik = self.model.observation_likelihood(res.next_states, a, o)
            keep = (lik > 0.0) & ~res.terminal
            if not keep.any():
                return None
            states = res.next_states[keep]
            log_w = log_w[keep] + np.log(lik[keep])
        w = np.exp(log_w - log_w.max())
        return states, w / w.sum()
