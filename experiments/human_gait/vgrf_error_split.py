"""Where a gait's stance vGRF departs from the human curve: the squared error per stance phase.

Walks a parameter file alone (XLA step, the file's own [sim_options]), averages both feet's
stance-normalized vertical GRF after the start-up transient (gait.stance_phase_curves,
gaitlab.mean_stance_curves) and
compares it with the Fukuchi 2018 stance curve (reflex_mjx.human.stance_grf): the mean
squared error [BW^2] and its share of the total in each phase, both curves every 5 %, and
their correlation.

    python experiments/human_gait/vgrf_error_split.py experiments/human_gait/runs_1222/vg_w13b_g18.toml
"""

import argparse
import sys

import numpy as np

PHASES = ((0, 10), (10, 40), (40, 60), (60, 90), (90, 101))  # [% stance]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params")
    ap.add_argument("--dt", type=float, default=0.0005)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args(argv)
    if args.dt <= 0 or args.duration <= 0:
        ap.error("--dt and --duration must be positive")

    from reflex_mjx import api, cli, gait, gaitlab, human, sim

    cfg = sim.with_options(sim.SimConfig(), dt=args.dt, **cli.file_options(args.params, sets=[]))
    res = api.simulate(args.params, args.duration, cfg,
                       record_every=max(1, round(0.002 / args.dt)))
    curves = gait.stance_phase_curves(res.record)
    mean = gaitlab.mean_stance_curves(curves)  # both feet, as gait.metrics weights them
    if mean is None:
        print(f"no complete stance after the transient (fell: {bool(res.summary['fell'])})",
              file=sys.stderr)
        return 1
    fz = mean["fz"]
    h = human.stance_grf(101)["fz"]
    err = (fz - h) ** 2
    print(f"{args.params}, dt {args.dt} s, {args.duration} s alone: {mean['n']} stances, "
          f"left mean {curves['left']['duration_s']:.3f} s")
    for a, b in PHASES:
        print(f"  {a:3d}-{min(b, 100):3d} % stance: mean squared error {err[a:b].mean():.4f} BW^2,"
              f" share {err[a:b].sum() / err.sum():.2f}")
    print("  model [BW], every 5 %:", np.round(fz[::5], 2).tolist())
    print("  human [BW], every 5 %:", np.round(h[::5], 2).tolist())
    r, _ = gaitlab.curve_agreement(fz, h)  # summary.json's grf_vertical_corr
    print(f"  correlation {r:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
