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
    # the next switch of a chain: 1.3 m/s, a 1.6 m/s set from 10 s, then the search
    python experiments/speeds/transition_search.py --from assets/params/walk_1p3.toml \
        10:walk_1p6_from1p3.toml --to assets/params/walk_1p0.toml --v-target 1.0 --at 20

writes the Optimizer's run folder (history.csv, checkpoints, best.toml); check the result
with experiments/speeds/transition.py (the XLA step, one walker alone).
"""

from __future__ import annotations

import argparse
import sys


def switch_states(env, phys, chain, at_s: float, strikes: int):
    """The states of a walker at its first ``strikes`` heel strikes at or after
    ``at_s`` (the XLA step alone), stacked along a leading axis. ``chain``:
    [(0, vec_0), (t_1, vec_1), ...], the sets it walks before, each taking over at the
    first heel strike after its time (as :mod:`reflex_mjx.transition`)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from reflex_mjx import sim, transition

    pvs = [jnp.asarray(v, jnp.float32) for _, v in chain]
    s = jax.jit(lambda v: sim.init_state(env, v, phys))(pvs[0])
    look = sim.n_steps_for(0.7 * strikes + 0.5, env.cfg.dt)

    @jax.jit
    def ahead(pv, s, first, k):
        """``look`` steps from step ``first``: their vertical GRF, and the state after
        the first k of them."""
        def body(c, i):
            new, out = sim.step(env, pv, phys, c, i)
            keep = i < first + k
            return jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, c), out.grf[:, 2]
        return jax.lax.scan(body, s, jnp.arange(look, dtype=jnp.int32) + first)

    def walk(pv, s, done, n):
        while n > 0:
            k = min(n, look)
            s = ahead(pv, s, jnp.int32(done), jnp.int32(k))[0]
            done, n = done + k, n - k
        return s, done

    thr = env.cfg.steady.contact_threshold
    gap = sim.n_steps_for(0.25, env.cfg.dt)
    done = 0
    for k, pv in enumerate(pvs):
        t_next = chain[k + 1][0] if k + 1 < len(chain) else at_s
        s, done = walk(pv, s, done, sim.n_steps_for(t_next, env.cfg.dt) - done)
        fz = np.asarray(ahead(pv, s, jnp.int32(done), jnp.int32(look))[1])
        if k + 1 < len(chain):  # the next set takes over at the first strike
            j = transition.first_strike(fz, thr, 0)
            if j is None:
                raise SystemExit(f"no heel strike after {t_next} s")
            s = ahead(pv, s, jnp.int32(done), jnp.int32(j))[0]
            done += j
    states, start = [], 0
    while len(states) < strikes:
        j = transition.first_strike(fz, thr, start)
        if j is None:
            raise SystemExit(f"only {len(states)} heel strikes after {at_s} s")
        states.append(ahead(pvs[-1], s, jnp.int32(done), jnp.int32(j))[0])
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
    ap.add_argument("--from", dest="src", nargs="+", required=True, metavar="[T:]FILE",
                    help="the set(s) walked before the switch: the first from t = 0, each "
                         "further one T:FILE from the first heel strike after T [s]")
    ap.add_argument("--to", dest="dst", required=True, help="start of the set after it")
    ap.add_argument("--v-target", type=float, required=True)
    ap.add_argument("--at", type=float, default=10.0, help="switch time [s]")
    ap.add_argument("--strikes", type=int, default=3, help="switch states (heel strikes)")
    ap.add_argument("--after", type=float, default=12.0, help="walk after the switch [s]")
    ap.add_argument("--generations", type=int, default=150)
    ap.add_argument("--popsize", type=int, default=16)
    ap.add_argument("--sigma", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE",
                    help="search-only cost option, e.g. cost.c1=100 (a stronger pull to "
                         "the target speed than eq. 6's c_1 = 10)")
    ap.add_argument("--step-kernel", default="auto")
    ap.add_argument("--max-wall-s", type=float, default=None)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp

    from reflex_mjx import cache, cli, optimize, params, population, sim
    from reflex_mjx.kernels import select

    cache.enable_compilation_cache()
    opts = params.load_sim_options(args.dst)
    if any(params.load_sim_options(f.split(":", 1)[-1]) != opts for f in args.src):
        raise SystemExit("the two sets were found with other model options")
    sets = dict(cli._parse_sets(args.set))
    cfg = optimize.OptimizeConfig(
        popsize=args.popsize, generations=args.generations, sigma=args.sigma,
        seed=args.seed, duration=args.after, v_target=(args.v_target, 0.0),
        groups=("sagittal", "lateral"), max_wall_s=args.max_wall_s,
        sim_options=tuple({**opts, **sets}.items()), step_kernel=args.step_kernel, restart="none")
    base = sim.with_options(sim.SimConfig(), **opts, **sets,
                            **{"cost.v_target": (args.v_target, 0.0)})
    env = sim.make_env(base)
    phys = sim.default_phys()
    chain = [(0.0, params.load(args.src[0]))]
    for item in args.src[1:]:
        t, path = item.split(":", 1)
        if float(t) <= chain[-1][0] or float(t) >= args.at:
            raise SystemExit("--from times must increase and come before --at")
        chain.append((float(t), params.load(path)))
    states, times, i0 = switch_states(env, phys, chain, args.at, args.strikes)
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
