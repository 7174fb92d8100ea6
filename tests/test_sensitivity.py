"""Gradients of the pure modules and of short rollouts (style guide B6, issue 5).

* ``check_grads`` (order 1, fwd and rev) on muscle, contact, delay and reflex
  functions at interior points (away from their switches).
* A float64 finite-difference check of the outcome Jacobian on a switch-free
  window (``JAX_ENABLE_X64=1 python -m pytest -m x64``).
* Finite gradients through ~100 steps and one stride (both slow; the default run
  differentiates the muscle, contact, delay, reflex and rigid-body parts on
  their own).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from reflex_mjx import (constants, contact, delay, muscle, params, reflex, sensitivity,
                        sensitivity_cmd, sim)

MI = constants.MUSCLE_INDEX


def _dtype():
    return jnp.result_type(float)


def _tol():
    """check_grads tolerances for the active precision (inputs scaled to O(1))."""
    return dict(atol=2e-2, rtol=2e-2, eps=1e-3) if _dtype() == jnp.float32 else \
        dict(atol=1e-6, rtol=1e-6, eps=1e-6)


def _check_scaled(f, args):
    """check_grads of f around ``args`` in coordinates u = (x - x0) / s with s =
    max(|x0|, 0.01) elementwise: one FD step then fits inputs of any unit
    (N, m, m/s) and stays off the kinks the test states keep their distance to."""
    leaves, tree = jax.tree.flatten(args)
    scale = [jnp.maximum(jnp.abs(a), 1e-2) for a in leaves]

    def g(*us):
        xs = [a + s * u for a, s, u in zip(leaves, scale, us, strict=True)]
        return f(*jax.tree.unflatten(tree, xs))

    zeros = tuple(jnp.zeros_like(a) for a in leaves)
    check_grads(jax.jit(g), zeros, order=1, modes=("fwd", "rev"), **_tol())


# ---------------------------------------------------------------------------
# muscle
# ---------------------------------------------------------------------------
def _interior_muscle_state(mp, rng):
    """act, l_ce, l_mtu (2, 9) with lambda in (0.8, 0.95), a stretched tendon and
    a concentric f_v in (0.3, 0.8), so that no branch of f_l / f_PE / f_BE /
    f_SE / f_v^-1 / the v clip switches."""
    lam = rng.uniform(0.8, 0.95, (2, 9))
    act = rng.uniform(0.3, 0.7, (2, 9))
    f_se = rng.uniform(0.3, 0.8, (2, 9)) * act * np.asarray(muscle.force_length(lam))
    strain = muscle.EPS_REF_SE * np.sqrt(f_se)
    l_opt, l_slack = np.asarray(mp.l_opt), np.asarray(mp.l_slack)
    l_ce = lam * l_opt
    l_mtu = l_ce + l_slack * (1.0 + strain)
    return act, l_ce, l_mtu


def test_mtu_state_derivative_grads():
    dt = _dtype()
    mp = muscle.default_params(dt)
    act, l_ce, l_mtu = _interior_muscle_state(mp, np.random.default_rng(0))

    def f(act, l_ce, l_mtu, f_max, l_opt, l_slack):
        m = mp.replace(f_max=f_max, l_opt=l_opt, l_slack=l_slack)
        out = muscle.mtu_state_derivative(act, l_ce, l_mtu, m)
        return out.force, out.v_ce

    args = tuple(jnp.asarray(a, dt) for a in (act, l_ce, l_mtu)) + (
        mp.f_max, mp.l_opt, mp.l_slack)
    force, v_ce = f(*args)
    v_norm = np.asarray(v_ce) / np.asarray(mp.v_max * mp.l_opt)
    assert np.all((v_norm > -0.9) & (v_norm < 0.0)), "not an interior concentric state"
    _check_scaled(f, args)


def test_muscle_step_grads():
    dt = _dtype()
    mp = muscle.default_params(dt)
    act, l_ce, l_mtu = _interior_muscle_state(mp, np.random.default_rng(1))
    stim = jnp.asarray(np.random.default_rng(2).uniform(0.2, 0.8, (2, 9)), dt)

    def f(act, l_ce, stim):
        new, _ = muscle.step(muscle.MuscleState(act=act, l_ce=l_ce), stim,
                             jnp.asarray(l_mtu, dt), mp, 5e-4)
        return new.act, new.l_ce

    _check_scaled(f, (jnp.asarray(act, dt), jnp.asarray(l_ce, dt), stim))


# ---------------------------------------------------------------------------
# contact
# ---------------------------------------------------------------------------
def _sliding_contact(dt):
    """Both feet 5 mm deep (heel and ball), sliding at 0.2-0.4 m/s, pressing in."""
    rng = np.random.default_rng(3)
    pc = np.zeros((2, 2, 3))
    pc[:, 0, 0], pc[:, 1, 0] = -0.04, 0.16
    pc[0, :, 1], pc[1, :, 1] = 0.1, -0.1
    pc[..., 2] = -0.005 + rng.uniform(-1e-3, 1e-3, (2, 2))
    pv = np.repeat(pc[:, :, None, :], 2, axis=2)
    pv[..., 0, 1] -= 0.03
    pv[..., 1, 1] += 0.03
    vc = np.zeros((2, 2, 3))
    vc[..., 0] = rng.uniform(0.2, 0.4, (2, 2))
    vc[..., 1] = rng.uniform(-0.1, 0.1, (2, 2))
    vc[..., 2] = -0.01  # pressing in: relaxation factor 1.33 > 0
    vv = np.repeat(vc[:, :, None, :], 2, axis=2) + rng.uniform(-0.02, 0.02, (2, 2, 2, 3))
    return tuple(jnp.asarray(a, dt) for a in (pc, vc, pv, vv))


@pytest.mark.parametrize("smooth_width", [0.0, 0.05])
def test_contact_forces_grads_sliding(smooth_width):
    dt = _dtype()
    cp = contact.default_params(dt)
    ground = contact.ground_from_slope(0.05, 0.0, dt)
    opts = contact.ContactOptions(smooth_width=smooth_width)
    pc, vc, pv, vv = _sliding_contact(dt)
    state = contact.init_state(pv)  # all sliding

    def f(pc, vc, pv, vv, k_z, mu_sl):
        c = cp.replace(k_z=k_z, mu_sl=mu_sl)
        new, out = contact.forces(state, pc, vc, pv, vv, c, ground, opts)
        return out.force, out.foot_moment, out.damping

    new, out = contact.forces(state, pc, vc, pv, vv, cp, ground, opts)
    assert np.all(np.asarray(new.stick) == 0) and np.all(np.asarray(out.normal) > 0)
    _check_scaled(f, (pc, vc, pv, vv, cp.k_z, cp.mu_sl))


def test_contact_forces_grads_sticking():
    """A stuck point (anchor 1 mm away, slow) below the stiction limit."""
    dt = _dtype()
    cp = contact.default_params(dt)
    ground = contact.ground_from_slope(0.0, 0.0, dt)
    pc, vc, pv, vv = _sliding_contact(dt)
    vv = vv * 0.02  # < v_stick
    anchor = pv - jnp.asarray([1e-3, 5e-4, 0.0], dt)
    state = contact.ContactState(stick=jnp.ones(pv.shape[:-1], dt), anchor=anchor)

    def f(pv, vv):
        new, out = contact.forces(state, pc, vc, pv, vv, cp, ground)
        return out.force

    new, _ = contact.forces(state, pc, vc, pv, vv, cp, ground)
    assert np.all(np.asarray(new.stick) == 1)
    _check_scaled(f, (pv, vv))


# ---------------------------------------------------------------------------
# delay
# ---------------------------------------------------------------------------
def test_delay_read_push_grads():
    dt = _dtype()
    rng = np.random.default_rng(4)
    buf = jnp.asarray(rng.standard_normal((7, 2, 3)), dt)
    sample = jnp.asarray(rng.standard_normal((2, 3)), dt)
    i = jnp.asarray(10, jnp.int32)

    def f(buf, sample):
        b2 = delay.push(buf, i, sample)
        return delay.read(buf, i), delay.read(b2, i), b2

    check_grads(f, (buf, sample), order=1, modes=("fwd", "rev"), **_tol())
    # the exact n-step delay carries the gradient: d read(i + n) / d sample = 1
    g = jax.grad(lambda s: jnp.sum(delay.read(delay.push(buf, i, s), i + 7)))(sample)
    np.testing.assert_allclose(np.asarray(g), 1.0)


# ---------------------------------------------------------------------------
# reflex controller
# ---------------------------------------------------------------------------
def _stance_signals(dt):
    """Leg 0 in stance (loaded, leaning forward), leg 1 in swing; values keep
    every rectification, the knee switch and the [0.01, 1] clip off their kinks."""
    long_d = np.array([[1200.0, 700.0, 0.80], [100.0, 80.0, 0.85]])  # F_SOL, F_GAS, l_TA
    mid_c = np.array([[2500.0, 2.6, 0.5], [300.0, 2.2, -3.0]])  # F_VAS, phi_k, dphi_k
    short_d = np.zeros((2, 13))
    s = {n: i for i, n in enumerate(reflex.SHORT)}
    short_d[:, s["F_HAM"]] = [300.0, 250.0]
    short_d[:, s["F_GLU"]] = [200.0, 150.0]
    short_d[:, s["l_HFL"]] = [0.9, 0.85]
    short_d[:, s["l_HAM"]] = [0.95, 0.87]
    short_d[:, s["F_leg"]] = [600.0, 0.0]
    short_d[:, s["pitch"]] = 0.2
    short_d[:, s["dpitch"]] = 0.3
    short_d[:, s["roll"]] = [0.03, -0.03]
    short_d[:, s["droll"]] = [0.1, -0.1]
    short_d[:, s["phi_hr"]] = [0.02, -0.05]
    short_d[:, s["dphi_hr"]] = [0.1, 0.2]
    short_d[:, s["d_com"]] = [0.08, 0.05]
    short_d[:, s["v_com"]] = [0.1, -0.1]
    return tuple(jnp.asarray(a, dt) for a in (long_d, mid_c, short_d))


@pytest.mark.parametrize("rect_width", [0.0, 0.01])
def test_stimulation_grads_stance(rect_width):
    dt = _dtype()
    table = params.default_table()
    p = {k: jnp.asarray(v, dt) for k, v in params.as_dict(table.nominal, table).items()}
    # nominal prestimulations sit on the 0.01 clip (a kink): move them inside
    for i, k in enumerate(sorted(k for k in p if k.startswith("S0_"))):
        p[k] = jnp.asarray(0.03 + 0.01 * i, dt)
    opts = reflex.ReflexOptions(rect_width=rect_width)
    stance = jnp.asarray([[1.0], [0.0]], dt)
    state = reflex.init_state(stance[:, 0], jnp.asarray(0.2, dt))
    long_d, mid_c, short_d = _stance_signals(dt)

    def f(p, long_d, mid_c, short_d):
        mid_d = jnp.concatenate([mid_c, stance], axis=-1)
        stim, new, tau = reflex.stimulation(
            p, state, long_d, mid_d, short_d, jnp.asarray(3000.0, dt),
            jnp.asarray(0.06, dt), jnp.asarray(4500.0, dt), jnp.asarray(0.03, dt),
            80.0 * 9.81, opts)
        return stim, tau

    stim, tau = (np.asarray(a) for a in f(p, long_d, mid_c, short_d))
    free = np.ones((2, 9), bool)
    free[1, [MI["SOL"], MI["GAS"]]] = False  # swing SOL/GAS are the constant 0.01
    assert np.all((stim[free] > 0.012) & (stim[free] < 0.99)), stim
    assert np.all(np.abs(tau) > 1.0)
    _check_scaled(f, (p, long_d, mid_c, short_d))


# ---------------------------------------------------------------------------
# parameter vector plumbing
# ---------------------------------------------------------------------------
def test_pack_unpack_roundtrip_and_mass_scaling():
    env = sim.make_env(sensitivity.traced_model_config(sim.SimConfig()))
    phys = sim.default_phys(_dtype())
    pv = jnp.asarray(params.default_table().nominal, _dtype())
    x = sensitivity.pack(env, pv, phys)
    names, groups = sensitivity.param_layout(env)
    assert x.shape == (len(names),) == (48 + 7 + 27 + 1,)
    x2 = x.at[names.index("mass_thigh_l")].multiply(2.0)
    env2, pv2, phys2 = sensitivity.unpack(env, x2, phys)
    np.testing.assert_allclose(np.asarray(pv2), np.asarray(pv))
    ib = 1 + constants.BODIES.index("thigh_l")
    np.testing.assert_allclose(np.asarray(env2.mx.body_inertia[ib]),
                               2.0 * np.asarray(env.mx.body_inertia[ib]), rtol=1e-6)
    np.testing.assert_allclose(float(env2.mx.body_subtreemass[1]),
                               float(np.sum(env2.mx.body_mass)), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(sensitivity.pack(env2, pv2, phys2)),
                               np.asarray(x2), rtol=1e-7)


def test_mass_derivatives_need_a_pipeline_that_reads_the_masses():
    """The fused step fixes the model's masses at make_env: unpack refuses it, and
    the sensitivity study (the package default is fused) runs on the lean one."""
    cfg = sim.with_options(sim.SimConfig(), pipeline="fused")
    env = sim.make_env(cfg)
    phys = sim.default_phys(_dtype())
    pv = jnp.asarray(params.default_table().nominal, _dtype())
    with pytest.raises(ValueError, match="fused pipeline keeps the model's masses"):
        sensitivity.unpack(env, sensitivity.pack(env, pv, phys), phys)
    assert sensitivity.traced_model_config(cfg).pipeline == "lean"
    ref = sim.with_options(sim.SimConfig(), pipeline="mjx")
    assert sensitivity.traced_model_config(ref) is ref
    w = sensitivity_cmd._Walker(cfg, params.default_table().nominal, chunk=10)
    assert w.env.cfg.pipeline == "lean"


def test_stride_time_and_window_search():
    dt = 1e-3
    t = np.arange(4000) * dt
    fz = np.stack([(np.sin(2 * math.pi * t / 1.2) > 0), (np.sin(2 * math.pi * t / 1.2 + math.pi)
                                                          > 0)], -1) * 500.0
    assert abs(sensitivity.stride_time(fz, dt) - 1.2) < 2 * dt
    assert sensitivity.stride_time(fz[:500], dt) is None
    mode = np.zeros((100, 3))
    mode[30:, 0] = 1.0
    alive = np.ones(100)
    assert sensitivity.find_window(mode, alive, 0, 20, 10) == 0
    assert sensitivity.find_window(mode, alive, 0, 40, 10) == 40  # change at 29 -> 30
    assert sensitivity.find_window(mode, alive, 0, 65, 10) is None
    alive[80:] = 0.0
    assert sensitivity.find_window(mode, alive, 0, 50, 10) is None


# ---------------------------------------------------------------------------
# rollouts
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def walker():
    env = sim.make_env()
    phys = sim.default_phys(_dtype())
    pv = jnp.asarray(params.default_table().nominal, _dtype())
    return env, phys, pv, sensitivity.pack(env, pv, phys)


@pytest.mark.slow
def test_gradient_finite_100_steps(walker, fast_compile):
    """d(speed + CoT)/dx through 100 steps from the initial state is finite
    and non-zero for the controller and physical groups."""
    env, phys, _, x0 = walker

    def loss(x):
        y, _ = sensitivity.horizon_outcomes(env, x, phys, None, 100)
        return y[0] + y[1]

    g = np.asarray(jax.jit(jax.grad(loss)).lower(x0).compile(fast_compile)(x0))
    assert np.all(np.isfinite(g))
    names, groups = sensitivity.param_layout(env)
    for grp in ("sagittal", "mass", "F_max", "l_opt", "l_slack", "contact"):
        assert np.any(g[np.array(groups) == grp] != 0.0), grp


@pytest.mark.slow
def test_jacobian_finite_one_stride():
    """All 5 x 83 derivatives finite through one stride (1.1 s, checkpointed) of
    the stabilized variant (width 0.1 m/s; the exact law's adjoint overflows)."""
    cfg, opts = sensitivity.variant(sim.SimConfig(), 0.1)
    env = sim.make_env(cfg)
    phys = sim.default_phys(_dtype())
    x0 = sensitivity.pack(env, jnp.asarray(params.default_table().nominal, _dtype()), phys)
    n = int(round(sensitivity.DEFAULT_STRIDE_S / env.cfg.dt))
    jac, y, aux = jax.jit(lambda x: sensitivity.jacobian(
        env, x, phys, None, n, "rev", sensitivity.auto_block(n), opts))(x0)
    assert np.all(np.isfinite(np.asarray(jac))) and np.all(np.isfinite(np.asarray(y)))
    assert np.max(np.abs(np.asarray(jac[0]))) > 0


@pytest.mark.x64
def test_fd_agreement_switch_free_window():
    """Float64 central FD vs jacrev on a 10 ms window without mode switches
    (contact, stance, DS, muscle branches, stimulation clips all constant) of the
    shipped gait. Its muscles switch branch often (about 1,500 switches in 1.2 s,
    e.g. near-isometric muscles between concentric and eccentric), so the window
    is searched over 1.2 s on a 5 ms grid; a 10 ms window exists several times
    there, a 20 ms one rarely."""
    if not jax.config.jax_enable_x64:
        pytest.skip("needs JAX_ENABLE_X64=1")
    cfg = sim.SimConfig()
    vec = params.load(params.ASSETS / "params" / "walk_1p3_tightrope.toml")
    chunk = 10
    w = sensitivity_cmd._Walker(cfg, vec, chunk=chunk)
    _, tr, _ = w.rollout(240)  # 1.2 s
    n_win = 20
    k0 = sensitivity.find_window(tr["mode"], tr["alive"], 100, n_win, chunk)
    assert k0 is not None
    _, _, kept = w.rollout(k0 // chunk, keep=(k0 // chunk,))
    r = sensitivity_cmd._fd_check(w, kept[k0 // chunk], n_win, 1e-6, "rev", 0, False)
    for o, e in r["errors"].items():
        print(o, e)
        assert e["max_rel"] <= 1e-3, (o, e)
        assert e["n_params"] >= 10, (o, e)  # not vacuous
        # the FD step may still sit on a kink (a prestimulation on the 0.01
        # clip of the nominal table): reported, not part of the bound
        assert len(e["kink_params"]) <= 3, e["kink_params"]


def test_mode_fields_names_every_column_of_the_trace():
    """sensitivity.mode_fields: the named column ranges tile the mode signature, and
    the branch bits decode a muscle's code (bit k <-> MUSCLE_BRANCH_BITS[k]) and are read
    from a real trace: a walker's stance flags and loaded feet are 0/1."""
    sl = sorted(sensitivity.MODE_SLICES.values(), key=lambda s: s.start)
    assert sl[0].start == 0 and sl[-1].stop == sensitivity.N_MODE
    assert all(a.stop == b.start for a, b in zip(sl, sl[1:]))
    mode = np.zeros((3, sensitivity.N_MODE))
    br = sensitivity.MODE_SLICES["muscle_branch"]
    mode[1, br.start + 4] = 2**2 + 2**4   # left muscle 4: v at its low clip, tendon taut
    mode[2, br.stop - 1] = 2**3           # right muscle 8: v at its high clip
    m = sensitivity.mode_fields(mode)
    assert m["v_at_low_clip"].sum() == 1 and m["v_at_low_clip"][1, 4] == 1
    assert m["tendon_taut"][1, 4] == 1 and m["tendon_taut"].sum() == 1
    assert m["v_at_high_clip"][2, -1] == 1 and m["v_at_high_clip"].sum() == 1
    assert m["pe_active"].sum() == 0
    w = sensitivity_cmd._Walker(sim.SimConfig(), params.load(
        params.ASSETS / "params" / "walk_1p3.toml"), chunk=10)
    _, tr, _ = w.rollout(20)  # 0.1 s
    f = sensitivity.mode_fields(tr["mode"])
    assert f["stance"].shape == (200, 2) and set(np.unique(f["stance"])) <= {0.0, 1.0}
    r = constants.SIDES.index("r")  # the right foot starts in stance
    assert f["feet_loaded"][:, r].min() == 1.0 and f["feet_loaded"][:, 1 - r].max() == 0.0
    assert f["stance"][:, r].min() == 1.0
