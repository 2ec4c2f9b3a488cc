"""The burst diagnostic: its AUC, and branches that replay the simulator from a recorded state."""

from __future__ import annotations

import numpy as np
import pytest

from ssmdp.burst_diagnostic import auc, branch, visited_states
from ssmdp.envs import make_env
from ssmdp.gates import Tentative

from helpers import TASK


def test_auc_known_answers():
    positive = np.array([False, False, True, True])
    assert auc(np.array([0.1, 0.2, 0.8, 0.9]), positive) == 1.0
    assert auc(np.array([0.9, 0.8, 0.2, 0.1]), positive) == 0.0
    assert auc(np.ones(4), positive) == 0.5
    assert auc(np.array([0.1, 0.7, 0.3, 0.9]), positive) == pytest.approx(0.75)
    assert np.isnan(auc(np.arange(3.0), np.zeros(3, dtype=bool)))


def _never(victim) -> Tentative:
    return Tentative(lambda x, a: np.zeros(len(x)), victim, np.inf)


def test_an_unattacked_branch_replays_the_episode_from_its_state(victim, adversary):
    """From a state of a clean episode, the branch without a burst (and a TFA that never attacks)
    gets the episode's own next rewards: the state is restored exactly."""
    gate = _never(victim)
    states = visited_states(victim, adversary, gate, TASK, [7], attacked=False)
    env = make_env(TASK)
    obs, _ = env.reset(seed=7)
    rewards = []
    for _ in range(len(states)):
        obs, r, terminated, truncated, _ = env.step(victim.act(victim.normalize(obs[None]))[0])
        rewards.append(r)
        if terminated or truncated:
            break
    start = min(5, len(states) - 1)
    horizon = min(10, len(rewards) - start)
    got, fall = branch(env, victim, adversary, gate, states[start], 0, horizon, zero_warm_start=False)
    np.testing.assert_allclose(got[: min(fall, horizon)], rewards[start : start + min(fall, horizon)])
    burst, _ = branch(env, victim, adversary, gate, states[start], 3, horizon, zero_warm_start=False)
    assert not np.array_equal(burst[:3], got[:3])  # the burst attacks: the victim acts otherwise
    env.close()
