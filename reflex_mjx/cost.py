"""The optimization cost of SG2013 eq. (6); lower is better.

    J = 2 c_L - t_walk                    if the model falls
        c_L + d_steady                    if it walks but not steadily
        c_1 |v_avg - v_tgt| + c_2 C_E     if it walks steadily

with C_E = E_M / (m d) the muscle energy per body mass and distance.
A non-finite result is replaced by the worst fall cost 2 c_L (NaN never wins).
"""

from __future__ import annotations

import jax.numpy as jnp

from reflex_mjx.types import Array, static_field, struct


@struct
class CostConfig:
    """Weights and target of eq. (6) [SG2013].

    Attributes:
      c1: speed-error weight [s/m] (10); c2: energy weight [1] (1);
      c_l: branch offset (100); v_target: (vx, vy) target speed [m/s].
      min_distance: lower bound of d in C_E [m] (avoids division by ~0).
      fall_measure: "time" (SG2013: J = 2 c_L - t_walk) or "progress" (search
        shaping: t_walk is replaced by the time needed to cover the forward
        progress at the target speed, clipped to [0, t_walk], so that standing
        still or walking backwards before a fall earns nothing).
    """

    c1: float = static_field(default=10.0)
    c2: float = static_field(default=1.0)
    c_l: float = static_field(default=100.0)
    v_target: tuple = static_field(default=(1.3, 0.0))
    min_distance: float = static_field(default=0.1)
    fall_measure: str = static_field(default="time")


def cost_of_transport(energy: Array, mass: float, distance: Array,
                      cfg: CostConfig = CostConfig()) -> Array:
    """C_E = E_M / (m d) [J/(kg m)]."""
    return energy / (mass * jnp.maximum(distance, cfg.min_distance))


def total(fell: Array, t_walk: Array, steady: Array, d_steady: Array, v_avg: Array,
          energy: Array, distance: Array, mass: float, cfg: CostConfig = CostConfig(),
          displacement: Array | None = None) -> tuple[Array, dict]:
    """Eq. (6) from rollout summaries.

    Args:
      fell: bool, the model fell; t_walk: time walked before the fall [s].
      steady: bool, steady walking reached; d_steady: reported d_steady [m].
      v_avg: (2,) mean horizontal velocity over the steady steps [m/s].
      energy: E_M [J]; distance: horizontal COM distance [m]; mass: [kg].
      displacement: (2,) horizontal COM displacement [m] (needed for
        ``fall_measure="progress"``).

    Returns:
      (J, terms) with the branch values in ``terms``.
    """
    c_e = cost_of_transport(energy, mass, distance, cfg)
    dv2 = jnp.sum((v_avg - jnp.asarray(cfg.v_target, v_avg.dtype)) ** 2)
    nz = dv2 != 0.0  # zero-safe sqrt (finite gradient at v_avg = v_target; NaN stays NaN)
    v_err = jnp.where(nz, jnp.sqrt(jnp.where(nz, dv2, 1.0)), 0.0)
    if cfg.fall_measure == "time":
        walked = t_walk
    elif cfg.fall_measure == "progress":
        vt = jnp.asarray(cfg.v_target, v_avg.dtype)
        speed_t = jnp.sqrt(jnp.sum(vt**2))
        progress = jnp.sum(displacement * vt) / jnp.maximum(speed_t, 1e-6) ** 2
        walked = jnp.clip(progress, 0.0, t_walk)
    else:
        raise ValueError(f"unknown fall_measure {cfg.fall_measure!r}")
    j_fall = 2.0 * cfg.c_l - walked
    j_unsteady = cfg.c_l + d_steady
    j_steady = cfg.c1 * v_err + cfg.c2 * c_e
    j = jnp.where(fell, j_fall, jnp.where(steady, j_steady, j_unsteady))
    j = jnp.where(jnp.isfinite(j), j, 2.0 * cfg.c_l)
    return j, {"cot": c_e, "v_err": v_err}
