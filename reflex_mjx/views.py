"""Frontal and top views of a recorded walk, and joint angles against human data.

* :func:`plot_views`: frontal stick figures over one steady stride (seen from
  behind, in the trunk's heading frame), the top view of the footprints at every
  heel strike, and the lateral ankle positions over the walk (where legs that
  pass through each other show up at once).
* :func:`plot_angles`: hip flexion, hip adduction, knee flexion and ankle
  dorsiflexion over the gait cycle (mean +- SD per leg) against the Fukuchi 2018
  1.2 m/s means.

Angles and lengths are SI inside; the figures label degrees and centimetres,
converted here for display only.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from reflex_mjx import constants, gait, gaitlab

SIDE_COLORS = ("tab:blue", "tab:red")
N_FRONTAL = 8  # frontal frames over one stride
TOP_SPAN = 2.5  # [m] of the walk's end in the top view
FOOT_SITES = tuple(f"{e}_{s}" for s in constants.SIDES
                   for e in ("heel_in", "heel_out", "ball_out", "ball_in"))
FRONT_SITES = ("trunk_top",) + tuple(f"{e}_{s}" for s in constants.SIDES
                                     for e in ("hip", "knee", "ankle"))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _frame(fwd: np.ndarray) -> np.ndarray:
    """2x2 rotation taking world xy to (forward, left) of a unit heading."""
    f = fwd / max(float(np.linalg.norm(fwd)), 1e-9)
    return np.array([[f[0], f[1]], [-f[1], f[0]]])


def plot_views(path, record, m: dict, title: str = "") -> Path:
    """Frontal stick figures, top-view footprints and lateral ankle paths."""
    plt = _plt()
    ev = gait.events(record)
    t, r = ev["t"], ev["rec"]
    fig = plt.figure(figsize=(14, 9))
    gs = fig.add_gridspec(2, 2, height_ratios=(1.0, 1.0), width_ratios=(1.25, 1.0))
    ax_f = fig.add_subplot(gs[0, :])
    ax_t = fig.add_subplot(gs[1, 0])
    ax_l = fig.add_subplot(gs[1, 1])
    hs = ev["heel_strikes"]["right"]
    sel = [x for x in hs if t.size and x >= t[0] + gait.TRANSIENT_S]
    if len(sel) >= 2 or len(hs) >= 2:
        a, b = (sel[-2], sel[-1]) if len(sel) >= 2 else (hs[-2], hs[-1])
    elif t.size:
        a, b = float(t[0]), float(t[-1])
    else:
        a = b = None
    if a is not None and t.size:
        tq = np.linspace(a, b, N_FRONTAL, endpoint=False)
        idx = [int(np.argmin(np.abs(t - x))) for x in tq]
        pos = gait.site_positions(r["qpos"][idx], FRONT_SITES)
        fwd = gait.heading(r["qpos"][idx])
        on = ev["on"][idx]
        for k in range(len(idx)):
            R = _frame(fwd[k])
            hips = 0.5 * (pos[k, 1] + pos[k, 4])
            rel = (pos[k, :, :2] - hips[:2]) @ R.T  # (forward, left)
            y = -rel[:, 1] + 0.6 * k  # seen from behind: left on the left
            z = pos[k, :, 2]
            ax_f.plot([y[0], 0.5 * (y[1] + y[4])], [z[0], 0.5 * (z[1] + z[4])],
                      color="0.3", lw=3)
            ax_f.plot([y[1], y[4]], [z[1], z[4]], color="0.3", lw=3)
            for s in range(2):
                j = 1 + 3 * s
                ax_f.plot(y[j:j + 3], z[j:j + 3], color=SIDE_COLORS[s], lw=2.5,
                          marker="o", ms=3)
                if on[k, s]:
                    ax_f.plot(y[j + 2], 0.0, "^", color=SIDE_COLORS[s], ms=6)
            ax_f.text(0.6 * k, -0.12, f"{100 * (tq[k] - a) / (b - a):.0f} %",
                      ha="center", fontsize=8)
        ax_f.axhline(0.0, color="k", lw=0.8)
        ax_f.set_aspect("equal")
        ax_f.set_ylim(-0.2, 1.9)
        ax_f.set_xlim(-0.45, 0.6 * (N_FRONTAL - 1) + 0.45)
        ax_f.set_xticks([])
        ax_f.set_ylabel("height [m]")
    ax_f.set_title("Frontal view from behind over one stride (right heel strike = 0 %); "
                   "left leg blue, right leg red; triangles: foot on the ground",
                   fontsize=9)
    # top view: footprints at heel strikes in the world frame, last 4 m
    if t.size:
        strikes = sorted((x, s) for s, n in enumerate(constants.SIDE_NAMES)
                         for x in ev["heel_strikes"][n])
        x_end = float(r["com"][-1, 0])
        for x, s in strikes:
            i = int(np.argmin(np.abs(t - (x + 0.1))))  # foot flat just after the strike
            pts = gait.site_positions(r["qpos"][i], FOOT_SITES[4 * s: 4 * s + 4])
            if pts[:, 0].max() < x_end - TOP_SPAN:
                continue
            poly = np.vstack([pts[:, :2], pts[:1, :2]])
            ax_t.plot(poly[:, 0], poly[:, 1], color=SIDE_COLORS[s], lw=1.5)
        sl = r["com"][:, 0] >= x_end - TOP_SPAN
        ax_t.plot(r["com"][sl, 0], r["com"][sl, 1], color="0.4", lw=1, label="COM")
        yc = float(np.mean(r["com"][sl, 1])) if sl.any() else 0.0
        ax_t.set_ylim(yc - 0.3, yc + 0.3)
        ax_t.set_xlim(x_end - TOP_SPAN - 0.3, x_end + 0.3)
        ax_t.set_aspect("equal")
        ax_t.grid(alpha=0.3)
        ax_t.legend(fontsize=8, loc="upper left")
    ax_t.set_xlabel("x [m]")
    ax_t.set_ylabel("y [m] (left +)")
    sw = m.get("step_width_m")
    ax_t.set_title(f"Top view, last {TOP_SPAN:g} m: footprints just after each heel strike"
                   + (f"; step width {100 * sw:.1f} cm (human 10.9 \u00b1 2.7)"
                      if sw is not None else ""), fontsize=9)
    # lateral ankle positions over the walk in the heading frame
    if t.size:
        ank = gait.site_positions(r["qpos"], ("ankle_l", "ankle_r"))
        fwd = gait.progression(t, t, r["com"])
        left = np.stack([-fwd[:, 1], fwd[:, 0]], -1)
        mid = 0.5 * (ank[:, 0, :2] + ank[:, 1, :2])
        gap = gaitlab.lateral_ankle_gap(ank, fwd)
        for s in range(2):
            lat = np.sum((ank[:, s, :2] - mid) * left, -1)
            ax_l.plot(t, 100 * lat, color=SIDE_COLORS[s], lw=1,
                      label=f"{constants.SIDE_NAMES[s]} ankle")
        ax_l.plot(t, 100 * gap, color="k", lw=0.8, alpha=0.6, label="gap (left - right)")
        ax_l.axhline(0.0, color="0.5", lw=0.6)
        ax_l.legend(fontsize=8, loc="upper right")
    g = m.get("min_lateral_ankle_gap_m")
    ax_l.set_title("Lateral ankle positions across the line of progression [cm]\n"
                   + (f"min gap while passing, single support: {100 * g:.1f} cm; "
                      if g is not None else "")
                   + "gap < 0: the legs have crossed",
                   fontsize=9)
    ax_l.set_xlabel("time [s]")
    ax_l.set_ylabel("lateral position [cm]")
    ax_l.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_angles(path, record, m: dict, human: dict, title: str = "") -> Path:
    """Joint angles over the gait cycle, model per leg vs. the human means."""
    plt = _plt()
    cyc = gait.gait_cycle_curves(record)
    pct = cyc["pct"]
    labels = ("hip flexion", "hip adduction", "knee flexion", "ankle dorsiflexion")
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    corr = m.get("joint_angle_corr") or {}
    for k, (a, lab) in enumerate(zip(gaitlab.ANGLES, labels, strict=True)):
        ax = axes.flat[k]
        for s, name in enumerate(constants.SIDE_NAMES):
            d = cyc[name]
            if d["n"] == 0:
                continue
            mu, sd = np.degrees(d["angles"][:, k]), np.degrees(d["angles_sd"][:, k])
            ax.fill_between(pct, mu - sd, mu + sd, color=SIDE_COLORS[s], alpha=0.15, lw=0)
            ax.plot(pct, mu, color=SIDE_COLORS[s], lw=1.8, label=f"model {name} "
                    f"(n={d['n']})")
            if d["toe_off_pct"] is not None:
                ax.axvline(d["toe_off_pct"], color=SIDE_COLORS[s], ls=":", lw=1)
        ax.plot(human["pct"], np.degrees(human[a]), "k--", lw=1.5,
                label="human, Fukuchi 2018 (1.2 m/s)")
        r = corr.get(a)
        ax.set_title(lab + (f"  (r = {r:.2f})" if r is not None else ""), fontsize=10)
        ax.set_ylabel("[deg] (+ as named)")
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("gait cycle [%] (heel strike to heel strike)")
    fig.suptitle("Joint angles over the gait cycle, mean \u00b1 SD over strides"
                 + (f"\n{title}" if title else ""), fontsize=10)
    fig.text(0.01, 0.005, "Model hip angles are relative to the trunk (the model has "
             "no pelvis); dotted: model toe-off. Human: Fukuchi, Fukuchi & Duarte 2018, "
             "PeerJ 6:e4640.", fontsize=7)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def degrees(x: float | None) -> float | None:
    """Radians to degrees for display (None stays None)."""
    return None if x is None else math.degrees(x)
