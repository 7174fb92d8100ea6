"""Worker for the two-process test: runs a tiny optimization and prints JSON."""

import json
import sys

from reflex_mjx import distributed

addr, n, pid, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
if n > 1:  # before anything touches the XLA backend
    distributed.initialize(addr, n, pid)

import jax  # noqa: E402

from reflex_mjx import optimize, params  # noqa: E402
# sigma 0.3 over 0.3 s: some walkers fall, so the fitness values differ
cfg = optimize.OptimizeConfig(popsize=6, generations=2, duration=0.3, sigma=0.3,
                              restart="none", seed=7, checkpoint_every=1,
                              sim_options=(("cost.fall_measure", "time"),))
opt = optimize.Optimizer(cfg, params.default_table().nominal, out, log=lambda *_: None)
ck = opt.run()
hist = open(f"{out}/history.csv").read() if jax.process_index() == 0 else ""
print(json.dumps({"pid": jax.process_index(), "n": jax.process_count(), "history": hist,
                  "best_cost": ck["best_cost"], "best_z": [float(x) for x in ck["best_z"]],
                  "mean": [float(x) for x in ck["state"].mean]}))
