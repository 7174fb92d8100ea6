"""High-level Python API: simulate one walker or a batch from parameters.

Examples:
  >>> from reflex_mjx import api
  >>> res = api.simulate("assets/params/geyer_herr_2010.toml", duration=0.2)
  >>> sorted(res.summary)[:3]
  ['cost', 'cot_J_per_kg_m', 'distance_m']
  >>> batch = api.simulate_batch([api.load_params(None)] * 4, duration=0.1)
  >>> batch["cost"].shape
  (4,)

Entry points jit here (the library modules never do).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from reflex_mjx import params as params_lib
from reflex_mjx import sim


@dataclasses.dataclass
class SimulationResult:
    """Outcome of :func:`simulate`.

    Attributes:
      summary: JSON-ready dict (duration_s, fell, fall_time_s, distance_m,
        speed_mps, n_steps, dt, wall_s, cost, ...).
      record: numpy Record (decimated trajectory) or None.
      params: (48,) parameter vector used.
    """

    summary: dict
    record: sim.Record | None
    params: np.ndarray


def load_params(path) -> np.ndarray:
    """Validated (48,) vector from a file; None gives the nominal parameters."""
    if path is None:
        return params_lib.default_table().nominal.copy()
    return params_lib.load(path)


def _json_scalar(x):
    x = np.asarray(x)
    if x.dtype == bool:
        return bool(x) if x.ndim == 0 else x.tolist()
    if x.ndim == 0:
        v = float(x)
        return None if not np.isfinite(v) else v
    return [None if not np.isfinite(v) else float(v) for v in x.ravel()]


def summary_to_json(out: dict, duration: float, n_steps: int, dt: float,
                    wall_s: float) -> dict:
    """Rollout summary (arrays) -> plain JSON-ready dict."""
    fell = bool(np.asarray(out["fell"]))
    return {
        "duration_s": float(duration),
        "fell": fell,
        "fall_time_s": float(out["t_walk"]) if fell else None,
        "distance_m": _json_scalar(out["distance_m"]),
        "speed_mps": _json_scalar(out["speed_mps"]),
        "n_steps": int(n_steps),
        "dt": float(dt),
        "wall_s": float(wall_s),
        "steady": bool(np.asarray(out["steady"])),
        "n_steady_steps": int(out["n_steady_steps"]),
        "n_heel_strikes": int(out["n_strikes"]),
        "d_steady_m": _json_scalar(out["d_steady"]),
        "cost": _json_scalar(out["cost"]),
        "energy_J": _json_scalar(out["energy_J"]),
        "cot_J_per_kg_m": _json_scalar(out["cot"]),
        "v_avg_steady_mps": _json_scalar(out["v_avg"]),
        **({"schedule_speed_error_mps": _json_scalar(out["schedule_speed_error_mps"])}
           if "schedule_speed_error_mps" in out else {}),
        # the cadence band term's whole-walk cadence (cost.w_cadence on)
        **({"cadence_whole_walk_spm": _json_scalar(out["cadence_spm"])}
           if "cadence_spm" in out else {}),
    }


def simulate(params=None, duration: float = 2.0, cfg: sim.SimConfig | None = None,
             record_every: int = 10, phys: sim.PhysParams | None = None,
             progress=None, push=None, terrain=None) -> SimulationResult:
    """Simulate one walker.

    Args:
      params: parameter file path, (48,) vector, or None (nominal).
      duration: simulated time [s].
      cfg: simulation config (default SimConfig()).
      record_every: record every k-th step (0 = summary only).
      phys: physical parameters (default: the paper's, flat ground).
      progress: optional callable(fraction_done) for long runs.
      push: optional (9,) force pulse (:data:`reflex_mjx.sim.PUSH_FIELDS`,
        :func:`reflex_mjx.scenario.push_row`); switches ``cfg.pushes`` on.
      terrain: optional (7,) terrain row (:data:`reflex_mjx.contact.TERRAIN_FIELDS`,
        :func:`reflex_mjx.contact.terrain_row`); switches ``cfg.terrain`` on.

    Returns:
      SimulationResult.
    """
    cfg = cfg or sim.SimConfig()
    if push is not None:
        cfg = sim.with_options(cfg, pushes=True)
    if terrain is not None:
        cfg = sim.with_options(cfg, terrain=True)
    vec = params if isinstance(params, np.ndarray) else load_params(params)
    vec = params_lib.validate(vec)
    n_steps = sim.n_steps_for(duration, cfg.dt)
    if record_every < 0:
        raise ValueError("record_every must be >= 0")
    env = sim.make_env(cfg)
    phys = phys or sim.default_phys()
    t0 = time.time()
    pv = jnp.asarray(vec, jnp.float32 if not jax.config.jax_enable_x64 else jnp.float64)
    # long runs go in chunks of simulated time so progress can be shown
    chunk_steps = n_steps
    if progress is not None and n_steps > 4000:
        chunk_steps = 4000 if record_every == 0 else max(record_every,
                                                         4000 // record_every * record_every)
    trow = None if terrain is None else jnp.asarray(terrain, pv.dtype)
    init = jax.jit(lambda v: sim.init_state(env, v, phys, trow))
    s = init(pv)
    if push is not None:
        s = s.replace(push=jnp.asarray(push, s.push.dtype))

    adv = jax.jit(lambda s, first, n: sim.advance(env, pv, phys, s, n, record_every, first),
                  static_argnums=2)
    recs = []
    done = 0
    while done < n_steps:
        n = min(chunk_steps, n_steps - done)
        s, r = adv(s, jnp.int32(done), n)
        if r is not None:
            recs.append(r)
        done += n
        if progress is not None:
            jax.block_until_ready(s)  # dispatch is asynchronous: report finished work
            progress(done / n_steps)
    out = jax.jit(lambda s: sim.summarize(env, s, n_steps * cfg.dt))(s)
    out = jax.device_get(out)
    wall = time.time() - t0
    record = None
    if recs:
        record = jax.tree.map(lambda *a: np.concatenate([np.asarray(x) for x in a]), *recs)
    summary = summary_to_json(out, duration, n_steps, cfg.dt, wall)
    return SimulationResult(summary=summary, record=record, params=vec)


def simulate_batch(param_list, duration: float = 2.0, cfg: sim.SimConfig | None = None,
                   phys: sim.PhysParams | None = None, step_kernel: str = "auto") -> dict:
    """Evaluate P parameter vectors in one jit-compiled call.

    Args:
      param_list: (P, 48) array or a list of vectors / files.
      duration: simulated time [s]. cfg, phys: as in :func:`simulate`.
      step_kernel: as in ``reflex-mjx optimize`` (:func:`reflex_mjx.kernels.select.step_kernel_kind`;
        "auto": the C step kernel on CPUs where a compiler is found, else the
        vmapped XLA step).

    Returns:
      dict of numpy arrays with a leading axis P (summaries of sim.summarize).
    """
    from reflex_mjx.kernels import select

    cfg = cfg or sim.SimConfig()
    if isinstance(param_list, np.ndarray) and param_list.ndim == 2:
        vecs = [params_lib.validate(v) for v in param_list]
    else:
        vecs = [v if isinstance(v, np.ndarray) else load_params(v) for v in param_list]
        vecs = [params_lib.validate(v) for v in vecs]
    if not vecs:
        raise ValueError("empty batch")
    n_steps = sim.n_steps_for(duration, cfg.dt)
    env = sim.make_env(cfg)
    phys = phys or sim.default_phys()
    P = jnp.asarray(np.stack(vecs), jnp.float32)
    kind = select.step_kernel_kind(env, step_kernel, len(vecs))
    if kind is not None:
        fn = jax.jit(select.make_population_eval(env, phys, n_steps, kind))
    else:
        fn = jax.jit(jax.vmap(lambda v: sim.evaluate(env, v, phys, n_steps)))
    return jax.device_get(fn(P))
