"""What a gait lab reports: GRF features by phase, foot placement, joint angles,
joint-stop time, energy by muscle, and agreement with human curves.

Works on the numpy record of a walk (:class:`reflex_mjx.sim.Record`) through the
events of :func:`reflex_mjx.gait.events`; :func:`reflex_mjx.gait.metrics` merges
these quantities into its result. Everything is numpy and MuJoCo C.

Definitions (stance 0 % = heel strike, 100 % = toe-off; curves are the means over
the analysed stances of both feet, ML and the free moment mirrored per foot):

* impact transient: the vertical GRF maximum in the first ``IMPACT_PCT`` % of stance;
* loading-response peak: the maximum after that up to 50 % of stance;
* push-off peak: the maximum after 50 % of stance;
* mid-stance trough: the minimum between the loading and push-off peaks;
* AP braking peak: the fore-aft minimum in the first half of stance (< 0); AP
  propulsive peak: the maximum in the second half;
* ML medial fraction: the part of stance with a medial ML force (both feet);
* free moment: moment of the ground on the foot about the vertical through its
  centre of pressure, in the foot's mirrored frame (the right foot's world z, the
  left foot's opposite), so that left and right add instead of cancelling;
* lateral ankle gap: the distance from the right ankle to the left one across the
  line of progression (+ when the left ankle is on the left); its minimum over
  the single-support samples where the ankles pass each other (less than
  ``PASS_AP_M`` apart along the progression) is how close the swing ankle passes
  the stance ankle (< 0: the legs have crossed);
* joint angles in the clinical convention: hip flexion, hip adduction, knee
  flexion, ankle dorsiflexion (+), the hip relative to the trunk [rad];
* time in a joint stop: samples beyond the soft limit of spec D.4;
* energy by muscle: the Umberger 2003 parts over the analysed strides per body mass
  and COM distance [J/(kg m)]; gross CoT adds a basal rate of
  ``BASAL_W_PER_KG`` / speed for comparison with gross human values.
"""

from __future__ import annotations

import math

import numpy as np

from reflex_mjx import constants, energy, joints

IMPACT_PCT = 5.0  # [% stance] window of the impact transient
PASS_AP_M = 0.10  # [m] the ankles pass each other when closer than this along the walk
BASAL_W_PER_KG = 1.2  # [W/kg] basal rate for a gross CoT (Uchida 2016, as in SCONE)
ANGLES = ("hip_flexion", "hip_adduction", "knee_flexion", "ankle_dorsiflexion")
# clinical angle = sign * MuJoCo hinge angle, in LEG_JOINTS order (abd, flex, knee, ankle)
_ANGLE_OF_JOINT = ((constants.HIP_FLEX, 1.0), (constants.HIP_ABD, -1.0),
                   (constants.KNEE, 1.0), (constants.ANKLE, 1.0))


def _fl(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


# ---------------------------------------------------------------------------
# GRF features
# ---------------------------------------------------------------------------
def grf_features(pct: np.ndarray, fz: np.ndarray, fx: np.ndarray, ml: np.ndarray,
                 impact_pct: float = IMPACT_PCT) -> dict:
    """Phase-wise features of one stance-phase GRF curve set [BW].

    Args:
      pct: (n,) % stance; fz, fx, ml: (n,) vertical, fore-aft (forward +) and
        medio-lateral (medial +) GRF [BW].
      impact_pct: end of the impact window [% stance].

    Returns:
      dict of vgrf_impact_bw, vgrf_loading_peak_bw, vgrf_midstance_trough_bw,
      vgrf_pushoff_peak_bw, ap_braking_peak_bw, ap_propulsive_peak_bw (each with
      a ``_pct`` twin, % stance), ml_medial_fraction; None where undefined.
    """
    pct, fz, fx, ml = (np.asarray(a, float) for a in (pct, fz, fx, ml))
    out = {k: None for k in ("vgrf_impact_bw", "vgrf_loading_peak_bw",
                             "vgrf_midstance_trough_bw", "vgrf_pushoff_peak_bw",
                             "ap_braking_peak_bw", "ap_propulsive_peak_bw",
                             "ml_medial_fraction")}
    out.update({k + "_pct": None for k in list(out) if k != "ml_medial_fraction"})
    if not np.all(np.isfinite(fz)) or pct.size < 5:
        return out

    def arg(sel, y, fn):
        idx = np.flatnonzero(sel)
        return int(idx[fn(y[idx])]) if idx.size else None

    i_imp = arg(pct <= impact_pct, fz, np.argmax)
    i_load = arg((pct > impact_pct) & (pct <= 50.0), fz, np.argmax)
    i_push = arg(pct > 50.0, fz, np.argmax)
    for key, i, y in (("vgrf_impact_bw", i_imp, fz), ("vgrf_loading_peak_bw", i_load, fz),
                      ("vgrf_pushoff_peak_bw", i_push, fz)):
        if i is not None:
            out[key], out[key + "_pct"] = _fl(y[i]), _fl(pct[i])
    if i_load is not None and i_push is not None and i_push > i_load:
        j = i_load + int(np.argmin(fz[i_load:i_push + 1]))
        out["vgrf_midstance_trough_bw"] = _fl(fz[j])
        out["vgrf_midstance_trough_bw_pct"] = _fl(pct[j])
    if np.all(np.isfinite(fx)):
        i_b = arg(pct <= 50.0, fx, np.argmin)
        i_p = arg(pct > 50.0, fx, np.argmax)
        out["ap_braking_peak_bw"], out["ap_braking_peak_bw_pct"] = _fl(fx[i_b]), _fl(pct[i_b])
        out["ap_propulsive_peak_bw"] = _fl(fx[i_p])
        out["ap_propulsive_peak_bw_pct"] = _fl(pct[i_p])
    if np.all(np.isfinite(ml)):
        out["ml_medial_fraction"] = _fl(np.mean(ml > 0.0))
    return out


def mean_stance_curves(curves: dict) -> dict | None:
    """Stance-count weighted mean of both feet's curves from
    :func:`reflex_mjx.gait.stance_phase_curves`, with the free moment mirrored
    (``mz_m``: right foot's world z, left foot's opposite) [BW, N m]; None when
    there is no complete stance."""
    sides = [(s, curves[n]) for s, n in enumerate(constants.SIDE_NAMES)
             if curves[n]["n"] > 0]
    if not sides:
        return None
    w = np.array([c["n"] for _, c in sides], float)
    out = {"pct": curves["pct"], "n": int(w.sum())}
    for key in ("fz", "fx", "ml", "mz"):
        out[key] = sum(wi * c[key] for wi, (_, c) in zip(w, sides, strict=True)) / w.sum()
    out["mz_m"] = sum(wi * c["mz"] * (-constants.SIDE_SIGN[s])
                      for wi, (s, c) in zip(w, sides, strict=True)) / w.sum()
    return out


def free_moment_peak(mz_mirrored: np.ndarray) -> float | None:
    """Largest |free moment| of the mirrored mean stance curve [N m]."""
    mz = np.asarray(mz_mirrored, float)
    return _fl(np.abs(mz).max()) if mz.size and np.all(np.isfinite(mz)) else None


# ---------------------------------------------------------------------------
# foot placement, joint angles and stops
# ---------------------------------------------------------------------------
def lateral_ankle_gap(ankles: np.ndarray, fwd: np.ndarray) -> np.ndarray:
    """(n,) lateral distance of the left ankle from the right one across the heading.

    Args:
      ankles: (n, 2, 3) left/right ankle positions [m]; fwd: (n, 2) unit heading.
    """
    left = np.stack([-fwd[:, 1], fwd[:, 0]], axis=-1)
    return np.sum((ankles[:, 0, :2] - ankles[:, 1, :2]) * left, axis=-1)


def ap_ankle_distance(ankles: np.ndarray, fwd: np.ndarray) -> np.ndarray:
    """(n,) distance of the left ankle ahead of the right one along ``fwd`` [m]."""
    return np.sum((ankles[:, 0, :2] - ankles[:, 1, :2]) * fwd, axis=-1)


def min_gap_in_single_support(gap: np.ndarray, on: np.ndarray, window: np.ndarray
                              ) -> tuple[float | None, float | None]:
    """(minimum, mean of the per-phase minima) of ``gap`` over the single-support
    samples (exactly one foot on the ground) inside ``window`` (bool mask)."""
    single = (on.sum(axis=1) == 1) & window
    if not single.any():
        return None, None
    edges = np.flatnonzero(np.diff(np.r_[0, single.astype(np.int8), 0]))
    mins = [float(gap[a:b].min()) for a, b in zip(edges[::2], edges[1::2], strict=True)]
    return _fl(min(mins)), _fl(np.mean(mins))


def clinical_angles(qpos: np.ndarray) -> np.ndarray:
    """(n, 2, 4) clinical joint angles in :data:`ANGLES` order per leg [rad]."""
    q = np.asarray(qpos, float)[:, constants.QPOS_HINGE0:].reshape(-1, 2, 4)
    return np.stack([sg * q[..., j] for j, sg in _ANGLE_OF_JOINT], axis=-1)


def stop_fractions(qpos: np.ndarray, window: np.ndarray) -> dict:
    """Fraction of the samples in ``window`` (both legs) that each joint spends
    beyond its soft stop (spec D.4), keyed by LEG_JOINTS names."""
    q = np.asarray(qpos, float)[window, constants.QPOS_HINGE0:].reshape(-1, 2, 4)
    if q.shape[0] == 0:
        return {j: None for j in constants.LEG_JOINTS}
    lp = joints.default_limit_params()
    phi = np.asarray(joints.to_paper_angles(q))
    lo, hi = np.asarray(lp.lo, float), np.asarray(lp.hi, float)
    beyond = (phi > hi) | (phi < lo)
    return {j: _fl(beyond[..., k].mean()) for k, j in enumerate(constants.LEG_JOINTS)}


def human_knee_stop_fraction(n: int = 1001) -> float:
    """Part of the human gait cycle (Fukuchi 2018 mean curve, 1.2 m/s) whose knee
    flexion lies beyond the model's knee over-extension stop (spec D.4: phi_up =
    175 deg, i.e. less than 5 deg of flexion): the human value of
    ``knee_stop_fraction`` measured with the model's own threshold."""
    from reflex_mjx import human

    q = np.zeros((n, constants.NQ))
    for leg in range(2):  # the human curve in both model knees, the rule of stop_fractions
        q[:, constants.QPOS_HINGE0 + 4 * leg + constants.KNEE] = \
            human.cycle_angles(n)["knee_flexion"]
    return stop_fractions(q, np.ones(n, bool))["knee"]


def angle_ranges(curves: np.ndarray) -> dict:
    """{angle: [min, max]} of mean gait-cycle angle curves (n, 4) [rad]."""
    return {a: [_fl(np.nanmin(curves[:, k])), _fl(np.nanmax(curves[:, k]))]
            for k, a in enumerate(ANGLES)}


# ---------------------------------------------------------------------------
# energy
# ---------------------------------------------------------------------------
def energy_by_muscle(t: np.ndarray, power_parts: np.ndarray, window: np.ndarray,
                     mass: float, distance: float) -> dict | None:
    """Energy per muscle (both legs) and part over the window [J/(kg m)].

    Args:
      t: (n,) time [s]; power_parts: (n, 2, 9, 4) [W]; window: (n,) bool;
      mass: body mass [kg]; distance: COM distance over the window [m].

    Returns:
      {muscle: {part: value, "total": value}} plus "all" with the parts summed
      over muscles; None when undefined.
    """
    m = np.asarray(window, bool)
    if m.sum() < 2 or distance <= 1e-3:
        return None
    tm, p = t[m], np.asarray(power_parts, float)[m].sum(axis=1)  # (k, 9, 4)
    e = np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(tm)[:, None, None], axis=0)
    e = e / (mass * distance)
    out = {}
    for i, mus in enumerate(constants.MUSCLES):
        d = {part: _fl(e[i, k]) for k, part in enumerate(energy.ENERGY_PARTS)}
        d["total"] = _fl(e[i].sum())
        out[mus] = d
    out["all"] = {part: _fl(e[:, k].sum()) for k, part in enumerate(energy.ENERGY_PARTS)}
    out["all"]["total"] = _fl(e.sum())
    return out


def gross_cot(cot_net: float | None, speed: float | None,
              basal: float = BASAL_W_PER_KG) -> float | None:
    """Muscle CoT plus a basal rate: cot + basal / speed [J/(kg m)]."""
    if cot_net is None or speed is None or speed <= 1e-3:
        return None
    return _fl(cot_net + basal / speed)


# ---------------------------------------------------------------------------
# agreement with human curves
# ---------------------------------------------------------------------------
def curve_agreement(model: np.ndarray, human: np.ndarray) -> tuple[float | None,
                                                                  float | None]:
    """(Pearson correlation, RMSE) of two curves on the same samples."""
    a, b = np.asarray(model, float), np.asarray(human, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return None, None
    r = float(np.corrcoef(a[ok], b[ok])[0, 1])
    return _fl(r), _fl(np.sqrt(np.mean((a[ok] - b[ok]) ** 2)))


# ---------------------------------------------------------------------------
# the human-like gait targets of the shipped walk_1p3 gait
# ---------------------------------------------------------------------------
# (name, summary key or callable, lo, hi); None = unbounded on that side
TARGETS = (
    ("no fall", lambda s: 0.0 if s.get("fell") else 1.0, 1.0, None),
    ("steady (3 cm test)", lambda s: 1.0 if s.get("steady") else 0.0, 1.0, None),
    ("forward speed [m/s]", lambda s: (s.get("speed_mps") or [None])[0], 1.25, 1.35),
    ("step width [m]", "step_width_m", 0.05, 0.15),
    ("min lateral ankle gap [m]", "min_lateral_ankle_gap_m", 0.05, None),
    ("ML GRF medial, part of stance", "ml_medial_fraction", 0.70, None),
    ("vGRF loading peak [BW]", "vgrf_loading_peak_bw", 1.0, None),
    ("vGRF push-off peak [BW]", "vgrf_pushoff_peak_bw", 1.0, None),
    ("vGRF mid-stance trough [BW]", "vgrf_midstance_trough_bw", None, 0.9),
    ("AP braking peak [BW]", lambda s: None if s.get("ap_braking_peak_bw") is None
     else -s["ap_braking_peak_bw"], 0.1, None),
    ("AP propulsive peak [BW]", "ap_propulsive_peak_bw", 0.1, None),
    ("knee in its stop, part of the cycle", "knee_stop_fraction", None, 0.10),
    ("stance [% cycle]", "toe_off_pct", 58.0, 66.0),
    ("cadence [steps/min]", "cadence_steps_per_min", 100.0, 120.0),
    ("CoT, muscles [J/(kg m)]", "cot_steady_J_per_kg_m", None, 3.5),
    ("vGRF correlation with human", "grf_vertical_corr", 0.9, None),
    ("AP GRF correlation with human", "grf_ap_corr", 0.85, None),
)


SPEED_TOLERANCE = 0.05  # m/s: the speed target is v_target +- this


def check_targets(summary: dict, v_target: float = 1.3) -> list[dict]:
    """Each target of :data:`TARGETS` for a walk's summary (``summary.json`` of
    ``reflex-mjx simulate``, gait metrics merged): name, value, lo, hi, ok. The speed
    range is ``v_target`` +- :data:`SPEED_TOLERANCE` (1.25-1.35 m/s at 1.3)."""
    rows = []
    for name, key, lo, hi in TARGETS:
        if name.startswith("forward speed"):
            lo, hi = (round(v_target - SPEED_TOLERANCE, 6),
                      round(v_target + SPEED_TOLERANCE, 6))
        v = key(summary) if callable(key) else summary.get(key)
        v = _fl(v)
        ok = v is not None and (lo is None or v >= lo) and (hi is None or v <= hi)
        rows.append({"name": name, "value": v, "lo": lo, "hi": hi, "ok": bool(ok)})
    return rows
