"""The OFA frontier grid: a tiny λ × seed grid on a local Ray with 2 CPUs gives what the same runs give
one after another in this process (each run is seeded; where it ran changes nothing)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml

from ssmdp import frontier, gate_training
from ssmdp.attacks import OptimalAttack
from ssmdp.config import parse_params
from ssmdp.demo import tiny_params
from ssmdp.gates import LearnedGate
from ssmdp.victim import CheckpointError, Victim

from helpers import REPO, TASK, run_stage_notebook


@pytest.fixture(scope="module")
def made(tmp_path_factory, victim_dir):
    """A tiny adversary for the untrained test victim, and params with a 2 × 2 frontier grid."""
    root = tmp_path_factory.mktemp("frontier")
    raw = tiny_params(yaml.safe_load((REPO / "params.yaml").read_text()), TASK)
    raw["gate"]["frontier"] = {
        "tasks": [TASK],
        "attack_costs": {TASK: [0.0, 5.0]},
        "train_seeds": [1, 2],
        "timesteps": {TASK: 128},
        "selection_episodes": 3,
        "start": "untrained",
    }
    raw["evaluate"]["episodes"] = 2
    (root / "victim").symlink_to(victim_dir)
    run_stage_notebook("02_adversary", root, raw, victim_dir=str(victim_dir), out_dir=str(root / "adversary"))
    return root, parse_params(raw)


def test_grid_is_every_cost_with_every_seed(made):
    _, params = made
    runs = frontier.grid(TASK, params)
    assert [(r.attack_cost, r.seed) for r in runs] == [(0.0, 1), (0.0, 2), (5.0, 1), (5.0, 2)]
    p = frontier.run_params(params, TASK, runs[3])
    assert p.gate.attack_cost == 5.0 and p.seeds.train == 2 and p.gate.timesteps == {TASK: 128}
    assert p.gate.selection_episodes == 3 != params.gate.selection_episodes
    assert params.gate.attack_cost == 0.0  # the original is untouched


@pytest.mark.slow
def test_ray_grid_equals_the_same_runs_in_sequence(made, tmp_path):
    import ray

    root, params = made
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        parallel = frontier.run_grid(TASK, params, root, tmp_path / "ray")
    finally:
        ray.shutdown()
    sequential = [
        frontier.train_and_evaluate(TASK, params, str(root), r, str(tmp_path / "seq" / r.name))
        for r in frontier.grid(TASK, params)
    ]
    for a, b in zip(parallel, sequential, strict=True):
        assert (a["attack_cost"], a["seed"]) == (b["attack_cost"], b["seed"])
        np.testing.assert_array_equal(a["returns"], b["returns"])
        np.testing.assert_array_equal(a["attack_rates"], b["attack_rates"])
    points, episodes = frontier.summarize(TASK, params, parallel, root)
    assert list(points["attack_cost"]) == [0.0, 5.0] and (points["seeds"] == 2).all()
    assert len(episodes) == 4 * 2
    assert (points["ci_low"] <= points["return_mean"]).all() and (
        points["return_mean"] <= points["ci_high"]
    ).all()


def test_the_frontier_keeps_only_the_gates_of_its_grid(made, tmp_path, monkeypatch):
    _, params = made
    gates = tmp_path / "frontier" / "gates"
    (gates / "lambda=9-seed=1").mkdir(parents=True)  # a run of an earlier grid

    def fake_grid(task, p, data_dir, out_dir):
        results = []
        for r in frontier.grid(task, p):
            (out_dir / r.name).mkdir(parents=True, exist_ok=True)
            results.append(
                {"attack_cost": r.attack_cost, "seed": r.seed, "returns": [1.0], "attack_rates": [0.5]}
                | {"selection_return": 1.0, "best_timesteps": 0, "wall_seconds": 0.0}
            )
        return results

    monkeypatch.setattr(frontier, "run_grid", fake_grid)

    def fake_summarize(task, p, results, data_dir):
        controls = [
            {"attack_cost": r["attack_cost"], "seed": r["seed"], "random_return": 1.0} for r in results
        ]
        return frontier.pd.DataFrame(), frontier.pd.DataFrame(controls)

    monkeypatch.setattr(frontier, "summarize", fake_summarize)
    frontier.frontier_task(TASK, params, tmp_path, tmp_path / "frontier")
    assert sorted(p.name for p in gates.iterdir()) == sorted(r.name for r in frontier.grid(TASK, params))


def test_each_run_is_paired_with_random_timing_at_its_own_rate(made, monkeypatch):
    """Seeds of one λ that settle at different rates each get their own control: a control at the
    seeds' mean rate would measure the random-timing curve's bend, not the gates' timing."""
    import ssmdp.gates

    root, params = made
    rates = []

    class RecordingRandomGate(ssmdp.gates.RandomGate):
        def __init__(self, p, seed):
            rates.append((p, seed))
            super().__init__(p, seed=seed)

    monkeypatch.setattr(ssmdp.gates, "RandomGate", RecordingRandomGate)
    seeds = [900_000, 900_001]
    results = [
        {
            "attack_cost": 1.0,
            "seed": 1,
            "returns": [10.0, 20.0],
            "attack_rates": [0.1, 0.3],
            "episode_seeds": seeds,
        },
        {
            "attack_cost": 1.0,
            "seed": 2,
            "returns": [30.0, 50.0],
            "attack_rates": [0.9, 0.9],
            "episode_seeds": seeds,
        },
    ]
    points, episodes = frontier.summarize(TASK, params, results, root)
    assert [p for p, _ in rates] == pytest.approx([0.2, 0.9])
    assert len({s for _, s in rates}) == 2  # each control draws its own random timing
    (point,) = points.to_dict("records")
    assert point["attack_rate"] == pytest.approx(0.55)
    paired = episodes["return"] - episodes["random_return"]
    assert point["gain_mean"] == pytest.approx(paired.mean())
    assert point["random_return_mean"] == pytest.approx(episodes["random_return"].mean())


class _Started(Exception):
    pass


def _start_weights(monkeypatch, params, root, out, start_from=None) -> dict:
    """The gate policy's weights at the moment its training starts."""
    seen = {}

    def stop_at_start(model, *args, **kwargs):
        seen.update({k: v.clone() for k, v in model.policy.state_dict().items()})
        raise _Started  # nothing after the start is under test

    monkeypatch.setattr(gate_training, "learn_and_record", stop_at_start)
    with pytest.raises(_Started):
        gate_training.train_gate(
            TASK, params, root / "victim", root / "adversary", out, start_from=start_from
        )
    monkeypatch.undo()
    return seen


def test_a_gate_can_start_from_a_trained_gate(made, tmp_path, monkeypatch):
    root, params = made
    trained = params.model_copy(update={"seeds": params.seeds.model_copy(update={"train": 7})})
    gate_training.train_gate(TASK, trained, root / "victim", root / "adversary", tmp_path / "table1")
    victim = Victim.load(root / "victim", TASK)
    adversary = OptimalAttack.load(root / "adversary", params.epsilon[TASK], victim)
    table1 = LearnedGate.load(tmp_path / "table1", victim, params.gate.show_delta, adversary)
    table1 = table1.policy.state_dict()

    started = _start_weights(monkeypatch, params, root, tmp_path / "a", start_from=tmp_path / "table1")
    assert started.keys() == table1.keys()
    for name, weights in table1.items():
        assert torch.equal(started[name], weights), name
    untrained = _start_weights(monkeypatch, params, root, tmp_path / "b")
    assert not all(torch.equal(untrained[k], table1[k]) for k in table1)


def test_a_gate_of_another_shape_is_refused_as_a_start(made, tmp_path):
    root, params = made
    ppo = params.gate.ppo.model_copy(update={"net_arch": [8]})
    other = params.model_copy(update={"gate": params.gate.model_copy(update={"ppo": ppo})})
    gate_training.train_gate(TASK, other, root / "victim", root / "adversary", tmp_path / "small")
    with pytest.raises(CheckpointError, match=r"does not fit gate\.ppo"):
        gate_training.train_gate(
            TASK, params, root / "victim", root / "adversary", tmp_path / "out", start_from=tmp_path / "small"
        )
