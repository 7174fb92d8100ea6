"""Gait-lab metrics on hand-made curves with known features (no simulation)."""

from __future__ import annotations

import numpy as np
import pytest

from reflex_mjx import constants, gaitlab

PCT = np.linspace(0.0, 100.0, 101)


def _bump(center, width, height):
    return height * np.exp(-0.5 * ((PCT - center) / width) ** 2)


def _human_like():
    """Double hump with a heel-strike spike, braking then propulsion."""
    fz = np.interp(PCT, [0, 2, 4, 25, 50, 75, 100], [0.2, 1.6, 0.6, 1.1, 0.7, 1.1, 0.0])
    fx = _bump(15, 7, -0.2) + _bump(85, 7, 0.22) + _bump(34, 2, 0.05)
    ml = np.where(PCT < 10, -0.02, 0.05)  # lateral transient, then medial
    return fz, fx, ml


def test_grf_features_separate_impact_loading_trough_pushoff():
    fz, fx, ml = _human_like()
    f = gaitlab.grf_features(PCT, fz, fx, ml)
    assert f["vgrf_impact_bw_pct"] <= gaitlab.IMPACT_PCT
    assert f["vgrf_impact_bw"] == pytest.approx(1.6)
    assert f["vgrf_loading_peak_bw_pct"] == pytest.approx(25.0, abs=1.0)
    assert f["vgrf_loading_peak_bw"] == pytest.approx(1.1, abs=0.02)
    assert f["vgrf_pushoff_peak_bw_pct"] == pytest.approx(75.0, abs=1.0)
    assert f["vgrf_midstance_trough_bw_pct"] == pytest.approx(50.0)
    assert f["vgrf_midstance_trough_bw"] == pytest.approx(0.7)
    # braking from the first half, propulsion from the second (not the 34 % bump)
    assert f["ap_braking_peak_bw"] == pytest.approx(-0.2, abs=0.01)
    assert f["ap_propulsive_peak_bw"] == pytest.approx(0.22, abs=0.01)
    assert f["ap_propulsive_peak_bw_pct"] == pytest.approx(85.0, abs=1.0)
    assert f["ml_medial_fraction"] == pytest.approx(91 / 101)


def test_grf_features_plateau_has_no_deep_trough():
    fz = np.where(PCT < 95, 1.0, 0.2)
    f = gaitlab.grf_features(PCT, fz, np.zeros_like(PCT), -np.ones_like(PCT))
    assert f["vgrf_midstance_trough_bw"] == pytest.approx(1.0)
    assert f["ml_medial_fraction"] == 0.0


def test_grf_features_undefined_is_none():
    f = gaitlab.grf_features(PCT, np.full(101, np.nan), np.zeros(101), np.zeros(101))
    assert all(v is None for v in f.values())


def test_free_moment_mirrored_feet_add():
    mz = _bump(70, 10, 4.0)
    curves = {"pct": PCT}
    for s, name in enumerate(constants.SIDE_NAMES):  # mirror images: opposite world z
        z = np.zeros(101)
        curves[name] = {"n": 3, "fz": z, "fx": z, "ml": z,
                        "mz": mz * -constants.SIDE_SIGN[s]}
    c = gaitlab.mean_stance_curves(curves)
    np.testing.assert_allclose(c["mz"], 0.0, atol=1e-12)  # pooled world z cancels
    assert gaitlab.free_moment_peak(c["mz_m"]) == pytest.approx(4.0, rel=1e-3)


def test_lateral_gap_and_single_support_minimum():
    n = 200
    fwd = np.tile([[0.0, 1.0]], (n, 1))  # walking along +y: left is -x
    ank = np.zeros((n, 2, 3))
    x_left = np.linspace(-0.1, 0.02, n)  # the left ankle drifts past the right one
    ank[:, 0, 0] = x_left
    gap = gaitlab.lateral_ankle_gap(ank, fwd)
    np.testing.assert_allclose(gap, -x_left)
    on = np.ones((n, 2), bool)
    on[50:100, 0] = False  # single support 1
    on[150:180, 1] = False  # single support 2
    lo, mean = gaitlab.min_gap_in_single_support(gap, on, np.ones(n, bool))
    assert lo == pytest.approx(-x_left[179])
    assert mean == pytest.approx(0.5 * (-x_left[99] - x_left[179]))
    assert gaitlab.min_gap_in_single_support(gap, on, np.zeros(n, bool)) == (None, None)


def test_clinical_angles_and_stop_fractions():
    n = 100
    q = np.zeros((n, constants.NQ))
    knee = constants.QPOS_HINGE0 + constants.KNEE
    q[:, knee] = np.where(np.arange(n) < 30, 0.05, 0.5)  # left knee in its stop 30 %
    q[:, knee + 4] = 0.5  # right knee flexed (a straight knee, q = 0, is past 175 deg)
    q[:, constants.QPOS_HINGE0 + constants.HIP_ABD] = 0.1  # left hip abducted
    a = gaitlab.clinical_angles(q)
    assert a.shape == (n, 2, 4)
    assert a[0, 0, 1] == pytest.approx(-0.1)  # adduction + : abduction is negative
    assert a[0, 0, 2] == pytest.approx(0.05)
    st = gaitlab.stop_fractions(q, np.ones(n, bool))
    assert st["knee"] == pytest.approx(0.15)  # 30 % of one leg, half of both legs
    assert st["hip_abd"] == 0.0 and st["ankle"] == 0.0


def test_human_knee_stop_fraction_uses_the_models_threshold():
    """The human mean knee curve, put into both model knees, is 'in the stop' as often
    as human_knee_stop_fraction says (the same 5 deg threshold), and a knee flexed by
    more than 5 deg throughout would never be."""
    from reflex_mjx import human

    n = 1001
    flex = human.cycle_angles(n)["knee_flexion"]
    q = np.zeros((n, constants.NQ))
    for leg in (0, 4):
        q[:, constants.QPOS_HINGE0 + constants.KNEE + leg] = flex
    frac = gaitlab.human_knee_stop_fraction(n)
    assert gaitlab.stop_fractions(q, np.ones(n, bool))["knee"] == pytest.approx(frac)
    assert 0.2 < frac < 0.4  # measured 0.30: the human knee is within 5 deg of straight
    assert float(np.mean(flex < np.radians(5.0))) == pytest.approx(frac)


def test_energy_by_muscle_and_gross_cot():
    t = np.linspace(0.0, 10.0, 1001)
    parts = np.zeros((t.size, 2, 9, 4))
    parts[:, :, 3, 0] = 50.0  # VAS activation heat 50 W per leg
    parts[:, 0, 4, 3] = 20.0  # left HAM work 20 W
    e = gaitlab.energy_by_muscle(t, parts, np.ones(t.size, bool), 80.0, 13.0)
    assert e["VAS"]["activation_maintenance"] == pytest.approx(1000.0 / (80 * 13))
    assert e["HAM"]["work"] == pytest.approx(200.0 / (80 * 13))
    assert e["all"]["total"] == pytest.approx(1200.0 / (80 * 13))
    assert gaitlab.gross_cot(2.0, 1.2) == pytest.approx(3.0)
    assert gaitlab.gross_cot(None, 1.2) is None


def test_curve_agreement():
    fz, _, _ = _human_like()
    r, rmse = gaitlab.curve_agreement(fz, fz)
    assert r == pytest.approx(1.0) and rmse == pytest.approx(0.0)
    r, rmse = gaitlab.curve_agreement(2 * fz, fz)
    assert r == pytest.approx(1.0) and rmse == pytest.approx(np.sqrt(np.mean(fz**2)))
    r, _ = gaitlab.curve_agreement(fz[::-1] * 0 + PCT, -PCT)
    assert r == pytest.approx(-1.0)


def test_line_of_progression_ignores_trunk_yaw():
    from reflex_mjx import gait

    t = np.linspace(0.0, 4.0, 401)
    com = np.stack([1.3 * t, 0.02 * np.sin(2 * np.pi * t), np.ones_like(t)], -1)
    fwd = gait.progression(t, t, com)
    np.testing.assert_allclose(fwd[:, 0], 1.0, atol=1e-3)
    ank = np.zeros((2, 2, 3))
    ank[:, 0] = [[0.3, 0.05, 0], [0.0, 0.05, 0]]  # left 30 cm ahead, then beside
    ank[:, 1] = [[0.0, -0.05, 0], [0.0, -0.05, 0]]
    f2 = np.tile([[1.0, 0.0]], (2, 1))
    np.testing.assert_allclose(gaitlab.ap_ankle_distance(ank, f2), [0.3, 0.0])
    np.testing.assert_allclose(gaitlab.lateral_ankle_gap(ank, f2), [0.1, 0.1])
