"""Time-step convergence study: outcome of a rollout vs dt, against the finest dt.

    python benchmarks/dt_study.py --params assets/params/walk_1p3.toml --duration 20

Prints one JSON line per dt with the outcome and its relative deviation from the
reference (the finest dt given, 0.1 ms by default):

* fell / walk time, steady (the paper's six-step test), distance, mean speed and the
  forward speed of the second half (slope of the COM x over time),
* CoT,
* vertical GRF per stance of each foot (:func:`stance_peaks`; stances after the first
  second): the mean impact peak (maximum of the first fifth of the stance), the mean
  push-off peak (maximum of the second half) and the largest value of the run.
"""

import argparse
import json
import time

import numpy as np

KEYS = ("t_walk", "distance_x", "speed_x", "speed_late_x", "cot", "impact_peak_N",
        "pushoff_peak_N", "max_fz_N")


def stance_peaks(t, fz, alive, t_min=1.0, threshold=20.0, gap=0.05, min_len=0.2):
    """Mean impact and push-off peaks of the vertical GRF per stance of (n, 2) fz.

    A stance is a run of samples with load > ``threshold`` [N] in which dips
    shorter than ``gap`` [s] are closed (the heel or ball may unload briefly), of
    at least ``min_len`` [s], starting after ``t_min`` [s]. Returns (impact, push,
    number of stances): impact = mean maximum of a stance's first fifth, push = mean
    maximum of its second half (None without stances).
    """
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    impact, push = [], []
    for f in range(fz.shape[1]):
        on = (fz[:, f] > threshold) & alive
        idx = np.flatnonzero(on)
        if not len(idx):
            continue
        # split the loaded samples where the gap between two of them is >= gap
        cut = np.flatnonzero(np.diff(idx) * dt >= gap)
        for a, b in zip(np.r_[idx[0], idx[cut + 1]], np.r_[idx[cut], idx[-1]] + 1):
            if (b - a) * dt < min_len or t[a] < t_min or b >= len(t):
                continue
            seg = fz[a:b, f]
            impact.append(seg[: max(1, len(seg) // 5)].max())
            push.append(seg[len(seg) // 2:].max())
    mean = (lambda x: float(np.mean(x)) if x else None)
    return mean(impact), mean(push), len(push)


def outcome(vec, dt, duration, substeps=1, options=None):
    """One rollout's outcome; ``options``: model options (a parameter file's
    [sim_options], ``cli.file_options``)."""
    from reflex_mjx import api, sim

    cfg = sim.with_options(sim.SimConfig(), dt=dt, muscle_substeps=substeps,
                           **(options or {}))
    every = max(1, int(round(0.001 / dt)))
    t0 = time.perf_counter()
    res = api.simulate(vec, duration=duration, cfg=cfg, record_every=every)
    wall = time.perf_counter() - t0
    s, rec = res.summary, res.record
    alive = np.asarray(rec.alive) > 0.5
    t = np.asarray(rec.t)
    fz = np.asarray(rec.grf)[:, :, 2]
    late = alive & (t > duration / 2)
    impact, push, n_stance = stance_peaks(t, fz, alive)
    return {
        "dt": dt,
        "muscle_substeps": substeps,
        "fell": s["fell"],
        "t_walk": s["fall_time_s"] if s["fell"] else duration,
        "steady": s["steady"],
        "distance_x": s["distance_m"][0],
        "speed_x": s["speed_mps"][0],
        "speed_late_x": (float(np.polyfit(t[late], np.asarray(rec.com)[late, 0], 1)[0])
                         if late.sum() > 10 else None),
        "cot": s["cot_J_per_kg_m"],
        "energy_J": s["energy_J"],
        "impact_peak_N": impact,
        "pushoff_peak_N": push,
        "n_stances": n_stance,
        "max_fz_N": float(fz[alive].max()) if alive.any() else None,
        "wall_s": wall,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=None)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--dts", type=float, nargs="+", default=[0.0001, 0.00025, 0.0005, 0.001])
    args = ap.parse_args(argv)
    from reflex_mjx import api, cli

    vec = api.load_params(args.params)
    opts = cli.file_options(args.params)  # the model the gait was found with (in each row)
    rows = [outcome(vec, dt, args.duration, options=opts) for dt in args.dts]
    ref = min(rows, key=lambda r: r["dt"])
    for r in rows:
        for k in KEYS:
            a, b = r[k], ref[k]
            r[f"rel_{k}"] = None if a is None or b in (None, 0) else abs(a - b) / abs(b)
        r["params"] = args.params or "nominal"
        r["options"] = opts
        r["duration_s"] = args.duration
        print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
