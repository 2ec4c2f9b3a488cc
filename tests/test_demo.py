"""The scratch copies that the demo, the end-to-end test and the paper-victims run work in."""

from __future__ import annotations

import subprocess
import sys

import pytest

from ssmdp.demo import SCRATCH_MARKER, DestinationInUse, scratch_copy


def test_scratch_copy_has_the_code_but_no_artefacts(tmp_path):
    dest = scratch_copy(tmp_path / "copy")
    assert (dest / "dvc.yaml").is_file() and (dest / "ssmdp" / "rollout.py").is_file()
    assert not (dest / "data").exists() and not (dest / "dvc.lock").exists()


def test_scratch_copy_can_keep_an_earlier_runs_artefacts(tmp_path):
    dest = scratch_copy(tmp_path / "copy")
    (dest / "data").mkdir()
    (dest / "data" / "made-by-a-run").write_text("x")
    (dest / "params.yaml").write_text("edited")
    scratch_copy(dest, keep_artefacts=True)
    assert (dest / "data" / "made-by-a-run").is_file()
    assert (dest / "params.yaml").read_text() != "edited"  # code and params are refreshed
    scratch_copy(dest)
    assert not (dest / "data").exists()


def test_scratch_copy_refuses_a_directory_it_did_not_make(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    with pytest.raises(FileExistsError, match="not a scratch copy"):
        scratch_copy(mine)
    assert (mine / "thesis.tex").read_text() == "years of work"
    scratch_copy(tmp_path / "empty-is-fine")


def test_a_copy_another_live_demo_holds_is_refused_untouched(tmp_path):
    dest = tmp_path / "demo"
    dest.mkdir()
    (dest / SCRATCH_MARKER).write_text("")
    (dest / "dvc.lock").write_text("the first demo's run")
    hold = "import sys, time; from ssmdp.demo import claim; claim(sys.argv[1]); print('held', flush=True)"
    hold += "; time.sleep(60)"
    first = subprocess.Popen([sys.executable, "-c", hold, str(dest)], stdout=subprocess.PIPE, text=True)
    try:
        assert first.stdout.readline().strip() == "held"
        with pytest.raises(DestinationInUse, match=f"pid {first.pid}"):
            scratch_copy(dest)
        assert (dest / "dvc.lock").read_text() == "the first demo's run"
    finally:
        first.kill()
        first.wait()
    scratch_copy(dest)  # a dead demo holds nothing
    assert not (dest / "dvc.lock").exists()
