"""Fixed-length ring buffers for neural transmission delays.

A buffer of length n holds the last n samples. At step i the caller first
reads slot ``i % n`` (written at step i - n) and then overwrites it with the
current sample, which yields an exact n-step delay. n is a static Python int
(``n = round(delay / dt)``), so shapes never depend on data.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from reflex_mjx.types import Array


def n_steps(delay: float, dt: float) -> int:
    """Number of steps of a delay [s] at time step dt [s] (at least 1)."""
    n = int(round(delay / dt))
    if abs(n * dt - delay) > 1e-6 * max(delay, dt):
        raise ValueError(f"delay {delay} s is not a multiple of dt = {dt} s")
    return max(n, 1)


def init(sample: Array, n: int) -> Array:
    """Buffer (n, *sample.shape) filled with ``sample`` (a constant history)."""
    return jnp.broadcast_to(sample, (n,) + sample.shape)


def read(buf: Array, i: Array) -> Array:
    """The sample pushed n steps before step ``i`` (n = len(buf))."""
    return jax.lax.dynamic_index_in_dim(buf, i % buf.shape[0], keepdims=False)


def push(buf: Array, i: Array, sample: Array) -> Array:
    """Store ``sample`` as the value of step ``i`` (after :func:`read`)."""
    return jax.lax.dynamic_update_index_in_dim(buf, sample.astype(buf.dtype), i % buf.shape[0], 0)
