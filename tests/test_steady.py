"""Heel-strike bookkeeping and the steady-gait test (spec F.2) on synthetic gaits."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import steady

DT = 0.01
STEP = 50  # one heel strike every 0.5 s, legs alternating
STANCE = 60  # each foot stays down 0.6 s (0.1 s double support), airborne 0.4 s
STRIDE = 0.65  # forward progression per step [m]
N_EDGES = 11

# edges of a left strike relative to the left heel: trunk top, left leg
# (hip, knee, ankle, heel, ball), right leg (hip, knee, ankle, heel, ball)
REL_TOP = np.array([0.25, -0.1, 1.55])
REL_IPSI = np.array([[0.3, 0.0, 0.9], [0.1, 0.0, 0.5], [0.04, 0.0, 0.08],
                     [0.0, 0.0, 0.0], [0.2, 0.0, 0.0]])
REL_CONTRA = np.array([[0.3, -0.2, 0.9], [0.45, -0.2, 0.45], [0.4, -0.2, 0.12],
                       [0.33, -0.2, 0.06], [0.5, -0.2, 0.0]])
MIRROR = np.array([1.0, -1.0, 1.0])


def _pose(k, drift=0.0):
    """World edge positions at the k-th strike (k >= 1; odd k = left strike).

    drift [m] is added to the relative knee x-positions per step (a gait
    whose posture keeps changing)."""
    leg = 0 if k % 2 == 1 else 1
    heel = np.array([k * STRIDE, 0.1 if leg == 0 else -0.1, 0.0])
    ipsi, contra = REL_IPSI.copy(), REL_CONTRA.copy()
    ipsi[1, 0] += drift * k
    contra[1, 0] += drift * k
    top = REL_TOP
    if leg == 1:  # the right strike is the mirror image of the left one
        top, ipsi, contra = top * MIRROR, ipsi * MIRROR, contra * MIRROR
    legs = np.zeros((2, 5, 3))
    legs[leg], legs[1 - leg] = heel + ipsi, heel + contra
    return heel + top, legs


def _contacts(n_steps, chatter=()):
    """(n, 2) foot contact; strike k at step k*STEP by leg (k+1) % 2, the right foot
    in stance from the start. ``chatter``: (leg, first step, n_off, n_on) bursts."""
    c = np.zeros((n_steps, 2))
    c[:STANCE, 1] = 1.0
    for k in range(1, n_steps // STEP + 1):
        leg = 0 if k % 2 == 1 else 1
        c[k * STEP: k * STEP + STANCE, leg] = 1.0
    for leg, i0, n_off, n_on in chatter:
        c[i0: i0 + n_off, leg] = 0.0
        c[i0 + n_off: i0 + n_off + n_on, leg] = 1.0
    return c


@pytest.fixture(scope="module")
def tracker():
    opts = steady.SteadyOptions()

    @jax.jit
    def upd(s, contact, top, legs, com, t):
        return steady.update(s, contact, top, legs, com, t, DT, opts)

    def run(n_steps, drift=0.0, chatter=()):
        contact = _contacts(n_steps, chatter)
        s = steady.init(jnp.asarray(contact[0], jnp.float32), N_EDGES, opts)
        hist = []
        k = 0
        for i in range(n_steps):
            if i > 0 and i % STEP == 0:
                k = i // STEP
            top, legs = _pose(max(k, 1), drift)
            com = jnp.asarray(top[:2], jnp.float32)
            s = upd(s, jnp.asarray(contact[i], jnp.float32), jnp.asarray(top, jnp.float32),
                    jnp.asarray(legs, jnp.float32), com, jnp.float32(i * DT))
            hist.append((int(s.n_strikes), int(s.streak), float(s.steady), float(s.d_last)))
        return s, hist

    return run


def test_periodic_mirrored_gait_becomes_steady_after_six_steps(tracker):
    n = 9 * STEP + 5
    s, hist = tracker(n)
    strikes = np.array([h[0] for h in hist])
    steady_flag = np.array([h[2] for h in hist])
    # a strike at every 0.5 s, none missed
    for k in range(1, 10):
        assert strikes[k * STEP] == k and strikes[k * STEP - 1] == k - 1
    # strike 1 has nothing to compare with; strikes 2..7 are 6 steady steps
    assert steady_flag[7 * STEP - 1] == 0.0
    assert steady_flag[7 * STEP] == 1.0
    assert hist[7 * STEP][1] == 6
    assert int(s.streak) == 8
    assert float(s.d_last) < 1e-3
    # the streak started at strike 1: t = 0.5 s, and its COM was recorded
    assert float(s.t_steady_start) == pytest.approx(STEP * DT)
    top1, _ = _pose(1)
    np.testing.assert_allclose(np.asarray(s.com_steady_start), top1[:2], atol=1e-5)


def test_drifting_gait_never_becomes_steady(tracker):
    drift = 0.04  # every strike the posture changes by 4 cm at each knee
    s, hist = tracker(9 * STEP + 5, drift=drift)
    assert int(s.n_strikes) == 9
    assert float(s.steady) == 0.0
    assert max(h[1] for h in hist) == 0
    # both knees moved by 4 cm between consecutive strikes (mirrored frame)
    assert float(s.d_last) == pytest.approx(2 * drift, rel=1e-3)
    assert float(s.d_min) == pytest.approx(2 * drift, rel=1e-3)


def test_contact_chatter_is_not_a_strike(tracker):
    # 30 ms after the first left strike the foot bounces off for 30 ms
    chatter = [(0, STEP + 3, 3, 10)]
    s, hist = tracker(3 * STEP + 5, chatter=chatter)
    strikes = np.array([h[0] for h in hist])
    assert strikes[STEP] == 1
    assert strikes[STEP + 20] == 1  # the re-touchdown after 30 ms is not counted
    assert int(s.n_strikes) == 3  # strikes at 0.5, 1.0, 1.5 s only


def test_initial_state():
    s = steady.init(jnp.array([0.0, 1.0]), N_EDGES, steady.SteadyOptions())
    assert s.snap.shape == (2, N_EDGES, 3)
    assert int(s.n_strikes) == 0 and float(s.steady) == 0.0
    assert float(s.d_last) == steady.SteadyOptions().d_missing


@pytest.mark.parametrize("frame, steady_expected", [("heading", 1.0), ("world", 0.0)])
def test_periodic_gait_walking_off_axis(frame, steady_expected):
    """The same periodic mirrored gait walked 3 degrees off the x axis is steady in
    the heading frame (the default) and not when mirrored about the world x axis."""
    ang = np.deg2rad(3.0)
    R = np.array([[np.cos(ang), -np.sin(ang), 0.0], [np.sin(ang), np.cos(ang), 0.0],
                  [0.0, 0.0, 1.0]])
    heading = jnp.asarray([np.cos(ang), np.sin(ang)], jnp.float32)
    opts = steady.SteadyOptions(frame=frame)
    upd = jax.jit(lambda s, c, top, legs, com, t: steady.update(
        s, c, top, legs, com, t, DT, opts, heading=heading))
    n = 9 * STEP + 5
    contact = _contacts(n)
    s = steady.init(jnp.asarray(contact[0], jnp.float32), N_EDGES, opts)
    for i in range(n):
        top, legs = _pose(max(i // STEP, 1))
        top, legs = top @ R.T, legs @ R.T
        s = upd(s, jnp.asarray(contact[i], jnp.float32), jnp.asarray(top, jnp.float32),
                jnp.asarray(legs, jnp.float32), jnp.asarray(top[:2], jnp.float32),
                jnp.float32(i * DT))
    assert int(s.n_strikes) == 9
    assert float(s.steady) == steady_expected
    if frame == "world":
        assert float(s.d_min) > opts.threshold


def test_reported_d_of_the_non_steady_branch():
    s = steady.init(jnp.array([0.0, 1.0]), N_EDGES, steady.SteadyOptions())
    s = s.replace(d_last=jnp.float32(0.01), d_min=jnp.float32(0.004),
                  streak=jnp.int32(2))
    rep = {r: float(steady.reported_d(s, steady.SteadyOptions(report=r)))
           for r in steady.REPORTS}
    assert rep["last"] == pytest.approx(0.01) and rep["min"] == pytest.approx(0.004)
    # 4 steady steps short of 6: + 4 x 3 cm
    assert rep["streak"] == pytest.approx(0.01 + 4 * 0.03)
    # a longer streak ranks better at the same last d; a full streak adds nothing
    longer = float(steady.reported_d(s.replace(streak=jnp.int32(5)),
                                     steady.SteadyOptions(report="streak")))
    full = float(steady.reported_d(s.replace(streak=jnp.int32(9)),
                                   steady.SteadyOptions(report="streak")))
    assert longer < rep["streak"] and full == pytest.approx(0.01)
    with pytest.raises(ValueError, match="steady.report"):
        steady.reported_d(s, steady.SteadyOptions(report="mean"))
