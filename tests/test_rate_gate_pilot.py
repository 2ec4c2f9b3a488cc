"""The pilot's command line and overrides: a bad one is refused before any run starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from ssmdp.config import ConfigError, load_params
from ssmdp.rate_gate_pilot import prepare, with_overrides

PARAMS = Path(__file__).resolve().parent.parent / "params.yaml"


def test_an_override_sets_a_nested_key_and_is_validated():
    params = load_params(PARAMS)
    changed = with_overrides(params, ["rates.gate.acting=sampled", "rates.gate.timesteps.Walker2d-v5=1000"])
    assert changed.rates.gate.acting == "sampled" and changed.rates.gate.timesteps["Walker2d-v5"] == 1000
    assert changed.rates.gate.timesteps["Hopper-v5"] == params.rates.gate.timesteps["Hopper-v5"]


@pytest.mark.parametrize(
    "override, problem",
    [
        ("rates.gate.bogus=1", "no such key"),
        ("rates.bogus.acting=1", "no such key"),
        ("rates.gate.acting=always", "acting"),
        ("rates.clone.label_smoothing=-0.1", "label_smoothing"),
        ("rates.gate.acting", "key=value"),
    ],
)
def test_a_bad_override_is_refused(override, problem):
    with pytest.raises(ConfigError, match=problem):
        with_overrides(load_params(PARAMS), [override])


def _argv(tmp_path: Path, *extra: str) -> list[str]:
    return ["--task", "Walker2d-v5", "--rate", "0.05", "--seeds", "1", "--params", str(PARAMS),
            "--out", str(tmp_path / "out"), *extra]  # fmt: skip


def _data(tmp_path: Path) -> Path:
    """A task's stage folders, as far as the command's check looks."""
    for stage in ("victim", "sarsa"):
        (tmp_path / "data" / stage).mkdir(parents=True, exist_ok=True)
    return tmp_path / "data"


def test_a_good_command_is_read_with_every_variant(tmp_path):
    common = "rates.gate.eval_every=500"
    argv = ["--set", common, "--variant", "plain", "--variant", "sampled", "rates.gate.acting=sampled"]
    pilot = prepare(_argv(Path("/nonexistent"), *argv, "--data", str(_data(tmp_path))))
    assert pilot.variants == {"plain": [common], "sampled": [common, "rates.gate.acting=sampled"]}
    assert pilot.params.rates.gate.eval_every == 500 and pilot.data_dir == str(_data(tmp_path))


@pytest.mark.parametrize(
    "extra, problem",
    [
        (["--variant", "a", "rates.gate.acting=never"], "acting"),
        (["--variant", "a", "--variant", "a", "rates.gate.acting=sampled"], "share a name"),
        (["--set", "rates.gate.eval_every=0", "--variant", "a"], "eval_every"),
        (["--variant", "a", "--data", "/nonexistent/Walker2d-v5"], "no stage folder"),
    ],
)
def test_a_bad_command_is_refused_before_anything_is_written(tmp_path, extra, problem):
    with pytest.raises(ConfigError, match=problem):
        prepare(_argv(tmp_path, *extra))
    assert not (tmp_path / "out").exists()


def test_a_rate_outside_the_unit_interval_is_refused(tmp_path):
    argv = _argv(tmp_path, "--variant", "a")
    argv[argv.index("0.05")] = "1.5"
    with pytest.raises(ConfigError, match="--rate"):
        prepare(argv)
