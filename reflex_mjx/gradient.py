"""Gradients of whole-stride gait outcomes that predict finite changes (issue 24).

The outcomes are the mean forward speed and the cost of transport over a window of
whole strides after a warm-up, both measured on a rollout from the initial state, so
that a parameter change acts on the warm-up too (what a finite change does):

    speed = (x_COM(T) - x_COM(t_w)) / (T - t_w)              [m/s]
    cot   = (E_M(T) - E_M(t_w)) / (m |d_xy|)                  [J/(kg m)]

with t_w the warm-up, T = t_w + strides x stride time, d_xy the horizontal COM
displacement over the window and m the total mass.

Parameters live in the unit cube of the search bounds, z = (x - lo) / (hi - lo): a
step of 1e-3 is 1e-3 of the parameter's range. The values are not clipped to the
bounds (the simulator does not need them; a step across a bound is a step).

Estimators of dy/dz (``estimator``):

* ``smoothed`` (default): the gradient of the Gaussian-smoothed outcome
  E[y(z + sigma eps)], eps ~ N(0, I), from K antithetic pairs z +- sigma eps_k
  (2K walkers in one batched call of the step kernel). ``method="regression"`` fits
  the differences (y+ - y-) / 2 sigma = eps . g by least squares, which is exact for
  a linear outcome from K >= d pairs (the plain estimator's variance grows with
  |g|^2 d / K); ``method="mean"`` is the plain estimator mean_k (y+ - y-) eps_k /
  2 sigma (Nesterov & Spokoiny 2017). Pairs with a fallen walker are dropped.
  Zeroth-order: where the outcome jumps, it estimates the gradient of the smoothed
  outcome without the bias of averaged exact gradients (Suh et al., ICML 2022).
* ``exact``: :mod:`reflex_mjx.sensitivity` (automatic differentiation of a horizon
  from the warm-up state; see its docstring for why it explodes over a stride).

:func:`fd_changes` gives the finite changes to predict, central differences
(y(z + h e_i) - y(z - h e_i)) / 2 for each parameter, and :func:`agreement` the
Pearson correlation across parameters of the predicted change g_i h with them and
whether the signs of the largest agree.

Pure functions; the entry points (``reflex-mjx sensitivity --estimator smoothed``,
``experiments/refine_gradient.py``) jit.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco.mjx as mjx
import numpy as np

from reflex_mjx import gaitlab, sensitivity, sim
from reflex_mjx import params as params_lib

OUTCOMES = ("speed", "cot")
OUTCOME_UNITS = {"speed": "m/s", "cot": "J/(kg m)"}
METHODS = ("regression", "mean")
DEFAULT_STRIDE_S = 1.1  # when the probe walk has too few heel strikes [s]


@dataclasses.dataclass(frozen=True)
class Window:
    """Where the outcomes are measured: ``n_warm`` steps of warm-up, then ``n_h``."""

    n_warm: int
    n_h: int
    dt: float

    def __post_init__(self):
        if self.n_warm < 0 or self.n_h < 1:
            raise ValueError(f"need n_warm >= 0 and n_h >= 1, got {self.n_warm}, {self.n_h}")

    @property
    def horizon_s(self) -> float:
        return self.n_h * self.dt

    @property
    def warmup_s(self) -> float:
        return self.n_warm * self.dt


def to_values(z, table: params_lib.ParamTable):
    """Unit-cube point(s) -> parameter values, unclipped: lo + z (hi - lo)."""
    lo = jnp.asarray(table.lo, jnp.result_type(z))
    return lo + z * jnp.asarray(table.hi - table.lo, lo.dtype)


def _com_xy(env: sim.Env, s: sim.SimState):
    return sim._com_of(mjx.kinematics(env.mx, s.data), env.spec)[:2]


def window_outcomes(env: sim.Env, s_w: sim.SimState, s_t: sim.SimState, n_h: int) -> dict:
    """Speed and CoT between the states at the window's start and end (one walker),
    whether it was still walking at the end, and its heel strikes in the window."""
    d = _com_xy(env, s_t) - _com_xy(env, s_w)
    dist = jnp.sqrt(jnp.sum(d * d) + 1e-12)
    return {"speed": d[0] / (n_h * env.cfg.dt),
            "cot": (s_t.energy - s_w.energy) / (env.spec.total_mass * dist),
            "alive": s_t.alive, "n_strikes": s_t.steady.n_strikes - s_w.steady.n_strikes}


def make_window_eval(env: sim.Env, phys: sim.PhysParams, window: Window,
                     step_kernel: str = "auto", batch: int | None = None):
    """Function (B, 48) parameter values -> dict of (B,) window outcomes
    (:func:`window_outcomes`), each walker from ``sim.init_state``: through the step
    kernel that :func:`reflex_mjx.kernels.select.step_kernel_kind` picks, else the
    vmapped XLA step (in chunks on CPU). Not jitted."""
    from reflex_mjx import population
    from reflex_mjx.kernels import select

    kind = select.step_kernel_kind(env, step_kernel, batch)
    if kind is None:
        def one(pv):
            s_w = sim.init_state(env, pv, phys)
            if window.n_warm:
                s_w = sim.advance(env, pv, phys, s_w, window.n_warm)[0]
            s_t = sim.advance(env, pv, phys, s_w, window.n_h, first=window.n_warm)[0]
            return window_outcomes(env, s_w, s_t, window.n_h)

        def evaluate_xla(pvecs):
            chunk = population.default_chunk()
            if chunk is None or pvecs.shape[0] <= chunk:
                return jax.vmap(one)(pvecs)
            return jax.lax.map(one, pvecs, batch_size=chunk)

        return evaluate_xla
    mod = select.backend(kind)
    adv_w = mod.make_advance(env, window.n_warm) if window.n_warm else None
    adv_h = mod.make_advance(env, window.n_h)

    def evaluate(pvecs):
        s = jax.vmap(sim.init_state, (None, 0, None))(env, pvecs, phys)
        if adv_w is not None:
            s = adv_w(pvecs, phys, s)
        s_t = adv_h(pvecs, phys, s)
        return jax.vmap(lambda a, b: window_outcomes(env, a, b, window.n_h))(s, s_t)

    return evaluate


def stride_time(n_strikes: float, duration: float) -> float | None:
    """Stride time [s] from the heel strikes of both legs in ``duration`` [s]."""
    if n_strikes < 2:
        return None
    return 2.0 * duration / n_strikes


# ---------------------------------------------------------------------------
# the smoothed (zeroth-order) estimator
# ---------------------------------------------------------------------------
def directions(seed: int, n_pairs: int, dim: int) -> np.ndarray:
    """(n_pairs, dim) standard normal directions of the antithetic pairs."""
    if n_pairs < 1:
        raise ValueError(f"need at least one sample pair, got {n_pairs}")
    return np.random.default_rng(seed).standard_normal((n_pairs, dim))


def sample_points(z0: np.ndarray, eps: np.ndarray, sigma: float) -> np.ndarray:
    """(2K, d) points: z0 + sigma eps_k (rows 0..K-1), then z0 - sigma eps_k."""
    if not (math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be positive, got {sigma}")
    return np.concatenate([z0 + sigma * eps, z0 - sigma * eps])


def smoothed_gradient(y: np.ndarray, eps: np.ndarray, sigma: float,
                      method: str = "regression", ok: np.ndarray | None = None) -> dict:
    """The smoothed gradient from the outcomes of :func:`sample_points`.

    Args:
      y: (2K, n_out) outcomes at the points (plus rows first, then minus rows).
      eps: (K, d) directions. sigma: smoothing scale (unit cube).
      method: "regression" (least squares, exact for a linear outcome) or "mean".
      ok: (2K,) bool, walkers that count (e.g. did not fall); a pair counts if both do.

    Returns:
      dict: grad (n_out, d) dy/dz, stderr (n_out, d) standard errors, n_pairs used.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    y = np.asarray(y, np.float64)
    if y.ndim == 1:
        y = y[:, None]
    k, d = eps.shape
    if y.shape[0] != 2 * k:
        raise ValueError(f"y has {y.shape[0]} rows for {k} pairs (need {2 * k})")
    keep = np.all(np.isfinite(y[:k]), 1) & np.all(np.isfinite(y[k:]), 1)
    if ok is not None:
        ok = np.asarray(ok, bool)
        keep &= ok[:k] & ok[k:]
    e = np.asarray(eps, np.float64)[keep]
    r = (y[:k][keep] - y[k:][keep]) / (2.0 * sigma)  # (k', n_out): e . g + noise
    n = int(keep.sum())
    if method == "regression":
        if n <= d:
            raise ValueError(f"regression needs more than {d} usable pairs, got {n}")
        g, _, _, _ = np.linalg.lstsq(e, r, rcond=None)  # (d, n_out)
        res = r - e @ g
        s2 = np.sum(res**2, 0) / (n - d)
        cinv = np.linalg.inv(e.T @ e)
        se = np.sqrt(np.outer(np.diag(cinv), s2))  # (d, n_out)
        return {"grad": g.T, "stderr": se.T, "n_pairs": n}
    if n < 2:
        raise ValueError(f"the mean estimator needs at least 2 usable pairs, got {n}")
    terms = r[:, None, :] * e[:, :, None]  # (k', d, n_out)
    return {"grad": terms.mean(0).T, "stderr": (terms.std(0, ddof=1) / math.sqrt(n)).T,
            "n_pairs": n}


# ---------------------------------------------------------------------------
# finite changes and their agreement with a gradient
# ---------------------------------------------------------------------------
def fd_points(z0: np.ndarray, steps) -> np.ndarray:
    """(1 + 2 d len(steps), d) points: z0, then z0 + h e_i and z0 - h e_i per step
    (:func:`reflex_mjx.sensitivity.fd_points` of each step)."""
    return np.concatenate([z0[None]] + [sensitivity.fd_points(z0, np.full(len(z0), h))
                                        for h in steps])


def fd_changes(y: np.ndarray, d: int, steps) -> dict:
    """Central changes (y(z + h e_i) - y(z - h e_i)) / 2 per step from the outcomes
    at :func:`fd_points`: {h: (n_out, d)}, and the base outcome."""
    y = np.asarray(y, np.float64)
    if y.ndim == 1:
        y = y[:, None]
    out = {}
    for j, h in enumerate(steps):
        plus = y[1 + 2 * j * d: 1 + (2 * j + 1) * d]
        minus = y[1 + (2 * j + 1) * d: 1 + (2 * j + 2) * d]
        out[h] = {"central": ((plus - minus) / 2.0).T, "plus": (plus - y[0]).T,
                  "minus": (y[0] - minus).T}
    return {"base": y[0], "steps": out}


def agreement(pred: np.ndarray, fd: np.ndarray, names, top: int = 10) -> dict:
    """How well predicted changes ``pred`` (d,) match finite changes ``fd`` (d,):
    Pearson correlation across parameters, sign agreement on the ``top`` largest
    |fd|, the relative error of each parameter."""
    pred, fd = np.asarray(pred, np.float64), np.asarray(fd, np.float64)
    order = [int(i) for i in np.argsort(-np.nan_to_num(np.abs(fd), nan=-1.0))[:top]]
    signs = [bool(np.sign(pred[i]) == np.sign(fd[i])) for i in order]
    floor = 1e-3 * np.nanmax(np.abs(fd)) if np.any(np.isfinite(fd)) else 0.0
    rel = np.abs(pred - fd) / np.maximum(np.abs(fd), floor + 1e-300)
    return {"pearson": gaitlab.curve_agreement(pred, fd)[0], "top": [names[i] for i in order],
            "top_sign_agree": int(sum(signs)), "top_n": len(order),
            "all_top_signs_right": bool(all(signs)),
            "median_rel_error": float(np.nanmedian(rel)),
            "per_param": {n: {"pred": float(p), "fd": float(f), "rel_error": float(e)}
                          for n, p, f, e in zip(names, pred, fd, rel, strict=True)}}


__all__ = ["DEFAULT_STRIDE_S", "METHODS", "OUTCOMES", "OUTCOME_UNITS", "Window",
           "agreement", "directions", "fd_changes", "fd_points", "make_window_eval",
           "sample_points", "smoothed_gradient", "stride_time", "to_values",
           "window_outcomes"]
