"""Importing a released ATLA attack file as the project's own victim and adversary artefacts."""

from __future__ import annotations

import json
import sys

import numpy as np
import pandas as pd
import pytest
import yaml

from ssmdp.artefacts import victim_fingerprint
from ssmdp.atla import load_atla_attack
from ssmdp.atla_import import import_adversary, import_victim
from ssmdp.attacks import OptimalAttack
from ssmdp.config import AtlaSource, ConfigError, parse_params
from ssmdp.victim import CheckpointError, Victim

from helpers import (
    FAKE_MODULE,
    RELEASE,
    REPO,
    TASK,
    _checkpoint,
    _save,
    needs_release,
    run_stage_notebook,
    tiny_params,
)

EPS = 0.075


@pytest.fixture
def attack_file(tmp_path, fake_module):
    path = _save(_checkpoint(attack=True), tmp_path / "attack-ppo-hopper.model")
    del sys.modules[FAKE_MODULE]  # loading must not need their code
    return path


def _params(path):
    raw = tiny_params()
    raw["source"] = {TASK: {"atla": str(path)}}
    return raw


def test_source_is_train_or_an_atla_file():
    assert parse_params(_params("a.model")).source[TASK] == AtlaSource(atla="a.model")
    assert parse_params(tiny_params()).source[TASK] == "train"
    for bad in ("download", {"atla": ""}, {"atla": "a.model", "victim": "b.model"}):
        raw = tiny_params()
        raw["source"] = {TASK: bad}
        with pytest.raises(ConfigError, match=f"source.{TASK}"):
            parse_params(raw)
    raw = tiny_params()
    raw["source"] = {}
    with pytest.raises(ConfigError, match="source: no value for Hopper-v5"):
        parse_params(raw)


def test_imported_artefacts_act_exactly_as_the_release(tmp_path, attack_file):
    params = parse_params(_params(attack_file))
    source = params.source[TASK]
    victim_metrics = import_victim(TASK, params, source, tmp_path / "victim")
    adversary_metrics = import_adversary(TASK, params, source, tmp_path / "victim", tmp_path / "adversary")

    original_victim, original_attack = load_atla_attack(attack_file, TASK, EPS)
    victim = Victim.load(tmp_path / "victim", TASK)
    attack = OptimalAttack.load(tmp_path / "adversary", EPS, victim)
    obs = np.random.default_rng(3).normal(0, 3, (256, victim.obs_dim)).astype(np.float32)
    x = original_victim.normalize(obs)
    np.testing.assert_allclose(victim.normalize(obs), x, atol=1e-6)
    np.testing.assert_allclose(victim.act(x), original_victim.act(x), atol=1e-6)
    np.testing.assert_allclose(attack.perturb(x), original_attack.perturb(x), atol=1e-7)

    assert victim_metrics["timesteps"] == 0 and victim_metrics["episodes"] == 2
    assert adversary_metrics["epsilon"] == EPS and adversary_metrics["kept_run"] == 0
    assert adversary_metrics["optimal_attack"]["attack_rate"] == 1.0
    assert json.loads((tmp_path / "adversary" / "metrics.json").read_text()) == adversary_metrics
    assert len(pd.read_csv(tmp_path / "victim" / "curve.csv")) == 1
    manifest = json.loads((tmp_path / "adversary" / "manifest.json").read_text())
    assert manifest["victim_sha256"] == victim_fingerprint(tmp_path / "victim") == victim.fingerprint
    assert manifest["epsilon"] == EPS and manifest["task"] == TASK
    assert sorted(p.name for p in (tmp_path / "victim").iterdir()) == [
        "curve.csv",
        "manifest.json",
        "metrics.json",
        "model.zip",
        "normalizer.npz",
    ]
    assert not list(tmp_path.rglob(".*")), "a temporary file was left behind"


def test_adversary_refuses_a_victim_it_was_not_trained_against(tmp_path, attack_file, victim_dir):
    params = parse_params(_params(attack_file))
    with pytest.raises(CheckpointError, match="does not hold the victim embedded"):
        import_adversary(TASK, params, params.source[TASK], victim_dir, tmp_path / "adversary")
    assert not (tmp_path / "adversary").exists()


def test_missing_release_file_is_a_clear_error(tmp_path):
    params = parse_params(_params(tmp_path / "nope.model"))
    with pytest.raises(CheckpointError, match=r"nope\.model"):
        import_victim(TASK, params, params.source[TASK], tmp_path / "victim")
    assert not (tmp_path / "victim").exists()


@pytest.mark.slow
def test_stage_notebooks_import_instead_of_training(tmp_path, attack_file):
    params = _params(attack_file)
    victim_out, adversary_out = tmp_path / "victim", tmp_path / "adversary"
    run_stage_notebook("01_victim", tmp_path, params, out_dir=str(victim_out))
    dirs = {"victim_dir": str(victim_out), "out_dir": str(adversary_out)}
    run_stage_notebook("02_adversary", tmp_path, params, **dirs)
    for path in (victim_out / "curve.png", adversary_out / "curve.png", adversary_out / "model.zip"):
        assert path.is_file(), path
    assert "atla" in json.loads((adversary_out / "metrics.json").read_text())["source"]


@needs_release
def test_released_hopper_imports_and_walks(tmp_path):
    params = parse_params(_params(RELEASE / "attack-ppo-hopper.model"))
    metrics = import_victim(TASK, params, params.source[TASK], tmp_path / "victim")
    assert metrics["conversion_max_abs_diff"]["action"] <= 1e-6
    assert metrics["return_mean"] > 3000  # their victim still hops in Hopper-v5


def test_paper_victims_run_imports_the_three_tasks_that_fit_v5(tmp_path):
    from ssmdp.paper_victims import RELEASE_FILES, paper_victim_params

    raw = yaml.safe_load((REPO / "params.yaml").read_text())
    params = parse_params(paper_victim_params(raw, tmp_path, list(RELEASE_FILES)))
    assert params.tasks == params.frame_attack_tasks == ["Hopper-v5", "HalfCheetah-v5", "Walker2d-v5"]
    for task, name in RELEASE_FILES.items():
        assert params.source[task] == AtlaSource(atla=str(tmp_path.resolve() / name))
    assert params.gate.frontier.tasks == [
        t for t in parse_params(raw).gate.frontier.tasks if t in RELEASE_FILES
    ]
    assert params.sarsa_fits.tasks == [t for t in parse_params(raw).sarsa_fits.tasks if t in RELEASE_FILES]
    # the rest: the repo's own paper-scale settings
    assert params.gate.model_dump(exclude={"frontier"}) == parse_params(raw).gate.model_dump(
        exclude={"frontier"}
    )


def test_paper_victims_refuses_a_missing_release(tmp_path, monkeypatch):
    from ssmdp import paper_victims

    monkeypatch.setattr(
        sys, "argv", ["paper_victims", "--release", str(tmp_path), "--dest", str(tmp_path / "run")]
    )
    with pytest.raises(SystemExit, match=r"attack-ppo-hopper\.model"):
        paper_victims.main()
    assert not (tmp_path / "run").exists()
