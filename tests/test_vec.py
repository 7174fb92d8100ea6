"""Element-wise small-vector helpers equal the reductions they replace, and the
rollout's shared step index equals the per-walker one."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import params, sim, vec


@pytest.mark.parametrize("axis,keepdims", [(-1, False), (0, True), ((1, 2), False),
                                           ((0, 3), True)])
@pytest.mark.parametrize("mode", ["elementwise", "reduce"])
def test_sum_small_equals_sum(axis, keepdims, mode):
    x = jnp.asarray(np.random.default_rng(0).standard_normal((2, 3, 4, 5)), jnp.float32)
    with vec.sums(mode):
        got = vec.sum_small(x, axis, keepdims)
        jaxpr = str(jax.make_jaxpr(lambda y: vec.sum_small(y, axis, keepdims))(x))
    np.testing.assert_allclose(got, jnp.sum(x, axis=axis, keepdims=keepdims),
                               rtol=1e-6, atol=1e-6)
    assert ("reduce_sum" in jaxpr) == (mode == "reduce")


def test_sums_mode_is_validated_and_restored():
    with pytest.raises(ValueError, match="small_sums"):
        with vec.sums("fast"):
            pass
    with vec.sums("elementwise"):
        with vec.sums("reduce"):
            assert not vec._elementwise()
        assert vec._elementwise()


def test_dot_mean_all_place_set_row():
    rng = np.random.default_rng(1)
    a = jnp.asarray(rng.standard_normal((4, 2, 3)), jnp.float32)
    b = jnp.asarray(rng.standard_normal(3), jnp.float32)
    with vec.sums("elementwise"):
        np.testing.assert_allclose(vec.dot(a, b), a @ b, rtol=1e-6, atol=1e-6)
    assert vec.dot(a, b, keepdims=True).shape == (4, 2, 1)
    np.testing.assert_allclose(vec.mean_small(a, 1), jnp.mean(a, axis=1), rtol=1e-6)
    m = jnp.asarray([[True, True], [True, False]])
    assert bool(vec.all_small(m)) is False and bool(vec.all_small(m[0])) is True
    x = jnp.arange(1.0, 4.0)
    np.testing.assert_array_equal(vec.place(7, 2, x), jnp.zeros(7).at[2:5].set(x))
    np.testing.assert_array_equal(vec.set_row(a, 2, b[None].repeat(2, 0)),
                                  a.at[2].set(b[None].repeat(2, 0)))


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


def test_elementwise_sums_walk_like_reductions():
    """small_sums="elementwise" changes only the order of additions: a 0.3 s walk
    of two walkers ends where the default one does, within the float32 spread of
    the default path itself (on this window, the default in float32 against float64
    differed by up to 0.031 in qpos, measured 2026-12-15; the two orders of
    addition by up to 0.016: the stiff contact's stick/slip switches amplify
    rounding)."""
    phys = sim.default_phys()
    nominal = np.asarray(params.default_table().nominal)
    pop = jnp.asarray(np.stack([nominal, nominal * 1.01]), jnp.float32)
    out = {}
    for mode in ("reduce", "elementwise"):
        env = sim.make_env(sim.with_options(sim.SimConfig(), small_sums=mode))
        s = jax.jit(jax.vmap(lambda pv: sim.rollout(env, pv, phys, 600)[0]))(pop)
        out[mode] = (np.asarray(s.data.qpos), np.asarray(s.energy))
    np.testing.assert_allclose(out["elementwise"][0], out["reduce"][0], atol=0.031)
    np.testing.assert_allclose(out["elementwise"][1], out["reduce"][1], rtol=0.02)
