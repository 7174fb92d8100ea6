"""The CPU step kernel (reflex_mjx.kernels.c): the scalar program written out as C
with 8-walker vectors, against the XLA step and the XLA rollout."""

import ctypes

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import sim
from reflex_mjx import params as params_lib
from reflex_mjx.kernels import select
from reflex_mjx.kernels import c as ckernel

pytestmark = pytest.mark.skipif(not ckernel.available(), reason="no C compiler")


def test_c_step_matches_xla_step(fused, perturbed, assert_next_state_close):
    """One step of 3 walkers (padded to a vector of 8) through the compiled C
    program equals the XLA step to float32 rounding: the same tolerances as the
    scalar program's check in tests/test_kernel.py, with sin, cos, exp and log
    from the kernel's vector polynomials."""
    env, phys = fused
    pv, s, ref = perturbed
    info = {}
    adv = ckernel.make_advance(env, 1, info=info)
    got = jax.jit(lambda p, st: adv(p, phys, st))(pv, s)
    assert_next_state_close(got, ref)
    assert info["n_ops"] > 10_000 and "compile_s" in info


def test_c_steps_in_one_call_equal_single_steps(fused, perturbed):
    """Three steps in one call equal three calls of one step bit for bit: the
    delay lines' slots follow the step index across calls."""
    env, phys = fused
    pv, s, _ = perturbed
    one = jax.jit(lambda p, st: ckernel.make_advance(env, 1)(p, phys, st))
    three = jax.jit(lambda p, st: ckernel.make_advance(env, 3)(p, phys, st))
    a = one(pv, one(pv, one(pv, s)))
    b = three(pv, s)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def test_c_rollout_agrees_with_xla(fused, walk_2s):
    """2 s of the shipped gait through the C kernel (the fast path) against the
    reference path (MJX's own stages, XLA; tests/test_sim.py's reference walk),
    with the tolerance of the fused pipeline against the reference path there:
    the two compute the same dynamics in differently ordered float32 arithmetic
    (and other sin, cos, exp, log), which the walker's contact switches amplify;
    5e-3 relative is 5x below the 0.5 ms time-step error (2.5 % in distance). At
    2 s and 20 s the C kernel and the fused XLA step agree as closely as the
    fused and lean XLA pipelines (benchmarks/RESULTS.md)."""
    env, phys = fused
    x = params_lib.load("assets/params/walk_1p3_tightrope.toml")
    got = jax.jit(select.make_population_eval(env, phys, sim.n_steps_for(2.0, 5e-4), "c"))(
        jnp.asarray(x[None], jnp.float32))
    ref = walk_2s["mjx", 1]
    assert not bool(got["fell"][0]) and not bool(ref["fell"])
    for k in ("distance_m", "energy_J", "cot", "final_com"):
        np.testing.assert_allclose(np.asarray(got[k][0]), np.asarray(ref[k]), rtol=5e-3,
                                   atol=2e-2 if k != "energy_J" else 0.0, err_msg=k)
    assert int(got["n_strikes"][0]) == int(ref["n_strikes"])


def test_c_kernel_walker_is_independent_of_its_batch(fused, perturbed):
    """A walker's 20 steps through the C kernel are the same bits alone and in
    lane 4 or 8 of a batch of 10 (the second 8-lane vector, padded): search
    batches and a walker checked alone take the same path."""
    env, phys = fused
    pv, s, _ = perturbed
    adv = jax.jit(lambda p, st: ckernel.make_advance(env, 20)(p, phys, st))

    def pick(idx):
        idx = np.asarray(idx)
        return pv[idx], jax.tree.map(lambda a: a[idx] if getattr(a, "ndim", 0) else a, s)

    alone = jax.device_get(adv(*pick([0])))
    for pos in (4, 8):
        idx = [1 + (k % 2) for k in range(10)]
        idx[pos] = 0
        got = jax.device_get(adv(*pick(idx)))
        for x, y in zip(jax.tree.leaves(alone), jax.tree.leaves(got), strict=True):
            if getattr(x, "ndim", 0):
                np.testing.assert_array_equal(x[0], y[pos])


def test_c_kernel_freezes_a_diverged_walker(fused, perturbed):
    """A walker whose state blows up inside the C kernel is frozen at its last
    finite state and costs a fall (finite), as on the XLA path
    (tests/test_sim.py), and its neighbours in the same 8-walker vector go on."""
    env, phys = fused
    pv, s, _ = perturbed
    s_bad = s.replace(data=s.data.replace(qvel=s.data.qvel.at[1, 6].set(jnp.inf)))
    adv = ckernel.make_advance(env, 20)

    def run(p, st):
        st = adv(p, phys, st)
        return st, jax.vmap(lambda x: sim.summarize(env, x, 20 * env.cfg.dt))(st)

    st, out = jax.device_get(jax.jit(run)(pv, s_bad))
    assert bool(out["fell"][1]) and np.all(np.isfinite(out["cost"]))
    assert 199.0 <= float(out["cost"][1]) <= 200.0
    assert np.all(np.isfinite(st.data.qpos)) and np.all(st.alive[[0, 2]])


def test_c_kernel_is_the_cpu_default(fused):
    env, _ = fused
    assert select.use_step_kernel(env, "auto") == (jax.default_backend() != "gpu")
    lean = sim.make_env(sim.SimConfig(pipeline="lean"))
    assert not select.use_step_kernel(lean, "auto")


def test_c_kernel_refuses_bad_input(fused, monkeypatch):
    env, _ = fused
    with pytest.raises(ValueError, match="n_steps"):
        ckernel.make_advance(env, 0)
    with pytest.raises(ValueError, match="math"):
        ckernel.make_advance(env, 10, math="fast")
    with pytest.raises(ValueError, match="threads"):
        ckernel.make_advance(env, 10, threads=-1)
    with pytest.raises(ValueError, match="pipeline='fused'"):
        ckernel.make_advance(sim.make_env(sim.SimConfig(pipeline="lean")), 10)
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert not ckernel.available()
    with pytest.raises(ckernel.CompilerError, match="C compiler"):
        ckernel.build_async("int walker_lanes(void) { return 8; }")


def test_c_emitter_math_matches_numpy(tmp_path, monkeypatch):
    """The vector sin, cos, exp, log, the NaN-propagating max and min, selects and
    conversions of the generated C, on inputs over their ranges and the special
    values, against numpy in float32: within 2 ulp where numpy's result is
    normal, and the same NaNs, infinities and zeros."""
    monkeypatch.setenv("REFLEX_MJX_CACHE", str(tmp_path))
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-40, 40, 4000), rng.uniform(-1e-3, 1e-3, 500),
                        rng.uniform(-100, 100, 500), [0.0, -0.0, np.inf, -np.inf, np.nan,
                                                       1e-40, 88.7, 89.0, -104.0, -87.0]])
    y = rng.uniform(-5, 5, x.size)
    x, y = x.astype(np.float32), y.astype(np.float32)

    def f(a, b):
        la = jnp.log(jnp.abs(a))
        return (jnp.sin(a), jnp.cos(a), jnp.exp(a), la, jnp.maximum(a, b),
                jnp.minimum(a, b), jnp.where(a > b, a, b * 2.0),
                (a > 0).astype(jnp.float32), jnp.sqrt(jnp.abs(a)), jnp.isfinite(a))

    closed = jax.make_jaxpr(f)(jnp.float32(1), jnp.float32(1))
    em = ckernel.CEmitter()
    a_in, b_in = ckernel.CVal("a", np.float32), ckernel.CVal("b", np.float32)
    outs = em.run_closed(closed, [np.array(a_in, object), np.array(b_in, object)])
    outs = [em.as_value(o[()]) for o in outs]
    body = "\n".join("    " + ln for ln in em.const_decls() + em.lines)
    stores = "\n".join(f"    {'stf' if o.dtype == np.float32 else 'sti'}"
                       f"(({'float' if o.dtype == np.float32 else 'int32_t'} *)out + "
                       f"((size_t){k} * n + j), {o.name});" for k, o in enumerate(outs))
    src = ckernel.prelude() + f"""
int walker_lanes(void) {{ return W; }}
int walker_steps_mt(int32_t n, int32_t u1, int64_t u2, int32_t u3, float *xa, int32_t *u4,
                    const float *xb, float *out, float *u5, float *u6) {{
  for (int32_t j = 0; j < n; j += W) {{
    const vf a = ldf(xa + j), b = ldf(xb + j);
{body}
{stores}
  }}
  return 0;
}}
"""
    lib, _ = ckernel.build(src)
    n = -(-x.size // 8) * 8
    xa, xb = np.zeros(n, np.float32), np.zeros(n, np.float32)
    xa[:x.size], xb[:x.size] = x, y
    out = np.zeros((len(outs), n), np.float32)
    P = ctypes.POINTER(ctypes.c_float)
    lib.walker_steps_mt(n, 0, 0, 1, xa.ctypes.data_as(P), None, xb.ctypes.data_as(P),
                        out.ctypes.data_as(P), None, None)
    x64 = x.astype(np.float64)
    with np.errstate(all="ignore"):
        ref = [np.sin(x64), np.cos(x64), np.exp(x64), np.log(np.abs(x64)), np.maximum(x, y),
               np.minimum(x, y), np.where(x > y, x, y * np.float32(2)), (x > 0) * 1.0,
               np.sqrt(np.abs(x64)), np.isfinite(x)]
    worst = {}
    for k, r in enumerate(ref):
        g = out[k, :x.size]
        if r.dtype == np.bool_:
            np.testing.assert_array_equal(g.view(np.int32) != 0, r)
            continue
        with np.errstate(over="ignore"):
            r = r.astype(np.float32)
        np.testing.assert_array_equal(np.isnan(g), np.isnan(r))
        fin = np.isfinite(r) & (np.abs(r) >= np.finfo(np.float32).tiny)
        other = ~fin & ~np.isnan(r)
        # infinities, zeros and subnormals (exp's tail: to a few subnormal steps)
        np.testing.assert_allclose(g[other], r[other], rtol=0, atol=1e-44)
        # ulps of the result, or of 1 for results near zero (sin, cos at their roots)
        scale = np.maximum(np.abs(r[fin]), 1.0 if k < 2 else 0.0)
        worst[k] = float(np.max(np.abs(g[fin] - r[fin]) / np.spacing(scale.astype(np.float32))))
    assert max(worst.values()) <= 2.0, worst


def test_cache_dir_falls_back_and_keys_on_the_cpu(monkeypatch, tmp_path):
    monkeypatch.setenv("REFLEX_MJX_CACHE", "/dev/null/cannot")  # not a directory
    d = ckernel.cache_dir()
    assert d.is_dir() and str(d).startswith(str(__import__("tempfile").gettempdir()))
    monkeypatch.setenv("REFLEX_MJX_CACHE", str(tmp_path))
    assert ckernel.cache_dir() == tmp_path / "ckernel"
    # a library built for one CPU is never found for another
    src = ckernel.prelude() + "int walker_lanes(void) { return W; }\n"
    key_here = ckernel._cache_key(src, "cc", ())
    monkeypatch.setattr(ckernel, "host_id", lambda: "another cpu")
    assert ckernel._cache_key(src, "cc", ()) != key_here


def test_cpu_name_reads_the_model_and_falls_back_to_the_machine(monkeypatch):
    import platform

    name = ckernel.cpu_name()
    assert isinstance(name, str) and name
    assert name in ckernel.host_id().split("\0") or name == platform.machine()
    monkeypatch.setattr(ckernel, "_cpuinfo", lambda keys: [])  # no /proc/cpuinfo
    assert ckernel.cpu_name() == platform.machine()


def test_gcc_only_flags_go_to_gcc_alone(tmp_path):
    """The register-allocator flags are GCC's; another compiler (clang, the cc of
    macOS) gets the portable flags only."""
    fake = tmp_path / "clang"
    fake.write_text("#!/bin/sh\necho 'clang version 18.0.0'\n")
    fake.chmod(0o755)
    assert ckernel.default_flags(str(fake)) == ckernel.DEFAULT_FLAGS
    cc = ckernel.find_compiler()
    if "Free Software Foundation" in __import__("subprocess").run(
            [cc, "--version"], capture_output=True, text=True).stdout:
        assert ckernel.default_flags(cc) == ckernel.DEFAULT_FLAGS + ckernel.GCC_FLAGS
