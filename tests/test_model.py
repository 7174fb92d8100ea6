"""The shipped MJCF against seed Table I, and the static index tables."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from reflex_mjx import constants, model

# Table I: mass [kg], principal inertia (AP, ML, vertical) [kg m^2], COM in the
# body frame (origin = proximal joint; foot: origin = ankle)
TABLE_I = {
    "trunk": (53.5, (4.0, 2.5, 1.5), (0.0, 0.0, 0.35)),  # yaw 1.0 -> 1.5, see MJCF note
    "thigh": (8.5, (0.15, 0.15, 0.03), (0.0, 0.0, -0.18)),  # 0.28 above the knee
    "shank": (3.5, (0.05, 0.05, 0.003), (0.0, 0.0, -0.18)),  # 0.28 above the ankle
    "foot": (1.25, (0.0007, 0.005, 0.005), (0.03, 0.0, -0.02)),  # 13 behind/6 above ball
}


def _bid(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)


def _sid(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)


def test_sizes_and_mass(mj_model):
    m = mj_model
    assert m.nq == 15 and m.nv == 14
    assert m.nbody == 8  # world + trunk + 2 x (thigh, shank, foot)
    names = [m.body(i).name for i in range(1, m.nbody)]
    assert sorted(names) == sorted(constants.BODIES)
    assert float(np.sum(m.body_mass)) == pytest.approx(80.0, rel=1e-9)
    assert [m.joint(i).name for i in range(m.njnt)] == ["root", *constants.JOINT_NAMES]
    assert m.opt.timestep == pytest.approx(0.0005)


def test_masses_and_inertias_per_table_i(mj_model):
    m = mj_model
    for seg, (mass, inertia, com) in TABLE_I.items():
        bodies = [seg] if seg == "trunk" else [f"{seg}_{s}" for s in constants.SIDES]
        for b in bodies:
            i = _bid(m, b)
            assert m.body_mass[i] == pytest.approx(mass), b
            np.testing.assert_allclose(m.body_inertia[i], inertia, rtol=1e-9, err_msg=b)
            np.testing.assert_allclose(m.body_ipos[i], com, atol=1e-12, err_msg=b)
            np.testing.assert_allclose(m.body_iquat[i], [1, 0, 0, 0], atol=1e-12, err_msg=b)


def test_segment_geometry(mj_model):
    """Standing pose (q = 0): hips +-0.10 m, knee 0.46 m below the hip, ankle 0.46 m
    below the knee, sole 0.08 m below the ankle, ball 0.16 m ahead, heel 0.04 m behind,
    virtual points +-2.5 cm (heel) and +-5 cm (ball); trunk 0.80 m long."""
    m = mj_model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    x = lambda n: d.site_xpos[_sid(m, n)] - d.xpos[_bid(m, "trunk")]  # noqa: E731
    np.testing.assert_allclose(x("trunk_top"), [0, 0, 0.8], atol=1e-12)
    for s, y in (("l", 0.1), ("r", -0.1)):
        np.testing.assert_allclose(x(f"hip_{s}"), [0, y, 0], atol=1e-12)
        np.testing.assert_allclose(x(f"knee_{s}"), [0, y, -0.46], atol=1e-12)
        np.testing.assert_allclose(x(f"ankle_{s}"), [0, y, -0.92], atol=1e-12)
        np.testing.assert_allclose(x(f"heel_{s}"), [-0.04, y, -1.0], atol=1e-12)
        np.testing.assert_allclose(x(f"ball_{s}"), [0.16, y, -1.0], atol=1e-12)
        for c, half in (("heel", 0.025), ("ball", 0.05)):
            yi, yo = x(f"{c}_in_{s}")[1], x(f"{c}_out_{s}")[1]
            assert abs(yi - yo) == pytest.approx(2 * half)
            assert abs(yi) < abs(yo)  # inner point toward the midline
            assert (yi + yo) / 2 == pytest.approx(y)


@pytest.mark.parametrize("joint,site,axis,sign", [
    ("hip_flex", "knee", 0, +1),  # hip flexion swings the knee forward
    ("knee", "ankle", 0, -1),  # knee flexion moves the ankle backward
    ("ankle", "ball", 2, +1),  # dorsiflexion lifts the ball
    ("hip_abd", "knee", 1, None),  # abduction moves the knee outward
])
def test_joint_sign_conventions(mj_model, joint, site, axis, sign):
    m = mj_model
    for s, out in (("l", 1.0), ("r", -1.0)):
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        p0 = d.site_xpos[_sid(m, f"{site}_{s}")].copy()
        d.qpos[m.jnt_qposadr[m.joint(f"{joint}_{s}").id]] = 0.2
        mujoco.mj_kinematics(m, d)
        dp = d.site_xpos[_sid(m, f"{site}_{s}")] - p0
        expected = out if sign is None else sign
        assert np.sign(dp[axis]) == expected, (joint, s, dp)


def test_no_native_contacts_or_limits(mj_model):
    m = mj_model
    assert not np.any(m.geom_contype) and not np.any(m.geom_conaffinity)
    assert not np.any(m.jnt_limited)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0)


def test_mjx_has_no_constraint_rows(mj_model):
    assert model.constraint_rows(model.put_model(mj_model)) == 0


def test_model_spec_ids(mj_model, spec):
    m = mj_model
    assert np.array(spec.center_sites).shape == (2, 2)
    assert np.array(spec.virtual_sites).shape == (2, 2, 2)
    assert np.array(spec.edge_sites).shape == (2, 5)
    assert m.site(spec.center_sites[1][0]).name == "heel_r"
    assert m.site(spec.virtual_sites[0][1][1]).name == "ball_out_l"
    assert [m.site(i).name for i in spec.edge_sites[0]] == [
        "hip_l", "knee_l", "ankle_l", "heel_l", "ball_l"]
    assert m.body(spec.foot_bodies[1]).name == "foot_r"
    assert spec.total_mass == pytest.approx(80.0)
    # the left foot chain: free joint (6 dofs) + the 4 left hinges only
    np.testing.assert_array_equal(spec.foot_dofs[0], [1] * 6 + [1] * 4 + [0] * 4)
    np.testing.assert_array_equal(spec.foot_dofs[1], [1] * 6 + [0] * 4 + [1] * 4)


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        model.load_mj_model(tmp_path / "missing.xml")
    with pytest.raises(ValueError, match="dt must be positive"):
        model.load_mj_model(dt=0.0)
    assert model.load_mj_model(dt=0.001).opt.timestep == pytest.approx(0.001)
