"""Geyer Hill-type MTU (spec A): hand-computed values, inverses, equilibria,
activation convergence order, geometry signs and gradients."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from reflex_mjx import constants, joints, muscle

MI = constants.MUSCLE_INDEX
HIP_ABD, HIP_FLEX, KNEE, ANKLE = range(4)
DEG = math.pi / 180.0


def _np(x):
    return np.asarray(x, np.float64)


# ---------------------------------------------------------------------------
# Table II constants
# ---------------------------------------------------------------------------
def test_default_params_match_table_ii(muscle_params):
    mp = muscle_params
    np.testing.assert_allclose(
        _np(mp.f_max), [4000, 800, 1500, 6000, 3000, 1500, 2000, 3000, 4500])
    np.testing.assert_allclose(_np(mp.v_max), [6, 12, 12, 12, 12, 12, 12, 12, 12])
    np.testing.assert_allclose(
        _np(mp.l_opt), [0.04, 0.06, 0.05, 0.08, 0.10, 0.11, 0.11, 0.09, 0.10], rtol=1e-6)
    np.testing.assert_allclose(
        _np(mp.l_slack), [0.26, 0.24, 0.40, 0.23, 0.31, 0.13, 0.10, 0.07, 0.18], rtol=1e-6)
    assert mp.sign.shape == (9, 4)
    # which joints each muscle spans, with the role signs of spec A.6
    expected_sign = np.zeros((9, 4))
    expected_sign[MI["SOL"], ANKLE] = 1
    expected_sign[MI["TA"], ANKLE] = -1
    expected_sign[MI["GAS"], ANKLE] = 1
    expected_sign[MI["GAS"], KNEE] = -1
    expected_sign[MI["VAS"], KNEE] = 1
    expected_sign[MI["HAM"], HIP_FLEX] = 1
    expected_sign[MI["HAM"], KNEE] = -1
    expected_sign[MI["GLU"], HIP_FLEX] = 1
    expected_sign[MI["HFL"], HIP_FLEX] = -1
    expected_sign[MI["HAB"], HIP_ABD] = 1
    expected_sign[MI["HAD"], HIP_ABD] = -1
    np.testing.assert_array_equal(_np(mp.sign), expected_sign)
    # cosine arms exactly at the knee and ankle (HAM's hip arm is constant)
    np.testing.assert_array_equal(_np(mp.variable) > 0, (expected_sign != 0)
                                  & (np.arange(4)[None, :] >= KNEE))


# ---------------------------------------------------------------------------
# Element laws, hand-computed values (spec A.3)
# ---------------------------------------------------------------------------
def test_force_length_hand_values():
    w = muscle.W
    f = _np(muscle.force_length(jnp.array([1.0, 1.0 - w, 1.0 + w, 1.0 + 0.5 * w])))
    np.testing.assert_allclose(f[:3], [1.0, 0.05, 0.05], rtol=1e-5)
    np.testing.assert_allclose(f[3], math.exp(math.log(0.05) * 0.125), rtol=1e-5)


def test_force_velocity_hand_values():
    f = _np(muscle.force_velocity(jnp.array([0.0, -1.0, 1.0, -0.5, 0.5, 1.2])))
    k, n = 5.0, 1.5
    conc = (1 - 0.5) / (1 + k * 0.5)
    ecc = n + (n - 1) * (0.5 - 1) / (7.56 * k * 0.5 + 1)
    np.testing.assert_allclose(f, [1.0, 0.0, 1.5, conc, ecc, 1.5 + 100 * 0.2],
                               rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_curve_ranges_over_seeds(seed):
    rng = np.random.default_rng(seed)
    lam = jnp.asarray(rng.uniform(0.0, 2.5, 200), jnp.float32)
    v = jnp.asarray(rng.uniform(-1.0, 1.0, 200), jnp.float32)
    fl = _np(muscle.force_length(lam))
    fv = _np(muscle.force_velocity(v))
    assert np.all((fl >= 0.0) & (fl <= 1.0))
    assert np.all((fv >= -1e-7) & (fv <= muscle.N_ECC + 1e-6))
    # f_v is increasing in v' (more force when lengthening)
    order = np.argsort(_np(v))
    assert np.all(np.diff(fv[order]) >= -1e-6)


@pytest.mark.parametrize(
    "v", [np.linspace(-1.0, 0.0, 41), np.linspace(0.0, 1.0, 41)[1:],
          np.linspace(1.0, 1.5, 11)[1:]],
    ids=["concentric", "eccentric", "extension"])
def test_inverse_force_velocity_inverts_on_grid(v):
    v = jnp.asarray(v, jnp.float32)
    back = _np(muscle.inverse_force_velocity(muscle.force_velocity(v)))
    np.testing.assert_allclose(back, _np(v), atol=2e-5)


def test_force_velocity_inverts_inverse_on_grid():
    f = jnp.linspace(0.0, 1.5, 61)
    np.testing.assert_allclose(_np(muscle.force_velocity(muscle.inverse_force_velocity(f))),
                               _np(f), atol=2e-5)


def test_song_eccentric_variant_coincides_at_1_and_n():
    v = _np(muscle.inverse_force_velocity(jnp.array([1.0, 1.5, 1.25]), eccentric="song"))
    np.testing.assert_allclose(v[:2], [0.0, 1.0], atol=1e-6)
    assert 0.0 < v[2] < 1.0
    with pytest.raises(ValueError, match="fv_eccentric"):
        muscle.inverse_force_velocity(jnp.array([1.0]), eccentric="bogus")


def test_tendon_force_slack_and_reference_strain():
    ls = 0.26
    l_se = jnp.array([0.5 * ls, ls - 1e-4, ls, ls * 1.04, ls * 1.08, ls * 1.02])
    f = _np(muscle.tendon_force(l_se, ls))
    np.testing.assert_allclose(f, [0.0, 0.0, 0.0, 1.0, 4.0, 0.25], rtol=1e-4, atol=1e-7)


def test_parallel_and_buffer_elements():
    w = muscle.W
    lam = jnp.array([0.3, 0.8, 1.0, 1.0 + 0.5 * w, 1.0 + w])
    np.testing.assert_allclose(_np(muscle.parallel_force(lam)), [0, 0, 0, 0.25, 1.0],
                               rtol=1e-5, atol=1e-7)
    lam_be = jnp.array([1.0 - w, 1.0, 1.0 - w - 0.25 * w, 1.0 - 1.5 * w])
    np.testing.assert_allclose(_np(muscle.buffer_force(lam_be)), [0, 0, 0.25, 1.0],
                               rtol=1e-5, atol=1e-7)


# ---------------------------------------------------------------------------
# Force balance (spec A.4, A.5)
# ---------------------------------------------------------------------------
def test_slack_tendon_gives_zero_force_and_max_shortening(muscle_params):
    mp = muscle_params
    phi = jnp.array([0.1, 3.0, 2.9, 1.6])
    l_mtu, _ = muscle.mtu_length_and_arms(phi, mp)
    l_ce = muscle.equilibrium_l_ce(l_mtu, mp)
    np.testing.assert_allclose(_np(l_ce), _np(l_mtu - mp.l_slack), rtol=1e-6)
    out = muscle.mtu_state_derivative(jnp.full(9, 0.3), l_ce, l_mtu, mp)
    np.testing.assert_allclose(_np(out.force), 0.0, atol=1e-6)
    # no tendon force to balance -> f_v* = 0 -> v' = f_v^{-1}(0) = -1
    np.testing.assert_allclose(_np(out.f_v), 0.0, atol=1e-6)
    np.testing.assert_allclose(_np(out.v_ce), -_np(mp.v_max * mp.l_opt), rtol=1e-5)


@pytest.mark.parametrize("lam", [0.75, 1.0, 1.2])
@pytest.mark.parametrize("act", [0.05, 0.5, 1.0])
def test_taut_tendon_isometric_balance(muscle_params, lam, act):
    """With F_SE = F_max (A f_l + f_PE) the CE is isometric (f_v = 1, v_ce = 0);
    a longer tendon stretch lengthens the CE, a shorter one shortens it."""
    mp = muscle_params
    lam_v = jnp.full(9, lam)
    f_iso = act * muscle.force_length(lam_v) + muscle.parallel_force(lam_v)
    l_ce = lam_v * mp.l_opt
    for scale, sign in ((1.0, 0), (1.1, 1), (0.9, -1)):
        strain = muscle.EPS_REF_SE * jnp.sqrt(scale * f_iso)
        l_mtu = l_ce + mp.l_slack * (1.0 + strain)
        out = muscle.mtu_state_derivative(jnp.full(9, act), l_ce, l_mtu, mp)
        np.testing.assert_allclose(_np(out.force), _np(scale * f_iso * mp.f_max), rtol=1e-4)
        v_norm = _np(out.v_ce / (mp.v_max * mp.l_opt))
        if sign == 0:
            np.testing.assert_allclose(_np(out.f_v), 1.0, atol=2e-4)
            np.testing.assert_allclose(v_norm, 0.0, atol=2e-4)
        else:
            assert np.all(np.sign(v_norm) == sign)
            np.testing.assert_allclose(_np(muscle.force_velocity(jnp.asarray(v_norm))),
                                       scale, rtol=1e-4)


def test_mtu_shapes_broadcast_both_legs(muscle_params):
    mp = muscle_params
    phi = jnp.array([[0.05, 3.0, 2.9, 1.6], [-0.02, 2.8, 2.5, 1.4]])
    l_mtu, arm = muscle.mtu_length_and_arms(phi, mp)
    assert l_mtu.shape == (2, 9) and arm.shape == (2, 9, 4)
    act = jnp.full((2, 9), 0.2)
    l_ce = l_mtu - mp.l_slack * 1.01
    out = muscle.mtu_state_derivative(act, l_ce, l_mtu, mp)
    for leg in range(2):
        one = muscle.mtu_state_derivative(act[leg], l_ce[leg], l_mtu[leg], mp)
        np.testing.assert_allclose(_np(out.v_ce[leg]), _np(one.v_ce), rtol=1e-6)
        np.testing.assert_allclose(_np(l_mtu[leg]),
                                   _np(muscle.mtu_length_and_arms(phi[leg], mp)[0]))


# ---------------------------------------------------------------------------
# Activation dynamics (spec A.2)
# ---------------------------------------------------------------------------
def test_activation_one_step_closed_form(muscle_params):
    mp = muscle_params
    a0, s, dt = 0.2, 0.7, 1e-3
    state = muscle.MuscleState(act=jnp.full(9, a0), l_ce=mp.l_opt)
    l_mtu = mp.l_opt + mp.l_slack
    new, out = muscle.step(state, jnp.full(9, s), l_mtu, mp, dt)
    np.testing.assert_allclose(_np(new.act), a0 + dt / muscle.TAU_ACT * (s - a0), rtol=1e-6)
    # CE length advances by the velocity of the old state (explicit Euler)
    np.testing.assert_allclose(_np(new.l_ce), _np(state.l_ce + dt * out.v_ce), rtol=1e-6)
    # the lower bound 0.01 = preA holds even for an overshooting step
    low, _ = muscle.step(state, jnp.full(9, 0.0), l_mtu, mp, 0.05)
    np.testing.assert_allclose(_np(low.act), muscle.ACT_MIN, rtol=1e-6)


def test_activation_asymmetric_option():
    opts = muscle.MuscleOptions(activation="asymmetric")
    r = _np(muscle.activation_rate(jnp.array([0.2, 0.8]), jnp.array([0.6, 0.4]), opts))
    np.testing.assert_allclose(r, [0.4 / 0.01, -0.4 / 0.04], rtol=1e-5)
    with pytest.raises(ValueError, match="activation"):
        muscle.activation_rate(jnp.array(0.1), jnp.array(0.2),
                               muscle.MuscleOptions(activation="bogus"))


def test_activation_euler_converges_with_order_one(muscle_params):
    """Constant excitation: A(t) = S + (A0 - S) exp(-t/tau); explicit Euler must
    converge with observed order 1 +- 0.3 across dt = T / 2^k."""
    mp = muscle_params
    a0, s, t_end = 0.01, 1.0, 0.02
    l_mtu = mp.l_opt + mp.l_slack

    @jax.jit
    def integrate(dt, n):
        st = muscle.MuscleState(act=jnp.full(9, a0), l_ce=mp.l_opt)

        def body(_, st):
            return muscle.step(st, jnp.full(9, s), l_mtu, mp, dt)[0]

        return jax.lax.fori_loop(0, n, body, st).act[0]

    exact = s + (a0 - s) * math.exp(-t_end / muscle.TAU_ACT)
    ks = range(3, 9)
    err = np.array([abs(float(integrate(t_end / 2**k, 2**k)) - exact) for k in ks])
    order = np.log2(err[:-1] / err[1:])
    assert np.all(np.abs(order - 1.0) < 0.3), order


# ---------------------------------------------------------------------------
# Geometry (spec A.6)
# ---------------------------------------------------------------------------
def _poses():
    rng = np.random.default_rng(1)
    base = [np.array([0.0, math.pi, math.pi, math.pi / 2])]
    lo = np.array([-10 * DEG, 120 * DEG, 100 * DEG, 75 * DEG])
    hi = np.array([30 * DEG, 220 * DEG, 180 * DEG, 125 * DEG])
    return base + [rng.uniform(lo, hi) for _ in range(6)]


@pytest.mark.parametrize("phi", _poses())
def test_length_change_opposes_torque_sign(muscle_params, phi):
    """A muscle's torque acts in the direction that shortens it: for every muscle
    and spanned joint, dl_MTU/dphi = -s rho r(phi) has the opposite sign of the
    paper torque per newton s r(phi); non-spanned joints do not change l_MTU."""
    mp = muscle_params
    phi = jnp.asarray(phi, jnp.float32)
    jac = _np(jax.jacfwd(lambda p: muscle.mtu_length_and_arms(p, mp)[0])(phi))  # (9, 4)
    _, arm = muscle.mtu_length_and_arms(phi, mp)
    arm = _np(arm)
    spanned = _np(mp.sign) != 0
    assert np.all(np.sign(jac[spanned]) == -np.sign(arm[spanned]))
    np.testing.assert_array_equal(jac[~spanned], 0.0)
    np.testing.assert_array_equal(arm[~spanned], 0.0)
    np.testing.assert_allclose(jac, -_np(mp.rho) * arm, rtol=1e-4, atol=1e-7)
    # the same in MuJoCo joint coordinates: the generalized force of a unit
    # tension does negative virtual work on the MTU length (shortening)
    q = joints.from_paper_angles(phi)
    jac_q = _np(jax.jacfwd(
        lambda qq: muscle.mtu_length_and_arms(joints.to_paper_angles(qq), mp)[0])(q))
    qfrc = _np(joints.paper_torque_to_generalized(jnp.asarray(arm)))  # (9, 4)
    power = np.sum(jac_q * qfrc, axis=-1)
    assert np.all(power < 0.0), power


def test_moment_arms_and_lengths_at_known_angles(muscle_params):
    mp = muscle_params
    # SOL, TA, GAS(ankle) arms are r0 at their phi_max; GAS(knee) at 140 deg
    for name, joint, phimax, r0 in (("SOL", ANKLE, 110, 0.05), ("TA", ANKLE, 80, 0.04),
                                    ("GAS", ANKLE, 110, 0.05), ("GAS", KNEE, 140, 0.05),
                                    ("VAS", KNEE, 165, 0.06), ("HAM", KNEE, 180, 0.05)):
        phi = np.array([0.0, math.pi, math.pi, math.pi / 2])
        phi[joint] = phimax * DEG
        _, arm = muscle.mtu_length_and_arms(jnp.asarray(phi, jnp.float32), mp)
        i = MI[name]
        assert float(arm[i, joint]) == pytest.approx(float(mp.sign[i, joint]) * r0, rel=1e-5)
    # cosine arm away from phi_max: SOL at 80 deg -> 0.05 cos(30 deg)
    phi = jnp.array([0.0, math.pi, math.pi, 80 * DEG])
    l_mtu, arm = muscle.mtu_length_and_arms(phi, mp)
    assert float(arm[MI["SOL"], ANKLE]) == pytest.approx(0.05 * math.cos(30 * DEG), rel=1e-5)
    # constant arms (hip, hip roll) do not depend on the angle
    for ang in (0.3, -0.2):
        _, arm2 = muscle.mtu_length_and_arms(phi.at[HIP_FLEX].add(ang).at[HIP_ABD].add(ang), mp)
        for name, joint, r in (("HAM", HIP_FLEX, 0.08), ("GLU", HIP_FLEX, 0.10),
                               ("HFL", HIP_FLEX, -0.10), ("HAB", HIP_ABD, 0.06),
                               ("HAD", HIP_ABD, -0.03)):
            assert float(arm2[MI[name], joint]) == pytest.approx(r, rel=1e-5)
    # at phi_ref the single-joint MTU has length l_opt + l_slack
    assert float(l_mtu[MI["SOL"]]) == pytest.approx(0.04 + 0.26, rel=1e-5)
    # SOL at phi_max = 110 deg: l = 0.30 - 0.5 * 0.05 * (sin 0 - sin(-30 deg)) = 0.2875
    l_mtu, _ = muscle.mtu_length_and_arms(jnp.array([0.0, math.pi, math.pi, 110 * DEG]), mp)
    assert float(l_mtu[MI["SOL"]]) == pytest.approx(0.2875, rel=1e-5)
    # GLU at hip 180 deg: l = 0.24 - 0.5 * 0.10 * (pi - 150 deg)
    assert float(l_mtu[MI["GLU"]]) == pytest.approx(0.24 - 0.05 * 30 * DEG, rel=1e-5)
    # HAB at phi_HR = 0 is 7.3 mm longer than l0, HAD 7.9 mm shorter (spec A.6 note)
    assert float(l_mtu[MI["HAB"]]) - 0.16 == pytest.approx(0.0073, abs=1e-4)
    assert float(l_mtu[MI["HAD"]]) - 0.28 == pytest.approx(-0.0079, abs=1e-4)


def test_paper_joint_torques_sum(muscle_params):
    mp = muscle_params
    phi = jnp.array([0.1, 3.0, 2.8, 1.5])
    _, arm = muscle.mtu_length_and_arms(phi, mp)
    force = jnp.arange(1.0, 10.0) * 100.0
    tau = _np(muscle.paper_joint_torques(force, arm))
    f, a = _np(force), _np(arm)
    ank = f[MI["SOL"]] * a[MI["SOL"], ANKLE] + f[MI["GAS"]] * a[MI["GAS"], ANKLE] \
        + f[MI["TA"]] * a[MI["TA"], ANKLE]
    assert tau[ANKLE] == pytest.approx(ank, rel=1e-5)
    assert a[MI["TA"], ANKLE] < 0 and a[MI["SOL"], ANKLE] > 0  # TA dorsiflexes
    np.testing.assert_allclose(tau, np.sum(f[:, None] * a, axis=0), rtol=1e-5)


# ---------------------------------------------------------------------------
# Gradients (optax-style check_grads)
# ---------------------------------------------------------------------------
def test_check_grads_force_velocity():
    v = jnp.array([-0.8, -0.45, -0.15, 0.2, 0.55, 0.85, 1.25])
    check_grads(muscle.force_velocity, (v,), order=1, modes=("fwd", "rev"),
                eps=1e-3, atol=1e-2, rtol=1e-2)
    f = jnp.array([0.1, 0.5, 0.9, 1.1, 1.3, 1.45, 1.7])
    check_grads(muscle.inverse_force_velocity, (f,), order=1, modes=("fwd", "rev"),
                eps=1e-3, atol=1e-2, rtol=1e-2)


@pytest.mark.parametrize("lam,fv_target", [(0.8, 0.3), (0.9, 1.25), (1.15, 0.6)])
def test_check_grads_mtu_state_derivative(muscle_params, lam, fv_target):
    """Interior point of the force balance (taut tendon, unclipped v'), in
    normalized inputs (A, lambda, tendon strain) and outputs (v', F/F_max)."""
    mp = muscle_params

    def f(act, lam_, strain):
        l_ce = lam_ * mp.l_opt
        l_mtu = l_ce + mp.l_slack * (1.0 + strain)
        out = muscle.mtu_state_derivative(act, l_ce, l_mtu, mp)
        return out.v_ce / (mp.v_max * mp.l_opt), out.force / mp.f_max

    act = jnp.full(9, 0.5)
    lam_v = jnp.full(9, lam)
    f_iso = act * muscle.force_length(lam_v) + muscle.parallel_force(lam_v)
    strain = muscle.EPS_REF_SE * jnp.sqrt(fv_target * f_iso)
    v_norm, _ = f(act, lam_v, strain)
    assert np.all(np.abs(_np(v_norm)) < 0.95)  # interior, not clipped
    check_grads(f, (act, lam_v, strain), order=1, modes=("fwd", "rev"),
                eps=1e-4, atol=2e-2, rtol=2e-2)
