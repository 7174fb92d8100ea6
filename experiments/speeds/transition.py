"""Speed transitions: switch between the speed gaits at heel strikes (issue 23, item 3).

Walks one walker through a schedule of parameter files (each taking over at the first
heel strike after its time, reflex_mjx.transition) and writes transition.json (switch
times, per-segment speeds, fall) and transition.png (the COM speed trace, its
stride-averaged speed and the targets).

    python experiments/speeds/transition.py --out results/transition \\
        --schedule 0:assets/params/walk_1p3.toml:1.3 \\
                   10:experiments/speeds/transition_sets/walk_1p0_from1p3.toml:1.0 \\
                   20:assets/params/walk_1p3.toml:1.3 --duration 30

``--ramp K:EVERY`` blends each switch over K sets (linear in the parameter vector), each
taking over at the first heel strike after its time, EVERY seconds apart.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--schedule", nargs="+", required=True, metavar="T:FILE:V",
                    help="switch time [s], parameter file, its target speed [m/s]")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--dt", type=float, default=0.0005)
    ap.add_argument("--out", default="results/transition")
    ap.add_argument("--ramp", default=None, metavar="K:EVERY",
                    help="blend each switch over K heel-strike switches EVERY seconds apart: "
                         "set k of K is old + k/K (new - old), the last the new set itself "
                         "(default: one switch)")
    args = ap.parse_args(argv)
    ramp_k, ramp_every = 1, 0.0
    if args.ramp is not None:
        try:
            k_txt, e_txt = args.ramp.split(":")
            ramp_k, ramp_every = int(k_txt), float(e_txt)
        except ValueError:
            ap.error(f"--ramp expects K:EVERY, got {args.ramp!r}")
        if ramp_k < 1 or ramp_every <= 0.0:
            ap.error(f"--ramp needs K >= 1 and EVERY > 0, got {args.ramp!r}")
    from reflex_mjx import cache, params, sim, transition

    cache.enable_compilation_cache()
    entries = []
    for it in args.schedule:
        try:
            t, rest = it.split(":", 1)
            path, v = rest.rsplit(":", 1)
            entries.append((float(t), path, float(v)))
        except ValueError:
            ap.error(f"--schedule expects T:FILE:V, got {it!r}")
    opts = params.load_sim_options(entries[0][1])
    for _, path, _ in entries[1:]:
        if params.load_sim_options(path) != opts:
            ap.error(f"{path} was found under other model options than {entries[0][1]}")
    cfg = sim.with_options(sim.SimConfig(), dt=args.dt, **opts)
    try:
        sched = transition.ramp_schedule([(t, params.load(p)) for t, p, _ in entries],
                                         ramp_k, ramp_every)
    except ValueError as e:
        ap.error(str(e))
    if sched[-1][0] >= args.duration:
        ap.error(f"the last ramp set is due at {sched[-1][0]} s, after the walk's end")
    # one switch per walked segment: a ramp's segments are no longer than its spacing
    r = transition.simulate_schedule(sched, args.duration, cfg,
                                     segment_s=min(2.0, ramp_every) if ramp_k > 1 else 2.0)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = {"schedule": [{"t_s": t, "params": p, "v_target": v} for t, p, v in entries],
           "ramp": None if args.ramp is None else {"sets": ramp_k, "every_s": ramp_every},
           "switch_times_s": r["switch_times_s"], "fell": r["fell"],
           "fall_time_s": r["fall_time_s"], "segment_speeds_mps": r["segment_speeds_mps"],
           "dt": args.dt, "duration_s": args.duration}
    (out / "transition.json").write_text(json.dumps(res, indent=1))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, x = r["t"], r["com"][:, 0]
    hs = np.array(sorted(r["heel_strikes"]["left"]))
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.plot(t, np.gradient(x, t), color="0.75", lw=0.6, label="COM forward speed")
    if len(hs) > 1:
        ix = np.searchsorted(t, hs)
        v_str = np.diff(x[ix]) / np.diff(hs)
        ax.step(hs[1:], v_str, where="pre", color="C0", lw=1.8, label="per stride (left heel strikes)")
    tt = [e[0] for e in entries] + [args.duration]
    for k, (t0, _, v) in enumerate(entries):
        ax.hlines(v, t0, tt[k + 1], colors="C3", linestyles="--", lw=1)
    for ts in r["switch_times_s"]:
        ax.axvline(ts, color="C2", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("forward speed [m/s]")
    ax.set_ylim(0.4, 2.2)
    ax.set_title("speed transitions by switching parameter sets at heel strikes"
                 + (f", each in a ramp of {ramp_k} sets {ramp_every:g} s apart"
                    if ramp_k > 1 else "")
                 + (f" (fell at {r['fall_time_s']:.1f} s)" if r["fell"] else ""))
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "transition.png", dpi=110)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
