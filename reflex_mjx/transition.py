"""Speed transitions by switching parameter sets at heel strikes (Song & Geyer 2012).

A schedule is a list of (time [s], parameter vector): from each time on, the walker
changes to that set at the next heel strike (a foot's vertical GRF rising through
``cfg.steady.contact_threshold``) of either leg. The walk runs in segments of
``segment_s``; a segment that holds a switch time is first walked with the current
set (the look-ahead that finds the strike step), then again from the same state with
the parameters switched at that step inside the scan (a traced step index: one
compiled segment serves every switch). The switch step of a strike that lies beyond the
segment moves to the next segment.

Entry point: :func:`simulate_schedule` (jits).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from reflex_mjx import gait, sim


def _segment_fn(env: sim.Env, phys: sim.PhysParams, n: int, every: int):
    """Jitted (s, p_a, p_b, k_switch, first) -> (state, fz (n, 2) every step,
    record every ``every`` steps): n steps from ``s``, parameters p_a before step
    index ``k_switch`` and p_b from it on."""
    def body(s, i, p_a, p_b, k):
        pv = jnp.where(i < k, p_a, p_b)
        s2, out = sim.step(env, pv, phys, s, i)
        return s2, (out.grf[:, 2], sim._record(s2, out, env.spec))

    def run(s, p_a, p_b, k, first):
        idx = jnp.arange(n, dtype=jnp.int32) + first
        s, (fz, rec) = jax.lax.scan(lambda c, i: body(c, i, p_a, p_b, k), s, idx)
        rec = jax.tree.map(lambda a: a[every - 1::every], rec)
        return s, fz, rec

    return jax.jit(run)


def first_strike(fz: np.ndarray, threshold: float, start: int) -> int | None:
    """Index of the first step at or after ``start`` where a foot's load rises
    through ``threshold`` (fz (n, 2)); None if there is none."""
    on = fz > threshold
    rise = on[1:] & ~on[:-1]
    rise = np.concatenate([np.zeros((1, fz.shape[1]), bool), rise])
    idx = np.nonzero(np.any(rise[start:], axis=1))[0]
    return None if len(idx) == 0 else int(start + idx[0])


def ramp_schedule(schedule, k: int, every: float) -> list:
    """The schedule [(t, vec), ...] with every switch after the first spread over k
    sets, due at t, t + every, ..., t + (k - 1) every: set j of k (j = 1..k) is
    old + (j / k) (new - old), so the last is the new set itself. k = 1 returns the
    schedule unchanged. A ramp must end before the next switch's time."""
    if k < 1 or (k > 1 and every <= 0.0):
        raise ValueError(f"a ramp needs k >= 1 sets and a spacing > 0, got {k}, {every}")
    out = [schedule[0]]
    for j_sw, ((_, old), (t, new)) in enumerate(zip(schedule[:-1], schedule[1:])):
        end = t + (k - 1) * every
        if j_sw + 2 < len(schedule) and end >= float(schedule[j_sw + 2][0]):
            raise ValueError(f"the ramp from t = {t} s runs into the next switch")
        old, new = np.asarray(old), np.asarray(new)
        out += [(t + (j - 1) * every, old + (j / k) * (new - old)) for j in range(1, k + 1)]
    return out


def simulate_schedule(schedule, duration: float, cfg: sim.SimConfig | None = None,
                      phys: sim.PhysParams | None = None, segment_s: float = 2.0,
                      record_dt: float = 0.01) -> dict:
    """Walk one walker through a parameter schedule.

    Args:
      schedule: [(t_0 = 0, vec_0), (t_1, vec_1), ...]; vec_k takes over at the first
        heel strike at or after t_k [s].
      duration: simulated time [s]. cfg, phys: as in ``api.simulate``.
      segment_s: length of the walked segments [s]; a segment holds at most one
        switch, so schedule times closer than this fall on later segments' strikes.
        record_dt: record interval [s].

    Returns:
      dict: t, com (n, 3), qvel_x (n,), alive (n,) of the record; switches (the step
      times [s] of the switches), fell, fall_time_s, and per schedule entry the mean
      forward speed between its switch and the next (skipping the first 2 s after it);
      heel_strikes per leg [s].
    """
    cfg = cfg or sim.SimConfig()
    if not schedule or float(schedule[0][0]) != 0.0:
        raise ValueError("the schedule starts with the parameter set of t = 0")
    times = [float(t) for t, _ in schedule]
    if any(b <= a for a, b in zip(times, times[1:])) or times[-1] >= duration:
        raise ValueError("schedule times must increase and lie inside the walk")
    env = sim.make_env(cfg)
    phys = phys or sim.default_phys()
    dtype = jnp.result_type(float)
    vecs = [jnp.asarray(np.asarray(v), dtype) for _, v in schedule]
    every = max(1, int(round(record_dt / cfg.dt)))
    n_seg = max(every, int(round(segment_s / cfg.dt)) // every * every)
    n_total = sim.n_steps_for(duration, cfg.dt)
    seg = _segment_fn(env, phys, n_seg, every)
    s = jax.jit(lambda v: sim.init_state(env, v, phys))(vecs[0])
    thr = cfg.steady.contact_threshold
    cur, nxt = 0, 1
    switch_steps, recs = [], []
    done = 0
    while done < n_total:
        no_switch = jnp.int32(np.iinfo(np.int32).max)
        k_sw = no_switch
        p_b = vecs[cur]
        if nxt < len(vecs):
            k_t = int(math.ceil(times[nxt] / cfg.dt))
            if k_t < done + n_seg:  # a switch time in this segment: look ahead
                _, fz, _ = seg(s, vecs[cur], vecs[cur], no_switch, jnp.int32(done))
                j = first_strike(np.asarray(fz), thr, max(0, k_t - done))
                if j is not None:
                    k_sw, p_b = jnp.int32(done + j), vecs[nxt]
                else:  # no strike left in this segment: look again in the next one
                    times[nxt] = (done + n_seg) * cfg.dt
        s, _, rec = seg(s, vecs[cur], p_b, k_sw, jnp.int32(done))
        recs.append(jax.device_get(rec))
        if int(k_sw) != int(no_switch):
            switch_steps.append(int(k_sw))
            cur, nxt = nxt, nxt + 1
        done += n_seg
    rec = jax.tree.map(lambda *a: np.concatenate(a), *recs)
    keep = rec.t <= duration + 1e-9
    t, com, alive = rec.t[keep], rec.com[keep], rec.alive[keep]
    sw_t = [k * cfg.dt for k in switch_steps]
    fell = bool(alive[-1] < 0.5)
    bounds = [0.0, *sw_t, float(t[-1])]
    speeds = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        m = (t >= a + 2.0) & (t <= b) & (alive > 0.5)
        speeds.append(float((com[m][-1, 0] - com[m][0, 0]) / (t[m][-1] - t[m][0]))
                      if m.sum() > 10 else None)
    return {"t": t, "com": com, "qvel_x": rec.qvel[keep][:, 0], "alive": alive,
            "switch_times_s": sw_t, "fell": fell,
            "fall_time_s": float(t[np.argmax(alive < 0.5)]) if fell else None,
            "segment_speeds_mps": speeds,
            "heel_strikes": {side: gait.detect_events(t, rec.grf[keep][:, k, 2])[0]
                             for k, side in enumerate(("left", "right"))}}


__all__ = ["first_strike", "ramp_schedule", "simulate_schedule"]
