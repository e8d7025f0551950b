"""Named random streams: one seed spawned into independent, stable generators.

`stream(seed, "data")` and `stream(seed, "placement")` never share state, so switching one
component off does not shift the numbers another one sees. Names are hashed with CRC-32 (stable
across runs and machines, unlike `hash`).
"""

from __future__ import annotations

import zlib

import numpy as np


def stream_key(name: str) -> int:
    return zlib.crc32(name.encode("utf-8"))


def seed_sequence(seed: int, name: str) -> np.random.SeedSequence:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.SeedSequence(int(seed), spawn_key=(stream_key(name),))


def stream(seed: int, name: str) -> np.random.Generator:
    """The generator of stream `name` under `seed`."""
    return np.random.Generator(np.random.PCG64(seed_sequence(seed, name)))


def child_seeds(seed: int, name: str, count: int) -> list[int]:
    """`count` independent integer seeds derived from (seed, name), e.g. episode seeds."""
    words = seed_sequence(seed, name).generate_state(count * 2, dtype=np.uint32)
    return [int(words[2 * i]) << 32 | int(words[2 * i + 1]) for i in range(count)]
