"""Gradient cost vs the forward pass, and XLA memory with/without checkpointing.

For a horizon of n steps of the full walker (muscles, contact, reflexes) this
times, after compiling every configuration, the minimum of --repeats rounds
that call each configuration once (round robin, ``block_until_ready``; on a
shared machine a load change then affects all configurations alike):

* ``fwd``: the 5 outcomes of ``sensitivity.horizon_outcomes`` (forward only)
* ``grad``: ``jax.value_and_grad`` of one scalar (the eq.-6 cost)
* ``jacrev``: the full 5 x 83 Jacobian in reverse mode (5 vmapped VJPs)
* ``jacfwd``: the same Jacobian in forward mode (83 vmapped JVPs)

each without (``block=0``) and with nested-scan ``jax.checkpoint`` (blocks of
~sqrt(n) steps), and prints one JSON line per configuration with the time per
simulated second, the ratio to the forward pass, compile time and the XLA
temporary memory (``compiled.memory_analysis().temp_size_in_bytes``).

    python benchmarks/bench_grad.py --n-steps 2200 --configs fwd grad jacrev
    python benchmarks/bench_grad.py --n-steps 200 --configs fwd jacrev jacfwd
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
from reflex_mjx import params, sensitivity, sim  # noqa: E402

CONFIGS = ("fwd", "grad", "grad_ckpt", "jacrev", "jacrev_ckpt", "jacfwd")


def _fn(name, env, phys, n, block, opts):
    def y_of(x):
        return sensitivity.horizon_outcomes(env, x, phys, None, n, block, opts)[0]

    if name == "fwd":
        return y_of
    if name.startswith("grad"):
        return jax.value_and_grad(lambda x: y_of(x)[4])
    if name.startswith("jacrev"):
        return jax.jacrev(y_of)
    if name == "jacfwd":
        return jax.jacfwd(y_of)
    raise ValueError(name)


def build(name, env, phys, x0, n, opts):
    """Compiled function of one configuration, its compile time and XLA temp bytes."""
    block = sensitivity.auto_block(n) if name.endswith("_ckpt") else 0
    t0 = time.perf_counter()
    compiled = jax.jit(_fn(name, env, phys, n, block, opts)).lower(x0).compile()
    t_compile = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    return compiled, {"config": name, "block": block, "compile_s": t_compile,
                      "temp_bytes": int(mem.temp_size_in_bytes) if mem is not None else None}


def time_round_robin(compiled: dict, x0, repeats: int) -> dict:
    """Minimum wall time per configuration over ``repeats`` rounds that call
    every configuration once (a load change on a shared machine then hits all
    configurations alike, so the ratios stay meaningful); jacfwd runs once."""
    times = {k: [] for k in compiled}
    finite = {}
    for r in range(repeats):
        for name, fn in compiled.items():
            if name == "jacfwd" and r > 0:
                continue
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(x0))
            times[name].append(time.perf_counter() - t0)
            finite[name] = bool(all(np.all(np.isfinite(np.asarray(a)))
                                    for a in jax.tree.leaves(out)))
    return {k: {"run_s": min(v), "run_s_all": v, "finite": finite[k]}
            for k, v in times.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-steps", type=int, nargs="+", default=[2200])
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=CONFIGS)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--params", default=None, help="parameter file (default nominal)")
    ap.add_argument("--x64", action="store_true", help="float64")
    ap.add_argument("--width", type=float, default=0.1,
                    help="model variant (sensitivity.variant; 0 = exact simulator)")
    args = ap.parse_args(argv)
    if args.x64:
        jax.config.update("jax_enable_x64", True)
    dtype = jnp.result_type(float)
    cfg, opts = sensitivity.variant(sim.SimConfig(), args.width)
    env = sim.make_env(cfg)
    phys = sim.default_phys(dtype)
    vec = params.load(args.params) if args.params else params.default_table().nominal
    x0 = sensitivity.pack(env, jnp.asarray(vec, dtype), phys)
    dev = jax.devices()[0]
    for n in args.n_steps:
        compiled, info = {}, {}
        for name in args.configs:
            compiled[name], info[name] = build(name, env, phys, x0, n, opts)
        timed = time_round_robin(compiled, x0, args.repeats)
        base = timed["fwd"]["run_s"] if "fwd" in timed else None
        sim_s = n * env.cfg.dt
        for name in args.configs:
            r = {**info[name], **timed[name]}
            r.update({
                "n_steps": n, "sim_s": sim_s, "run_s_per_sim_s": r["run_s"] / sim_s,
                "ratio_to_fwd": (r["run_s"] / base) if base else None,
                "n_params": int(x0.shape[0]), "dtype": str(dtype), "width": args.width,
                "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
                "host": platform.node(), "cpu_count": os.cpu_count(),
            })
            print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
