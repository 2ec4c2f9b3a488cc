"""The adversary's warm start: the greedy teacher stays in the ε-ball and does what it says, the
distillation fits the student to it, and a warm-started scan run scores its start."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from stable_baselines3.common.env_util import make_vec_env

from ssmdp.attacks import OptimalAttack
from ssmdp.config import ConfigError, DistillSettings, PPOSettings, parse_params
from ssmdp.mdp import SAMDP
from ssmdp.ppo import build_ppo
from ssmdp.rollout import rollout
from ssmdp.victim import SB3Actor
from ssmdp.warm_start import EffortPGD, distill

from helpers import TASK, run_stage_notebook, tiny_params

EPS = 0.075


def _effort(victim, x: np.ndarray) -> np.ndarray:
    return (victim.act(x) ** 2).sum(axis=1)


def _states(victim, n: int = 64) -> np.ndarray:
    return np.random.default_rng(0).normal(size=(n, victim.obs_dim)).astype(np.float32)


def test_effort_pgd_stays_in_the_ball_and_raises_the_effort(victim):
    x = _states(victim)
    teacher = EffortPGD(victim, EPS, steps=10, seed=0)
    delta = teacher.perturb(x)
    assert delta.shape == x.shape and delta.dtype == np.float32
    assert np.abs(delta).max() <= np.float32(EPS)
    # The teacher's own random start (the same draw from the same seed), before any ascent step.
    start = (torch.rand(x.shape, generator=torch.Generator().manual_seed(0)) * 2 - 1).numpy() * EPS
    assert _effort(victim, x + delta).mean() > _effort(victim, x + start).mean()
    assert _effort(victim, x + delta).mean() > _effort(victim, x).mean()


@settings(max_examples=25, deadline=None)
@given(
    x=arrays(np.float32, st.tuples(st.integers(1, 6), st.just(11)), elements=st.floats(-1e6, 1e6, width=32)),
    eps=st.floats(1e-4, 0.99),
)
def test_effort_pgd_is_bounded_for_any_input(victim, x, eps):
    delta = EffortPGD(victim, eps, steps=2, seed=0).perturb(x)
    assert delta.shape == x.shape and np.abs(delta).max() <= eps


def test_effort_pgd_is_seeded_and_rejects_no_steps(victim):
    x = _states(victim, 8)
    np.testing.assert_array_equal(
        EffortPGD(victim, EPS, 3, seed=1).perturb(x), EffortPGD(victim, EPS, 3, seed=1).perturb(x)
    )
    with pytest.raises(ValueError, match="at least one step"):
        EffortPGD(victim, EPS, steps=0, seed=0)


def _settings(**override) -> DistillSettings:
    base = {
        "pgd_steps": 3,
        "rounds": 2,
        "episodes": 2,
        "iterations": 300,
        "learning_rate": 3e-3,
        "batch_size": 64,
    }
    return DistillSettings.model_validate({**base, **override})


def test_distill_fits_the_student_to_the_teacher(victim):
    ppo = PPOSettings.model_validate(tiny_params()["adversary"]["ppo"])
    model = build_ppo(ppo, SAMDP(make_vec_env(TASK, n_envs=2, seed=0), victim, EPS), seed=0)
    teacher = EffortPGD(victim, EPS, steps=3, seed=0)
    # Held-out states of the kind the student is fitted on: an episode under the teacher.
    seen = []
    rollout(victim, TASK, [600_200], adversary=teacher, n_envs=1, on_step=lambda s: seen.append(s.x))
    x = np.concatenate(seen)
    label = teacher.perturb(x) / EPS
    actor = SB3Actor(model.policy)

    def error() -> float:
        with torch.no_grad():
            return float(((actor(torch.as_tensor(x)).clamp(-1, 1).numpy() - label) ** 2).mean())

    before = error()
    records = distill(model, victim, TASK, teacher, _settings(), seed_base=600_000, n_envs=2)
    assert [r["collected_under"] for r in records] == ["teacher", "student"]
    assert records[1]["states"] > records[0]["states"] > 0  # DAgger keeps every round's states
    assert error() < 0.8 * before
    # The student is an attack in its own right, inside the ball.
    res = rollout(victim, TASK, [600_100], adversary=OptimalAttack(actor, EPS, victim.obs_dim), n_envs=1)
    assert res.attack_rates[0] == 1.0


def test_distill_settings_reject_bad_values():
    with pytest.raises(ValueError, match="exceeds"):
        _settings(rounds=3, episodes=40_000)
    raw = tiny_params()
    raw["adversary"]["warm_start"] = {}
    with pytest.raises(ConfigError, match=r"adversary\.warm_start: no value for Hopper-v5"):
        parse_params(raw)
    raw = tiny_params()
    raw["adversary"]["distill"]["pgd_steps"] = 0
    with pytest.raises(ConfigError, match=r"adversary\.distill\.pgd_steps"):
        parse_params(raw)


@pytest.mark.slow
def test_warm_started_adversary_notebook_scores_its_start(tmp_path, victim_dir, victim):
    params = tiny_params()
    params["adversary"]["warm_start"] = {TASK: True}
    out = tmp_path / "adversary"
    run_stage_notebook("02_adversary", tmp_path, params, victim_dir=str(victim_dir), out_dir=str(out))
    metrics = json.loads((out / "metrics.json").read_text())
    for run in metrics["scan"]:
        assert [r["round"] for r in run["distill"]] == [0, 1]
    curve = (out / "curve.csv").read_text().splitlines()
    assert sum(line.startswith("0,") for line in curve[1:]) == len(metrics["scan"])  # each run's start
    OptimalAttack.load(out, EPS, victim)
