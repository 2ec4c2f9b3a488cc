"""Training the Optimal Frame Attack's gate: SB3 PPO (Discrete(2)) in the SS-MDP of Lemma 1.

With λ = 0 the gate that always attacks *is* the Optimal Attack, so a good gate can only be
stronger. Training therefore starts next to it — the last layer's bias puts P(g = 1) at
``gate.init_attack_prob`` — and the checkpoint kept is the best on the ``seeds.gate_selection``
episodes, the untrained start (≈ OA) included. A gate with λ > 0 may instead start from a trained
gate (``start_from``), e.g. Table 1's, and then trades attacked steps for return from there.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from ssmdp.artefacts import save_sb3_artefact, victim_identity
from ssmdp.attacks import OptimalAttack
from ssmdp.config import Params
from ssmdp.envs import check_task
from ssmdp.gates import LearnedGate
from ssmdp.io import write_json
from ssmdp.layout import METRICS_FILE
from ssmdp.ppo import SelectBest, build_ppo, learn_and_record
from ssmdp.rollout import rollout
from ssmdp.seeds import episode_seeds
from ssmdp.ss_mdp import SSMDP
from ssmdp.victim import CheckpointError, Victim


def bias_towards_attack(policy: torch.nn.Module, attack_prob: float) -> None:
    """Set the gate's last layer so that, at the start, it attacks with probability ``attack_prob``.

    SB3 initialises the action head with tiny weights (orthogonal, gain 0.01), so the logits are
    ≈ the bias and the policy is ≈ the same at every x.
    """
    with torch.no_grad():
        head = policy.action_net
        head.bias.zero_()
        head.bias[1] = float(np.log(attack_prob / (1.0 - attack_prob)))


def save_gate(
    model, directory: str | Path, victim: Victim, adversary: OptimalAttack, show_delta: bool
) -> dict:
    """Write a gate artefact: ``model.zip`` (SB3's save), then its ``manifest.json`` naming the
    victim, the adversary (its ``model.zip``'s sha256), ε and ``show_delta``. Returns the manifest.

    ``victim`` and ``adversary`` are as :meth:`Victim.load` and :meth:`OptimalAttack.load` return them.
    """
    victim_identity(victim, "gate")  # a victim from Victim.load, before anything is written
    if adversary.sha256 is None:
        raise CheckpointError("a gate is saved for an adversary loaded with OptimalAttack.load (its sha256)")
    return save_sb3_artefact(
        model,
        directory,
        "gate",
        victim,
        adversary_sha256=adversary.sha256,
        epsilon=float(adversary.epsilon),
        show_delta=bool(show_delta),
    )


def train_gate(
    task: str,
    params: Params,
    victim_dir: str | Path,
    adversary_dir: str | Path,
    out_dir: str | Path,
    start_from: str | Path | None = None,
) -> dict:
    """Train the gate; write ``model.zip``, ``manifest.json``, ``metrics.json`` and ``curve.csv`` to
    ``out_dir``.

    Args:
        start_from: a gate artefact (for the same victim, adversary and ``show_delta``) whose
            policy — actor and critic — training starts from, with a fresh optimizer; default: the
            untrained policy with P(attack) = ``gate.init_attack_prob``. Either start is scored
            and can be the gate kept.
    """
    check_task(task)
    torch.set_num_threads(params.torch_threads)
    s = params.gate
    eps = params.epsilon[task]
    victim = Victim.load(victim_dir, task)
    adversary = OptimalAttack.load(adversary_dir, eps, victim)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seeds = episode_seeds(params.seeds.gate_selection, s.selection_episodes)
    seed = params.seeds.train

    venv = VecNormalize(
        SSMDP(
            make_vec_env(task, n_envs=s.ppo.n_envs, seed=seed), victim, adversary, s.attack_cost, s.show_delta
        ),
        norm_obs=False,
        norm_reward=True,
        gamma=s.ppo.gamma,
    )
    model = build_ppo(s.ppo, venv, seed=seed)
    if start_from is None:
        bias_towards_attack(model.policy, s.init_attack_prob)
    else:
        start = LearnedGate.load(start_from, victim, s.show_delta, adversary)
        try:
            model.policy.load_state_dict(start.policy.state_dict())
        except RuntimeError as err:  # another net_arch: missing, unexpected or misshapen weights
            raise CheckpointError(
                f"{start_from}: the gate to start from does not fit gate.ppo: {err}"
            ) from None

    def evaluate(m) -> dict:
        gate = LearnedGate(m.policy, s.show_delta)
        res = rollout(victim, task, seeds, adversary=adversary, gate=gate, n_envs=params.rollout_envs)
        summary = res.summary()
        # The selection score is the gate's objective: the return, minus λ per attacked step.
        cost = s.attack_cost * float((res.attacked_steps).mean())
        return {
            "score": summary["mean"] + cost,
            "return_mean": summary["mean"],
            "return_std": summary["std"],
            "attack_rate": summary["attack_rate"],
        }

    # The start is scored too, so the kept checkpoint is never worse than it (untrained: ≈ OA).
    select = SelectBest(
        s.eval_every,
        evaluate,
        lambda m: save_gate(m, out_dir, victim, adversary, s.show_delta),
        include_start=True,
    )
    trained = learn_and_record(
        model, s.timesteps[task], select, f"gate@{task} cost={s.attack_cost} seed={seed}", out_dir
    )
    curve, kept = trained.curve, trained.kept
    metrics = {
        "task": task,
        "epsilon": eps,
        "attack_cost": s.attack_cost,
        "show_delta": s.show_delta,
        "selection": {
            "mean": float(kept["return_mean"]),
            "std": float(kept["return_std"]),
            "attack_rate": float(kept["attack_rate"]),
            "episodes": s.selection_episodes,
            "episode_seeds": "seeds.gate_selection",
        },
        "start_selection_return": float(curve["return_mean"].iloc[0]),
        "best_timesteps": select.selection.best_step,
        "timesteps": int(model.num_timesteps),
        "wall_seconds": trained.wall_seconds,
    }
    write_json(out_dir / METRICS_FILE, metrics)
    return metrics
