"""Joint angle conventions, soft joint limits and joint-range fall test.

This module is the one conversion point between MuJoCo joint coordinates and
the GH2010 paper angles:

=========  ===========================  ==========================  =========
joint      MuJoCo q (+ direction)       paper phi                   dphi/dq
=========  ===========================  ==========================  =========
hip_abd    abduction                    phi_HR = q (abduction +)    +1
hip_flex   flexion                      phi_h = pi - q (180 deg     -1
                                        = thigh along trunk)
knee       flexion                      phi_k = pi - q (180 = straight)  -1
ankle      dorsiflexion                 phi_a = pi/2 - q (90 = shank    -1
                                        perpendicular to the sole)
=========  ===========================  ==========================  =========

Paper torques (+ = increasing phi) map to generalized forces by the same signs.

References:
  [GEYER-CODE] Geyer 2006 Simulink model, "Joint Limits" blocks (spec D.4).
  [SONG-3D-2014] hip-roll limits -15 ... +50 deg.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from reflex_mjx import vec
from reflex_mjx.types import Array, static_field, struct

# dphi/dq per leg joint (hip_abd, hip_flex, knee, ankle)
PAPER_SIGN = np.array([1.0, -1.0, -1.0, -1.0])
PAPER_OFFSET = np.array([0.0, math.pi, math.pi, math.pi / 2])

_DEG = math.pi / 180.0


def to_paper_angles(q: Array) -> Array:
    """MuJoCo leg joint angles (..., 4) -> GH2010 angles phi (..., 4) [rad]."""
    return PAPER_OFFSET + PAPER_SIGN * q


def from_paper_angles(phi: Array) -> Array:
    """GH2010 angles phi (..., 4) -> MuJoCo leg joint angles (..., 4) [rad]."""
    return PAPER_SIGN * (phi - PAPER_OFFSET)


def to_paper_rates(qd: Array) -> Array:
    """Joint velocities (..., 4) -> dphi/dt (..., 4) [rad/s]."""
    return PAPER_SIGN * qd


def paper_torque_to_generalized(tau_phi: Array) -> Array:
    """Paper-convention torques (..., 4) -> MuJoCo generalized forces (..., 4)."""
    return PAPER_SIGN * tau_phi


@struct
class JointLimitParams:
    """Soft joint-limit constants (spec D.4), paper angles.

    Attributes:
      k: stiffness [N m/rad] (0.3 N m/deg)
      w_max: velocity scale of the damping factor [rad/s] (1 deg/s)
      lo: (4,) lower limits phi_low (-inf where none) [rad]
      hi: (4,) upper limits phi_up (+inf where none) [rad]
    """

    k: Array
    w_max: Array
    lo: Array
    hi: Array


def default_limit_params(dtype=jnp.float32) -> JointLimitParams:
    """GEYER-CODE joint stops; hip roll from SONG-3D-2014."""
    big = 1e3  # "no limit": far outside any reachable angle
    lo = [-15 * _DEG, -big, -big, 70 * _DEG]
    hi = [50 * _DEG, 230 * _DEG, 175 * _DEG, 130 * _DEG]
    a = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return JointLimitParams(k=a(0.3 / _DEG), w_max=a(1.0 * _DEG), lo=a(lo), hi=a(hi))


def limit_torque(phi: Array, phi_dot: Array, lp: JointLimitParams) -> tuple[Array, Array]:
    """Soft joint-stop torque (GH2010 convention) and its velocity coefficient.

    over-extension (phi > hi): tau = -k (phi - hi) max(0, 1 + phi_dot/w_max)
    over-flexion  (phi < lo): tau = -k (phi - lo) max(0, 1 - phi_dot/w_max)

    Args:
      phi, phi_dot: (..., 4) paper angles [rad] and rates [rad/s].
      lp: limit constants.

    Returns:
      tau: (..., 4) torque [N m], + increases phi.
      damping: (..., 4) the coefficient c >= 0 of the part of tau that is linear
        in phi_dot (tau = -k pen - c phi_dot while the factor is positive),
        so that a caller can integrate it implicitly.
    """
    over = jnp.maximum(phi - lp.hi, 0.0)
    under = jnp.minimum(phi - lp.lo, 0.0)
    tau_ext = -lp.k * over * jnp.maximum(0.0, 1.0 + phi_dot / lp.w_max)
    tau_flex = -lp.k * under * jnp.maximum(0.0, 1.0 - phi_dot / lp.w_max)
    # only where the velocity factor is positive does tau depend on phi_dot
    on_ext = (1.0 + phi_dot / lp.w_max) > 0.0
    on_flex = (1.0 - phi_dot / lp.w_max) > 0.0
    damping = lp.k * (over * on_ext - under * on_flex) / lp.w_max
    return tau_ext + tau_flex, damping


@struct
class FallOptions:
    """Fall criteria (spec D.5), paper angles [rad] and fractions.

    Attributes:
      phi_lo, phi_hi: (4,) allowed joint ranges (hip_abd, hip, knee, ankle);
        ankle [30, 170] deg, knee [40, 185], hip [10, 260] (GEYER-CODE); hip
        roll [-45, 75] deg [INFERRED].
      min_height_frac: fall when trunk COM height < this x its initial height.
      segment_clearance: fall when a knee or hip is closer than this to the
        ground [m] (non-foot segment touches the ground).
    """

    phi_lo: tuple = static_field(default=(-45 * _DEG, 10 * _DEG, 40 * _DEG, 30 * _DEG))
    phi_hi: tuple = static_field(default=(75 * _DEG, 260 * _DEG, 185 * _DEG, 170 * _DEG))
    min_height_frac: float = static_field(default=0.6)
    segment_clearance: float = static_field(default=0.0)


def joints_in_range(phi: Array, opts: FallOptions) -> Array:
    """True when every paper angle (..., 4) lies inside the allowed range."""
    lo = jnp.asarray(opts.phi_lo)
    hi = jnp.asarray(opts.phi_hi)
    return vec.all_small((phi >= lo) & (phi <= hi))
