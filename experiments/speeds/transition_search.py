"""A transition-aware search for a speed change (issue 23, item 3): CMA-ES over the
control parameters (sagittal and lateral groups) of the set that takes over, every
individual walking on from the states in which the first set reaches its heel strikes
after the switch time (the Song & Geyer 2012 switch at a heel strike). Its cost is
eq. (6) with the new target speed, the worst over those switch states, so a set is
found that walks on from where the other set leaves the body, not only from its own
initial conditions.

    python experiments/speeds/transition_search.py --from assets/params/walk_1p3.toml \
        --to assets/params/walk_1p0.toml --v-target 1.0 --at 10 --strikes 3 \
        --after 12 --generations 150 --out results/trans_13_10

writes the Optimizer's run folder (history.csv, checkpoints, best.toml); check the result
with experiments/speeds/transition.py (the XLA step, one walker alone).
"""

from __future__ import annotations

import argparse
import sys


def switch_states(env, phys, vec, at_s: float, strikes: int):
    """The states of the walker of ``vec`` at its first ``strikes`` heel strikes at or
    after ``at_s`` (the XLA step alone), stacked along a leading axis."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from reflex_mjx import sim, transition

    pv = jnp.asarray(vec, jnp.float32)
    s = jax.jit(lambda v: sim.init_state(env, v, phys))(pv)
    n_at = sim.n_steps_for(at_s, env.cfg.dt)
    s, _ = jax.jit(lambda s: sim.advance(env, pv, phys, s, n_at))(s)
    look = sim.n_steps_for(0.7 * strikes + 0.5, env.cfg.dt)

    @jax.jit
    def ahead(s, k):
        """The look-ahead's vertical GRF, and the state after its first k steps."""
        def body(c, i):
            new, out = sim.step(env, pv, phys, c, i)
            keep = i < n_at + k
            return jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, c), out.grf[:, 2]
        return jax.lax.scan(body, s, jnp.arange(look, dtype=jnp.int32) + n_at)

    _, fz = ahead(s, jnp.int32(look))
    fz = np.asarray(fz)
    thr = env.cfg.steady.contact_threshold
    gap = sim.n_steps_for(0.25, env.cfg.dt)
    states, start = [], 0
    while len(states) < strikes:
        j = transition.first_strike(fz, thr, start)
        if j is None:
            raise SystemExit(f"only {len(states)} heel strikes after {at_s} s")
        states.append(ahead(s, jnp.int32(j))[0])  # walked up to the strike step
        start = j + gap  # the next step's strike, not a flicker of this one's load
    if bool(np.asarray(states[-1].alive) < 0.5):
        raise SystemExit("the first set falls before the switch")
    times = [float(np.asarray(x.data.time)) for x in states]
    # one step index for all (the step kernels advance a batch at one index): each
    # delay line is rolled so that it reads at the common index what it read at its own
    i0 = int(states[0].i)
    states = [x.replace(i=jnp.int32(i0), **{
        b: jnp.roll(getattr(x, b), i0 - int(x.i), axis=0)
        for b in ("buf_long", "buf_mid", "buf_short")}) for x in states]
    return jax.tree.map(lambda *a: jnp.stack(a), *states), times, i0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="src", required=True, help="the set before the switch")
    ap.add_argument("--to", dest="dst", required=True, help="start of the set after it")
    ap.add_argument("--v-target", type=float, required=True)
    ap.add_argument("--at", type=float, default=10.0, help="switch time [s]")
    ap.add_argument("--strikes", type=int, default=3, help="switch states (heel strikes)")
    ap.add_argument("--after", type=float, default=12.0, help="walk after the switch [s]")
    ap.add_argument("--generations", type=int, default=150)
    ap.add_argument("--popsize", type=int, default=16)
    ap.add_argument("--sigma", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--step-kernel", default="auto")
    ap.add_argument("--max-wall-s", type=float, default=None)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp

    from reflex_mjx import cache, optimize, params, population, sim
    from reflex_mjx.kernels import select

    cache.enable_compilation_cache()
    opts = params.load_sim_options(args.src)
    if params.load_sim_options(args.dst) != opts:
        raise SystemExit("the two sets were found with other model options")
    cfg = optimize.OptimizeConfig(
        popsize=args.popsize, generations=args.generations, sigma=args.sigma,
        seed=args.seed, duration=args.after, v_target=(args.v_target, 0.0),
        groups=("sagittal", "lateral"), max_wall_s=args.max_wall_s,
        sim_options=tuple(opts.items()), step_kernel=args.step_kernel, restart="none")
    base = sim.with_options(sim.SimConfig(), **opts, **{"cost.v_target": (args.v_target, 0.0)})
    env = sim.make_env(base)
    phys = sim.default_phys()
    states, times, i0 = switch_states(env, phys, params.load(args.src), args.at,
                                      args.strikes)
    print(f"switch states at {', '.join(f'{t:.3f}' for t in times)} s", flush=True)
    r = args.strikes

    class FromSwitch(optimize.Optimizer):
        def population_eval(self):
            n_steps = self.n_steps
            runs = {}

            def evaluate(pop):
                n = pop.shape[0]
                if n not in runs:
                    kind = select.step_kernel_kind(self.env, self.cfg.step_kernel, n * r)
                    runs[n] = (select.backend(kind).make_advance(self.env, n_steps)
                               if kind else None)
                pv = jnp.repeat(pop, r, axis=0)
                s0 = jax.tree.map(lambda a: jnp.tile(a, (n,) + (1,) * (a.ndim - 1)), states)
                if runs[n] is None:  # the XLA step
                    s = jax.vmap(lambda p, s: sim.advance(self.env, p, self.phys, s,
                                                          n_steps, 0, i0)[0])(pv, s0)
                else:
                    s = runs[n](pv, self.phys, s0)
                out = jax.vmap(lambda x: sim.summarize(self.env, x, args.at + args.after))(s)
                return population.worst_replica({k: out[k] for k in population.SUMMARY_KEYS},
                                                n, r)
            return evaluate

    opt = FromSwitch(cfg, params.load(args.dst), args.out, base,
                     log=lambda m: print(m, flush=True))
    opt.run(resume=optimize.checkpoint_generation(args.out) is not None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
