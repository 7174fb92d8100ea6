"""How steep a constant incline each gait walks on (issue 23, item 4): the gaits of
assets/params and the push-robust gait, 20 s on planes of rise over run -5 % ... +5 %
(C step kernel, one batch per slope). Writes slope_survival.json and prints, per gait
and slope, the time walked and whether the walk is steady.

    python experiments/speeds/slope_survival.py --out experiments/speeds/slope_survival.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", nargs="+", default=[
        "assets/params/walk_1p3.toml", "assets/params/walk_1p0.toml",
        "experiments/robustness/push_set/walk_1p3_push.toml"])
    ap.add_argument("--slopes", type=float, nargs="+",
                    default=[-0.05, -0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03, 0.05])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--out", default="slope_survival.json")
    args = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from reflex_mjx import cache, params, population, sim
    from reflex_mjx.kernels import select

    cache.enable_compilation_cache()
    opts = params.load_sim_options(args.params[0])
    cfg = sim.with_options(sim.SimConfig(), **opts)
    env = sim.make_env(cfg)
    n = sim.n_steps_for(args.duration, cfg.dt)
    pop = jnp.asarray(np.stack([params.load(p) for p in args.params]), jnp.float32)
    kind = select.step_kernel_kind(env, "auto", len(args.params))
    keys = population.SUMMARY_KEYS + ("speed_mps",)
    # phys is an argument: one compiled evaluation serves every slope
    fn = jax.jit(lambda pv, ph: select.make_population_eval(env, ph, n, kind, keys=keys)(pv)
                 if kind else jax.vmap(lambda v: sim.evaluate(env, v, ph, n))(pv))
    rows = []
    for sl in args.slopes:
        out = jax.device_get(fn(pop, sim.default_phys(slope=math.atan(sl))))
        for k, p in enumerate(args.params):
            rows.append({"params": p, "slope": sl, "t_walk_s": float(out["t_walk"][k]),
                         "fell": bool(out["fell"][k]), "steady": bool(out["steady"][k]),
                         "speed_mps": float(out["speed_mps"][k][0])})
            r = rows[-1]
            print(f"{p:55s} slope {100 * sl:+4.0f} %: walked {r['t_walk_s']:5.1f} s, "
                  f"{'steady' if r['steady'] else 'fell' if r['fell'] else 'not steady'}, "
                  f"{r['speed_mps']:.2f} m/s", flush=True)
    with open(args.out, "w") as f:
        json.dump({"duration_s": args.duration, "step_kernel": kind, "rows": rows}, f,
                  indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
