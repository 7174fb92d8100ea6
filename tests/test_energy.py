"""Umberger, Gerritsen & Martin (2003) muscle energy rate (spec E)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import constants, energy

MI = constants.MUSCLE_INDEX
F_ST = np.array([0.81, 0.70, 0.54, 0.50, 0.44, 0.50, 0.50, 0.55, 0.50])
H_AM0 = 1.28 * 100.0 * (1.0 - F_ST) + 25.0


def _rate(muscle_params, u, a, lam, v_ce, f_l, f_ce, opts=energy.EnergyOptions()):
    mp = muscle_params
    full = lambda x: jnp.broadcast_to(jnp.asarray(x, jnp.float32), (9,))  # noqa: E731
    out = energy.rate(full(u), full(a), full(lam), full(v_ce), full(f_l), full(f_ce),
                      mp.f_max, mp.l_opt, mp.v_max, opts)
    return np.asarray(out, np.float64)


def _mass(mp):
    return np.asarray(energy.muscle_mass(mp.f_max, mp.l_opt), np.float64)


def test_muscle_masses_match_spec_e2(muscle_params):
    expected = [0.678, 0.203, 0.318, 2.035, 1.272, 0.699, 0.933, 1.144, 1.907]
    np.testing.assert_allclose(_mass(muscle_params), expected, atol=1e-3)


def test_isometric_full_activation_hand_value(muscle_params):
    """a = u = 1, lambda = 1, v = 0: h_AM = h_AM0, no shortening heat, no work,
    E_dot = 1.5 h_AM0 m."""
    mp = muscle_params
    f_ce = np.asarray(mp.f_max, np.float64)  # A F_max f_l f_v with all factors 1
    rate = _rate(mp, 1.0, 1.0, 1.0, 0.0, 1.0, f_ce)
    np.testing.assert_allclose(rate, 1.5 * H_AM0 * _mass(mp), rtol=1e-5)
    # SOL: %FT = 19 -> h_AM0 = 49.32 W/kg
    assert rate[MI["SOL"]] == pytest.approx(1.5 * 49.32 * 0.67821, rel=1e-3)


def test_activation_heat_floor_at_tiny_activation(muscle_params):
    rate = _rate(muscle_params, 1e-5, 1e-5, 1.0, 0.0, 1.0, 0.0)
    np.testing.assert_allclose(rate, 1.5 * 1.0 * _mass(muscle_params), rtol=1e-5)


def test_effective_activation_and_long_fibres(muscle_params):
    mp = muscle_params
    m = _mass(mp)
    # u > a: A_eff = u ; u < a: A_eff = (u + a) / 2
    r_up = _rate(mp, 0.5, 0.2, 1.0, 0.0, 1.0, 0.0)
    np.testing.assert_allclose(r_up, 1.5 * H_AM0 * 0.5**0.6 * m, rtol=1e-5)
    r_dn = _rate(mp, 0.2, 0.6, 1.0, 0.0, 1.0, 0.0)
    np.testing.assert_allclose(r_dn, 1.5 * H_AM0 * 0.4**0.6 * m, rtol=1e-5)
    # lambda > 1: h_AM = (0.4 + 0.6 F_iso) h_AM0 A^0.6
    r_long = _rate(mp, 1.0, 1.0, 1.3, 0.0, 0.5, 0.0)
    np.testing.assert_allclose(r_long, 1.5 * (0.4 + 0.3) * H_AM0 * m, rtol=1e-5)


def _shortening_heat(v_tilde, a_eff, f_star, v_max_ft=12.0):
    """Spec E.3 in plain numpy, per kg, shortening (v_tilde <= 0)."""
    pct_ft = 100.0 * (1.0 - F_ST)
    v_st = 0.05**0.3 * v_max_ft
    a_st, a_ft = 100.0 / v_st, 153.0 / v_max_ft
    h_st = np.minimum(-a_st * v_tilde * f_star, a_st * v_st) * a_eff**2 * (1 - pct_ft / 100)
    h_ft = -a_ft * v_tilde * f_star * a_eff**2 * (pct_ft / 100)
    return h_st + h_ft


@pytest.mark.parametrize("v_tilde", [-0.5, -2.0, -8.0])
def test_shortening_heat(muscle_params, v_tilde):
    mp = muscle_params
    m = _mass(mp)
    v_ce = v_tilde * np.asarray(mp.l_opt, np.float64)
    base = _rate(mp, 1.0, 1.0, 1.0, 0.0, 1.0, 0.0)
    # no CE force -> no work term: the difference is 1.5 h_SL m
    short = _rate(mp, 1.0, 1.0, 1.0, v_ce, 1.0, 0.0)
    h_sl = _shortening_heat(v_tilde, 1.0, 1.0)
    assert np.all(h_sl > 0)
    np.testing.assert_allclose(short - base, 1.5 * h_sl * m, rtol=1e-4)
    # SOL at -2 l_opt/s by hand: h_ST = 100/4.885 * 2 * 0.81, h_FT = 12.75 * 2 * 0.19
    if v_tilde == -2.0:
        h_sol = 100.0 / (0.05**0.3 * 12.0) * 2.0 * 0.81 + 153.0 / 12.0 * 2.0 * 0.19
        assert (short - base)[MI["SOL"]] == pytest.approx(1.5 * h_sol * m[MI["SOL"]], rel=1e-4)


def test_shortening_heat_of_slow_fibres_saturates(muscle_params):
    mp = muscle_params
    lopt = np.asarray(mp.l_opt, np.float64)
    base = _rate(mp, 1.0, 1.0, 1.0, 0.0, 1.0, 0.0)
    fast = [_rate(mp, 1.0, 1.0, 1.0, v * lopt, 1.0, 0.0) - base for v in (-6.0, -8.0)]
    # beyond v_max,ST = 4.885 l_opt/s only the fast-twitch part keeps growing
    ft = 153.0 / 12.0 * 2.0 * (1.0 - F_ST) * 1.5 * _mass(mp)
    np.testing.assert_allclose(fast[1] - fast[0], ft, rtol=1e-4)


def test_lengthening_heat_and_negative_work(muscle_params):
    mp = muscle_params
    m = _mass(mp)
    lopt = np.asarray(mp.l_opt, np.float64)
    v_tilde = 1.5
    base = _rate(mp, 0.6, 0.6, 1.0, 0.0, 1.0, 0.0)
    lengthening = _rate(mp, 0.6, 0.6, 1.0, v_tilde * lopt, 1.0, 0.0)
    alpha_l = 4.0 * 100.0 / (0.05**0.3 * 12.0)
    np.testing.assert_allclose(lengthening - base, 1.5 * alpha_l * v_tilde * 0.6 * m, rtol=1e-4)
    # work rate -F_CE v_CE: negative while lengthening under load (2003 model keeps it)
    f_ce = 500.0
    with_work = _rate(mp, 0.6, 0.6, 1.0, v_tilde * lopt, 1.0, f_ce)
    np.testing.assert_allclose(with_work - lengthening, -f_ce * v_tilde * lopt, rtol=1e-4)


def test_positive_work_while_shortening(muscle_params):
    mp = muscle_params
    lopt = np.asarray(mp.l_opt, np.float64)
    no_force = _rate(mp, 1.0, 1.0, 1.0, -1.0 * lopt, 1.0, 0.0)
    loaded = _rate(mp, 1.0, 1.0, 1.0, -1.0 * lopt, 1.0, 100.0)
    np.testing.assert_allclose(loaded - no_force, 100.0 * lopt, rtol=1e-4)


def test_per_muscle_v_max_option(muscle_params):
    mp = muscle_params
    lopt = np.asarray(mp.l_opt, np.float64)
    opts = energy.EnergyOptions(v_max_ft=None)
    base = _rate(mp, 1.0, 1.0, 1.0, 0.0, 1.0, 0.0, opts)
    short = _rate(mp, 1.0, 1.0, 1.0, -0.5 * lopt, 1.0, 0.0, opts)
    vmax = np.asarray(mp.v_max, np.float64)
    expected = np.array([_shortening_heat(-0.5, 1.0, 1.0, v)[i] for i, v in enumerate(vmax)])
    np.testing.assert_allclose(short - base, 1.5 * expected * _mass(mp), rtol=1e-4)
