"""Ray for one stage's grid of independent, seeded runs: every local core, or a cluster at ``RAY_ADDRESS``."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

from ssmdp.layout import WORKER_LOG

#: ``remote(f)`` of :func:`ray_session`: ``f`` as a Ray task, called with ``f``'s arguments.
Submit = Callable[[Callable[..., Any]], Callable[..., Any]]


@contextmanager
def ray_session(log_dir: str | Path | None = None) -> Iterator[Submit]:
    """Start Ray (unless it runs already) for the block; yield ``remote(f)``, which submits ``f`` as a
    one-CPU task that is not retried.

    What the workers print goes to ``log_dir / WORKER_LOG`` (nowhere if ``log_dir`` is None), not to
    the notebook: a stage prints one line per finished run (:func:`gather`) and the summaries its
    runs return.
    """
    import ray  # only the grid stages need Ray

    log_file = None if log_dir is None else str(Path(log_dir).resolve() / WORKER_LOG)
    if log_file is not None:
        Path(log_file).parent.mkdir(parents=True, exist_ok=True)
    started = not ray.is_initialized()
    if started:
        # Ray's C++ core logs at INFO to the driver's stderr (e.g. its auth token); errors still show.
        os.environ.setdefault("RAY_BACKEND_LOG_LEVEL", "error")
        ray.init(
            address=os.environ.get("RAY_ADDRESS"),
            include_dashboard=False,
            log_to_driver=False,
            logging_level="ERROR",
        )
    task = ray.remote(num_cpus=1, max_retries=0)(_logged).remote

    def remote(f: Callable[..., Any]) -> Callable[..., Any]:
        return lambda *args, **kwargs: task(f, log_file, *args, **kwargs)

    try:
        yield remote
    finally:
        if started:
            ray.shutdown()


def gather(refs: Sequence[Any], what: str) -> list[Any]:
    """``ray.get(refs)``, in their order, printing a short line as each run finishes."""
    import ray

    t0, pending = time.perf_counter(), list(refs)
    print(f"[ray] {what}: {len(refs)} runs", flush=True)
    while pending:
        _, pending = ray.wait(pending, num_returns=1)
        print(f"  {len(refs) - len(pending)}/{len(refs)} ({time.perf_counter() - t0:,.0f} s)", flush=True)
    return ray.get(list(refs))


def put(value: Any) -> Any:
    """``ray.put``: one copy of a large argument that many tasks share."""
    import ray

    return ray.put(value)


def _logged(f: Callable[..., Any], log_file: str | None, *args: Any, **kwargs: Any) -> Any:
    if log_file is None:
        return f(*args, **kwargs)
    with open(log_file, "a", buffering=1) as log, redirect_stdout(log), redirect_stderr(log):
        return f(*args, **kwargs)
