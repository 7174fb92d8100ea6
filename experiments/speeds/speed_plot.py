"""Cadence, stride length and CoT of the speed gaits against speed, beside human data.

Reads the JSON lines that ``experiments/human_gait/check_gait.py`` writes (one row per
gait file and time step; 20 s walks alone) and draws speeds.png with the human values
of ``../shared/reference/human_gait/normative_scalars.csv`` (cadence 106 +- 7 steps/min
and stride length 1.50 +- 0.15 m at normal pace, 1.20-1.65 m/s, GAITRite adult normals;
117 steps/min and 1.58 m at 1.54 m/s, Murray et al. 1964; net CoT 2.0-2.6 J/(kg m) at
1.25-1.3 m/s; the gross CoT's minimum at 1.34 +- 0.03 m/s).

Speed is the stride speed (stride length / stride time over the analysed strides), the
speed that cadence and stride length belong to. Gaits steady alone are drawn as filled,
joined markers; gaits that walk the 20 s but are not steady as open ones.

    python experiments/speeds/speed_plot.py experiments/speeds/check.jsonl \\
        experiments/speeds/check_walk_1p46.jsonl experiments/speeds/check_walk_0p8.jsonl \\
        --out experiments/speeds/speeds.png
"""

from __future__ import annotations

import argparse
import json
import sys


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rows", nargs="+", help="JSON lines files of check_gait.py")
    ap.add_argument("--dt", type=float, default=0.0005, help="rows of this time step")
    ap.add_argument("--out", default="speeds.png")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for f in args.rows for line in open(f) if line.strip()]
    rows = [r for r in rows if abs(r["dt"] - args.dt) < 1e-12 and not r["summary"]["fell"]]
    # the stride speed (stride length / stride time over the analysed strides): the speed
    # that cadence and stride length belong to; the 20 s mean includes the start
    rows.sort(key=lambda r: r["summary"]["gait_speed_mps"])
    v = [r["summary"]["gait_speed_mps"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    panels = (("cadence_steps_per_min", "cadence [steps/min]",
               [(1.42, 106.1, 0.22, 7.0, "GAITRite normal pace"),
                (1.54, 117.0, 0, 0, "Murray 1964 free speed")]),
              ("stride_length_m", "stride length [m]",
               [(1.42, 1.50, 0.22, 0.15, "GAITRite normal pace"),
                (1.54, 1.58, 0, 0, "Murray 1964 free speed")]),
              ("cot_steady_J_per_kg_m", "CoT, muscles [J/(kg m)]",
               [(1.275, 2.3, 0.025, 0.3, "human net CoT 2.0-2.6")]))
    for ax, (key, label, human) in zip(axes, panels, strict=True):
        y = [r["summary"].get(key) for r in rows]
        st = [bool(r["summary"]["steady"]) for r in rows]
        ax.plot([a for a, k in zip(v, st) if k], [b for b, k in zip(y, st) if k], "o-",
                color="C0", label="model, steady (20 s alone)")
        if not all(st):
            ax.plot([a for a, k in zip(v, st) if not k], [b for b, k in zip(y, st) if not k],
                    "o", mfc="none", color="C0", label="model, walks but not steady")
        for r, vi, yi in zip(rows, v, y, strict=True):
            if yi is not None:
                ax.annotate(r["params"].split("/")[-1].replace(".toml", ""), (vi, yi),
                            fontsize=7, xytext=(3, 3), textcoords="offset points")
        for hv, hy, hxerr, hyerr, name in human:
            ax.errorbar(hv, hy, xerr=hxerr or None, yerr=hyerr or None, fmt="s",
                        color="C3", ms=5, capsize=3, label=name)
        if key.startswith("cot"):
            ax.axvline(1.34, color="C3", ls=":", lw=1, label="human gross CoT minimum")
        ax.set_xlabel("stride speed [m/s]")
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
    fig.suptitle(f"speed gaits at dt {args.dt * 1e3:g} ms (human data: "
                 "../shared/reference/human_gait/normative_scalars.csv)", fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    for r, vi in zip(rows, v, strict=True):
        s = r["summary"]
        print(f"{r['params']}: stride speed {vi:.3f} m/s, steady {s['steady']}, cadence "
              f"{s['cadence_steps_per_min']:.1f}, stride {s['stride_length_m']:.3f} m, CoT "
              f"{s['cot_steady_J_per_kg_m']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
