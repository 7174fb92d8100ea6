"""Re-simulate parameter files alone and check them against the human-like targets.

For each file and each time step: a 20 s walk (``reflex-mjx simulate`` semantics), the
gait metrics, and the targets of ``reflex_mjx.gaitlab.TARGETS``. Writes one JSON
line per (file, dt) and prints a table.

    python experiments/human_gait/check_gait.py assets/params/walk_1p3.toml \
        --dt 0.0005 0.00025 --out results/check.jsonl [--set contact.legs=none]

The model options come from each file's [sim_options] table, then --set.
"""

import argparse
import json
import sys
import time


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params", nargs="+")
    ap.add_argument("--dt", type=float, nargs="+", default=[0.0005])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE")
    ap.add_argument("--slope", type=float, default=0.0,
                    help="walk on an incline of this rise over run (+ uphill)")
    ap.add_argument("--v-target", type=float, default=1.3,
                    help="the speed target is this +- 0.05 m/s")
    ap.add_argument("--out", default=None, help="JSON lines file")
    args = ap.parse_args(argv)
    import math

    from reflex_mjx import api, gait, gaitlab, params, sim
    from reflex_mjx.cli import _parse_sets

    rows = []
    for dt in args.dt:
        every = max(1, int(round(0.002 / dt)))
        for path in args.params:
            opts = {**params.load_sim_options(path), **_parse_sets(args.set)}
            cfg = sim.with_options(sim.SimConfig(), dt=dt, **opts)
            t0 = time.time()
            res = api.simulate(path, duration=args.duration, cfg=cfg, record_every=every,
                               phys=sim.default_phys(slope=math.atan(args.slope)))
            s = dict(res.summary)
            s.update(gait.metrics(res.record, cfg))
            checks = gaitlab.check_targets(s, v_target=args.v_target)
            row = {"params": path, "dt": dt, "options": opts, "slope": args.slope,
                   "v_target": args.v_target, "wall_s": time.time() - t0,
                   "n_ok": sum(c["ok"] for c in checks), "n_targets": len(checks),
                   "checks": checks,
                   "summary": {k: v for k, v in s.items()
                               if k not in ("heel_strikes", "toe_offs")}}
            rows.append(row)
            print(f"== {path} dt {dt}: {row['n_ok']}/{len(checks)} targets met "
                  f"({row['wall_s']:.0f} s)", flush=True)
            for c in checks:
                v = "None" if c["value"] is None else f"{c['value']:.3f}"
                print(f"   {'ok ' if c['ok'] else 'NO '} {c['name']:38s} {v:>8s}  "
                      f"[{c['lo']}, {c['hi']}]")
            append_row(args.out, row)
    return 0


def append_row(path, row):
    """Append one JSON line to ``path`` (nothing when path is None), with the CPU it
    was computed on (the walks' float rounding depends on it): a run that stops
    keeps every row written before it."""
    if path:
        from reflex_mjx.kernels import c as ckernel

        with open(path, "a") as f:
            f.write(json.dumps({**row, "cpu": ckernel.cpu_name()}) + "\n")


if __name__ == "__main__":
    sys.exit(main())
