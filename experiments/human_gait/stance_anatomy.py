"""What one leg does over its stance: forces, angles and muscles at every 5 % of stance.

Walks a parameter file alone (``reflex-mjx simulate`` semantics, XLA step), skips the
first --skip seconds, and averages over that leg's complete stances (heel strike to
toe-off) the vertical and fore-aft GRF [BW], the COM height [m], the hip, knee and ankle
angles [deg, clinical signs], the forces of SOL, GAS, TA, VAS, HAM and GLU [N], and the
stimulations of SOL, GAS and TA. Prints a table (and writes it with --out), to read off
where a gait's force shape comes from, e.g. when the heel rises or which muscle holds it.

    python experiments/human_gait/stance_anatomy.py assets/params/walk_1p3.toml \
        --dt 0.00025 --duration 10 --out results/anatomy.txt
"""

import argparse
import sys

import numpy as np

MUSCLE_FORCES = ("SOL", "GAS", "TA", "VAS", "HAM", "GLU")
MUSCLE_STIMS = ("SOL", "GAS", "TA")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params")
    ap.add_argument("--dt", type=float, default=0.0005)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--skip", type=float, default=3.0, help="start-up to leave out [s]")
    ap.add_argument("--side", choices=("left", "right"), default="left")
    ap.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE")
    ap.add_argument("--out", default=None, help="text file for the table")
    args = ap.parse_args(argv)
    if args.dt <= 0 or args.duration <= args.skip or args.skip < 0:
        ap.error("need dt > 0 and duration > skip >= 0")

    from reflex_mjx import api, constants, gait, gaitlab, params, sim
    from reflex_mjx.cli import _parse_sets

    opts = {**params.load_sim_options(args.params), **_parse_sets(args.set)}
    cfg = sim.with_options(sim.SimConfig(), dt=args.dt, **opts)
    res = api.simulate(args.params, duration=args.duration, cfg=cfg,
                       record_every=max(1, int(round(0.001 / args.dt))))
    ev = gait.events(res.record)
    t, rec = ev["t"], ev["rec"]
    s = constants.SIDE_NAMES.index(args.side)
    st = [x for x in gait.stances(ev["heel_strikes"][args.side], ev["toe_offs"][args.side])
          if x[0] > args.skip]
    if not st:
        print(f"no complete {args.side} stance after {args.skip} s "
              f"(fell: {bool(res.summary['fell'])})", file=sys.stderr)
        return 1
    ang = np.degrees(gaitlab.clinical_angles(rec["qpos"]))[:, s]
    ia = {n: i for i, n in enumerate(gaitlab.ANGLES)}
    mi = constants.MUSCLE_INDEX
    cols = {"fz": rec["grf"][:, s, 2] / gait.BODY_WEIGHT,
            "fx": rec["grf"][:, s, 0] / gait.BODY_WEIGHT,
            "com_z": rec["com"][:, 2],
            "hip": ang[:, ia["hip_flexion"]], "knee": ang[:, ia["knee_flexion"]],
            "ankle": ang[:, ia["ankle_dorsiflexion"]]}
    cols.update({"F_" + m: rec["force"][:, s, mi[m]] for m in MUSCLE_FORCES})
    cols.update({"u_" + m: rec["stim"][:, s, mi[m]] for m in MUSCLE_STIMS})
    n = 21
    mean = {k: np.mean([gait.resample(t, y, a, b, n) for a, b in st], axis=0)
            for k, y in cols.items()}
    lines = [f"{args.params}, dt {args.dt} s: {len(st)} {args.side} stances after "
             f"{args.skip} s, mean {np.mean([b - a for a, b in st]):.3f} s; "
             "GRF [BW], COM height [m], angles [deg: flexion, dorsiflexion +], "
             "forces [N], stimulations",
             "stance% " + " ".join(f"{k:>7s}" for k in mean)]
    for i in range(n):
        row = []
        for k in mean:
            x = mean[k][i]
            row.append(f"{x:7.0f}" if k.startswith("F_") else
                       f"{x:7.3f}" if k == "com_z" else f"{x:7.2f}")
        lines.append(f"{100 * i / (n - 1):7.0f} " + " ".join(row))
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
