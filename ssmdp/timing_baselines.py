"""Timing baselines: gates that pick their steps without the Robust-Sarsa critic, the nulls and the
critic-free rival every learned or Q′-based timing is measured against.

- :class:`MarkovGate`, burst-matched random timing: a two-state Markov chain per parallel episode
  with a given stationary attack rate and mean burst length. A method that attacks in runs is
  compared with chance attacking in runs as long, not only with i.i.d. coin flips.
- :class:`ActionDeviation`: attack when the perturbation moves the victim's action by more than β,
  ``‖π(x + δ) − π(x)‖₂ > β`` — timing by how much the attack changes what the victim does, no Q′.
- :class:`BurstRecorder`: a rollout observer measuring a gate's attack rate and mean burst length.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ssmdp.rollout import Step
from ssmdp.victim import Victim


class MarkovGate:
    """Random timing in bursts: per parallel episode a two-state chain with stationary P(attack) =
    ``rate`` and mean run of attacked steps ``mean_burst``.

    From "attack" the chain stops with probability ``1 / mean_burst``; from "no attack" it starts
    with probability ``rate / (mean_burst · (1 − rate))``, which makes ``rate`` its stationary share.
    Each slot starts from the stationary distribution, so every step is attacked with probability
    ``rate``; a slot keeps its chain across the episodes that run in it (each new episode then
    starts from a draw of the stationary distribution as well).

    Args:
        rate: stationary attack probability, in (0, 1).
        mean_burst: mean length of a run of attacked steps, ≥ 1 and ≥ ``rate / (1 − rate)`` (the
            chain cannot attack a share ``rate`` in runs any shorter).
        seed: seed of the gate's RNG.
    """

    def __init__(self, rate: float, mean_burst: float, seed: int):
        if not 0.0 < rate < 1.0:
            raise ValueError(f"rate must be in (0, 1), got {rate}")
        shortest = max(1.0, rate / (1.0 - rate))
        if not mean_burst >= shortest:
            raise ValueError(
                f"mean_burst must be >= {shortest:.3g} for rate {rate:.3g} "
                f"(1, and rate / (1 − rate)), got {mean_burst}"
            )
        self.rate, self.mean_burst = float(rate), float(mean_burst)
        self.p_stop = 1.0 / self.mean_burst
        self.p_start = self.rate / (self.mean_burst * (1.0 - self.rate))
        self.rng = np.random.default_rng(seed)
        self._state: np.ndarray | None = None

    def decide(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        n = len(x)
        if self._state is None or len(self._state) != n:
            self._state = self.rng.random(n) < self.rate
        else:
            u = self.rng.random(n)
            self._state = np.where(self._state, u >= self.p_stop, u < self.p_start)
        return self._state.astype(np.int64)


class ActionDeviation:
    """Attack when δ moves the victim's action far: ``‖π(x + δ) − π(x)‖₂ > β``.

    Args:
        victim: the victim π whose deterministic actions are compared.
        beta: the threshold (action units); ``+inf`` never attacks, ``-inf`` always does.
    """

    def __init__(self, victim: Victim, beta: float):
        if np.isnan(beta):
            raise ValueError("beta must be a number, got nan")
        self.victim, self.beta = victim, float(beta)

    def score(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """``‖π(x + δ) − π(x)‖₂`` for a batch."""
        return np.linalg.norm(self.victim.act(x + delta) - self.victim.act(x), axis=1)

    def decide(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return (self.score(x, delta) > self.beta).astype(np.int64)


def mean_burst_length(decisions: list[np.ndarray]) -> float:
    """Attacked steps per run of consecutive attacked steps, pooled over episodes' decision
    sequences; ``nan`` if no step was attacked."""
    attacked = runs = 0
    for g in decisions:
        g = np.asarray(g, dtype=np.int64)
        attacked += int(g.sum())
        if len(g):
            runs += int(g[0] == 1) + int(((g[1:] == 1) & (g[:-1] == 0)).sum())
    return attacked / runs if runs else float("nan")


class BurstRecorder:
    """A :func:`ssmdp.rollout.rollout` observer that keeps each episode's gate decisions, in order.

    Example::

        rec = BurstRecorder()
        rollout(victim, task, seeds, adversary=h, gate=gate, on_step=rec)
        rec.mean_burst()
    """

    def __init__(self) -> None:
        self._decisions: dict[int, list[int]] = defaultdict(list)

    def __call__(self, step: Step) -> None:
        for episode, g in zip(step.episodes, step.gate, strict=True):
            self._decisions[int(episode)].append(int(g))

    def decisions(self) -> list[np.ndarray]:
        """Each episode's 0/1 decisions, in episode order."""
        return [np.array(self._decisions[k], dtype=np.int64) for k in sorted(self._decisions)]

    def mean_burst(self) -> float:
        """Mean length of a run of attacked steps, pooled over the episodes."""
        return mean_burst_length(self.decisions())
