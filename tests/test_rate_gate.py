"""The rate-targeted gate: its features, the TFA clone, dual ascent on the rate, its artefact."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from stable_baselines3.common.env_util import make_vec_env

from ssmdp.config import PPOSettings
from ssmdp.gates import Tentative
from ssmdp.rate_gate import (
    DualAscentSelection,
    GateFeatures,
    RateGate,
    RateGateRun,
    RateSSMDP,
    clone,
    collect_tentative_decisions,
    train_rate_gate,
    within_tolerance,
)
from ssmdp.rollout import rollout
from ssmdp.victim import CheckpointError

from helpers import TASK, tiny_params


def q_function(x: np.ndarray, a: np.ndarray) -> np.ndarray:
    """A known Q′: the victim's actions far from a fixed point are worth less."""
    return -((a - 0.3) ** 2).sum(axis=1) + 0.01 * x[:, 0]


@pytest.fixture
def tentative(victim):
    return Tentative(q_function, victim, 0.0)


def test_within_tolerance_takes_the_looser_bound():
    assert within_tolerance(0.0699, 0.05, absolute=0.02, relative=0.2)  # 0.02 absolute
    assert not within_tolerance(0.0701, 0.05, absolute=0.02, relative=0.2)
    assert within_tolerance(0.55, 0.7, absolute=0.02, relative=0.25)  # 0.175 relative
    assert not within_tolerance(0.5, 0.7, absolute=0.02, relative=0.25)


def test_features_centre_the_q_gap_and_the_ss_mdp_shows_them(victim, adversary, tentative):
    features = GateFeatures(tentative, beta=0.1, scale=2.0)
    x = np.random.default_rng(0).normal(size=(5, victim.obs_dim)).astype(np.float32)
    delta = adversary.perturb(x)
    obs = features(x, delta)
    np.testing.assert_allclose(obs[:, : victim.obs_dim], x)
    np.testing.assert_allclose(obs[:, victim.obs_dim : -1], delta)
    np.testing.assert_allclose(obs[:, -1], (tentative.tentative(x, delta) - 0.1) / 2.0, rtol=1e-5)

    env = RateSSMDP(make_vec_env(TASK, n_envs=2, seed=0), victim, adversary, features)
    shown = env.reset()
    assert shown.shape == (2, 2 * victim.obs_dim + 1) == (2, *env.observation_space.shape)
    np.testing.assert_allclose(shown, features(env._x, adversary.perturb(env._x)), rtol=1e-6)
    env.close()


def test_clone_learns_the_tentative_threshold(victim, adversary, tentative):
    """Cloned on the TFA's own decisions, the gate decides as the TFA does on new states."""
    seeds = list(range(4))
    t = []
    rollout(victim, TASK, seeds, adversary=adversary, gate=tentative, n_envs=2,
            on_step=lambda s: t.append(tentative.tentative(s.x, s.delta)))  # fmt: skip
    t = np.concatenate(t)
    beta, scale = float(np.quantile(t, 0.8)), float(t.std())
    features = GateFeatures(tentative, beta, scale)
    data = collect_tentative_decisions(victim, TASK, adversary, features, seeds, n_envs=2)
    assert 0.05 < data["actions"].mean() < 0.6  # both decisions present
    run = _run(beta, scale, timesteps=128)
    from ssmdp.ppo import build_ppo
    from ssmdp.rate_gate import RateSSMDP as Env

    env = Env(make_vec_env(TASK, n_envs=2, seed=0), victim, adversary, features)
    model = build_ppo(run.ppo, env, seed=0)
    agreement = clone(model.policy, data, iterations=400, learning_rate=3e-3, batch_size=256, seed=0)
    assert agreement > 0.95
    held_out = collect_tentative_decisions(victim, TASK, adversary, features, [10, 11], n_envs=2)
    gate = RateGate(model.policy, features)
    x = held_out["obs"][:, : victim.obs_dim]
    delta = held_out["obs"][:, victim.obs_dim : -1]
    assert (gate.decide(x, delta) == held_out["actions"]).mean() > 0.9
    env.close()


def _run(beta: float, scale: float, timesteps: int, target: float = 0.1, lr: float = 2.0) -> RateGateRun:
    ppo = PPOSettings.model_validate(tiny_params()["gate"]["ppo"])
    return RateGateRun(
        target_rate=target, seed=0, beta=beta, scale=scale, ppo=ppo, timesteps=timesteps,
        dual_learning_rate=lr, initial_cost=0.5, eval_every=128, selection_seeds=(500000, 500001),
        absolute_tolerance=0.02, relative_tolerance=0.2, clone_iterations=50, clone_learning_rate=1e-3,
        clone_batch_size=64,
    )  # fmt: skip


def test_dual_ascent_moves_the_cost_by_the_rate_gap_and_the_artefact_loads(
    tmp_path, victim, adversary, tentative
):
    features = GateFeatures(tentative, beta=-1e9, scale=1.0)  # the TFA here attacks every step
    data = collect_tentative_decisions(victim, TASK, adversary, features, [0], n_envs=2)
    run = _run(features.beta, features.scale, timesteps=512)
    metrics = train_rate_gate(TASK, run, victim, adversary, tentative, "q" * 64, data, tmp_path, 2)

    costs = pd.read_csv(tmp_path / "costs.csv")
    assert len(costs) == 512 // (run.ppo.n_envs * run.ppo.n_steps)
    cost = run.initial_cost
    for row in costs.itertuples():  # λ ← max(0, λ + η (ρ̂ − ρ)) after every rollout, exactly
        cost = max(0.0, cost + run.dual_learning_rate * (row.rollout_attack_rate - run.target_rate))
        assert row.attack_cost == pytest.approx(cost)
    assert costs["rollout_attack_rate"].iloc[0] > 0.5 and costs["attack_cost"].iloc[0] > run.initial_cost
    assert metrics["final_cost"] == pytest.approx(cost)

    curve = pd.read_csv(tmp_path / "curve.csv")
    assert curve["timesteps"].iloc[0] == 0  # the cloned start is scored
    kept = curve[curve["timesteps"] == metrics["best_timesteps"]].iloc[0]
    in_tolerance = curve[curve["within_tolerance"]]
    if len(in_tolerance):  # the kept one is the lowest return among those that meet the rate
        assert kept["return_mean"] == in_tolerance["return_mean"].min()
    else:  # or the closest rate
        gaps = (curve["attack_rate"] - run.target_rate).abs()
        assert abs(kept["attack_rate"] - run.target_rate) == gaps.min()

    gate = RateGate.load(tmp_path, victim, adversary, tentative, "q" * 64)
    res = rollout(victim, TASK, list(run.selection_seeds), adversary=adversary, gate=gate, n_envs=2)
    assert res.attack_rates.mean() == pytest.approx(kept["attack_rate"])
    with pytest.raises(CheckpointError, match="q_sha256"):
        RateGate.load(tmp_path, victim, adversary, tentative, "p" * 64)


def test_a_plain_gate_artefact_is_no_rate_gate(tmp_path, victim, adversary, tentative):
    from ssmdp.gate_training import save_gate
    from ssmdp.ppo import build_ppo
    from ssmdp.ss_mdp import SSMDP

    ppo = PPOSettings.model_validate(tiny_params()["gate"]["ppo"])
    model = build_ppo(ppo, SSMDP(make_vec_env(TASK, n_envs=1, seed=0), victim, adversary), seed=0)
    save_gate(model, tmp_path, victim, adversary, show_delta=False)
    with pytest.raises(CheckpointError, match="observes"):
        RateGate.load(tmp_path, victim, adversary, tentative, "q" * 64)


# --- the variants: a sampled gate, λ at the reward's scale, a tempered start ----------------------


def _cloned_policy(victim, adversary, features, seeds, label_smoothing=0.0):
    from ssmdp.ppo import build_ppo

    data = collect_tentative_decisions(victim, TASK, adversary, features, seeds, n_envs=2)
    env = RateSSMDP(make_vec_env(TASK, n_envs=2, seed=0), victim, adversary, features)
    model = build_ppo(_run(features.beta, features.scale, timesteps=128).ppo, env, seed=0)
    clone(model.policy, data, iterations=200, learning_rate=3e-3, batch_size=256, seed=0,
          label_smoothing=label_smoothing)  # fmt: skip
    env.close()
    return model.policy, data


def test_label_smoothing_tempers_the_clone(victim, adversary, tentative):
    from ssmdp.rate_gate import clone_entropy

    features = GateFeatures(tentative, beta=0.0, scale=1.0)
    sharp, data = _cloned_policy(victim, adversary, features, [0, 1])
    tempered, _ = _cloned_policy(victim, adversary, features, [0, 1], label_smoothing=0.4)
    assert 0.0 <= clone_entropy(sharp, data) < clone_entropy(tempered, data) <= np.log(2) + 1e-6


def test_a_sampled_gate_draws_from_its_policy_reproducibly(victim, adversary, tentative):
    import torch

    features = GateFeatures(tentative, beta=0.0, scale=1.0)
    policy, data = _cloned_policy(victim, adversary, features, [0, 1], label_smoothing=0.6)
    x, delta = data["obs"][:, : victim.obs_dim], data["obs"][:, victim.obs_dim : -1]
    first, again = (
        RateGate(policy, features, 7).decide(x, delta),
        RateGate(policy, features, 7).decide(x, delta),
    )
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, RateGate(policy, features, 8).decide(x, delta))
    with torch.no_grad():
        p = policy.get_distribution(torch.as_tensor(data["obs"])).distribution.probs[:, 1].numpy()
    assert abs(first.mean() - p.mean()) < 4 * np.sqrt(p.mean() * (1 - p.mean()) / len(p)) + 1e-3
    deterministic = RateGate(policy, features).decide(x, delta)
    np.testing.assert_array_equal(deterministic, (p > 0.5).astype(deterministic.dtype))


def test_a_variant_is_recorded_and_the_plain_gate_is_unchanged(victim):
    from dataclasses import replace

    from ssmdp.rates import gate_run

    plain = _run(0.0, 1.0, timesteps=128)
    assert plain.variant == {}
    sampled = replace(plain, sampling_seed=3, dual_scale="clean_reward_per_step", cost_unit=3.3)
    assert sampled.variant == {"acting": "sampled", "dual_scale": "clean_reward_per_step",
                               "label_smoothing": 0.0, "dual_rate": "step", "cost_unit": 3.3,
                               "sampling_seed": 3}  # fmt: skip
    assert replace(plain, dual_rate="episode").variant["dual_rate"] == "episode"

    from ssmdp.config import parse_params

    raw = tiny_params()
    raw["rates"]["gate"].update(acting="deterministic", dual_scale="reward", dual_rate="step")
    raw["rates"]["clone"]["label_smoothing"] = 0.0
    choice = {"target_rate": 0.1, "beta": 0.5}
    clone_info = {"scale": 2.0, "reward_per_step": -3.0}
    run = gate_run(parse_params(raw), TASK, choice, clone_info, seed=1)
    assert run.cost_unit == 1.0 and run.sampling_seed is None and run.variant == {}
    raw["rates"]["gate"].update(dual_scale="clean_reward_per_step", acting="sampled")
    run = gate_run(parse_params(raw), TASK, choice, clone_info, seed=1)
    assert run.cost_unit == 3.0 and run.sampling_seed == raw["seeds"]["timing_control"] + 50_000 + 1


def test_the_low_targets_of_the_named_tasks_get_the_long_runs():
    from ssmdp.config import parse_params
    from ssmdp.rates import gate_run

    raw = tiny_params()
    raw["rates"]["gate"].update(
        timesteps={TASK: 256},
        eval_every=128,
        long_runs={"up_to_rate": 0.1, "timesteps": {TASK: 512}, "eval_every": 64},
    )
    params = parse_params(raw)
    clone_info = {"scale": 2.0, "reward_per_step": 3.0}
    budgets = {
        rate: (run.timesteps, run.eval_every)
        for rate in (0.05, 0.1, 0.2)
        for run in [gate_run(params, TASK, {"target_rate": rate, "beta": 0.5}, clone_info, seed=1)]
    }
    assert budgets == {0.05: (512, 64), 0.1: (512, 64), 0.2: (256, 128)}
    raw["rates"]["gate"]["long_runs"]["timesteps"] = {}  # no task named: every run keeps its budget
    run = gate_run(parse_params(raw), TASK, {"target_rate": 0.05, "beta": 0.5}, clone_info, seed=1)
    assert (run.timesteps, run.eval_every) == (256, 128)


def _dual(rate: str) -> DualAscentSelection:
    from types import SimpleNamespace

    env = SimpleNamespace(num_envs=2, attack_cost=0.0)
    dual = DualAscentSelection(env, 0.1, 1.0, 0.0, rate, every=10**9, evaluate=None, save=None)
    # Env 0: an episode of 2 steps, both attacked, then 2 unattacked steps of the next; env 1: 4
    # steps, one attacked, no episode ends. Per step 3/8; per ended episode 1.0.
    steps = [
        ([1, 0], [False, False]),
        ([1, 1], [True, False]),
        ([0, 0], [False, False]),
        ([0, 0], [False, False]),
    ]
    for actions, dones in steps:
        dual.locals = {"actions": np.array(actions), "dones": np.array(dones)}
        dual._on_step()
    dual.model = SimpleNamespace(rollout_buffer=SimpleNamespace(actions=np.array([s[0] for s in steps])))
    return dual


def test_the_dual_step_reads_the_rate_a_target_names():
    assert _dual("step").rollout_rate() == pytest.approx(3 / 8)
    episode = _dual("episode")
    assert episode.rollout_rate() == pytest.approx(1.0)  # the episode that ended
    episode._ended = []  # none ended: the running episodes' shares, 0/2 and 1/4
    assert episode.rollout_rate() == pytest.approx(np.mean([0.0, 0.25]))
    state = episode.state()
    assert state["episode_attacked"] == [0.0, 1.0] and state["episode_steps"] == [2.0, 4.0]
    with pytest.raises(ValueError, match="unknown dual rate"):
        _dual("both")
