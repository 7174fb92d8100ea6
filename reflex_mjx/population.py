"""Evaluating a population: (P, 48) parameter values -> (P,) summaries.

The vmapped XLA rollout (in chunks on CPU) or a step kernel
(:mod:`reflex_mjx.kernels.select`), sharded over local devices; robust
replicas from perturbed initial conditions scored by their worst one; the
sanitizing of diverged individuals. The optimizer (:mod:`reflex_mjx.optimize`)
and the benchmarks build their evaluations here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from reflex_mjx import contact, sim
from reflex_mjx import params as params_lib
from reflex_mjx.kernels import select

# the summaries an optimizer's evaluation keeps
SUMMARY_KEYS = ("cost", "fell", "steady", "t_walk", "cot", "n_strikes", "d_steady")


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


def make_population_eval(env: sim.Env, phys: sim.PhysParams, n_steps: int,
                         n_devices: int = 1, chunk: int | None = None, unroll: int = 1,
                         offsets: np.ndarray | None = None, step_kernel: str = "auto"):
    """Function (P, 48) values -> dict of (P,) summaries, sharded over devices.

    The population is padded to a multiple of ``n_devices`` (padding repeats the
    last individual and is dropped again). With ``offsets`` (R, 48) every
    individual is simulated R times with those parameter offsets (clipped to the
    bounds) and scored by its worst replica (:func:`worst_replica`).
    ``step_kernel`` (:func:`reflex_mjx.kernels.select.step_kernel_kind`) runs each device's walkers through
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

    if select.step_kernel_kind(env, step_kernel) == "c":
        # one call for the whole population: the C kernel's threads share
        # the cores that host devices would split
        return select.make_population_eval(env, phys, n_steps, "c", keys=keys)

    kernel_evals: dict = {}  # one per kernel: its step plan is made once

    def kernel_eval(kind: str):
        if kind not in kernel_evals:
            kernel_evals[kind] = select.make_population_eval(env, phys, n_steps, kind,
                                                             keys=keys)
        return kernel_evals[kind]

    def eval_local(pop):
        b = pop.shape[0]
        kind = select.step_kernel_kind(env, step_kernel, b, host=n_devices <= 1)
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


def make_scenario_run(env: sim.Env, phys: sim.PhysParams, n_steps: int,
                      step_kernel: str = "auto", batch: int | None = None):
    """Function (pvecs (N, 48), push rows (N, 9), terrain rows (N, 7)) -> dict of
    (N,) summaries (:func:`reflex_mjx.sim.summarize`) of walkers that start with
    those ``SimState.push`` and ``SimState.terrain`` rows (each used where
    ``env.cfg.pushes`` / ``env.cfg.terrain`` is on, else ignored and may be None):
    the step kernel that ``step_kernel`` selects for ``batch`` walkers, else the
    vmapped XLA step (in chunks on CPU). Values of the rows never recompile. Not
    jitted."""
    if not (env.cfg.pushes or env.cfg.terrain):
        raise ValueError("scenario rollouts need SimConfig.pushes or SimConfig.terrain")
    kind = select.step_kernel_kind(env, step_kernel, batch)

    def start(p, row, trow):
        s = sim.init_state(env, p, phys, trow if env.cfg.terrain else None)
        return s.replace(push=row) if env.cfg.pushes else s

    def summary(st):
        return sim.summarize(env, st, n_steps * env.cfg.dt)

    def rows_of(pv, rows, trows):
        n = pv.shape[0]
        if rows is None or not env.cfg.pushes:
            rows = jnp.zeros((n, len(sim.PUSH_FIELDS)), pv.dtype)
        if trows is None or not env.cfg.terrain:
            trows = jnp.tile(jnp.asarray(contact.terrain_row(), pv.dtype), (n, 1))
        return rows, trows

    if kind is not None:
        advance = select.backend(kind).make_advance(env, n_steps)

        def run(pv, rows, trows=None):
            rows, trows = rows_of(pv, rows, trows)
            s = advance(pv, phys, jax.vmap(start)(pv, rows, trows))
            return jax.vmap(summary)(s)
        return run

    def one(p, row, trow):
        return summary(sim.advance(env, p, phys, start(p, row, trow), n_steps)[0])

    def run_xla(pv, rows, trows=None):
        rows, trows = rows_of(pv, rows, trows)
        chunk = default_chunk()
        if chunk is None or pv.shape[0] <= chunk:
            return jax.vmap(one)(pv, rows, trows)
        return jax.lax.map(lambda a: one(*a), (pv, rows, trows), batch_size=chunk)
    return run_xla


def make_push_run(env: sim.Env, phys: sim.PhysParams, n_steps: int,
                  step_kernel: str = "auto", batch: int | None = None):
    """:func:`make_scenario_run` for pushes alone: function (pvecs (N, 48), push
    rows (N, 9)) -> summaries. ``env.cfg.pushes`` must be on. Not jitted."""
    if not env.cfg.pushes:
        raise ValueError("push rollouts need SimConfig.pushes = True")
    run = make_scenario_run(env, phys, n_steps, step_kernel, batch)
    return lambda pv, rows: run(pv, rows, None)


PUSH_SCORES = ("worst", "mean")


def make_push_population_eval(env: sim.Env, phys: sim.PhysParams, n_steps: int,
                              rows: np.ndarray, score: str = "worst",
                              step_kernel: str = "auto"):
    """Function (P, 48) values -> dict of (P,) summaries: every individual walked once
    per push row of ``rows`` (R, 9) (a row of zeros walks unpushed) and scored by its
    worst replica (``score="worst"``), or with the mean cost over the replicas and the
    worst replica's other summaries (``"mean"``). Not jitted."""
    if score not in PUSH_SCORES:
        raise ValueError(f"push score must be one of {PUSH_SCORES}, got {score!r}")
    rr = jnp.asarray(rows, jnp.float32)
    r = rr.shape[0]
    runs: dict = {}

    def evaluate(pop):
        n = pop.shape[0]
        if n not in runs:
            runs[n] = make_push_run(env, phys, n_steps, step_kernel, n * r)
        out = runs[n](jnp.repeat(pop, r, axis=0), jnp.tile(rr, (n, 1)))
        out = {k: out[k] for k in SUMMARY_KEYS}
        worst = worst_replica(out, n, r)
        if score == "mean":
            cost = out["cost"].reshape(n, r)
            cost = jnp.where(jnp.isfinite(cost), cost, jnp.inf)
            worst = {**worst, "cost": jnp.mean(cost, axis=1)}
        return worst

    return evaluate


def sanitize(fitness: jax.Array, worst: float) -> jax.Array:
    """Replace non-finite fitness by the worst finite cost."""
    return jnp.where(jnp.isfinite(fitness), fitness, worst)
