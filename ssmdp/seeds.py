"""Episode seeds: the episodes of one purpose are ``base, base + 1, …``.

Each purpose has its own base in ``params.yaml`` (``seeds:``); :mod:`ssmdp.config` checks the bases
are at least :data:`~ssmdp.config.SEED_SPAN` apart, so no episode serves two purposes.
"""

from __future__ import annotations

from ssmdp.config import SEED_SPAN, ConfigError


def episode_seeds(base: int, n: int) -> list[int]:
    """The ``n`` episode seeds of the purpose whose base seed is ``base``."""
    if not 0 < n <= SEED_SPAN:
        raise ConfigError(f"number of episodes must be in 1..{SEED_SPAN}, got {n}")
    return list(range(base, base + n))
