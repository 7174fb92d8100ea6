"""Small-vector arithmetic written as element-wise operations.

XLA ends a fused kernel at every reduction, dot and scatter: on the GPU each is a
kernel launch of its own, on the CPU a separate loop over the batch. The
walker's sums run over axes of 2 to 18 elements and its dots over 3-vectors, so
writing them as adds of static slices lets XLA fuse them with their producers
and consumers. The results equal ``jnp.sum``/``@``/``.at[].set`` up to the order
of the additions.

Whether the sums are written out is a trace-time mode (:func:`sums`, set by
``sim.step`` from ``SimConfig.small_sums``). The default keeps XLA reductions:
on the CPU they are faster (written out, XLA:CPU recomputes the summed products
inside every consumer loop; benchmarks/RESULTS.md), and on the GPU the
written-out form is not measured yet (``benchmarks/gpu_ab.sh`` does it).
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp

from reflex_mjx.types import Array


SUMS = ("reduce", "elementwise")
_mode = ["reduce"]


@contextlib.contextmanager
def sums(mode: str):
    """Trace the enclosed code with small sums as XLA reductions ("reduce") or
    written out as adds of slices ("elementwise")."""
    if mode not in SUMS:
        raise ValueError(f"small_sums must be one of {SUMS}, got {mode!r}")
    _mode.append(mode)
    try:
        yield
    finally:
        _mode.pop()


def _elementwise() -> bool:
    return _mode[-1] == "elementwise"


def sum_small(x: Array, axis: int | tuple[int, ...] = -1, keepdims: bool = False) -> Array:
    """``jnp.sum(x, axis, keepdims=keepdims)``, as a chain of adds of slices in
    the elementwise mode."""
    if not _elementwise():
        return jnp.sum(x, axis=axis, keepdims=keepdims)
    axes = (axis,) if isinstance(axis, int) else tuple(axis)
    axes = sorted({a % x.ndim for a in axes})
    for a in axes:
        n = x.shape[a]
        acc = jax.lax.slice_in_dim(x, 0, 1, axis=a)
        for k in range(1, n):
            acc = acc + jax.lax.slice_in_dim(x, k, k + 1, axis=a)
        x = acc
    return x if keepdims else jnp.squeeze(x, axes)


def dot(a: Array, b: Array, keepdims: bool = False) -> Array:
    """Dot product over the last axis (broadcasting the others)."""
    return sum_small(a * b, -1, keepdims)


def mean_small(x: Array, axis: int = -1) -> Array:
    return sum_small(x, axis) / x.shape[axis]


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
