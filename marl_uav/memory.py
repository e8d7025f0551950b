"""Will it fit this machine? One rule for every size a user can set: an estimate of the bytes a
build allocates up front, made before anything is allocated, against `MEMORY_SHARE` of the
machine's physical memory; over it, one `ConfigError` naming the estimate, the limit and the
field(s) that drive it.

Callers: the synthetic logit table (`data.synthetic_samples`, `World.build`), the batched
TorchRL env (`num_envs`), a run (`train.replay_episodes` and the other sizes,
`marl_uav.training.limits`) and a population (its members together). Numpy-free: the sim's
floor may use it. Physical memory, not the memory free right now, so the rule does not change
with what else the machine runs.
"""

from __future__ import annotations

import os

from marl_uav.schema import ConfigError

MEMORY_SHARE = 0.8
"""A build may plan to use at most this share of the machine's physical memory."""


def physical_memory() -> int | None:
    """Bytes of physical memory (None where the OS does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def memory_limit() -> int | None:
    """The bytes a build may plan to use (None: unknown, so no limit)."""
    total = physical_memory()
    return None if total is None else int(MEMORY_SHARE * total)


def check_memory(need: int | float, where: str, what: str, fields: str) -> None:
    """ConfigError if `need` bytes exceed `memory_limit()`: `where: what needs about X GiB …, over
    the limit of Y GiB …; from FIELDS; lower them`."""
    limit = memory_limit()
    if limit is None or need <= limit:
        return
    raise ConfigError(
        f"{where}: {what} needs about {need / 2**30:.3g} GiB up front, over the limit of {limit / 2**30:.3g} GiB "
        f"({MEMORY_SHARE:.0%} of this machine's memory); from {fields}; lower it"
    )
