"""Rigid-body pipelines and step kernels timed against each other in one process.

Compiles the population evaluation of every variant first, then times them round
robin (and, with --baseline, the MuJoCo C rollout of the same MJCF), so that the
ratios come from the same minutes of a noisy machine. One JSON line per variant
with the median and all rounds. A variant is a pipeline, evaluated with the XLA
step, or ``pipeline:kernel`` for the step kernel (on the CPU the compiled C one):

    python benchmarks/ab_pipelines.py --cpu-devices 2 --batch 64 --duration 2 \
        --pipelines lean fused fused:kernel --rounds 7 --baseline
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

from reflex_mjx import cli


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cpu-devices", type=int, default=1)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--pipelines", nargs="+", default=["lean", "fused"])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--baseline", action="store_true")
    args = ap.parse_args()
    cli._setup_devices(["--cpu-devices", str(args.cpu_devices)])

    import jax
    import jax.numpy as jnp
    import numpy as np

    from reflex_mjx import bench, population, sim
    from reflex_mjx import params as params_lib
    from reflex_mjx.kernels import c as ckernel

    phys = sim.default_phys()
    n_steps = sim.n_steps_for(args.duration, 5e-4)
    pop = jnp.asarray(np.tile(params_lib.default_table().nominal, (args.batch, 1)),
                      jnp.float32)
    nd = min(args.cpu_devices, len(jax.local_devices()))
    fns, compile_s = {}, {}
    for p in args.pipelines:
        pipe, _, kern = p.partition(":")
        if kern not in ("", "kernel"):
            raise SystemExit(f"variant {p!r}: expected PIPELINE or PIPELINE:kernel")
        env = sim.make_env(sim.with_options(sim.SimConfig(), pipeline=pipe))
        t = time.perf_counter()
        ev = population.make_population_eval(env, phys, n_steps, nd,
                                           step_kernel="on" if kern else "off")
        fns[p] = jax.jit(ev).lower(pop).compile()
        ckernel.wait_builds()
        compile_s[p] = time.perf_counter() - t
        jax.block_until_ready(fns[p](pop))
    times = {p: [] for p in fns}
    base = []
    for _ in range(args.rounds):
        for p, f in fns.items():
            t = time.perf_counter()
            jax.block_until_ready(f(pop))
            times[p].append(args.batch * n_steps / (time.perf_counter() - t))
        if args.baseline:
            base.append(bench.mujoco_c_rollout(args.batch, n_steps, 5e-4, repeats=1))
    ref = statistics.median(times[args.pipelines[0]])
    for p in fns:
        med = statistics.median(times[p])
        row = {"pipeline": p, "batch": args.batch, "duration_s": args.duration,
               "n_devices": nd, "steps_per_s": med, "realtime_factor": med * 5e-4,
               "vs_first": med / ref, "rounds_steps_per_s": times[p],
               "compile_s": compile_s[p], "device": jax.devices()[0].device_kind,
               "date": time.strftime("%Y-%m-%d")}
        if base:
            row["baseline_steps_per_s"] = statistics.median(base)
            row["ratio_to_mujoco_c"] = med / row["baseline_steps_per_s"]
            row["rounds_baseline"] = base
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
