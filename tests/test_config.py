"""Every bad value in params.yaml fails before work starts, naming the key and the value."""

from __future__ import annotations

import copy

import pytest
import yaml
from conftest import REPO, tiny_params

from ssmdp.config import ConfigError, episode_seeds, load_params, parse_params


def _bad(mutate, *fragments: str) -> None:
    raw = copy.deepcopy(tiny_params())
    mutate(raw)
    with pytest.raises(ConfigError) as info:
        parse_params(raw)
    for fragment in fragments:
        assert fragment in str(info.value)


def test_repo_params_are_valid():
    params = load_params(REPO / "params.yaml")
    assert set(params.tasks) == {"Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5"}
    assert params.epsilon["Hopper-v5"] == 0.075


def test_tiny_params_are_valid():
    assert parse_params(tiny_params()).victim.timesteps == {"Hopper-v5": 256}
    assert parse_params(tiny_params("Ant-v5")).epsilon == {"Ant-v5": 0.15}


def test_unknown_task():
    _bad(lambda r: r.update(tasks=["Hoper-v5"]), "tasks", "Hoper-v5", "Hopper-v5, HalfCheetah-v5")


@pytest.mark.parametrize("eps", [0.0, -0.1, 1.0, 1.5])
def test_epsilon_out_of_range(eps):
    _bad(lambda r: r["epsilon"].update({"Hopper-v5": eps}), "epsilon.Hopper-v5", repr(eps))


def test_epsilon_missing_for_a_task():
    _bad(lambda r: r.update(epsilon={}), "epsilon", "no value for Hopper-v5")


@pytest.mark.parametrize("steps", [0, -5])
def test_non_positive_timesteps(steps):
    _bad(
        lambda r: r["victim"]["timesteps"].update({"Hopper-v5": steps}),
        "victim.timesteps.Hopper-v5",
        "greater than 0",
    )


def test_non_positive_episodes():
    _bad(lambda r: r["victim"].update(final_episodes=0), "victim.final_episodes", "greater than 0")


def test_unknown_key_is_a_typo():
    _bad(lambda r: r["victim"].update(eval_evry=10), "victim.eval_evry", "Extra inputs are not permitted")
    _bad(lambda r: r.update(epsion={}), "epsion")


def test_wrong_type_is_not_coerced():
    _bad(
        lambda r: r["victim"]["timesteps"].update({"Hopper-v5": "1e6"}), "victim.timesteps.Hopper-v5", "'1e6'"
    )
    _bad(lambda r: r["victim"]["ppo"].update(learning_rate="fast"), "victim.ppo.learning_rate")


def test_overlapping_seed_ranges():
    _bad(lambda r: r["seeds"].update(search=5, evaluation=10), "seeds.search=5", "seeds.evaluation=10")


def test_missing_key_has_no_silent_default():
    _bad(lambda r: r["victim"]["ppo"].pop("gamma"), "victim.ppo.gamma", "Field required")


def test_adversary_scan_overrides_are_checked():
    task = "Hopper-v5"
    _bad(lambda r: r["adversary"].update(scan={task: []}), f"adversary.scan.{task}")
    _bad(lambda r: r["adversary"].update(scan={}), "adversary.scan: no value for Hopper-v5")
    _bad(lambda r: r["adversary"].update(scan={"Pong-v5": [{}]}), "adversary.scan: unknown task")
    _bad(lambda r: r["adversary"].update(scan={task: [{"learning_rat": 1e-3}]}), "learning_rat")
    _bad(lambda r: r["adversary"].update(scan={task: [{"learning_rate": -1.0}]}), "learning_rate")
    lrs = [s.learning_rate for s in parse_params(tiny_params()).adversary.scan_settings(task)]
    assert lrs == [3e-4, 1e-3]


def test_not_a_mapping_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="mapping"):
        parse_params([1, 2])
    with pytest.raises(ConfigError, match="not found"):
        load_params(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("tasks: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_params(bad)


def test_victim_overrides_are_checked():
    _bad(
        lambda r: r["victim"]["overrides"].update({"Hopper-v5": {"log_std": -1.0}}),
        "overrides.Hopper-v5",
        "log_std",
    )
    _bad(lambda r: r["victim"]["overrides"].update({"Hopper-v5": {"n_epochs": 0}}), "n_epochs")
    raw = tiny_params()
    raw["victim"]["overrides"]["Hopper-v5"] = {"log_std_init": -1.0, "net_arch": [32]}
    ppo = parse_params(raw).victim.ppo_for("Hopper-v5")
    assert ppo.log_std_init == -1.0 and ppo.net_arch == [32] and ppo.n_envs == raw["victim"]["ppo"]["n_envs"]


def test_frame_attack_tasks_must_be_a_subset():
    _bad(lambda r: r.update(frame_attack_tasks=["Ant-v5"]), "frame_attack_tasks", "not in tasks")


def test_episode_seeds():
    assert episode_seeds(900_000, 3) == [900_000, 900_001, 900_002]
    with pytest.raises(ConfigError):
        episode_seeds(0, 0)


def test_repo_params_round_trip_through_yaml():
    raw = yaml.safe_load((REPO / "params.yaml").read_text())
    assert parse_params(raw) == load_params(REPO / "params.yaml")
