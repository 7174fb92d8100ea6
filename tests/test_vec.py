"""The scatter-free small-vector helpers equal the operations they replace, and
the rollout's shared step index equals the per-walker one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import params, sim, vec


def test_dot_all_place_set_row():
    rng = np.random.default_rng(1)
    a = jnp.asarray(rng.standard_normal((4, 2, 3)), jnp.float32)
    b = jnp.asarray(rng.standard_normal(3), jnp.float32)
    np.testing.assert_allclose(vec.dot(a, b), a @ b, rtol=1e-6, atol=1e-6)
    assert vec.dot(a, b, keepdims=True).shape == (4, 2, 1)
    jaxpr = str(jax.make_jaxpr(lambda x: (vec.place(7, 2, x), vec.set_row(a, 1, a[0])))(b))
    assert "scatter" not in jaxpr and "dot_general" not in str(jax.make_jaxpr(vec.dot)(a, b))
    m = jnp.asarray([[True, True], [True, False]])
    assert bool(vec.all_small(m)) is False and bool(vec.all_small(m[0])) is True
    x = jnp.arange(1.0, 4.0)
    np.testing.assert_array_equal(vec.place(7, 2, x), jnp.zeros(7).at[2:5].set(x))
    np.testing.assert_array_equal(vec.set_row(a, 2, b[None].repeat(2, 0)),
                                  a.at[2].set(b[None].repeat(2, 0)))


@pytest.mark.slow
def test_rollout_index_equals_state_index():
    """rollout() hands step() its loop index (unbatched under vmap); stepping
    with the state's own counter gives the same walkers, delay lines included."""
    env = sim.make_env()
    phys = sim.default_phys()
    tab_nominal = np.asarray(params.default_table().nominal)
    pop = jnp.asarray(np.stack([tab_nominal, tab_nominal * 1.01]), jnp.float32)
    n = 120  # > the longest delay line (40 steps), so every slot is reused

    def own(pv):
        s = sim.init_state(env, pv, phys)
        s, _ = jax.lax.scan(lambda c, _: (sim.step(env, pv, phys, c)[0], None), s, None,
                            length=n)
        return s

    a = jax.jit(jax.vmap(lambda pv: sim.rollout(env, pv, phys, n)[0]))(pop)
    b = jax.jit(jax.vmap(own))(pop)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
