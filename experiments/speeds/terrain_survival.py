"""How steep a ramp and how high a step each gait walks onto (issue 23, item 4): every
gait walks 20 s on level ground that turns into a ramp (rise over run -10 % ... +10 %)
or a step (-10 ... +10 cm) a few metres ahead, each from two distances (the walker
meets the feature at two phases of its gait). All gaits x terrains are one batched
call of the C step kernel (each walker carries its own terrain, SimState.terrain).

    python experiments/speeds/terrain_survival.py --out experiments/speeds/terrain

writes terrain_survival.json (one row per walker) and terrain_survival.png, and prints
per gait the steepest ramps and highest steps survived by every start.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

GAITS = ["assets/params/walk_1p3.toml", "assets/params/walk_1p0.toml",
         "experiments/robustness/push_set/walk_1p3_push.toml"]  # one model (shanks)
LEVELS = [-0.10, -0.05, -0.03, -0.02, -0.01, 0.01, 0.02, 0.03, 0.05, 0.10]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", nargs="+", default=GAITS)
    ap.add_argument("--ramps", type=float, nargs="+", default=LEVELS,
                    help="ramp rise over run")
    ap.add_argument("--steps", type=float, nargs="+", default=LEVELS, help="step heights [m]")
    ap.add_argument("--at", type=float, nargs="+", default=[3.0, 3.35],
                    help="distances of the ramp / step from the start [m]")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--step-kernel", default="auto")
    ap.add_argument("--out", default="terrain")
    args = ap.parse_args(argv)
    import numpy as np

    from reflex_mjx import cache, params, scenario, sim

    cache.enable_compilation_cache()
    opts = params.load_sim_options(args.params[0])
    for p in args.params[1:]:
        if params.load_sim_options(p) != opts:
            raise SystemExit(f"{p}: other model options than {args.params[0]} (one batch)")
    cfg = sim.with_options(sim.SimConfig(), **opts)
    terrains = [("level", 0.0, None)]
    terrains += [("ramp", r, x) for r in args.ramps for x in args.at]
    terrains += [("step", h, x) for h in args.steps for x in args.at]
    scs, vecs, rows = [], [], []
    for p in args.params:
        v = params.load(p)
        for kind, size, at in terrains:
            if kind == "level":
                sc = scenario.Scenario()  # the batch has terrains: it carries its own
            elif kind == "ramp":
                sc = scenario.Scenario(ramp_start_m=at, ramp_slope=size)
            else:
                sc = scenario.Scenario(step_at_m=at, step_height_m=size)
            scs.append(sc)
            vecs.append(v)
            rows.append({"params": p, "terrain": kind, "size": size, "at_m": at})
    t0 = time.time()
    out = scenario.run_scenarios(np.stack(vecs), cfg, scs, args.duration, args.step_kernel)
    wall = time.time() - t0
    print(f"{len(scs)} walkers x {args.duration} s in one call: {wall:.1f} s", flush=True)
    for k, r in enumerate(rows):
        r.update(t_walk_s=float(out["t_walk"][k]), fell=bool(out["fell"][k]),
                 distance_m=float(out["distance_m"][k][0]))
    summary = {}
    for p in args.params:
        mine = [r for r in rows if r["params"] == p]
        level = next(r for r in mine if r["terrain"] == "level")

        def survived(kind, size, mine=mine):
            return all(not r["fell"] for r in mine if r["terrain"] == kind
                       and r["size"] == size)

        s = {"level_survives": not level["fell"]}
        for kind, vals in (("ramp", args.ramps), ("step", args.steps)):
            # the steepest of an unbroken run from the gentlest up (down)
            s[f"{kind}_up_max"] = _run_end(sorted(v for v in vals if v > 0),
                                           lambda v, kind=kind: survived(kind, v))
            s[f"{kind}_down_max"] = _run_end(sorted((v for v in vals if v < 0), reverse=True),
                                             lambda v, kind=kind: survived(kind, v))
        summary[p] = s
        print(f"{p:55s} level {'walks' if s['level_survives'] else 'FALLS'}; ramps up to "
              f"{_pct(s['ramp_up_max'])} / down to {_pct(s['ramp_down_max'])}; steps up "
              f"{_cm(s['step_up_max'])} / down {_cm(s['step_down_max'])}", flush=True)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "terrain_survival.json").write_text(json.dumps(
        {"duration_s": args.duration, "at_m": args.at, "wall_s": wall, "n_walkers": len(scs),
         "summary": summary, "rows": rows}, indent=1))
    _plot(out_dir / "terrain_survival.png", rows, args)
    return 0


def _run_end(order, ok):
    """The last value of ``order`` before the first for which ``ok`` is false (None:
    the first already fails)."""
    last = None
    for v in order:
        if not ok(v):
            break
        last = v
    return last


def _pct(v):
    return "none" if v is None else f"{100 * v:+.0f} %"


def _cm(v):
    return "none" if v is None else f"{100 * v:+.0f} cm"


def _plot(path, rows, args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    for ax, kind, vals, scale, unit in ((axes[0], "ramp", args.ramps, 100, "ramp [% grade]"),
                                        (axes[1], "step", args.steps, 100, "step [cm]")):
        for p in args.params:
            t = [np.mean([r["t_walk_s"] for r in rows if r["params"] == p
                          and r["terrain"] == kind and r["size"] == v]) for v in vals]
            ax.plot(np.array(vals) * scale, t, "o-", label=Path(p).stem)
        ax.set_xlabel(unit)
        ax.axhline(args.duration, color="0.7", lw=0.8)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"time walked of {args.duration:g} s (mean over starts)")
    axes[1].legend(fontsize=8)
    fig.suptitle(f"level ground, then a ramp or a step {' / '.join(map(str, args.at))} m "
                 "ahead", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
