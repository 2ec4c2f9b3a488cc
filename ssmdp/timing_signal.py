"""Does Q′ rank attack timing where the Tentative Frame Attack decides? Measured by simulation.

At states visited under the Optimal Attack, the simulated one-step gap is

    G(x) = R(π(x)) − R(π(x + δ(x))),

R(a) being the discounted return of taking ``a`` once from the state and then following the clean
victim for ``horizon − 1`` steps (the MuJoCo state restored with ``set_state`` before each branch).
The signal is the correlation of t(x) = Q′(x, π(x)) − Q′(x, π(x + δ(x))) with G(x): the TFA
attacks where t is large, so t should be large where one attacked step costs the victim most.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ssmdp.envs import make_env
from ssmdp.rollout import Adversary
from ssmdp.victim import Victim


@dataclass(frozen=True)
class TimingSignal:
    """The states' t(x) and G(x), and their correlations."""

    t: np.ndarray
    gap: np.ndarray

    def correlations(self) -> dict[str, float]:
        from scipy.stats import pearsonr, spearmanr

        return {
            "pearson": float(pearsonr(self.t, self.gap).statistic),
            "spearman": float(spearmanr(self.t, self.gap).statistic),
            "states": len(self.t),
        }


def _branch_return(env, victim: Victim, qpos, qvel, first_action, horizon: int, gamma: float) -> float:
    """Discounted return of ``first_action`` from the state ``(qpos, qvel)``, then the clean victim."""
    # The bare MuJoCo env: its time limit and step-after-end checks belong to the episode, not here.
    base = env.unwrapped
    base.set_state(qpos, qvel)
    total, discount, action = 0.0, 1.0, first_action
    for _ in range(horizon):
        obs, reward, terminated, _, _ = base.step(action)
        total += discount * float(reward)
        discount *= gamma
        if terminated:
            break
        action = victim.act(victim.normalize(obs[None]))[0]
    return total


def measure(
    victim: Victim,
    adversary: Adversary,
    tentative: Callable[[np.ndarray, np.ndarray], np.ndarray],
    task: str,
    seeds: Sequence[int],
    states: int,
    horizon: int,
    gamma: float,
) -> TimingSignal:
    """t(x) and G(x) at ``states`` states drawn uniformly from the episodes of ``seeds`` run under
    the Optimal Attack (every step attacked).

    Args:
        tentative: batched t(x, δ), e.g. :meth:`ssmdp.gates.Tentative.tentative`.
        seeds: episode seeds; the states are drawn with ``seeds[0]`` as the RNG seed.
    """
    env = make_env(task)
    try:
        visited = []  # (qpos, qvel, x, δ) at every step of every episode under attack
        for seed in seeds:
            obs, _ = env.reset(seed=int(seed))
            done = False
            while not done:
                base = env.unwrapped
                x = victim.normalize(obs[None])
                delta = adversary.perturb(x)
                visited.append((base.data.qpos.copy(), base.data.qvel.copy(), x[0], delta[0]))
                obs, _, terminated, truncated, _ = env.step(victim.act(x + delta)[0])
                done = terminated or truncated
        rng = np.random.default_rng(int(seeds[0]))
        chosen = rng.choice(len(visited), size=min(states, len(visited)), replace=False)
        xs = np.stack([visited[i][2] for i in chosen])
        deltas = np.stack([visited[i][3] for i in chosen])
        t = tentative(xs, deltas)
        clean_actions, attacked_actions = victim.act(xs), victim.act(xs + deltas)
        gap = np.empty(len(chosen))
        for k, i in enumerate(chosen):
            qpos, qvel = visited[i][0], visited[i][1]
            clean = _branch_return(env, victim, qpos, qvel, clean_actions[k], horizon, gamma)
            gap[k] = clean - _branch_return(env, victim, qpos, qvel, attacked_actions[k], horizon, gamma)
    finally:
        env.close()
    return TimingSignal(t=np.asarray(t, dtype=np.float64), gap=gap)
