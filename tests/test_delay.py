"""Ring-buffer transmission delays (spec B.1, H)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import delay


def test_n_steps_exact_multiples():
    assert delay.n_steps(0.02, 0.0005) == 40
    assert delay.n_steps(0.01, 0.0005) == 20
    assert delay.n_steps(0.005, 0.0005) == 10
    assert delay.n_steps(0.02, 0.001) == 20
    assert isinstance(delay.n_steps(0.02, 0.0005), int)


@pytest.mark.parametrize("d,dt", [(0.0203, 0.0005), (0.02, 0.0003), (0.005, 0.002)])
def test_n_steps_non_multiple_raises(d, dt):
    with pytest.raises(ValueError, match="multiple"):
        delay.n_steps(d, dt)


def _run_impulse(n, k, total, width=3):
    """Python loop in the simulator's order: read slot i, then push sample i."""
    buf = delay.init(jnp.zeros(width), n)
    assert buf.shape == (n, width)
    hits = []
    for i in range(total):
        out = np.asarray(delay.read(buf, jnp.int32(i)))
        if np.any(out != 0.0):
            hits.append((i, out.copy()))
        sample = jnp.full(width, float(i == k)) * jnp.arange(1.0, width + 1.0)
        buf = delay.push(buf, jnp.int32(i), sample)
    return hits


@pytest.mark.parametrize("seed", range(5))
def test_impulse_comes_out_exactly_n_steps_later(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 45))
    k = int(rng.integers(0, 2 * n + 3))  # also past one wrap-around of the ring
    hits = _run_impulse(n, k, total=k + n + 12)
    assert len(hits) == 1, (n, k, hits)
    i, out = hits[0]
    assert i == k + n
    np.testing.assert_array_equal(out, [1.0, 2.0, 3.0])


def test_constant_history_is_read_before_first_push():
    buf = delay.init(jnp.array([4.0, 5.0]), 7)
    for i in range(7):
        np.testing.assert_array_equal(np.asarray(delay.read(buf, jnp.int32(i))), [4.0, 5.0])
        buf = delay.push(buf, jnp.int32(i), jnp.array([float(i), 0.0]))
    # after n pushes the reads replay the pushed samples in order
    for i in range(7, 14):
        assert float(delay.read(buf, jnp.int32(i))[0]) == i - 7
        buf = delay.push(buf, jnp.int32(i), jnp.zeros(2))


def test_scan_matches_python_loop():
    n, total = 6, 25
    xs = jnp.asarray(np.random.default_rng(3).standard_normal((total, 2)), jnp.float32)

    def body(carry, x):
        buf, i = carry
        out = delay.read(buf, i)
        return (delay.push(buf, i, x), i + 1), out

    (_, _), outs = jax.lax.scan(body, (delay.init(jnp.zeros(2), n), jnp.int32(0)), xs)
    outs = np.asarray(outs)
    np.testing.assert_array_equal(outs[:n], 0.0)
    np.testing.assert_array_equal(outs[n:], np.asarray(xs)[:-n])
