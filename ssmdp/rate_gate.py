"""The rate-targeted Optimal Frame Attack: a PPO gate in the SS-MDP asked for an attack rate ρ.

The gate observes ``[x, δ(x), (t(x) − β_ρ) / s]``: the state, the perturbation h would apply, and
the Tentative Frame Attack's Q-gap centred on the β at which the TFA attacks a share ρ of steps
(``s``: the spread of t on clean states). Every part is a function of x, so this is still the
SS-MDP of Lemma 1, whose optimum at rate ρ dominates every gate of that rate, the TFA's included.

Training, for one ρ and one PPO seed:

1. **Start at the TFA.** The policy is behaviour-cloned on the TFA's own decisions at β_ρ, on
   ``seeds.clone`` episodes of the TFA attacking (cross-entropy, the actor only).
2. **Dual ascent on the rate.** PPO maximises −r − λ·g; after every rollout
   ``λ ← max(0, λ + η (ρ̂ − ρ))``, ρ̂ the rollout's share of attacked steps: λ is the Lagrange
   multiplier of "rate ≤ ρ", as constrained-RL libraries adapt it.
3. **Keep the best at the rate.** Every ``eval_every`` steps (and at the cloned start) the gate
   runs on selection episodes; the checkpoint kept has the lowest victim return among those whose
   selection rate is within tolerance of ρ (the closest rate if none is).

Four settings change what is trained and judged. ``acting: sampled`` selects and evaluates the
gate as PPO trains it, a draw from its policy (a seeded RNG per rollout), the policy the dual step
constrains; ``deterministic`` judges its most likely decision. The optimum of a constrained MDP is
in general randomized, so the sampled gate is the SS-MDP's answer.
``dual_scale: clean_reward_per_step`` measures λ and η in the victim's mean clean reward per step,
so one η moves λ alike on every task. ``label_smoothing`` tempers the clone's start.

The rate a target names is the mean over episodes of each episode's share of attacked steps, as the
β search, the selection and the evaluation read it. A rollout's share of attacked steps is another
number where a gate makes the victim fall: the short episodes it ends are the attacked ones, so
per step it attacks less (a third as much on Walker2d at 0.05: experiments/rate_gate_pilot/).
``dual_rate: episode`` has the dual step read the episode rate too, over the episodes that end in
each rollout.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NotRequired, TypedDict

import numpy as np
import pandas as pd
import torch
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from ssmdp.artefacts import (
    expect,
    load_ppo_policy,
    model_path,
    read_manifest,
    save_sb3_artefact,
    victim_identity,
)
from ssmdp.attacks import OptimalAttack
from ssmdp.config import PPOSettings
from ssmdp.gates import Tentative
from ssmdp.io import atomic_save, write_json
from ssmdp.layout import COSTS_FILE, MANIFEST_FILE, METRICS_FILE, rate_gate_run
from ssmdp.ppo import SelectBest, build_ppo, learn_and_record
from ssmdp.rollout import Step, rollout
from ssmdp.ss_mdp import SSMDP
from ssmdp.victim import CheckpointError, Victim

#: What the dual step may read as a rollout's rate (:meth:`DualAscentSelection.rollout_rate`).
DUAL_RATES = ("step", "episode")

#: Marks a rate gate's manifest (a gate artefact whose observation carries the centred Q-gap).
OBSERVES = "x, delta, centred tentative"


def within_tolerance(rate: float, target: float, absolute: float, relative: float) -> bool:
    """Whether ``rate`` meets ``target``: within ``absolute`` or within ``relative`` × ``target``."""
    return abs(rate - target) <= max(absolute, relative * target)


@dataclass(frozen=True)
class GateFeatures:
    """What a rate gate observes: ``[x, δ, (t(x) − beta) / scale]``, t the TFA's Q-gap."""

    tentative: Tentative
    beta: float
    scale: float

    def __call__(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        t = (self.tentative.tentative(x, delta) - self.beta) / self.scale
        return np.concatenate([x, delta, t[:, None]], axis=1).astype(np.float32)


class RateSSMDP(SSMDP):
    """The SS-MDP with :class:`GateFeatures` as observation and a cost λ that training may move."""

    def __init__(self, venv: VecEnv, victim: Victim, adversary: OptimalAttack, features: GateFeatures):
        super().__init__(venv, victim, adversary, attack_cost=0.0, show_delta=False)
        d = 2 * victim.obs_dim + 1
        self.observation_space = spaces.Box(-np.inf, np.inf, (d,), np.float32)
        self.features = features

    def _observe(self, x):
        return self.features(x, self.adversary.perturb(x))


class RateGate:
    """A rate gate: batched ``decide(x, δ)`` on :class:`GateFeatures`, its most likely decision, or
    with ``sampling_seed`` a draw from its policy by an RNG of that seed (the same episodes, batch
    and seed give the same draws)."""

    def __init__(self, policy: torch.nn.Module, features: GateFeatures, sampling_seed: int | None = None):
        self.policy, self.features = policy.eval(), features
        self.generator = None if sampling_seed is None else torch.Generator().manual_seed(sampling_seed)

    @torch.no_grad()
    def decide(self, x: np.ndarray, delta: np.ndarray) -> np.ndarray:
        obs = torch.as_tensor(self.features(x, delta))
        distribution = self.policy.get_distribution(obs)
        if self.generator is None:
            return distribution.get_actions(deterministic=True).numpy()
        attack = distribution.distribution.probs[:, 1]
        return (torch.rand(len(attack), generator=self.generator) < attack).long().numpy()

    @classmethod
    def load(
        cls,
        path: str | Path,
        victim: Victim,
        adversary: OptimalAttack,
        tentative: Tentative,
        q_sha256: str,
        sampling_seed: int | None = None,
    ) -> RateGate:
        """Load a rate gate artefact for ``victim``, ``adversary`` and the Q′ whose ``q.pt`` has
        ``q_sha256``, to act as :class:`RateGate` with ``sampling_seed`` does; its manifest must name
        all three and hold the β and scale of its features. Any mismatch is a
        :class:`CheckpointError`; nothing in the files is executed."""
        path = model_path(path)
        task, fingerprint = victim_identity(victim, "rate gate")
        manifest = read_manifest(path.parent, "gate", task)
        where = path.parent / MANIFEST_FILE
        expect(where, "observes", manifest.get("observes"), OBSERVES)
        expect(where, "victim_sha256", manifest.get("victim_sha256"), fingerprint)
        expect(where, "adversary_sha256", manifest.get("adversary_sha256"), adversary.sha256)
        expect(where, "q_sha256", manifest.get("q_sha256"), q_sha256)
        expect(where, "epsilon", manifest.get("epsilon"), float(adversary.epsilon))
        beta, scale = manifest.get("beta"), manifest.get("scale")
        if not all(isinstance(v, float) and np.isfinite(v) for v in (beta, scale)) or not scale > 0:
            raise CheckpointError(f"{where}: beta and scale must be finite numbers, scale > 0")
        expect(
            where,
            "policy observation_shape",
            manifest["policy"]["observation_shape"],
            [2 * victim.obs_dim + 1],
        )
        policy = load_ppo_policy(path, manifest, "rate gate")
        return cls(policy, GateFeatures(tentative, beta, scale), sampling_seed)


class CloneData(TypedDict):
    """States the TFA decided on, as a rate gate observes them, and its decisions."""

    obs: np.ndarray
    actions: np.ndarray


def collect_tentative_decisions(
    victim: Victim,
    task: str,
    adversary: OptimalAttack,
    features: GateFeatures,
    seeds: list[int],
    n_envs: int,
) -> CloneData:
    """The TFA at ``features.beta`` attacking on ``seeds`` episodes: every state's features and its
    decision (its own state distribution, attacked as the TFA attacks)."""
    obs: list[np.ndarray] = []
    actions: list[np.ndarray] = []

    def record(step: Step) -> None:
        obs.append(features(step.x, step.delta))
        actions.append(step.gate)

    gate = Tentative(features.tentative.q, victim, features.beta)
    rollout(victim, task, seeds, adversary=adversary, gate=gate, n_envs=n_envs, on_step=record)
    return CloneData(obs=np.concatenate(obs), actions=np.concatenate(actions).astype(np.int64))


def clone(
    policy,
    data: CloneData,
    iterations: int,
    learning_rate: float,
    batch_size: int,
    seed: int,
    label_smoothing: float = 0.0,
) -> float:
    """Behaviour-clone ``policy``'s actor on ``data`` (Adam on the cross-entropy of its action
    distribution, each label smoothed by ``label_smoothing``); returns the deterministic policy's
    agreement with the labels afterwards."""
    obs = torch.as_tensor(data["obs"])
    labels = torch.as_tensor(data["actions"])
    actor = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    optimizer = torch.optim.Adam(actor, lr=learning_rate)
    generator = torch.Generator().manual_seed(seed)
    policy.train()
    for _ in range(iterations):
        batch = torch.randint(len(obs), (min(batch_size, len(obs)),), generator=generator)
        if label_smoothing:
            log_probs = policy.get_distribution(obs[batch]).distribution.logits  # normalized
            chosen = log_probs.gather(1, labels[batch, None]).squeeze(1)
            loss = -((1.0 - label_smoothing) * chosen + label_smoothing * log_probs.mean(1)).mean()
        else:
            _, log_prob, _ = policy.evaluate_actions(obs[batch], labels[batch])
            loss = -log_prob.mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    policy.eval()
    with torch.no_grad():
        predicted = policy.get_distribution(obs).get_actions(deterministic=True)
    return float((predicted == labels).float().mean())


@torch.no_grad()
def clone_entropy(policy, data: CloneData) -> float:
    """The mean entropy (nats) of ``policy``'s decision on the clone's states: how far the start is
    from the TFA's deterministic timing (0) and from a coin (ln 2)."""
    return float(policy.get_distribution(torch.as_tensor(data["obs"])).entropy().mean())


class DualAscentSelection(SelectBest):
    """:class:`~ssmdp.ppo.SelectBest` that also adapts the SS-MDP's cost λ after every rollout.

    The dual step rides on the selection callback because :func:`ssmdp.ppo.learn` takes that one
    callback and checkpoints its :meth:`state`: λ is saved and resumed with the selection record,
    so an interrupted run continues exactly.
    """

    def __init__(
        self,
        env: RateSSMDP,
        target: float,
        learning_rate: float,
        initial_cost: float,
        rate: str = "step",
        **kwargs,
    ):
        super().__init__(**kwargs)
        if rate not in DUAL_RATES:
            raise ValueError(f"unknown dual rate {rate!r}; allowed: {', '.join(DUAL_RATES)}")
        self.env, self.target, self.dual_lr, self.rate = env, float(target), float(learning_rate), rate
        self.env.attack_cost = float(initial_cost)
        self.costs: list[tuple[int, float, float]] = []  # (env steps, rollout rate, λ after)
        # Per parallel env, the attacked steps and steps of its episode so far, and the shares of
        # the episodes that ended in this rollout: the "episode" rate is their mean.
        self._attacked = np.zeros(env.num_envs)
        self._steps = np.zeros(env.num_envs)
        self._ended: list[float] = []

    def _on_step(self) -> bool:
        self._attacked += np.asarray(self.locals["actions"]).reshape(-1)
        self._steps += 1
        for i in np.flatnonzero(self.locals["dones"]):
            self._ended.append(float(self._attacked[i] / self._steps[i]))
            self._attacked[i] = self._steps[i] = 0.0
        return True

    def rollout_rate(self) -> float:
        """The rate the dual step reads for the rollout just collected: its share of attacked steps
        (``step``), or the mean share of the episodes that ended in it (``episode``, the rate the
        selection and the evaluation read; the running episodes' shares if none ended)."""
        if self.rate == "step":
            return float(np.asarray(self.model.rollout_buffer.actions).mean())
        shares = self._ended or list(self._attacked / np.maximum(self._steps, 1.0))
        return float(np.mean(shares))

    def _on_rollout_end(self) -> None:
        rate = self.rollout_rate()
        self._ended = []
        self.env.attack_cost = max(0.0, self.env.attack_cost + self.dual_lr * (rate - self.target))
        self.costs.append((int(self.num_timesteps), rate, self.env.attack_cost))
        super()._on_rollout_end()

    def state(self) -> dict:
        return {
            **super().state(),
            "attack_cost": self.env.attack_cost,
            "costs": [list(c) for c in self.costs],
            "episode_attacked": self._attacked.tolist(),
            "episode_steps": self._steps.tolist(),
        }

    def load_state(self, state: dict) -> None:
        super().load_state(state)
        self.env.attack_cost = float(state["attack_cost"])
        self.costs = [tuple(c) for c in state["costs"]]
        self._attacked = np.asarray(state.get("episode_attacked", self._attacked), dtype=float)
        self._steps = np.asarray(state.get("episode_steps", self._steps), dtype=float)


class RateGateMetrics(TypedDict):
    target_rate: float
    seed: int
    clone_agreement: float
    selection_return: float
    selection_rate: float
    within_tolerance: bool
    best_timesteps: int
    final_cost: float
    wall_seconds: float
    variant: NotRequired[dict]  # RateGateRun.variant, where it is not empty
    clone_entropy: NotRequired[float]  # nats, at the start of a variant's run


@dataclass(frozen=True)
class RateGateRun:
    """One run of the rate × seed grid: what it targets, from which TFA threshold, its settings."""

    target_rate: float
    seed: int
    beta: float
    scale: float
    ppo: PPOSettings
    timesteps: int
    dual_learning_rate: float
    initial_cost: float
    eval_every: int
    selection_seeds: tuple[int, ...]
    absolute_tolerance: float
    relative_tolerance: float
    clone_iterations: int
    clone_learning_rate: float
    clone_batch_size: int
    clone_label_smoothing: float = 0.0
    cost_unit: float = 1.0  # reward units of λ and η (dual_scale)
    dual_scale: str = "reward"
    sampling_seed: int | None = None  # None: the gate acts deterministically
    dual_rate: str = "step"  # the rollout rate the dual step reads (DUAL_RATES)

    @property
    def name(self) -> str:
        return rate_gate_run(self.target_rate, self.seed)

    @property
    def variant(self) -> dict:
        """What this run changes of the plain rate gate (deterministic, λ in reward units, the
        TFA's labels as they are, the dual step on the share of attacked steps), as its manifest and
        metrics record it; empty for the plain one."""
        changed = {
            "acting": "deterministic" if self.sampling_seed is None else "sampled",
            "dual_scale": self.dual_scale,
            "label_smoothing": self.clone_label_smoothing,
            "dual_rate": self.dual_rate,
        }
        plain = {
            "acting": "deterministic",
            "dual_scale": "reward",
            "label_smoothing": 0.0,
            "dual_rate": "step",
        }
        if changed == plain:
            return {}
        return {**changed, "cost_unit": self.cost_unit, "sampling_seed": self.sampling_seed}


def train_rate_gate(
    task: str,
    run: RateGateRun,
    victim: Victim,
    adversary: OptimalAttack,
    tentative: Tentative,
    q_sha256: str,
    data: CloneData,
    out_dir: str | Path,
    rollout_envs: int,
) -> RateGateMetrics:
    """Clone the TFA, train with dual ascent on the rate, keep the best in-tolerance checkpoint:
    ``out_dir`` gets ``model.zip``, ``manifest.json``, ``curve.csv`` (selection evaluations) and
    ``costs.csv`` (rate and λ per rollout)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    features = GateFeatures(tentative, run.beta, run.scale)
    task_env = RateSSMDP(
        make_vec_env(task, n_envs=run.ppo.n_envs, seed=run.seed), victim, adversary, features
    )
    venv = VecNormalize(task_env, norm_obs=False, norm_reward=True, gamma=run.ppo.gamma)
    model = build_ppo(run.ppo, venv, seed=run.seed)
    agreement = clone(
        model.policy,
        data,
        run.clone_iterations,
        run.clone_learning_rate,
        run.clone_batch_size,
        run.seed,
        run.clone_label_smoothing,
    )
    start_entropy = clone_entropy(model.policy, data)

    def evaluate(m) -> dict:
        res = rollout(
            victim,
            task,
            list(run.selection_seeds),
            adversary=adversary,
            gate=RateGate(m.policy, features, run.sampling_seed),
            n_envs=rollout_envs,
        )
        rate, ret = float(res.attack_rates.mean()), float(res.returns.mean())
        ok = within_tolerance(rate, run.target_rate, run.absolute_tolerance, run.relative_tolerance)
        # Out of tolerance never beats in tolerance; among those, the closest rate is best.
        score = ret if ok else 1e12 + abs(rate - run.target_rate)
        return {
            "score": score,
            "return_mean": ret,
            "attack_rate": rate,
            "within_tolerance": ok,
            "attack_cost": task_env.attack_cost,
        }

    def save(m) -> None:
        save_sb3_artefact(
            m,
            out_dir,
            "gate",
            victim,
            observes=OBSERVES,
            adversary_sha256=adversary.sha256,
            q_sha256=q_sha256,
            epsilon=float(adversary.epsilon),
            target_rate=run.target_rate,
            beta=float(run.beta),
            scale=float(run.scale),
            **run.variant,
        )

    select = DualAscentSelection(
        task_env,
        run.target_rate,
        run.dual_learning_rate * run.cost_unit,
        run.initial_cost * run.cost_unit,
        run.dual_rate,
        every=run.eval_every,
        evaluate=evaluate,
        save=save,
        include_start=True,
    )
    trained = learn_and_record(model, run.timesteps, select, f"rate-gate@{task} {run.name}", out_dir)
    kept = trained.kept
    costs = pd.DataFrame(select.costs, columns=["timesteps", "rollout_attack_rate", "attack_cost"])
    atomic_save(out_dir / COSTS_FILE, lambda p: costs.to_csv(p, index=False))
    metrics = RateGateMetrics(
        target_rate=run.target_rate,
        seed=run.seed,
        clone_agreement=agreement,
        selection_return=float(kept["return_mean"]),
        selection_rate=float(kept["attack_rate"]),
        within_tolerance=bool(kept["within_tolerance"]),
        best_timesteps=int(select.selection.best_step),
        final_cost=float(task_env.attack_cost),
        wall_seconds=trained.wall_seconds,
    )
    if run.variant:
        metrics.update(variant=run.variant, clone_entropy=start_entropy)
    write_json(out_dir / METRICS_FILE, dict(metrics))
    return metrics
