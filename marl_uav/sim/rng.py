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


def check_seed(seed: object, where: str = "seed", *, none_ok: bool = False) -> int:
    """The one seed rule (sim, envs, streams): a non-negative integer — a Python int of any size
    or a numpy integer, not a bool, float or string — returned as an int; else ValueError."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        alt = " or None" if none_ok else ""
        raise ValueError(
            f"{where}: seed must be a non-negative integer{alt} (a Python or numpy integer, not a bool, "
            f"float or string), got {seed!r}"
        )
    return int(seed)


def seed_sequence(seed: int, name: str) -> np.random.SeedSequence:
    return np.random.SeedSequence(check_seed(seed), spawn_key=(stream_key(name),))


def stream(seed: int, name: str) -> np.random.Generator:
    """The generator of stream `name` under `seed`."""
    return np.random.Generator(np.random.PCG64(seed_sequence(seed, name)))


def child_seeds(seed: int, name: str, count: int) -> list[int]:
    """`count` independent integer seeds derived from (seed, name), e.g. episode seeds."""
    words = seed_sequence(seed, name).generate_state(count * 2, dtype=np.uint32)
    return [int(words[2 * i]) << 32 | int(words[2 * i + 1]) for i in range(count)]


# -- raw PCG64 draws of many named streams at once ---------------------------------------------
# `reset` at large B spends most of its time seeding one PCG64 per episode (~10 µs each:
# SeedSequence hashing + PCG64 seeding in Python-facing code). Both algorithms are fixed by
# numpy's stream-compatibility policy (NEP 19); `raw_draws` runs them vectorised over the seeds
# and checks itself once against numpy (falling back to one generator per seed on any mismatch).
_M32 = 0xFFFFFFFF
_U32 = np.uint64(_M32)
_SS_INIT_A, _SS_MULT_A, _SS_INIT_B, _SS_MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_SS_MIX_L, _SS_MIX_R = np.uint64(0xCA01F9DD), np.uint64(0x4973F715)
_PCG_MULT_HI, _PCG_MULT_LO = 2549297995355413924, 4865540595714422341
_VECTOR_OK: bool | None = None


def _seed_state_words(seeds: np.ndarray, key: int) -> list[np.ndarray]:
    """SeedSequence(seed, spawn_key=(key,)).generate_state(4, uint64) for seeds < 2**64."""
    sh = np.uint64(16)
    hc = _SS_INIT_A

    def hashmix(v: np.ndarray) -> np.ndarray:
        nonlocal hc
        v = v ^ np.uint64(hc)
        hc = (hc * _SS_MULT_A) & _M32
        v = (v * np.uint64(hc)) & _U32
        return v ^ (v >> sh)

    def mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        r = np.bitwise_and(np.subtract(x * _SS_MIX_L, y * _SS_MIX_R), _U32)  # uint64, wrapping
        return r ^ (r >> sh)

    zero = np.zeros_like(seeds)
    # run entropy (seed words, zero-padded to the pool size 4 since a spawn key is given) + key
    entropy = [seeds & _U32, seeds >> np.uint64(32), zero, zero, np.full_like(seeds, key & _M32)]
    pool = [hashmix(entropy[i]) for i in range(4)]
    for s in range(4):
        for d in range(4):
            if s != d:
                pool[d] = mix(pool[d], hashmix(pool[s]))
    for d in range(4):
        pool[d] = mix(pool[d], hashmix(entropy[4]))
    hb = _SS_INIT_B
    words = []
    for i in range(8):
        v = pool[i % 4] ^ np.uint64(hb)
        hb = (hb * _SS_MULT_B) & _M32
        v = (v * np.uint64(hb)) & _U32
        words.append(v ^ (v >> sh))
    return [words[2 * j] | (words[2 * j + 1] << np.uint64(32)) for j in range(4)]


def _mulhi64(a: np.ndarray, b: int) -> np.ndarray:
    a0, a1 = a & _U32, a >> np.uint64(32)
    b0, b1 = np.uint64(b & _M32), np.uint64(b >> 32)
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> np.uint64(32)) + (p01 & _U32) + (p10 & _U32)
    return p11 + (p01 >> np.uint64(32)) + (p10 >> np.uint64(32)) + (mid >> np.uint64(32))


def _pcg_step(hi: np.ndarray, lo: np.ndarray, inc_hi: np.ndarray, inc_lo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """state * MULT + inc (mod 2**128) on (hi, lo) uint64 limbs."""
    m_hi, m_lo = np.uint64(_PCG_MULT_HI), np.uint64(_PCG_MULT_LO)
    new_hi = _mulhi64(lo, _PCG_MULT_LO) + lo * m_hi + hi * m_lo
    new_lo = lo * m_lo
    out_lo = new_lo + inc_lo
    carry = (out_lo < new_lo).astype(np.uint64)
    return new_hi + inc_hi + carry, out_lo


def _raw_draws_vector(seeds: np.ndarray, key: int, count: int) -> np.ndarray:
    v0, v1, v2, v3 = _seed_state_words(seeds, key)
    # pcg64_set_seed: initstate = v0:v1, initseq = v2:v3; inc = initseq << 1 | 1
    inc_hi = (v2 << np.uint64(1)) | (v3 >> np.uint64(63))
    inc_lo = (v3 << np.uint64(1)) | np.uint64(1)
    hi, lo = inc_hi.copy(), inc_lo.copy()  # state = 0 * MULT + inc
    lo2 = lo + v1
    hi = hi + v0 + (lo2 < lo).astype(np.uint64)
    lo = lo2
    hi, lo = _pcg_step(hi, lo, inc_hi, inc_lo)
    out = np.empty((len(seeds), count), dtype=np.uint64)
    for j in range(count):
        hi, lo = _pcg_step(hi, lo, inc_hi, inc_lo)
        x = hi ^ lo
        rot = hi >> np.uint64(58)
        out[:, j] = (x >> rot) | (x << ((np.uint64(64) - rot) & np.uint64(63)))
    return out


def raw_draws(seeds: list[int], name: str, count: int) -> np.ndarray:
    """(B, count) uint64: the first `count` raw outputs of `stream(seed, name)`'s bit generator
    for each seed (what `np.random.PCG64(seed_sequence(seed, name)).random_raw(count)` gives)."""
    global _VECTOR_OK
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            seed_sequence(s, name)  # raises the usual error naming the seed
    if _VECTOR_OK is None and len(seeds) >= 32:
        probe = [0, 1, 7, 2**32 + 5, 2**63 + 11, 2**64 - 1]
        ref = np.stack([np.random.PCG64(seed_sequence(s, "probe")).random_raw(3) for s in probe])
        got = _raw_draws_vector(np.array(probe, dtype=np.uint64), stream_key("probe"), 3)
        _VECTOR_OK = bool(np.array_equal(ref, got))
    # below ~32 seeds the ~400 vectorised numpy calls cost more than seeding each generator
    if len(seeds) < 32 or not _VECTOR_OK or any(s >= 2**64 for s in seeds):
        return np.stack([np.random.PCG64(seed_sequence(s, name)).random_raw(count) for s in seeds])
    return _raw_draws_vector(np.array(seeds, dtype=np.uint64), stream_key(name), count)
