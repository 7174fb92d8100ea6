"""Gait events and metrics of a recorded trajectory (numpy and MuJoCo C only).

Everything here works on a :class:`reflex_mjx.sim.Record` of numpy arrays and
uses only the samples where the walker is alive (``alive > 0.5``).

Gait events come from the vertical ground reaction force of each foot: a heel
strike is the vertical force rising above a threshold (20 N) after having been
below it for at least 0.1 s; a toe-off is the force falling below it. Contact
blips shorter than 0.05 s are ignored. Event times are interpolated linearly
between samples.

A *stride* of a foot runs from one of its heel strikes to its next one; its
*stance* runs from the heel strike to the first toe-off inside the stride. The
first 2 s (or, when that leaves fewer than 2 strides of a foot, the first 2
strides) are skipped as the start-up transient if enough strides remain.

Foot positions (for the step width) and the stick figures of the report come
from MuJoCo C forward kinematics of the recorded ``qpos`` on the shipped MJCF.
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np

from reflex_mjx import constants

BODY_MASS = 80.0  # [kg]
BODY_WEIGHT = BODY_MASS * constants.GRAVITY  # [N]

FZ_THRESHOLD = 20.0  # vertical GRF contact threshold [N]
MIN_SWING = 0.1  # minimum time below the threshold before a heel strike [s]
MIN_STANCE = 0.05  # contacts shorter than this are ignored [s]
TRANSIENT_S = 2.0  # start-up transient skipped when enough strides remain [s]
TRANSIENT_STRIDES = 2  # ... or this many strides per foot
MIN_STRIDES = 2  # strides per foot needed before anything is skipped


# ---------------------------------------------------------------------------
# record helpers
# ---------------------------------------------------------------------------
def alive_record(record) -> dict:
    """The alive part of a record as a dict of numpy arrays.

    Args:
      record: sim.Record (numpy arrays, leading axis = samples).

    Returns:
      dict with the Record's field names; only the leading run of samples with
      ``alive > 0.5`` is kept (the simulator freezes the state after a fall).
    """
    alive = np.asarray(record.alive, float).reshape(-1) > 0.5
    n = int(np.argmin(alive)) if not alive.all() else alive.size
    names = ("t", "qpos", "qvel", "com", "grf", "stim", "act", "force", "power",
             "power_parts", "tau_lim")
    return {k: np.asarray(getattr(record, k), float)[:n] for k in names
            if getattr(record, k, None) is not None}


@functools.lru_cache(maxsize=1)
def _mj():
    import mujoco

    from reflex_mjx import model  # lazy: the model module imports mjx

    m = model.load_mj_model()
    return m, mujoco.MjData(m)


def site_positions(qpos: np.ndarray, names) -> np.ndarray:
    """World positions of MJCF sites by MuJoCo C forward kinematics.

    Args:
      qpos: (n, 15) generalized positions (or (15,)).
      names: site names of the shipped MJCF, e.g. ("heel_l", "ball_l").

    Returns:
      (n, len(names), 3) site positions [m] ((len(names), 3) for one qpos).
    """
    import mujoco

    m, d = _mj()
    q = np.asarray(qpos, float)
    single = q.ndim == 1
    q = q.reshape(-1, m.nq)
    ids = []
    for nm in names:
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, nm)
        if i < 0:
            raise ValueError(f"model lacks site {nm!r}")
        ids.append(i)
    out = np.empty((q.shape[0], len(ids), 3))
    for k in range(q.shape[0]):
        d.qpos[:] = q[k]
        mujoco.mj_kinematics(m, d)
        out[k] = d.site_xpos[ids]
    return out[0] if single else out


def heading(qpos: np.ndarray) -> np.ndarray:
    """(n, 2) unit horizontal forward direction of the trunk (its x axis).

    Args:
      qpos: (n, 15) generalized positions; qpos[:, 3:7] is the trunk quaternion
        (w, x, y, z) of the free joint.
    """
    q = np.asarray(qpos, float).reshape(-1, constants.NQ)[:, 3:7]
    w, x, y, z = q.T
    f = np.stack([1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z)], axis=-1)
    return f / np.maximum(np.linalg.norm(f, axis=-1, keepdims=True), 1e-9)


PROGRESSION_HALF_S = 0.55  # half window of the line of progression [s] (about a step)


def progression(t_query, t: np.ndarray, com: np.ndarray,
                half: float = PROGRESSION_HALF_S) -> np.ndarray:
    """(k, 2) unit line of progression at times ``t_query``: the direction of the
    COM's horizontal displacement from t - half to t + half (clamped to the
    record). Unlike the trunk heading it does not swing with the trunk's yaw."""
    tq = np.atleast_1d(np.asarray(t_query, float))
    a = _interp(np.clip(tq - half, t[0], t[-1]), t, com[:, :2])
    b = _interp(np.clip(tq + half, t[0], t[-1]), t, com[:, :2])
    d = b - a
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return np.where(n > 1e-6, d / np.maximum(n, 1e-12), np.array([1.0, 0.0]))


def foot_positions(qpos: np.ndarray) -> np.ndarray:
    """(n, 2, 3) foot positions [m], left/right: mean of the heel and ball sites."""
    p = site_positions(qpos, ("heel_l", "ball_l", "heel_r", "ball_r"))
    return 0.5 * (p[..., 0::2, :] + p[..., 1::2, :])


# ---------------------------------------------------------------------------
# events
# ---------------------------------------------------------------------------
def _runs(mask: np.ndarray) -> list[tuple[int, int, bool]]:
    """Runs of equal values: (first index, last index, value)."""
    if mask.size == 0:
        return []
    edges = np.flatnonzero(np.diff(mask.astype(np.int8))) + 1
    starts = np.r_[0, edges]
    ends = np.r_[edges - 1, mask.size - 1]
    return [(int(a), int(b), bool(mask[a])) for a, b in zip(starts, ends, strict=True)]


def contact_mask(t: np.ndarray, fz: np.ndarray, threshold: float = FZ_THRESHOLD,
                 min_swing: float = MIN_SWING, min_stance: float = MIN_STANCE
                 ) -> np.ndarray:
    """Cleaned contact state of one foot.

    Args:
      t: (n,) time [s]; fz: (n,) vertical GRF [N].
      threshold: contact threshold [N].
      min_swing: interior gaps below the threshold shorter than this [s] are
        treated as contact (no heel strike after a short unloading).
      min_stance: contacts shorter than this [s] are treated as swing.

    Returns:
      (n,) bool, True while the foot is in contact.
    """
    on = np.asarray(fz, float) >= threshold
    if on.size < 2:
        return on
    t = np.asarray(t, float)
    dt = float(np.median(np.diff(t)))
    for value, min_len in ((True, min_stance), (False, min_swing)):
        for a, b, v in _runs(on):
            interior = a > 0 and b < on.size - 1
            if v == value and interior and t[b] - t[a] + dt < min_len:
                on[a:b + 1] = not value
    return on


def _crossing(t, f, i0, i1, level):
    """Time where f crosses ``level`` between samples i0 and i1 (linear)."""
    f0, f1 = f[i0], f[i1]
    w = 0.5 if f1 == f0 else float(np.clip((level - f0) / (f1 - f0), 0.0, 1.0))
    return float(t[i0] + w * (t[i1] - t[i0]))


def detect_events(t: np.ndarray, fz: np.ndarray, threshold: float = FZ_THRESHOLD,
                  min_swing: float = MIN_SWING, min_stance: float = MIN_STANCE
                  ) -> tuple[list[float], list[float]]:
    """Heel strikes and toe-offs of one foot.

    A heel strike is the start of a contact that follows at least ``min_swing``
    of swing (the record must show that swing: a contact at the first sample is
    no heel strike); a toe-off is the end of a contact before the last sample.

    Args:
      t: (n,) time [s]; fz: (n,) vertical GRF [N]; other args: see
        :func:`contact_mask`.

    Returns:
      (heel strike times, toe-off times) [s], each sorted.
    """
    t = np.asarray(t, float)
    fz = np.asarray(fz, float)
    on = contact_mask(t, fz, threshold, min_swing, min_stance)
    if on.size < 2:
        return [], []
    dt = float(np.median(np.diff(t)))
    hs, to = [], []
    runs = _runs(on)
    for k, (a, b, v) in enumerate(runs):
        if not v:
            continue
        if a > 0:
            pa, pb, _ = runs[k - 1]
            if t[pb] - t[pa] + dt >= min_swing:
                hs.append(_crossing(t, fz, a - 1, a, threshold))
        if b < on.size - 1:
            to.append(_crossing(t, fz, b, b + 1, threshold))
    return hs, to


def _stance_intervals(t, on) -> list[tuple[float, float]]:
    """Contact intervals [s] of a cleaned contact mask (edges at sample times)."""
    return [(float(t[a]), float(t[b])) for a, b, v in _runs(on) if v]


def _overlap(a: list[tuple[float, float]], b: list[tuple[float, float]],
             lo: float, hi: float) -> float:
    """Total time [s] inside [lo, hi] covered by an interval of both lists."""
    tot = 0.0
    for a0, a1 in a:
        for b0, b1 in b:
            tot += max(0.0, min(a1, b1, hi) - max(a0, b0, lo))
    return tot


def strides(hs: list[float], to: list[float]) -> list[dict]:
    """Complete strides of one foot.

    Args:
      hs: heel strike times [s]; to: toe-off times [s] of the same foot.

    Returns:
      list of dicts with ``hs`` (start), ``to`` (first toe-off inside the stride,
      None if there is none) and ``end`` (next heel strike) [s].
    """
    out = []
    to = np.asarray(to, float)
    for a, b in itertools.pairwise(hs):
        inside = to[(to > a) & (to < b)]
        out.append({"hs": a, "to": float(inside[0]) if inside.size else None, "end": b})
    return out


def stances(hs: list[float], to: list[float]) -> list[tuple[float, float]]:
    """Complete stances (heel strike, following toe-off) [s] of one foot."""
    out = []
    hs_arr = np.asarray(hs, float)
    to_arr = np.asarray(to, float)
    for k, a in enumerate(hs_arr):
        nxt = hs_arr[k + 1] if k + 1 < hs_arr.size else np.inf
        inside = to_arr[(to_arr > a) & (to_arr < nxt)]
        if inside.size:
            out.append((float(a), float(inside[0])))
    return out


def steady_selection(starts, t0: float, transient_s: float = TRANSIENT_S,
                     n_skip: int = TRANSIENT_STRIDES, n_min: int = MIN_STRIDES
                     ) -> np.ndarray:
    """Which cycles (strides or stances) count as steady walking.

    Args:
      starts: start times [s] of the cycles of one foot, sorted.
      t0: start of the record [s].
      transient_s, n_skip, n_min: the cycles starting in the first
        ``transient_s`` are skipped if at least ``n_min`` remain; otherwise the
        first ``n_skip`` are skipped if at least ``n_min`` remain; otherwise all
        are used.

    Returns:
      bool mask over ``starts``.
    """
    s = np.asarray(starts, float)
    late = s >= t0 + transient_s
    if late.sum() >= n_min:
        return late
    idx = np.arange(s.size) >= n_skip
    if idx.sum() >= n_min:
        return idx
    return np.ones(s.size, bool)


def events(record, threshold: float = FZ_THRESHOLD, min_swing: float = MIN_SWING,
           min_stance: float = MIN_STANCE) -> dict:
    """Heel strikes, toe-offs and contact masks of both feet.

    Returns:
      dict with ``t`` (alive sample times), ``heel_strikes`` / ``toe_offs``
      ({"left": [s], "right": [s]}) and ``on`` ((n, 2) bool contact masks).
    """
    r = alive_record(record)
    t = r["t"]
    hs, to, on = {}, {}, []
    for s, name in enumerate(constants.SIDE_NAMES):
        fz = r["grf"][:, s, 2]
        hs[name], to[name] = detect_events(t, fz, threshold, min_swing, min_stance)
        on.append(contact_mask(t, fz, threshold, min_swing, min_stance))
    on_arr = np.stack(on, axis=1) if t.size else np.zeros((0, 2), bool)
    return {"t": t, "heel_strikes": hs, "toe_offs": to, "on": on_arr, "rec": r}


# ---------------------------------------------------------------------------
# metrics
# ---------------------------------------------------------------------------
def _f(x) -> float | None:
    """Plain float, None when undefined."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _mean(xs) -> float | None:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.mean(xs)) if xs else None


def _interp(t_query, t, y):
    """Linear interpolation of y (n, ...) at t_query (scalar or (m,))."""
    y = np.asarray(y, float)
    flat = y.reshape(y.shape[0], -1)
    tq = np.atleast_1d(np.asarray(t_query, float))
    out = np.stack([np.interp(tq, t, flat[:, j]) for j in range(flat.shape[1])], -1)
    out = out.reshape(tq.shape + y.shape[1:])
    return out[0] if np.ndim(t_query) == 0 else out


def metrics(record, cfg=None, threshold: float = FZ_THRESHOLD) -> dict:
    """Gait metrics of a recorded trajectory.

    Args:
      record: sim.Record of numpy arrays.
      cfg: sim.SimConfig (optional; its ``cost.v_target`` gives the speed error).
      threshold: vertical GRF contact threshold [N].

    Returns:
      JSON-ready dict (plain floats, None when undefined):
        cadence_steps_per_min, stride_time_s, stride_length_m (COM x per stride
        of the same foot), gait_speed_mps (stride length / stride time),
        step_width_m (distance between the feet at consecutive heel strikes of
        alternating feet, perpendicular to the trunk heading), step_length_m
        (the same along the heading), stance_fraction (mean stance time / mean
        stride time), toe_off_pct (100 x stance_fraction), speed_error_mps
        (|gait speed - cfg.cost.v_target[0]|), double_support_fraction (time
        with both feet on the ground / stride time), n_strides (strides
        analysed after the transient, both feet), n_strides_left/right,
        analysis_start_s, t_alive_s; the stance-phase GRF features of
        :func:`reflex_mjx.gaitlab.grf_features` (vgrf_impact_bw,
        vgrf_loading_peak_bw, vgrf_midstance_trough_bw, vgrf_pushoff_peak_bw,
        ap_braking_peak_bw, ap_propulsive_peak_bw, each with a ``_pct`` twin in
        % stance; vgrf_first_peak_bw, vgrf_trough_bw and vgrf_second_peak_bw
        repeat the loading peak, trough and push-off peak), ml_medial_peak_bw,
        ml_lateral_peak_bw, free_moment_peak_nm (feet mirrored), from the mean
        stance curves of both feet; :data:`LAB_KEYS` (lateral ankle gap, ML
        medial fraction, time in joint stops, joint-angle ranges [rad], energy
        by muscle, gross CoT, agreement with the human curves);
        cot_steady_J_per_kg_m (muscle energy
        over the analysed strides / (80 kg x COM distance)), heel_strikes and
        toe_offs ({"left": [s], "right": [s]}, all detected events) and
        gait_note (only when something is undefined: why).
    """
    ev = events(record, threshold)
    t = ev["t"]
    r = ev["rec"]
    out: dict = {
        "heel_strikes": {k: [float(x) for x in v]
                         for k, v in ev["heel_strikes"].items()},
        "toe_offs": {k: [float(x) for x in v] for k, v in ev["toe_offs"].items()},
        "t_alive_s": _f(t[-1] - t[0]) if t.size else 0.0,
    }
    keys = ("cadence_steps_per_min", "stride_time_s", "stride_length_m",
            "gait_speed_mps", "speed_error_mps", "step_width_m", "step_length_m",
            "stance_fraction", "toe_off_pct", "double_support_fraction",
            "analysis_start_s", "cot_steady_J_per_kg_m")
    out.update({k: None for k in keys})
    out.update(n_strides=0, n_strides_left=0, n_strides_right=0)
    if t.size < 2:
        out["gait_note"] = "no alive samples"
        out.update(_grf_peaks(None))
        return out
    t0 = float(t[0])
    intervals = [_stance_intervals(t, ev["on"][:, s]) for s in range(2)]
    sel_strides, stride_t, stance_t, lengths, ds = [], [], [], [], []
    for s, name in enumerate(constants.SIDE_NAMES):
        st = strides(ev["heel_strikes"][name], ev["toe_offs"][name])
        mask = steady_selection([x["hs"] for x in st], t0)
        st = [x for x, m in zip(st, mask, strict=True) if m]
        out[f"n_strides_{name}"] = len(st)
        sel_strides += st
        t_ev = [x["hs"] for x in st] + [x["end"] for x in st]
        com_x = _interp(t_ev, t, r["com"][:, 0])
        for k, x in enumerate(st):
            T = x["end"] - x["hs"]
            stride_t.append(T)
            lengths.append(float(com_x[len(st) + k] - com_x[k]))
            if x["to"] is not None:
                stance_t.append((x["to"] - x["hs"], T))
            ds.append(_overlap(intervals[0], intervals[1], x["hs"], x["end"]) / T)
    out["n_strides"] = len(sel_strides)
    notes = []
    if sel_strides:
        T = float(np.mean(stride_t))
        out["stride_time_s"] = T
        out["cadence_steps_per_min"] = 120.0 / T
        out["stride_length_m"] = _mean(lengths)
        out["gait_speed_mps"] = out["stride_length_m"] / T
        out["analysis_start_s"] = min(x["hs"] for x in sel_strides)
        if stance_t:
            t_st, t_str = np.array(stance_t).T
            frac = float(np.mean(t_st) / np.mean(t_str))
            out["stance_fraction"] = frac
            out["toe_off_pct"] = 100.0 * frac
        out["double_support_fraction"] = _mean(ds)
        t_a = out["analysis_start_s"]
        t_b = max(x["end"] for x in sel_strides)
        out["cot_steady_J_per_kg_m"] = _cot(t, r, t_a, t_b)
        if cfg is not None and hasattr(cfg, "cost"):
            out["speed_error_mps"] = abs(out["gait_speed_mps"] - cfg.cost.v_target[0])
    else:
        notes.append("no complete stride (heel strike to heel strike of one foot)")
    if len(sel_strides) < 2:
        notes.append(f"only {len(sel_strides)} complete stride(s)")
    _steps(out, ev, t, r, t0)
    curves = stance_phase_curves(record, threshold=threshold)
    out.update(_grf_peaks(curves))
    _lab_metrics(out, ev, t, r, sel_strides, curves,
                 gait_cycle_curves(record, threshold=threshold))
    if notes:
        out["gait_note"] = "; ".join(notes)
    return out


LAB_KEYS = ("min_lateral_ankle_gap_m", "mean_min_lateral_ankle_gap_m",
            "ml_medial_fraction", "knee_stop_fraction", "joint_stop_fraction",
            "joint_angle_ranges_rad", "cot_gross_J_per_kg_m", "energy_by_muscle",
            "grf_vertical_corr", "grf_vertical_rmse_bw", "grf_ap_corr", "grf_ap_rmse_bw",
            "grf_ml_corr", "grf_ml_rmse_bw", "joint_angle_corr", "joint_angle_rmse_rad")


def _lab_metrics(out: dict, ev: dict, t, r, sel_strides, curves, cycle) -> None:
    """Foot placement, joint angles and stops, energy by muscle, agreement with the
    human curves (:mod:`reflex_mjx.gaitlab`), merged into ``out``."""
    from reflex_mjx import gaitlab, human

    out.update({k: None for k in LAB_KEYS})
    if not sel_strides:
        return
    t_a = min(x["hs"] for x in sel_strides)
    t_b = max(x["end"] for x in sel_strides)
    window = (t >= t_a) & (t <= t_b)
    q = r["qpos"]
    ankles = site_positions(q, ("ankle_l", "ankle_r"))
    fwd = progression(t, t, r["com"])
    gap = gaitlab.lateral_ankle_gap(ankles, fwd)
    passing = np.abs(gaitlab.ap_ankle_distance(ankles, fwd)) < gaitlab.PASS_AP_M
    out["min_lateral_ankle_gap_m"], out["mean_min_lateral_ankle_gap_m"] = (
        gaitlab.min_gap_in_single_support(gap, ev["on"], window & passing))
    stops = gaitlab.stop_fractions(q, window)
    out["joint_stop_fraction"] = stops
    out["knee_stop_fraction"] = stops["knee"]
    mean_c = gaitlab.mean_stance_curves(curves)
    hum_grf = human.stance_grf(n=curves["pct"].size)
    if mean_c is not None:
        out["ml_medial_fraction"] = gaitlab.grf_features(
            mean_c["pct"], mean_c["fz"], mean_c["fx"], mean_c["ml"])["ml_medial_fraction"]
        for key, name in (("fz", "vertical"), ("fx", "ap"), ("ml", "ml")):
            out[f"grf_{name}_corr"], out[f"grf_{name}_rmse_bw"] = gaitlab.curve_agreement(
                mean_c[key], hum_grf[key])
    legs = [cycle[n]["angles"] for n in constants.SIDE_NAMES if cycle[n]["n"] > 0]
    if legs:
        ang = np.mean(legs, axis=0)  # (n, 4)
        out["joint_angle_ranges_rad"] = gaitlab.angle_ranges(ang)
        hum = human.cycle_angles(n=ang.shape[0])
        corr, rmse = {}, {}
        for k, a in enumerate(gaitlab.ANGLES):
            corr[a], rmse[a] = gaitlab.curve_agreement(ang[:, k], hum[a])
        out["joint_angle_corr"], out["joint_angle_rmse_rad"] = corr, rmse
    m = window
    dist = float(np.linalg.norm(r["com"][m][-1, :2] - r["com"][m][0, :2])) if m.any() else 0
    if "power_parts" in r:
        out["energy_by_muscle"] = gaitlab.energy_by_muscle(t, r["power_parts"], window,
                                                           BODY_MASS, dist)
    out["cot_gross_J_per_kg_m"] = gaitlab.gross_cot(out.get("cot_steady_J_per_kg_m"),
                                                    out.get("gait_speed_mps"))


def _cot(t, r, t_a, t_b) -> float | None:
    """Muscle energy per body mass and COM distance between t_a and t_b."""
    m = (t >= t_a) & (t <= t_b)
    if m.sum() < 2:
        return None
    pw, tm = r["power"][m], t[m]
    energy = float(np.sum(0.5 * (pw[1:] + pw[:-1]) * np.diff(tm)))
    dist = float(np.linalg.norm(r["com"][m][-1, :2] - r["com"][m][0, :2]))
    return energy / (BODY_MASS * dist) if dist > 1e-3 else None


def _steps(out: dict, ev: dict, t, r, t0: float) -> None:
    """Step width and length from consecutive heel strikes of alternating feet."""
    seq = sorted((x, s) for s, name in enumerate(constants.SIDE_NAMES)
                 for x in ev["heel_strikes"][name])
    if len(seq) < 2:
        return
    times = np.array([x for x, _ in seq])
    mask = steady_selection(times, t0, n_min=3)
    q = _interp(times, t, r["qpos"])
    feet = foot_positions(q)  # (k, 2, 3)
    fwd_all = progression(times, t, r["com"])  # (k, 2) line of progression
    widths, step_len = [], []
    for k in range(len(seq) - 1):
        (_, sa), (_, sb) = seq[k], seq[k + 1]
        if sa == sb or not (mask[k] and mask[k + 1]):
            continue
        f = fwd_all[k] + fwd_all[k + 1]
        f = f / max(float(np.linalg.norm(f)), 1e-9)
        lat = np.array([-f[1], f[0]])
        delta = feet[k + 1, sb, :2] - feet[k, sa, :2]
        widths.append(abs(float(delta @ lat)))
        step_len.append(float(delta @ f))
    out["step_width_m"] = _mean(widths)
    out["step_length_m"] = _mean(step_len)


def _grf_peaks(curves: dict | None) -> dict:
    """Phase-wise features of the mean stance GRF of both feet
    (:func:`reflex_mjx.gaitlab.grf_features`) [BW], the ML peaks [BW] and the peak
    free moment in the feet's mirrored frames [N m]. The older keys
    vgrf_first_peak_bw, vgrf_trough_bw, vgrf_second_peak_bw hold the loading
    peak, the mid-stance trough and the push-off peak."""
    from reflex_mjx import gaitlab

    feats = gaitlab.grf_features(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    res = {k: None for k in ("vgrf_first_peak_bw", "vgrf_trough_bw", "vgrf_second_peak_bw",
                             "ml_medial_peak_bw", "ml_lateral_peak_bw",
                             "free_moment_peak_nm")}
    res.update({k: v for k, v in feats.items() if k != "ml_medial_fraction"})
    c = gaitlab.mean_stance_curves(curves) if curves is not None else None
    if c is None:
        return res
    feats = gaitlab.grf_features(c["pct"], c["fz"], c["fx"], c["ml"])
    feats.pop("ml_medial_fraction")
    res.update(feats)
    res["vgrf_first_peak_bw"] = feats["vgrf_loading_peak_bw"]
    res["vgrf_trough_bw"] = feats["vgrf_midstance_trough_bw"]
    res["vgrf_second_peak_bw"] = feats["vgrf_pushoff_peak_bw"]
    res["ml_medial_peak_bw"] = _f(c["ml"].max())
    res["ml_lateral_peak_bw"] = _f(c["ml"].min())
    res["free_moment_peak_nm"] = gaitlab.free_moment_peak(c["mz_m"])
    return res


# ---------------------------------------------------------------------------
# phase-normalized curves
# ---------------------------------------------------------------------------
def resample(t, y, a: float, b: float, n: int) -> np.ndarray:
    """``y(t)`` at n evenly spaced times from a to b (linear interpolation; y may have
    trailing axes)."""
    return _interp(a + np.linspace(0.0, 1.0, n) * (b - a), t, y)


def stance_phase_curves(record, n: int = 101, threshold: float = FZ_THRESHOLD,
                        body_weight: float = BODY_WEIGHT) -> dict:
    """GRF over normalized stance (heel strike to toe-off), averaged per foot.

    The start-up transient is skipped as in :func:`steady_selection`.

    Args:
      record: sim.Record of numpy arrays.
      n: samples over 0..100 % stance.
      threshold: contact threshold [N]; body_weight: [N].

    Returns:
      dict with ``pct`` ((n,) % stance) and per foot ("left", "right") a dict:
      ``fx`` (forward +), ``fy`` (world y, left +), ``fz`` (up +) [BW], ``ml``
      (medial +: fy for the right foot, -fy for the left) [BW], ``mz`` (world z)
      [N m], each (n,) means (NaN when there is no complete stance), the same
      keys with ``_sd`` (standard deviations), ``n`` (number of stances),
      ``duration_s`` (mean stance time) and ``stances`` ([(hs, to)] used).
    """
    ev = events(record, threshold)
    t = ev["t"]
    grf = ev["rec"]["grf"]
    out = {"pct": np.linspace(0.0, 100.0, n)}
    for s, name in enumerate(constants.SIDE_NAMES):
        st = stances(ev["heel_strikes"][name], ev["toe_offs"][name])
        if t.size:
            st = [x for x, m in zip(st, steady_selection([a for a, _ in st], t[0]),
                                    strict=True) if m]
        curves = np.array([resample(t, grf[:, s], a, b, n) for a, b in st])
        if curves.size == 0:
            curves = np.full((0, n, 4), np.nan)
        curves[..., :3] /= body_weight
        ml = curves[..., 1] * (-constants.SIDE_SIGN[s])
        d = {"n": len(st), "stances": st,
             "duration_s": float(np.mean([b - a for a, b in st])) if st else None}
        for key, arr in (("fx", curves[..., 0]), ("fy", curves[..., 1]),
                         ("fz", curves[..., 2]), ("mz", curves[..., 3]), ("ml", ml)):
            d[key] = arr.mean(0) if len(st) else np.full(n, np.nan)
            d[key + "_sd"] = arr.std(0) if len(st) else np.full(n, np.nan)
        out[name] = d
    return out


def gait_cycle_curves(record, n: int = 101, threshold: float = FZ_THRESHOLD) -> dict:
    """Muscle stimulation over the gait cycle of each leg, averaged over strides.

    The gait cycle of a leg runs from its heel strike (0 %) to its next heel
    strike (100 %); the start-up transient is skipped as in
    :func:`steady_selection`.

    Args:
      record: sim.Record of numpy arrays.
      n: samples over 0..100 % gait cycle.
      threshold: contact threshold [N].

    Returns:
      dict with ``pct`` ((n,) % gait cycle), ``muscles`` (names) and per leg
      ("left", "right") a dict: ``stim`` and ``act`` ((n, 9) means, NaN when
      there is no complete stride), ``stim_sd`` ((n, 9)), ``n`` (strides),
      ``toe_off_pct`` (mean toe-off [% cycle] or None) and ``strides``
      ([(start, end)] used) [s].
    """
    from reflex_mjx import gaitlab

    ev = events(record, threshold)
    t = ev["t"]
    r = ev["rec"]
    out = {"pct": np.linspace(0.0, 100.0, n), "muscles": constants.MUSCLES}
    for s, name in enumerate(constants.SIDE_NAMES):
        st = strides(ev["heel_strikes"][name], ev["toe_offs"][name])
        if t.size:
            st = [x for x, m in zip(st, steady_selection([x["hs"] for x in st], t[0]),
                                    strict=True) if m]
        d = {"n": len(st), "strides": [(x["hs"], x["end"]) for x in st]}
        ang = gaitlab.clinical_angles(r["qpos"])[:, s] if t.size else np.zeros((0, 4))
        c = np.array([resample(t, ang, x["hs"], x["end"], n) for x in st])
        d["angles"] = c.mean(0) if len(st) else np.full((n, 4), np.nan)
        d["angles_sd"] = c.std(0) if len(st) else np.full((n, 4), np.nan)
        for key in ("stim", "act"):
            c = np.array([resample(t, r[key][:, s], x["hs"], x["end"], n) for x in st])
            d[key] = c.mean(0) if len(st) else np.full((n, 9), np.nan)
            if key == "stim":
                d["stim_sd"] = c.std(0) if len(st) else np.full((n, 9), np.nan)
        tos = [100 * (x["to"] - x["hs"]) / (x["end"] - x["hs"]) for x in st
               if x["to"] is not None]
        d["toe_off_pct"] = _mean(tos)
        out[name] = d
    return out
