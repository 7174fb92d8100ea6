"""Command line: ``reflex-mjx simulate | optimize | bench | report``.

Bad input (unknown parameter, wrong vector length, out-of-bounds value, NaN,
non-positive duration/dt, missing or malformed file) prints one line
``reflex-mjx: error: ...`` and exits with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path


class UserError(Exception):
    """An input problem reported as one line."""


_STEP_KERNELS = ("auto", "on", "off", "c", "cuda", "triton")  # select.STEP_KERNEL_MODES
_STEP_KERNEL_HELP = ("evaluate with a step kernel: c (CPU), cuda or triton (GPU), on, off, "
                     "or auto (default: with the fused pipeline, the C kernel on CPUs where a "
                     "C compiler is found; on GPUs the host's C kernel for up to 32 walkers "
                     "per host core, else the CUDA kernel where nvcc or NVRTC is found, "
                     "else the Triton kernel for at most 128 walkers per device)")


def _positive(name):
    def conv(s):
        try:
            x = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {s!r}") from None
        if not x > 0 or x != x or x == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be positive and finite, got {s}")
        return x
    return conv


def _pos_int(name):
    def conv(s):
        try:
            x = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {s!r}") from None
        if x < 1:
            raise argparse.ArgumentTypeError(f"{name} must be >= 1, got {x}")
        return x
    return conv


def _parse_sets(items) -> dict:
    """--set section.option=value overrides for SimConfig."""
    out = {}
    for it in items or []:
        if "=" not in it:
            raise UserError(f"--set expects name=value, got {it!r}")
        k, v = it.split("=", 1)
        try:
            val = json.loads(v)
        except json.JSONDecodeError:
            val = v
        if isinstance(val, list):
            val = tuple(val)
        out[k.strip()] = val
    return out


def parse_bounds(items) -> tuple:
    """--bounds NAME=LO:HI items -> ((name, lo, hi), ...)."""
    out = []
    for it in items or []:
        name, sep, rng = it.partition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            if not (sep and sep2):
                raise ValueError
            out.append((name.strip(), float(lo), float(hi)))
        except ValueError:
            raise UserError(f"--bounds expects NAME=LO:HI, got {it!r}") from None
    return tuple(out)


def _sim_cfg(args):
    """SimConfig from the parameter file's sim_options, then --set (which wins)."""
    from reflex_mjx import sim

    opts = file_options(getattr(args, "params", None), sets=args.set)
    try:
        return sim.with_options(sim.SimConfig(), dt=args.dt, **opts)
    except (ValueError, TypeError) as e:
        raise UserError(str(e)) from None


def file_options(path, base=(), sets=(), announce=False) -> dict:
    """The model options a run from the parameter file ``path`` uses: ``base`` (a config
    file's sim_options, a preset's), then the file's [sim_options] (the model the gait
    was found with), then ``sets`` (--set, which win). With ``announce`` the file's
    options are printed (the searches do, so a search never silently leaves the gait's
    model)."""
    from reflex_mjx import params

    opts = dict(base.items() if isinstance(base, dict) else base)
    if path:
        try:
            named = params.load_sim_options(path)
        except ValueError as e:
            raise UserError(str(e)) from None
        if named and announce:
            print(f"model options from {path}: "
                  + ", ".join(f"{k}={v}" for k, v in named.items()), flush=True)
        opts.update(named)
    opts.update(_parse_sets(sets))
    return opts


def _progress_printer(label):
    import time

    t0 = time.time()
    last = [-1]

    def show(frac):
        pct = int(100 * frac)
        if pct != last[0]:
            last[0] = pct
            el = time.time() - t0
            eta = el / max(frac, 1e-9) * (1 - frac)
            print(f"\r{label} {pct:3d}%  elapsed {el:6.1f} s  ETA {eta:6.1f} s", end="",
                  file=sys.stderr, flush=True)
            if frac >= 1:
                print(file=sys.stderr)
    return show


def _simulate_and_write(args, report: bool):
    """Shared by simulate and report: run, then write summary, GRF files, report."""
    from reflex_mjx import api, contact, gait, plots

    cfg = _sim_cfg(args)
    vec = api.load_params(args.params)
    record_every = max(1, int(round(args.record_dt / cfg.dt)))
    phys, push, terrain, scen = None, None, None, getattr(args, "scenario", None)
    ground = None  # the terrain row to draw (the plane's too); None = level
    if scen:
        cfg, phys, push, terrain, ground = _scenario_inputs(scen, vec, cfg, args.duration)
    res = api.simulate(vec, duration=args.duration, cfg=cfg, record_every=record_every,
                       progress=_progress_printer("simulate"), phys=phys, push=push,
                       terrain=terrain)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = dict(res.summary)
    summary["params"] = str(args.params) if args.params else "nominal"
    if scen:
        summary["scenario"] = str(scen)
        summary["push"] = None if push is None else dict(zip(
            ("f_forward_n", "f_left_n", "f_up_n", "t_start_s", "t_end_s"),
            map(float, push[:5]), strict=True))
        summary["terrain"] = dict(zip(contact.TERRAIN_FIELDS, map(float, ground),
                                      strict=True))
    summary.update(gait.metrics(res.record, cfg))
    plots.write_grf_csv(out / "grf.csv", res.record)
    plots.plot_grf(out / "grf.png", res.record)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    if report:
        from reflex_mjx import report as report_lib

        report_lib.make_report(res.record, cfg, out, summary)
    if getattr(args, "video", None):
        from reflex_mjx import video

        try:
            path = video.write_video(args.video, res.record,
                                     max_seconds=args.video_seconds, terrain=ground)
        except video.VideoError as e:
            raise UserError(str(e)) from None
        print(f"video -> {path}", file=sys.stderr)
    return summary, out


def _scenario_inputs(path, vec, cfg, duration):
    """The simulation config (with the scenario's v_tgt schedule), the physical
    parameters, the push row (:func:`reflex_mjx.scenario.resolve_push`), the
    terrain row the walker carries (None on a plane) and the terrain row to draw
    (the plane's too) of a scenario file."""
    from reflex_mjx import scenario

    sc = scenario.load(path, duration)
    phys = sc.phys()
    terrain = sc.terrain_row() if sc.has_terrain else None
    return (sc.sim_config(cfg), phys, scenario.resolve_push(sc, vec, cfg, phys, duration),
            terrain, sc.terrain_row())


def cmd_perturb(args) -> int:
    import time

    from reflex_mjx import api, scenario

    cfg = _sim_cfg(args)
    vec = api.load_params(args.params)
    t0 = time.time()  # the map checks its arguments before any simulation
    cells = scenario.robustness_map(
        vec, cfg, args.push_direction, args.magnitudes, args.phases, args.offsets,
        args.duration, args.push_duration, args.leg, args.after, args.slope,
        args.step_kernel, progress=lambda m: print(m, file=sys.stderr))
    wall = time.time() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario.write_csv(out / "robustness.csv", cells)
    title = (f"{Path(args.params).name if args.params else 'nominal'}: "
             f"{args.push_direction} pushes of {args.push_duration} s")
    scenario.plot_map(out / "robustness.png", cells, title)
    (out / "robustness.json").write_text(json.dumps({
        "params": str(args.params), "direction": args.push_direction,
        "push_duration_s": args.push_duration, "duration_s": args.duration,
        "offsets": args.offsets, "leg": args.leg, "after_s": args.after,
        "slope": args.slope, "wall_s": wall, "cells": cells}, indent=1))
    surv = sum(c["survival"] for c in cells) / len(cells)
    print(f"{len(cells)} cells x {args.offsets} offsets in {wall:.1f} s: mean survival "
          f"{surv:.2f} -> {out / 'robustness.csv'}")
    return 0


def cmd_simulate(args) -> int:
    s, out = _simulate_and_write(args, args.report)
    fall = f"fell at {s['fall_time_s']:.2f} s" if s["fell"] else "did not fall"
    print(f"simulated {s['duration_s']} s in {s['wall_s']:.1f} s: {fall}, "
          f"distance {s['distance_m'][0]:.2f} m, speed {s['speed_mps'][0]:.2f} m/s, "
          f"steady {s['steady']}, cost {s['cost']:.3f} -> {out}")
    return 0


def cmd_optimize(args) -> int:
    _init_distributed(args)  # must precede anything that initializes XLA
    from reflex_mjx import api, optimize

    cfg_file = {}
    if args.config:
        p = Path(args.config)
        if not p.is_file():
            raise UserError(f"config file not found: {p}")
        try:
            cfg_file = json.loads(p.read_text())
        except json.JSONDecodeError as e:
            raise UserError(f"{p}: malformed JSON ({e.msg})") from None
    fields = {f for f in optimize.OptimizeConfig.__dataclass_fields__}
    for k in cfg_file:
        if k not in fields:
            raise UserError(f"unknown optimize option {k!r} in {args.config}")
    kw = dict(cfg_file)
    for k in ("popsize", "generations", "sigma", "seed", "duration", "checkpoint_every",
              "restart", "stagnation", "dt", "max_wall_s", "chunk", "n_runs",
              "robust", "robust_noise", "unroll", "step_kernel", "slope"):
        v = getattr(args, k, None)
        if v is not None:
            kw[k] = v
    if args.check_dt is not None:
        kw["check_dts"] = tuple(args.check_dt)
    if args.check_kernel is not None:
        kw["check_kernels"] = tuple(args.check_kernel)
    if args.v_target is not None:
        kw["v_target"] = tuple(args.v_target)
    if args.groups is not None:
        kw["groups"] = tuple(args.groups.split(","))
    if args.devices is not None:
        kw["n_devices"] = args.devices
    opts = file_options(args.params if not args.resume else None,
                        kw.get("sim_options", ()), args.set, announce=True)
    if opts:
        kw["sim_options"] = tuple(opts.items())
    if args.bounds:
        kw["bounds"] = parse_bounds(args.bounds)
    for k in ("bounds", "pushes"):
        if k in kw:
            kw[k] = tuple(tuple(x) for x in kw[k])
    if "sim_options" in kw:
        kw["sim_options"] = tuple((k, tuple(v) if isinstance(v, list) else v)
                                  for k, v in (kw["sim_options"].items()
                                               if isinstance(kw["sim_options"], dict)
                                               else kw["sim_options"]))
    if "v_target" in kw:
        kw["v_target"] = tuple(kw["v_target"])
    if "groups" in kw:
        kw["groups"] = tuple(kw["groups"])
    for k in ("check_dts", "check_kernels"):
        if k in kw:
            kw[k] = tuple(kw[k])
    try:
        cfg = optimize.OptimizeConfig(**kw)
        cfg.validate()
    except (TypeError, ValueError) as e:
        raise UserError(str(e)) from None
    run_dir = args.resume or args.out
    if run_dir is None:
        raise UserError("give --out DIR (new run) or --resume DIR")
    if args.resume:
        old = json.loads((Path(run_dir) / "config.json").read_text())
        cfg = optimize.OptimizeConfig(**{
            **old["optimize"], "v_target": tuple(old["optimize"]["v_target"]),
            "groups": tuple(old["optimize"]["groups"]),
            "sim_options": tuple(tuple(x) for x in old["optimize"].get("sim_options", ())),
            "check_dts": tuple(old["optimize"].get("check_dts", ())),
            "check_kernels": tuple(old["optimize"].get("check_kernels", ())),
            **{k: tuple(tuple(x) for x in old["optimize"].get(k, ()))
               for k in ("bounds", "pushes")},
            **({"generations": args.generations} if args.generations else {}),
            **({"max_wall_s": args.max_wall_s} if args.max_wall_s else {})})
        start = api.load_params(None)
        from reflex_mjx import params as params_lib
        start = params_lib.from_mapping(old["start"])
    else:
        start = api.load_params(args.params)
    opt = optimize.Optimizer(cfg, start, run_dir)
    ck = opt.run(resume=bool(args.resume))
    print(f"best cost {ck['best_cost']:.4f} (generation {ck['best_gen']}) -> "
          f"{Path(run_dir) / 'best.toml'}")
    return 0


def _init_distributed(args) -> None:
    """jax.distributed.initialize from flags or JAX_COORDINATOR_ADDRESS /
    JAX_NUM_PROCESSES / JAX_PROCESS_ID; no-op for a single process."""
    addr = args.coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS")
    n = args.num_processes or os.environ.get("JAX_NUM_PROCESSES")
    pid = args.process_id if args.process_id is not None else os.environ.get("JAX_PROCESS_ID")
    if not addr and not n:
        return
    if not (addr and n and pid is not None):
        raise UserError("multi-host runs need --coordinator, --num-processes and "
                        "--process-id (or the JAX_* environment variables)")
    from reflex_mjx import distributed

    distributed.initialize(addr, int(n), int(pid))


def cmd_bench(args) -> int:
    from reflex_mjx import bench

    args.options = _parse_sets(args.set) if args.set else {}

    return bench.main(args)


def cmd_report(args) -> int:
    _, out = _simulate_and_write(args, report=True)
    print(f"report -> {out}")
    return 0


def cmd_sensitivity(args) -> int:
    if args.estimator == "smoothed":
        return _sensitivity_smoothed(args)
    # float64 must be on before any model or array is built (--fd-check)
    import jax

    if args.fd_check:
        jax.config.update("jax_enable_x64", True)
    from reflex_mjx import api, sensitivity_cmd

    if args.strides > 3:
        print("reflex-mjx: note: horizons over 3 strides give chaotic, uninformative "
              "gradients", file=sys.stderr)
    if not args.width >= 0:
        raise UserError(f"width must be >= 0, got {args.width}")
    if not args.warmup >= 0:
        raise UserError(f"warmup must be >= 0, got {args.warmup}")
    cfg = _sim_cfg(args)
    vec = api.load_params(args.params)
    kw = {}
    if args.fd_widths:
        try:
            widths = tuple(float(w) for w in args.fd_widths.split(","))
        except ValueError:
            raise UserError(f"--fd-widths must be a comma list of numbers, got "
                            f"{args.fd_widths!r}") from None
        if not all(w >= 0 for w in widths):
            raise UserError(f"--fd-widths must be non-negative, got {args.fd_widths!r}")
        kw["fd_widths"] = widths
    s = sensitivity_cmd.run(vec, args.out, strides=args.strides, warmup=args.warmup,
                        width=args.width, cfg=cfg, mode=args.mode, block=args.block,
                        fd_check=args.fd_check, fd_horizon=args.fd_horizon,
                        log=lambda m: print(m, file=sys.stderr), **kw)
    out = Path(args.out)
    y = s["outcomes"]
    print(f"sensitivity over {s['horizon_s']:.2f} s (width {s['width']:g}): speed "
          f"{y['speed']:.3f} m/s, CoT {y['cot']:.3f} J/(kg m), peak GRF "
          f"{y['peak_grf']:.0f} N, lateral excursion {y['lat_excursion'] * 100:.1f} cm, "
          f"cost {y['cost']:.3f} -> {out / 'sensitivity.csv'}")
    if "fd_check" in s:
        e = s["fd_check"]["window_exact"]["errors"]
        worst = max(v["max_rel"] for v in e.values())
        print(f"FD check (float64, switch-free window, exact law): max relative error "
              f"{worst:.2e} -> {out / 'fd_check.json'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="reflex-mjx", description=__doc__.splitlines()[0])
    ap.add_argument("--no-compile-cache", action="store_true",
                    help="compile every program afresh (default: JAX's persistent "
                         "compilation cache in the project's cache folder, "
                         "$REFLEX_MJX_CACHE or ~/.cache/reflex_mjx; also off with "
                         "REFLEX_MJX_COMPILE_CACHE=0)")
    sub = ap.add_subparsers(dest="cmd", required=True)

    def sim_args(p):
        p.add_argument("--params", default=None, help="parameter file (.toml/.json)")
        p.add_argument("--duration", type=_positive("duration"), default=2.0,
                       help="simulated time [s]")
        p.add_argument("--dt", type=_positive("dt"), default=0.0005, help="time step [s]")
        p.add_argument("--record-dt", type=_positive("record-dt"), default=0.002,
                       help="recording interval [s]")
        p.add_argument("--set", action="append", metavar="OPTION=VALUE",
                       help="model option, e.g. reflex.glu_factor=0.7")
        p.add_argument("--out", default="results/simulate", help="output directory")
        p.add_argument("--video", default=None, metavar="FILE",
                       help="also write a video (.gif, or .mp4 with imageio-ffmpeg) of "
                            "the walker from the side and the front (MuJoCo renderer; "
                            "MUJOCO_GL=egl on headless machines)")
        p.add_argument("--video-seconds", dest="video_seconds",
                       type=_positive("video-seconds"), default=None,
                       help="only the last S seconds of the walk in the video")

    p = sub.add_parser("simulate", help="simulate one walker, write summary/GRF/plots")
    sim_args(p)
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="scenario file (TOML: terrain, a push; reflex_mjx/scenario.py)")
    p.add_argument("--report", action="store_true", help="also draw the Fig. 3 report")
    p.set_defaults(fn=cmd_simulate)

    p = sub.add_parser("report", help="simulate and draw the paper's Fig. 3 report")
    sim_args(p)
    p.set_defaults(fn=cmd_report, duration=20.0, out="results/report")

    p = sub.add_parser("optimize", help="CMA-ES search (evosax), resumable")
    p.add_argument("--params", default=None,
                   help="start parameters (default nominal); the model options the file names "
                        "apply, --set wins")
    p.add_argument("--config", default=None, help="JSON file of optimize options")
    p.add_argument("--out", default=None, help="new run directory")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue a run")
    p.add_argument("--popsize", type=_pos_int("popsize"))
    p.add_argument("--generations", type=_pos_int("generations"))
    p.add_argument("--sigma", type=_positive("sigma"))
    p.add_argument("--seed", type=int)
    p.add_argument("--duration", type=_positive("duration"))
    p.add_argument("--dt", type=_positive("dt"))
    p.add_argument("--v-target", type=float, nargs=2, metavar=("VX", "VY"))
    p.add_argument("--slope", type=float, help="search on an incline (rise over run, "
                   "+ uphill)")
    p.add_argument("--groups", help="comma list of sagittal,lateral,initial")
    p.add_argument("--checkpoint-every", dest="checkpoint_every", type=_pos_int("n"))
    p.add_argument("--restart", choices=("none", "ipop"))
    p.add_argument("--stagnation", type=_pos_int("stagnation"))
    p.add_argument("--max-wall-s", dest="max_wall_s", type=_positive("max-wall-s"))
    p.add_argument("--chunk", type=_pos_int("chunk"))
    p.add_argument("--runs", dest="n_runs", type=_pos_int("runs"),
                   help="independent CMA-ES runs advanced together in one call "
                        "(fills a GPU; needs --restart none)")
    p.add_argument("--unroll", type=_pos_int("unroll"),
                   help="scan unroll factor (default 1)")
    p.add_argument("--robust", type=_pos_int("robust"),
                   help="replicas per individual from perturbed initial conditions; "
                        "the cost is the worst replica's (default 1)")
    p.add_argument("--robust-noise", dest="robust_noise", type=float,
                   help="std of the replicas' initial-condition offsets in unit-cube "
                        "units (default 0.01)")
    p.add_argument("--check-dt", dest="check_dt", type=_positive("check-dt"), nargs="+",
                   metavar="DT", help="also simulate every individual at these time steps "
                   "[s]; the cost is the worst over all rollouts (e.g. 0.00025)")
    p.add_argument("--check-kernel", dest="check_kernel", choices=_STEP_KERNELS, nargs="+",
                   metavar="KERNEL", help="also simulate every individual on these step "
                   "kernels (e.g. off: the XLA step); the cost is the worst over all rollouts")
    p.add_argument("--step-kernel", dest="step_kernel", choices=_STEP_KERNELS,
                   help=_STEP_KERNEL_HELP)
    p.add_argument("--devices", type=_pos_int("devices"), help="local devices to use")
    p.add_argument("--set", action="append", metavar="OPTION=VALUE",
                   help='model/cost option, e.g. cost.fall_measure=\"progress\"')
    p.add_argument("--bounds", action="append", metavar="NAME=LO:HI",
                   help="narrow one parameter's search bounds (inside the table's), "
                        "e.g. S0_SOL=0:0.05; repeatable")
    p.add_argument("--coordinator", help="multi-host: coordinator host:port")
    p.add_argument("--num-processes", type=_pos_int("num-processes"),
                   help="multi-host: number of processes")
    p.add_argument("--process-id", type=int, help="multi-host: this process's index")
    p.add_argument("--cpu-devices", type=_pos_int("cpu-devices"),
                   help="split the CPU into N host devices (e.g. 2 on a 2-core machine)")
    p.set_defaults(fn=cmd_optimize)

    p = sub.add_parser("bench", help="throughput benchmark (JSON lines)")
    p.add_argument("--batch", type=_pos_int("batch"), nargs="+", default=[1, 16, 64, 256])
    p.add_argument("--duration", type=_positive("duration"), default=2.0)
    p.add_argument("--dt", type=_positive("dt"), default=0.0005)
    p.add_argument("--repeats", type=_pos_int("repeats"), default=3)
    p.add_argument("--device", choices=("cpu", "gpu"), default="cpu")
    p.add_argument("--cpu-devices", type=_pos_int("cpu-devices"), default=None)
    p.add_argument("--baseline", action="store_true",
                   help="also time a MuJoCo C rollout of the same MJCF")
    p.add_argument("--unroll", type=_pos_int("unroll"), default=None,
                   help="scan unroll factor (default: the optimizer's, 1)")
    p.add_argument("--step-kernel", dest="step_kernel", choices=_STEP_KERNELS,
                   default="auto", help=_STEP_KERNEL_HELP)
    p.add_argument("--set", action="append", metavar="OPTION=VALUE",
                   help="model option, e.g. pipeline=mjx (the reference pipeline)")
    p.set_defaults(fn=cmd_bench)

    p = sub.add_parser("perturb", help="robustness map: survival over push magnitude x "
                                       "gait phase, in one batched call")
    p.add_argument("--params", default=None, help="parameter file (.toml/.json)")
    p.add_argument("--push-direction", dest="push_direction", default="forward",
                   choices=("forward", "backward", "left", "right"),
                   help="in the trunk's heading frame")
    p.add_argument("--magnitudes", type=float, nargs="+", default=[0, 50, 100, 150, 200],
                   help="push forces [N]")
    p.add_argument("--phases", type=float, nargs="+", default=[0, 20, 40, 60, 80],
                   help="push starts [%% of the gait cycle after a heel strike of --leg]")
    p.add_argument("--offsets", type=int, default=4,
                   help="start strides per cell (successive heel strikes after --after)")
    p.add_argument("--push-duration", dest="push_duration", type=_positive("push-duration"),
                   default=0.1, help="push duration [s]")
    p.add_argument("--duration", type=_positive("duration"), default=10.0,
                   help="simulated time [s]")
    p.add_argument("--dt", type=_positive("dt"), default=0.0005, help="time step [s]")
    p.add_argument("--leg", default="left", choices=("left", "right"))
    p.add_argument("--after", type=float, default=3.0,
                   help="pushes follow heel strikes after this time [s]")
    p.add_argument("--slope", type=float, default=0.0, help="ground incline (rise over run)")
    p.add_argument("--step-kernel", dest="step_kernel", default="auto",
                   choices=_STEP_KERNELS, help=_STEP_KERNEL_HELP)
    p.add_argument("--set", action="append", metavar="OPTION=VALUE",
                   help="model option, e.g. reflex.glu_factor=0.7")
    p.add_argument("--out", default="results/perturb", help="output directory")
    p.set_defaults(fn=cmd_perturb)

    p = sub.add_parser("sensitivity",
                       help="Jacobian of gait outcomes w.r.t. control and physical params")
    p.add_argument("--params", default=None, help="parameter file (.toml/.json)")
    p.add_argument("--estimator", choices=("exact", "smoothed"), default="exact",
                   help="exact: automatic differentiation of a horizon from the "
                        "warm-up state (--width); smoothed: the gradient of the "
                        "Gaussian-smoothed speed and CoT from --samples antithetic "
                        "pairs of whole rollouts in one batched call")
    p.add_argument("--strides", type=_positive("strides"), default=1.0,
                   help="horizon in strides (exact: 1-3; 1.1 s each unless measured)")
    p.add_argument("--warmup", type=float, default=1.0,
                   help="warm-up rollout before the horizon [s] (0: start at init)")
    p.add_argument("--width", type=float, default=0.1,
                   help="smoothing width [m/s] of the stabilized model variant "
                        "(0 = the exact simulator; its stride-long derivatives overflow)")
    p.add_argument("--fd-check", dest="fd_check", action="store_true",
                   help="float64 finite-difference check -> DIR/fd_check.json")
    p.add_argument("--fd-widths", dest="fd_widths", default=None,
                   help="comma list of widths for the FD table (default 0,0.03,0.1)")
    p.add_argument("--fd-horizon", dest="fd_horizon", type=_positive("fd-horizon"),
                   default=None, help="horizon of the FD width table [s] (default: all)")
    p.add_argument("--samples", type=int, default=256,
                   help="smoothed: antithetic sample pairs K (2K walkers)")
    p.add_argument("--sigma", type=float, default=1e-3,
                   help="smoothed: smoothing scale, as a part of each parameter's range")
    p.add_argument("--method", choices=("regression", "mean"), default="regression",
                   help="smoothed: least-squares fit of the pair differences, or "
                        "their plain mean")
    p.add_argument("--fd-samples", dest="fd_samples", type=int, default=16,
                   help="smoothed --fd-check: offsets that the smoothed finite changes "
                        "average over")
    p.add_argument("--seed", type=int, default=0, help="smoothed: directions' seed")
    p.add_argument("--step-kernel", dest="step_kernel", default="auto",
                   choices=("auto", "on", "off", "c", "cuda", "triton"),
                   help="smoothed: how the batch is simulated")
    p.add_argument("--mode", choices=("rev", "fwd"), default="rev",
                   help="reverse (5 VJPs, default) or forward (one JVP per parameter)")
    p.add_argument("--block", type=int, default=None,
                   help="checkpoint block [steps] (default ~sqrt(n); 0 = none)")
    p.add_argument("--dt", type=_positive("dt"), default=0.0005, help="time step [s]")
    p.add_argument("--set", action="append", metavar="OPTION=VALUE",
                   help="model option, e.g. reflex.glu_factor=0.7")
    p.add_argument("--out", default="results/sensitivity", help="output directory")
    p.set_defaults(fn=cmd_sensitivity)
    return ap


def _sensitivity_smoothed(args) -> int:
    from reflex_mjx import api, gradient_cmd

    if args.samples < 1:
        raise UserError(f"samples must be >= 1, got {args.samples}")
    if not (args.sigma > 0 and math.isfinite(args.sigma)):
        raise UserError(f"sigma must be positive, got {args.sigma}")
    if not args.warmup >= 0:
        raise UserError(f"warmup must be >= 0, got {args.warmup}")
    if args.method == "regression" and args.samples <= 48:
        raise UserError(f"the regression estimator needs more than 48 sample pairs, got "
                        f"{args.samples} (or use --method mean)")
    cfg = _sim_cfg(args)
    vec = api.load_params(args.params)
    try:
        s = gradient_cmd.run(vec, args.out, strides=args.strides, warmup=args.warmup,
                             samples=args.samples, sigma=args.sigma, method=args.method,
                             cfg=cfg, step_kernel=args.step_kernel, fd=args.fd_check,
                             fd_samples=args.fd_samples, seed=args.seed,
                             log=lambda m: print(m, file=sys.stderr))
    except ValueError as e:
        raise UserError(str(e)) from None
    y = s["outcomes"]
    print(f"smoothed gradient over {s['horizon_s']:.2f} s after {s['warmup_s']:g} s: speed "
          f"{y['speed']:.3f} m/s, CoT {y['cot']:.3f} J/(kg m); {s['wall_gradient_s']:.1f} s "
          f"for the gradient, compile included -> "
          f"{Path(args.out) / 'sensitivity.csv'}")
    if "fd_check" in s:
        for kind in ("plain", "smoothed"):
            for h, by in s["fd_check"][kind].items():
                print(f"  {kind:8s} step {h:>6s}: " + ", ".join(
                    f"{o} r {a['pearson']:.2f} signs {a['top_sign_agree']}/{a['top_n']}"
                    if a["pearson"] is not None else f"{o} r n/a" for o, a in by.items()))
    return 0


def _setup_devices(argv) -> None:
    """Host-device split must happen before jax is imported."""
    n = None
    for i, a in enumerate(argv):
        if a == "--cpu-devices" and i + 1 < len(argv):
            n = argv[i + 1]
        elif a.startswith("--cpu-devices="):
            n = a.split("=", 1)[1]
    if n is not None and n.isdigit() and int(n) > 1:
        flags = os.environ.get("XLA_FLAGS", "")
        if "xla_force_host_platform_device_count" not in flags:
            os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}"
    if "--device" in argv and argv[argv.index("--device") + 1:][:1] == ["cpu"]:
        os.environ.setdefault("JAX_PLATFORMS", "cpu")


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    _setup_devices(argv)
    ap = build_parser()
    args = ap.parse_args(argv)
    from reflex_mjx import cache
    from reflex_mjx.params import ParamError

    cache.enable_compilation_cache(not args.no_compile_cache
                                   and os.environ.get("REFLEX_MJX_COMPILE_CACHE", "1") != "0")

    try:
        return args.fn(args)
    except (UserError, ParamError, FileNotFoundError) as e:
        print(f"reflex-mjx: error: {e}", file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"reflex-mjx: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("reflex-mjx: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
