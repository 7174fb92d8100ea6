"""Muscle metabolic energy rate, Umberger, Gerritsen & Martin (2003).

Per muscle (spec E): activation/maintenance heat h_AM, shortening/lengthening
heat h_SL and CE work w, with the 2003 choices (negative work included,
lengthening heat alpha_L = 4 alpha_ST, h_AM floored at 1 W/kg, aerobic scale
1.5). Inputs come from the Geyer MTU of :mod:`reflex_mjx.muscle`.

References:
  [UMB2003] Umberger, Gerritsen & Martin 2003, Comput Methods Biomech Biomed
  Eng 6(2):99-111 (as ported in GaitSym UGMMuscle, spec E).
"""

from __future__ import annotations

import jax.numpy as jnp

from reflex_mjx.types import Array, static_field, struct

SIGMA = 0.25e6  # specific tension [Pa]
RHO = 1059.7  # muscle density [kg/m^3]

# slow-twitch fractions (spec E.4, recommended column), MUSCLES order
F_SLOW = (0.81, 0.70, 0.54, 0.50, 0.44, 0.50, 0.50, 0.55, 0.50)


@struct
class EnergyOptions:
    """Static choices of the energy model (spec E.3 [UNRESOLVED]).

    Attributes:
      v_max_ft: fast-twitch max shortening speed [l_opt/s]; None uses each
        muscle's v_max instead of Umberger's constant 12.
      aerobic_scale: S (1.5 for aerobic conditions).
      h_am_floor: lower bound of h_AM [W/kg] (1.0 as in Umberger's Fortran).
      f_slow: (9,) slow-twitch fractions.
    """

    v_max_ft: float | None = static_field(default=12.0)
    aerobic_scale: float = static_field(default=1.5)
    h_am_floor: float = static_field(default=1.0)
    f_slow: tuple = static_field(default=F_SLOW)


def muscle_mass(f_max: Array, l_opt: Array) -> Array:
    """m = rho l_opt F_max / sigma [kg]."""
    return RHO * l_opt * f_max / SIGMA


ENERGY_PARTS = ("activation_maintenance", "shortening", "lengthening", "work")


def _terms(u, a, l_ce_norm, v_ce, f_l, f_ce, f_max, l_opt, v_max, opts):
    """Per-mass heat rates h_AM, h_SL (shortening or lengthening, by the sign of
    v_ce), the work rate w [W/kg], the CE speed [l_opt/s] and the muscle mass [kg]."""
    f_st = jnp.asarray(opts.f_slow, u.dtype)
    pct_ft = 100.0 * (1.0 - f_st)
    mass = muscle_mass(f_max, l_opt)
    v_tilde = v_ce / l_opt  # [l_opt/s]
    a_eff = jnp.where(u > a, u, 0.5 * (u + a))
    vmax_ft = v_max if opts.v_max_ft is None else opts.v_max_ft
    vmax_st = 0.05**0.3 * vmax_ft
    alpha_st = 4.0 * 25.0 / vmax_st
    alpha_ft = 153.0 / vmax_ft
    alpha_l = 4.0 * alpha_st
    h_am0 = 1.28 * pct_ft + 25.0
    longer = l_ce_norm > 1.0
    # a^0.6 as exp(0.6 log a): the CPU step is 2.6 % faster than with pow (RESULTS.md)
    a06 = jnp.exp(0.6 * jnp.log(jnp.maximum(a_eff, 1e-6)))
    h_am = jnp.where(longer, 0.4 * h_am0 + 0.6 * h_am0 * f_l, h_am0) * a06
    h_am = jnp.maximum(h_am, opts.h_am_floor)
    f_star = jnp.where(longer, f_l, 1.0)
    v_short = jnp.minimum(v_tilde, 0.0)
    h_st = jnp.minimum(-alpha_st * v_short * f_star, alpha_st * vmax_st) * a_eff**2 * (
        1.0 - pct_ft / 100.0)
    h_ft = -alpha_ft * v_short * f_star * a_eff**2 * (pct_ft / 100.0)
    h_len = alpha_l * jnp.maximum(v_tilde, 0.0) * f_star * a_eff
    h_sl = jnp.where(v_tilde <= 0.0, h_st + h_ft, h_len)
    w = -f_ce * v_ce / mass
    return h_am, h_sl, w, v_tilde, mass


def rate(u: Array, a: Array, l_ce_norm: Array, v_ce: Array, f_l: Array, f_ce: Array,
         f_max: Array, l_opt: Array, v_max: Array,
         opts: EnergyOptions = EnergyOptions()) -> Array:
    """Metabolic power of each muscle [W].

    Args:
      u: (..., 9) excitation (stimulation) [1]; a: activation [1].
      l_ce_norm: l_ce / l_opt [1]; v_ce: CE velocity [m/s] (< 0 shortening).
      f_l: isometric force-length factor [1]; f_ce: active CE force
        A F_max f_l f_v [N].
      f_max, l_opt, v_max: (9,) muscle constants [N], [m], [l_opt/s].

    Returns:
      (..., 9) metabolic power [W] (may be negative only through negative work
      exceeding heat, which the 2003 model allows).
    """
    h_am, h_sl, w, _, mass = _terms(u, a, l_ce_norm, v_ce, f_l, f_ce, f_max, l_opt,
                                    v_max, opts)
    h_total = opts.aerobic_scale * (h_am + h_sl)
    return (h_total + w) * mass


def rate_parts(u: Array, a: Array, l_ce_norm: Array, v_ce: Array, f_l: Array,
               f_ce: Array, f_max: Array, l_opt: Array, v_max: Array,
               opts: EnergyOptions = EnergyOptions()) -> Array:
    """:func:`rate` split into its :data:`ENERGY_PARTS` [W]: (..., 9, 4) =
    activation/maintenance heat, shortening heat, lengthening heat and CE work
    (the heats with the aerobic scale). Their sum is :func:`rate` up to rounding."""
    h_am, h_sl, w, v_tilde, mass = _terms(u, a, l_ce_norm, v_ce, f_l, f_ce, f_max,
                                          l_opt, v_max, opts)
    sc = opts.aerobic_scale * mass
    short = v_tilde <= 0.0
    return jnp.stack([sc * h_am, jnp.where(short, sc * h_sl, 0.0),
                      jnp.where(short, 0.0, sc * h_sl), w * mass], axis=-1)
