"""GH2010 sagittal reflexes and SG2013 lateral hip control (spec B, C)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import constants, params, reflex

MI = constants.MUSCLE_INDEX
BW = 80.0 * 9.81
HAB_SCALE = 3000.0 * 0.06  # F_max r_0 = 180 N m
HAD_SCALE = 4500.0 * 0.03  # 135 N m

PRESTIM = {
    "S0_SOL": 0.02, "S0_TA": 0.03, "S0_GAS": 0.04, "S0_VAS": 0.09, "S0_BAL": 0.05,
    "S0_HAB": 0.06, "S0_HAD": 0.07,
    "S0_TA_sw": 0.021, "S0_VAS_sw": 0.022, "S0_HAM_sw": 0.023, "S0_GLU_sw": 0.024,
    "S0_HFL_sw": 0.025,
}


@pytest.fixture(scope="module")
def p(param_table):
    """Nominal control parameters with distinct prestimulations."""
    d = {k: float(v) for k, v in params.as_dict(param_table.nominal, param_table).items()}
    d.update(PRESTIM)
    return d


def _signals(short=reflex.SHORT, **cols):
    """Delayed sensor arrays (long (2,3), mid (2,4), short (2, len(short))) set by column
    name; each keyword is a length-2 per-leg sequence."""
    arrs = {"long": np.zeros((2, 3)), "mid": np.zeros((2, 4)),
            "short": np.zeros((2, len(short)))}
    for name, val in cols.items():
        for grp, names in (("long", reflex.LONG), ("mid", reflex.MID), ("short", short)):
            if name in names:
                arrs[grp][:, names.index(name)] = val
                break
        else:
            raise KeyError(name)
    return tuple(jnp.asarray(arrs[g], jnp.float32) for g in ("long", "mid", "short"))


def _stim(p, stance, prev_stance=None, pitch0=0.0, opts=reflex.ReflexOptions(), com_to=None,
          **cols):
    stance = np.asarray(stance, np.float64)
    prev = stance if prev_stance is None else np.asarray(prev_stance, np.float64)
    state = reflex.init_state(jnp.asarray(prev, jnp.float32), jnp.float32(pitch0), com_to)
    long_d, mid_d, short_d = _signals(reflex.short_columns(opts), stance=stance, **cols)
    pj = {k: jnp.float32(v) for k, v in p.items()}
    stim, new, tau = reflex.stimulation(pj, state, long_d, mid_d, short_d,
                                        jnp.float32(3000.0), jnp.float32(0.06),
                                        jnp.float32(4500.0), jnp.float32(0.03), BW, opts)
    assert stim.shape == (2, 9) and tau.shape == (2,)
    return np.asarray(stim, np.float64), new, np.asarray(tau, np.float64)


def _row(**kw):
    out = np.zeros(9)
    for k, v in kw.items():
        out[MI[k]] = v
    return out


# ---------------------------------------------------------------------------
# Prestimulation with zero sensors
# ---------------------------------------------------------------------------
def test_zero_sensors_in_stance_give_prestimulation(p):
    stim, _, tau = _stim(p, [1.0, 1.0])
    expected = _row(SOL=0.02, TA=0.03, GAS=0.04, VAS=0.09, HAM=0.05, GLU=0.05, HFL=0.05,
                    HAB=0.06, HAD=0.07)
    np.testing.assert_allclose(stim, np.stack([expected, expected]), rtol=1e-5)
    np.testing.assert_allclose(tau, 0.0, atol=1e-7)


def test_zero_sensors_in_swing_give_prestimulation(p):
    q = dict(p, theta_ref=0.0, c_theta0=0.0)  # so that zero pitch / hip roll are neutral
    stim, _, tau = _stim(q, [0.0, 0.0])
    expected = _row(SOL=0.01, TA=0.021, GAS=0.01, VAS=0.022, HAM=0.023, GLU=0.024,
                    HFL=0.025, HAB=0.06, HAD=0.07)
    np.testing.assert_allclose(stim, np.stack([expected, expected]), rtol=1e-5)
    np.testing.assert_allclose(tau, 0.0, atol=1e-7)
    # with the nominal theta_ref the latched lean term enters swing HFL
    stim, _, _ = _stim(dict(q, theta_ref=p["theta_ref"]), [0.0, 0.0])
    hfl = 0.025 + p["k_lean"] * (0.0 - p["theta_ref"])
    np.testing.assert_allclose(stim[:, MI["HFL"]], max(hfl, 0.01), rtol=1e-5)


def test_output_is_clipped_to_001_1(p):
    q = dict(p, S0_SOL=0.0, S0_TA=-0.5, S0_VAS=1.7, S0_BAL=0.0, S0_HAB=0.0, S0_HAD=2.0)
    stim, _, _ = _stim(q, [1.0, 1.0])
    for name, v in (("SOL", 0.01), ("TA", 0.01), ("VAS", 1.0), ("HAM", 0.01),
                    ("HAB", 0.01), ("HAD", 1.0)):
        np.testing.assert_allclose(stim[:, MI[name]], v, rtol=1e-6)


# ---------------------------------------------------------------------------
# Sagittal stance reflexes (B.2)
# ---------------------------------------------------------------------------
def test_sol_positive_force_feedback_in_stance_only(p):
    g = p["G_SOL"]
    prev = None
    for f in (0.0, 100.0, 500.0):
        stim, _, _ = _stim(p, [1.0, 0.0], F_SOL=[f, f])
        assert stim[0, MI["SOL"]] == pytest.approx(0.02 + g * f, rel=1e-5)
        # SOL -> TA inhibition in stance (clipped at 0.01)
        assert stim[0, MI["TA"]] == pytest.approx(max(0.03 - p["G_SOLTA"] * f, 0.01), rel=1e-5)
        # swing leg: SOL tied to 0.01, TA not inhibited
        assert stim[1, MI["SOL"]] == pytest.approx(0.01)
        assert stim[1, MI["TA"]] == pytest.approx(0.021, rel=1e-5)
        if prev is not None:
            assert stim[0, MI["SOL"]] > prev
        prev = stim[0, MI["SOL"]]
    s1, _, _ = _stim(p, [1.0, 0.0], F_SOL=[100.0, 0.0])
    s2, _, _ = _stim(p, [1.0, 0.0], F_SOL=[200.0, 0.0])
    assert s2[0, MI["SOL"]] - s1[0, MI["SOL"]] == pytest.approx(100.0 * g, rel=1e-4)


def test_gas_vas_force_feedback_and_ta_length_reflex(p):
    stim, _, _ = _stim(p, [1.0, 1.0], F_GAS=[300.0, 0.0], F_VAS=[1000.0, 0.0],
                       l_TA=[p["l_off_TA"] + 0.1, 0.5])
    assert stim[0, MI["GAS"]] == pytest.approx(0.04 + p["G_GAS"] * 300.0, rel=1e-5)
    assert stim[0, MI["VAS"]] == pytest.approx(0.09 + p["G_VAS"] * 1000.0, rel=1e-5)
    assert stim[0, MI["TA"]] == pytest.approx(0.03 + p["G_TA"] * 0.1, rel=1e-4)
    assert stim[1, MI["TA"]] == pytest.approx(0.03, rel=1e-5)  # below l_off: rectified


def test_vas_knee_overextension_term(p):
    off = p["phi_k_off"]
    extending, _, _ = _stim(p, [1.0, 1.0], phi_k=[off + 0.02, off + 0.02], dphi_k=[1.0, -1.0])
    assert extending[0, MI["VAS"]] == pytest.approx(0.09 - p["k_phi"] * 0.02, rel=1e-4)
    assert extending[1, MI["VAS"]] == pytest.approx(0.09, rel=1e-5)  # flexing: no term
    below, _, _ = _stim(p, [1.0, 1.0], phi_k=[off - 0.05, off - 0.05], dphi_k=[1.0, 1.0])
    np.testing.assert_allclose(below[:, MI["VAS"]], 0.09, rtol=1e-5)


def test_trunk_pd_on_hip_muscles_scaled_by_load(p):
    unit_load = 1.0 / p["k_bw"]  # k_bw |F_leg| = 1
    lean = 0.1
    stim, _, _ = _stim(p, [1.0, 1.0], F_leg=[unit_load, 0.5 * unit_load],
                       pitch=[p["theta_ref"] + lean] * 2)
    pd = p["k_p"] * lean
    assert stim[0, MI["HAM"]] == pytest.approx(0.05 + pd, rel=1e-4)
    assert stim[0, MI["GLU"]] == pytest.approx(0.05 + 0.68 * pd, rel=1e-4)
    assert stim[0, MI["HFL"]] == pytest.approx(0.05, rel=1e-5)
    assert stim[1, MI["HAM"]] == pytest.approx(0.05 + 0.5 * pd, rel=1e-4)
    # leaning back: only HFL is excited; the rate term adds k_d dtheta
    stim, _, _ = _stim(p, [1.0, 1.0], F_leg=[unit_load] * 2,
                       pitch=[p["theta_ref"] - lean] * 2, dpitch=[0.2, 0.2])
    hfl = -(p["k_p"] * -lean + p["k_d"] * 0.2)
    assert stim[0, MI["HFL"]] == pytest.approx(0.05 + hfl, rel=1e-4)
    assert stim[0, MI["HAM"]] == pytest.approx(0.05, rel=1e-5)


# ---------------------------------------------------------------------------
# Double support flip-flop (B.1) and take-off lean latch (B.3)
# ---------------------------------------------------------------------------
def test_ds_flip_flop_sequence():
    seq = [  # (stance l, stance r) -> expected ds (l, r)
        ((1, 0), (0, 0)),
        ((1, 1), (1, 0)),  # right touches down while left is in stance
        ((1, 1), (1, 0)),  # held through double support
        ((0, 1), (0, 0)),  # cleared on left lift-off
        ((0, 1), (0, 0)),
        ((1, 1), (0, 1)),  # left touches down: right is the trailing leg
        ((1, 1), (0, 1)),
        ((1, 0), (0, 0)),  # cleared when right lifts off
        ((0, 0), (0, 0)),
        ((0, 1), (0, 0)),  # touchdown while the other leg swings: no DS
    ]
    state = reflex.init_state(jnp.array([1.0, 0.0]), jnp.float32(0.0))
    for stance, ds in seq:
        state = reflex.update_state(state, jnp.asarray(stance, jnp.float32), jnp.float32(0.0))
        np.testing.assert_array_equal(np.asarray(state.ds), ds, err_msg=str(stance))


def test_theta_to_latches_at_take_off():
    state = reflex.init_state(jnp.array([1.0, 1.0]), jnp.float32(0.0))
    steps = [((1, 1), 0.1), ((1, 0), 0.2), ((0, 1), 0.5), ((0, 1), 0.7), ((1, 1), 0.3)]
    expected = [(0.1, 0.1), (0.2, 0.1), (0.2, 0.5), (0.2, 0.7), (0.3, 0.3)]
    for (stance, pitch), exp in zip(steps, expected, strict=True):
        state = reflex.update_state(state, jnp.asarray(stance, jnp.float32), jnp.float32(pitch))
        np.testing.assert_allclose(np.asarray(state.theta_to), exp, rtol=1e-6)


def test_ds_terms_in_stimulation(p):
    """Left trailing in DS: VAS inhibited by the contralateral load, GLU - dS,
    HFL + dS; the leading right leg is unaffected."""
    q = dict(p, S0_VAS=0.4)
    stim, new, _ = _stim(q, [1.0, 1.0], prev_stance=[1.0, 0.0], F_leg=[300.0, 100.0],
                         pitch=[p["theta_ref"]] * 2)
    np.testing.assert_array_equal(np.asarray(new.ds), [1.0, 0.0])
    assert stim[0, MI["VAS"]] == pytest.approx(0.4 - p["k_bw"] * 100.0, rel=1e-4)
    assert stim[0, MI["GLU"]] == pytest.approx(max(0.05 - p["dS"], 0.01), rel=1e-5)
    assert stim[0, MI["HFL"]] == pytest.approx(0.05 + p["dS"], rel=1e-5)
    assert stim[1, MI["VAS"]] == pytest.approx(0.4, rel=1e-5)
    assert stim[1, MI["HFL"]] == pytest.approx(0.05, rel=1e-5)


def test_swing_hfl_uses_latched_take_off_lean(p):
    # the leg was in stance at the previous step with pitch 0.3 (latched), now swings
    stim, new, _ = _stim(p, [0.0, 1.0], prev_stance=[1.0, 1.0], pitch0=0.3,
                         pitch=[0.0, 0.0])
    np.testing.assert_allclose(float(new.theta_to[0]), 0.3, rtol=1e-6)
    hfl = 0.025 + p["k_lean"] * (0.3 - p["theta_ref"])
    assert stim[0, MI["HFL"]] == pytest.approx(hfl, rel=1e-4)


def test_swing_reflexes(p):
    stim, _, _ = _stim(p, [0.0, 0.0], pitch=[p["theta_ref"]] * 2, pitch0=p["theta_ref"],
                       F_HAM=[500.0, 0.0], F_GLU=[400.0, 0.0],
                       l_HFL=[p["l_off_HFL"] + 0.2, 0.0], l_HAM=[0.0, p["l_off_HAM"] + 0.001])
    assert stim[0, MI["HAM"]] == pytest.approx(0.023 + p["G_HAM"] * 500.0, rel=1e-4)
    assert stim[0, MI["GLU"]] == pytest.approx(0.024 + p["G_GLU"] * 400.0, rel=1e-4)
    assert stim[0, MI["HFL"]] == pytest.approx(0.025 + p["G_HFL"] * 0.2, rel=1e-4)
    hfl_r = 0.025 - p["G_HAMHFL"] * 0.001
    assert stim[1, MI["HFL"]] == pytest.approx(max(hfl_r, 0.01), rel=1e-3)
    np.testing.assert_allclose(stim[:, MI["VAS"]], 0.022, rtol=1e-5)


# ---------------------------------------------------------------------------
# Lateral control (SG2013 eqs. 1-5)
# ---------------------------------------------------------------------------
def test_positive_desired_torque_only_raises_hab(p):
    q = dict(p, c_theta0=0.0)
    # left stance bearing one body weight, trunk rolled 0.01 rad toward the swing side
    stim, _, tau = _stim(q, [1.0, 0.0], F_leg=[BW, 0.0], roll=[-0.01, 0.0])
    t = p["p_HL_st"] * 0.01
    assert tau[0] == pytest.approx(t, rel=1e-4)
    assert stim[0, MI["HAB"]] == pytest.approx(0.06 + t / HAB_SCALE, rel=1e-4)
    assert stim[0, MI["HAD"]] == pytest.approx(0.07, rel=1e-6)
    # the opposite roll gives a negative torque that only raises HAD (eq. 5 magnitude)
    stim, _, tau = _stim(q, [1.0, 0.0], F_leg=[BW, 0.0], roll=[0.01, 0.0])
    assert tau[0] == pytest.approx(-t, rel=1e-4)
    assert stim[0, MI["HAD"]] == pytest.approx(0.07 + t / HAD_SCALE, rel=1e-4)
    assert stim[0, MI["HAB"]] == pytest.approx(0.06, rel=1e-6)


def test_stance_torque_scales_with_load_and_rate(p):
    q = dict(p, c_theta0=0.0)
    _, _, tau = _stim(q, [1.0, 0.0], F_leg=[0.5 * BW, 0.0], roll=[-0.01, 0.0],
                      droll=[0.1, 0.0])
    assert tau[0] == pytest.approx(0.5 * (p["p_HL_st"] * 0.01 - p["d_HL_st"] * 0.1), rel=1e-4)


def test_swing_foot_placement_and_contralateral_compensation(p):
    """Right swing: tau = -p_sw (phi_HR - theta_des) - d_sw dphi_HR with
    theta_des = c0 + c_d d + c_v v; the left stance hip adds that torque
    (tau_contra) when the other leg swings, and not in double support."""
    d_com, v_com, phi_hr, dphi = 0.05, 0.1, 0.02, 0.3
    stim, _, tau = _stim(p, [1.0, 0.0], F_leg=[BW, 0.0], d_com=[0.0, d_com],
                         v_com=[0.0, v_com], phi_hr=[0.0, phi_hr], dphi_hr=[0.0, dphi])
    theta_des = p["c_theta0"] + p["c_d"] * d_com + p["c_v"] * v_com
    t_sw = -p["p_HL_sw"] * (phi_hr - theta_des) - p["d_HL_sw"] * dphi
    assert tau[1] == pytest.approx(t_sw, rel=1e-4)
    assert tau[0] == pytest.approx(t_sw, rel=1e-4)  # load 1 BW, zero roll
    s_hab = 0.06 + max(t_sw, 0) / HAB_SCALE
    s_had = 0.07 + max(-t_sw, 0) / HAD_SCALE
    assert stim[1, MI["HAB"]] == pytest.approx(s_hab, rel=1e-4)
    assert stim[1, MI["HAD"]] == pytest.approx(s_had, rel=1e-4)
    # both legs in stance: no contralateral term (default tau_contra_in_ds=False)
    _, _, tau = _stim(p, [1.0, 1.0], F_leg=[BW, 0.0], phi_hr=[0.0, phi_hr])
    assert tau[0] == pytest.approx(0.0, abs=1e-6)


def test_shared_lateral_gains_option(p):
    opts = reflex.ReflexOptions(lateral_gains="shared")
    q = dict(p, c_theta0=0.0)
    _, _, tau = _stim(q, [0.0, 0.0], opts=opts, phi_hr=[0.01, 0.0])
    assert tau[0] == pytest.approx(-p["p_HL_st"] * 0.01, rel=1e-4)
    with pytest.raises(ValueError, match="lateral_gains"):
        _stim(q, [0.0, 0.0], opts=reflex.ReflexOptions(lateral_gains="bogus"))


def test_com_swing_placement_option(p):
    """swing_placement="com": swing HFL gets [u]^+ and swing GLU [-u]^+ with
    u = k_v (v - v_ref) + k_d (d - d_ref); stance and the other muscles are untouched;
    zero gains reproduce GH2010 exactly."""
    q = dict(p, theta_ref=0.0, c_theta0=0.0)
    base, _, _ = _stim(q, [0.0, 1.0])
    opts = reflex.ReflexOptions(swing_placement="com", swing_v_gain=2.0, swing_v_ref=1.3,
                                swing_d_gain=0.5, swing_d_ref=0.1)
    # leg 0 took off with the COM 0.2 m/s faster and 0.1 m further ahead than the
    # references (latched); what the COM does in swing no longer matters
    com_to = jnp.asarray([[1.5, 0.2], [1.5, 0.2]], jnp.float32)
    stim, new, _ = _stim(q, [0.0, 1.0], opts=opts, com_to=com_to,
                         v_fwd=[0.5, 1.5], d_fwd=[-0.3, 0.2])
    np.testing.assert_allclose(np.asarray(new.com_to), [[1.5, 0.2], [1.5, 0.2]], rtol=1e-6)
    u = 2.0 * 0.2 + 0.5 * 0.1
    assert stim[0, MI["HFL"]] == pytest.approx(base[0, MI["HFL"]] + u, rel=1e-5)
    assert stim[0, MI["GLU"]] == pytest.approx(base[0, MI["GLU"]], rel=1e-6)
    others = [i for i in range(9) if i not in (MI["HFL"], MI["GLU"])]
    np.testing.assert_allclose(stim[0, others], base[0, others], rtol=1e-6)
    np.testing.assert_allclose(stim[1], base[1], rtol=1e-6)  # the stance leg
    # slower than the reference: the swing GLU is raised instead
    stim, _, _ = _stim(q, [0.0, 1.0], opts=opts,
                       com_to=jnp.asarray([[1.1, 0.1], [1.1, 0.1]], jnp.float32))
    assert stim[0, MI["GLU"]] == pytest.approx(base[0, MI["GLU"]] + 2.0 * 0.2, rel=1e-5)
    assert stim[0, MI["HFL"]] == pytest.approx(base[0, MI["HFL"]], rel=1e-6)
    zero = reflex.ReflexOptions(swing_placement="com")
    stim, _, _ = _stim(q, [0.0, 1.0], opts=zero, com_to=com_to, v_fwd=[1.7, 1.7],
                       d_fwd=[0.3, 0.3])
    np.testing.assert_array_equal(stim, base)
    assert reflex.short_columns(zero) == reflex.SHORT + ("v_fwd", "d_fwd")
    with pytest.raises(ValueError, match="swing_placement"):
        reflex.short_columns(reflex.ReflexOptions(swing_placement="raibert"))


def test_com_latch_follows_stance_and_holds_in_swing():
    state = reflex.init_state(jnp.array([1.0, 1.0]), jnp.float32(0.0))
    np.testing.assert_array_equal(np.asarray(state.com_to), 0.0)
    for stance, v in (([1.0, 1.0], 1.2), ([0.0, 1.0], 1.4), ([0.0, 1.0], 1.6)):
        com = jnp.full((2, 2), v, jnp.float32)
        state = reflex.update_state(state, jnp.asarray(stance, jnp.float32), jnp.float32(0.0),
                                    com)
    np.testing.assert_allclose(np.asarray(state.com_to), [[1.2, 1.2], [1.6, 1.6]], rtol=1e-6)


def test_stance_flag_threshold_and_smoothing():
    load = jnp.array([0.0, 1e-3, 50.0])
    np.testing.assert_array_equal(np.asarray(reflex.stance_flag(load, reflex.ReflexOptions())),
                                  [0.0, 1.0, 1.0])
    opts = reflex.ReflexOptions(stance_threshold=10.0, stance_width=2.0)
    s = np.asarray(reflex.stance_flag(jnp.array([10.0, 0.0, 40.0]), opts))
    assert s[0] == pytest.approx(0.5) and s[1] < 0.01 and s[2] > 0.99
    np.testing.assert_allclose(float(reflex.relu(jnp.float32(-1.0))), 0.0)
    assert float(reflex.relu(jnp.float32(0.0), 0.1)) == pytest.approx(0.1 * np.log(2), rel=1e-5)
