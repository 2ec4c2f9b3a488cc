"""Ray sessions: results in submission order, workers' output in the log beside the outs, one
short line per finished run in the notebook."""

from __future__ import annotations

from ssmdp.layout import WORKER_LOG
from ssmdp.ray_tasks import gather, ray_session


def test_workers_print_to_the_log_and_the_driver_says_a_line_per_run(tmp_path, capsys):
    # Builtins, so that workers need not import this test module.
    with ray_session(tmp_path) as remote:
        said = gather([remote(print)(f"worker line {i}") for i in range(3)], "printing")
        powers = gather([remote(pow)(2, k) for k in (5, 1, 3)], "powers")
    assert said == [None] * 3 and powers == [32, 2, 8]
    log = (tmp_path / WORKER_LOG).read_text()
    assert all(f"worker line {i}" in log for i in range(3))
    printed = capsys.readouterr().out
    assert "worker line" not in printed
    assert "[ray] printing: 3 runs" in printed and "3/3" in printed
    assert len(printed.splitlines()) == 2 * (1 + 3)
