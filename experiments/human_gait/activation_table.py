"""Where a gait's muscle energy goes: per muscle, its CoT parts and its mean stimulation
and activation over the walk after the first seconds.

Walks a parameter file alone on the XLA step with every step recorded and prints, per
muscle (both legs together), the activation/maintenance, shortening + lengthening and work
parts of the CoT [J/(kg m)], the mean stimulation u and activation a, the means of
a_eff^0.6 (spec E: a_eff = u where u > a, else (u + a) / 2) and of a^0.6, and the part of
the samples with u > a. Equal a_eff^0.6 and a^0.6 mean that the heat comes from sustained
activity, not from stimulation spikes. It ends with the floor the energy model sets: the
CoT at the gait's speed of all 18 muscles held isometric at their optimal length with one
constant activation, and the constant activation that alone costs a given CoT.

    python experiments/human_gait/activation_table.py assets/params/walk_1p3.toml \\
        --duration 12 --skip 4
"""

import argparse

TARGET_COTS = (2.0, 3.5)  # human net CoT near 1.3 m/s; issue 21's muscle CoT bound [J/(kg m)]


def uniform_activation_cot(a, speed, mass, opts=None):
    """CoT [J/(kg m)] of all 18 muscles held isometric at l_opt with stimulation =
    activation = ``a``, walking at ``speed`` [m/s] with body ``mass`` [kg] (energy.rate)."""
    import jax.numpy as jnp

    from reflex_mjx import energy, muscle

    mp = muscle.default_params()
    opts = opts or energy.EnergyOptions()
    a = jnp.full((9,), a, jnp.float32)
    one, zero = jnp.ones(9, jnp.float32), jnp.zeros(9, jnp.float32)
    power = energy.rate(a, a, one, zero, one, a * mp.f_max, mp.f_max, mp.l_opt, mp.v_max, opts)
    return 2.0 * float(jnp.sum(power)) / (mass * speed)


def activation_for_cot(cot, speed, mass, lo=1e-3, hi=1.0, iters=40):
    """The constant activation at which :func:`uniform_activation_cot` equals ``cot``
    (bisection; it rises with the activation)."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if uniform_activation_cot(mid, speed, mass) < cot else (lo, mid)
    return 0.5 * (lo + hi)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params")
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--skip", type=float, default=4.0, help="seconds left out at the start")
    ap.add_argument("--dt", type=float, default=0.0005)
    args = ap.parse_args(argv)
    if not 0 <= args.skip < args.duration:
        ap.error("need 0 <= --skip < --duration")
    import numpy as np

    from reflex_mjx import api, params, sim
    from reflex_mjx.constants import MUSCLES

    cfg = sim.with_options(sim.SimConfig(), dt=args.dt, **params.load_sim_options(args.params))
    res = api.simulate(args.params, duration=args.duration, cfg=cfg, record_every=1)
    rec = res.record
    if res.summary["fell"]:
        print(f"the walker fell at {res.summary['fall_time_s']:.2f} s; the table covers "
              "the walk before it")
    keep = (rec.t > args.skip) & (rec.alive > 0)
    u, a, parts = rec.stim[keep], rec.act[keep], rec.power_parts[keep]
    dx = float(rec.com[keep][-1, 0] - rec.com[keep][0, 0])
    span = float(rec.t[keep][-1] - rec.t[keep][0])
    mass = sim.make_env(cfg).spec.total_mass
    cot = parts.sum(axis=0) * args.dt / (mass * dx)  # (2, 9, 4) [J/(kg m)]
    print(f"{args.params}: {span:.1f} s, {dx / span:.3f} m/s, CoT {cot.sum():.3f} J/(kg m) "
          f"(activation/maintenance {cot[..., 0].sum():.3f})")
    print("muscle  AM     SL     work  |  u      a      a_eff^.6  a^.6   u>a")
    for j, name in enumerate(MUSCLES):
        uu, aa = u[:, :, j], a[:, :, j]
        a_eff = np.where(uu > aa, uu, 0.5 * (uu + aa))
        print(f"{name:5s} {cot[:, j, 0].sum():6.3f} {cot[:, j, 1:3].sum():6.3f} "
              f"{cot[:, j, 3].sum():6.3f} | {uu.mean():.3f}  {aa.mean():.3f}  "
              f"{(np.maximum(a_eff, 1e-6) ** 0.6).mean():.3f}     {(aa ** 0.6).mean():.3f}  "
              f"{(uu > aa).mean():.2f}")
    v = dx / span
    floor = uniform_activation_cot(0.01, v, mass)
    print(f"floor at {v:.3f} m/s, all 18 muscles isometric at l_opt with one constant "
          f"activation a: a = 0.01 (the stimulation floor) costs {floor:.2f} J/(kg m)")
    for c in (*TARGET_COTS, float(cot.sum())):
        print(f"  CoT {c:.2f} J/(kg m) is reached at a = {activation_for_cot(c, v, mass):.4f}")


if __name__ == "__main__":
    main()
