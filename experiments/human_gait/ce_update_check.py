"""Walk a parameter file alone with the explicit or the backward-Euler CE-length update.

The simulator integrates the contractile-element length with explicit Euler
(``muscle.step``); the gradient studies have a backward-Euler update
(``sensitivity.step(..., implicit_muscle=True)``, :func:`reflex_mjx.muscle.ce_backward_euler`).
Both approximate the same ODE to first order in dt, so a gait whose walk changes
between them at some dt is not converged in the muscle update at that dt. For each
dt and update this walks the file for --duration s (XLA step, lax.scan) and prints
one JSON line: fall, steadiness, eq. 6 v_avg, the mean speed, CoT, and the part of
the muscle-steps (after the first 3 s) whose CE velocity sits at a clip of
``MuscleOptions.v_norm_clip`` (where an unstable explicit update would chatter).

    python experiments/human_gait/ce_update_check.py assets/params/walk_1p3.toml \
        --dt 0.0005 0.00025 0.000125 --update explicit implicit --out results/ce.jsonl
"""

import argparse
import json
import math
import sys
import time

from check_gait import append_row  # this folder's row writer


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params")
    ap.add_argument("--dt", type=float, nargs="+", default=[0.0005])
    ap.add_argument("--update", nargs="+", choices=("explicit", "implicit"),
                    default=["explicit", "implicit"])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--slope", type=float, default=0.0,
                    help="walk on an incline of this rise over run (+ uphill)")
    ap.add_argument("--out", default=None, help="JSON lines file")
    args = ap.parse_args(argv)
    if args.duration <= 3.0:
        ap.error("--duration must be over 3 s (the clip statistics skip the first 3 s)")
    import jax
    import jax.numpy as jnp
    import numpy as np

    from reflex_mjx import constants, params, sensitivity, sim

    vec = jnp.asarray(params.load(args.params))
    phys = sim.default_phys(slope=math.atan(args.slope))
    names = list(constants.MUSCLE_INDEX)
    for dt in args.dt:
        cfg = sim.with_options(sim.SimConfig(), pipeline="fused", dt=dt,
                               **params.load_sim_options(args.params))
        env = sim.make_env(cfg)
        n = sim.n_steps_for(args.duration, dt)
        for update in args.update:
            implicit = update == "implicit"

            def run(v, env=env, n=n, implicit=implicit):
                s0 = sim.init_state(env, v, phys)
                s, tr = sensitivity.trace_steps(env, v, phys, s0, n, implicit)
                return sim.summarize(env, s, args.duration), tr["mode"], tr["alive"]

            t0 = time.time()
            o, mode, alive = jax.device_get(jax.jit(run)(vec))
            k0 = int(round(3.0 / dt))
            keep = np.asarray(alive)[k0:] > 0.5
            m = sensitivity.mode_fields(np.asarray(mode)[k0:][keep])
            at_clip = m["v_at_low_clip"] | m["v_at_high_clip"]
            frac = at_clip.mean(0) if len(at_clip) else np.zeros(2 * len(names))
            row = {"params": args.params, "dt": dt, "update": update, "slope": args.slope,
                   "fell": bool(o["fell"]), "t_walk": round(float(o["t_walk"]), 3),
                   "steady": bool(o["steady"]), "v_avg_mps": round(float(o["v_avg"][0]), 4),
                   "speed_mps": round(float(o["speed_mps"][0]), 4),
                   "cot": round(float(o["cot"]), 3),
                   "v_clip_fraction": round(float(frac.mean()), 5),
                   "v_clip_fraction_by_muscle": {
                       f"{side}_{m}": round(float(frac[i * len(names) + j]), 4)
                       for i, side in enumerate(constants.SIDES) for j, m in enumerate(names)},
                   "wall_s": round(time.time() - t0, 1)}
            print(json.dumps(row), flush=True)
            append_row(args.out, row)
    return 0


if __name__ == "__main__":
    sys.exit(main())
