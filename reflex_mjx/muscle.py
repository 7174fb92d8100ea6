"""Geyer Hill-type muscle-tendon units (MTU) with compliant tendons.

CE || PE || BE in series with SE (SG2013 Fig. 1c). Per MTU the states are the
activation ``act`` and the contractile length ``l_ce``; the CE velocity follows
from the force balance each evaluation (spec A.4). All functions are unbatched
and shape-polymorphic: per-muscle arrays broadcast against ``(9,)`` parameters,
so ``(2, 9)`` arrays (both legs) work directly.

Conventions: muscle tension >= 0; v_ce > 0 is lengthening; joint torques are in
the GH2010 convention (+ increases the paper angle phi, i.e. extension) and are
turned into MuJoCo generalized forces only by :func:`reflex_mjx.joints`.

References:
  [G2003] Geyer, Seyfarth & Blickhan 2003, Proc R Soc B.
  [GH2010] Geyer & Herr 2010, IEEE TNSRE 18(3).
  [SG2013] Song & Geyer 2013, Table II.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from reflex_mjx import constants
from reflex_mjx.types import Array, static_field, struct

# spec A.7 constants [GEYER-CODE]
W = 0.56  # CE force-length width [l_opt]
C = math.log(0.05)  # f_l = 0.05 at lambda = 1 +- w
N_ECC = 1.5  # eccentric force enhancement
K_CURV = 5.0  # force-velocity curvature
ECC_FACTOR = 7.56
EPS_REF_SE = 0.04  # SE reference strain [l_slack]
TAU_ACT = 0.01  # excitation-contraction time constant [s]
ACT_MIN = 0.01  # = preA, lower bound of stimulation and activation
EPS = 1e-6

# Table II [SG2013]; order = constants.MUSCLES
_F_MAX = (4000.0, 800.0, 1500.0, 6000.0, 3000.0, 1500.0, 2000.0, 3000.0, 4500.0)
_V_MAX = (6.0, 12.0, 12.0, 12.0, 12.0, 12.0, 12.0, 12.0, 12.0)  # [l_opt/s]
_L_OPT = (0.04, 0.06, 0.05, 0.08, 0.10, 0.11, 0.11, 0.09, 0.10)
_L_SLACK = (0.26, 0.24, 0.40, 0.23, 0.31, 0.13, 0.10, 0.07, 0.18)

# Attachment geometry (spec A.6 / G.2): per muscle, per joint in the order
# (hip_abd, hip_flex, knee, ankle) of constants.LEG_JOINTS:
# (sign s, r0 [m], phi_max [deg] or None for a constant arm, phi_ref [deg], rho)
_GEOM = {
    "SOL": {3: (+1, 0.05, 110, 80, 0.5)},
    "TA": {3: (-1, 0.04, 80, 110, 0.7)},
    "GAS": {3: (+1, 0.05, 110, 80, 0.7), 2: (-1, 0.05, 140, 165, 0.7)},
    "VAS": {2: (+1, 0.06, 165, 125, 0.7)},
    "HAM": {1: (+1, 0.08, None, 155, 0.7), 2: (-1, 0.05, 180, 180, 0.7)},
    "GLU": {1: (+1, 0.10, None, 150, 0.5)},
    "HFL": {1: (-1, 0.10, None, 180, 0.5)},
    "HAB": {0: (+1, 0.06, None, 10, 0.7)},
    "HAD": {0: (-1, 0.03, None, 15, 1.0)},
}


@struct
class MuscleParams:
    """Per-muscle constants (one leg; both legs share them).

    Attributes:
      f_max: (9,) maximum isometric force [N]
      v_max: (9,) maximum shortening speed [l_opt/s]
      l_opt: (9,) optimal CE length [m]
      l_slack: (9,) tendon slack length [m]
      sign: (9, 4) +1 extensor / -1 flexor / 0 not spanned, per leg joint
      r0: (9, 4) moment arm magnitude [m]
      phi_max: (9, 4) angle of maximal moment arm [rad] (variable arms only)
      phi_ref: (9, 4) reference angle where l_mtu = l_opt + l_slack [rad]
      rho: (9, 4) pennation coefficient on the length change [1]
      variable: (9, 4) 1 for a cosine moment arm, 0 for a constant one
    """

    f_max: Array
    v_max: Array
    l_opt: Array
    l_slack: Array
    sign: Array
    r0: Array
    phi_max: Array
    phi_ref: Array
    rho: Array
    variable: Array


@struct
class MuscleOptions:
    """Static model choices of the muscle model (spec A.2, A.3, A.5).

    Attributes:
      activation: "symmetric" (GH2010, tau 10 ms) or "asymmetric" (Song: 10 ms
        activation / 40 ms deactivation).
      fv_eccentric: "geyer" (Geyer-code inverse, default) or "song" (SONG-PY
        "Geyer2010" variant) eccentric branch.
      v_norm_clip: (lo, hi) clip of the normalized CE velocity [l_opt v_max].
    """

    activation: str = static_field(default="symmetric")
    fv_eccentric: str = static_field(default="geyer")
    v_norm_clip: tuple = static_field(default=(-1.0, 1.5))


@struct
class MuscleState:
    """Muscle states of both legs.

    Attributes:
      act: (2, 9) activation [1]
      l_ce: (2, 9) contractile element length [m]
    """

    act: Array
    l_ce: Array


def default_params(dtype=jnp.float32) -> MuscleParams:
    """Table II values of SG2013 as a :class:`MuscleParams`."""
    shape = (constants.N_MUSCLES_PER_LEG, constants.N_LEG_JOINTS)
    sign, r0, pmax, pref, rho, var = (np.zeros(shape) for _ in range(6))
    for i, name in enumerate(constants.MUSCLES):
        for j, (s, r, phimax, phiref, rh) in _GEOM[name].items():
            sign[i, j], r0[i, j], rho[i, j] = s, r, rh
            pref[i, j] = math.radians(phiref)
            if phimax is not None:
                var[i, j] = 1.0
                pmax[i, j] = math.radians(phimax)
    a = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return MuscleParams(
        f_max=a(_F_MAX), v_max=a(_V_MAX), l_opt=a(_L_OPT), l_slack=a(_L_SLACK),
        sign=a(sign), r0=a(r0), phi_max=a(pmax), phi_ref=a(pref), rho=a(rho),
        variable=a(var),
    )


# --------------------------------------------------------------------------
# Element force laws (spec A.3), normalized to F_max.
# --------------------------------------------------------------------------
def force_length(l_ce_norm: Array) -> Array:
    """CE force-length f_l = exp(c |(lambda - 1)/w|^3); f_l(1) = 1."""
    return jnp.exp(C * jnp.abs((l_ce_norm - 1.0) / W) ** 3)


def parallel_force(l_ce_norm: Array) -> Array:
    """PE force ((lambda - 1)/w)^2 for lambda > 1, else 0."""
    return jnp.where(l_ce_norm > 1.0, ((l_ce_norm - 1.0) / W) ** 2, 0.0)


def buffer_force(l_ce_norm: Array) -> Array:
    """BE (compressive) force ((lambda - (1 - w))/(w/2))^2 for lambda < 1 - w."""
    x = jnp.minimum(l_ce_norm - (1.0 - W), 0.0)
    return (x / (0.5 * W)) ** 2


def tendon_force(l_se: Array, l_slack: Array) -> Array:
    """SE force (eps/eps_ref)^2 for l_se > l_slack, else 0 (normalized)."""
    eps = jnp.maximum(l_se - l_slack, 0.0) / l_slack
    return (eps / EPS_REF_SE) ** 2


def force_velocity(v_norm: Array) -> Array:
    """CE force-velocity f_v(v'), v' = v_ce/(l_opt v_max) > 0 lengthening.

    f_v(-1) = 0, f_v(0) = 1, f_v(1) = N (spec A.3, Geyer-code form).
    """
    vc = jnp.minimum(v_norm, 0.0)  # double-where: keep each branch finite
    ve = jnp.clip(v_norm, 0.0, 1.0)
    conc = (1.0 + vc) / (1.0 - K_CURV * vc)
    ecc = N_ECC + (N_ECC - 1.0) * (ve - 1.0) / (ECC_FACTOR * K_CURV * ve + 1.0)
    ext = N_ECC + 100.0 * (jnp.maximum(v_norm, 1.0) - 1.0)
    return jnp.where(v_norm <= 0.0, conc, jnp.where(v_norm <= 1.0, ecc, ext))


def inverse_force_velocity(fv: Array, eccentric: str = "geyer") -> Array:
    """v' = f_v^{-1}(fv), the explicit inverse of :func:`force_velocity` (A.4)."""
    fc = jnp.minimum(fv, 1.0)
    fe = jnp.clip(fv, 1.0, N_ECC)
    conc = (fc - 1.0) / (1.0 + K_CURV * fc)
    if eccentric == "geyer":
        t = (fe - N_ECC) / (N_ECC - 1.0)
        ecc = (1.0 + t) / (1.0 - ECC_FACTOR * K_CURV * t)
    elif eccentric == "song":
        t = (fe - N_ECC) / (fe - N_ECC + 1.0)
        ecc = (t + 1.0) / (1.0 - ECC_FACTOR * K_CURV * t)
    else:
        raise ValueError(f"unknown fv_eccentric option {eccentric!r}")
    ext = 1.0 + 0.01 * (jnp.maximum(fv, N_ECC) - N_ECC)
    return jnp.where(fv <= 1.0, conc, jnp.where(fv <= N_ECC, ecc, ext))


# --------------------------------------------------------------------------
# Geometry (spec A.6)
# --------------------------------------------------------------------------
def mtu_length_and_arms(phi: Array, mp: MuscleParams) -> tuple[Array, Array]:
    """MTU lengths and signed moment arms from paper joint angles.

    Args:
      phi: (..., 4) GH2010 joint angles (hip_abd, hip, knee, ankle) [rad]
      mp: muscle parameters.

    Returns:
      l_mtu: (..., 9) MTU lengths [m]
      arm: (..., 9, 4) signed moment arms s*r(phi) [m]: the paper-convention
        joint torque per newton of tension.
    """
    ph = phi[..., None, :]  # (..., 1, 4)
    var = mp.variable
    # constant: r0 (phi - phi_ref); variable: r0 [sin(phi - phi_max) - sin(phi_ref - phi_max)]
    d_const = mp.r0 * (ph - mp.phi_ref)
    d_var = mp.r0 * (jnp.sin(ph - mp.phi_max) - jnp.sin(mp.phi_ref - mp.phi_max))
    delta = jnp.where(var > 0, d_var, d_const)
    r = jnp.where(var > 0, mp.r0 * jnp.cos(ph - mp.phi_max), mp.r0)
    l_mtu = mp.l_opt + mp.l_slack - jnp.sum(mp.sign * mp.rho * delta, axis=-1)
    return l_mtu, mp.sign * r


def equilibrium_l_ce(l_mtu: Array, mp: MuscleParams) -> Array:
    """Initial CE length with the tendon exactly slack (spec A.5)."""
    return l_mtu - mp.l_slack


@struct
class MtuOutput:
    """Per-muscle outputs of :func:`mtu_state_derivative` (shapes as act).

    Attributes:
      force: MTU (= SE) tension [N]
      v_ce: CE velocity [m/s], > 0 lengthening
      f_l: CE force-length factor [1]
      f_v: CE force-velocity factor [1]
      l_ce_norm: l_ce / l_opt [1]
    """

    force: Array
    v_ce: Array
    f_l: Array
    f_v: Array
    l_ce_norm: Array


def mtu_state_derivative(act: Array, l_ce: Array, l_mtu: Array, mp: MuscleParams,
                         opts: MuscleOptions = MuscleOptions()) -> MtuOutput:
    """Force balance F_SE = F_max[(A f_l + f_PE) f_v - f_BE] solved for v_ce (A.4)."""
    lam = l_ce / mp.l_opt
    f_se = tendon_force(l_mtu - l_ce, mp.l_slack)
    f_l = force_length(lam)
    f_pe = parallel_force(lam)
    f_be = buffer_force(lam)
    fv = (f_se + f_be) / jnp.maximum(act * f_l + f_pe, EPS)
    v_norm = inverse_force_velocity(fv, opts.fv_eccentric)
    v_norm = jnp.clip(v_norm, *opts.v_norm_clip)
    return MtuOutput(
        force=mp.f_max * f_se,
        v_ce=v_norm * mp.v_max * mp.l_opt,
        f_l=f_l,
        f_v=fv,
        l_ce_norm=lam,
    )


def activation_rate(act: Array, stim: Array, opts: MuscleOptions = MuscleOptions()) -> Array:
    """dA/dt = (S - A)/tau (GH2010 symmetric) or Song's asymmetric variant."""
    if opts.activation == "symmetric":
        tau = TAU_ACT
    elif opts.activation == "asymmetric":
        tau = jnp.where(stim > act, 0.01, 0.04)
    else:
        raise ValueError(f"unknown activation option {opts.activation!r}")
    return (stim - act) / tau


def step(state: MuscleState, stim: Array, l_mtu: Array, mp: MuscleParams, dt: float,
         opts: MuscleOptions = MuscleOptions()) -> tuple[MuscleState, MtuOutput]:
    """Explicit-Euler update of (act, l_ce); outputs are those of the old state.

    Args:
      state: activations and CE lengths, (2, 9) each.
      stim: (2, 9) stimulation in [0.01, 1].
      l_mtu: (2, 9) current MTU lengths [m].
      mp: muscle parameters.
      dt: time step [s].

    Returns:
      (new state, outputs at the start of the step).
    """
    out = mtu_state_derivative(state.act, state.l_ce, l_mtu, mp, opts)
    act = state.act + dt * activation_rate(state.act, stim, opts)
    act = jnp.clip(act, ACT_MIN, 1.0)
    l_ce = state.l_ce + dt * out.v_ce
    return MuscleState(act=act, l_ce=l_ce), out


def paper_joint_torques(force: Array, arm: Array) -> Array:
    """Sum of muscle torques per joint, GH2010 sign (+ = extension / abduction).

    Args:
      force: (..., 9) tensions [N]; arm: (..., 9, 4) signed moment arms [m].

    Returns:
      (..., 4) torques [N m].
    """
    return jnp.sum(force[..., :, None] * arm, axis=-2)


def with_updates(mp: MuscleParams, **kw) -> MuscleParams:
    """Copy of ``mp`` with fields replaced (e.g. for sensitivity studies)."""
    return dataclasses.replace(mp, **kw)


N_BISECT = 20  # bisection steps of the backward-Euler CE update (bracket / 2^20)


def ce_residual(l: Array, act: Array, l_ce: Array, l_mtu: Array, mp: MuscleParams,
                mopts: MuscleOptions, dt: float) -> Array:
    """Backward-Euler residual of the CE length, l - l_ce - dt v_ce(act, l, l_mtu) [m]:
    zero at the update :func:`ce_backward_euler` returns."""
    return l - l_ce - dt * mtu_state_derivative(act, l, l_mtu, mp, mopts).v_ce


def ce_bracket(l_ce: Array, mp: MuscleParams, mopts: MuscleOptions, dt: float
               ) -> tuple[Array, Array]:
    """The CE lengths a step of dt reaches at the low and the high v clip [m]: the
    bracket of :func:`ce_residual`'s root (residual <= 0 at the first, >= 0 at the
    second unless v_ce sits at that clip)."""
    lo, hi = mopts.v_norm_clip
    return l_ce + dt * lo * mp.v_max * mp.l_opt, l_ce + dt * hi * mp.v_max * mp.l_opt


def ce_backward_euler(act: Array, l_ce: Array, l_mtu: Array, mp: MuscleParams,
                       mopts: MuscleOptions, dt: float) -> Array:
    """Backward-Euler CE length: l' solving l' = l_ce + dt v_ce(act, l', l_mtu),
    elementwise (2, 9) [m] (the gradient studies' stiff-stable update; the
    simulator's step is explicit, :func:`step`).

    The root of :func:`ce_residual` is bracketed by the v clip (:func:`ce_bracket`)
    and found by bisection without gradient; one Newton step on the differentiable
    residual then gives the implicit-function derivative
    dl'/dtheta = -(dg/dtheta) / (1 - dt dv/dl') (denominator floored at 0.5).
    """
    def resid(l, act, l_ce, l_mtu, mp):
        return ce_residual(l, act, l_ce, l_mtu, mp, mopts, dt)

    c = jax.lax.stop_gradient((act, l_ce, l_mtu, mp))
    a, b = ce_bracket(c[1], c[3], mopts, dt)  # resid <= 0 at a, >= 0 at b

    def bisect(_, ab):
        a, b = ab
        m = 0.5 * (a + b)
        neg = resid(m, *c) < 0.0
        return jnp.where(neg, m, a), jnp.where(neg, b, m)

    a, b = jax.lax.fori_loop(0, N_BISECT, bisect, (a, b))
    l0 = 0.5 * (a + b)
    r, dr = jax.jvp(lambda l: resid(l, act, l_ce, l_mtu, mp), (l0,), (jnp.ones_like(l0),))
    return l0 - r / jnp.maximum(dr, 0.5)
