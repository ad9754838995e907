"""Tiger (Kaelbling, Littman, Cassandra 1998), as in the reference DESPOT example.

A tiger hides behind the left or the right door (state 0 / 1, equally likely).
Actions: 0 = open left, 1 = open right, 2 = listen.  Listening costs -1 and
reports the tiger's side correctly with probability 0.85.  Opening the door
without the tiger earns +10, opening the tiger's door -100; either way the
problem resets (the tiger is placed again uniformly) and the observation after
an opening carries no information (key 2).  Never terminal; discount 0.95.

State rows: ``(N, 1)`` int64, column 0 = tiger side.
Observation keys: 0 = hear left, 1 = hear right, 2 = none (after opening).
"""

from __future__ import annotations

import numpy as np

from ..model import BatchPOMDP, StepResult

OPEN_LEFT, OPEN_RIGHT, LISTEN = 0, 1, 2
HEAR_LEFT, HEAR_RIGHT, NO_OBS = 0, 1, 2


class Tiger(BatchPOMDP):
    """The classic Tiger problem; see the module docstring."""

    def __init__(self, accuracy: float = 0.85, discount: float = 0.95) -> None:
        self.num_actions = 3
        self.discount = discount
        self.state_dim = 1
        self.state_dtype = np.int64
        self.accuracy = accuracy  # P(hear the true side | listen)
        self.listen_reward = -1.0
        self.open_safe_reward = 10.0
        self.open_tiger_reward = -100.0
        self._fresh_count_value = self._count_policy_value()

    def step(self, states, action, random_numbers):
        """Listen: observation from the uniform; open: reward, reset from the uniform."""
        side = states[:, 0]
        n = len(side)
        if action == LISTEN:
            heard = np.where(random_numbers <= self.accuracy, side, 1 - side)
            return StepResult(states.copy(), np.full(n, self.listen_reward), heard.astype(np.int64),
                              np.zeros(n, dtype=bool))
        rewards = np.where(side != action, self.open_safe_reward, self.open_tiger_reward)
        new_side = (random_numbers > 0.5).astype(np.int64)  # reset uniformly
        return StepResult(new_side[:, None], rewards, np.full(n, NO_OBS, dtype=np.int64),
                          np.zeros(n, dtype=bool))

    def observation_likelihood(self, next_states, action, obs_key):
        """0.85 / 0.15 for listening, 1 for the empty observation after opening."""
        side = next_states[:, 0]
        if action != LISTEN:
            return np.full(len(side), 1.0 if obs_key == NO_OBS else 0.0)
        if obs_key not in (HEAR_LEFT, HEAR_RIGHT):
            return np.zeros(len(side))
        return np.where(side == obs_key, self.accuracy, 1.0 - self.accuracy)

    def upper_bound(self, states):
        """Fully observable value: open the safe door every step, 10 / (1 - gamma)."""
        return np.full(len(states), self.open_safe_reward / (1.0 - self.discount))

    def lower_bound(self, states):
        """Value of the reference's ``OptimalTigerPolicy`` started afresh from this node.

        The policy listens until the net count of reports since the last
        opening reaches +-2, then opens the other door.  It uses only
        observations made from the node on, so its value is a valid lower
        bound from any belief; it is the same for both tiger sides.
        """
        n = len(states)
        return np.full(n, self._fresh_count_value), np.full(n, LISTEN, dtype=np.int64)

    def _count_policy_value(self) -> float:
        """Exact value of the count policy from a net count of 0 (a 10-state Markov chain)."""
        g, acc = self.discount, self.accuracy
        counts = (-2, -1, 0, 1, 2)
        index = {(s, c): i for i, (s, c) in enumerate((s, c) for s in (0, 1) for c in counts)}
        p = np.zeros((10, 10))
        r = np.zeros(10)
        for (side, c), i in index.items():
            if abs(c) < 2:  # listen: the count moves towards the true side w.p. accuracy
                toward = 1 if side == 0 else -1
                r[i] = self.listen_reward
                p[i, index[(side, c + toward)]] += acc
                p[i, index[(side, c - toward)]] += 1.0 - acc
            else:  # open the door opposite to the reported side, then reset
                door = OPEN_RIGHT if c == 2 else OPEN_LEFT
                r[i] = self.open_safe_reward if side != door else self.open_tiger_reward
                p[i, index[(0, 0)]] += 0.5
                p[i, index[(1, 0)]] += 0.5
        value = np.linalg.solve(np.eye(10) - g * p, r)
        return float(value[index[(0, 0)]])

    def default_action(self, states, groups, weights):
        """Blind rollout policy (not used while :meth:`lower_bound` is direct): listen."""
        return np.full(len(states), LISTEN, dtype=np.int64)

    def tail_value(self, states):
        """Listening forever is the best worst case."""
        return np.full(len(states), self.listen_reward / (1.0 - self.discount))

    def initial_belief(self, rng):
        """Exact support: both sides with weight 1/2."""
        return np.array([[0], [1]], dtype=np.int64), np.array([0.5, 0.5])

    def sample_initial_state(self, rng):
        """Tiger side uniformly at random."""
        return np.array([rng.integers(2)], dtype=np.int64)
