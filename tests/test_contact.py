"""Compliant stiction/sliding foot contact (spec D.1-D.3).

Shapes: lumped centres (2, 2, 3) = (foot l/r, heel/ball, xyz); virtual points
(2, 2, 2, 3) = (foot, contact, inner/outer, xyz).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import contact

F32 = jnp.float32
# virtual-point lateral offsets from the lumped centre: heel +-2.5 cm, ball +-5 cm
HALF_SPREAD = np.array([0.025, 0.05])


def _foot_points(depth=None, lift=0.0):
    """Flat-ground layout of both feet: centres (2, 2, 3), virtual points (2, 2, 2, 3).

    depth: (2, 2) penetration of each lumped centre [m] (default: all 0).
    """
    depth = np.zeros((2, 2)) if depth is None else np.asarray(depth, np.float64)
    pc = np.zeros((2, 2, 3))
    pc[:, 0, 0], pc[:, 1, 0] = -0.04, 0.16  # heel / ball
    pc[0, :, 1], pc[1, :, 1] = 0.1, -0.1  # left / right foot
    pc[..., 2] = lift - depth
    side = np.array([1.0, -1.0])[:, None, None]  # outward lateral direction
    pv = np.repeat(pc[:, :, None, :], 2, axis=2)
    pv[..., 0, 1] -= side[..., 0] * HALF_SPREAD[None, :]  # inner (toward midline)
    pv[..., 1, 1] += side[..., 0] * HALF_SPREAD[None, :]  # outer
    return pc, pv


def _call(state, pc, vc, pv, vv, cp, ground=None, opts=contact.ContactOptions()):
    ground = contact.ground_from_slope(0.0) if ground is None else ground
    return contact.forces(state, jnp.asarray(pc, F32), jnp.asarray(vc, F32),
                          jnp.asarray(pv, F32), jnp.asarray(vv, F32), cp, ground, opts)


def _sliding(pv):
    return contact.init_state(jnp.asarray(pv, F32))


# ---------------------------------------------------------------------------
# Normal force (D.1)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(3))
def test_zero_force_above_ground(contact_params, seed):
    rng = np.random.default_rng(seed)
    ground = contact.ground_from_slope(0.2 * rng.standard_normal(), 0.1 * rng.standard_normal())
    pc = rng.uniform(-0.5, 0.5, (2, 2, 3))
    pv = pc[:, :, None, :] + rng.uniform(-0.05, 0.05, (2, 2, 2, 3))
    n = np.asarray(ground.normal, np.float64)
    # lift every point 1 mm .. 10 cm above the (tilted) plane
    for p in (pc, pv):
        h = p @ n
        p += (rng.uniform(1e-3, 0.1, h.shape) - h)[..., None] * n
    vc = rng.standard_normal((2, 2, 3))
    vv = rng.standard_normal((2, 2, 2, 3))
    state = contact.ContactState(stick=jnp.ones((2, 2, 2)),
                                 anchor=jnp.asarray(pv + 0.01, F32))
    new, out = _call(state, pc, vc, pv, vv, contact_params, ground)
    np.testing.assert_array_equal(np.asarray(out.force), 0.0)
    np.testing.assert_array_equal(np.asarray(out.normal), 0.0)
    np.testing.assert_array_equal(np.asarray(out.foot_force), 0.0)
    np.testing.assert_array_equal(np.asarray(out.damping), 0.0)
    # losing contact resets the mode to slide and the anchors to the points
    np.testing.assert_array_equal(np.asarray(new.stick), 0.0)
    np.testing.assert_allclose(np.asarray(new.anchor), pv, atol=1e-7)


def test_output_shapes(contact_params):
    pc, pv = _foot_points(depth=np.full((2, 2), 1e-3))
    new, out = _call(_sliding(pv), pc, np.zeros((2, 2, 3)), pv, np.zeros((2, 2, 2, 3)),
                     contact_params)
    assert new.stick.shape == (2, 2, 2) and new.anchor.shape == (2, 2, 2, 3)
    assert out.force.shape == (2, 2, 2, 3)
    assert out.normal.shape == (2, 2) and out.damping.shape == (2, 2)
    assert out.foot_force.shape == (2, 3) and out.foot_moment.shape == (2,)


def _normal_force(depth, zdot, cp):
    """Normal force of the left heel alone at (depth, zdot); others lifted."""
    d = np.full((2, 2), -0.05)
    d[0, 0] = depth
    pc, pv = _foot_points(depth=d)
    vc = np.zeros((2, 2, 3))
    vc[0, 0, 2] = zdot
    _, out = _call(_sliding(pv), pc, vc, pv, np.zeros((2, 2, 2, 3)), cp)
    return out


def test_normal_force_hand_value_and_split(contact_params):
    out = _normal_force(2e-3, 0.0, contact_params)
    fn = 81.5e3 * 2e-3
    assert float(out.normal[0, 0]) == pytest.approx(fn, rel=1e-5)
    np.testing.assert_allclose(np.asarray(out.force[0, 0, :, 2]), [fn / 2, fn / 2], rtol=1e-5)
    assert float(out.damping[0, 0]) == pytest.approx(81.5e3 * 2e-3 / 0.03, rel=1e-5)
    np.testing.assert_array_equal(np.asarray(out.normal)[[0, 1, 1], [1, 0, 1]], 0.0)


def test_normal_force_monotone_in_depth(contact_params):
    depths = np.linspace(0.0, 0.02, 21)
    fn = np.array([float(_normal_force(d, 0.0, contact_params).normal[0, 0]) for d in depths])
    assert fn[0] == 0.0
    assert np.all(np.diff(fn) > 0.0)
    np.testing.assert_allclose(fn, 81.5e3 * depths, rtol=1e-5)


@pytest.mark.parametrize("zdot", [-0.05, 0.0, 0.01])
def test_normal_force_continuous_at_zero_depth(contact_params, zdot):
    fn = [float(_normal_force(d, zdot, contact_params).normal[0, 0])
          for d in (-1e-6, 0.0, 1e-7, 1e-6)]
    assert fn[0] == 0.0 and fn[1] == 0.0
    assert 0.0 < fn[2] < 0.05 and 0.0 < fn[3] < 0.5  # -> 0 linearly in depth


def test_relaxation_factor(contact_params):
    zmax = 0.03
    base = float(_normal_force(1e-3, 0.0, contact_params).normal[0, 0])
    half = float(_normal_force(1e-3, 0.5 * zmax, contact_params).normal[0, 0])
    into = float(_normal_force(1e-3, -zmax, contact_params).normal[0, 0])
    assert half == pytest.approx(0.5 * base, rel=1e-4)
    assert into == pytest.approx(2.0 * base, rel=1e-4)  # unbounded when pressing in
    for zdot in (zmax, 1.5 * zmax, 1.0):
        out = _normal_force(1e-3, zdot, contact_params)
        assert float(out.normal[0, 0]) == 0.0
        assert float(out.damping[0, 0]) == 0.0


# ---------------------------------------------------------------------------
# Tangential force (D.2) on single states
# ---------------------------------------------------------------------------
def test_slide_force_opposes_velocity(contact_params):
    pc, pv = _foot_points(depth=np.full((2, 2), 1e-3))
    vv = np.zeros((2, 2, 2, 3))
    vv[..., 0], vv[..., 1] = 0.3, -0.4  # |v_t| = 0.5 m/s
    new, out = _call(_sliding(pv), pc, np.zeros((2, 2, 3)), pv, vv, contact_params)
    fn_pt = 0.5 * 81.5
    expected = -0.8 * fn_pt * np.array([0.6, -0.8])
    np.testing.assert_allclose(np.asarray(out.force[..., :2]),
                               np.broadcast_to(expected, (2, 2, 2, 2)), rtol=1e-4)
    np.testing.assert_array_equal(np.asarray(new.stick), 0.0)  # too fast to stick


def test_slow_point_catches_and_anchors(contact_params):
    pc, pv = _foot_points(depth=np.full((2, 2), 1e-3))
    vv = np.zeros((2, 2, 2, 3))
    vv[..., 0] = 0.005  # < 1 cm/s
    new, out = _call(_sliding(pv), pc, np.zeros((2, 2, 3)), pv, vv, contact_params)
    np.testing.assert_array_equal(np.asarray(new.stick), 1.0)
    np.testing.assert_allclose(np.asarray(new.anchor), pv, atol=1e-7)
    np.testing.assert_allclose(np.asarray(out.force[..., :2]), 0.0, atol=1e-6)


def test_stick_force_hand_value_and_break(contact_params):
    depth = np.full((2, 2), 1e-3)  # F_n/2 = 40.75 N per point, limit 36.7 N
    pc, pv = _foot_points(depth=depth)
    zero_v = np.zeros((2, 2, 2, 3))
    for d, holds in ((2e-3, True), (10e-3, False)):
        anchor = pv.copy()
        anchor[..., 0] -= d
        st = contact.ContactState(stick=jnp.ones((2, 2, 2)), anchor=jnp.asarray(anchor, F32))
        new, out = _call(st, pc, np.zeros((2, 2, 3)), pv, zero_v, contact_params)
        if holds:  # F = -(k_x/2) dx with the velocity factor 1 at rest
            np.testing.assert_allclose(np.asarray(out.force[..., 0]), -4100.0 * d, rtol=1e-4)
            np.testing.assert_array_equal(np.asarray(new.stick), 1.0)
            np.testing.assert_allclose(np.asarray(new.anchor), anchor, atol=1e-7)
        else:  # 41 N > 0.9 * 40.75 N: back to sliding (v = 0 -> no slide force)
            np.testing.assert_array_equal(np.asarray(new.stick), 0.0)
            np.testing.assert_allclose(np.asarray(out.force[..., 0]), 0.0, atol=1e-5)


def test_stick_breaks_against_own_normal_load(contact_params):
    """Each virtual point's stiction limit is mu_st times *its own* normal load."""
    depth = np.array([[1e-3, 1e-4], [1e-2, 5e-3]])  # very different loads
    pc, pv = _foot_points(depth=depth)
    anchor = pv.copy()
    anchor[..., 0] -= 2e-3  # stick force 8.2 N on every point
    st = contact.ContactState(stick=jnp.ones((2, 2, 2)), anchor=jnp.asarray(anchor, F32))
    new, _ = _call(st, pc, np.zeros((2, 2, 3)), pv, np.zeros((2, 2, 2, 3)), contact_params)
    limit = 0.9 * 0.5 * 81.5e3 * depth  # (2, 2)
    expected = np.broadcast_to((8.2 <= limit)[..., None], (2, 2, 2)).astype(float)
    np.testing.assert_array_equal(np.asarray(new.stick), expected)


def test_sliding_force_uses_own_normal_load(contact_params):
    depth = np.array([[1e-3, 1e-4], [1e-2, 5e-3]])
    pc, pv = _foot_points(depth=depth)
    vv = np.zeros((2, 2, 2, 3))
    vv[..., 0] = 0.5
    _, out = _call(_sliding(pv), pc, np.zeros((2, 2, 3)), pv, vv, contact_params)
    expected = -0.8 * 0.5 * 81.5e3 * depth  # (2, 2) per virtual point
    np.testing.assert_allclose(np.asarray(out.force[..., 0]),
                               np.broadcast_to(expected[..., None], (2, 2, 2)), rtol=1e-4)
    # the friction of each foot is mu_sl times that foot's own normal force
    np.testing.assert_allclose(np.asarray(out.foot_force[:, 0]),
                               -0.8 * np.asarray(out.foot_force[:, 2]), rtol=1e-4)


def test_stance_moment_from_opposite_tangential_forces(contact_params):
    """Equal and opposite stiction forces on the two ball points of the left foot
    form a couple about the normal: M = (k_x/2) d (y_in - y_out) = -0.05 k_x d."""
    depth = np.full((2, 2), 1e-3)  # all lumped contacts equally loaded
    pc, pv = _foot_points(depth=depth)
    d = 1e-3
    anchor = pv.copy()
    anchor[0, 1, 0, 0] -= d  # inner ball point displaced +x from its anchor
    anchor[0, 1, 1, 0] += d  # outer ball point displaced -x
    st = contact.ContactState(stick=jnp.ones((2, 2, 2)), anchor=jnp.asarray(anchor, F32))
    new, out = _call(st, pc, np.zeros((2, 2, 3)), pv, np.zeros((2, 2, 2, 3)), contact_params)
    np.testing.assert_array_equal(np.asarray(new.stick), 1.0)
    np.testing.assert_allclose(np.asarray(out.force[0, 1, :, 0]), [-4.1, 4.1], rtol=1e-4)
    # no net tangential force, but a free moment of -0.41 N m on the left foot
    np.testing.assert_allclose(np.asarray(out.foot_force[:, :2]), 0.0, atol=1e-4)
    assert float(out.foot_moment[0]) == pytest.approx(-0.05 * 8.2e3 * d, rel=1e-3)
    assert float(out.foot_moment[1]) == pytest.approx(0.0, abs=1e-6)
    # the reversed couple reverses the moment
    anchor2 = pv.copy()
    anchor2[0, 1, 0, 0] += d
    anchor2[0, 1, 1, 0] -= d
    st2 = st.replace(anchor=jnp.asarray(anchor2, F32))
    _, out2 = _call(st2, pc, np.zeros((2, 2, 3)), pv, np.zeros((2, 2, 2, 3)), contact_params)
    assert float(out2.foot_moment[0]) == pytest.approx(0.05 * 8.2e3 * d, rel=1e-3)


@pytest.mark.parametrize("seed", range(3))
def test_foot_force_is_sum_of_point_forces(contact_params, seed):
    rng = np.random.default_rng(seed)
    pc, pv = _foot_points(depth=rng.uniform(-2e-3, 4e-3, (2, 2)))
    pv = pv + rng.uniform(-1e-3, 1e-3, pv.shape) * np.array([1, 1, 0])
    vc = rng.uniform(-0.02, 0.02, (2, 2, 3))
    vv = rng.uniform(-0.05, 0.05, (2, 2, 2, 3))
    stick = jnp.asarray(rng.integers(0, 2, (2, 2, 2)), F32)
    anchor = jnp.asarray(pv + rng.uniform(-1e-3, 1e-3, pv.shape), F32)
    _, out = _call(contact.ContactState(stick=stick, anchor=anchor), pc, vc, pv, vv,
                   contact_params)
    f = np.asarray(out.force, np.float64)
    np.testing.assert_allclose(np.asarray(out.foot_force), f.sum(axis=(1, 2)),
                               rtol=1e-5, atol=1e-5)
    # normal components are the lumped normal forces split in two
    np.testing.assert_allclose(f[..., 2].sum(axis=-1), np.asarray(out.normal), rtol=1e-5,
                               atol=1e-5)


def test_ground_from_slope_plane():
    g = contact.ground_from_slope(0.3, -0.1)
    n = np.asarray(g.normal, np.float64)
    assert np.linalg.norm(n) == pytest.approx(1.0, rel=1e-6)
    # points on z = x tan(pitch) + y tan(roll) have zero height
    p = np.array([[1.0, 2.0, math.tan(0.3) + 2.0 * math.tan(-0.1)], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(np.asarray(contact.height(jnp.asarray(p, F32), g)), 0.0,
                               atol=1e-6)
    assert float(contact.height(jnp.array([0.0, 0.0, 1.0]), g)) > 0.0


# ---------------------------------------------------------------------------
# Dynamics: a rigid block carrying the 4 lumped contacts (8 virtual points)
# ---------------------------------------------------------------------------
DT = 5e-4
N_STEPS = 2000  # 1 s


@pytest.fixture(scope="module")
def block_sim(contact_params):
    """Jitted explicit simulation of a translating rigid block (no rotation).

    The lumped centres lie in the block's sole plane (4 corners of a 0.2 m x
    0.2 m sole); all 8 virtual points move with the block. Semi-implicit Euler
    under gravity plus a constant external force along +x. One compilation
    serves every call (slope, mass, force and initial state are traced).

    ``settled=True`` starts the block at rest at its static penetration with
    every point already in stiction, the anchors displaced up-slope by the
    static spring deflection m g sin / (8 k_x/2): the state a block reaches
    once its contacts carry the load through stiction. Otherwise the block
    is dropped from 10 um above the plane (all points sliding).

    Returns the along-slope (up-slope +) and normal coordinates, (N_STEPS,) each.
    """
    cp = contact_params

    @jax.jit
    def run(normal, origin, mass, f_ext, off_c, off_v, x0, cs0):
        ground = contact.Ground(normal=normal, origin=origin)
        g = jnp.array([0.0, 0.0, -9.81])

        def body(carry, _):
            x, v, cs = carry
            vc = jnp.broadcast_to(v, off_c.shape)
            vv = jnp.broadcast_to(v, off_v.shape)
            cs, out = contact.forces(cs, x + off_c, vc, x + off_v, vv, cp, ground)
            f = jnp.sum(out.force, axis=(0, 1, 2)) + f_ext + mass * g
            v = v + DT * f / mass
            x = x + DT * v
            return (x, v, cs), x

        _, xs = jax.lax.scan(body, (x0, jnp.zeros(3), cs0), None, length=N_STEPS)
        return xs

    def simulate(slope, mass=1.0, f_ext_x=0.0, settled=False):
        e1 = np.array([math.cos(slope), 0.0, math.sin(slope)])  # up-slope
        e2 = np.array([0.0, 1.0, 0.0])
        ground = contact.ground_from_slope(slope)
        n = np.asarray(ground.normal, np.float64)
        off_c = np.zeros((2, 2, 3))
        for f, y in enumerate((0.1, -0.1)):
            for c, x in enumerate((-0.1, 0.1)):
                off_c[f, c] = x * e1 + y * e2
        off_v = np.repeat(off_c[:, :, None, :], 2, axis=2)
        off_v[:, :, 0] -= HALF_SPREAD[None, :, None] * e2
        off_v[:, :, 1] += HALF_SPREAD[None, :, None] * e2
        if settled:
            x0 = -mass * 9.81 * math.cos(slope) / (4 * 81.5e3) * n
            defl = (mass * 9.81 * math.sin(slope) - f_ext_x * math.cos(slope)) / (8 * 4100.0)
            cs0 = contact.ContactState(
                stick=jnp.ones((2, 2, 2)), anchor=jnp.asarray(x0 + off_v + defl * e1, F32))
        else:
            x0 = 1e-5 * n  # sole 10 um above the plane, at rest, sliding
            cs0 = contact.init_state(jnp.asarray(x0 + off_v, F32))
        xs = run(ground.normal, ground.origin, jnp.asarray(mass, F32),
                 jnp.asarray(f_ext_x * np.array([1.0, 0.0, 0.0]), F32),
                 jnp.asarray(off_c, F32), jnp.asarray(off_v, F32), jnp.asarray(x0, F32), cs0)
        xs = np.asarray(xs, np.float64)
        return xs @ e1, xs @ n

    return simulate


def test_settled_block_sticks_below_friction_angle(block_sim):
    """tan(35 deg) = 0.70 < mu_st = 0.9: stiction holds the loaded block."""
    s, h = block_sim(math.radians(35.0), settled=True)
    half = N_STEPS // 2
    assert abs(s[-1] - s[half]) < 1e-3  # < 1 mm over the last 0.5 s
    assert abs(s[-1]) < 1e-3
    depth = 9.81 * math.cos(math.radians(35.0)) / (4 * 81.5e3)
    assert -h[-1] == pytest.approx(depth, rel=0.05)


def test_settled_block_breaks_above_stiction_angle(block_sim):
    """tan(45 deg) = 1 > mu_st: the same loaded stiction breaks and the block
    slides with a = g (sin - mu_sl cos)."""
    s, _ = block_sim(math.radians(45.0), settled=True)
    assert s[-1] < -0.05
    a = 9.81 * (math.sin(math.radians(45)) - 0.8 * math.cos(math.radians(45)))
    assert -s[-1] == pytest.approx(0.5 * a, rel=0.1)


def test_dropped_block_comes_to_rest_on_moderate_slope(block_sim):
    """Dropped onto a 20 deg slope (tan = 0.36 < mu_sl), the block slides a
    little, catches (|v_t| < 1 cm/s) and then stays put."""
    s, _ = block_sim(math.radians(20.0))
    half = N_STEPS // 2
    assert abs(s[-1] - s[half]) < 1e-3
    assert abs(s[-1]) < 5e-3


def test_dropped_block_slides_above_friction_angle(block_sim):
    """tan(50 deg) = 1.19 > mu_st: slides with a = g (sin - mu_sl cos) = 2.47 m/s^2."""
    s, _ = block_sim(math.radians(50.0))
    assert s[-1] < -0.05
    travel = -(s[-1] - s[N_STEPS // 2])
    a = 9.81 * (math.sin(math.radians(50)) - 0.8 * math.cos(math.radians(50)))
    expected = a * (1.0**2 - 0.5**2) / 2  # s(t) = a t^2 / 2 from rest
    assert travel == pytest.approx(expected, rel=0.15)


def test_loaded_static_foot_stays_put(block_sim):
    """40 kg dropped on flat ground and pushed sideways with 0.3 m g (< mu_st m g):
    the contact catches and holds; the offset is the stiction deflection."""
    m = 40.0
    push = 0.3 * m * 9.81
    s, h = block_sim(0.0, mass=m, f_ext_x=push)
    half = N_STEPS // 2
    assert abs(s[-1] - s[half]) < 1e-3
    deflection = push / (8 * 0.5 * 8.2e3)  # 8 points of k_x / 2
    assert s[-1] == pytest.approx(deflection, rel=0.1)
    assert -h[-1] == pytest.approx(m * 9.81 / (4 * 81.5e3), rel=0.05)


def test_leg_contact_pushes_ankles_apart():
    from reflex_mjx import contact as c

    opts = c.ContactOptions(legs="ankles", leg_distance=0.08, leg_stiffness=2e4,
                            leg_damping=200.0)
    p = jnp.array([[0.0, 0.03, 0.1], [0.0, -0.03, 0.1]])  # 6 cm apart: 2 cm overlap
    f = c.leg_force(p, jnp.zeros((2, 3)), opts)
    np.testing.assert_allclose(np.asarray(f[0]), [0.0, 400.0, 0.0], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(f[0] + f[1]), 0.0, atol=1e-4)
    v = jnp.array([[0.0, -0.5, 0.0], [0.0, 0.5, 0.0]])  # approaching at 1 m/s
    f2 = c.leg_force(p, v, opts)
    assert float(f2[0, 1]) == pytest.approx(400.0 + 200.0, rel=1e-5)
    far = jnp.array([[0.0, 0.05, 0.1], [0.0, -0.05, 0.1]])  # 10 cm: no contact
    np.testing.assert_allclose(np.asarray(c.leg_force(far, v, opts)), 0.0)
    sep = -3.0 * v  # separating fast: the damper may not pull
    np.testing.assert_allclose(np.asarray(c.leg_force(p, sep, opts)), 0.0)
    none = c.leg_force(p, v, c.ContactOptions())
    np.testing.assert_allclose(np.asarray(none), 0.0)
    with pytest.raises(ValueError, match="legs"):
        c.leg_force(p, v, c.ContactOptions(legs="knees"))


def test_segment_closest_points():
    from reflex_mjx import contact as c

    def closest(p0, p1, q0, q1):
        s, t = c.segment_closest(*(jnp.asarray(x, jnp.float32) for x in (p0, p1, q0, q1)))
        return float(s), float(t)

    # crossing segments: the midpoints
    assert closest([0, -1, 0], [0, 1, 0], [-1, 0, 1], [1, 0, 1]) == pytest.approx((0.5, 0.5))
    # an end point against an interior point
    assert closest([0, 0, 0], [0, 0, 1], [2, -1, 1.5], [2, 1, 1.5]) == pytest.approx(
        (1.0, 0.5))
    # parallel segments: any pair at the minimum distance (s = 0 here)
    s, t = closest([0, 0, 0], [0, 0, 1], [0.1, 0, 0.2], [0.1, 0, 1.2])
    assert (s, t) == pytest.approx((0.0, 0.0)) or abs(s - t - 0.2) < 1e-6
    # brute force on random segments
    rng = np.random.default_rng(0)
    grid = np.linspace(0, 1, 201)
    for _ in range(20):
        p0, p1, q0, q1 = rng.normal(size=(4, 3))
        s, t = closest(p0, p1, q0, q1)
        d = np.linalg.norm((p0 + s * (p1 - p0)) - (q0 + t * (q1 - q0)))
        P = p0 + grid[:, None] * (p1 - p0)
        Q = q0 + grid[:, None] * (q1 - q0)
        best = np.min(np.linalg.norm(P[:, None] - Q[None], axis=-1))
        assert d <= best + 1e-5


def test_shank_contact_acts_at_the_closest_points():
    from reflex_mjx import contact as c

    opts = c.ContactOptions(legs="shanks", leg_distance=0.08)
    knee = jnp.array([[0.0, 0.1, 0.5], [0.05, -0.1, 0.5]])
    ankle = jnp.array([[0.0, -0.03, 0.1], [0.05, 0.03, 0.1]])  # crossed below the knees
    z = jnp.zeros((2, 3))
    f, at = c.shank_force(knee, z, ankle, z, opts)
    np.testing.assert_allclose(np.asarray(f[0] + f[1]), 0.0, atol=1e-4)
    dist = float(jnp.linalg.norm(at[0] - at[1]))
    assert float(jnp.linalg.norm(f[0])) == pytest.approx(2e4 * (0.08 - dist), rel=1e-4)
    far = ankle.at[:, 0].set(jnp.array([0.0, 0.3]))
    f2, _ = c.shank_force(knee.at[1, 0].set(0.3), z, far, z, opts)
    np.testing.assert_allclose(np.asarray(f2), 0.0)


def test_normal_factor_cap_limits_impact_damping():
    from reflex_mjx import contact as c

    cp = c.default_params(jnp.float32)
    ground = c.ground_from_slope(0.0, 0.0, jnp.float32)
    pc = jnp.zeros((2, 2, 3)).at[..., 2].set(-0.01)  # 1 cm deep
    vc = jnp.zeros((2, 2, 3)).at[..., 2].set(-0.3)  # landing at 0.3 m/s
    pv = jnp.zeros((2, 2, 2, 3)).at[..., 2].set(-0.01)
    vv = jnp.zeros((2, 2, 2, 3)).at[..., 2].set(-0.3)
    st = c.init_state(pv)
    _, out = c.forces(st, pc, vc, pv, vv, cp, ground)
    _, cap = c.forces(st, pc, vc, pv, vv, cp, ground, c.ContactOptions(normal_factor_max=3.0))
    k = float(cp.k_z) * 0.01
    np.testing.assert_allclose(np.asarray(out.normal), k * 11.0, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(cap.normal), k * 3.0, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(cap.damping), 0.0)  # no implicit part when capped


def test_normal_stiffness_scale_scales_spring_and_damping():
    from reflex_mjx import contact as c

    cp = c.default_params(jnp.float32)
    ground = c.ground_from_slope(0.0, 0.0, jnp.float32)
    pc = jnp.zeros((2, 2, 3)).at[..., 2].set(-0.01)  # 1 cm deep
    vc = jnp.zeros((2, 2, 3)).at[..., 2].set(-0.06)  # factor 1 + 0.06 / 0.03 = 3
    pv = jnp.zeros((2, 2, 2, 3)).at[..., 2].set(-0.01)
    vv = jnp.zeros((2, 2, 2, 3)).at[..., 2].set(-0.06)
    st = c.init_state(pv)
    _, ref = c.forces(st, pc, vc, pv, vv, cp, ground)
    _, one = c.forces(st, pc, vc, pv, vv, cp, ground, c.ContactOptions(normal_stiffness_scale=1.0))
    _, soft = c.forces(st, pc, vc, pv, vv, cp, ground,
                       c.ContactOptions(normal_stiffness_scale=0.6))
    np.testing.assert_array_equal(np.asarray(one.normal), np.asarray(ref.normal))
    np.testing.assert_allclose(np.asarray(ref.normal), float(cp.k_z) * 0.01 * 3.0, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(soft.normal), 0.6 * np.asarray(ref.normal), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(soft.damping), 0.6 * np.asarray(ref.damping),
                               rtol=1e-5)
    assert float(np.min(ref.damping)) > 0.0
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="normal_stiffness_scale"):
            c.forces(st, pc, vc, pv, vv, cp, ground, c.ContactOptions(normal_stiffness_scale=bad))
