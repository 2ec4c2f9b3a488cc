"""A stage that fails, is killed or gets bad params leaves its committed artefacts as they were.

Each test builds a one-stage DVC repo whose notebook first overwrites its out and then fails,
sleeps or succeeds, and runs it through the real ``dvc repro`` and :mod:`ssmdp.stage`.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import psutil
import pytest
import yaml
from nbformat.v4 import new_code_cell, new_notebook

from ssmdp import stage
from ssmdp.demo import dvc

REPO = Path(__file__).resolve().parent.parent

DVC_YAML = {
    "stages": {
        "work": {
            "foreach": ["Hopper-v5"],
            "do": {
                "cmd": "python -m ssmdp.stage work@${item} work.ipynb executed/${item}/work.ipynb"
                " -p task ${item}",
                "deps": ["work.ipynb"],
                "outs": [
                    {"data/${item}/out.txt": {"cache": False, "persist": True}},
                    {"executed/${item}/work.ipynb": {"cache": False, "persist": True}},
                ],
            },
        }
    }
}


def write_notebook(path: Path, behaviour: str) -> None:
    cells = [
        new_code_cell('task = "Hopper-v5"', metadata={"tags": ["parameters"]}),
        new_code_cell(
            "from pathlib import Path\n"
            "Path(f'data/{task}').mkdir(parents=True, exist_ok=True)\n"
            "Path(f'data/{task}/out.txt').write_text('half-written by a run that did not finish')"
        ),
        new_code_cell(behaviour),
    ]
    kernel = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(new_notebook(cells=cells, metadata={"kernelspec": kernel}), path)


@pytest.fixture
def repo(tmp_path) -> Path:
    """A git + DVC repo whose one stage has run once and is committed, with the real params.yaml."""
    root = tmp_path / "repo"
    root.mkdir()
    shutil.copy(REPO / "params.yaml", root / "params.yaml")
    (root / "dvc.yaml").write_text(yaml.safe_dump(DVC_YAML, sort_keys=False))
    write_notebook(root / "work.ipynb", "Path(f'data/{task}/out.txt').write_text('committed')")
    subprocess.run(["git", "init", "-q"], cwd=root, check=True)
    assert dvc(["init", "-q"], root).returncode == 0
    proc = dvc(["repro"], root)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    subprocess.run(["git", "add", "-A"], cwd=root, check=True)
    subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "run"], cwd=root, check=True
    )
    return root


def snapshot(root: Path) -> dict[str, bytes]:
    files = [root / "data/Hopper-v5/out.txt", root / "executed/Hopper-v5/work.ipynb", root / "dvc.lock"]
    return {str(f.relative_to(root)): f.read_bytes() for f in files}


def test_committed_out_is_what_the_stage_wrote(repo):
    assert (repo / "data/Hopper-v5/out.txt").read_text() == "committed"
    assert "up to date" in dvc(["status"], repo).stdout


def test_a_failing_notebook_restores_every_out(repo):
    before = snapshot(repo)
    write_notebook(repo / "work.ipynb", "raise RuntimeError('boom')")
    proc = dvc(["repro"], repo)
    assert proc.returncode != 0
    assert snapshot(repo) == before
    assert (repo / "executed/Hopper-v5/work.failed.ipynb").is_file()  # the traceback is kept
    assert "changed deps" in dvc(["status"], repo).stdout  # the stage is still pending


def test_bad_params_run_nothing_and_touch_nothing(repo):
    before = snapshot(repo)
    params = yaml.safe_load((repo / "params.yaml").read_text())
    params["epsilon"]["Hopper-v5"] = 0
    (repo / "params.yaml").write_text(yaml.safe_dump(params))
    write_notebook(repo / "work.ipynb", "pass")
    proc = dvc(["repro"], repo)
    assert proc.returncode != 0
    assert "epsilon.Hopper-v5" in proc.stdout + proc.stderr
    assert snapshot(repo) == before
    assert not (repo / "executed/Hopper-v5/work.failed.ipynb").exists()


def test_success_replaces_the_outs(repo):
    write_notebook(repo / "work.ipynb", "Path(f'data/{task}/out.txt').write_text('rerun')")
    proc = dvc(["repro"], repo)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (repo / "data/Hopper-v5/out.txt").read_text() == "rerun"
    assert not list((repo / ".dvc/tmp").glob("ssmdp-backup/*"))
    assert not list((repo / "executed").rglob(".*.tmp"))


def _descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_dvc_stops_the_kernel_and_restores(repo, signum):
    before = snapshot(repo)
    write_notebook(repo / "work.ipynb", "import time\ntime.sleep(120)")
    bindir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": bindir + os.pathsep + os.environ["PATH"]}
    # Its own session, so that SIGINT can go to the whole group, as Ctrl-C in a terminal does.
    proc = subprocess.Popen([sys.executable, "-m", "dvc", "repro"], cwd=repo, env=env, start_new_session=True)
    marker = repo / "data/Hopper-v5/out.txt"
    deadline = time.monotonic() + 90
    while marker.read_text() == "committed":  # wait until the notebook has overwritten its out
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.2)
    children = _descendants(proc.pid)
    assert any("ipykernel" in " ".join(c.cmdline()) for c in children if c.is_running())
    if signum == signal.SIGINT:
        os.killpg(proc.pid, signum)
    else:  # SIGTERM to the dvc process alone, which does not pass it on
        proc.send_signal(signum)
    proc.wait(30)
    _gone, alive = psutil.wait_procs(children, timeout=15)
    assert not alive, [c.cmdline() for c in alive]
    assert snapshot(repo) == before


def test_a_backup_left_by_sigkill_is_restored_first(repo, monkeypatch):
    monkeypatch.chdir(repo)
    out = Path("data/Hopper-v5/out.txt")
    stage.backup("work@Hopper-v5", stage.stage_outs("work@Hopper-v5"))
    out.write_text("half-written")  # ... and then the run was killed with SIGKILL
    assert stage.restore_stale() == ["work@Hopper-v5"]
    assert out.read_text() == "committed"
    assert not stage.BACKUP_ROOT.exists() or not list(stage.BACKUP_ROOT.iterdir())


def test_stage_outs_come_from_dvc_yaml():
    outs = stage.stage_outs("victim@Ant-v5", REPO / "dvc.yaml")
    assert Path("data/Ant-v5/victim/model.zip") in outs and Path("executed/Ant-v5/01_victim.ipynb") in outs
    assert Path("data/Ant-v5/victim/metrics.json") in outs  # metrics and plots are outs too
    assert all("${item}" not in str(p) for p in outs)
    with pytest.raises(stage.StageError):
        stage.stage_outs("nonsense", REPO / "dvc.yaml")


def test_every_stage_runs_through_the_runner_and_persists_its_outs():
    for name, spec in yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"].items():
        spec = spec.get("do", spec)
        assert spec["cmd"].startswith(f"python -m ssmdp.stage {name}"), name
        for kind in ("outs", "metrics", "plots"):
            for entry in spec.get(kind, []):
                ((path, opts),) = entry.items()
                assert opts.get("persist") is True, f"{name}: {path} is not persist: DVC would delete it"
