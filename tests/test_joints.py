"""Paper-angle conversion and soft joint limits (spec 0.3, D.4, D.5)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import joints

DEG = math.pi / 180.0
HIP_ABD, HIP_FLEX, KNEE, ANKLE = range(4)


def test_q_zero_is_upright_pose():
    phi = np.asarray(joints.to_paper_angles(jnp.zeros(4)), np.float64)
    np.testing.assert_allclose(phi, [0.0, math.pi, math.pi, math.pi / 2], rtol=1e-6)


@pytest.mark.parametrize("q,phi", [
    # hip flexion 30 deg -> thigh-trunk angle 150 deg
    ((0.0, 30 * DEG, 0.0, 0.0), (0.0, 150 * DEG, 180 * DEG, 90 * DEG)),
    # knee flexion 90 deg -> 90 deg interior knee angle
    ((0.0, 0.0, 90 * DEG, 0.0), (0.0, 180 * DEG, 90 * DEG, 90 * DEG)),
    # ankle dorsiflexion 20 deg -> 70 deg; plantarflexion 20 deg -> 110 deg
    ((0.0, 0.0, 0.0, 20 * DEG), (0.0, 180 * DEG, 180 * DEG, 70 * DEG)),
    ((0.0, 0.0, 0.0, -20 * DEG), (0.0, 180 * DEG, 180 * DEG, 110 * DEG)),
    # hip extension 10 deg -> 190 deg; abduction 5 deg -> phi_HR = 5 deg
    ((5 * DEG, -10 * DEG, 0.0, 0.0), (5 * DEG, 190 * DEG, 180 * DEG, 90 * DEG)),
])
def test_known_poses(q, phi):
    out = np.asarray(joints.to_paper_angles(jnp.asarray(q, jnp.float32)), np.float64)
    np.testing.assert_allclose(out, phi, atol=1e-6)


@pytest.mark.parametrize("seed", range(3))
def test_round_trip(seed):
    rng = np.random.default_rng(seed)
    q = jnp.asarray(rng.uniform(-1.5, 1.5, (5, 2, 4)), jnp.float32)
    back = joints.from_paper_angles(joints.to_paper_angles(q))
    np.testing.assert_allclose(np.asarray(back), np.asarray(q), atol=1e-6)
    phi = jnp.asarray(rng.uniform(0.0, 4.0, (2, 4)), jnp.float32)
    np.testing.assert_allclose(np.asarray(joints.to_paper_angles(joints.from_paper_angles(phi))),
                               np.asarray(phi), atol=1e-6)


def test_rates_and_torques_follow_the_angle_jacobian():
    """dphi/dq = PAPER_SIGN; a paper torque maps to the generalized force with the
    same power: tau_q . qdot = tau_phi . phidot."""
    q = jnp.array([0.1, 0.2, 0.3, 0.4])
    jac = np.asarray(jax.jacfwd(joints.to_paper_angles)(q))
    np.testing.assert_allclose(jac, np.diag([1.0, -1.0, -1.0, -1.0]))
    qd = jnp.array([0.5, -1.0, 2.0, 0.3])
    np.testing.assert_allclose(np.asarray(joints.to_paper_rates(qd)), jac @ np.asarray(qd))
    tau = jnp.array([3.0, -2.0, 5.0, 1.0])
    tq = joints.paper_torque_to_generalized(tau)
    assert float(tq @ qd) == pytest.approx(float(tau @ joints.to_paper_rates(qd)))
    # a knee extension torque is a negative (extending) generalized force
    assert float(joints.paper_torque_to_generalized(jnp.array([0.0, 0.0, 1.0, 0.0]))[KNEE]) < 0


def test_default_limits_match_spec():
    lp = joints.default_limit_params()
    assert float(lp.k) == pytest.approx(0.3 / DEG, rel=1e-5)  # 17.19 N m/rad
    assert float(lp.w_max) == pytest.approx(DEG, rel=1e-5)
    np.testing.assert_allclose(np.asarray(lp.hi), [50 * DEG, 230 * DEG, 175 * DEG, 130 * DEG],
                               rtol=1e-6)
    lo = np.asarray(lp.lo)
    assert lo[HIP_ABD] == pytest.approx(-15 * DEG, rel=1e-5)
    assert lo[ANKLE] == pytest.approx(70 * DEG, rel=1e-5)
    assert lo[HIP_FLEX] < -10 and lo[KNEE] < -10  # no over-flexion stop


@pytest.mark.parametrize("seed", range(3))
def test_limit_torque_zero_inside_range(seed):
    lp = joints.default_limit_params()
    rng = np.random.default_rng(seed)
    lo = np.array([-15, 100, 60, 70]) * DEG
    hi = np.array([50, 230, 175, 130]) * DEG
    phi = jnp.asarray(rng.uniform(lo + 1e-3, hi - 1e-3, (20, 4)), jnp.float32)
    phid = jnp.asarray(rng.uniform(-5, 5, (20, 4)), jnp.float32)
    tau, damping = joints.limit_torque(phi, phid, lp)
    np.testing.assert_array_equal(np.asarray(tau), 0.0)
    np.testing.assert_array_equal(np.asarray(damping), 0.0)


def test_limit_torque_pushes_back_outside_range():
    lp = joints.default_limit_params()
    k = 0.3 / DEG
    over = jnp.array([55, 235, 180, 135]) * DEG  # 5 deg beyond every upper limit
    tau, damp = joints.limit_torque(over, jnp.zeros(4), lp)
    np.testing.assert_allclose(np.asarray(tau), -k * 5 * DEG, rtol=1e-4)
    assert np.all(np.asarray(damp) > 0.0)
    under = jnp.array([-20, 180, 180, 65]) * DEG
    tau, damp = joints.limit_torque(under, jnp.zeros(4), lp)
    tau, damp = np.asarray(tau), np.asarray(damp)
    assert tau[HIP_ABD] == pytest.approx(k * 5 * DEG, rel=1e-4)
    assert tau[ANKLE] == pytest.approx(k * 5 * DEG, rel=1e-4)
    # knee at 180 > 175 is over-extended (pushes back toward flexion)
    assert tau[KNEE] == pytest.approx(-k * 5 * DEG, rel=1e-4)
    assert tau[HIP_FLEX] == 0.0 and damp[HIP_FLEX] == 0.0
    assert damp[HIP_ABD] > 0 and damp[ANKLE] > 0 and damp[KNEE] > 0


def test_limit_velocity_factor_and_damping_coefficient():
    """Over-extension: tau = -k pen max(0, 1 + phid / w_max). While the factor is
    positive the reported coefficient is -dtau/dphid = k pen / w_max."""
    lp = joints.default_limit_params()
    k, w = 0.3 / DEG, DEG
    pen = 2 * DEG
    phi = jnp.array([50 * DEG + pen, 2.0, 2.0, 1.5])
    for phid, factor in ((0.0, 1.0), (0.5 * w, 1.5), (-0.5 * w, 0.5), (-2 * w, 0.0)):
        tau, damp = joints.limit_torque(phi, jnp.array([phid, 0.0, 0.0, 0.0]), lp)
        assert float(tau[HIP_ABD]) == pytest.approx(-k * pen * factor, rel=1e-4, abs=1e-6)
        if factor > 0:
            dtau = jax.grad(lambda v: joints.limit_torque(
                phi, jnp.array([v, 0.0, 0.0, 0.0]), lp)[0][HIP_ABD])(jnp.float32(phid))
            assert float(damp[HIP_ABD]) == pytest.approx(-float(dtau), rel=1e-4)
            assert float(damp[HIP_ABD]) == pytest.approx(k * pen / w, rel=1e-4)
    # over-flexion: moving further into the stop (phid < 0) increases the torque
    phi = jnp.array([0.0, 2.0, 2.0, 70 * DEG - pen])
    t0, _ = joints.limit_torque(phi, jnp.zeros(4), lp)
    t1, _ = joints.limit_torque(phi, jnp.array([0.0, 0.0, 0.0, -0.5 * w]), lp)
    assert float(t1[ANKLE]) == pytest.approx(1.5 * float(t0[ANKLE]), rel=1e-4)
    assert float(t0[ANKLE]) > 0


def test_damping_coefficient_is_zero_where_the_velocity_factor_clamps():
    """The reported coefficient is -dtau/dphid everywhere (as contact.forces does
    for the normal damping): zero while a joint leaves its stop faster than w_max."""
    lp = joints.default_limit_params()
    w = DEG
    pen = 2 * DEG
    phi = jnp.array([50 * DEG + pen, 2.0, 2.0, 70 * DEG - pen])
    # over-extended hip roll moving back (phid < -w_max), over-flexed ankle
    # moving back (phid > w_max): both factors clamp at 0
    phid = jnp.array([-2 * w, 0.0, 0.0, 2 * w])
    tau, damp = joints.limit_torque(phi, phid, lp)
    np.testing.assert_array_equal(np.asarray(tau), 0.0)
    dtau = jax.jacfwd(lambda v: joints.limit_torque(phi, v, lp)[0])(phid)
    np.testing.assert_allclose(np.asarray(damp), -np.diag(np.asarray(dtau)), atol=1e-6)


def test_joints_in_range():
    opts = joints.FallOptions()
    ok = jnp.array([0.0, math.pi, math.pi, math.pi / 2])
    assert bool(joints.joints_in_range(ok, opts))
    assert bool(joints.joints_in_range(jnp.stack([ok, ok]), opts))
    for j, bad in ((ANKLE, 25 * DEG), (ANKLE, 175 * DEG), (KNEE, 35 * DEG),
                   (KNEE, 190 * DEG), (HIP_FLEX, 5 * DEG), (HIP_FLEX, 265 * DEG)):
        assert not bool(joints.joints_in_range(ok.at[j].set(bad), opts)), (j, bad)
