"""Burst-matched random timing, action-deviation timing and burst measurement."""

from __future__ import annotations

import numpy as np
import pytest

from ssmdp.timing_baselines import ActionDeviation, BurstRecorder, MarkovGate, mean_burst_length


def _run(gate, steps: int, n: int) -> np.ndarray:
    x = np.zeros((n, 3))
    return np.stack([gate.decide(x, x) for _ in range(steps)], axis=1)  # (slots, steps)


@pytest.mark.parametrize(("rate", "burst"), [(0.05, 1.5), (0.2, 7.4), (0.5, 3.0), (0.7, 2.5)])
def test_markov_gate_has_its_rate_and_mean_burst(rate, burst):
    g = _run(MarkovGate(rate, burst, seed=0), steps=20_000, n=8)
    assert g.mean() == pytest.approx(rate, abs=0.01)
    assert mean_burst_length(list(g)) == pytest.approx(burst, rel=0.05)


def test_markov_gate_with_bursts_of_one_is_iid():
    g = _run(MarkovGate(0.3, 1 / 0.7, seed=1), steps=20_000, n=4)
    # P(attack | attacked before) = P(attack | not) = rate: no memory.
    prev, now = g[:, :-1].ravel(), g[:, 1:].ravel()
    assert now[prev == 1].mean() == pytest.approx(0.3, abs=0.02)
    assert now[prev == 0].mean() == pytest.approx(0.3, abs=0.02)


def test_markov_gate_is_seeded():
    a, b = _run(MarkovGate(0.2, 4, seed=3), 500, 4), _run(MarkovGate(0.2, 4, seed=3), 500, 4)
    assert (a == b).all() and not (a == _run(MarkovGate(0.2, 4, seed=4), 500, 4)).all()


@pytest.mark.parametrize(("rate", "burst"), [(0.0, 2), (1.0, 2), (0.2, 0.5), (0.8, 3.0)])
def test_markov_gate_rejects_impossible_settings(rate, burst):
    with pytest.raises(ValueError, match=r"rate|mean_burst"):
        MarkovGate(rate, burst, seed=0)


def test_mean_burst_length_counts_runs():
    assert mean_burst_length([np.array([1, 1, 0, 1, 0, 0, 1, 1, 1])]) == pytest.approx(6 / 3)
    assert mean_burst_length([np.array([0, 1]), np.array([1, 1, 1, 1])]) == pytest.approx(5 / 2)
    assert np.isnan(mean_burst_length([np.zeros(5, dtype=int)]))


def test_action_deviation_gates_on_the_victims_action_change(victim, adversary):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(64, victim.obs_dim)).astype(np.float32)
    delta = adversary.perturb(x)
    gate = ActionDeviation(victim, 0.0)
    score = gate.score(x, delta)
    expected = np.linalg.norm(victim.act(x + delta) - victim.act(x), axis=1)
    np.testing.assert_allclose(score, expected)
    beta = float(np.median(score))
    np.testing.assert_array_equal(ActionDeviation(victim, beta).decide(x, delta), score > beta)
    assert ActionDeviation(victim, -np.inf).decide(x, delta).all()
    assert not ActionDeviation(victim, np.inf).decide(x, delta).any()
    with pytest.raises(ValueError, match="nan"):
        ActionDeviation(victim, float("nan"))


def test_burst_recorder_keeps_each_episodes_decisions(victim, adversary):
    from ssmdp.rollout import rollout

    rec = BurstRecorder()
    gate = MarkovGate(0.3, 3.0, seed=0)
    res = rollout(victim, "Hopper-v5", [0, 1, 2], adversary=adversary, gate=gate, n_envs=2, on_step=rec)
    decisions = rec.decisions()
    assert [len(d) for d in decisions] == res.lengths.tolist()
    assert [int(d.sum()) for d in decisions] == res.attacked_steps.tolist()
