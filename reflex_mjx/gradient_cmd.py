"""``reflex-mjx sensitivity --estimator smoothed``: the smoothed gradient of the
whole-stride speed and CoT (:mod:`reflex_mjx.gradient`) in one batched call of the
step kernel, its finite-change check, and the CSV, JSON and plot outputs.
Entry point: jits here.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from reflex_mjx import cost, sim
from reflex_mjx import gradient as G
from reflex_mjx import params as params_lib
from reflex_mjx.gaitlab import curve_agreement

FD_STEPS = (1e-3, 1e-2)  # finite steps checked, as parts of each parameter's range
PROBE_S = 6.0  # walk after the warm-up that measures the stride time [s]


class Evaluator:
    """Jitted window outcomes of (B, 48) unit-cube points, one compile per batch
    size; ``walker_s`` counts the simulated walker-seconds."""

    def __init__(self, cfg: sim.SimConfig, window: G.Window, step_kernel: str = "auto",
                 phys: sim.PhysParams | None = None):
        self.env = sim.make_env(cfg)
        self.phys = phys or sim.default_phys()
        self.window = window
        self.step_kernel = step_kernel
        self.table = self.env.table
        self._fns = {}
        self.walker_s = 0.0

    def __call__(self, z: np.ndarray) -> dict:
        b = z.shape[0]
        if b not in self._fns:
            ev = G.make_window_eval(self.env, self.phys, self.window, self.step_kernel, b)
            table = self.table
            self._fns[b] = jax.jit(lambda zz: ev(G.to_values(zz, table)))
        out = jax.device_get(self._fns[b](jnp.asarray(z, jnp.result_type(float))))
        self.walker_s += b * (self.window.warmup_s + self.window.horizon_s)
        return {k: np.asarray(v, np.float64) for k, v in out.items()}


def outcome_matrix(out: dict) -> np.ndarray:
    """(B, n_out) outcomes, NaN for walkers that fell (their outcomes mean nothing)."""
    y = np.stack([out[o] for o in G.OUTCOMES], 1)
    y[out["alive"] < 0.5] = np.nan
    return y


def measure_window(cfg: sim.SimConfig, vec: np.ndarray, strides: float, warmup: float,
                   step_kernel: str = "auto", phys=None) -> tuple[G.Window, dict]:
    """The window of ``strides`` strides after ``warmup`` [s], the stride time measured
    on a :data:`PROBE_S` walk after the warm-up (default 1.1 s if too few strikes)."""
    if not (math.isfinite(strides) and strides > 0):
        raise ValueError(f"strides must be positive, got {strides}")
    if not (math.isfinite(warmup) and warmup >= 0):
        raise ValueError(f"warmup must be >= 0, got {warmup}")
    dt = cfg.dt
    n_warm = int(round(warmup / dt))
    probe = Evaluator(cfg, G.Window(n_warm, int(round(PROBE_S / dt)), dt), step_kernel, phys)
    out = probe(params_lib.to_unit(np.asarray(vec, np.float64), probe.table)[None])
    if out["alive"][0] < 0.5:
        raise ValueError("the walker falls within the warm-up and the stride probe; "
                         "use walking parameters or a shorter --warmup")
    t_stride = G.stride_time(float(out["n_strikes"][0]), PROBE_S)
    src = "measured" if t_stride else "default"
    t_stride = t_stride or G.DEFAULT_STRIDE_S
    win = G.Window(n_warm, max(1, int(round(strides * t_stride / dt))), dt)
    return win, {"stride_s": t_stride, "stride_source": src}


def estimate(ev: Evaluator, z0: np.ndarray, samples: int, sigma: float,
             method: str = "regression", seed: int = 0) -> dict:
    """The smoothed gradient at z0 from ``samples`` antithetic pairs, and the outcomes
    at z0 itself (``base``; the last walker of the same batch)."""
    eps = G.directions(seed, samples, len(z0))
    out = ev(np.concatenate([G.sample_points(z0, eps, sigma), z0[None]]))
    y_all = outcome_matrix(out)
    y = y_all[:-1]
    g = G.smoothed_gradient(y, eps, sigma, method)
    r = (y[:samples] - y[samples:]) / 2.0  # half differences of the usable pairs
    ok = np.all(np.isfinite(r), 1)
    resid = r[ok] - sigma * eps[ok] @ g["grad"].T
    g.update({"fallen": int(np.sum(out["alive"][:-1] < 0.5)), "walkers": 2 * samples,
              "base": y_all[-1].tolist(),
              "noise_rms": np.sqrt(np.mean(resid**2, 0)).tolist(),
              "sample_mean": np.nanmean(y, 0).tolist()})
    return g


def objective(g: dict, v_target: float, c1: float | None = None) -> tuple[float, np.ndarray]:
    """The refinement objective J = CoT + c_1 sqrt((v - v_t)^2 + 0.01^2) at the
    estimate's sample means (c_1 of SG2013 eq. (6), ``cost.CostConfig.c1``), and its
    gradient dJ/dz chained from the estimate's speed and CoT gradients."""
    c1 = cost.CostConfig().c1 if c1 is None else c1
    v, c = g["sample_mean"]
    soft = math.sqrt((v - v_target) ** 2 + 1e-4)
    return c + c1 * soft, g["grad"][1] + c1 * (v - v_target) / soft * g["grad"][0]


class WalkCheck:
    """Acceptance walks of parameter points: each walks ``duration`` [s] from its own
    start and from ``starts`` - 1 starts moved by 1 % of the initial-condition ranges
    at ``cfg.dt``, and from its own start at each of ``dts`` (C step kernel where it
    builds, else the XLA step; one compiled evaluation per time step).

    Calling it on (B, 48) values gives (B,) arrays: ``steady`` (the own walks steady at
    every time step and no walk fell; the moved starts' steadiness flips under tiny
    changes, so it is not required), ``ok`` (steady, and every own walk's speed within
    ``v_target`` +- ``tol``), ``n_steady`` of ``n_walks``, ``fell``, ``speed`` (B, time
    steps) of the own walks and ``cot`` of the own walk at ``cfg.dt``.
    """

    def __init__(self, cfg: sim.SimConfig, phys, table, duration: float = 20.0,
                 starts: int = 4, dts=(0.00025,), v_target: float = 1.3, tol: float = 0.05):
        from reflex_mjx import population
        from reflex_mjx.kernels import select

        offsets = population.replica_offsets(table, starts, 0.01, seed=7)  # row 0: zero
        self.v_target, self.tol = v_target, tol
        self._evals = []
        for h, offs in [(cfg.dt, offsets)] + [(float(h), offsets[:1]) for h in dts]:
            env = sim.make_env(sim.with_options(cfg, dt=h))
            n = sim.n_steps_for(duration, h)
            kind = select.step_kernel_kind(env, "auto", len(offs))
            fn = (select.make_population_eval(env, phys, n, kind, keys=(
                "steady", "fell", "speed_mps", "cot")) if kind else
                jax.vmap(lambda v, e=env, n=n: sim.evaluate(e, v, phys, n)))
            self._evals.append((jax.jit(fn), np.asarray(offs, np.float32)))

    def __call__(self, x: np.ndarray) -> dict:
        x = np.asarray(x, np.float32)
        b = x.shape[0]
        outs = []
        for fn, off in self._evals:
            pop = (x[:, None, :] + off[None]).reshape(-1, x.shape[1])
            r = jax.device_get(fn(jnp.asarray(pop)))
            outs.append({k: np.asarray(v).reshape(b, len(off), *np.shape(v)[1:])
                         for k, v in r.items()})
        fell = np.any(np.concatenate([o["fell"] for o in outs], 1), 1)
        steady = np.all(np.stack([o["steady"][:, 0] for o in outs], 1), 1) & ~fell
        speed = np.stack([o["speed_mps"][:, 0, 0] for o in outs], 1)
        in_band = np.all(np.abs(speed - self.v_target) <= self.tol, 1)
        return {"steady": steady, "ok": steady & in_band, "fell": fell,
                "n_steady": np.sum(np.concatenate([o["steady"] for o in outs], 1), 1),
                "n_walks": sum(o["steady"].shape[1] for o in outs), "speed": speed,
                "cot": outs[0]["cot"][:, 0]}


def _nanmean(arrays) -> np.ndarray:
    """Mean over the first axis ignoring NaN (fallen walkers); NaN where all are."""
    a = np.asarray(arrays, np.float64)
    n = np.sum(np.isfinite(a), 0)
    return np.where(n > 0, np.nansum(a, 0) / np.maximum(n, 1), np.nan)


def fd_check(ev: Evaluator, z0: np.ndarray, grad: np.ndarray, steps=FD_STEPS,
             smooth_samples: int = 16, sigma: float = 1e-3, seed: int = 1,
             noise_points: int = 16) -> dict:
    """Finite changes of each parameter at each step, plain (at z0) and of the
    smoothed outcome (averaged over ``smooth_samples`` offsets sigma xi_m, the same
    for every parameter), against the changes ``grad`` predicts; and the outcome's
    spread under changes of 1e-7 of the ranges (its noise floor). One batch."""
    d = len(z0)
    rng = np.random.default_rng(seed)
    offsets = np.concatenate([np.zeros((1, d)), sigma * rng.standard_normal((smooth_samples, d))])
    dirs = rng.standard_normal((noise_points, d))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    fd_pts = np.concatenate([G.fd_points(z0 + o, steps) for o in offsets])
    pts = np.concatenate([fd_pts, z0 + 1e-7 * dirs])
    t0 = time.time()
    y = outcome_matrix(ev(pts))
    wall = time.time() - t0
    n_fd = 1 + 2 * d * len(steps)
    y_fd = y[:len(fd_pts)].reshape(len(offsets), n_fd, -1)
    base, y_noise = y_fd[0, 0], y[len(fd_pts):]
    names = list(ev.table.names)
    res = {"steps": list(steps), "smooth_samples": smooth_samples, "smooth_sigma": sigma,
           "wall_s": wall, "walkers": len(pts),
           "noise_floor": {o: float(np.sqrt(np.nanmean((y_noise[:, j] - base[j])**2)))
                           for j, o in enumerate(G.OUTCOMES)},
           "fallen": int(np.sum(~np.isfinite(y[:, 0]))), "plain": {}, "smoothed": {}}
    for kind, ys in (("plain", y_fd[:1]), ("smoothed", y_fd[1:])):
        ch = [G.fd_changes(yy, d, steps)["steps"] for yy in ys]
        for h in steps:
            central = _nanmean([c[h]["central"] for c in ch])
            plus = _nanmean([c[h]["plus"] for c in ch])
            minus = _nanmean([c[h]["minus"] for c in ch])
            res[kind][f"{h:g}"] = {o: {**G.agreement(grad[j] * h, central[j], names),
                                       "fd_rms": float(np.sqrt(np.nanmean(central[j]**2))),
                                       "pred_rms": float(np.sqrt(np.mean((grad[j] * h)**2))),
                                       "plus_minus_pearson": curve_agreement(
                                           plus[j], minus[j])[0]}
                                   for j, o in enumerate(G.OUTCOMES)}
    return res


def write_csv(path, names, groups, x, g: dict) -> None:
    """parameter, group, value, then per outcome d_<o> (per unit of the parameter),
    d_<o>_range (per whole range) and its standard error."""
    with open(path, "w", newline="") as f:
        wr = csv.writer(f)
        header = ["parameter", "group", "value"]
        for o in G.OUTCOMES:
            header += [f"d_{o}", f"d_{o}_range", f"se_{o}_range"]
        wr.writerow(header)
        for i, (n, grp) in enumerate(zip(names, groups, strict=True)):
            row = [n, grp, f"{x[i]:.9g}"]
            for j in range(len(G.OUTCOMES)):
                row += [f"{g['grad_value'][j, i]:.6g}", f"{g['grad'][j, i]:.6g}",
                        f"{g['stderr'][j, i]:.6g}"]
            wr.writerow(row)


def plot(path, names, g: dict, top: int = 12, title: str = "") -> None:
    """The ``top`` largest |dy/dz| per outcome with 2-standard-error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(G.OUTCOMES), figsize=(5.2 * len(G.OUTCOMES), 5.0))
    for j, (o, ax) in enumerate(zip(G.OUTCOMES, axes, strict=True)):
        v, se = g["grad"][j], g["stderr"][j]
        idx = np.argsort(-np.abs(v))[:top][::-1]
        ax.barh(range(len(idx)), v[idx], xerr=2 * se[idx],
                color=["C3" if v[i] < 0 else "C0" for i in idx], ecolor="0.3")
        ax.set_yticks(range(len(idx)))
        ax.set_yticklabels([names[i] for i in idx], fontsize=8)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel(f"d {o} / d(parameter / range) [{G.OUTCOME_UNITS[o]}]", fontsize=8)
        ax.set_title(f"{o} (bars: 2 standard errors)", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(vec: np.ndarray, out_dir, strides: float = 4.0, warmup: float = 1.0,
        samples: int = 256, sigma: float = 1e-3, method: str = "regression",
        cfg: sim.SimConfig | None = None, step_kernel: str = "auto", fd: bool = False,
        fd_samples: int = 16, seed: int = 0, log=print) -> dict:
    """Smoothed-gradient sensitivity study: window, gradient, CSV/PNG/JSON, FD check.

    Args:
      vec: (48,) control parameters. out_dir: output directory.
      strides, warmup: the window: ``strides`` strides after ``warmup`` [s].
      samples: antithetic pairs K (2K walkers). sigma: smoothing scale (unit cube).
      method: "regression" or "mean" (:func:`reflex_mjx.gradient.smoothed_gradient`).
      cfg: simulation config. step_kernel: as in ``select.step_kernel_kind``.
      fd: also run :func:`fd_check` (fd_check.json). fd_samples: its smoothing samples.
      seed: directions' seed. log: progress printer.
    """
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    vec = params_lib.validate(vec)
    cfg = cfg or sim.SimConfig()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_all = time.time()
    win, stride = measure_window(cfg, vec, strides, warmup, step_kernel)
    ev = Evaluator(cfg, win, step_kernel)
    z0 = params_lib.to_unit(np.asarray(vec, np.float64), ev.table)
    log(f"window: {win.horizon_s:.3f} s ({strides:g} strides of {stride['stride_s']:.3f} s, "
        f"{stride['stride_source']}) after {win.warmup_s:g} s; {2 * samples} walkers, "
        f"sigma {sigma:g}, {method}")
    t0 = time.time()
    g = estimate(ev, z0, samples, sigma, method, seed)
    wall = time.time() - t0
    rng = ev.table.hi - ev.table.lo
    g["grad_value"] = g["grad"] / rng[None]
    names, groups = ev.table.names, [s.group for s in ev.table.specs]
    write_csv(out_dir / "sensitivity.csv", names, groups, vec, g)
    plot(out_dir / "sensitivity.png", names, g,
         title=f"smoothed gradient, {strides:g} strides after {warmup:g} s, "
               f"K = {samples} pairs, sigma = {sigma:g} of the ranges")
    summary = {
        "estimator": "smoothed", "method": method, "samples": samples, "sigma": sigma,
        "outcomes": dict(zip(G.OUTCOMES, map(float, g["base"]), strict=True)),
        "units": G.OUTCOME_UNITS, **stride, "warmup_s": win.warmup_s,
        "horizon_s": win.horizon_s, "dt": cfg.dt, "pairs_used": g["n_pairs"],
        "fallen": g["fallen"], "noise_rms": dict(zip(G.OUTCOMES, g["noise_rms"],
                                                     strict=True)),
        "wall_gradient_s": wall,
        "top": {o: [(names[i], float(g["grad"][j, i]), float(g["stderr"][j, i]))
                    for i in np.argsort(-np.abs(g["grad"][j]))[:5]]
                for j, o in enumerate(G.OUTCOMES)},
        "definition": "gradients per whole parameter range (unit cube of the search "
                      "bounds); sensitivity.csv also per unit of the parameter",
    }
    log(f"gradient in {wall:.1f} s (compile included; benchmarks/bench_smoothed.py "
        f"times it compiled)")
    if fd:
        log(f"finite-change check: steps {FD_STEPS}, plain and smoothed over {fd_samples}")
        summary["fd_check"] = fd_check(ev, z0, g["grad"], FD_STEPS, fd_samples, sigma,
                                       seed + 1)
        (out_dir / "fd_check.json").write_text(json.dumps(summary["fd_check"], indent=1))
    summary["wall_total_s"] = time.time() - t_all
    summary["walker_s"] = ev.walker_s
    (out_dir / "sensitivity.json").write_text(json.dumps(summary, indent=1))
    return summary


__all__ = ["Evaluator", "FD_STEPS", "WalkCheck", "estimate", "fd_check", "measure_window",
           "objective", "outcome_matrix", "plot", "run", "write_csv"]
