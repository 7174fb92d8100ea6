"""Small-vector helpers that keep scatters and dots out of the step.

XLA ends a fused kernel at every scatter and dot: on the GPU each is a kernel
launch of its own, on the CPU a separate loop over the batch. Placing a block
into zeros (:func:`place`), replacing a row (:func:`set_row`) and and-ing a few
booleans (:func:`all_small`) are written as pads, stacks and chains of ands,
which XLA fuses with their neighbours; :func:`dot` is a multiply and a sum over
the last axis (3-vectors), not a dot instruction.

Small sums themselves stay XLA reductions: written out as adds of slices they
were 19 % slower on the CPU (XLA:CPU recomputes the summed products inside
every consumer loop) and no faster on an H100 (155 vs 156 us per step at
population 64; benchmarks/RESULTS.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from reflex_mjx.types import Array


def dot(a: Array, b: Array, keepdims: bool = False) -> Array:
    """Dot product over the last axis (broadcasting the others)."""
    return jnp.sum(a * b, -1, keepdims=keepdims)


def place(n: int, start: int, x: Array, axis: int = 0) -> Array:
    """Zeros of length ``n`` along ``axis`` with ``x`` written from ``start``:
    ``jnp.zeros(...).at[start:start + len(x)].set(x)`` without a scatter."""
    shape = list(x.shape)
    pad = [(0, 0, 0)] * x.ndim
    pad[axis] = (start, n - start - shape[axis], 0)
    return jax.lax.pad(x, jnp.zeros((), x.dtype), pad)


def set_row(x: Array, i: int, row: Array) -> Array:
    """``x.at[i].set(row)`` for a static ``i`` along axis 0 without a scatter."""
    rows = [row if k == i else x[k] for k in range(x.shape[0])]
    return jnp.stack(rows)


def all_small(x: Array) -> Array:
    """``jnp.all(x)`` of a small boolean array as a chain of ands."""
    flat = x.reshape(-1)
    acc = flat[0]
    for k in range(1, flat.shape[0]):
        acc = acc & flat[k]
    return acc
