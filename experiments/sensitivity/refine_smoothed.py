"""Gradient refinement of a walking gait on the smoothed estimator (issue 24), optax.

Objective, on the window of ``--strides`` strides after ``--warmup`` s of a rollout
from the initial state (reflex_mjx.gradient):

    J = CoT + c_1 sqrt((v - v_t)^2 + 0.01^2)

with c_1 = 10 s/m as in SG2013 eq. (6). Each step estimates the smoothed gradients
of speed and CoT from ``--samples`` antithetic pairs (one batched call of the step
kernel), chains them into dJ/dz, and takes an optax adam step on the unit cube of
the search bounds (all 48 parameters). Every iterate is walked for ``--check-s``
seconds at dt 0.5 ms (exact model, C step kernel); a step whose gait is not steady
there, or whose speed leaves v_t +- 0.05 m/s, is rejected and the learning rate
halved. The best accepted iterate is written as ``refined.toml``; re-check it with
``experiments/human_gait/check_gait.py refined.toml --dt 0.0005 0.00025``.

    python experiments/sensitivity/refine_smoothed.py --out results/refine_smoothed
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ASSETS = Path(__file__).resolve().parents[2] / "assets" / "params"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=str(ASSETS / "walk_1p3.toml"))
    ap.add_argument("--out", default="results/refine_smoothed")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--sigma", type=float, default=1e-3)
    ap.add_argument("--lr", type=float, default=2e-3, help="adam step on the unit cube")
    ap.add_argument("--strides", type=float, default=4.0)
    ap.add_argument("--warmup", type=float, default=1.0)
    ap.add_argument("--v-target", type=float, default=1.3)
    ap.add_argument("--aim-speed", type=float, default=None,
                    help="speed v_t of the objective (default --v-target); the band "
                         "check stays at --v-target +- 0.05 m/s")
    ap.add_argument("--check-s", type=float, default=20.0)
    ap.add_argument("--check-starts", type=int, default=4,
                    help="starts of the acceptance walk at dt (the first unperturbed)")
    ap.add_argument("--check-dt", type=float, nargs="*", default=[0.00025],
                    help="further time steps of the acceptance walk [s]")
    args = ap.parse_args(argv)

    import jax.numpy as jnp
    import optax

    from reflex_mjx import api, cache, gradient_cmd, params, sim

    cache.enable_compilation_cache()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = sim.with_options(sim.SimConfig(), **params.load_sim_options(args.params))
    vec = api.load_params(args.params)
    win, stride = gradient_cmd.measure_window(cfg, vec, args.strides, args.warmup)
    ev = gradient_cmd.Evaluator(cfg, win)
    table = ev.table
    walks = gradient_cmd.WalkCheck(cfg, ev.phys, table, args.check_s, args.check_starts,
                                   args.check_dt, args.v_target)

    def check(z):
        r = walks(params.from_unit(z, table)[None])
        return {"steady": bool(r["steady"][0]), "ok": bool(r["ok"][0]),
                "n_steady": int(r["n_steady"][0]), "n_walks": r["n_walks"],
                "fell": bool(r["fell"][0]), "speed": float(r["speed"][0, 0]),
                "speed_min": float(r["speed"][0].min()),
                "speed_max": float(r["speed"][0].max()), "cot": float(r["cot"][0])}

    z = params.to_unit(np.asarray(vec, np.float64), table)
    opt = optax.adam(args.lr)
    state = opt.init(jnp.asarray(z))
    lr_scale = 1.0
    log = []
    best = None
    t_start = time.time()
    for it in range(args.steps + 1):
        t0 = time.time()
        chk = check(z)
        ok = chk.pop("ok")
        g = None
        if it == 0 or ok:
            try:
                g = gradient_cmd.estimate(ev, z, args.samples, args.sigma, seed=it)
            except ValueError as e:  # too many sample pairs fell: a cliff nearby
                print(f"iter {it:3d}  estimate failed: {e}", flush=True)
        accepted = g is not None
        row = {"iter": it, **{f"check_{k}": val for k, val in chk.items()},
               "lr_scale": lr_scale, "accepted": accepted}
        if accepted:
            v, c = g["sample_mean"]
            j, dj = gradient_cmd.objective(
                g, args.v_target if args.aim_speed is None else args.aim_speed)
            row.update({"J": j, "speed_window": v, "cot_window": c,
                        "grad_norm": float(np.linalg.norm(dj)), "fallen": g["fallen"]})
            params.save(out / f"iterate_{it:03d}.toml", params.from_unit(z, table),
                        sim_options=params.load_sim_options(args.params))
            if best is None or j < best["J"]:
                best = {"J": j, "z": z.copy(), "iter": it, "check": chk, "window": (v, c)}
        row["wall_s"] = time.time() - t0
        log.append(row)
        print(f"iter {it:3d}  " + (f"J {row['J']:.4f}  window v {row['speed_window']:.3f} "
                                   f"CoT {row['cot_window']:.3f} | " if accepted else "")
              + f"{args.check_s:g} s: steady {chk['n_steady']}/{chk['n_walks']} v "
              f"{chk['speed_min']:.3f}-{chk['speed_max']:.3f} CoT {chk['cot']:.3f} | "
              + (f"|dJ| {row['grad_norm']:.2f} " if accepted else "rejected ")
              + f"({row['wall_s']:.1f} s)", flush=True)
        (out / "refine.json").write_text(json.dumps({"log": log}, indent=1))
        if it == args.steps:
            break
        if not accepted:  # back to the best iterate, smaller steps
            z = best["z"].copy()
            lr_scale *= 0.5
            state = opt.init(jnp.asarray(z))
            continue
        upd, state = opt.update(jnp.asarray(dj), state)
        z = np.asarray(z + lr_scale * np.asarray(upd), np.float64)
    params.save(out / "refined.toml", params.from_unit(best["z"], table),
                sim_options=params.load_sim_options(args.params))
    first = log[0]
    summary = {"start": args.params, "best_iter": best["iter"], "window": {
        "strides": args.strides, "warmup_s": args.warmup, **stride,
        "horizon_s": win.horizon_s}, "samples": args.samples, "sigma": args.sigma,
        "lr": args.lr, "wall_s": time.time() - t_start,
        "before": {"J": first["J"], "cot_window": first["cot_window"],
                   "check": {k[6:]: first[k] for k in first if k.startswith("check_")}},
        "after": {"J": best["J"], "cot_window": best["window"][1], "check": best["check"]},
        "log": log}
    (out / "refine.json").write_text(json.dumps(summary, indent=1))
    b, a = summary["before"]["check"], summary["after"]["check"]
    print(f"20 s CoT {b['cot']:.3f} -> {a['cot']:.3f} J/(kg m) "
          f"({100 * (a['cot'] / b['cot'] - 1):+.1f} %), speed {b['speed']:.3f} -> "
          f"{a['speed']:.3f} m/s, best iterate {best['iter']} -> {out / 'refined.toml'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
