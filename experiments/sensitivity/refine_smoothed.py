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
import math
import sys
import time
from pathlib import Path

import numpy as np

ASSETS = Path(__file__).resolve().parents[2] / "assets" / "params"
C1 = 10.0  # s/m, SG2013 eq. (6)


def objective(speed, cot, v_t):
    return cot + C1 * math.sqrt((speed - v_t) ** 2 + 1e-4)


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

    import jax
    import jax.numpy as jnp
    import optax

    from reflex_mjx import api, cache, gradient_cmd, params, population, sim
    from reflex_mjx.kernels import select

    cache.enable_compilation_cache()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = sim.with_options(sim.SimConfig(), **params.load_sim_options(args.params))
    vec = api.load_params(args.params)
    win, stride = gradient_cmd.measure_window(cfg, vec, args.strides, args.warmup)
    ev = gradient_cmd.Evaluator(cfg, win)
    table = ev.table
    # the acceptance check: the iterate from its own start and from --check-starts - 1
    # starts moved by 1 % of the initial-condition ranges at dt, and unperturbed at
    # each --check-dt; every walk must be steady within v_t +- 0.05 m/s
    offsets = population.replica_offsets(table, args.check_starts, 0.01, seed=7)
    checks = []
    for h, offs in [(cfg.dt, offsets)] + [(h, offsets[:1]) for h in args.check_dt]:
        env_h = sim.make_env(sim.with_options(cfg, dt=h))
        n_h = sim.n_steps_for(args.check_s, h)
        kind = select.step_kernel_kind(env_h, "auto", len(offs))
        fn = (select.make_population_eval(env_h, ev.phys, n_h, kind, keys=(
            "steady", "fell", "speed_mps", "cot")) if kind else
            jax.vmap(lambda v, e=env_h, n=n_h: sim.evaluate(e, v, ev.phys, n)))
        checks.append((jax.jit(fn), jnp.asarray(offs, jnp.float32)))

    def check(z):
        """Steady, in the speed band, unperturbed at every time step; no fall from the
        moved starts (their steadiness flips under tiny changes: not required)."""
        x = jnp.asarray(params.from_unit(z, table), jnp.float32)
        outs = [jax.device_get(fn(x[None] + off)) for fn, off in checks]
        steady = np.concatenate([o["steady"] for o in outs])
        own = np.array([o["steady"][0] for o in outs])
        speed = np.array([o["speed_mps"][0, 0] for o in outs])  # the own walks
        fell = bool(np.any(np.concatenate([o["fell"] for o in outs])))
        return {"steady": bool(np.all(own)) and not fell, "n_steady": int(steady.sum()),
                "n_walks": len(steady), "fell": fell, "speed": float(speed[0]),
                "speed_min": float(speed.min()), "speed_max": float(speed.max()),
                "cot": float(outs[0]["cot"][0])}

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
        ok = (chk["steady"] and chk["speed_min"] >= args.v_target - 0.05
              and chk["speed_max"] <= args.v_target + 0.05)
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
            aim = args.v_target if args.aim_speed is None else args.aim_speed
            j = objective(v, c, aim)
            dj = g["grad"][1] + C1 * (v - aim) / math.sqrt((v - aim) ** 2 + 1e-4) * g["grad"][0]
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
