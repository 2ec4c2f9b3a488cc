"""A stage that fails, is killed or gets bad params leaves its committed artefacts as they were.

Each test builds a one-stage DVC repo whose notebook first overwrites its out and then fails,
sleeps or succeeds, and runs it through the real ``dvc repro`` and :mod:`ssmdp.stage`; the faster
ones run the stage itself in a bare folder (``dvc.yaml`` and ``params.yaml``, no DVC or git).
"""

from __future__ import annotations

import contextlib
import errno
import io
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

from ssmdp import stage, stage_backup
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


@pytest.fixture
def bare(tmp_path) -> Path:
    """A folder with the one stage's ``dvc.yaml``, the real params.yaml and a committed out."""
    root = tmp_path / "bare"
    (root / "data/Hopper-v5").mkdir(parents=True)
    shutil.copy(REPO / "params.yaml", root / "params.yaml")
    (root / "dvc.yaml").write_text(yaml.safe_dump(DVC_YAML, sort_keys=False))
    (root / "data/Hopper-v5/out.txt").write_text("committed")
    return root


STAGE = "work@Hopper-v5"
RUN_STAGE = [sys.executable, "-m", "ssmdp.stage", STAGE, "work.ipynb", "executed/Hopper-v5/work.ipynb"]
RUN_STAGE += ["-p", "task", "Hopper-v5"]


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
    assert "[IPKernelApp]" in proc.stdout + proc.stderr  # the kernel's own log, held back, is shown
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
    stage_backup.backup("work@Hopper-v5", stage.stage_outs("work@Hopper-v5"))
    out.write_text("half-written")  # ... and then the run was killed with SIGKILL
    assert stage.restore_stale().restored == ["work@Hopper-v5"]
    assert out.read_text() == "committed"
    assert not stage_backup.BACKUP_ROOT.exists() or not list(stage_backup.BACKUP_ROOT.iterdir())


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
        runner = (
            "python -m ssmdp.stage --check-params"
            if name == "check_params"
            else f"python -m ssmdp.stage {name}"
        )
        assert spec["cmd"].startswith(runner), name
        for kind in ("outs", "metrics", "plots"):
            for entry in spec.get(kind, []):
                ((path, opts),) = entry.items()
                assert opts.get("persist") is True, f"{name}: {path} is not persist: DVC would delete it"


# --- a SIGKILL, and what it leaves behind -----------------------------------------------------


def test_sigkill_of_the_stage_takes_papermill_and_the_kernel_along(bare):
    """Nothing outlives a SIGKILLed stage to rewrite its outs once ``--restore`` has put them back."""
    write_notebook(
        bare / "work.ipynb", "import time\ntime.sleep(5)\nPath(f'data/{task}/out.txt').write_text('late')"
    )
    proc = subprocess.Popen(RUN_STAGE, cwd=bare, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out = bare / "data/Hopper-v5/out.txt"
    deadline = time.monotonic() + 60
    while out.read_text() == "committed":  # the kernel has started and overwritten its out
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.1)
    children = _descendants(proc.pid)
    assert any("ipykernel" in " ".join(c.cmdline()) for c in children)
    proc.kill()
    proc.wait()
    killed = time.monotonic()
    try:
        _gone, alive = psutil.wait_procs(children, timeout=5)
        assert not alive, [c.cmdline() for c in alive]
    finally:
        for c in children:
            with contextlib.suppress(psutil.NoSuchProcess):
                c.kill()
    restore = subprocess.run(
        [sys.executable, "-m", "ssmdp.stage", "--restore"], cwd=bare, capture_output=True
    )
    assert restore.returncode == 0 and b"restored: work@Hopper-v5" in restore.stdout, restore
    time.sleep(max(0.0, killed + 6 - time.monotonic()))  # past the notebook's sleep
    assert out.read_text() == "committed"
    assert not (bare / "executed/Hopper-v5/work.ipynb").exists()  # it did not exist before the run


def test_restore_first_stops_what_is_left_of_a_killed_run(bare, monkeypatch, capsys):
    monkeypatch.chdir(bare)
    out = Path("data/Hopper-v5/out.txt")
    stage_backup.backup(STAGE, stage.stage_outs(STAGE))
    out.write_text("half-written")  # ... and the run was killed, but a process of it lives on
    late = f"import time, pathlib; time.sleep(3); pathlib.Path({str(out)!r}).write_text('late')"
    orphan = subprocess.Popen(
        [sys.executable, "-c", late], env={**os.environ, stage.RUN_ENV: stage._run_marker(STAGE)}
    )
    time.sleep(0.5)  # its environment is readable once it has exec'd
    assert stage.main(["--restore"]) == 0
    assert f"pids {orphan.pid}" in capsys.readouterr().err
    time.sleep(3)  # past its sleep: had it lived on, it would have written by now
    assert out.read_text() == "committed"


def test_restore_refuses_while_the_stage_runs(bare, monkeypatch, capsys):
    monkeypatch.chdir(bare)
    out = Path("data/Hopper-v5/out.txt")
    stage_backup.backup(STAGE, stage.stage_outs(STAGE))
    out.write_text("being written")
    held = stage._lock(STAGE)  # a live run of the stage
    assert stage.main(["--restore"]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"{STAGE} is running (pid {os.getpid()})" in line
    assert (
        out.read_text() == "being written"
        and (stage_backup.backup_dir(STAGE) / stage_backup.COMPLETE).is_file()
    )
    held.close()
    assert stage.main(["--restore"]) == 0
    assert out.read_text() == "committed"


# --- restoring: only what differs, and a full disk ----------------------------------------------

OUTS_YAML = {
    "stages": {
        "work": {
            "foreach": ["Hopper-v5"],
            "do": {
                "cmd": "true",
                "outs": [
                    {f"data/${{item}}/{name}": {"cache": False, "persist": True}}
                    for name in ("same.txt", "changed.txt", "tree")
                ],
            },
        }
    }
}


@pytest.fixture
def outs(tmp_path, monkeypatch) -> dict[str, Path]:
    """In a bare folder: three outs backed up, then two changed by the run (one a directory)."""
    monkeypatch.chdir(tmp_path)
    Path("dvc.yaml").write_text(yaml.safe_dump(OUTS_YAML))
    data = Path("data/Hopper-v5")
    (data / "tree").mkdir(parents=True)
    files = {"same": data / "same.txt", "changed": data / "changed.txt", "tree": data / "tree"}
    files["same"].write_text("untouched by the run")
    files["changed"].write_text("committed")
    (data / "tree/a.txt").write_text("committed a")
    stage_backup.backup(STAGE, stage.stage_outs(STAGE))
    files["changed"].write_text("half-written")
    (data / "tree/a.txt").write_text("half-written a")
    (data / "tree/new.txt").write_text("made by the run")
    return files


def _stat(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_ino, st.st_mtime_ns


def test_restore_rewrites_only_the_outs_that_differ(outs):
    same = _stat(outs["same"])
    stage_backup.restore(stage_backup.backup_dir(STAGE))
    assert _stat(outs["same"]) == same  # not rewritten
    assert outs["changed"].read_text() == "committed"
    assert sorted(p.name for p in outs["tree"].iterdir()) == ["a.txt"]
    assert (outs["tree"] / "a.txt").read_text() == "committed a"
    assert not stage_backup.backup_dir(STAGE).exists()
    assert sorted(p.name for p in outs["same"].parent.iterdir()) == ["changed.txt", "same.txt", "tree"]


def test_a_full_disk_stops_the_restore_with_one_line_and_keeps_the_backup(outs, monkeypatch, capsys):
    root = stage_backup.backup_dir(STAGE).resolve()
    replace = os.replace

    def across_file_systems(src, dst):  # the backup on another file system: files must be copied
        if root in Path(src).resolve().parents:
            raise OSError(errno.EXDEV, os.strerror(errno.EXDEV), str(src))
        return replace(src, dst)

    def full_disk(src, dst, **_kwargs):  # writes a little, then the disk is full
        Path(dst).write_bytes(Path(src).read_bytes()[:3])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))

    same = _stat(outs["same"])
    with monkeypatch.context() as full:  # its own context: undoing it keeps the fixture's chdir
        full.setattr(os, "replace", across_file_systems)
        full.setattr(shutil, "copy2", full_disk)
        assert stage.main(["--restore"]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "No space left on device" in line and str(stage_backup.backup_dir(STAGE)) in line
    assert "as they were: data/Hopper-v5/same.txt" in line and "not yet: data/Hopper-v5/changed.txt" in line
    leftovers = [p for p in Path("data").rglob("*") if p.name.startswith(".")]
    assert not leftovers, leftovers  # no temporary file
    assert (stage_backup.backup_dir(STAGE) / stage_backup.COMPLETE).is_file()
    assert (stage_backup.backup_dir(STAGE) / "files" / outs["changed"]).read_text() == "committed"
    assert outs["changed"].read_text() == "half-written" and _stat(outs["same"]) == same

    # space again: the next --restore carries on
    assert stage.main(["--restore"]) == 0
    assert (
        outs["changed"].read_text() == "committed" and (outs["tree"] / "a.txt").read_text() == "committed a"
    )
    assert _stat(outs["same"]) == same and not stage_backup.backup_dir(STAGE).exists()


# --- the kernel's own log, and params checked before dvc -----------------------------------------


def test_a_successful_run_shows_none_of_the_kernels_own_log(bare):
    write_notebook(bare / "work.ipynb", "Path(f'data/{task}/out.txt').write_text('rerun')")
    proc = subprocess.run(RUN_STAGE, cwd=bare, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (bare / "data/Hopper-v5/out.txt").read_text() == "rerun"
    assert "Executing notebook" in proc.stderr  # papermill's own lines still come through
    assert "without encryption" not in proc.stderr and "KeyboardInterrupt caught" not in proc.stderr


def test_the_kernels_log_lines_are_held_back_and_the_rest_pass():
    lines = [
        b"Executing Cell 1---\n",
        b"[IPKernelApp] WARNING | Kernel is running over TCP without encryption.\n",
        b"[IPKernelApp] ERROR | KeyboardInterrupt caught in kernel\n",
        b"a cell's output\n",
    ]
    out, held = io.BytesIO(), []
    stage._relay(io.BytesIO(b"".join(lines)), out, held)
    assert out.getvalue() == lines[0] + lines[3] and held == lines[1:3]


@pytest.fixture
def bad_params(tmp_path) -> dict[str, Path]:
    raw = yaml.safe_load((REPO / "params.yaml").read_text())
    unknown = {**raw, "gate": {**raw["gate"], "unknown_key": 1}}
    duplicate = {**raw, "tasks": ["Hopper-v5", "Hopper-v5"]}
    paths = {}
    for name, params in (("unknown", unknown), ("duplicate", duplicate)):
        paths[name] = tmp_path / name / "params.yaml"
        paths[name].parent.mkdir()
        paths[name].write_text(yaml.safe_dump(params, sort_keys=False))
    return paths


def test_check_params_names_what_is_wrong(bad_params):
    check = [sys.executable, "-m", "ssmdp.stage", "--check-params"]
    proc = subprocess.run([*check, str(bad_params["unknown"])], capture_output=True, text=True)
    assert proc.returncode != 0 and "gate.unknown_key" in proc.stderr, proc.stderr
    proc = subprocess.run([*check, str(bad_params["duplicate"])], capture_output=True, text=True)
    assert proc.returncode != 0 and "tasks: lists Hopper-v5 more than once" in proc.stderr, proc.stderr
    assert subprocess.run([*check, str(REPO / "params.yaml")]).returncode == 0


def test_make_repro_checks_the_params_before_dvc(bad_params):
    """Even with nothing to rerun (here: no pipeline at all), bad params stop ``make repro``."""
    root = bad_params["unknown"].parent
    shutil.copy(REPO / "Makefile", root / "Makefile")
    (root / ".venv").symlink_to(REPO / ".venv")
    # -o: take the venv as built, whatever the dates of environment.lock and pyproject.toml
    proc = subprocess.run(
        ["make", "-s", "-o", ".venv/.installed", "repro"], cwd=root, capture_output=True, text=True
    )
    assert proc.returncode != 0
    assert "gate.unknown_key" in proc.stderr, proc.stdout + proc.stderr


def test_restore_removes_the_temporary_notebook_of_a_killed_run_only(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    folder = tmp_path / "executed" / "Hopper-v5"
    folder.mkdir(parents=True)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    killed = folder / f".01_victim.{dead.pid}.tmp.ipynb"
    running = folder / f".02_adversary.{os.getpid()}.tmp.ipynb"
    kept = folder / "01_victim.ipynb"
    for path in (killed, running, kept):
        path.write_text("{}")
    assert stage.main(["--restore"]) == 0
    assert not killed.exists() and running.exists() and kept.exists()
    assert str(killed.relative_to(tmp_path)) in capsys.readouterr().out


def test_check_params_marks_valid_params_with_the_same_bytes_every_time(tmp_path, bad_params):
    mark = tmp_path / "params.valid"
    assert stage.main(["--check-params", str(REPO / "params.yaml"), "--mark", str(mark)]) == 0
    first = mark.read_bytes()
    assert stage.main(["--check-params", str(REPO / "params.yaml"), "--mark", str(mark)]) == 0
    assert mark.read_bytes() == first == stage.VALID_MARK.encode()
    mark.unlink()
    assert stage.main(["--check-params", str(bad_params["unknown"]), "--mark", str(mark)]) == 2
    assert not mark.exists()


def test_a_plain_dvc_repro_refuses_an_unknown_key_before_any_stage_runs(tmp_path):
    from ssmdp.demo import scratch_copy, tiny_params

    repo = scratch_copy(tmp_path / "repo")
    params = tiny_params(yaml.safe_load((repo / "params.yaml").read_text()))
    params["seeds"]["bogus_base"] = 5_000_000
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    proc = dvc(["repro"], repo)
    said = proc.stdout + proc.stderr
    assert proc.returncode != 0 and "seeds.bogus_base" in said, said[-2000:]
    assert "Running stage 'check_params'" in said
    assert said.count("Running stage") == 1, said[-2000:]
    assert not (repo / "data" / "params.valid").exists() and not (repo / "executed").exists()
