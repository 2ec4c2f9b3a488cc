"""`make equivalent`: a change that keeps every result passes, one that changes a result names it."""

from __future__ import annotations

import json
import subprocess
import zipfile

import pytest

from ssmdp.equivalence import check, same_file

from helpers import REPO


def _json(path, obj):
    path.write_text(json.dumps(obj))
    return path


def test_timings_may_differ_results_may_not(tmp_path):
    a = _json(tmp_path / "a.json", {"return_mean": 1.5, "fit_seconds": 3.0, "runs": [{"wall_seconds": 1}]})
    b = _json(tmp_path / "b.json", {"return_mean": 1.5, "fit_seconds": 9.0, "runs": [{"wall_seconds": 2}]})
    c = _json(tmp_path / "c.json", {"return_mean": 1.6, "fit_seconds": 3.0, "runs": [{"wall_seconds": 1}]})
    assert same_file(a, b) is None
    assert same_file(a, c) == "its values differ"
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    (tmp_path / "y.csv").write_text("a,b\n1,3\n")
    assert same_file(tmp_path / "x.csv", tmp_path / "y.csv") == "its values differ"
    (tmp_path / "x.txt").write_text("1")
    (tmp_path / "y.txt").write_text("2")
    assert same_file(tmp_path / "x.txt", tmp_path / "y.txt") == "its bytes differ"


def test_a_model_zip_is_compared_without_its_machine_description(tmp_path):
    def write(name, info, data):
        with zipfile.ZipFile(tmp_path / name, "w") as z:
            z.writestr("system_info.txt", info)
            z.writestr("data", data)
        return tmp_path / name

    a, b, c = (
        write("a.zip", "host a", '{"n": 1}'),
        write("b.zip", "host b", '{"n": 1}'),
        write("c.zip", "host a", '{"n": 2}'),
    )
    assert same_file(a, b) is None
    assert same_file(a, c) == "member data differs"


@pytest.mark.slow
def test_a_comment_is_equivalent_and_new_episode_seeds_are_not(tmp_path):
    """Both outcomes on the victim stage of the tiny pipeline, in a clone of this repo's HEAD."""
    repo = tmp_path / "repo"
    subprocess.run(["git", "clone", "-q", str(REPO), str(repo)], check=True)
    args = dict(tasks=["Hopper-v5"], targets=["victim@Hopper-v5"], repo=repo, cache=tmp_path / "cache")

    module = repo / "ssmdp" / "victim_training.py"
    module.write_text(module.read_text() + "# a comment changes no result\n")
    same = check("HEAD", **args)
    assert same.equivalent and same.compared >= 5, same
    assert "executed/Hopper-v5/01_victim.ipynb" in same.skipped

    params = repo / "params.yaml"
    text = params.read_text()
    assert "  evaluation: 900000\n" in text
    params.write_text(text.replace("  evaluation: 900000\n", "  evaluation: 2000000\n"))
    other = check("HEAD", **args)  # the base side comes from the cache
    assert not other.equivalent
    assert other.difference.stage == "victim@Hopper-v5"
    assert other.difference.path.startswith("data/Hopper-v5/victim/")
