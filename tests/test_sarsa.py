"""Robust Sarsa: sound interval bounds, a Q-fit that recovers a known Q, transitions paired with their
own successors, determinism, a regularizer that does what it says, and checkpoints that fail clearly."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from torch import nn

import ssmdp.rollout
from ssmdp.config import ConfigError, SarsaSettings, parse_params
from ssmdp.ibp import interval_bounds
from ssmdp.q_quality import comparable_states, q_comparison, quality_of, ranks, returns_to_go
from ssmdp.rollout import rollout
from ssmdp.sarsa import (
    QNetwork,
    Transitions,
    collect_transitions,
    fit_robust_sarsa,
    load_q,
    q_values,
    save_q,
)
from ssmdp.victim import CheckpointError

from helpers import TASK, tiny_params


def _settings(**override) -> SarsaSettings:
    base = {
        "hidden": [32, 32],
        "learning_rate": 3e-3,
        "batch_size": 32,
        "iterations": 200,
        "gamma": 0.9,
        "target_update": 50,
        "radius": 0.0,
        "ramp_fraction": 1.0,
        "weight": 0.0,
        "train_episodes": 1,
        "stochastic_episodes": 0,
        "attack_rates": [],
        "attacked_episodes": 0,
        "heldout_episodes": 1,
        "diagnostic": {"states": 1, "episodes": 1, "horizon": 1, "gamma": 0.9},
    }
    return SarsaSettings.model_validate({**base, **override})


def _chain(n: int = 20, episodes: int = 1) -> Transitions:
    """A deterministic chain x_0 → … → x_{n−1}, reward 1 a step, terminal at the end."""
    i = np.tile(np.arange(n), episodes)
    x = (2 * i / (n - 1) - 1).astype(np.float32)[:, None]
    x_next = (2 * np.minimum(i + 1, n - 1) / (n - 1) - 1).astype(np.float32)[:, None]
    a = np.zeros((len(i), 1), np.float32)
    return Transitions(
        x=x,
        action=a,
        reward=np.ones(len(i)),
        x_next=x_next,
        action_next=a,
        terminal=i == n - 1,
        episode=np.repeat(np.arange(episodes), n),
    )


def _random_transitions(n: int = 256, seed: int = 0) -> Transitions:
    """One-step episodes whose reward depends strongly on the action, so Q′ = r has a steep action slope."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3)).astype(np.float32)
    a = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
    reward = 5.0 * a[:, 0] - 3.0 * a[:, 1] + x[:, 0]
    return Transitions(
        x=x,
        action=a,
        reward=reward,
        x_next=x,
        action_next=a,
        terminal=np.ones(n, dtype=bool),
        episode=np.arange(n),
    )


# --- interval bound propagation -------------------------------------------------------------------


def _tanh_net() -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(6, 12), nn.Tanh(), nn.Sequential(nn.Linear(12, 8), nn.ReLU()), nn.Linear(8, 2)
    )


@pytest.mark.parametrize("radius", [0.01, 0.1, 0.5, 2.0])
@pytest.mark.parametrize("make", [lambda: QNetwork(4, 2, [16, 16]).net, _tanh_net])
def test_ibp_bounds_contain_the_network_on_the_box(radius, make):
    torch.manual_seed(0)
    net = make()
    centres = 2 * torch.randn(8, 6)
    with torch.no_grad():
        lb, ub = interval_bounds(net, centres - radius, centres + radius)
        for k in range(8):
            # Uniform points and corners of the box: ReLU nets take their extremes at corners.
            inside = centres[k] + radius * (2 * torch.rand(500, 6) - 1)
            corners = centres[k] + radius * torch.sign(torch.randn(500, 6))
            out = net(torch.cat([inside, corners]))
            assert (out >= lb[k] - 1e-5).all() and (out <= ub[k] + 1e-5).all()
    assert (ub - lb >= 0).all()


def test_action_bounds_contain_q_over_the_action_ball():
    torch.manual_seed(1)
    q = QNetwork(4, 3, [32, 32])
    x, a = torch.randn(10, 4), torch.rand(10, 3) * 2 - 1
    with torch.no_grad():
        lb, ub = q.action_bounds(x, a, 0.2)
        for _ in range(200):
            val = q(x, a + 0.2 * (2 * torch.rand(10, 3) - 1))
            assert (val >= lb - 1e-5).all() and (val <= ub + 1e-5).all()


def test_ibp_is_exact_at_radius_zero():
    torch.manual_seed(2)
    q = QNetwork(5, 2, [16, 16])
    x, a = torch.randn(20, 5), torch.randn(20, 2)
    with torch.no_grad():
        lb, ub = q.action_bounds(x, a, 0.0)
        val = q(x, a)
        lb_t, ub_t = interval_bounds(_tanh_net(), torch.ones(3, 6), torch.ones(3, 6))
    assert torch.equal(lb, ub) and torch.allclose(lb, val, atol=1e-6, rtol=0)
    assert torch.equal(lb_t, ub_t)


def test_ibp_refuses_what_it_cannot_bound():
    with pytest.raises(TypeError, match="Sigmoid"):
        interval_bounds(nn.Sequential(nn.Linear(2, 2), nn.Sigmoid()), torch.zeros(1, 2), torch.ones(1, 2))
    with pytest.raises(TypeError, match=r"nn\.Sequential"):
        interval_bounds(nn.Linear(2, 2), torch.zeros(1, 2), torch.ones(1, 2))
    net = nn.Sequential(nn.Linear(2, 1))
    with pytest.raises(ValueError, match="shape"):
        interval_bounds(net, torch.zeros(1, 2), torch.ones(2, 2))
    with pytest.raises(ValueError, match="exceeds"):
        interval_bounds(net, torch.ones(1, 2), torch.zeros(1, 2))


# --- fitting --------------------------------------------------------------------------------------


def test_sarsa_recovers_the_q_of_a_chain():
    n, gamma = 20, 0.9
    t = _chain(n)
    settings = _settings(iterations=3000, target_update=50, gamma=gamma)
    q, history = fit_robust_sarsa(t, settings, seed=0)
    true = (1 - gamma ** (n - np.arange(n))) / (1 - gamma)  # Σ_{k < n−i} γ^k, from 1 to 8.8
    err = np.abs(q_values(q, t.x, t.action) - true)
    # 60 target refreshes ≥ the chain's 20 backups, so what is left is the MLP's fit error, which
    # the bootstrap compounds over ~1/(1−γ) = 10 steps: measured 0.17 at most (0.01–0.07 for other
    # seeds); 0.3 is 3.5 % of the largest Q, far below the 1–8.8 spread it must resolve.
    assert err.max() < 0.3 and err.mean() < 0.1
    assert [row["step"] for row in history][-1] == 3000
    assert set(history[0]) >= {"step", "td_loss", "robust_loss", "radius"}


def test_fit_is_deterministic():
    t = _random_transitions()
    settings = _settings(iterations=60, target_update=20, radius=0.1, weight=0.5, ramp_fraction=0.5)
    (q1, h1), (q2, h2) = (fit_robust_sarsa(t, settings, seed=3) for _ in range(2))
    q3, _ = fit_robust_sarsa(t, settings, seed=4)
    s1, s2, s3 = q1.state_dict(), q2.state_dict(), q3.state_dict()
    assert all(torch.equal(s1[k], s2[k]) for k in s1)
    assert not all(torch.equal(s1[k], s3[k]) for k in s1)
    assert h1 == h2


def test_radius_ramps_linearly_then_holds():
    settings = _settings(iterations=200, radius=0.3, weight=0.1, ramp_fraction=0.5)
    _, history = fit_robust_sarsa(_random_transitions(64), settings, seed=0)
    radius = {row["step"]: row["radius"] for row in history}
    assert radius[50] == pytest.approx(0.15)
    assert radius[100] == pytest.approx(0.3) and radius[200] == pytest.approx(0.3)


def test_regularizer_flattens_q_over_the_action_ball():
    t = _random_transitions()
    x, a = torch.as_tensor(t.x), torch.as_tensor(t.action)

    def spread(weight: float) -> float:
        settings = _settings(iterations=600, target_update=600, radius=0.3, weight=weight, ramp_fraction=0.5)
        q, _ = fit_robust_sarsa(t, settings, seed=0)
        with torch.no_grad():
            lb, ub = q.action_bounds(x, a, 0.3)
        return float((ub - lb).mean())

    plain, robust = spread(0.0), spread(10.0)
    # Q′ = r here has slopes 5 and −3 in the action: the true spread over the ball is 2·0.3·8 = 4.8.
    assert plain > 3.0
    assert robust < 0.5 * plain


# --- transitions ----------------------------------------------------------------------------------


def _short_time_limit(monkeypatch, steps: int) -> None:
    """Rollouts whose episodes are truncated after ``steps`` steps (unless they terminate first)."""

    def make(task: str, n: int) -> SyncVectorEnv:
        return SyncVectorEnv(
            [lambda: gym.make(task, max_episode_steps=steps) for _ in range(n)],
            autoreset_mode=AutoresetMode.DISABLED,
        )

    monkeypatch.setattr(ssmdp.rollout, "make_rollout_envs", make)


@pytest.mark.parametrize("time_limit", [None, 15])
def test_each_transition_is_paired_with_its_own_successor(victim, monkeypatch, time_limit):
    if time_limit is not None:
        _short_time_limit(monkeypatch, time_limit)
    seeds = [300_000 + k for k in range(5)]
    # Two slots for five episodes: episodes of different lengths interleave and slots get reused.
    t = collect_transitions(victim, TASK, seeds, n_envs=2)
    reference = rollout(victim, TASK, seeds, n_envs=2)

    ends = t.episode_ends()
    np.testing.assert_array_equal(np.bincount(t.episode), reference.lengths)
    np.testing.assert_allclose(t.episode_returns(), reference.returns)
    # Within an episode the successor is the next row; across an episode boundary it is not.
    np.testing.assert_array_equal(t.x_next[~ends], t.x[1:][~ends[:-1]])
    np.testing.assert_array_equal(t.action_next, victim.act(t.x_next))
    # The rollout acted in batches of another size: equal up to float summation order.
    np.testing.assert_allclose(t.action, victim.act(t.x), atol=1e-6, rtol=0)
    np.testing.assert_allclose(t.action_next[~ends], t.action[1:][~ends[:-1]], atol=1e-6, rtol=0)
    assert not t.terminal[~ends].any()
    lengths = np.bincount(t.episode)
    # Hopper ends an episode by termination or by the time limit; only termination is terminal.
    limit = time_limit or 1000
    assert (t.terminal[ends] == (lengths < limit)).all()
    if time_limit is not None:
        assert (~t.terminal[ends]).any(), "expected at least one truncated episode"


def test_transitions_check_their_rows():
    t = _chain(5, episodes=2)
    with pytest.raises(ValueError, match="rows"):
        Transitions(**{**t.__dict__, "reward": t.reward[:-1]})
    with pytest.raises(ValueError, match="grouped by episode"):
        Transitions(**{**t.__dict__, "episode": t.episode[::-1].copy()})


# --- q_quality ------------------------------------------------------------------------------------


def q_quality(q, transitions, gamma, horizon=None) -> dict:
    """The sarsa stage's on-policy check, as its metrics report it."""
    return quality_of(*q_comparison(q, transitions, gamma, horizon))


class _Lookup(QNetwork):
    """A Q′ that reads its value from a table indexed by x (the row number), to check bookkeeping."""

    def __init__(self, values: np.ndarray):
        super().__init__(1, 1, [1])
        self.values = torch.as_tensor(values, dtype=torch.float32)

    def forward(self, x, a):
        return self.values[x[:, 0].long()]


def test_returns_to_go_restart_at_episode_boundaries():
    t = _chain(3, episodes=2)
    np.testing.assert_allclose(returns_to_go(t, 0.5), [1.75, 1.5, 1.0] * 2)


def test_q_quality_drops_the_tail_of_truncated_episodes_only():
    gamma = 0.9  # default horizon ⌈ln 0.01 / ln 0.9⌉ = 44: the tail then weighs 0.9^44 < 1 %
    chain = _chain(60, episodes=2)
    row = np.arange(120, dtype=np.float32)[:, None]  # x = row number, for the lookup table
    terminal = chain.terminal.copy()
    terminal[119] = False  # episode 1 hits the time limit instead
    t = Transitions(**{**chain.__dict__, "x": row, "x_next": row, "terminal": terminal})
    g = returns_to_go(t, gamma)
    res = q_quality(_Lookup(g), t, gamma)
    assert (res["horizon"], res["n"]) == (44, 60 + 16)  # the truncated episode loses its last 44
    assert res["pearson"] == pytest.approx(1.0) and res["spearman"] == pytest.approx(1.0)
    assert res["mae"] == pytest.approx(0.0, abs=1e-5)
    keep = comparable_states(t, gamma)  # the states the notebook's scatter shows
    assert keep[:60].all() and keep[60:76].all() and not keep[76:].any()
    assert q_quality(_Lookup(g), t, gamma, horizon=10)["n"] == 110
    assert q_quality(_Lookup(g), t, gamma, horizon=0)["n"] == 120
    with pytest.raises(ValueError, match="only 0 states"):
        q_quality(_Lookup(g[60:]), Transitions(**{k: v[60:] for k, v in t.__dict__.items()}), gamma, 60)
    shifted = _Lookup(g + 1.0)
    assert q_quality(shifted, t, gamma)["bias"] == pytest.approx(1.0, abs=1e-5)


def test_q_quality_on_a_fitted_chain_and_spearman_ties():
    t = _chain(20, episodes=2)
    q, _ = fit_robust_sarsa(t, _settings(iterations=1500, target_update=50), seed=0)
    res = q_quality(q, t, 0.9)
    assert res["n"] == 40 and res["pearson"] > 0.99 and res["spearman"] > 0.99
    with pytest.raises(ValueError, match="gamma"):
        q_quality(q, t, 1.0)
    np.testing.assert_array_equal(ranks(np.array([3.0, 1.0, 1.0, 2.0])), [3.0, 0.5, 0.5, 2.0])


# --- q_values, checkpoints ------------------------------------------------------------------------


def test_q_values_checks_shapes():
    q = QNetwork(3, 2, [8])
    assert q_values(q, np.zeros((4, 3)), np.zeros((4, 2))).shape == (4,)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        q_values(q, np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="a must"):
        q_values(q, np.zeros((4, 3)), np.zeros((3, 2)))


def test_save_load_round_trip(tmp_path):
    torch.manual_seed(0)
    q = QNetwork(11, 3, [16, 8])
    path = save_q(q, tmp_path / "sub" / "q.pt")
    assert [p.name for p in path.parent.iterdir()] == ["q.pt"]  # no temporary left behind
    loaded = load_q(path, obs_dim=11, act_dim=3)
    assert loaded.hidden == [16, 8]
    x, a = np.random.default_rng(0).normal(size=(5, 11)), np.random.default_rng(1).normal(size=(5, 3))
    np.testing.assert_array_equal(q_values(loaded, x, a), q_values(q, x, a))
    # The same network gives the same bytes (DVC hashes them), whatever temporary name the save used.
    again = save_q(q, tmp_path / "other" / "q.pt")
    assert again.read_bytes() == path.read_bytes()


def test_load_errors(tmp_path):
    with pytest.raises(CheckpointError, match="missing"):
        load_q(tmp_path / "nope.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_q(garbage)
    good = save_q(QNetwork(11, 3, [16]), tmp_path / "q.pt")
    cut = tmp_path / "cut.pt"
    cut.write_bytes(good.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="not a readable"):
        load_q(cut)
    with pytest.raises(CheckpointError, match="obs_dim=11, expected 17"):
        load_q(good, obs_dim=17)
    with pytest.raises(CheckpointError, match="act_dim=3, expected 6"):
        load_q(good, act_dim=6)
    wrong = tmp_path / "wrong.pt"
    payload = torch.load(good, weights_only=True)
    torch.save({**payload, "hidden": [8]}, wrong)
    with pytest.raises(CheckpointError, match="do not fit"):
        load_q(wrong)
    torch.save([1, 2, 3], wrong)
    with pytest.raises(CheckpointError, match="needs the keys"):
        load_q(wrong)


# --- config ---------------------------------------------------------------------------------------


def _bad(mutate, *fragments: str) -> None:
    raw = copy.deepcopy(tiny_params())
    mutate(raw["sarsa"])
    with pytest.raises(ConfigError) as info:
        parse_params(raw)
    for fragment in fragments:
        assert fragment in str(info.value)


def test_sarsa_config_accepts_repo_and_tiny_values():
    assert parse_params(tiny_params()).sarsa.iterations == 50
    assert parse_params(tiny_params()).sarsa.weight > 0


@pytest.mark.parametrize(
    ("key", "value", "fragment"),
    [
        ("weight", -0.1, "greater than or equal to 0"),
        ("radius", -0.01, "greater than or equal to 0"),
        ("ramp_fraction", 0.0, "greater than 0"),
        ("ramp_fraction", 1.5, "less than or equal to 1"),
        ("hidden", [], "at least 1"),
        ("hidden", [16, 0], "greater than 0"),
        ("gamma", 1.0, "less than 1"),
        ("iterations", 0, "greater than 0"),
        ("learning_rate", "fast", "fast"),
        ("train_episodes", 0, "greater than 0"),
    ],
)
def test_sarsa_config_rejects_bad_values(key, value, fragment):
    _bad(lambda s: s.update({key: value}), f"sarsa.{key}", fragment)


def test_sarsa_config_cross_checks_and_typos():
    _bad(lambda s: s.update(target_update=51), "sarsa.target_update", "exceeds iterations=50", "got 51")
    _bad(lambda s: s.update(heldout_episodes=100_000), "sarsa", "exceeds 100000")
    _bad(lambda s: s.update(wieght=0.1), "sarsa.wieght", "Extra inputs")
    _bad(lambda s: s.pop("radius"), "sarsa.radius", "Field required")
