"""Is the backward-Euler CE update's root unique along a walk?

``muscle.ce_backward_euler`` solves r(l) = l - l_ce - dt v_ce(act, l, l_mtu) = 0 by
bisection on the v-clip bracket. Where r changed sign more than once there, the
bisection could pick another branch than the explicit step follows. This walks a file
alone (explicit update, XLA step), takes the muscle states every --every steps after
--skip s, evaluates r on --grid points across each muscle's bracket, and prints how
many states have more than one sign change per muscle, and how many brackets hold no
root (r of one sign: the CE velocity is at its clip).

    python experiments/human_gait/ce_roots_check.py assets/params/walk_1p3.toml --dt 0.0005
"""

import argparse
import sys


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params")
    ap.add_argument("--dt", type=float, default=0.0005)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--skip", type=float, default=1.0)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--grid", type=int, default=400)
    args = ap.parse_args(argv)
    if not 0.0 <= args.skip < args.duration:
        ap.error("--skip must lie in [0, --duration)")
    import jax
    import jax.numpy as jnp
    import numpy as np

    from reflex_mjx import constants, muscle, params, sim

    vec = jnp.asarray(params.load(args.params))
    phys = sim.default_phys()
    cfg = sim.with_options(sim.SimConfig(), pipeline="fused", dt=args.dt,
                           **params.load_sim_options(args.params))
    env = sim.make_env(cfg)
    mp, mo, dt = phys.muscle, cfg.muscle, args.dt

    def body(s, _):
        l_mtu = sim.mtu_lengths(s.data, mp)
        return sim.step(env, vec, phys, s)[0], (s.muscle.act, s.muscle.l_ce, l_mtu, s.alive)

    n = sim.n_steps_for(args.duration, dt)
    run = jax.jit(lambda: jax.lax.scan(body, sim.init_state(env, vec, phys), None, length=n)[1])
    act, l_ce, l_mtu, alive = (np.asarray(x) for x in jax.device_get(run()))
    frac = jnp.linspace(0.0, 1.0, args.grid)

    def sign_changes(a, l, lm):
        lo, hi = muscle.ce_bracket(l, mp, mo, dt)
        grid = lo[None] + frac[:, None, None] * (hi - lo)[None]
        r = jax.vmap(lambda x: muscle.ce_residual(x, a, l, lm, mp, mo, dt))(grid)
        flips = jnp.sum(jnp.abs(jnp.diff(jnp.sign(r), axis=0)) > 1, axis=0)
        return flips > 1, (r[0] > 0) | (r[-1] < 0)

    states = np.array([k for k in range(int(args.skip / dt), n, args.every) if alive[k] > 0.5])
    many, outside = jax.device_get(jax.jit(jax.vmap(sign_changes))(
        act[states], l_ce[states], l_mtu[states]))
    multi, no_root = np.sum(many, axis=0), np.sum(outside, axis=0)
    print(f"{args.params} dt {dt}: {len(states)} states x {multi.size} muscles")
    for i, side in enumerate(constants.SIDES):
        for label, table in (("more than one root", multi), ("no root in the bracket", no_root)):
            print(f"  {side} {label}: " + ", ".join(
                f"{m} {int(table[i, j])}" for j, m in enumerate(constants.MUSCLE_INDEX)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
