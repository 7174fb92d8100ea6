"""CMA-ES over the 48 parameters with whole generations in one XLA call.

The search runs in the unit cube of the parameter bounds (``params.to_unit``);
a boolean mask of parameter groups selects the free parameters, the others stay
at the starting values. One generation = ask -> evaluate the population (vmap of
the rollout, sharded over local devices) -> tell, jit-compiled once.

Run directories hold ``config.json``, ``history.csv``, ``best.toml`` (same
format as ``assets/params``), ``best.json`` and ``checkpoint.npz`` (written
atomically every N generations and on Ctrl-C: the CMA-ES state's arrays and the
best point as arrays, the counters as JSON text; no pickles, so loading a run
directory from elsewhere runs no code). Random keys are derived from the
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
import signal
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from evosax.algorithms import CMA_ES

from reflex_mjx import population, sim
from reflex_mjx import params as params_lib
from reflex_mjx.kernels import select
from reflex_mjx.scenario import MAX_SLOPE, push_row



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
      check_kernels: further step kernels (``step_kernel`` modes, e.g. ("off",),
        the XLA step) on which every individual is also simulated, unperturbed at
        ``dt``; its cost is the worst over all its rollouts. Selects gaits that do
        not walk on one kernel's float rounding alone: a best held by the C kernel's
        rollouts can fall alone on the XLA step (experiments/README.md, session 8).
      unroll: ``lax.scan`` unroll factor of the rollout (None =
        :func:`reflex_mjx.population.default_unroll`).
      slope: ground incline as rise over run (+ uphill along +x); 0 = level. The
        walker is searched on this plane (``sim.default_phys``'s slope).
      pushes: push scenarios that every individual is also walked through, each
        (direction, magnitude [N], start [s], duration [s]) with the direction
        "forward", "backward", "left", "right" (the trunk's heading frame) or a
        3-vector; with pushes, each individual walks once unpushed and once per
        push, and ``push_score`` ("worst" or "mean" cost over them) scores it.
      step_kernel: how the population is evaluated
        (:func:`reflex_mjx.kernels.select.step_kernel_kind`):
        "auto" (default), "on", "off" (the XLA step), or a kernel by name: "c"
        (:mod:`reflex_mjx.kernels.c`, CPUs), "cuda" (:mod:`reflex_mjx.kernels.cuda`)
        or "triton" (:mod:`reflex_mjx.kernels.scalar`) on GPUs.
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
    check_kernels: tuple = ()
    step_kernel: str = "auto"
    slope: float = 0.0
    pushes: tuple = ()
    push_score: str = "worst"
    bounds: tuple = ()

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
        select.check_step_kernel_mode(self.step_kernel)
        for k in self.check_kernels:
            select.check_step_kernel_mode(k)
        if not (math.isfinite(self.slope) and abs(self.slope) <= MAX_SLOPE):
            raise ValueError(f"slope must be a rise over run within +-{MAX_SLOPE}, "
                             f"got {self.slope}")
        for p in self.pushes:
            if len(p) != 4:
                raise ValueError(f"a push is (direction, magnitude N, start s, duration s), "
                                 f"got {p!r}")
            push_row(p[0], float(p[1]), float(p[2]), float(p[3]))  # checks the direction
            if not (float(p[1]) >= 0 and float(p[3]) > 0 and
                    0 <= float(p[2]) < self.duration):
                raise ValueError(f"push {p!r}: needs magnitude >= 0, duration > 0 and a "
                                 f"start inside the {self.duration:g} s rollout")
        if self.push_score not in population.PUSH_SCORES:
            raise ValueError(f"push_score must be one of {population.PUSH_SCORES}, got "
                             f"{self.push_score!r}")
        if self.pushes and self.robust > 1:
            raise ValueError("pushes and robust replicas do not combine; use one")
        if "cost.v_target" in dict(self.sim_options):
            raise ValueError("give the target speed as v_target, not as the "
                             "cost.v_target option")
        params_lib.with_bounds(params_lib.default_table(), self.bounds)  # checks them
        if self.n_runs > 1 and self.restart != "none":
            raise ValueError("several runs at once (n_runs > 1) need restart='none'")


CHECKPOINT = "checkpoint.npz"
_CK_COUNTERS = ("gen", "restart", "popsize", "best_cost", "best_gen", "last_improve")


class CheckpointError(ValueError):
    """A checkpoint that cannot be trusted or read (one line says why)."""


def write_checkpoint(path: Path, ck: dict) -> None:
    """Write ``ck`` atomically as one ``.npz``: the CMA-ES state's leaves
    (``state_<k>``), the best point (``best_z``) and the counters as JSON text
    (``meta``)."""
    leaves = jax.tree.leaves(jax.device_get(ck["state"]))
    meta = {k: ck[k] for k in _CK_COUNTERS}
    meta["format"] = 1
    meta["n_state"] = len(leaves)
    arrays = {f"state_{k}": np.asarray(v) for k, v in enumerate(leaves)}
    arrays["best_z"] = np.asarray(ck["best_z"])
    arrays["meta"] = np.array(json.dumps(meta))
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def checkpoint_generation(run_dir) -> int | None:
    """The generation a run directory's checkpoint reached (None: no checkpoint)."""
    path = Path(run_dir) / CHECKPOINT
    if not path.is_file():
        return None
    return int(_read_npz(path)[0]["gen"])


def _read_npz(path: Path) -> tuple[dict, dict]:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except ValueError as e:  # an object array: it would need a pickle to load
        raise CheckpointError(f"{path}: refused: it holds Python objects, which only a "
                              f"pickle can load and which could run code ({e})") from None
    except (OSError, EOFError, KeyError) as e:
        raise CheckpointError(f"{path}: not a readable checkpoint ({e})") from None
    try:
        meta = json.loads(str(arrays.pop("meta")))
        missing = [k for k in (*_CK_COUNTERS, "n_state") if k not in meta]
    except (KeyError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path}: no readable counters ({e})") from None
    if missing or meta.get("format") != 1:
        raise CheckpointError(f"{path}: not a reflex-mjx checkpoint (format "
                              f"{meta.get('format')!r}, missing {missing})")
    return meta, arrays


def read_checkpoint(run_dir, template) -> dict:
    """The checkpoint of ``run_dir``; ``template(popsize)`` gives the CMA-ES state
    whose structure, shapes and dtypes the stored arrays must have. A checkpoint
    that is a pickle, holds objects, or does not match is refused
    (:class:`CheckpointError`), never executed."""
    run_dir = Path(run_dir)
    path = run_dir / CHECKPOINT
    if not path.is_file():
        if (run_dir / "checkpoint.pkl").is_file():
            raise CheckpointError(f"{run_dir / 'checkpoint.pkl'}: a pickled checkpoint of an "
                                  "older version; refused, since loading a pickle can run "
                                  "code (start the run again)")
        raise FileNotFoundError(f"no checkpoint in {run_dir}")
    meta, arrays = _read_npz(path)
    ref = template(int(meta["popsize"]))
    ref_leaves, tree = jax.tree.flatten(ref)
    n = int(meta["n_state"])
    if n != len(ref_leaves) or any(f"state_{k}" not in arrays for k in range(n)):
        raise CheckpointError(f"{path}: {n} state arrays, the optimizer's state has "
                              f"{len(ref_leaves)}")
    leaves = []
    for k, r in enumerate(ref_leaves):
        a = arrays[f"state_{k}"]
        if a.dtype != r.dtype or a.shape != r.shape:
            raise CheckpointError(f"{path}: state array {k} is {a.dtype}{list(a.shape)}, "
                                  f"expected {r.dtype}{list(r.shape)}")
        leaves.append(a)
    ck = {k: meta[k] for k in _CK_COUNTERS}
    ck["state"] = jax.tree.unflatten(tree, leaves)
    ck["best_z"] = arrays["best_z"]
    return ck


def _evaluated_values(full, table: params_lib.ParamTable):
    """(P, 48) parameter values as the float32 buffer that both the evaluation reads and
    the generation returns, clipped to the float32 bounds (``lo + (hi - lo) * 1`` can
    round past ``hi``). The barrier keeps XLA from fusing the unit-cube mapping into
    its consumers, where it could be computed (FMA-contracted) otherwise than in the
    returned copy."""
    lo, hi = (jnp.asarray(b, jnp.float32) for b in (table.lo, table.hi))
    return jax.lax.optimization_barrier(jnp.clip(full.astype(jnp.float32), lo, hi))


class Optimizer:
    """One CMA-ES optimization (with optional IPOP restarts), resumable."""

    def __init__(self, cfg: OptimizeConfig, start: np.ndarray, run_dir: str | os.PathLike,
                 sim_cfg: sim.SimConfig | None = None, log=print):
        cfg.validate()
        self.cfg = cfg
        self.log = log
        self.run_dir = Path(run_dir)
        self.table = params_lib.with_bounds(params_lib.default_table(), cfg.bounds)
        start = params_lib.validate(start)
        self.start = np.clip(start, self.table.lo, self.table.hi)
        moved = [n for n, a, b in zip(self.table.names, start, self.start, strict=True)
                 if a != b]
        if moved:
            log(f"start moved onto the narrowed bounds: {', '.join(moved)}")
        sim_cfg = sim_cfg or sim.SimConfig()
        sim_cfg = sim.with_options(sim_cfg, dt=cfg.dt,
                                   **{"cost.v_target": tuple(cfg.v_target)},
                                   **dict(cfg.sim_options))
        if cfg.pushes:
            sim_cfg = sim.with_options(sim_cfg, pushes=True)
        self.sim_cfg = sim_cfg
        self.env = sim.make_env(sim_cfg)
        self.phys = sim.default_phys(slope=math.atan(cfg.slope))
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
        replicas at ``dt``, one rollout per ``check_dts`` entry and one per
        ``check_kernels`` entry, each individual scored by its worst. Not jitted."""
        offsets = population.replica_offsets(self.table, self.cfg.robust,
                                             self.cfg.robust_noise, self.cfg.seed)
        unroll = self.cfg.unroll or population.default_unroll()
        sk = self.cfg.step_kernel
        if self.cfg.pushes:
            rows = np.stack([np.zeros(len(sim.PUSH_FIELDS), np.float32)] + [
                push_row(p[0], float(p[1]), float(p[2]), float(p[3]))
                for p in self.cfg.pushes])
            evaluate = population.make_push_population_eval(
                self.env, self.phys, self.n_steps, rows, self.cfg.push_score, sk)
        else:
            evaluate = population.make_population_eval(
                self.env, self.phys, self.n_steps, self.n_devices, self.cfg.chunk,
                offsets=offsets, unroll=unroll, step_kernel=sk)
        checks = ([(env, n, sk) for env, n in self.check_envs]
                  + [(self.env, self.n_steps, k) for k in self.cfg.check_kernels])
        if not checks:
            return evaluate
        return population.worst_of([evaluate] + [
            population.make_population_eval(env, self.phys, n, self.n_devices, self.cfg.chunk,
                                            unroll=unroll, step_kernel=k)
            for env, n, k in checks])

    def _es(self, popsize: int):
        """The CMA-ES strategy of ``popsize`` and its parameters."""
        es = CMA_ES(population_size=popsize, solution=jnp.zeros(self.n_free, jnp.float32))
        return es, es.default_params.replace(std_init=self.cfg.sigma)

    def _es_init(self, es, es_params, key):
        """The initial CMA-ES state at the start point (one per run when n_runs > 1)."""
        if self.cfg.n_runs > 1:
            return jax.vmap(lambda k: es.init(k, self.z0(), es_params))(
                jax.random.split(key, self.cfg.n_runs))
        return es.init(key, self.z0(), es_params)

    def _generation_fn(self, popsize: int):
        if popsize in self._gen_fns:
            return self._gen_fns[popsize]
        es, es_params = self._es(popsize)
        evaluate = self.population_eval()

        def generation(key, state):
            k_ask, k_tell = jax.random.split(key)
            pop, state = es.ask(k_ask, state, es_params)
            pop = jnp.clip(pop, 0.0, 1.0)
            full = _evaluated_values(jax.vmap(self.to_full)(pop), self.table)
            out = {**evaluate(full), "params": full}
            fit = population.sanitize(out["cost"], self.worst)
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
            full = _evaluated_values(jax.vmap(self.to_full)(flat), self.table)
            out = {**evaluate(full), "params": full}
            fit = population.sanitize(out["cost"], self.worst)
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
            return pop, _evaluated_values(jax.vmap(self.to_full)(pop), self.table), state, k_tell

        ev = jax.jit(evaluate)

        @jax.jit
        def tell(k_tell, pop, fit, state):
            state, _ = es.tell(k_tell, pop, fit, state, es_params)
            return state

        def generation(key, state):
            pop, full, state, k_tell = ask(key, state)
            n = full.shape[0]
            per = population.pad_to(n, n_proc) // n_proc
            full_p = jnp.concatenate([full, jnp.repeat(full[-1:], per * n_proc - n, 0)])
            local = ev(full_p[pid * per:(pid + 1) * per])
            local = {k: np.asarray(v) for k, v in local.items()}
            parts = distributed.allgather(f"gen{int(state.generation_counter)}", local)
            out = {k: jnp.asarray(np.concatenate([p[k] for p in parts])[:n])
                   for k in local}
            out["params"] = full  # ask's output buffer, the values every process walked
            fit = population.sanitize(out["cost"], self.worst)
            return tell(k_tell, pop, fit, state), fit, pop, out

        return generation

    # -- checkpoints
    @property
    def ckpt_path(self) -> Path:
        return self.run_dir / CHECKPOINT

    @property
    def is_writer(self) -> bool:
        """Only process 0 writes run files (multi-host runs)."""
        return jax.process_index() == 0

    def _save_ckpt(self, ck: dict) -> None:
        if not self.is_writer:
            return
        write_checkpoint(self.ckpt_path, ck)

    def _state_template(self, popsize: int):
        """A CMA-ES state of ``popsize`` (its tree structure, shapes and dtypes)."""
        es, es_params = self._es(popsize)
        return jax.eval_shape(lambda k: self._es_init(es, es_params, k), jax.random.key(0))

    def _write_best(self, vec, cost_best, gen) -> None:
        """Save ``vec``, the (48,) float32 values the generation walked (its output
        ``params``), so that the file re-simulates to the recorded cost. Mapping the
        unit-cube point again here would not do: in the jitted generation XLA may fuse
        ``lo + (hi - lo) * z`` into one FMA, so a value can differ in its last bit, and a
        walker on the edge of stability then walks differently."""
        if not self.is_writer:
            return
        # a float32 bound can lie just past the float64 one; clipping in float64 gives
        # the bound back, whose float32 is the walked value
        vec = np.clip(np.asarray(vec, np.float32).astype(np.float64), self.table.lo,
                      self.table.hi)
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
            ck = read_checkpoint(self.run_dir, self._state_template)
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
            state = self._es_init(es, es_params, jax.random.fold_in(root, 2**31 - 1))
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
                self._write_best(np.asarray(out["params"][i_best]), ck["best_cost"], g)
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
                raise KeyboardInterrupt
