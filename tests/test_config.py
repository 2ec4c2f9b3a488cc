"""Every bad value in params.yaml fails before work starts, naming the key by its full path."""

from __future__ import annotations

import math
from typing import Any, get_args

import pytest
import yaml

from ssmdp import demo
from ssmdp.config import (
    SEED_SPAN,
    TASKS,
    ConfigError,
    Task,
    load_params,
    parse_params,
)
from ssmdp.ppo import with_overrides
from ssmdp.seeds import episode_seeds

from helpers import REPO, tiny_params

NAN, INF = math.nan, math.inf
DELETE = object()  # as a value of `mutate`: remove the key


def real() -> dict:
    """The repo's params.yaml as loaded (a fresh copy each call)."""
    return yaml.safe_load((REPO / "params.yaml").read_text())


def mutate(path: str, value: Any, raw: dict | None = None) -> dict:
    """``raw`` (default: the real params) with the value at the dotted ``path`` set (or deleted)."""
    raw = real() if raw is None else raw
    *parents, last = path.split(".")
    node: Any = raw
    for key in parents:
        node = node[int(key)] if isinstance(node, list) else node[key]
    key = int(last) if isinstance(node, list) else last
    if value is DELETE:
        del node[key]
    else:
        node[key] = value
    return raw


def reported_keys(err: ConfigError) -> list[str]:
    """The key paths an ``invalid params`` message names, one per line."""
    return [line.strip().split(": ")[0] for line in str(err).splitlines()[1:]]


def assert_names(err: ConfigError, path: str) -> None:
    """``err`` reports ``path`` itself or a key inside it (``path.<...>``)."""
    keys = reported_keys(err)
    assert any(k == path or k.startswith(path + ".") for k in keys), f"{path} not in {keys}:\n{err}"


# (path to mutate, new value, key path the error must name, further text it must contain)
BAD = [
    # PPO overrides: one model for the scan's entries and the victim's overrides, errors in place
    ("adversary.scan.Hopper-v5.0", {"n_steps": 512.5}, "adversary.scan.Hopper-v5.0.n_steps", "integer"),
    ("adversary.scan.Hopper-v5.0.learning_rate", NAN, "adversary.scan.Hopper-v5.0.learning_rate", "finite"),
    ("adversary.scan.Hopper-v5.0.learning_rate", -1.0, "adversary.scan.Hopper-v5.0.learning_rate", ""),
    ("adversary.scan.Hopper-v5.1", {"learning_rat": 1e-3}, "adversary.scan.Hopper-v5.1.learning_rat", ""),
    ("adversary.scan.Hopper-v5.0", {"anneal_lr": 1}, "adversary.scan.Hopper-v5.0.anneal_lr", "boolean"),
    ("adversary.scan.Hopper-v5.0", {"batch_size": 8192}, "adversary.scan.Hopper-v5.0.batch_size", "rollout"),
    ("adversary.scan.Hopper-v5", [], "adversary.scan.Hopper-v5", "at least 1"),
    ("adversary.scan.Pong-v5", [{}], "adversary.scan.Pong-v5", "Hopper-v5"),
    ("victim.overrides.HalfCheetah-v5.net_arch", [], "victim.overrides.HalfCheetah-v5.net_arch", ""),
    ("victim.overrides.HalfCheetah-v5.net_arch", [256, 0], "victim.overrides.HalfCheetah-v5.net_arch.1", ""),
    ("victim.overrides.Hopper-v5", {"log_std": -1.0}, "victim.overrides.Hopper-v5.log_std", "Extra"),
    ("victim.overrides.Hopper-v5", {"log_std_init": INF}, "victim.overrides.Hopper-v5.log_std_init", ""),
    ("victim.overrides.Hopper-v5", {"n_epochs": 0}, "victim.overrides.Hopper-v5.n_epochs", ""),
    ("victim.overrides.Hopper-v5", {"activation": "gelu"}, "victim.overrides.Hopper-v5.activation", ""),
    # NaN and infinities, anywhere
    ("victim.ppo.learning_rate", NAN, "victim.ppo.learning_rate", "finite"),
    ("victim.ppo.learning_rate", INF, "victim.ppo.learning_rate", "finite"),
    ("victim.ppo.log_std_init", NAN, "victim.ppo.log_std_init", "finite"),
    ("gate.ppo.log_std_init", -INF, "gate.ppo.log_std_init", "finite"),
    ("gate.init_attack_prob", NAN, "gate.init_attack_prob", ""),
    ("sarsa.radius", INF, "sarsa.radius", ""),
    ("victim.clip_obs", INF, "victim.clip_obs", ""),
    # episodes drawn from one seed base: at most SEED_SPAN of them
    ("victim.final_episodes", SEED_SPAN + 1, "victim.final_episodes", "100000"),
    ("victim.selection_episodes", SEED_SPAN + 1, "victim.selection_episodes", ""),
    ("adversary.final_episodes", SEED_SPAN + 1, "adversary.final_episodes", ""),
    ("adversary.selection_episodes", SEED_SPAN + 1, "adversary.selection_episodes", ""),
    ("gate.selection_episodes", SEED_SPAN + 1, "gate.selection_episodes", ""),
    ("gate.frontier.selection_episodes", SEED_SPAN + 1, "gate.frontier.selection_episodes", ""),
    ("tentative.episodes", SEED_SPAN + 1, "tentative.episodes", ""),
    ("evaluate.episodes", SEED_SPAN + 1, "evaluate.episodes", ""),
    ("sarsa.diagnostic.episodes", SEED_SPAN + 1, "sarsa.diagnostic.episodes", ""),
    ("sarsa.stochastic_episodes", SEED_SPAN - 50, "sarsa", "stochastic_episodes"),
    ("sarsa.attacked_episodes", SEED_SPAN // 5, "sarsa", "len(attack_rates) x attacked_episodes"),
    ("adversary.distill.episodes", 30_000, "adversary.distill", "rounds x episodes"),
    # task lists and per-task tables
    ("frame_attack_tasks", [], "frame_attack_tasks", "at least 1"),
    ("tasks", ["Hopper-v5", "Ant-v5", "Hopper-v5"], "tasks", "more than once"),
    ("frame_attack_tasks", ["Ant-v5", "Ant-v5"], "frame_attack_tasks", "more than once"),
    ("tasks", ["Hoper-v5"], "tasks.0", "'Hopper-v5', 'HalfCheetah-v5'"),
    ("tasks", ["Hopper-v5; rm -rf /"], "tasks.0", ""),
    ("frame_attack_tasks", ["Pong-v5"], "frame_attack_tasks.0", ""),
    ("tasks", ["Hopper-v5"], "frame_attack_tasks.1", "not in tasks"),
    ("epsilon.Pong-v5", 0.1, "epsilon.Pong-v5", ""),
    ("epsilon.Hopper-v5", DELETE, "epsilon", "no value for Hopper-v5"),
    ("gate.frontier.attack_costs.Pong-v5", [0.1], "gate.frontier.attack_costs.Pong-v5", ""),
    ("gate.frontier.attack_costs.Hopper-v5", DELETE, "gate.frontier.attack_costs", "no value for Hopper-v5"),
    ("gate.frontier.tasks", ["Hopper-v5", "Hopper-v5"], "gate.frontier.tasks", ""),
    ("gate.frontier.tasks", [], "gate.frontier.tasks", ""),
    ("gate.frontier.timesteps.Walker2d-v5", DELETE, "gate.frontier.timesteps", "no value for Walker2d-v5"),
    ("gate.timesteps.Hopper-v5", DELETE, "gate.timesteps", "no value for Hopper-v5"),
    ("adversary.warm_start.Ant-v5", 1, "adversary.warm_start.Ant-v5", "boolean"),
    ("adversary.termination_penalty.Ant-v5", -1.0, "adversary.termination_penalty.Ant-v5", "greater"),
    ("adversary.termination_penalty.Ant-v5", INF, "adversary.termination_penalty.Ant-v5", "finite"),
    (
        "adversary.env_kwargs.Ant-v5",
        {"healthy_z_range": [-INF, INF]},
        "adversary.env_kwargs.Ant-v5",
        "finite",
    ),
    ("adversary.env_kwargs.Ant-v5", {"ctrl": {"nested": 1}}, "adversary.env_kwargs.Ant-v5.ctrl", ""),
    ("adversary.env_kwargs.Ant-v5", [1.0], "adversary.env_kwargs.Ant-v5", "dictionary"),
    ("source.Hopper-v5", "download", "source.Hopper-v5", ""),
    # epsilon in (0, 1)
    ("epsilon.Hopper-v5", 0.0, "epsilon.Hopper-v5", "greater than 0"),
    ("epsilon.Hopper-v5", -0.1, "epsilon.Hopper-v5", "greater than 0"),
    ("epsilon.Hopper-v5", 1.0, "epsilon.Hopper-v5", "less than 1"),
    ("epsilon.Ant-v5", NAN, "epsilon.Ant-v5", ""),
    # target rates and the runs that meet them
    ("rates.targets", [], "rates.targets", "at least 1"),
    ("rates.targets", [0.1, 0.05], "rates.targets", "strictly increasing"),
    ("rates.targets", [0.1, 1.0], "rates.targets.1", "less than 1"),
    ("rates.targets", [0.0, 0.1], "rates.targets.0", "greater than 0"),
    ("rates.tasks", ["Hopper-v5", "Hopper-v5"], "rates.tasks", "more than once"),
    ("rates.tasks", [], "rates.tasks", "at least 1"),
    ("rates.gate.timesteps.Hopper-v5", DELETE, "rates.gate.timesteps", "no value for Hopper-v5"),
    ("rates.gate.train_seeds", [1, 1], "rates.gate.train_seeds", "more than once"),
    ("rates.gate.dual_learning_rate", 0.0, "rates.gate.dual_learning_rate", "greater than 0"),
    ("rates.gate.long_runs.up_to_rate", 0.0, "rates.gate.long_runs.up_to_rate", "greater than 0"),
    ("rates.gate.long_runs.timesteps.Pong-v5", 10, "rates.gate.long_runs.timesteps.Pong-v5", ""),
    ("rates.gate.long_runs.timesteps.Ant-v5", 0, "rates.gate.long_runs.timesteps.Ant-v5", ""),
    ("rates.gate.long_runs.eval_every", 0, "rates.gate.long_runs.eval_every", ""),
    ("rates.tolerance.absolute", -0.01, "rates.tolerance.absolute", ""),
    ("rates.search.iterations", 0, "rates.search.iterations", ""),
    ("rates.clone.episodes", SEED_SPAN + 1, "rates.clone.episodes", ""),
    ("rates.unknown_key", 1, "rates.unknown_key", "Extra"),
    ("seeds.clone", 1_150_000, "seeds.clone", "closer than"),
    # grids
    ("tentative.quantiles", [], "tentative.quantiles", "at least 1"),
    ("tentative.quantiles", [0.1, 0.1, 0.5], "tentative.quantiles", "strictly increasing"),
    ("tentative.quantiles", [0.5, 0.2], "tentative.quantiles", "strictly increasing"),
    ("tentative.quantiles", [0.5, 1.5], "tentative.quantiles.1", ""),
    ("evaluate.random_rates", [], "evaluate.random_rates", "at least 1"),
    ("evaluate.random_rates", [0.5, 0.3], "evaluate.random_rates", "strictly increasing"),
    ("evaluate.random_rates", [0.0, 0.5], "evaluate.random_rates.0", "greater than 0"),
    ("evaluate.random_rates", [0.5, 1.0], "evaluate.random_rates.1", "less than 1"),
    ("sarsa.attack_rates", [0.5, 1.5], "sarsa.attack_rates.1", ""),
    ("sarsa.attack_rates", [-0.1], "sarsa.attack_rates.0", ""),
    ("gate.frontier.attack_costs.Hopper-v5", [], "gate.frontier.attack_costs.Hopper-v5", "at least 1"),
    (
        "gate.frontier.attack_costs.Hopper-v5",
        [0.3, 0.1],
        "gate.frontier.attack_costs.Hopper-v5",
        "increasing",
    ),
    ("gate.frontier.attack_costs.Hopper-v5", [-0.1, 0.3], "gate.frontier.attack_costs.Hopper-v5.0", ""),
    ("gate.frontier.attack_costs.Hopper-v5", [0.1, INF], "gate.frontier.attack_costs.Hopper-v5.1", ""),
    ("gate.frontier.train_seeds", [], "gate.frontier.train_seeds", "at least 1"),
    ("gate.frontier.train_seeds", [1, 2, 1], "gate.frontier.train_seeds", "more than once"),
    ("gate.frontier.train_seeds", [-1], "gate.frontier.train_seeds.0", ""),
    ("gate.frontier.timesteps.Hopper-v5", 0, "gate.frontier.timesteps.Hopper-v5", ""),
    # seed bases at least SEED_SPAN apart, the new ones included
    ("seeds.search", 350_000, "seeds.search", "sarsa=300000"),
    ("seeds.confirmation", 650_000, "seeds.confirmation", "distill=600000"),
    ("seeds.timing_control", 900_000, "seeds", "timing_control"),
    ("seeds.sarsa_diagnostic", 950_000, "seeds.sarsa_diagnostic", "evaluation=900000"),
    ("seeds.evaluation", 1_050_000, "seeds.evaluation", "sarsa_diagnostic=1000000"),
    # other ranges and consistency
    ("sarsa.target_update", 100_000, "sarsa.target_update", "never be refreshed"),
    ("sarsa.stochastic_episodes", -1, "sarsa.stochastic_episodes", ""),
    ("sarsa.diagnostic.gamma", 1.0, "sarsa.diagnostic.gamma", ""),
    ("sarsa.diagnostic.states", 0, "sarsa.diagnostic.states", ""),
    ("sarsa.diagnostic.horizon", 0, "sarsa.diagnostic.horizon", ""),
    ("evaluate.bootstrap_reps", 0, "evaluate.bootstrap_reps", ""),
    ("victim.ppo.batch_size", 1, "victim.ppo.batch_size", ""),
    ("victim.timesteps.Hopper-v5", 0, "victim.timesteps.Hopper-v5", "greater than 0"),
    # wrong types are not coerced: bools for ints, strings for numbers, floats for ints
    ("victim.ppo.n_envs", True, "victim.ppo.n_envs", "integer"),
    ("victim.timesteps.Hopper-v5", True, "victim.timesteps.Hopper-v5", "integer"),
    ("sarsa.train_episodes", True, "sarsa.train_episodes", "integer"),
    ("gate.frontier.train_seeds", [True], "gate.frontier.train_seeds.0", ""),
    ("victim.ppo.learning_rate", "3e-4", "victim.ppo.learning_rate", "'3e-4'"),
    ("sarsa.diagnostic.gamma", "0.99", "sarsa.diagnostic.gamma", ""),
    ("victim.timesteps.Hopper-v5", "1e6", "victim.timesteps.Hopper-v5", "'1e6'"),
    ("evaluate.bootstrap_reps", 2000.0, "evaluate.bootstrap_reps", "integer"),
    ("report.dpi", 150.5, "report.dpi", ""),
    # unknown keys (typos) at every level
    ("epsion", {}, "epsion", "Extra inputs"),
    ("victim.eval_evry", 10, "victim.eval_evry", "Extra inputs"),
    ("seeds.evaluaton", 2_000_000, "seeds.evaluaton", "Extra inputs"),
    ("adversary.distill.round", 4, "adversary.distill.round", "Extra inputs"),
    ("sarsa.diagnostic.stats", 200, "sarsa.diagnostic.stats", "Extra inputs"),
    ("gate.frontier.attack_cost", [0.1], "gate.frontier.attack_cost", "Extra inputs"),
    ("evaluate.random_rate", [0.5], "evaluate.random_rate", "Extra inputs"),
    # missing keys: nothing has a default
    ("victim.ppo.gamma", DELETE, "victim.ppo.gamma", "Field required"),
    ("seeds.timing_control", DELETE, "seeds.timing_control", "Field required"),
    ("sarsa.diagnostic", DELETE, "sarsa.diagnostic", "Field required"),
    ("sarsa.attack_rates", DELETE, "sarsa.attack_rates", "Field required"),
    ("gate.frontier.train_seeds", DELETE, "gate.frontier.train_seeds", "Field required"),
    ("evaluate.random_rates", DELETE, "evaluate.random_rates", "Field required"),
    ("evaluate.bootstrap_reps", DELETE, "evaluate.bootstrap_reps", "Field required"),
    ("report", DELETE, "report", "Field required"),
]


@pytest.mark.parametrize(("path", "value", "key", "text"), BAD, ids=[f"{p}={v!r}" for p, v, _, _ in BAD])
def test_bad_value_is_rejected_naming_its_key(path, value, key, text):
    with pytest.raises(ConfigError) as info:
        parse_params(mutate(path, value))
    assert_names(info.value, key)
    assert text in str(info.value)


def test_enough_bad_variants():
    assert len(BAD) >= 40


def test_repo_params_are_valid():
    params = load_params(REPO / "params.yaml")
    assert params.tasks == list(TASKS)
    assert params.epsilon["Hopper-v5"] == 0.075
    assert set(params.gate.frontier.timesteps) == set(params.frame_attack_tasks)


@pytest.mark.parametrize("task", TASKS)
def test_tiny_params_are_valid(task):
    params = parse_params(demo.tiny_params(real(), task))
    assert params.tasks == params.frame_attack_tasks == [task]
    assert params.victim.timesteps == {task: 256}
    assert params.gate.frontier.attack_costs == {task: [0.5]}
    assert params.evaluate.bootstrap_reps == 50


def test_tasks_are_the_literal_type():
    assert get_args(Task) == TASKS == ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5")


def test_integer_scan_keys_stay_integers():
    raw = mutate("adversary.scan.Hopper-v5", [{"n_steps": 512}, {"learning_rate": 1e-3, "net_arch": [32]}])
    adversary = parse_params(raw).adversary
    assert adversary.scan["Hopper-v5"][0] == {"n_steps": 512}
    assert {**adversary.scan["Hopper-v5"][1]} == {"learning_rate": 1e-3, "net_arch": [32]}
    first, second = [with_overrides(adversary.ppo, o) for o in adversary.scan["Hopper-v5"]]
    assert type(first.n_steps) is int and first.n_steps == 512
    assert first.learning_rate == adversary.ppo.learning_rate
    assert second.learning_rate == 1e-3 and second.net_arch == [32] and second.n_steps == 256


def test_repo_scan_learning_rates():
    adversary = load_params(REPO / "params.yaml").adversary
    lrs = [with_overrides(adversary.ppo, o).learning_rate for o in adversary.scan["Hopper-v5"]]
    assert lrs == [3e-4, 1e-3]


def test_victim_overrides_merge():
    raw = mutate("victim.overrides.Hopper-v5", {"log_std_init": -1.0, "net_arch": [32]})
    victim = parse_params(raw).victim
    ppo = with_overrides(victim.ppo, victim.overrides["Hopper-v5"])
    assert ppo.log_std_init == -1.0 and ppo.net_arch == [32] and ppo.n_envs == victim.ppo.n_envs
    assert with_overrides(victim.ppo, victim.overrides["Walker2d-v5"]) == victim.ppo
    assert with_overrides(victim.ppo, victim.overrides["HalfCheetah-v5"]).net_arch == [256, 256]


def test_train_seed_is_not_an_episode_base():
    assert parse_params(mutate("seeds.train", 100_000)).seeds.train == 100_000


def test_episode_totals_up_to_the_span_are_accepted():
    raw = mutate("victim.final_episodes", SEED_SPAN)
    raw = mutate("sarsa.attack_rates", [], raw)
    raw = mutate("sarsa.stochastic_episodes", SEED_SPAN - 50 - 10, raw)  # + train + heldout episodes
    params = parse_params(raw)
    assert params.victim.final_episodes == SEED_SPAN and params.sarsa.attack_rates == []


def test_every_error_is_reported_at_once():
    raw = mutate("victim.ppo.learning_rate", NAN)
    raw = mutate("evaluate.episodes", 0, raw)
    with pytest.raises(ConfigError) as info:
        parse_params(raw)
    assert reported_keys(info.value) == ["victim.ppo.learning_rate", "evaluate.episodes"]


@pytest.mark.parametrize(
    ("content", "text"),
    [
        (b"tasks: [\xff]\n", "not UTF-8"),
        (b"", "is empty"),
        (b"# only a comment\n", "is empty"),
        (b"- 1\n- 2\n", "mapping"),
        (b"just a string\n", "mapping"),
        (b"tasks: [unclosed\n", "not valid YAML"),
        (b"tasks: [Hopper-v5]\ntasks: [Ant-v5]\n", "twice"),
        (b"tasks: [Hopper-v5]\n", "invalid params"),
    ],
)
def test_bad_file_names_the_file(tmp_path, content, text):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        load_params(path)
    assert str(path) in str(info.value)
    assert text in str(info.value)


def test_not_a_mapping_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="mapping"):
        parse_params([1, 2])
    with pytest.raises(ConfigError, match="not found"):
        load_params(tmp_path / "nope.yaml")


def test_episode_seeds():
    assert episode_seeds(900_000, 3) == [900_000, 900_001, 900_002]
    with pytest.raises(ConfigError):
        episode_seeds(0, 0)
    with pytest.raises(ConfigError):
        episode_seeds(0, SEED_SPAN + 1)


def test_repo_params_round_trip_through_yaml():
    assert parse_params(real()) == load_params(REPO / "params.yaml")
    assert parse_params(tiny_params()) == parse_params(yaml.safe_load(yaml.safe_dump(tiny_params())))
