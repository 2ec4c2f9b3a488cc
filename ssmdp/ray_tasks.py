"""Ray for one stage's grid of independent, seeded runs: every local core, or a cluster at ``RAY_ADDRESS``."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any


@contextmanager
def ray_session() -> Iterator[Callable[[Callable[..., Any]], Callable[..., Any]]]:
    """Start Ray (unless it runs already) for the block; yield ``remote(f)``, which submits ``f`` as a
    one-CPU task that is not retried. The workers' logs stay in Ray's own files: a stage prints the
    summaries its runs return."""
    import ray  # only the grid stages need Ray

    started = not ray.is_initialized()
    if started:
        ray.init(
            address=os.environ.get("RAY_ADDRESS"),
            include_dashboard=False,
            log_to_driver=False,
            logging_level="ERROR",
        )

    def remote(f: Callable[..., Any]) -> Callable[..., Any]:
        return ray.remote(num_cpus=1, max_retries=0)(f).remote

    try:
        yield remote
    finally:
        if started:
            ray.shutdown()
