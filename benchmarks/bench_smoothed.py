"""Time of one smoothed gradient (reflex_mjx.gradient) against the forward pass.

For each K: the first gradient (the window probe, the step kernel's XLA wrapper and its
C library compiled: what a new user waits for, in a fresh process unless the
compilation cache holds it), then ``--repeats`` rounds that each time one compiled
gradient (2K + 1 walkers) and one forward pass of a single walker over the same window;
prints one JSON line per K with the medians and their ratio.

    python benchmarks/bench_smoothed.py --samples 64 256 1024
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=os.path.join(os.path.dirname(__file__), "..", "assets",
                                                     "params", "walk_1p3.toml"))
    ap.add_argument("--samples", type=int, nargs="+", default=[64, 256, 1024])
    ap.add_argument("--strides", type=float, default=4.0)
    ap.add_argument("--warmup", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-compile-cache", action="store_true")
    args = ap.parse_args(argv)
    from reflex_mjx import cache

    if not args.no_compile_cache:
        cache.enable_compilation_cache()
    import jax

    from reflex_mjx import api, gradient_cmd, params, sim

    cfg = sim.with_options(sim.SimConfig(), **params.load_sim_options(args.params))
    vec = api.load_params(args.params)
    t0 = time.time()
    win, stride = gradient_cmd.measure_window(cfg, vec, args.strides, args.warmup)
    t_probe = time.time() - t0
    ev = gradient_cmd.Evaluator(cfg, win)
    z0 = params.to_unit(np.asarray(vec, np.float64), ev.table)
    ev(z0[None])  # the single walker's forward pass, compiled
    for k in args.samples:
        t0 = time.time()
        gradient_cmd.estimate(ev, z0, k, 1e-3)
        first = time.time() - t0
        grads, fwds = [], []
        for r in range(args.repeats):
            t0 = time.time()
            gradient_cmd.estimate(ev, z0, k, 1e-3, seed=r + 1)
            grads.append(time.time() - t0)
            t0 = time.time()
            ev(z0[None])
            fwds.append(time.time() - t0)
        g, f = statistics.median(grads), statistics.median(fwds)
        print(json.dumps({
            "samples": k, "walkers": 2 * k + 1, "window_s": win.horizon_s,
            "warmup_s": win.warmup_s, **stride, "probe_s_first": t_probe,
            "gradient_first_s": first, "gradient_s": g, "forward_one_walker_s": f,
            "gradient_over_forward": g / f, "walker_s_per_wall_s":
                (2 * k + 1) * (win.warmup_s + win.horizon_s) / g,
            "backend": jax.default_backend(), "cpus": os.cpu_count(),
            "machine": platform.processor() or platform.machine()}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
