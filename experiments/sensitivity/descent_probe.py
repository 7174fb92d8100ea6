"""Is there a steady descent step? Line search along the smoothed descent direction of
J = CoT + c_1 sqrt((v - v_t)^2 + 0.01^2) against random directions (issue 24).

The smoothed gradient (reflex_mjx.gradient, K pairs) gives the direction d = -dJ/dz /
|dJ/dz| on the unit cube; the gait is then walked for 20 s at z + alpha d for each
step length alpha (Euclidean, unit cube) and, as a control, along --random random unit
directions of the same lengths. Every point is walked unperturbed at dt 0.5 ms and
0.25 ms and from 4 starts moved by 1 % of the initial-condition ranges (C step kernel,
one batch). Writes descent_probe.json and prints, per alpha, the 20 s CoT and speed
along d and the steady fraction along d and the random directions.

    python experiments/sensitivity/descent_probe.py --out experiments/sensitivity/descent_probe
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ASSETS = Path(__file__).resolve().parents[2] / "assets" / "params"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=str(ASSETS / "walk_1p3.toml"))
    ap.add_argument("--out", default="results/descent_probe")
    ap.add_argument("--samples", type=int, default=1024)
    ap.add_argument("--alphas", type=float, nargs="+",
                    default=[0.001, 0.002, 0.005, 0.01, 0.02, 0.05])
    ap.add_argument("--random", type=int, default=16)
    ap.add_argument("--v-target", type=float, default=1.3)
    args = ap.parse_args(argv)
    from reflex_mjx import api, cache, gradient_cmd, params, sim

    cache.enable_compilation_cache()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = sim.with_options(sim.SimConfig(), **params.load_sim_options(args.params))
    vec = api.load_params(args.params)
    win, _ = gradient_cmd.measure_window(cfg, vec, 4.0, 1.0)
    ev = gradient_cmd.Evaluator(cfg, win)
    table = ev.table
    z0 = params.to_unit(np.asarray(vec, np.float64), table)
    g = gradient_cmd.estimate(ev, z0, args.samples, 1e-3)
    v, c = g["sample_mean"]
    _, dj = gradient_cmd.objective(g, args.v_target)
    d = -dj / np.linalg.norm(dj)
    rng = np.random.default_rng(3)
    rand = rng.standard_normal((args.random, len(z0)))
    rand /= np.linalg.norm(rand, axis=1, keepdims=True)
    dirs = np.concatenate([d[None], rand])  # row 0: the descent direction
    pts = np.array([z0 + a * u for a in args.alphas for u in dirs])  # (A * D, 48)
    # the refinement's acceptance walks (4 moved starts here: 5 walks at 0.5 ms)
    r = gradient_cmd.WalkCheck(cfg, ev.phys, table, 20.0, 5, (0.00025,), args.v_target)(
        params.from_unit(pts, table))
    ok = r["ok"].reshape(len(args.alphas), len(dirs))
    cot = r["cot"].reshape(len(args.alphas), len(dirs))
    sp = r["speed"].reshape(len(args.alphas), len(dirs), 2)
    rows = []
    print(f"start: window v {v:.3f} CoT {c:.3f}; |dJ/dz| {np.linalg.norm(dj):.1f}")
    for i, a in enumerate(args.alphas):
        row = {"alpha": a, "descent_ok": bool(ok[i, 0]), "descent_cot": float(cot[i, 0]),
               "descent_speed": sp[i, 0].tolist(),
               "random_ok_fraction": float(ok[i, 1:].mean()),
               "random_cot_median": float(np.median(cot[i, 1:]))}
        rows.append(row)
        print(f"alpha {a:6.3f}: descent {'ok ' if row['descent_ok'] else 'NO '} CoT "
              f"{row['descent_cot']:.3f} v {sp[i, 0, 0]:.3f}/{sp[i, 0, 1]:.3f} | random: "
              f"{100 * row['random_ok_fraction']:.0f} % ok, CoT median "
              f"{row['random_cot_median']:.3f}", flush=True)
    (out / "descent_probe.json").write_text(json.dumps({
        "params": args.params, "samples": args.samples, "window": [v, c],
        "grad_norm": float(np.linalg.norm(dj)), "rows": rows,
        "criterion": "unperturbed walk steady at 0.5 and 0.25 ms with speed in "
                     "v_t +- 0.05 m/s, and no fall from 4 moved starts (20 s each)"},
        indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
