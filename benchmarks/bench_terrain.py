"""What a walker's own terrain costs: the same batch of walkers on the C step kernel with
the batch's plane (SimConfig.terrain off) and with a terrain row per walker (on, level
rows, so both walk the same), compiled once each, then timed alternately.

    python benchmarks/bench_terrain.py --batch 64 --duration 2 --repeats 5

One JSON line: compile (first call) and run medians [s] of each, and their ratio.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default="assets/params/walk_1p3.toml")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--step-kernel", default="c")
    args = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from reflex_mjx import cache, contact, params, population, sim

    cache.enable_compilation_cache()
    base = sim.with_options(sim.SimConfig(), **params.load_sim_options(args.params))
    phys = sim.default_phys()
    n = sim.n_steps_for(args.duration, base.dt)
    pv = jnp.asarray(np.tile(params.load(args.params).astype(np.float32), (args.batch, 1)))
    rows = jnp.tile(jnp.asarray(contact.terrain_row(), jnp.float32), (args.batch, 1))
    pushes = jnp.zeros((args.batch, len(sim.PUSH_FIELDS)), jnp.float32)
    fns, res = {}, {}
    for name, on in (("plane", False), ("terrain", True)):
        cfg = sim.with_options(base, terrain=on, pushes=True)  # pushes: one run function
        env = sim.make_env(cfg)
        fns[name] = jax.jit(population.make_scenario_run(env, phys, n, args.step_kernel,
                                                         args.batch))
        t0 = time.perf_counter()
        out = jax.block_until_ready(fns[name](pv, pushes, rows))
        res[name] = {"first_call_s": time.perf_counter() - t0, "runs_s": [],
                     "distance_m": float(np.asarray(out["distance_m"])[0, 0])}
    for _ in range(args.repeats):
        for name in fns:
            t0 = time.perf_counter()
            jax.block_until_ready(fns[name](pv, pushes, rows))
            res[name]["runs_s"].append(time.perf_counter() - t0)
    for r in res.values():
        r["median_s"] = statistics.median(r["runs_s"])
    print(json.dumps({"batch": args.batch, "duration_s": args.duration,
                      "step_kernel": args.step_kernel, **res,
                      "terrain_over_plane": res["terrain"]["median_s"]
                      / res["plane"]["median_s"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
