"""Nudge a steady gait towards a speed: random small moves, kept only if steady at every dt.

Each round draws N moves around the current best in the unit cube (sigma of the
parameter range, optionally only over named parameters), evaluates every move at
every --dt in one batched call per dt (C step kernel where a compiler is found, or
the vmapped XLA step with --step-kernel off, the arithmetic of `reflex-mjx simulate`
in another order: its rounding, unlike the C kernel's, depends on the batch),
and keeps the move closest to --v-target among those that do not fall and pass the
paper's steady test at every dt, if it is closer than the current best by
--min-gain (a start that fails that test takes the first move that passes it).
With --screen K the moves are first walked at the first --dt only, and
the K steady ones closest to the target (a batch of K, padded) at the others.
With --method cma a round is one CMA-ES generation (evosax) over the moved
parameters instead, ranked by the same rule: steady at every dt by the speed error,
then those steady at the first dt only, then the rest by their final streak of
steady steps at the first dt, fallen walkers last by how long they walked. Writes
the best so far after every round (nothing is lost on an interrupt) and one JSON
line per round.

With --starts K every move is also walked from K-1 perturbed initial conditions at
the first --dt (the "initial" parameters moved by N(0, --start-noise) in unit-cube
units, as ``find_walking.py --robust``) and must be steady from each. With
--vgrf-weight W the score is the speed error plus W times the mean rate of the
human-vGRF tracking error (cost.w_vgrf's integrand [BW^2], at the first dt; the
objective only, the walk is unchanged), and --vgrf-max R refuses moves whose rate
exceeds R at any dt: a nudge towards speed that keeps the force's shape. With
--confirm a move is taken only after it also walks steadily alone on the XLA step
(the path of ``reflex-mjx simulate``, check_gait.py and the tests), whose rounding
differs from the C kernel's; with --confirm-speed its speeds alone also replace the
batch's in the score (a chaotic gait's speed can differ by some cm/s between the two).

    python experiments/human_gait/nudge.py experiments/human_gait/robust_hs10_dt_g97.toml \
        --out /tmp/nudge --v-target 1.3 --sigma 0.01 --n 64 --rounds 20
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("params")
    ap.add_argument("--out", required=True)
    ap.add_argument("--v-target", type=float, default=1.3)
    ap.add_argument("--sigma", type=float, default=0.01, help="step, fraction of each range")
    ap.add_argument("--n", type=int, default=64, help="moves per round")
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--dt", type=float, nargs="+", default=[0.0005, 0.00025])
    ap.add_argument("--only", nargs="*", default=None, help="move only these parameters")
    ap.add_argument("--cot-max", type=float, default=None,
                    help="refuse moves whose CoT exceeds this [J/(kg m)] at any dt")
    ap.add_argument("--starts", type=int, default=1,
                    help="also walk each move from this many perturbed initial "
                         "conditions at the first dt (1: the file's only)")
    ap.add_argument("--start-noise", type=float, default=0.01,
                    help="std of the perturbed starts' offsets (unit cube)")
    ap.add_argument("--score", choices=("max", "mean"), default="max",
                    help="speed error over the dts: the largest (max) or the mean")
    ap.add_argument("--vgrf-weight", type=float, default=0.0,
                    help="add this times the vGRF tracking-error rate [BW^2] to the score")
    ap.add_argument("--vgrf-max", type=float, default=None,
                    help="refuse moves whose vGRF tracking-error rate exceeds this at any dt")
    ap.add_argument("--confirm", choices=("none", "first", "all"), default="none",
                    help="before taking a move, walk it alone on the XLA step "
                         "(api.simulate, as check_gait.py and the tests do) at the first "
                         "dt or at every dt, and take it only if steady there too")
    ap.add_argument("--confirm-speed", action="store_true",
                    help="with --confirm: score a move by its speeds walked alone at the "
                         "confirmed dts (the batch's at the others), and take it only if "
                         "that score still beats the best")
    ap.add_argument("--confirm-tries", type=int, default=2,
                    help="moves tried alone per round, best first")
    ap.add_argument("--min-gain", type=float, default=0.002, help="[m/s]")
    ap.add_argument("--screen", type=int, default=0,
                    help="walk only the K best steady moves of the first dt at the others")
    ap.add_argument("--speed", choices=("steady", "mean"), default="steady",
                    help="the speed held to --v-target: steady = eq. 6's v_avg, from the "
                         "streak that made the walk steady to its end; mean = the whole "
                         "walk's forward distance / duration (check_gait.py's forward "
                         "speed, start included)")
    ap.add_argument("--method", choices=("nudge", "cma"), default="nudge")
    ap.add_argument("--slope", type=float, default=0.0,
                    help="walk on an incline of this rise over run (+ uphill)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--step-kernel", default="auto",
                    help="auto, c, off (the vmapped XLA step; its rounding depends on the "
                         "batch), ... (select.step_kernel_kind)")
    args = ap.parse_args(argv)
    if args.sigma <= 0 or args.n < 1 or args.rounds < 1 or args.starts < 1:
        ap.error("--sigma, --n, --rounds and --starts must be positive")
    if args.confirm_speed and args.confirm == "none":
        ap.error("--confirm-speed needs --confirm first or all")

    from reflex_mjx import api, cost, params, population, sim

    table = params.default_table()
    opts = params.load_sim_options(args.params)
    track = args.vgrf_weight != 0.0 or args.vgrf_max is not None
    if track and not float(opts.get("cost.w_vgrf", 0.0)):
        opts_eval = {**opts, "cost.w_vgrf": 1e-6}  # computes the rates; walks the same
    else:
        opts_eval = opts
    cfgs = [sim.with_options(sim.SimConfig(), dt=dt, **opts_eval) for dt in args.dt]
    alone_cfgs = [sim.with_options(sim.SimConfig(), dt=dt, **opts) for dt in args.dt]
    i_vgrf = cost.SHAPING_TERMS.index("vgrf")
    phys = sim.default_phys(slope=math.atan(args.slope))
    offsets = population.replica_offsets(table, args.starts, args.start_noise, args.seed + 1)
    mask = np.ones(len(table.names))
    if args.only:
        unknown = [n for n in args.only if n not in table.names]
        if unknown:
            ap.error(f"unknown parameters: {unknown}")
        mask = np.array([n in args.only for n in table.names], float)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)

    def batch_size(c):
        """One batch shape per dt (the moves; the screened moves at the later dts), so
        that each dt compiles once: shorter batches are padded with their first row."""
        return args.screen if (args.screen and len(cfgs) > 1 and c is not cfgs[0]) else args.n

    def evaluate(vecs, cfg_list=cfgs):
        n = len(vecs)
        res, starts_ok = [], np.ones(n, bool)
        for c in cfg_list:
            m = max(n, batch_size(c))
            padded = np.stack(list(vecs) + [vecs[0]] * (m - n))
            k = args.starts if c is cfgs[0] else 1  # the moves x the perturbed starts
            batch = (padded[:, None, :] + offsets[None, :k]).reshape(-1, len(table.names))
            r = api.simulate_batch(batch, args.duration, c, phys=phys,
                                   step_kernel=args.step_kernel)
            r = {key: np.asarray(x).reshape(m, k, *np.shape(x)[1:])[:n] for key, x in r.items()}
            good = ~r["fell"].astype(bool) & r["steady"].astype(bool)
            starts_ok &= good.all(axis=1)
            res.append({key: x[:, 0] for key, x in r.items()})
        ok = starts_ok  # no fall and steady from every start at every dt
        for r in res:
            if args.cot_max is not None:
                ok &= np.asarray(r["cot"]) <= args.cot_max
            if args.vgrf_max is not None:
                ok &= np.asarray(r["shaping_means"])[:, i_vgrf] <= args.vgrf_max
        key = "v_avg" if args.speed == "steady" else "speed_mps"
        v = np.stack([np.asarray(r[key]).reshape(n, -1)[:, 0] for r in res])
        cot = np.stack([np.asarray(r["cot"]) for r in res])
        first = {k: np.asarray(res[0][k], float) for k in ("fell", "n_steady_steps", "t_walk")}
        first["vgrf"] = np.asarray(res[0]["shaping_means"], float)[:, i_vgrf]
        return ok, v, cot, first

    def confirmed(vec):
        """Whether ``vec`` walked alone (api.simulate, the XLA step with the file's own
        options and the recording of check_gait.py and the tests) at the first dt
        (--confirm first) or at every dt (all) neither falls nor fails the steady test,
        and its speeds alone there (NaN at the dts not walked alone)."""
        v_alone = np.full(len(alone_cfgs), np.nan)
        key = "v_avg_steady_mps" if args.speed == "steady" else "speed_mps"
        for j, c in enumerate(alone_cfgs[:1] if args.confirm == "first" else alone_cfgs):
            res = api.simulate(np.asarray(vec), duration=args.duration, cfg=c, phys=phys,
                               record_every=max(1, int(round(0.002 / c.dt))))
            if res.summary["fell"] or not res.summary["steady"]:
                print(f"   a move steady in the batch is not steady alone at dt {c.dt}",
                      flush=True)
                return False, v_alone
            v_alone[j] = float(np.ravel(res.summary[key])[0])
        return True, v_alone

    def rescore_alone(v, j, vgrf, v_alone):
        """--confirm-speed: move j's speeds alone replace the batch's in column j of v
        (where walked alone); returns its score()."""
        v[:, j] = np.where(np.isfinite(v_alone), v_alone, v[:, j])
        return float(score(v[:, j:j + 1], vgrf[j:j + 1])[0])

    def score(v, vgrf):
        """Speed error over the dts (--score) plus the weighted vGRF tracking rate."""
        reduce = np.max if args.score == "max" else np.mean
        return reduce(np.abs(v - args.v_target), axis=0) + args.vgrf_weight * vgrf

    best = params.load(args.params)
    ok, v, cot, first = evaluate([best])
    if not ok[0]:
        print("warning: the start is not steady at every dt (and start)", flush=True)
    # a start that fails the rule takes the first move that passes it
    best_err = float(score(v, first["vgrf"])[0]) if ok[0] else math.inf
    if ok[0] and args.confirm_speed:  # the start's score with its speeds alone
        good, v_alone = confirmed(best)
        best_err = rescore_alone(v, 0, first["vgrf"], v_alone)
        best_err = best_err if good else math.inf
    print(f"start: v {v[:, 0].round(3)} cot {cot[:, 0].round(2)} vgrf rate "
          f"{first['vgrf'][0]:.4f} score {best_err:.4f}", flush=True)
    log = open(out / "rounds.jsonl", "a")
    z_start = np.asarray(params.to_unit(best, table), np.float32)
    free = np.flatnonzero(mask)
    if args.method == "cma":
        import jax
        import jax.numpy as jnp
        from evosax.algorithms import CMA_ES

        es = CMA_ES(population_size=args.n, solution=jnp.zeros(len(free), jnp.float32))
        es_params = es.default_params.replace(std_init=args.sigma)
        key = jax.random.key(args.seed)
        state = es.init(key, jnp.asarray(z_start[free]), es_params)
    for rnd in range(args.rounds):
        t0 = time.time()
        if args.method == "cma":
            key, k_ask = jax.random.split(key)
            pop, state = es.ask(k_ask, state, es_params)
            zs = np.repeat(z_start[None], args.n, axis=0)
            zs[:, free] = np.clip(np.asarray(pop), 0.0, 1.0)
            vecs = [np.asarray(params.from_unit(z, table)) for z in zs]
        else:
            z0 = params.to_unit(best, table)
            moves = rng.standard_normal((args.n, len(z0))) * args.sigma * mask
            vecs = [np.asarray(params.from_unit(z0 + m, table)) for m in moves]
        if args.screen and len(cfgs) > 1:
            ok, v, cot, first = evaluate(vecs, cfgs[:1])
            ok1 = ok.copy()
            e1 = np.where(ok, np.abs(v[0] - args.v_target), np.inf)
            pick = np.argsort(e1)[:args.screen]
            pick = pick[np.isfinite(e1[pick])]
            v = np.concatenate([v, np.full((len(cfgs) - 1, len(vecs)), np.nan)])
            cot = np.concatenate([cot, np.full((len(cfgs) - 1, len(vecs)), np.nan)])
            if len(pick):
                ok2, v2, c2, _ = evaluate([vecs[j] for j in pick], cfgs[1:])
                v[1:, pick], cot[1:, pick] = v2, c2
                keep = np.zeros(len(vecs), bool)
                keep[pick] = ok2
                ok &= keep
            else:
                ok[:] = False
        else:
            ok, v, cot, first = evaluate(vecs)
            ok1 = ok
        err = score(v, first["vgrf"])
        if args.method == "cma":
            e_first = np.nan_to_num(np.abs(v[0] - args.v_target), nan=1.0)
            unsteady = 3.0 - np.minimum(first["n_steady_steps"], 6.0) / 6.0
            fallen = 4.0 + 1.0 - first["t_walk"] / args.duration
            fit = np.where(ok, np.nan_to_num(err, nan=1.0),
                           np.where(ok1, 1.0 + np.minimum(e_first, 1.0),
                                    np.where(first["fell"] > 0, fallen, unsteady)))
            key, k_tell = jax.random.split(key)
            state, _ = es.tell(k_tell, pop, jnp.asarray(fit, jnp.float32), state, es_params)
        err = np.where(ok, err, np.inf)
        i = int(np.argmin(err))
        passed = args.confirm == "none"  # a move is taken only once it passed --confirm
        for _ in range(args.confirm_tries if args.confirm != "none" else 0):
            if not err[i] < best_err - args.min_gain:
                break
            good, v_alone = confirmed(vecs[i])
            if good and args.confirm_speed:
                err[i] = rescore_alone(v, i, first["vgrf"], v_alone)
                print(f"   alone: v {np.round(v_alone, 3)}, score {err[i]:.4f}", flush=True)
                good = err[i] < best_err - args.min_gain
            if good:
                passed = True
                break
            err[i] = np.inf  # steady in the batch, not when walked alone (or slower there)
            i = int(np.argmin(err))
        took = bool(passed and err[i] < best_err - args.min_gain)
        if took:
            best, best_err = vecs[i], float(err[i])
            params.save(out / "best.toml", best, table, sim_options=opts,
                        header=f"nudge.py from {args.params}, round {rnd}, "
                               f"v {v[:, i].round(4).tolist()} at dt {args.dt}, "
                               f"vGRF rate {first['vgrf'][i]:.4f}")
        row = {"round": rnd, "n_ok": int(ok.sum()), "took": took,
               "best_err": best_err if math.isfinite(best_err) else None,
               "v": v[:, i].tolist(), "cot": cot[:, i].tolist(),
               "vgrf_rate": float(first["vgrf"][i]), "wall_s": time.time() - t0}
        log.write(json.dumps(row) + "\n")
        log.flush()
        # the row shows the move taken, else the round's best move that passed every check
        # (none: every move fell, was unsteady or failed --confirm)
        what = ("took" if took else "best move (not taken)" if np.isfinite(err[i])
                else "no move passed; last tried")
        print(f"round {rnd}: {ok.sum()}/{args.n} steady at every dt; "
              f"{what} v {np.round(v[:, i], 3)} "
              f"cot {np.round(cot[:, i], 2)} vgrf {first['vgrf'][i]:.4f}; "
              f"best score {best_err:.4f} "
              f"({time.time() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
