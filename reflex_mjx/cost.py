"""The optimization cost of SG2013 eq. (6); lower is better.

    J = 2 c_L - t_walk                    if the model falls
        c_L + d_steady                    if it walks but not steadily
        c_1 |v_avg - v_tgt| + c_2 C_E     if it walks steadily

with C_E = E_M / (m d) the muscle energy per body mass and distance.
A non-finite result is replaced by the worst fall cost 2 c_L (NaN never wins).

Search shaping (not in SG2013; all weights 0 by default, i.e. the paper's cost):
gait measures in the manner of SCONE's, each the time average over the walked
time of a per-step rate (:func:`shaping_rates`), weighted and added to the
steady and the non-steady branches (``shaping_branches="walking"``) or to the
steady branch alone (``"steady"``: the search first finds steady walking as with
eq. (6), then shapes it), capped at ``shaping_cap`` so that the branch order of
eq. (6) is kept:

    grf:   sum over feet of max(0, F_z / (m g) - grf_max_bw)              [BW]
    stop:  sum over joints of the joint-stop torque magnitude |tau_lim|   [N m]
    width: max(0, min_width - lateral ankle gap in the heading frame)     [m]
           (+ max(0, gap - max_width) where max_width > 0: steps not wider than
           about max_width, the gap being widest at double support)
    trunk: trunk roll and pitch rates squared                         [rad^2/s^2]
    ankle: sum over swing legs (foot unloaded) of max(0, ankle dorsiflexion
           - ankle_swing_max)                                              [rad]
    vgrf:  sum over loaded feet of (F_z / (m g) - h(tau))^2, tau = time since
           the foot's touchdown / vgrf_stance_s and h the human stance vGRF
           (Fukuchi 2018 mean at 1.2 m/s, a sine series on 0 <= tau <= 1, 0
           after; :func:`human_vgrf`): tracking the human curve  [BW^2]; with
           ``vgrf_late_gain`` g != 1 the squared error of tau >= vgrf_late_from
           counts g times (a search that must fix the push-off hump first)
    knee:  sum over loaded legs of max(0, knee flexion - knee_stance_max)  [rad]
           (a stance leg that crouches: the double-hump gaits of the
           yielding-soleus family walk on a knee bent 15-33 deg)

Cadence band (not in SG2013; ``w_cadence`` 0 by default): the steady branch adds

    w_cadence * (max(0, cadence - cadence_max) + max(0, cadence_min - cadence))

with cadence = 60 n_strikes / t_walk [steps/min], the heel strikes of both legs over the
whole walk (start included). It is computed from the rollout's summary, not in the step,
so the step kernels are the same with it. A search that makes a gait faster tends to do
it by stepping faster (the issue-21 band is 100-120 steps/min); the term asks for longer
steps instead.

The ankle term targets a cause found in the searched gaits: a swing ankle held
about 20 deg dorsiflexed lands the foot heel-first at 15 deg, and the forefoot then
slaps down at about 10 % of stance (human: about 0 deg at heel strike). The
vgrf term shapes the whole stance force toward the human curve, which the
GRF ceiling alone did not (a forefoot slap and no push-off hump stay under it).
"""

from __future__ import annotations

import functools
import math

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
      v_schedule: a schedule of the target forward speed, ((t_0, v_0), (t_1, v_1),
        ...) [s, m/s] with increasing t_k: v_k from t_k on. () (default) keeps the
        constant ``v_target``. With a schedule, the speed error of the steady
        branch is the mean over its segments of |mean forward COM speed in the
        segment - v_k| (:func:`schedule_error`; a segment ends at the next t_k or
        at the end of the walk), in place of |v_avg - v_target|.
      w_grf, w_stop, w_width, w_trunk, w_ankle, w_vgrf, w_knee: search-shaping
        weights (0: the paper's cost); grf_max_bw [BW], min_width [m], max_width [m]
        (0: no upper bound, the default), ankle_swing_max [rad], knee_stance_max [rad]
        and vgrf_stance_s (the stance time the human vGRF curve is stretched over
        [s]; 0.66 s, human stance at about 1.3 m/s) set their terms (module doc).
      vgrf_late_gain, vgrf_late_from: the vgrf term's weight on the late stance,
        tau >= vgrf_late_from (1: the whole stance alike, the default; 0.5: from
        mid-stance, where the human push-off hump lies at tau = 0.75).
      shaping_cap, shaping_branches: the cap of the shaping sum and the branches
        it is added to (module doc).
      w_cadence [min/step], cadence_min, cadence_max [steps/min]: the cadence band
        term of the steady branch (module doc; 0: off).
    """

    c1: float = static_field(default=10.0)
    c2: float = static_field(default=1.0)
    c_l: float = static_field(default=100.0)
    v_target: tuple = static_field(default=(1.3, 0.0))
    min_distance: float = static_field(default=0.1)
    fall_measure: str = static_field(default="time")
    w_grf: float = static_field(default=0.0)
    grf_max_bw: float = static_field(default=1.3)
    w_stop: float = static_field(default=0.0)
    w_width: float = static_field(default=0.0)
    min_width: float = static_field(default=0.05)
    max_width: float = static_field(default=0.0)  # [m] 0: off
    w_trunk: float = static_field(default=0.0)
    w_ankle: float = static_field(default=0.0)
    ankle_swing_max: float = static_field(default=0.0873)  # [rad] 5 deg
    w_vgrf: float = static_field(default=0.0)
    vgrf_stance_s: float = static_field(default=0.66)  # [s]
    vgrf_late_gain: float = static_field(default=1.0)
    vgrf_late_from: float = static_field(default=0.5)
    w_knee: float = static_field(default=0.0)
    knee_stance_max: float = static_field(default=0.2618)  # [rad] 15 deg
    shaping_cap: float = static_field(default=50.0)
    shaping_branches: str = static_field(default="walking")
    v_schedule: tuple = static_field(default=())
    w_cadence: float = static_field(default=0.0)
    cadence_min: float = static_field(default=100.0)
    cadence_max: float = static_field(default=120.0)


def cadence_penalty(n_strikes: Array, t_walk: Array, cfg: CostConfig = CostConfig()
                    ) -> tuple[Array, Array]:
    """(penalty, cadence [steps/min]) of the cadence band term (module doc)."""
    if not (cfg.w_cadence >= 0.0 and 0.0 <= cfg.cadence_min <= cfg.cadence_max):
        raise ValueError("cost.w_cadence must be >= 0 and 0 <= cost.cadence_min <= "
                         f"cost.cadence_max, got {cfg.w_cadence}, {cfg.cadence_min}, "
                         f"{cfg.cadence_max}")
    cad = 60.0 * n_strikes / jnp.maximum(t_walk, 1e-3)
    out = (jnp.maximum(cad - cfg.cadence_max, 0.0)
           + jnp.maximum(cfg.cadence_min - cad, 0.0))
    return cfg.w_cadence * out, cad


def check_schedule(schedule) -> tuple:
    """A validated v_tgt schedule as a tuple of (t [s], v [m/s]) pairs."""
    out = tuple((float(t), float(v)) for t, v in schedule)
    ts = [t for t, _ in out]
    if any(not math.isfinite(x) for pair in out for x in pair):
        raise ValueError("v_tgt schedule entries must be finite numbers")
    if out and (ts[0] < 0 or any(b <= a for a, b in zip(ts, ts[1:]))):
        raise ValueError(f"v_tgt schedule times must be >= 0 and increase, got {ts}")
    return out


def schedule_error(marks: Array, x_end: Array, t_end: Array, schedule: tuple) -> Array:
    """Mean over the schedule's segments of |segment speed - target| [m/s].

    Args:
      marks: (K,) forward COM position at each t_k [m] (the state's record).
      x_end, t_end: forward COM position [m] and time [s] at the end of the walk.
      schedule: ((t_k, v_k), ...).
    """
    errs = []
    for k, (t0, v) in enumerate(schedule):
        t1, x1 = ((schedule[k + 1][0], marks[k + 1]) if k + 1 < len(schedule)
                  else (t_end, x_end))
        span = jnp.maximum(t1 - t0, 1e-3)
        errs.append(jnp.abs((x1 - marks[k]) / span - v))
    return sum(errs) / len(errs)


SHAPING_TERMS = ("grf", "stop", "width", "trunk", "ankle", "vgrf", "knee")
VGRF_SINE_TERMS = 10  # sine series of the human stance vGRF


@functools.lru_cache(maxsize=4)
def human_vgrf_coefficients(n_terms: int = VGRF_SINE_TERMS) -> tuple:
    """Least-squares b_k of h(tau) = sum_k b_k sin(k pi tau), k = 1..n_terms, fitted
    to the human stance vGRF [BW] (:func:`reflex_mjx.human.stance_grf`, 0..100 %
    stance as tau = 0..1). A sine series is 0 at touchdown and toe-off, as the
    curve is, and needs no table lookup in the step."""
    import numpy as np

    from reflex_mjx import human

    g = human.stance_grf(201)
    tau = g["pct"] / 100.0
    basis = np.sin(np.pi * np.arange(1, n_terms + 1)[None, :] * tau[:, None])
    b, *_ = np.linalg.lstsq(basis, g["fz"], rcond=None)
    return tuple(float(x) for x in b)


def human_vgrf(tau: Array, n_terms: int = VGRF_SINE_TERMS) -> Array:
    """The human stance vGRF [BW] at stance fraction ``tau`` (0 outside 0..1)."""
    b = human_vgrf_coefficients(n_terms)
    t = jnp.clip(tau, 0.0, 1.0)
    h = sum(bk * jnp.sin((k + 1) * math.pi * t) for k, bk in enumerate(b))
    return jnp.where(tau < 1.0, h, 0.0)


def shaping_rates(fz: Array, stop_torque: Array, ankle_gap: Array, trunk_rates: Array,
                  body_weight: float, cfg: CostConfig = CostConfig(),
                  dorsiflexion: Array | None = None, swing: Array | None = None,
                  stance_time: Array | None = None, knee_flexion: Array | None = None
                  ) -> Array:
    """Per-step rates of the search-shaping measures, in :data:`SHAPING_TERMS` order.

    Args:
      fz: (2,) vertical GRF per foot [N].
      stop_torque: (...,) joint-stop torque magnitudes [N m] (summed).
      ankle_gap: () lateral distance of the left ankle from the right one in the
        heading frame, + when the left ankle is to the left [m].
      trunk_rates: (2,) trunk pitch and roll rates [rad/s].
      body_weight: m g [N].
      dorsiflexion: (2,) ankle dorsiflexion per leg [rad] (+ dorsiflexed; the
        MuJoCo ankle hinge angle); swing: (2,) 1 where the leg's foot is unloaded.
        Either None: the ankle rate is 0.
      stance_time: (2,) time since each foot's touchdown [s] (with ``swing``); None:
        the vgrf rate is 0.
      knee_flexion: (2,) knee flexion per leg [rad] (+ flexed; the MuJoCo knee hinge
        angle), with ``swing``; None: the knee rate is 0.

    Returns:
      (7,) rates (the cost averages them over the walked time).
    """
    grf = jnp.sum(jnp.maximum(fz / body_weight - cfg.grf_max_bw, 0.0))
    stop = jnp.sum(stop_torque)
    width = jnp.maximum(cfg.min_width - ankle_gap, 0.0)
    if cfg.max_width != 0.0:  # a Python branch: the default step is unchanged
        if not cfg.max_width > cfg.min_width:
            raise ValueError("cost.max_width must be 0 (off) or above cost.min_width, "
                             f"got {cfg.max_width} (min_width {cfg.min_width})")
        width = width + jnp.maximum(ankle_gap - cfg.max_width, 0.0)
    trunk = jnp.sum(trunk_rates**2)
    if dorsiflexion is None or swing is None:
        ankle = jnp.zeros_like(trunk)
    else:
        ankle = jnp.sum(swing * jnp.maximum(dorsiflexion - cfg.ankle_swing_max, 0.0))
    if stance_time is None or swing is None:
        vgrf = jnp.zeros_like(trunk)
    else:
        tau = stance_time / cfg.vgrf_stance_s
        err = fz / body_weight - human_vgrf(tau)
        if cfg.vgrf_late_gain != 1.0:
            if not (cfg.vgrf_late_gain >= 0.0 and 0.0 <= cfg.vgrf_late_from <= 1.0):
                raise ValueError("cost.vgrf_late_gain must be >= 0 and cost.vgrf_late_from "
                                 f"in [0, 1], got {cfg.vgrf_late_gain}, {cfg.vgrf_late_from}")
            err2 = jnp.where(tau >= cfg.vgrf_late_from, cfg.vgrf_late_gain, 1.0) * err**2
        else:
            err2 = err**2
        vgrf = jnp.sum((1.0 - swing) * err2)
    if knee_flexion is None or swing is None:
        knee = jnp.zeros_like(trunk)
    else:
        knee = jnp.sum((1.0 - swing) * jnp.maximum(knee_flexion - cfg.knee_stance_max, 0.0))
    return jnp.stack([grf, stop, width, trunk, ankle, vgrf, knee])


def shaping_penalty(integrals: Array, t_walk: Array, cfg: CostConfig = CostConfig()
                    ) -> Array:
    """Weighted time averages of the shaping rates (``integrals`` = their time
    integrals over the walked time), capped at ``cfg.shaping_cap``."""
    w = jnp.asarray([cfg.w_grf, cfg.w_stop, cfg.w_width, cfg.w_trunk, cfg.w_ankle,
                     cfg.w_vgrf, cfg.w_knee], integrals.dtype)
    mean = integrals / jnp.maximum(t_walk, 1e-3)
    return jnp.minimum(jnp.sum(w * mean), cfg.shaping_cap)


def shaping_enabled(cfg: CostConfig) -> bool:
    """True when any shaping weight is non-zero."""
    return any(w != 0.0 for w in (cfg.w_grf, cfg.w_stop, cfg.w_width, cfg.w_trunk,
                                  cfg.w_ankle, cfg.w_vgrf, cfg.w_knee))


def cost_of_transport(energy: Array, mass: float, distance: Array,
                      cfg: CostConfig = CostConfig()) -> Array:
    """C_E = E_M / (m d) [J/(kg m)]."""
    return energy / (mass * jnp.maximum(distance, cfg.min_distance))


def total(fell: Array, t_walk: Array, steady: Array, d_steady: Array, v_avg: Array,
          energy: Array, distance: Array, mass: float, cfg: CostConfig = CostConfig(),
          displacement: Array | None = None, shaping: Array | None = None,
          v_err: Array | None = None, cadence_pen: Array | None = None
          ) -> tuple[Array, dict]:
    """Eq. (6) from rollout summaries.

    Args:
      fell: bool, the model fell; t_walk: time walked before the fall [s].
      steady: bool, steady walking reached; d_steady: reported d_steady [m].
      v_avg: (2,) mean horizontal velocity over the steady steps [m/s].
      energy: E_M [J]; distance: horizontal COM distance [m]; mass: [kg].
      displacement: (2,) horizontal COM displacement [m] (needed for
        ``fall_measure="progress"``).
      shaping: () search-shaping penalty (:func:`shaping_penalty`), added to the
        steady and non-steady branches; None = 0.
      v_err: () the speed error of the steady branch [m/s] where a schedule
        gives it (:func:`schedule_error`); None: |v_avg - v_target|.
      cadence_pen: () the cadence band term (:func:`cadence_penalty`), added to the
        steady branch; None = 0.

    Returns:
      (J, terms) with the branch values in ``terms``.
    """
    c_e = cost_of_transport(energy, mass, distance, cfg)
    if v_err is None:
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
    pen = 0.0 if shaping is None else shaping
    if cfg.shaping_branches not in ("walking", "steady"):
        raise ValueError(f"unknown shaping_branches {cfg.shaping_branches!r} "
                         "(walking, steady)")
    j_unsteady = cfg.c_l + d_steady + (pen if cfg.shaping_branches == "walking" else 0.0)
    j_steady = cfg.c1 * v_err + cfg.c2 * c_e + pen
    if cadence_pen is not None:
        j_steady = j_steady + cadence_pen
    j = jnp.where(fell, j_fall, jnp.where(steady, j_steady, j_unsteady))
    j = jnp.where(jnp.isfinite(j), j, 2.0 * cfg.c_l)
    return j, {"cot": c_e, "v_err": v_err, "shaping": jnp.asarray(pen, j.dtype)}
