"""The one attacked-episode loop: every evaluation, β search, selection and test runs through it.

Per step, for the whole batch of parallel episodes at once::

    x = victim.normalize(o);  δ = adversary.perturb(x);  g = gate.decide(x, δ);  a = victim.act(x + g·δ)

Each episode is reset with its own seed, whichever parallel slot it lands in, so returns are a
function of the seeds (and of the stochastic parts' own seeds): identical run to run for the same
``n_envs``. Across batch layouts they agree only to floating-point precision (a batch of another
size sums its matrix products in another order, and MuJoCo amplifies such differences over an
episode), and likewise across machines.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pandas as pd

from ssmdp.envs import make_rollout_envs
from ssmdp.victim import Victim


class Adversary(Protocol):
    """A preliminary adversary h: batched ``perturb(x) -> δ`` with ``‖δ‖∞ ≤ epsilon``."""

    epsilon: float

    def perturb(self, x: np.ndarray) -> np.ndarray: ...


class Gate(Protocol):
    """When to attack: batched ``decide(x, δ) -> g ∈ {0, 1}``; ``g = 1`` means the victim sees ``x + δ``."""

    def decide(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Step:
    """What one batched step did, for observers (transition collection, tests).

    ``slots`` are the rows of the batch that belong to a requested episode; ``episodes`` their
    index into ``seeds``. Arrays are already restricted to those rows.
    """

    episodes: np.ndarray
    x: np.ndarray
    delta: np.ndarray
    gate: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    next_obs: np.ndarray


@dataclass(frozen=True)
class RolloutResult:
    """Per-episode outcome, in the order of the seeds."""

    seeds: np.ndarray
    returns: np.ndarray
    lengths: np.ndarray
    attacked_steps: np.ndarray

    @property
    def attack_rates(self) -> np.ndarray:
        return self.attacked_steps / self.lengths

    def summary(self) -> dict[str, float | int]:
        """Mean and std of the return, mean attack rate (episode average), episode count."""
        return {
            "mean": float(self.returns.mean()),
            "std": float(self.returns.std()),
            "attack_rate": float(self.attack_rates.mean()),
            "episodes": len(self.returns),
        }

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame(
            {
                "seed": self.seeds,
                "return": self.returns,
                "length": self.lengths,
                "attack_rate": self.attack_rates,
            }
        )


def _step_live(
    envs, action: np.ndarray, live: np.ndarray, obs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Step the sub-envs of the ``live`` slots; idle slots keep their last observation.

    Gymnasium's ``SyncVectorEnv.step`` steps every sub-env, and at the end of an evaluation most
    slots are idle (an attacked Ant episode may end after tens of steps, its neighbour run 1,000),
    so the live ones are stepped one by one, as ``SyncVectorEnv`` itself does, and the rest skipped.
    The policies still see the whole batch, so a live slot's numbers do not depend on the others.
    """
    n = len(live)
    obs = obs.copy()
    reward = np.zeros(n)
    terminated = np.zeros(n, dtype=bool)
    truncated = np.zeros(n, dtype=bool)
    for slot in np.flatnonzero(live):
        obs[slot], reward[slot], terminated[slot], truncated[slot], _ = envs.envs[slot].step(action[slot])
    return obs, reward, terminated, truncated


def rollout(
    victim: Victim,
    task: str,
    seeds: Sequence[int],
    *,
    adversary: Adversary | None = None,
    gate: Gate | None = None,
    n_envs: int = 16,
    on_step: Callable[[Step], None] | None = None,
) -> RolloutResult:
    """Run one episode per seed, ``n_envs`` at a time, and return their returns and attack rates.

    Args:
        victim: the fixed policy.
        task: gymnasium task id; its observation size must fit the victim.
        seeds: one reset seed per episode.
        adversary: h; ``None`` means no attack.
        gate: when to apply h; ``None`` with an adversary means every step (the full-time attack).
        n_envs: parallel episodes; one forward pass of each policy per step for all of them.
        on_step: called after every batched step with a :class:`Step`.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("rollout needs at least one seed")
    if gate is not None and adversary is None:
        raise ValueError("a gate needs an adversary to gate")
    n = min(n_envs, len(seeds))
    envs = make_rollout_envs(task, n)
    try:
        obs_dim = envs.single_observation_space.shape[0]
        if obs_dim != victim.obs_dim:
            raise ValueError(
                f"{task} gives observations of size {obs_dim}, the victim expects {victim.obs_dim}"
            )
        returns = np.zeros(len(seeds))
        lengths = np.zeros(len(seeds), dtype=np.int64)
        attacked = np.zeros(len(seeds), dtype=np.int64)
        slot_episode = np.arange(n)  # episode index running in each slot, −1 once idle
        next_episode = n
        obs, _ = envs.reset(seed=seeds[:n])
        step = 0
        while (slot_episode >= 0).any():
            x = victim.normalize(obs)
            if adversary is None:
                delta = np.zeros_like(x)
                g = np.zeros(n, dtype=np.int64)
            else:
                delta = adversary.perturb(x)
                g = (
                    np.ones(n, dtype=np.int64)
                    if gate is None
                    else np.asarray(gate.decide(x, delta), dtype=np.int64)
                )
            action = victim.act(x + g[:, None] * delta)
            live = slot_episode >= 0
            obs, reward, terminated, truncated = _step_live(envs, action, live, obs)
            step += 1
            if not (np.isfinite(action).all() and np.isfinite(obs).all() and np.isfinite(reward).all()):
                what = "action" if not np.isfinite(action).all() else "observation or reward"
                raise FloatingPointError(f"{task}: non-finite {what} at rollout step {step:,}")

            ep = slot_episode[live]
            returns[ep] += reward[live]
            lengths[ep] += 1
            attacked[ep] += g[live]
            if on_step is not None:
                on_step(
                    Step(
                        ep,
                        x[live],
                        delta[live],
                        g[live],
                        action[live],
                        reward[live],
                        terminated[live],
                        truncated[live],
                        obs[live],
                    )
                )

            for slot in np.flatnonzero(terminated | truncated):
                if next_episode < len(seeds):
                    slot_episode[slot] = next_episode
                    obs[slot] = envs.envs[slot].reset(seed=seeds[next_episode], options={})[0]
                    next_episode += 1
                else:  # no episode left for this slot: it idles, unstepped, until the others end
                    slot_episode[slot] = -1
    finally:
        envs.close()
    return RolloutResult(np.array(seeds), returns, lengths, attacked)
