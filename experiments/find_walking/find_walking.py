"""Staged CMA-ES search for steady walking at 1.3 m/s (how walk_1p3 was found).

--v-target and --slope search other speeds and inclines (issue 23's speed and slope gaits).

Each stage is a resumable ``reflex-mjx optimize`` run directory under --out;
stage k starts from the best parameters of stage k-1. Re-running the script
continues unfinished stages (``--resume`` semantics) and skips finished ones.

    python experiments/find_walking/find_walking.py --out results/walk --cpu-devices 2
    python experiments/find_walking/find_walking.py --out results/walk --popsize 512 \
        --stages 4:120,10:120,20:80      # on a GPU: large populations are cheap
"""

import argparse
import os
import sys

# Named sets of search options. "paper": SG2013 eq. (6) with the fall branch measured by
# forward progress. "human": the same plus the leg contact and search-shaping gait
# measures (experiments/README.md says what each does to the gait).
PRESETS = {
    "paper": (),
    "human": ("contact.legs=shanks", "cost.w_width=100", "cost.w_grf=100",
              "cost.w_stop=0.2", "cost.shaping_branches=steady", "steady.report=streak"),
}
# "human" before 2026-12-18 (how the shipped gait was found) = human with
# --set steady.report=last
# the human preset shapes steady walkers only, so its 20 s stage runs longer
PRESET_STAGES = {"paper": "4:150,10:150,20:100", "human": "4:150,10:150,20:300"}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/walk")
    ap.add_argument("--start", default=None,
                    help="parameter file to start from (its [sim_options] apply, --set wins)")
    ap.add_argument("--stages", default=None,
                    help="comma list duration_s:generations (default: the preset's, "
                         + "; ".join(f"{k} {v}" for k, v in PRESET_STAGES.items()) + ")")
    ap.add_argument("--popsize", type=int, default=32)
    ap.add_argument("--sigma", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fall-measure", default="progress", choices=("time", "progress"),
                    help="fall-branch measure of the cost (progress = forward distance "
                         "at the target speed; time = the paper's t_walk)")
    ap.add_argument("--robust", type=int, default=1,
                    help="replicas per individual from perturbed initial conditions "
                         "(cost = worst replica)")
    ap.add_argument("--robust-noise", type=float, default=0.01,
                    help="std of the replicas' initial-condition offsets (unit cube)")
    ap.add_argument("--restart", default="ipop", choices=("none", "ipop"))
    ap.add_argument("--runs", type=int, default=1,
                    help="independent CMA-ES runs advanced together (needs --restart none)")
    ap.add_argument("--preset", default="paper", choices=sorted(PRESETS),
                    help="named search options (added before --set): " + "; ".join(
                        f"{k}: {' '.join(v) or 'eq. (6) only'}" for k, v in PRESETS.items()))
    ap.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE",
                    help="search-only model/cost option, e.g. steady.threshold=0.015 "
                         "(a stricter steady test while searching)")
    ap.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                    help="narrow a parameter's search bounds (inside the table's), "
                         "e.g. S0_SOL=0:0.05; repeatable")
    ap.add_argument("--check-dt", type=float, nargs="+", default=(),
                    help="also simulate every individual at these time steps [s]; "
                         "its cost is the worst over all rollouts")
    ap.add_argument("--check-kernel", nargs="+", default=(), metavar="KERNEL",
                    help="also simulate every individual on these step kernels (e.g. off: "
                         "the XLA step); its cost is the worst over all rollouts")
    ap.add_argument("--v-target", type=float, default=1.3,
                    help="target forward speed of the cost [m/s]")
    ap.add_argument("--slope", type=float, default=0.0,
                    help="search on an incline of this rise over run (+ uphill)")
    ap.add_argument("--push", action="append", default=[], metavar="DIR:N:START:DUR",
                    help="also walk every individual through this push (direction "
                         "forward|backward|left|right, force [N], start [s], duration "
                         "[s]); repeatable; each individual is scored over all of them")
    ap.add_argument("--push-score", default="worst", choices=("worst", "mean"),
                    help="score over the unpushed walk and the pushes")
    ap.add_argument("--max-wall-s", type=float, default=None,
                    help="stop all stages (checkpointed) after this much wall time")
    ap.add_argument("--step-kernel", default="auto",
                    help="how populations are evaluated: auto, c, cuda, triton, off "
                         "(select.step_kernel_kind)")
    ap.add_argument("--cpu-devices", type=int, default=0,
                    help="split the CPU into this many host devices")
    args = ap.parse_args(argv)
    if args.stages is None:
        args.stages = PRESET_STAGES[args.preset]
    if args.cpu_devices > 1:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                                   f" --xla_force_host_platform_device_count={args.cpu_devices}")
    from reflex_mjx import cache, optimize, params

    cache.enable_compilation_cache()

    import time

    from reflex_mjx.cli import _parse_sets, file_options, parse_bounds
    pushes = []
    for it in args.push:
        parts = it.split(":")
        try:
            pushes.append((parts[0], *map(float, parts[1:])))
        except ValueError:
            ap.error(f"--push expects DIR:N:START:DUR, got {it!r}")
    extra_options = list(file_options(args.start, _parse_sets(PRESETS[args.preset]),
                                      args.set, announce=True).items())
    t_start = time.time()
    table = params.default_table()
    start = params.load(args.start) if args.start else table.nominal
    for k, st in enumerate(args.stages.split(",")):
        dur, gens = st.split(":")
        run_dir = os.path.join(args.out, f"stage{k}_{dur}s")
        cfg = optimize.OptimizeConfig(popsize=args.popsize, generations=int(gens),
                                      sigma=args.sigma, seed=args.seed + k,
                                      duration=float(dur), robust=args.robust,
                                      robust_noise=args.robust_noise,
                                      check_dts=tuple(args.check_dt),
                                      check_kernels=tuple(args.check_kernel),
                                      restart=args.restart, n_runs=args.runs,
                                      step_kernel=args.step_kernel,
                                      v_target=(args.v_target, 0.0), slope=args.slope,
                                      pushes=tuple(pushes), push_score=args.push_score,
                                      bounds=parse_bounds(args.bounds),
                                      sim_options=(("cost.fall_measure",
                                                    args.fall_measure),
                                                   *extra_options),
                                      max_wall_s=None if args.max_wall_s is None else
                                      max(1.0, args.max_wall_s - (time.time() - t_start)))
        opt = optimize.Optimizer(cfg, start, run_dir)
        gen_done = optimize.checkpoint_generation(run_dir)
        resume = gen_done is not None
        if resume:
            if gen_done >= int(gens):
                print(f"stage {k} done, skipping")
                start = params.load(os.path.join(run_dir, "best.toml"))
                continue
        print(f"=== stage {k}: {dur} s x {gens} generations, popsize {args.popsize}",
              flush=True)
        ck = opt.run(resume=resume)
        start = params.load(os.path.join(run_dir, "best.toml"))
        if ck["gen"] < int(gens):
            print("stopped by the wall-time budget; re-run to continue", flush=True)
            return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
