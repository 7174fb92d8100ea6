"""CMA-ES over the 48 parameters with whole generations in one XLA call.

The search runs in the unit cube of the parameter bounds (``params.to_unit``);
a boolean mask of parameter groups selects the free parameters, the others stay
at the starting values. One generation = ask -> evaluate the population (vmap of
the rollout, sharded over local devices) -> tell, jit-compiled once.

Run directories hold ``config.json``, ``history.csv``, ``best.toml`` (same
format as ``assets/params``), ``best.json`` and ``checkpoint.pkl`` (written
atomically every N generations and on Ctrl-C). Random keys are derived from the
seed and the generation index, so a resumed run reproduces the uninterrupted
one exactly.

References:
  [H2006] Hansen 2006, The CMA evolution strategy: a comparing review.
  [AH2005] Auger & Hansen 2005, IPOP restarts.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import pickle
import signal
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from evosax.algorithms import CMA_ES

from reflex_mjx import params as params_lib
from reflex_mjx import sim

SUMMARY_KEYS = ("cost", "fell", "steady", "t_walk", "cot", "n_strikes", "d_steady")


@dataclasses.dataclass(frozen=True)
class OptimizeConfig:
    """CMA-ES settings.

    Attributes:
      popsize: population size per CMA-ES run.
      generations: total generations (over all restarts).
      sigma: initial step size in the unit cube of the bounds.
      seed: random seed.
      duration: simulated time per evaluation [s].
      v_target: (vx, vy) target speed [m/s].
      groups: parameter groups that are optimized.
      checkpoint_every: generations between checkpoints.
      restart: "none" or "ipop" (restart with twice the population when the
        best cost stagnates for ``stagnation`` generations or sigma collapses).
      stagnation: generations without improvement of the best that trigger a
        restart.
      n_devices: local devices to shard the population over (None = all).
      chunk: evaluate at most this many walkers per device in one vectorized
        batch (larger populations are evaluated in chunks inside the same XLA
        call; keeps the CPU runtime clear of its large-batch stall). None = 128
        on CPU, unlimited on accelerators.
      dt: simulation step [s].
      max_wall_s: stop (with a checkpoint) once a run has used this much wall
        time [s]; None = no limit. Resume continues where it stopped.
      sim_options: model/cost option overrides, as ``sim.with_options`` keys
        (e.g. {"cost.fall_measure": "progress"}).
      n_runs: independent CMA-ES runs (different random streams, same start)
        advanced together: their populations are evaluated in one batch of
        n_runs x popsize walkers per generation, which fills a GPU whose step
        latency does not grow with the batch. IPOP restarts need n_runs = 1.
      robust: replicas per individual. Each individual is simulated ``robust``
        times, replica 0 unperturbed and the others from initial conditions
        moved by fixed random offsets (std ``robust_noise`` in unit-cube units
        of the "initial" group); its cost is the worst replica's. Selects gaits
        whose steadiness survives small state changes (and float rounding).
      robust_noise: std of the initial-condition offsets (unit cube).
      check_dts: further time steps [s] at which every individual is also
        simulated (unperturbed); its cost is the worst over all its rollouts.
        Selects gaits that do not depend on the step size: a gait found at
        0.5 ms alone can fall in the converged (0.25 ms and finer) dynamics
        (benchmarks/RESULTS.md, time step).
      unroll: ``lax.scan`` unroll factor of the rollout (None =
        :func:`default_unroll`).
      step_kernel: how the population is evaluated (:func:`step_kernel_kind`):
        "auto" (default), "on", "off" (the XLA step), or a kernel by name: "c"
        (:mod:`reflex_mjx.ckernel`, CPUs), "cuda" (:mod:`reflex_mjx.cukernel`)
        or "triton" (:mod:`reflex_mjx.kernel`) on GPUs.
    """

    popsize: int = 32
    generations: int = 100
    sigma: float = 0.05
    seed: int = 0
    duration: float = 10.0
    v_target: tuple = (1.3, 0.0)
    groups: tuple = ("sagittal", "lateral", "initial")
    checkpoint_every: int = 5
    restart: str = "ipop"
    stagnation: int = 40
    n_devices: int | None = None
    chunk: int | None = None
    dt: float = 0.0005
    max_wall_s: float | None = None
    sim_options: tuple = ()
    n_runs: int = 1
    robust: int = 1
    robust_noise: float = 0.01
    unroll: int | None = None
    check_dts: tuple = ()
    step_kernel: str = "auto"

    def validate(self) -> None:
        if self.popsize < 4:
            raise ValueError(f"popsize must be >= 4, got {self.popsize}")
        if self.generations < 1:
            raise ValueError(f"generations must be >= 1, got {self.generations}")
        if not self.sigma > 0:
            raise ValueError(f"sigma must be positive, got {self.sigma}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be positive, got {self.duration}")
        if not self.dt > 0:
            raise ValueError(f"dt must be positive, got {self.dt}")
        if self.restart not in ("none", "ipop"):
            raise ValueError(f"restart must be 'none' or 'ipop', got {self.restart!r}")
        if self.n_runs < 1:
            raise ValueError(f"n_runs must be >= 1, got {self.n_runs}")
        if self.unroll is not None and self.unroll < 1:
            raise ValueError(f"unroll must be >= 1, got {self.unroll}")
        if self.robust < 1:
            raise ValueError(f"robust must be >= 1, got {self.robust}")
        if not (math.isfinite(self.robust_noise) and self.robust_noise >= 0):
            raise ValueError(f"robust_noise must be >= 0, got {self.robust_noise}")
        for h in self.check_dts:
            if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
                raise ValueError(f"check_dts must be positive time steps, got {h!r}")
        check_step_kernel_mode(self.step_kernel)
        if self.n_runs > 1 and self.restart != "none":
            raise ValueError("several runs at once (n_runs > 1) need restart='none'")


def pad_to(n: int, k: int) -> int:
    """Smallest multiple of k that is >= n."""
    return -(-n // k) * k


def default_unroll() -> int:
    """Scan unroll factor: 1. With the fused step, unroll 2 raises the CPU compile
    time past the 30 s budget for no gain beyond the run-to-run spread
    (benchmarks/RESULTS.md); on GPUs unroll 4 bought 6 % at 19 s more compile."""
    return 1


def default_chunk() -> int | None:
    """Walkers per vectorized batch: 128 on CPU (the XLA CPU runtime stalls on
    very large vmapped scans), unlimited elsewhere."""
    return 128 if jax.default_backend() == "cpu" else None


def replica_offsets(table: params_lib.ParamTable, robust: int, noise: float,
                    seed: int = 0) -> np.ndarray:
    """(robust, 48) parameter-value offsets of the robust replicas: row 0 is zero,
    the others move the "initial" group by N(0, noise) in unit-cube units."""
    rng = np.random.default_rng(seed)
    z = rng.normal(0.0, noise, (robust, len(table.names)))
    z[0] = 0.0
    z[:, ~table.mask(("initial",))] = 0.0
    return (z * (table.hi - table.lo)).astype(np.float32)


def worst_replica(out: dict, n: int, robust: int) -> dict:
    """Reduce (n * robust,) summaries to (n,): each individual keeps the summary
    of its worst (highest-cost) replica."""
    if robust == 1:
        return out
    cost = out["cost"].reshape(n, robust)
    cost = jnp.where(jnp.isfinite(cost), cost, jnp.inf)
    i = jnp.argmax(cost, axis=1)
    return {k: jnp.take_along_axis(v.reshape(n, robust), i[:, None], axis=1)[:, 0]
            for k, v in out.items()}


def worst_of(evals):
    """Function (P, 48) -> (P,) summaries that runs every evaluation in ``evals``
    on the population and keeps each individual's worst (highest-cost) one."""

    def evaluate(pop):
        outs = [e(pop) for e in evals]
        stacked = {k: jnp.stack([o[k] for o in outs], axis=1).reshape(-1) for k in outs[0]}
        return worst_replica(stacked, pop.shape[0], len(outs))

    return evaluate


STEP_KERNEL_MODES = ("auto", "on", "off", "c", "cuda", "triton")
# which kernel "auto" and "on" take on GPUs where it can be built: the CUDA
# kernel (reflex_mjx.cukernel, each walker's step spread over the warps of a
# block) took 27.6-27.9 us per step at 64 walkers on an H100 against 122.4 us
# for the Triton kernel and 156-157 us for the XLA step, and 2.53 s for 4096
# walkers x 20 s against 8.2 s for the XLA step (benchmarks/RESULTS.md)
GPU_STEP_KERNEL = "cuda"


def check_step_kernel_mode(mode: str) -> None:
    if mode not in STEP_KERNEL_MODES:
        raise ValueError(f"step_kernel must be one of {STEP_KERNEL_MODES}, got {mode!r}")


# where the CUDA kernel cannot be built, "auto" uses the Triton step kernel up to
# this many walkers per device. On an H100 it beats the XLA step at 16-128 walkers: 122 us per step at 16-64 against 160,
# and 148 us at 128. It is slower from 256 on: 283 us at 256, 4.5x slower at 1024
# (benchmarks/RESULTS.md). The CPU step kernel (compiled C) has no such limit.
STEP_KERNEL_AUTO_MAX_BATCH = 128

# "auto" on a GPU backend evaluates a population of at most this many walkers
# per host core with the host's C kernel (a callback from the GPU computation;
# None: never). On the 16-core hosts of the H100 and H200 nodes the C kernel
# took 6.9-7.7 us per step at 64 walkers (called from the GPU computation) and
# 62 us at 1024; the CUDA kernel took 27.9 us at 64 and 52.8 us at 1024 on the
# H100. The crossover near 50 walkers per core is kept below with 32.
GPU_HOST_WALKERS_PER_CORE: int | None = 32


def step_kernel_kind(env: sim.Env, mode: str = "auto", batch: int | None = None,
                     host: bool = True) -> str | None:
    """Which step kernel evaluates a population of ``batch`` walkers per device
    (None = a small population): "c" (:mod:`reflex_mjx.ckernel`, CPUs), "cuda"
    (:mod:`reflex_mjx.cukernel`, CUDA GPUs with nvcc or NVRTC), "triton"
    (:mod:`reflex_mjx.kernel`, GPUs), or None for the vmapped XLA step.

    "c", "cuda" and "triton" name the kernel; "on" and "off" force the choice;
    "auto" takes a kernel with the fused pipeline only: on CPUs the C kernel
    where a C compiler is found and x64 is off (it is float32 code); on GPUs
    the host's C kernel for populations of at most
    :data:`GPU_HOST_WALKERS_PER_CORE` walkers per host core (where ``batch`` is
    given and ``host``: one device evaluates the population), else
    :data:`GPU_STEP_KERNEL` where the CUDA kernel can be built,
    else the Triton kernel for at most :data:`STEP_KERNEL_AUTO_MAX_BATCH`
    walkers."""
    check_step_kernel_mode(mode)
    if mode not in ("auto", "off") and env.cfg.pipeline != "fused":
        raise ValueError(f"step_kernel={mode!r} needs pipeline='fused', got "
                         f"{env.cfg.pipeline!r}")
    if mode in ("c", "cuda", "triton"):
        return mode
    if mode == "off" or env.cfg.pipeline != "fused":
        return None
    from reflex_mjx import ckernel

    def c_usable():  # the C kernel is float32 code and needs a C compiler
        return not jax.config.read("jax_enable_x64") and ckernel.available()

    backend = jax.default_backend()
    if backend == "gpu":
        from reflex_mjx import cukernel

        if (mode == "auto" and host and GPU_HOST_WALKERS_PER_CORE and batch is not None
                and batch <= GPU_HOST_WALKERS_PER_CORE * ckernel.default_threads()
                and c_usable()):
            return "c"
        if GPU_STEP_KERNEL == "cuda" and cukernel.available():
            return "cuda"
        small = batch is None or batch <= STEP_KERNEL_AUTO_MAX_BATCH
        return "triton" if mode == "on" or small else None
    if mode == "on":
        return "c"
    return "c" if backend == "cpu" and c_usable() else None


def use_step_kernel(env: sim.Env, mode: str = "auto", batch: int | None = None) -> bool:
    """Whether a population is evaluated with a step kernel
    (:func:`step_kernel_kind` is not None)."""
    return step_kernel_kind(env, mode, batch) is not None


def make_population_eval(env: sim.Env, phys: sim.PhysParams, n_steps: int,
                         n_devices: int = 1, chunk: int | None = None, unroll: int = 1,
                         offsets: np.ndarray | None = None, step_kernel: str = "auto"):
    """Function (P, 48) values -> dict of (P,) summaries, sharded over devices.

    The population is padded to a multiple of ``n_devices`` (padding repeats the
    last individual and is dropped again). With ``offsets`` (R, 48) every
    individual is simulated R times with those parameter offsets (clipped to the
    bounds) and scored by its worst replica (:func:`worst_replica`).
    ``step_kernel`` (:func:`use_step_kernel`) runs each device's walkers through
    the step kernel instead of the vmapped XLA step. Not jitted: call inside a
    jit.
    """
    if offsets is not None and len(offsets) > 1:
        inner = make_population_eval(env, phys, n_steps, n_devices, chunk, unroll,
                                     step_kernel=step_kernel)
        off = jnp.asarray(offsets)
        lo, hi = (jnp.asarray(env.table.lo, jnp.float32), jnp.asarray(env.table.hi, jnp.float32))

        def eval_robust(pop):
            n, r = pop.shape[0], off.shape[0]
            rep = jnp.clip(pop[:, None, :] + off[None], lo, hi).reshape(n * r, -1)
            return worst_replica(inner(rep.astype(pop.dtype)), n, r)

        return eval_robust

    keys = SUMMARY_KEYS
    chunk = chunk or default_chunk()

    def eval_one(pv):
        out = sim.evaluate(env, pv, phys, n_steps, unroll=unroll)
        return {k: out[k] for k in keys}

    if step_kernel_kind(env, step_kernel) == "c":
        from reflex_mjx import ckernel

        # one call for the whole population: the C kernel's threads share
        # the cores that host devices would split
        return ckernel.make_population_eval(env, phys, n_steps, keys=keys)

    kernel_evals: dict = {}  # one per kernel: its step plan is made once

    def kernel_eval(kind: str):
        if kind not in kernel_evals:
            from reflex_mjx import ckernel, cukernel, kernel

            mod = {"c": ckernel, "cuda": cukernel, "triton": kernel}[kind]
            kernel_evals[kind] = mod.make_population_eval(env, phys, n_steps, keys=keys)
        return kernel_evals[kind]

    def eval_local(pop):
        b = pop.shape[0]
        kind = step_kernel_kind(env, step_kernel, b, host=n_devices <= 1)
        if kind is not None:
            return kernel_eval(kind)(pop)
        if chunk is not None and b > chunk:
            return jax.lax.map(eval_one, pop, batch_size=chunk)
        return jax.vmap(eval_one)(pop)

    if n_devices <= 1:
        return eval_local

    from jax.sharding import PartitionSpec as P

    devices = jax.local_devices()[:n_devices]
    mesh = jax.sharding.Mesh(np.array(devices), ("pop",))
    sharded = jax.shard_map(eval_local, mesh=mesh, in_specs=P("pop"), out_specs=P("pop"),
                            check_vma=False)

    def eval_pop(pop):
        n = pop.shape[0]
        n_pad = pad_to(n, n_devices)
        if n_pad != n:
            pop = jnp.concatenate([pop, jnp.repeat(pop[-1:], n_pad - n, axis=0)])
        out = sharded(pop)
        return {k: v[:n] for k, v in out.items()}

    return eval_pop


def sanitize(fitness: jax.Array, worst: float) -> jax.Array:
    """Replace non-finite fitness by the worst finite cost."""
    return jnp.where(jnp.isfinite(fitness), fitness, worst)


class Optimizer:
    """One CMA-ES optimization (with optional IPOP restarts), resumable."""

    def __init__(self, cfg: OptimizeConfig, start: np.ndarray, run_dir: str | os.PathLike,
                 sim_cfg: sim.SimConfig | None = None, log=print):
        cfg.validate()
        self.cfg = cfg
        self.log = log
        self.run_dir = Path(run_dir)
        self.table = params_lib.default_table()
        self.start = params_lib.validate(start, self.table)
        sim_cfg = sim_cfg or sim.SimConfig()
        sim_cfg = sim.with_options(sim_cfg, dt=cfg.dt,
                                   **{"cost.v_target": tuple(cfg.v_target)},
                                   **dict(cfg.sim_options))
        self.sim_cfg = sim_cfg
        self.env = sim.make_env(sim_cfg)
        self.phys = sim.default_phys()
        self.n_steps = sim.n_steps_for(cfg.duration, cfg.dt)
        self.check_envs = [(sim.make_env(sim.with_options(sim_cfg, dt=float(h))),
                            sim.n_steps_for(cfg.duration, float(h))) for h in cfg.check_dts]
        self.mask = self.table.mask(tuple(cfg.groups))
        self.n_free = int(self.mask.sum())
        if self.n_free == 0:
            raise ValueError("no free parameters: check groups")
        n_dev = cfg.n_devices or len(jax.local_devices())
        if n_dev > len(jax.local_devices()):
            raise ValueError(f"{n_dev} devices requested, {len(jax.local_devices())} present")
        self.n_devices = n_dev
        self.worst = 2.0 * sim_cfg.cost.c_l
        self._gen_fns = {}

    # -- vector <-> search space
    def to_full(self, z):
        """(n_free,) unit-cube point -> (48,) parameter values (jax)."""
        full_z = jnp.asarray(params_lib.to_unit(self.start, self.table))
        full_z = full_z.at[np.where(self.mask)[0]].set(z)
        return params_lib.from_unit(full_z, self.table)

    def z0(self):
        return jnp.asarray(params_lib.to_unit(self.start, self.table)[self.mask], jnp.float32)

    def population_eval(self):
        """The generation's evaluation, (P, 48) values -> (P,) summaries: the robust
        replicas at ``dt`` and one rollout per ``check_dts`` entry, each individual
        scored by its worst. Not jitted."""
        offsets = replica_offsets(self.table, self.cfg.robust, self.cfg.robust_noise,
                                  self.cfg.seed)
        unroll = self.cfg.unroll or default_unroll()
        sk = self.cfg.step_kernel
        evaluate = make_population_eval(self.env, self.phys, self.n_steps, self.n_devices,
                                        self.cfg.chunk, offsets=offsets, unroll=unroll,
                                        step_kernel=sk)
        if not self.check_envs:
            return evaluate
        return worst_of([evaluate] + [make_population_eval(env, self.phys, n, self.n_devices,
                                                           self.cfg.chunk, unroll=unroll,
                                                           step_kernel=sk)
                                      for env, n in self.check_envs])

    def _generation_fn(self, popsize: int):
        if popsize in self._gen_fns:
            return self._gen_fns[popsize]
        es = CMA_ES(population_size=popsize, solution=jnp.zeros(self.n_free, jnp.float32))
        es_params = es.default_params.replace(std_init=self.cfg.sigma)
        evaluate = self.population_eval()

        def generation(key, state):
            k_ask, k_tell = jax.random.split(key)
            pop, state = es.ask(k_ask, state, es_params)
            pop = jnp.clip(pop, 0.0, 1.0)
            full = jax.vmap(self.to_full)(pop).astype(jnp.float32)
            out = evaluate(full)
            fit = sanitize(out["cost"], self.worst)
            state, _ = es.tell(k_tell, pop, fit, state, es_params)
            return state, fit, pop, out

        n_runs = self.cfg.n_runs

        def multi_generation(key, states):
            # K independent CMA-ES states, one evaluation batch of K x P walkers
            keys = jax.random.split(key, n_runs)

            def ask(k, st):
                k_ask, k_tell = jax.random.split(k)
                pop, st = es.ask(k_ask, st, es_params)
                return jnp.clip(pop, 0.0, 1.0), st, k_tell

            pops, states, k_tells = jax.vmap(ask)(keys, states)
            flat = pops.reshape(n_runs * popsize, -1)
            out = evaluate(jax.vmap(self.to_full)(flat).astype(jnp.float32))
            fit = sanitize(out["cost"], self.worst)
            states = jax.vmap(lambda k, p, f, st: es.tell(k, p, f, st, es_params)[0])(
                k_tells, pops, fit.reshape(n_runs, popsize), states)
            return states, fit, flat, out

        if jax.process_count() > 1:
            if n_runs > 1:
                raise ValueError("n_runs > 1 is not supported in multi-process runs")
            generation = self._multihost_generation(es, es_params, evaluate)
        elif n_runs > 1:
            generation = jax.jit(multi_generation)
        else:
            generation = jax.jit(generation)
        fn = (es, es_params, generation)
        self._gen_fns[popsize] = fn
        return fn

    def _multihost_generation(self, es, es_params, evaluate):
        """Generation over several processes (jax.distributed): every process runs
        the same ask/tell (same keys -> identical state everywhere) and evaluates
        its contiguous slice of the population on its local devices; the
        fitness slices are all-gathered before tell."""
        from reflex_mjx import distributed

        n_proc, pid = jax.process_count(), jax.process_index()

        @jax.jit
        def ask(key, state):
            k_ask, k_tell = jax.random.split(key)
            pop, state = es.ask(k_ask, state, es_params)
            pop = jnp.clip(pop, 0.0, 1.0)
            return pop, jax.vmap(self.to_full)(pop).astype(jnp.float32), state, k_tell

        ev = jax.jit(evaluate)

        @jax.jit
        def tell(k_tell, pop, fit, state):
            state, _ = es.tell(k_tell, pop, fit, state, es_params)
            return state

        def generation(key, state):
            pop, full, state, k_tell = ask(key, state)
            n = full.shape[0]
            per = pad_to(n, n_proc) // n_proc
            full_p = jnp.concatenate([full, jnp.repeat(full[-1:], per * n_proc - n, 0)])
            local = ev(full_p[pid * per:(pid + 1) * per])
            local = {k: np.asarray(v) for k, v in local.items()}
            parts = distributed.allgather(f"gen{int(state.generation_counter)}", local)
            out = {k: jnp.asarray(np.concatenate([p[k] for p in parts])[:n])
                   for k in local}
            fit = sanitize(out["cost"], self.worst)
            return tell(k_tell, pop, fit, state), fit, pop, out

        return generation

    # -- checkpoints
    @property
    def ckpt_path(self) -> Path:
        return self.run_dir / "checkpoint.pkl"

    @property
    def is_writer(self) -> bool:
        """Only process 0 writes run files (multi-host runs)."""
        return jax.process_index() == 0

    def _save_ckpt(self, ck: dict) -> None:
        if not self.is_writer:
            return
        tmp = self.ckpt_path.with_suffix(".tmp")
        with open(tmp, "wb") as f:
            pickle.dump(ck, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.ckpt_path)

    def _write_best(self, z_best, cost_best, gen) -> None:
        if not self.is_writer:
            return
        vec = np.asarray(self.to_full(jnp.asarray(z_best)), np.float64)
        vec = np.clip(vec, self.table.lo, self.table.hi)
        header = (f"best of reflex-mjx optimize, generation {gen}, cost {cost_best:.4f}\n"
                  f"duration {self.cfg.duration} s, dt {self.cfg.dt} s, "
                  f"v_target {list(self.cfg.v_target)}, seed {self.cfg.seed}")
        model_opts = {k: v for k, v in dict(self.cfg.sim_options or ()).items()
                      if k.split(".", 1)[0] in params_lib.MODEL_OPTION_GROUPS}
        params_lib.save(self.run_dir / "best.toml", vec, self.table, header, model_opts)
        params_lib.save(self.run_dir / "best.json", vec, self.table, header, model_opts)

    def run(self, resume: bool = False) -> dict:
        """Run (or continue) the optimization; returns the final checkpoint dict."""
        cfg = self.cfg
        self.run_dir.mkdir(parents=True, exist_ok=True)
        hist_path = self.run_dir / "history.csv"
        if resume:
            if not self.ckpt_path.is_file():
                raise FileNotFoundError(f"no checkpoint in {self.run_dir}")
            with open(self.ckpt_path, "rb") as f:
                ck = pickle.load(f)
            # drop history rows written after the checkpoint (killed mid-way)
            if hist_path.is_file() and self.is_writer:
                rows = list(csv.reader(open(hist_path)))
                keep = [rows[0]] + [r for r in rows[1:] if int(r[0]) < ck["gen"]]
                with open(hist_path, "w", newline="") as f:
                    csv.writer(f).writerows(keep)
            self.log(f"resuming {self.run_dir} at generation {ck['gen']}")
        elif self.is_writer:
            (self.run_dir / "config.json").write_text(json.dumps(
                {"optimize": dataclasses.asdict(self.cfg),
                 "start": dict(zip(self.table.names, map(float, self.start), strict=True))},
                indent=1))
            with open(hist_path, "w", newline="") as f:
                csv.writer(f).writerow(["gen", "restart", "popsize", "best_cost",
                                        "gen_best", "gen_mean", "n_walk", "n_steady",
                                        "sigma", "gen_s"])
        if not resume:
            ck = None

        root = jax.random.key(cfg.seed)
        if ck is None:
            es, es_params, _ = self._generation_fn(cfg.popsize)
            k_init = jax.random.fold_in(root, 2**31 - 1)
            if cfg.n_runs > 1:
                state = jax.vmap(lambda k: es.init(k, self.z0(), es_params))(
                    jax.random.split(k_init, cfg.n_runs))
            else:
                state = es.init(k_init, self.z0(), es_params)
            ck = {"gen": 0, "restart": 0, "popsize": cfg.popsize,
                  "state": jax.device_get(state), "best_cost": float("inf"),
                  "best_z": np.asarray(self.z0()), "best_gen": 0, "last_improve": 0}

        interrupted = {"flag": False}

        def on_sigint(signum, frame):
            interrupted["flag"] = True

        old = signal.signal(signal.SIGINT, on_sigint)
        try:
            self._loop(ck, root, hist_path, interrupted)
        finally:
            signal.signal(signal.SIGINT, old)
        return ck

    def _loop(self, ck, root, hist_path, interrupted):
        cfg = self.cfg
        es, es_params, gen_fn = self._generation_fn(ck["popsize"])
        state = jax.tree.map(jnp.asarray, ck["state"])
        t_run = time.time()
        gens_done = 0
        while ck["gen"] < cfg.generations:
            g = ck["gen"]
            key = jax.random.fold_in(root, g)
            t0 = time.time()
            state, fit, pop, out = gen_fn(key, state)
            # host round trip: keeps input placement/dtypes identical every call,
            # so the generation never recompiles
            state = jax.tree.map(jnp.asarray, jax.device_get(state))
            fit = np.asarray(fit)
            dt_gen = time.time() - t0
            gens_done += 1
            i_best = int(np.argmin(fit))
            if fit[i_best] < ck["best_cost"]:
                ck["best_cost"] = float(fit[i_best])
                ck["best_z"] = np.asarray(pop[i_best])
                ck["best_gen"] = g
                ck["last_improve"] = g
                self._write_best(ck["best_z"], ck["best_cost"], g)
            n_walk = int(np.sum(~np.asarray(out["fell"])))
            n_steady = int(np.sum(np.asarray(out["steady"])))
            sigma = float(jnp.mean(state.std))  # mean over runs when n_runs > 1
            if self.is_writer:
                with open(hist_path, "a", newline="") as f:
                    csv.writer(f).writerow([g, ck["restart"], ck["popsize"], ck["best_cost"],
                                        float(fit[i_best]), float(np.mean(fit)), n_walk,
                                        n_steady, sigma, round(dt_gen, 3)])
            ck["gen"] = g + 1
            per_gen = (time.time() - t_run) / gens_done
            eta = per_gen * (cfg.generations - ck["gen"])
            self.log(f"gen {g:4d} | best {ck['best_cost']:8.3f} | gen best {fit[i_best]:8.3f}"
                     f" mean {np.mean(fit):8.3f} | walk {n_walk:3d}/{len(fit)} steady "
                     f"{n_steady:3d} | t_walk max {float(np.max(out['t_walk'])):5.2f} s | "
                     f"sigma {sigma:.4f} | {dt_gen:6.2f} s/gen | ETA {eta / 60:6.1f} min")
            # restarts (IPOP): stagnation or collapsed step size
            if cfg.restart == "ipop" and ck["gen"] < cfg.generations and (
                    g - ck["last_improve"] >= cfg.stagnation or sigma < 1e-4):
                ck["restart"] += 1
                ck["popsize"] *= 2
                ck["last_improve"] = g
                self.log(f"restart {ck['restart']}: popsize {ck['popsize']}")
                es, es_params, gen_fn = self._generation_fn(ck["popsize"])
                state = es.init(
                    jax.random.fold_in(jax.random.fold_in(root, 2**31 - 1), ck["restart"]),
                    jnp.asarray(ck["best_z"]), es_params)
                state = jax.tree.map(jnp.asarray, jax.device_get(state))
            ck["state"] = jax.device_get(state)
            last = ck["gen"] >= cfg.generations
            out_of_time = (cfg.max_wall_s is not None
                           and time.time() - t_run + per_gen > cfg.max_wall_s)
            if (interrupted["flag"] or last or out_of_time
                    or ck["gen"] % cfg.checkpoint_every == 0):
                self._save_ckpt(ck)
            if out_of_time and not last:
                self.log(f"wall-time budget reached: checkpoint saved at generation "
                         f"{ck['gen']}")
                return
            if interrupted["flag"]:
                self.log(f"interrupted: checkpoint saved at generation {ck['gen']}; "
                         f"continue with --resume {self.run_dir}")
                sys.exit(130)
