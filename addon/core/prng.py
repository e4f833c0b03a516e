"""The kernel's hash, seeding and PRNG (spec §2), vectorised over numpy arrays.

Integer semantics follow the reference platform (Mesa llvmpipe, spec §0.2, §9.1-9.3):
int32 wrap-around, float->u32 conversion giving 0xFFFFFFFF for a <= -1, and
phi(n) = P[n mod 1024] for every int32 n.
"""
from __future__ import annotations

import numpy as np

F32 = np.float32
_MULT = np.uint32(3039177861)
_TWO32 = F32(4294967296.0)


def to_u32_bits(a: np.ndarray) -> np.ndarray:
    """U(a) of spec §0.2, returned as the int32 with the same bit pattern.

    trunc(a) for -1 < a < 2**32 (so 0 for -1 < a < 0); 0xFFFFFFFF (int32 -1)
    for a <= -1, a >= 2**32 and NaN.  numpy's astype(uint32) is undefined there.
    """
    a = np.asarray(a, dtype=F32)
    ok = (a > F32(-1.0)) & (a < _TWO32)
    t = np.where(ok, np.trunc(a), F32(-1.0)).astype(np.int64)
    return t.astype(np.int32)  # wraps 2**32-1 -> -1, keeps the bit pattern


def phi(perm: np.ndarray, n: np.ndarray) -> np.ndarray:
    """phi(n) = P[n mod 1024] (int32 in, int32 out)."""
    return perm[np.bitwise_and(n, 1023)]


def seeding(perm: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """seeding(a, b, 0) -> u32 state (a, b: int32 bit patterns of the u32 arguments)."""
    a = np.asarray(a, dtype=np.int32)
    b = np.asarray(b, dtype=np.int32)
    pc = perm[0]  # phi(0): c is always 0 in this kernel
    with np.errstate(over="ignore"):
        A = phi(perm, a + phi(perm, b + pc))
        B = phi(perm, np.int32(3) * a + phi(perm, np.int32(4) * b + pc))
    return (A.astype(np.uint32) + np.uint32(32768) * B.astype(np.uint32)).astype(np.uint32)


def next_draw(state: np.ndarray):
    """One next(): returns (new_state, draw in [-1, 1] float32)."""
    with np.errstate(over="ignore"):
        s = (state * _MULT).astype(np.uint32)
    r = (s.astype(F32) / _TWO32) * F32(2.0) - F32(1.0)
    return s, r.astype(F32)


def draws(state: np.ndarray, n: int):
    """n successive draws; returns (state, list of arrays)."""
    out = []
    for _ in range(n):
        state, r = next_draw(state)
        out.append(r)
    return state, out
