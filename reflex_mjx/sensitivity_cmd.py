"""The ``reflex-mjx sensitivity`` command: jitted evaluation of the gait outcomes and
their Jacobians for one model variant, the finite-difference check, and the CSV,
JSON and plot outputs (the functions they run are in :mod:`reflex_mjx.sensitivity`).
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

from reflex_mjx import sensitivity as sens
from reflex_mjx import params as params_lib
from reflex_mjx import sim


class _Walker:
    """Jitted pieces for one model variant: init, traced chunks, Jacobian, FD.

    Args:
      cfg: simulation config. vec: (48,) control parameters. chunk: steps per
      traced chunk. opts: rollout/outcome options (``implicit_muscle`` applies
      to the traced rollouts too).
    """

    def __init__(self, cfg: sim.SimConfig, vec: np.ndarray, chunk: int,
                 opts: sens.OutcomeOptions = sens.OutcomeOptions()):
        self.env = sim.make_env(sens.traced_model_config(cfg))
        dtype = jnp.result_type(float)
        self.phys = sim.default_phys(dtype)
        self.pvec = jnp.asarray(vec, dtype)
        self.x0 = np.asarray(sens.pack(self.env, self.pvec, self.phys), np.float64)
        self.chunk = chunk
        self.opts = opts
        env, pv, ph = self.env, self.pvec, self.phys
        self._init = jax.jit(lambda: sim.init_state(env, pv, ph))
        self._chunk = jax.jit(lambda s: sens.trace_steps(env, pv, ph, s, chunk,
                                                    opts.implicit_muscle))
        self._cache = {}

    def rollout(self, n_chunks: int, keep: tuple[int, ...] | None = None):
        """Trace ``n_chunks`` chunks from the initial state.

        Returns:
          (final state, trace dict (see :func:`reflex_mjx.sensitivity.trace_steps`), {chunk index:
          state at that chunk boundary} for the indices in ``keep``).
        """
        s = self._init()
        traces, states = [], {}
        want = set(keep or ())
        if 0 in want:
            states[0] = s
        for c in range(n_chunks):
            s, tr = self._chunk(s)
            traces.append(jax.device_get(tr))
            if c + 1 in want:
                states[c + 1] = s
        trace = {k: np.concatenate([t[k] for t in traces]) for k in traces[0]} if traces \
            else {"fz": np.zeros((0, 2)), "mode": np.zeros((0, sens.N_MODE)), "alive": np.zeros(0)}
        return s, trace, states

    def jac_fn(self, n_steps, mode, block, from_init):
        key = ("jac", n_steps, mode, block, from_init)
        if key not in self._cache:
            env, ph, opts = self.env, self.phys, self.opts

            def f(x, s0):
                return sens.jacobian(env, x, ph, None if from_init else s0, n_steps, mode,
                                block, opts)
            self._cache[key] = jax.jit(f)
        return self._cache[key]

    def batch_fn(self, n_steps, from_init):
        key = ("batch", n_steps, from_init)
        if key not in self._cache:
            env, ph, opts = self.env, self.phys, self.opts

            def f(xs, s0):
                return jax.vmap(lambda x: sens.horizon_outcomes(
                    env, x, ph, None if from_init else s0, n_steps, 0, opts)[0])(xs)
            self._cache[key] = jax.jit(f)
        return self._cache[key]


def _fd_check(w: _Walker, s0, n_steps: int, rel_step: float, mode: str, block: int,
              from_init: bool) -> dict:
    """AD (``mode``) vs central FD (relative step ``rel_step``) on one horizon."""
    names, _ = sens.param_layout(w.env)
    scale = sens.param_scale(w.env, w.x0)
    h = rel_step * scale
    t0 = time.time()
    jac, y, aux = w.jac_fn(n_steps, mode, block, from_init)(jnp.asarray(w.x0), s0)
    jac, y = np.asarray(jac, np.float64), np.asarray(y, np.float64)
    t_ad = time.time() - t0
    t0 = time.time()
    pts = jnp.asarray(sens.fd_points(w.x0, h))
    y_pts = np.asarray(w.batch_fn(n_steps, from_init)(pts, s0), np.float64)
    t_fd = time.time() - t0
    fd = sens.fd_jacobian(y_pts, h)
    res = sens.compare(jac, fd, scale, y, names, sens.kinks(y, y_pts, h, scale))
    return {"n_steps": n_steps, "duration_s": n_steps * w.env.cfg.dt,
            "rel_step": rel_step, "alive_end": float(aux["alive"]),
            "implicit_muscle": w.opts.implicit_muscle,
            "outcomes": dict(zip(sens.OUTCOMES, map(float, y), strict=True)),
            "max_abs_elasticity_ad": float(np.nanmax(np.abs(sens.normalized(jac, w.x0, y)))),
            "errors": res, "wall_ad_s": t_ad, "wall_fd_s": t_fd}


def write_csv(path, names, groups, x, y, jac) -> None:
    """parameter, group, value, then d_<outcome> and dlog_<outcome> per outcome."""
    norm = sens.normalized(jac, x, y)
    with open(path, "w", newline="") as f:
        wr = csv.writer(f)
        header = ["parameter", "group", "value"]
        for o in sens.OUTCOMES:
            header += [f"d_{o}", f"dlog_{o}"]
        wr.writerow(header)
        for i, (n, g) in enumerate(zip(names, groups, strict=True)):
            row = [n, g, f"{x[i]:.9g}"]
            for j in range(len(sens.OUTCOMES)):
                row += [f"{jac[j, i]:.6g}", f"{norm[j, i]:.6g}"]
            wr.writerow(row)


def plot(path, names, x, y, jac, top: int = 10, title: str = "") -> None:
    """Bar plot of the ``top`` largest |d ln y / d ln x| per outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    norm = sens.normalized(jac, x, y)
    fig, axes = plt.subplots(1, len(sens.OUTCOMES), figsize=(4.2 * len(sens.OUTCOMES), 4.8))
    for j, (o, ax) in enumerate(zip(sens.OUTCOMES, axes, strict=True)):
        v = np.nan_to_num(norm[j], nan=0.0, posinf=0.0, neginf=0.0)
        idx = np.argsort(-np.abs(v))[:top][::-1]
        ax.barh(range(len(idx)), v[idx], color=["C3" if v[i] < 0 else "C0" for i in idx])
        ax.set_yticks(range(len(idx)))
        ax.set_yticklabels([names[i] for i in idx], fontsize=8)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_title(f"{o} = {y[j]:.4g} {sens.OUTCOME_UNITS[o]}", fontsize=9)
        ax.set_xlabel("d ln(outcome) / d ln(param)", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def top_params(names, jac, x, y, k: int = 3) -> dict:
    """The k parameters with the largest |normalized| sensitivity per outcome."""
    norm = np.nan_to_num(sens.normalized(jac, x, y), nan=0.0, posinf=0.0, neginf=0.0)
    return {o: [(names[i], float(norm[j, i])) for i in np.argsort(-np.abs(norm[j]))[:k]]
            for j, o in enumerate(sens.OUTCOMES)}


DEFAULT_WIDTH = 0.1  # smoothing width of the CLI [m/s]: finite, FD-consistent Jacobians


def run(vec: np.ndarray, out_dir, strides: float = 1.0, warmup: float = 1.0,
        width: float = DEFAULT_WIDTH, cfg: sim.SimConfig | None = None, mode: str = "rev",
        block: int | None = None, fd_check: bool = False,
        fd_widths: tuple[float, ...] = (0.0, 0.03, 0.1),
        fd_window: float = 0.04, fd_horizon: float | None = None,
        fd_rel_step: float = 1e-6, fd_rel_step_long: float = 1e-5,
        opts: sens.OutcomeOptions = sens.OutcomeOptions(), log=print) -> dict:
    """Sensitivity study: warm-up, stride time, Jacobian, CSV/PNG, FD check.

    Args:
      vec: (48,) validated control parameters.
      out_dir: output directory (sensitivity.csv, sensitivity.png,
        sensitivity.json, fd_check.json).
      strides: horizon in strides (1-3 recommended).
      warmup: warm-up duration before the horizon [s] (0: start at init).
      width: model variant of :func:`reflex_mjx.sensitivity.variant` (0 = the exact simulator).
      cfg: base simulation config.
      mode: "rev" or "fwd" (see :func:`reflex_mjx.sensitivity.jacobian`).
      block: checkpoint block in steps (None: ~sqrt(n); 0: no checkpointing).
      fd_check: also compare against central finite differences; the caller
        must have enabled float64 before building anything.
      fd_widths: widths of the FD table on the horizon.
      fd_window: length of the switch-free window checked with the exact law [s].
      fd_horizon: horizon of the width table [s] (None: the full horizon).
      fd_rel_step, fd_rel_step_long: FD steps relative to the parameter scale
        for the window and the width table.
      opts: outcome options. log: progress printer.

    Returns:
      dict summary (also written to sensitivity.json).
    """
    if not (math.isfinite(strides) and strides > 0):
        raise ValueError(f"strides must be positive, got {strides}")
    if not (math.isfinite(warmup) and warmup >= 0):
        raise ValueError(f"warmup must be >= 0, got {warmup}")
    if fd_check and not jax.config.jax_enable_x64:
        raise ValueError("fd_check needs float64: enable jax_enable_x64 before building")
    vec = params_lib.validate(vec)
    base_cfg = cfg or sim.SimConfig()
    cfg_w, opts_w = sens.variant(base_cfg, width, opts)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dt = base_cfg.dt
    chunk = max(1, int(round(0.01 / dt)))  # 10 ms chunks
    n_warm = int(round(warmup / (chunk * dt)))  # warm-up chunks
    n_meas = n_warm + int(round(2.5 / (chunk * dt)))  # stride measurement
    w = _Walker(cfg_w, vec, chunk, opts_w)
    names, groups = sens.param_layout(w.env)

    # ---- warm-up, and the stride time from the warm-up plus 2.5 s more
    t0 = time.time()
    _, tr, kept = w.rollout(n_meas, keep=(n_warm,))
    s_w = kept[n_warm]
    # 10 N contact threshold: the smoothed depth leaves a ~0 N load on airborne feet
    t_stride = sens.stride_time(tr["fz"], dt, base_cfg.steady.min_swing_time,
                           max(base_cfg.steady.contact_threshold, sens.STRIDE_CONTACT_N))
    stride_src = "measured (warm-up + 2.5 s)" if t_stride else "default"
    t_stride = t_stride or sens.DEFAULT_STRIDE_S
    n_h = max(1, int(round(strides * t_stride / dt)))
    alive = tr["alive"]
    warm_alive = float(alive[n_warm * chunk - 1]) if n_warm else 1.0
    log(f"warm-up {n_warm * chunk * dt:.2f} s ({time.time() - t0:.1f} s wall), stride "
        f"{t_stride:.3f} s ({stride_src}), horizon {n_h} steps, width {width:g}, "
        f"pipeline {w.env.cfg.pipeline}"
        f"{' (implicit CE update)' if opts_w.implicit_muscle else ''}")
    if warm_alive < 0.5:
        raise ValueError(f"the walker fell during the {warmup:g} s warm-up; "
                         "shorten --warmup or use walking parameters")
    from_init = n_warm == 0
    blk = sens.auto_block(n_h) if block is None else block

    # ---- Jacobian on the horizon
    t0 = time.time()
    jac, y, aux = w.jac_fn(n_h, mode, blk, from_init)(jnp.asarray(w.x0), s_w)
    jac, y = np.asarray(jac, np.float64), np.asarray(y, np.float64)
    wall_jac = time.time() - t0
    log(f"Jacobian ({mode}, block {blk}) in {wall_jac:.1f} s (compile included); "
        f"alive at the end: {float(aux['alive']):.0f}")
    write_csv(out_dir / "sensitivity.csv", names, groups, w.x0, y, jac)
    plot(out_dir / "sensitivity.png", names, w.x0, y, jac,
         title=f"{strides:g} stride(s) = {n_h * dt:.2f} s after {warmup:g} s warm-up, "
               f"width {width:g}")
    summary = {
        "outcomes": dict(zip(sens.OUTCOMES, map(float, y), strict=True)),
        "units": sens.OUTCOME_UNITS,
        "stride_s": t_stride, "stride_source": stride_src,
        "horizon_steps": n_h, "horizon_s": n_h * dt, "warmup_s": n_warm * chunk * dt,
        "width": width, "implicit_muscle": opts_w.implicit_muscle, "mode": mode,
        "pipeline": w.env.cfg.pipeline,
        "block": blk, "dtype": str(jnp.result_type(float)),
        "alive_end": float(aux["alive"]), "energy_J": float(aux["energy_J"]),
        "distance_m": float(aux["distance_m"]), "wall_jacobian_s": wall_jac,
        "all_finite": bool(np.all(np.isfinite(jac))),
        "n_nonfinite": int(np.sum(~np.isfinite(jac))),
        "top3": top_params(names, jac, w.x0, y, 3),
        "top3_control": top_params(names[:len(w.env.table)], jac[:, :len(w.env.table)],
                                   w.x0[:len(w.env.table)], y, 3),
        "n_params": len(names),
    }
    if not summary["all_finite"]:
        log(f"warning: {summary['n_nonfinite']} non-finite derivatives (the exact law's "
            "linearization overflows over long horizons; use --width > 0)")
    if summary["alive_end"] < 0.5:
        log("warning: the walker fell inside the horizon (state frozen after the fall)")

    if fd_check:
        summary["fd_check"] = _run_fd(w, base_cfg, vec, chunk, n_warm, n_h, tr, from_init,
                                      mode, blk, opts, fd_widths, fd_window, fd_horizon,
                                      fd_rel_step, fd_rel_step_long, log)
        (out_dir / "fd_check.json").write_text(json.dumps(summary["fd_check"], indent=1))
    (out_dir / "sensitivity.json").write_text(json.dumps(summary, indent=1))
    return summary


def _run_fd(w_main: _Walker, base_cfg, vec, chunk, n_warm, n_h, tr_main, from_init, mode,
            blk, opts, widths, window_s, horizon_s, rel_step, rel_step_long, log) -> dict:
    dt = base_cfg.dt
    res = {"definition": (
        "relative error per parameter |e_ad - e_fd| / max(|e_fd|, 1e-3 max|e_fd|) "
        "with e = dy/dx * scale(x) / |y| (elasticities; scale = |x|, or 1% of the "
        "bound range for a zero control parameter); max/median over the parameters "
        "whose |e| exceeds that floor and where the outcome is differentiable; "
        "kink_params: parameters whose one-sided differences disagree by > 1% "
        "(no derivative at this point, e.g. a prestimulation on the 0.01 clip, or "
        "a jump crossed by the FD step), with their errors; max_rel_incl_kinks "
        "includes them"),
        "float64": bool(jax.config.jax_enable_x64),
        "width_mapping": (
            "width w [m/s]: contact.smooth_width = w, reflex.rect_width = 0.1 w, "
            "reflex.stance_width = 100 w N with the stance threshold raised by 400 w N, "
            "and the linearly implicit CE-length update; w = 0 is the exact simulator")}

    def walker(width):
        cfg_w, opts_w = sens.variant(base_cfg, width, opts)
        if w_main.env.cfg == cfg_w and w_main.opts == opts_w:
            return w_main
        return _Walker(cfg_w, vec, chunk, opts_w)

    # ---- (a) exact law on a switch-free window inside the horizon
    w0 = walker(0.0)
    n_win = max(1, int(round(window_s / dt)))
    n_chunks = n_warm + int(math.ceil(n_h / chunk))
    _, tr, _ = w0.rollout(n_chunks)
    k0 = sens.find_window(tr["mode"], tr["alive"], n_warm * chunk, n_win, chunk)
    note = ("mode signature constant: stick flags, delayed stance, DS, foot loaded, "
            "muscle branches (f_v branch, v clip, tendon taut, PE, BE), stimulation clip")
    if k0 is None:
        k0 = sens.find_window(tr["mode"], tr["alive"], chunk, n_win, chunk)
    for short in (n_win // 2, n_win // 4):  # fall back to a shorter window
        if k0 is None and short >= 1:
            k0 = sens.find_window(tr["mode"], tr["alive"], chunk, short, chunk)
            if k0 is not None:
                n_win = short
    if k0 is None:
        k0, note = n_warm * chunk, "no switch-free window found; horizon start"
    _, _, kept = w0.rollout(k0 // chunk, keep=(k0 // chunk,))
    m = sens.mode_fields(tr["mode"][k0])
    log(f"FD window at t = {k0 * dt:.3f} s, {n_win} steps, exact law; {note}")
    win = _fd_check(w0, kept[k0 // chunk], n_win, rel_step, mode, 0, from_init and k0 == 0)
    win.update({"t_start_s": k0 * dt, "width": 0.0, "selection": note,
                "stick_points": int(m["stick"].sum()), "stance": m["stance"].tolist(),
                "double_support": m["double_support"].tolist(),
                "feet_loaded": m["feet_loaded"].tolist(),
                "muscles_at_min_stim": int(np.sum(m["stim_clip"] == 1))})
    res["window_exact"] = win
    for o, e in win["errors"].items():
        log(f"  window {o:14s} max {e['max_rel']:.2e}  median {e['median_rel']:.2e}  "
            f"kinks {list(e['kink_params'])}")

    # ---- (b) width table on the horizon
    n_t = n_h if horizon_s is None else max(1, int(round(horizon_s / dt)))
    table = []
    for wd in widths:
        ww = walker(wd)
        _, tr_w, kept = ww.rollout(n_warm, keep=(n_warm,))
        if n_warm and tr_w["alive"][-1] < 0.5:
            table.append({"width": wd, "error": "fell during the warm-up"})
            continue
        r = _fd_check(ww, kept[n_warm], n_t, rel_step_long, mode, blk, from_init)
        r["width"] = wd
        table.append(r)
        log(f"  width {wd:g} ({n_t} steps, max |elasticity| "
            f"{r['max_abs_elasticity_ad']:.2g}): " + ", ".join(
                f"{o} {e['median_rel_incl_kinks']:.1e}/{e['p90_rel_incl_kinks']:.1e}/"
                f"{e['max_rel_incl_kinks']:.1e}" for o, e in r["errors"].items())
            + " (median/p90/max over all parameters)")
    res["width_table"] = table
    return res
