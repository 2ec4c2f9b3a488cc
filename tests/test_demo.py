"""The scratch copies that the demo, the end-to-end test and the paper-victims run work in."""

from __future__ import annotations

import pytest

from ssmdp.demo import scratch_copy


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
