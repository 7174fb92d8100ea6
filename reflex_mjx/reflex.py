"""Reflex controller: GH2010 sagittal reflexes + SG2013 lateral hip control.

Sagittal (spec B.2-B.4): stance/swing reflex sets switched by the (delayed)
ground-contact flag of each leg, double-support ("DS") flip-flop of the trailing
leg, trunk-lean PD on HAM/GLU/HFL scaled by the leg load, swing-leg lean term
latched at take-off. Lateral (SG2013 eqs. 1-5, spec C.1): load-weighted trunk
roll PD plus contralateral swing torque compensation in stance, COM-based foot
placement PD in swing, mapped to HAB/HAD stimulation. An optional sagittal
swing term (``swing_placement="com"``, not in GH2010) drives the swing hip by the
COM's forward velocity and position, as the foot-placement target of SG2015.

Sensor signals come through three delay lines (spec B.1):

* long (20 ms): per leg F_SOL, F_GAS, l_TA/l_opt                      -> (2, 3)
* mid (10 ms):  per leg F_VAS, phi_k, dphi_k, stance flag              -> (2, 4)
* short (5 ms): per leg F_HAM, F_GLU, l_HFL, l_HAM (norm.), |F_leg|,
  trunk pitch, pitch rate, trunk roll toward this leg, its rate, phi_HR,
  dphi_HR, lateral COM offset and velocity from the other foot toward
  this leg's side                                                      -> (2, 13)
  and, with ``swing_placement="com"``, the COM's forward velocity and its
  forward distance from the other foot                                 -> (2, 15)

All switches are jnp.where; the optional smooth widths replace the hard
rectifications and the stance switch (width 0 reproduces GH2010 exactly).

References:
  [GH2010] Geyer & Herr 2010, IEEE TNSRE 18(3):263-273.
  [SG2013] Song & Geyer 2013, eqs. (1)-(5).
  [SG2015] Song & Geyer 2015, J Physiol 593(16), the swing-leg target
    alpha_tgt = alpha_0 + C_d d + C_v v.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from reflex_mjx import constants
from reflex_mjx.types import Array, static_field, struct

_M = constants.MUSCLE_INDEX
S_MIN, S_MAX = 0.01, 1.0

# column indices of the delayed signals
LONG = ("F_SOL", "F_GAS", "l_TA")
MID = ("F_VAS", "phi_k", "dphi_k", "stance")
SHORT = ("F_HAM", "F_GLU", "l_HFL", "l_HAM", "F_leg", "pitch", "dpitch", "roll",
         "droll", "phi_hr", "dphi_hr", "d_com", "v_com")
SHORT_COM = ("v_fwd", "d_fwd")  # appended with swing_placement="com"
SWING_PLACEMENTS = ("gh2010", "com")
_L = {n: i for i, n in enumerate(LONG)}
_MD = {n: i for i, n in enumerate(MID)}
_S = {n: i for i, n in enumerate(SHORT + SHORT_COM)}


@struct
class ReflexOptions:
    """Static controller choices; [UNRESOLVED]/[INFERRED] items of the spec.

    Attributes:
      delay_long, delay_mid, delay_short: loop delays [s] (20/10/5 ms, B.1).
      stance_threshold: leg load above which a leg is in stance [N] (B.1,
        default 0: any contact force).
      glu_factor: factor on k_p in the GLU balance term (0.68, B.2).
      glu_mode: "kp" (factor on the k_p term, default) or "whole" (Geyer 2006:
        factor on the whole GLU stance stimulation).
      s0_bal_load_scaled: multiply S0_BAL by the load too (GEYER-CODE); default
        False (TRANSCR/SCONE).
      lateral_gains: "separate" (stance and swing PD pairs, default, C.2) or
        "shared" (the stance pair p_HL_st/d_HL_st for both phases).
      tau_contra_in_ds: keep the contralateral compensation when both legs are
        in stance (default False: 0 in double support, C.1).
      rect_width: 0 = hard [x]^+; > 0 = softplus of that width (same unit as x).
      stance_width: 0 = hard stance switch; > 0 = sigmoid of the leg load with
        this width [N].
      swing_placement: "gh2010" (default: the swing hip knows nothing of the
        COM's forward motion) or "com": the swing leg's hip drive gets
        u = swing_v_gain (v - swing_v_ref) + swing_d_gain (d - swing_d_ref),
        with v the COM's forward speed [m/s] and d its forward distance from the
        other (new stance) foot [m], both latched at the leg's take-off as
        GH2010 latches the trunk lean (5 ms loop); HFL gets [u]^+ and GLU
        [-u]^+, so a walker faster (or further ahead) than its reference swings
        its leg further forward and a slower one shortens its step. Not in
        GH2010 or SG2013; the form follows the foot-placement target of SG2015,
        the latch and the muscles are [INFERRED].
      swing_v_gain: [1/(m/s)] stimulation per m/s of forward COM speed.
      swing_v_ref: [m/s] speed at which the velocity term is zero.
      swing_d_gain: [1/m] stimulation per m of forward COM distance.
      swing_d_ref: [m] distance at which the position term is zero.
    """

    delay_long: float = static_field(default=0.020)
    delay_mid: float = static_field(default=0.010)
    delay_short: float = static_field(default=0.005)
    stance_threshold: float = static_field(default=0.0)
    glu_factor: float = static_field(default=0.68)
    glu_mode: str = static_field(default="kp")
    s0_bal_load_scaled: bool = static_field(default=False)
    lateral_gains: str = static_field(default="separate")
    tau_contra_in_ds: bool = static_field(default=False)
    rect_width: float = static_field(default=0.0)
    stance_width: float = static_field(default=0.0)
    swing_placement: str = static_field(default="gh2010")
    swing_v_gain: float = static_field(default=0.0)
    swing_v_ref: float = static_field(default=1.3)
    swing_d_gain: float = static_field(default=0.0)
    swing_d_ref: float = static_field(default=0.0)


def com_placement(opts: ReflexOptions) -> bool:
    """Whether ``opts`` use the COM swing placement (its SHORT_COM columns follow
    SHORT in the short delay line); an unknown placement is an error."""
    if opts.swing_placement not in SWING_PLACEMENTS:
        raise ValueError(f"unknown reflex.swing_placement {opts.swing_placement!r}; "
                         f"choose one of {', '.join(SWING_PLACEMENTS)}")
    return opts.swing_placement == "com"


def short_columns(opts: ReflexOptions) -> tuple[str, ...]:
    """Names of the short delay line's columns under ``opts``."""
    return SHORT + (SHORT_COM if com_placement(opts) else ())


@struct
class ReflexState:
    """Controller memory.

    Attributes:
      ds: (2,) 1.0 while the leg is the trailing leg of a double support
      stance_prev: (2,) delayed stance flag of the previous step
      theta_to: (2,) trunk pitch latched at the leg's last take-off [rad]
      com_to: (2, 2) forward COM speed [m/s] and distance from the other foot
        [m] latched at the leg's last take-off (zeros unless
        swing_placement="com")
    """

    ds: Array
    stance_prev: Array
    theta_to: Array
    com_to: Array


def relu(x: Array, width: float = 0.0) -> Array:
    """[x]^+ (width 0) or its softplus smoothing width*log(1 + exp(x/width))."""
    if width > 0.0:
        return width * jnp.logaddexp(0.0, x / width)
    return jnp.maximum(x, 0.0)


def stance_flag(load: Array, opts: ReflexOptions) -> Array:
    """Stance indicator in [0, 1] from the leg load |F_leg| [N]."""
    if opts.stance_width > 0.0:
        return jax.nn.sigmoid((load - opts.stance_threshold) / opts.stance_width)
    return (load > opts.stance_threshold).astype(load.dtype)


def init_state(stance: Array, pitch: Array, com: Array | None = None) -> ReflexState:
    """Initial memory: no double support, take-off lean = current pitch, take-off COM
    motion = ``com`` ((2, 2) forward speed and distance; None: zeros)."""
    com = jnp.zeros((2, 2), stance.dtype) if com is None else com.astype(stance.dtype)
    return ReflexState(ds=jnp.zeros_like(stance), stance_prev=stance,
                       theta_to=jnp.broadcast_to(pitch, stance.shape).astype(stance.dtype),
                       com_to=com)


def update_state(state: ReflexState, stance: Array, pitch: Array,
                 com: Array | None = None) -> ReflexState:
    """Advance the DS flip-flop and the take-off latches of the lean and, given
    ``com`` ((2, 2) forward COM speed and distance), of the COM motion.

    DS of leg i is set when the other leg enters stance while leg i is in stance,
    and cleared when either leg leaves stance (GEYER-CODE "Cross Influence").
    """
    other = stance[::-1]
    other_prev = state.stance_prev[::-1]
    touchdown_other = other * (1.0 - other_prev)
    ds = stance * other * jnp.maximum(state.ds, touchdown_other)
    # theta_TO follows the (delayed) pitch during stance and is held in swing
    theta_to = stance * pitch + (1.0 - stance) * state.theta_to
    com_to = state.com_to
    if com is not None:
        com_to = stance[:, None] * com + (1.0 - stance[:, None]) * com_to
    return ReflexState(ds=ds, stance_prev=stance, theta_to=theta_to, com_to=com_to)


def stimulation(p: dict, state: ReflexState, long_d: Array, mid_d: Array, short_d: Array,
                f_max_hab: Array, r_hab: Array, f_max_had: Array, r_had: Array,
                body_weight: float, opts: ReflexOptions = ReflexOptions()
                ) -> tuple[Array, ReflexState, Array]:
    """Muscle stimulations of both legs from delayed sensor signals.

    Args:
      p: name -> scalar control parameters (see assets/params).
      state: controller memory.
      long_d: (2, 3) signals delayed by the long loop; mid_d: (2, 4); short_d:
        (2, 13), or (2, 15) with swing_placement="com" (column order in LONG /
        MID / :func:`short_columns`).
      f_max_hab, r_hab, f_max_had, r_had: HAB/HAD max force [N] and moment arm
        [m] that scale desired torques to stimulation (SG2013 eqs. 4-5).
      body_weight: m g [N], normalizes the lateral leg load.
      opts: static options.

    Returns:
      stim: (2, 9) stimulations in [0.01, 1] (MUSCLES order);
      new_state: controller memory after this step;
      tau_lat: (2,) desired lateral hip torques [N m] (+ abduction).
    """
    rw = opts.rect_width
    st = mid_d[:, _MD["stance"]]  # delayed stance flag (mid loop)
    sw = 1.0 - st
    use_com = com_placement(opts)
    sd = {k: short_d[:, _S[k]] for k in short_columns(opts)}
    com = short_d[:, len(SHORT):] if use_com else None  # (2, 2): v_fwd, d_fwd
    state = update_state(state, st, sd["pitch"], com)
    ds = state.ds

    f_sol, f_gas, l_ta = (long_d[:, _L[k]] for k in LONG)
    f_vas, phi_k, dphi_k = (mid_d[:, _MD[k]] for k in ("F_VAS", "phi_k", "dphi_k"))
    load = sd["F_leg"]
    load_c = load[::-1]
    kbw_load = p["k_bw"] * load
    d_theta = sd["pitch"] - p["theta_ref"]
    pd = p["k_p"] * d_theta + p["k_d"] * sd["dpitch"]
    glu_kp = opts.glu_factor if opts.glu_mode == "kp" else 1.0
    pd_glu = glu_kp * p["k_p"] * d_theta + p["k_d"] * sd["dpitch"]
    s0_bal = p["S0_BAL"] * (kbw_load if opts.s0_bal_load_scaled else 1.0)
    ta_len = p["G_TA"] * relu(l_ta - p["l_off_TA"], rw)

    # ---- stance reflexes (GH2010; spec B.2)
    knee_ext = (phi_k > p["phi_k_off"]) & (dphi_k > 0.0)
    st_sol = p["S0_SOL"] + p["G_SOL"] * f_sol
    st_ta = p["S0_TA"] + ta_len - p["G_SOLTA"] * f_sol
    st_gas = p["S0_GAS"] + p["G_GAS"] * f_gas
    st_vas = (p["S0_VAS"] + p["G_VAS"] * f_vas
              - p["k_phi"] * jnp.where(knee_ext, phi_k - p["phi_k_off"], 0.0)
              - p["k_bw"] * load_c * ds)
    st_ham = s0_bal + relu(pd, rw) * kbw_load
    st_glu = s0_bal + relu(pd_glu, rw) * kbw_load - p["dS"] * ds
    if opts.glu_mode == "whole":
        st_glu = opts.glu_factor * st_glu
    st_hfl = s0_bal + relu(-pd, rw) * kbw_load + p["dS"] * ds

    # ---- swing reflexes (spec B.3); SOL and GAS swing prestimulation tied to 0.01
    sw_sol = jnp.full_like(st_sol, 0.01)
    sw_gas = jnp.full_like(st_gas, 0.01)
    sw_vas = jnp.broadcast_to(p["S0_VAS_sw"], st_vas.shape)
    sw_ta = p["S0_TA_sw"] + ta_len
    sw_ham = p["S0_HAM_sw"] + p["G_HAM"] * sd["F_HAM"]
    sw_glu = p["S0_GLU_sw"] + p["G_GLU"] * sd["F_GLU"]
    sw_hfl = (p["S0_HFL_sw"] + p["k_lean"] * (state.theta_to - p["theta_ref"])
              + p["G_HFL"] * relu(sd["l_HFL"] - p["l_off_HFL"], rw)
              - p["G_HAMHFL"] * relu(sd["l_HAM"] - p["l_off_HAM"], rw))
    if use_com:
        u = (opts.swing_v_gain * (state.com_to[:, 0] - opts.swing_v_ref)
             + opts.swing_d_gain * (state.com_to[:, 1] - opts.swing_d_ref))
        sw_hfl = sw_hfl + relu(u, rw)
        sw_glu = sw_glu + relu(-u, rw)

    # ---- lateral hip control (SG2013 eqs. 1-5; spec C.1)
    if opts.lateral_gains == "separate":
        p_sw, d_sw = p["p_HL_sw"], p["d_HL_sw"]
    elif opts.lateral_gains == "shared":
        p_sw, d_sw = p["p_HL_st"], p["d_HL_st"]
    else:
        raise ValueError(f"unknown lateral_gains option {opts.lateral_gains!r}")
    theta_des = p["c_theta0"] + p["c_d"] * sd["d_com"] + p["c_v"] * sd["v_com"]  # (2)
    tau_sw = -p_sw * (sd["phi_hr"] - theta_des) - d_sw * sd["dphi_hr"]  # (3)
    tau_contra = tau_sw[::-1] * (sw[::-1] if not opts.tau_contra_in_ds else 1.0)
    load_bw = load / body_weight
    tau_st = load_bw * (-p["p_HL_st"] * sd["roll"] - p["d_HL_st"] * sd["droll"]
                        + tau_contra)  # (1)
    tau_lat = st * tau_st + sw * tau_sw
    s_hab = p["S0_HAB"] + relu(tau_lat, rw) / (f_max_hab * r_hab)  # (4)
    s_had = p["S0_HAD"] + relu(-tau_lat, rw) / (f_max_had * r_had)  # (5)

    stance_set = jnp.stack([st_sol, st_ta, st_gas, st_vas, st_ham, st_glu, st_hfl], -1)
    swing_set = jnp.stack([sw_sol, sw_ta, sw_gas, sw_vas, sw_ham, sw_glu, sw_hfl], -1)
    sag = st[:, None] * stance_set + sw[:, None] * swing_set
    stim = jnp.concatenate([sag, jnp.stack([s_hab, s_had], -1)], axis=-1)
    return jnp.clip(stim, S_MIN, S_MAX), state, tau_lat
