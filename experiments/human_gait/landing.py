"""How much of a gait's vertical-GRF mismatch lies in the landing, and how the leg lands.

For each parameter file: a 20 s walk alone (model options from the file's [sim_options]),
the stance-mean vertical GRF against the human curve (Fukuchi 2018 mean, as in
``gait.metrics``), and

- r: the correlation over the whole stance (``grf_vertical_corr``);
- r_late: the correlation over stance from ``--split`` % on (the landing left out);
- r_if_landed: the whole-stance correlation with the model's first ``--split`` % replaced
  by the human curve (what a human-like landing alone would give, the rest unchanged);
- at every touchdown of the steady strides (mean, SD): knee flexion, ankle dorsiflexion,
  whether the ankle is in its dorsiflexion stop, TA activation, and the foot's forward
  and downward heel speed.

Its sibling ``vgrf_error_split.py`` gives the squared error per stance phase instead.
``--set`` walks every file under a changed model option (the file's own options, then
these), ``--plot`` draws the stance-mean vertical and fore-aft GRF of every file with the
human curves.

    python experiments/human_gait/landing.py assets/params/walk_doublehump.toml \
        assets/params/walk_1p3.toml --dt 0.0005 --out results/landing.jsonl
    python experiments/human_gait/landing.py assets/params/walk_1p3.toml \
        --set contact.normal_stiffness_scale=0.7 --plot results/landing_soft.png
"""

import argparse
import json
import math
import time


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params", nargs="+")
    ap.add_argument("--dt", type=float, default=0.0005)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--split", type=float, default=20.0,
                    help="the landing: stance from 0 to this %% [%%]")
    ap.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE",
                    help="a model option for every file (after the file's own)")
    ap.add_argument("--out", default=None, help="JSON lines file")
    ap.add_argument("--plot", default=None, help="PNG of the stance-mean GRF curves")
    args = ap.parse_args(argv)
    if not 0.0 < args.split < 100.0:
        ap.error("--split must lie between 0 and 100 %")
    import numpy as np

    from reflex_mjx import api, cli, constants, gait, gaitlab, human, joints, sim

    ta = constants.MUSCLE_INDEX["TA"]
    knee, ankle = gaitlab.ANGLES.index("knee_flexion"), gaitlab.ANGLES.index(
        "ankle_dorsiflexion")
    # the ankle's dorsiflexion stop (paper phi_low) as a clinical dorsiflexion angle
    dorsi_stop = math.pi / 2 - float(joints.default_limit_params().lo[constants.ANKLE])
    rows, drawn = [], []
    for path in args.params:
        opts = cli.file_options(path, sets=args.set)
        cfg = sim.with_options(sim.SimConfig(), dt=args.dt, **opts)
        t0 = time.time()
        res = api.simulate(path, duration=args.duration, cfg=cfg,
                           record_every=max(1, round(0.002 / args.dt)))
        rec = gait.alive_record(res.record)
        curves = gait.stance_phase_curves(res.record)
        mean_c = gaitlab.mean_stance_curves(curves)
        row = {"params": path, "dt": args.dt, "split_pct": args.split, "options": opts,
               "fell": bool(res.summary.get("fell")),
               "fall_time_s": res.summary.get("fall_time_s"), "wall_s": None}
        if mean_c is not None:
            hum = human.stance_grf(n=curves["pct"].size)["fz"]
            pct, fz = mean_c["pct"], mean_c["fz"]
            late = pct >= args.split
            landed = np.where(late, fz, hum)
            row["r"] = gaitlab.curve_agreement(fz, hum)[0]
            row["r_late"] = gaitlab.curve_agreement(fz[late], hum[late])[0]
            row["r_if_landed"] = gaitlab.curve_agreement(landed, hum)[0]
            drawn.append((path, row["fell"], mean_c))
        # leg state at the touchdowns of the stances the curves used
        t = rec["t"]
        ang = gaitlab.clinical_angles(rec["qpos"])            # (n, 2, 4)
        heels = gait.site_positions(rec["qpos"], ("heel_l", "heel_r"))  # (n, 2, 3) [m]
        hv = np.gradient(heels, t, axis=0)
        td = {"knee_deg": [], "ankle_deg": [], "ankle_in_stop": [], "ta_act": [],
              "heel_vx": [], "heel_vz": []}
        for s, name in enumerate(constants.SIDE_NAMES):
            for hs, _ in curves[name]["stances"]:
                i = int(np.searchsorted(t, hs))
                if i >= t.size:
                    continue
                td["knee_deg"].append(math.degrees(ang[i, s, knee]))
                td["ankle_deg"].append(math.degrees(ang[i, s, ankle]))
                td["ankle_in_stop"].append(float(ang[i, s, ankle] >= dorsi_stop))
                td["ta_act"].append(float(rec["act"][i, s, ta]))
                j = max(i - 1, 0)  # the sample before the foot is loaded
                td["heel_vx"].append(float(hv[j, s, 0]))
                td["heel_vz"].append(float(hv[j, s, 2]))
        row["touchdown"] = {k: ([float(np.mean(v)), float(np.std(v))] if v else None)
                            for k, v in td.items()}
        row["n_touchdowns"] = len(td["knee_deg"])
        row["wall_s"] = time.time() - t0
        rows.append(row)
        tdm = {k: (None if v is None else round(v[0], 3)) for k, v in row["touchdown"].items()}
        fell = f"falls at {row['fall_time_s']:.1f} s" if row["fell"] else "walks"
        print(f"== {path} dt {args.dt}: {fell}; r {row.get('r')}, r from {args.split:g} % "
              f"{row.get('r_late')}, r with a human landing {row.get('r_if_landed')}; "
              f"touchdown means ({row['n_touchdowns']}): {tdm} ({row['wall_s']:.0f} s)",
              flush=True)
    if args.plot and drawn:
        plot_curves(drawn, args.set, args.plot)
    if args.out:
        with open(args.out, "a") as f:
            for row in rows:
                f.write(json.dumps(row) + "\n")


def plot_curves(drawn, sets, out):
    """Stance-mean vertical and fore-aft GRF of each file against the human mean."""
    import os

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from reflex_mjx import human

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for path, fell, c in drawn:
        label = os.path.basename(path) + (" (falls)" if fell else "")
        ax[0].plot(c["pct"], c["fz"], label=label)
        ax[1].plot(c["pct"], c["fx"])
    hum = human.stance_grf(n=101)
    ax[0].plot(hum["pct"], hum["fz"], "k--", label="human (Fukuchi 2018)")
    ax[1].plot(hum["pct"], hum["fx"], "k--")
    ax[0].set_ylabel("vertical GRF [BW]")
    ax[1].set_ylabel("fore-aft GRF [BW]")
    for a in ax:
        a.set_xlabel("stance [%]")
    ax[0].legend(fontsize=7)
    if sets:
        fig.suptitle(" ".join(sets), fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")


if __name__ == "__main__":
    raise SystemExit(main())
