"""Batch POMDP protocol: every model method works on a whole batch of particles.

A particle is one row of an ``(N, d)`` numpy array (float64 or int64, the
model's choice; ``state_dtype`` names it).  The solver never looks inside a
row: it only slices, concatenates and passes batches back to the model.  This
keeps DESPOT generic, and it keeps the Python work per tree node constant
instead of proportional to the number of particles.

Contract shared by all methods
------------------------------
* ``N`` is the batch size; every returned array has leading length ``N`` and
  row ``i`` of the output belongs to row ``i`` of the input.
* Rewards are in the model's reward unit per step, *undiscounted*; the solver
  applies ``discount ** depth`` itself.
* Observations are int64 keys (``obs_keys``).  Two particles that produce the
  same key follow the same tree branch, so a key must encode everything the
  agent observes (quantise continuous sensors before keying them).
* Randomness comes only through ``random_numbers`` -- one uniform in [0, 1)
  per particle per step, the scenario streams of DESPOT (Ye et al., JAIR 2017,
  Sec. 3).  A model that needs more draws derives them deterministically from
  that one number (e.g. ``(u * 2) % 1`` given ``u < 0.5``) or by hashing it, so
  the same scenario always yields the same future.

A driving model (ego (s, v) plus several vehicles with route, s, v and
intention, as float columns; 6 actions) fits the same protocol: ``step`` moves
all particles with one action, ``obs_keys`` are quantised sensor readings,
``observation_likelihood`` is the sensor model used by the real belief update.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np


class StepResult(NamedTuple):
    """Outcome of stepping ``N`` particles once.

    next_states: ``(N, d)`` states after the step (for a terminal particle the
        content is unspecified and ignored).
    rewards: ``(N,)`` float64 undiscounted step rewards.
    obs_keys: ``(N,)`` int64 observation keys.
    terminal: ``(N,)`` bool, True where the episode ended with this step.
    """

    next_states: np.ndarray
    rewards: np.ndarray
    obs_keys: np.ndarray
    terminal: np.ndarray


class BatchPOMDP(ABC):
    """A POMDP whose generative model acts on batches of particles.

    Required attributes (set them in ``__init__``):

    num_actions: int -- actions are the integers ``0 .. num_actions - 1``.
    discount: float -- per-step discount factor gamma in (0, 1).
    state_dim: int -- ``d``, the width of a particle row.
    state_dtype: numpy dtype of particle rows (``np.int64`` or ``np.float64``).
    max_rollout_steps: optional, see below.
    """

    num_actions: int
    discount: float
    state_dim: int
    state_dtype: type = np.float64
    #: optional cap on rollout length (steps); the solver uses the smaller of
    #: this and ``DespotConfig.max_policy_sim_len``; ``tail_value`` closes the cut
    max_rollout_steps: int | None = None

    # ------------------------------------------------------------------ dynamics
    @abstractmethod
    def step(self, states: np.ndarray, action: int, random_numbers: np.ndarray) -> StepResult:
        """Simulate one step of all particles under the same action.

        states: ``(N, d)``; not modified in place (``next_states`` may share
            memory with it; nobody writes to either).
        action: int in ``[0, num_actions)``.
        random_numbers: ``(N,)`` float64 uniforms in [0, 1), one per particle.
        Returns a :class:`StepResult` of length ``N``.  Must be deterministic
        given its inputs.
        """

    def step_mixed(self, states: np.ndarray, actions: np.ndarray, random_numbers: np.ndarray) -> StepResult:
        """Like :meth:`step` but with one action per particle (``actions``: ``(N,)`` int).

        Used by the batched default-policy rollouts.  This generic version
        calls :meth:`step` once per distinct action; models with table-driven
        dynamics should override it with a single vectorised pass.
        """
        actions = np.asarray(actions, dtype=np.int64)
        n = len(states)
        if n == 0:
            return self.step(states, 0, random_numbers)
        first = int(actions[0])
        if np.all(actions == first):
            return self.step(states, first, random_numbers)
        nxt = np.empty_like(states)
        rew = np.empty(n, dtype=np.float64)
        obs = np.empty(n, dtype=np.int64)
        term = np.empty(n, dtype=bool)
        for a in np.unique(actions):
            sel = np.flatnonzero(actions == a)
            res = self.step(states[sel], int(a), random_numbers[sel])
            nxt[sel], rew[sel], obs[sel], term[sel] = res
        return StepResult(nxt, rew, obs, term)

    @abstractmethod
    def observation_likelihood(self, next_states: np.ndarray, action: int, obs_key: int) -> np.ndarray:
        """P(obs_key | next_state, action) for every particle, ``(N,)`` float64 in [0, 1].

        ``next_states`` are states *after* the action (as in the reference's
        ``ObsProb(obs, state, action)``).  Used only by the real belief update,
        never inside the search tree.
        """

    # ------------------------------------------------------------------- bounds
    @abstractmethod
    def upper_bound(self, states: np.ndarray) -> np.ndarray:
        """Optimistic value of every particle, ``(N,)`` float64.

        Undiscounted value from the particle's own time onwards (the solver
        multiplies by ``discount ** depth``); must not be lower than what any
        policy can earn from that state (e.g. the fully observable MDP value).
        """

    def lower_bound(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Optional direct lower bound: ``(values (N,), actions (N,))`` or ``None``.

        ``values`` must be achievable from each state by a policy that uses
        only observations made from the node on -- e.g. "move east until the
        exit", or a history-based policy started afresh; ``actions`` is its
        first action, used as the node's default move.  Return ``None`` (the default)
        to have the solver run batched rollouts of :meth:`default_action`.
        """
        return None

    @abstractmethod
    def default_action(self, states: np.ndarray, groups: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Rollout (default) policy for the lower bound, ``(N,)`` int64 actions.

        groups: ``(N,)`` int64 ids; particles with the same id share the same
            action-observation history (they sit in the same rollout belief).
            For the rollout value to be a valid lower bound the returned action
            must be the same for all particles of a group (a history-based
            policy, e.g. "best MDP action of the group's most likely state",
            as the reference's ``ModeStatePolicy``).
        weights: ``(N,)`` scenario weights (sum over a group = its probability).
        """

    def decision_reward(self) -> np.ndarray | None:
        """Optional: a reward per root action for the decision being taken now, ``(num_actions,)``, or ``None``.

        It is scored on the current belief (not on a particle), so it is the same at every node below the root
        and it is kept out of the tree: the solver adds it only where it chooses among the root's actions (the
        trial's first action and the action it returns). A term that must steer only the choice made now (the
        CPoD model's R_intention and R_TTC) goes here, so that it cannot make any state of the horizon worth
        more. Adding the same constant to every action leaves the search exactly as it was.
        """
        return None

    def root_action_groups(self) -> list[list[int]] | None:
        """Optional: groups of root actions that the trials take turns to start in, or ``None`` (every trial
        starts at the action with the largest upper bound).

        DESPOT explores where the upper bound is largest. An action whose worth lies only in what it lets the
        agent observe (buying a sensor's data, say) has the upper bound of the others less its price, so under a
        small trial budget its subtree is never explored and its value never found. Taking turns between such
        groups gives each its share of the trials; the action is still chosen by the lower bounds.
        """
        return None

    def rollout(self, states: np.ndarray, groups: np.ndarray, weights: np.ndarray,
                random_numbers: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Optional: all default-policy rollouts in one call, or ``None`` (the default) for the solver's own.

        random_numbers: ``(T, N)``, the scenario streams of the T steps to roll out.
        Returns ``(values (N,), first_actions (N,))``: each particle's discounted
        rollout value (``tail_value`` closing it after T steps; a particle stops
        at a terminal step) and the action its group took first.  It must equal
        the solver's generic rollout of :meth:`default_action`, :meth:`step_mixed`
        and :meth:`tail_value`, including the split of groups by observation
        after each step; a model implements it only to make that loop cheap.
        """
        return None

    @abstractmethod
    def tail_value(self, states: np.ndarray) -> np.ndarray:
        """Pessimistic value where a rollout is cut off, ``(N,)`` float64.

        The reference's ``TrivialParticleLowerBound``: the best worst-case
        reward divided by ``1 - discount``.
        """

    # ------------------------------------------------------------------ beliefs
    @abstractmethod
    def initial_belief(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Initial particle set ``(states (M, d), weights (M,))``, weights summing to 1.

        A discrete model may return its exact enumerated support; a continuous
        one draws samples from ``rng``.
        """

    @abstractmethod
    def sample_initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """One true start state for a simulated episode, ``(d,)``, drawn from ``rng``."""

    def recover_belief(
        self, action: int, obs_key: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Optional recovery when every particle has zero likelihood.

        Return particles ``(states, weights)`` consistent with the last
        ``(action, obs_key)``, or ``None`` to let :class:`ParticleBelief` fall
        back to replaying the history from :meth:`initial_belief`.
        """
        return None
