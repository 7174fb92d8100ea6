"""Step by step: what a walk does at each heel strike, up to its fall.

One walker alone on the XLA step. Each heel strike gives one row: time, leg, step length
(the landing foot ahead of the other, along +x), forward COM speed and COM height at
touchdown, knee and hip flexion at touchdown, and the peak knee flexion of that stance.
It shows how a walk falls: e.g. the shipped gait with ``theta_ref`` raised past its speed
cliff lands on an ever more flexed knee with ever shorter steps.

    python experiments/speeds/step_table.py assets/params/walk_1p3.toml \
        --param theta_ref=0.09 --duration 6
"""

import argparse
import json
import sys

import numpy as np


def step_rows(record) -> list[dict]:
    """The rows of one record (see the module docstring); SI units, angles in degrees."""
    from reflex_mjx import constants, gait

    ev = gait.events(record)
    r = ev["rec"]
    t, q, com, qv = r["t"], r["qpos"], r["com"], r["qvel"]
    feet = gait.foot_positions(q)
    hinge = q[:, constants.QPOS_HINGE0:].reshape(-1, 2, 4)
    strikes = sorted((ts, s) for s, name in enumerate(constants.SIDE_NAMES)
                     for ts in ev["heel_strikes"][name])
    rows = []
    for k, (ts, s) in enumerate(strikes):
        i = int(np.searchsorted(t, ts))
        j = int(np.searchsorted(t, strikes[k + 1][0])) if k + 1 < len(strikes) else len(t)
        if i >= len(t):
            break
        rows.append({
            "t": float(t[i]), "leg": constants.SIDE_NAMES[s],
            "step_m": float(feet[i, s, 0] - feet[i, 1 - s, 0]),
            "v_com_mps": float(qv[i, 0]), "z_com_m": float(com[i, 2]),
            "knee_td_deg": float(np.degrees(hinge[i, s, constants.KNEE])),
            "hip_td_deg": float(np.degrees(hinge[i, s, constants.HIP_FLEX])),
            "knee_stance_max_deg": float(np.degrees(hinge[i:max(j, i + 1), s,
                                                          constants.KNEE].max())),
        })
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="parameter value in its own unit (SI, radians)")
    ap.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE")
    ap.add_argument("--dt", type=float, default=0.0005)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--out", default=None, help="JSON file of the rows")
    args = ap.parse_args(argv)
    if args.duration <= 0 or args.dt <= 0:
        ap.error("--duration and --dt must be positive")

    from reflex_mjx import api, cli, params, sim

    table = params.default_table()
    vec = np.asarray(params.load(args.params), np.float64)
    for item in args.param:
        name, _, val = item.partition("=")
        if name not in table.names:
            ap.error(f"unknown parameter {name!r}")
        try:
            vec[table.names.index(name)] = float(val)
        except ValueError:
            ap.error(f"--param expects NAME=VALUE, got {item!r}")
    try:
        vec = params.validate(vec, table)
    except params.ParamError as e:
        ap.error(str(e))
    cfg = sim.with_options(sim.SimConfig(), dt=args.dt,
                           **cli.file_options(args.params, sets=args.set))
    res = api.simulate(vec, args.duration, cfg, record_every=4)
    rows = step_rows(res.record)
    print(f"{'t':>6} leg   step  v_com  z_com  knee_td  hip_td  knee_max")
    for r in rows:
        print(f"{r['t']:6.2f} {r['leg'][0]}   {r['step_m']:5.3f}  {r['v_com_mps']:5.2f}  "
              f"{r['z_com_m']:5.3f}  {r['knee_td_deg']:7.1f} {r['hip_td_deg']:7.1f} "
              f"{r['knee_stance_max_deg']:8.1f}")
    fell = bool(np.asarray(res.summary["fell"]))
    print("fell" if fell else "walked", f"{args.duration} s")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"params": args.params, "param": args.param, "set": args.set,
                       "dt": args.dt, "fell": fell, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
