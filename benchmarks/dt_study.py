"""Time-step convergence study: outcome of a rollout vs dt, against a 0.1 ms reference.

    python benchmarks/dt_study.py --params assets/params/walk_1p3.toml --duration 2

Prints one JSON line per dt with the outcome (distance, mean speed, CoT, fall time,
vertical GRF peak, final trunk height) and its relative deviation from the reference.
"""

import argparse
import json
import time

import numpy as np


def outcome(vec, dt, duration, substeps=1):
    from reflex_mjx import api, sim

    cfg = sim.SimConfig(dt=dt, muscle_substeps=substeps)
    every = max(1, int(round(0.002 / dt)))
    t0 = time.perf_counter()
    res = api.simulate(vec, duration=duration, cfg=cfg, record_every=every)
    wall = time.perf_counter() - t0
    s, rec = res.summary, res.record
    alive = np.asarray(rec.alive) > 0.5
    fz = np.asarray(rec.grf)[alive][:, :, 2]
    return {
        "dt": dt,
        "muscle_substeps": substeps,
        "fell": s["fell"],
        "t_walk": s["fall_time_s"] if s["fell"] else duration,
        "distance_x": s["distance_m"][0],
        "speed_x": s["speed_mps"][0],
        "cot": s["cot_J_per_kg_m"],
        "energy_J": s["energy_J"],
        "peak_fz_N": float(fz.max()) if fz.size else None,
        "final_trunk_z": float(np.asarray(rec.qpos)[alive][-1, 2]),
        "wall_s": wall,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=None)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--dts", type=float, nargs="+", default=[0.0001, 0.00025, 0.0005, 0.001])
    args = ap.parse_args(argv)
    from reflex_mjx import api

    vec = api.load_params(args.params)
    rows = [outcome(vec, dt, args.duration) for dt in args.dts]
    ref = min(rows, key=lambda r: r["dt"])
    for r in rows:
        for k in ("distance_x", "speed_x", "cot", "peak_fz_N", "t_walk", "final_trunk_z"):
            a, b = r[k], ref[k]
            r[f"rel_{k}"] = None if a is None or b in (None, 0) else abs(a - b) / abs(b)
        r["params"] = args.params or "nominal"
        r["duration_s"] = args.duration
        print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
