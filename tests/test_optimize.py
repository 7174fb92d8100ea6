"""CMA-ES smoke test, resume == uninterrupted, NaN sanitizing."""

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import optimize, params, population
from reflex_mjx.kernels import c as ckernel


def _cfg(**kw):
    base = dict(popsize=4, generations=4, duration=0.05, checkpoint_every=1, sigma=0.05,
                restart="none", seed=3)
    base.update(kw)
    return optimize.OptimizeConfig(**base)


def _history(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return [r[:9] for r in rows[1:]]  # all but the timing column


def test_smoke_and_resume_equals_uninterrupted(tmp_path):
    start = params.default_table().nominal
    full = optimize.Optimizer(_cfg(), start, tmp_path / "full", log=lambda *_: None)
    ck_full = full.run()
    assert ck_full["gen"] == 4
    assert np.isfinite(ck_full["best_cost"])
    assert (tmp_path / "full" / "best.toml").is_file()
    best = params.load(tmp_path / "full" / "best.toml")
    assert best.shape == (48,)

    # interrupted after 2 generations (as if killed), then resumed to 4
    part = optimize.Optimizer(_cfg(generations=2), start, tmp_path / "part",
                              log=lambda *_: None)
    part._gen_fns = full._gen_fns  # compiled once for the three runs
    part.run()
    # a kill -9 after the checkpoint can leave extra history rows: simulate one
    with open(tmp_path / "part" / "history.csv", "a") as f:
        f.write("2,0,4,999,999,999,0,0,0.1,0.1\n")
    resumed = optimize.Optimizer(_cfg(), start, tmp_path / "part", log=lambda *_: None)
    # the same compiled function is reused inside one process; the result must match
    resumed._gen_fns = full._gen_fns
    ck_res = resumed.run(resume=True)
    assert ck_res["gen"] == 4
    assert ck_res["best_cost"] == ck_full["best_cost"]
    np.testing.assert_array_equal(ck_res["best_z"], ck_full["best_z"])
    assert _history(tmp_path / "part" / "history.csv") == _history(
        tmp_path / "full" / "history.csv")
    assert optimize.checkpoint_generation(tmp_path / "part") == 4
    # 8 generations of new parameter vectors, three optimizers: one compilation
    (_, _, gen_fn), = full._gen_fns.values()
    assert gen_fn._cache_size() == 1


def test_sanitize_maps_nan_to_worst():
    f = population.sanitize(jnp.array([1.0, jnp.nan, jnp.inf, -jnp.inf]), 200.0)
    np.testing.assert_array_equal(np.asarray(f), [1.0, 200.0, 200.0, 200.0])


def test_config_validation():
    with pytest.raises(ValueError, match="popsize"):
        _cfg(popsize=2).validate()
    with pytest.raises(ValueError, match="duration"):
        _cfg(duration=-1.0).validate()
    with pytest.raises(ValueError, match="restart"):
        _cfg(restart="bipop").validate()


def test_pad_to():
    assert population.pad_to(5, 2) == 6
    assert population.pad_to(4, 2) == 4


@pytest.mark.slow
def test_several_runs_in_one_call(tmp_path):
    """n_runs independent CMA-ES states advance in one jitted generation."""
    cfg = _cfg(n_runs=3, generations=2)
    opt = optimize.Optimizer(cfg, params.default_table().nominal, tmp_path / "k",
                             log=lambda *_: None)
    ck = opt.run()
    mean = np.asarray(ck["state"].mean)
    assert mean.shape == (3, 48)
    assert not np.allclose(mean[0], mean[1])  # different random streams
    (_, _, gen_fn), = opt._gen_fns.values()
    assert gen_fn._cache_size() == 1  # never recompiled between generations
    with pytest.raises(ValueError, match="restart"):
        _cfg(n_runs=2, restart="ipop").validate()


def test_robust_replicas_offsets_and_worst_reduction():
    table = params.default_table()
    off = population.replica_offsets(table, 4, 0.02, seed=1)
    assert off.shape == (4, 48)
    assert np.all(off[0] == 0.0)  # replica 0 is the individual itself
    init = table.mask(("initial",))
    assert np.all(off[:, ~init] == 0.0) and np.any(off[1:, init] != 0.0)
    # 2 individuals x 3 replicas: each keeps its worst replica's summary
    out = {"cost": jnp.array([1.0, 5.0, 2.0, jnp.nan, 0.5, 0.7]),
           "fell": jnp.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])}
    red = population.worst_replica(out, 2, 3)
    np.testing.assert_array_equal(np.asarray(red["fell"]), [1.0, 0.0])
    assert float(red["cost"][0]) == 5.0 and np.isnan(float(red["cost"][1]))
    with pytest.raises(ValueError, match="robust"):
        _cfg(robust=0).validate()


@pytest.mark.slow
def test_robust_optimization_runs(tmp_path):
    opt = optimize.Optimizer(_cfg(robust=3, generations=2), params.default_table().nominal,
                             tmp_path / "r", log=lambda *_: None)
    ck = opt.run()
    assert ck["gen"] == 2 and np.isfinite(ck["best_cost"])


def test_narrowed_bounds_map_the_unit_cube_and_move_the_start(tmp_path):
    table = params.default_table()
    i = table.index("S0_SOL")
    start = table.nominal.copy()
    start[i] = 0.16  # outside the narrowed range: moved onto its upper bound
    msgs = []
    opt = optimize.Optimizer(_cfg(bounds=(("S0_SOL", 0.0, 0.05),)), start, tmp_path / "b",
                             log=msgs.append)
    assert opt.start[i] == 0.05 and "S0_SOL" in msgs[0]
    z = np.asarray(opt.z0())
    assert float(opt.to_full(jnp.ones_like(z))[i]) == pytest.approx(0.05)
    assert float(opt.to_full(jnp.zeros_like(z))[i]) == 0.0
    # the other parameters keep the table's bounds
    j = table.index("S0_TA")
    assert float(opt.to_full(jnp.ones_like(z))[j]) == pytest.approx(table.hi[j])
    with pytest.raises(ValueError, match="not inside"):
        _cfg(bounds=(("S0_SOL", 0.0, 0.9),)).validate()


def test_worst_of_keeps_each_individuals_worst_rollout():
    def fake(costs, fell):
        return lambda pop: {"cost": jnp.asarray(costs), "fell": jnp.asarray(fell)}

    ev = population.worst_of([fake([1.0, 4.0, 2.0], [0.0, 0.0, 0.0]),
                            fake([3.0, 0.5, jnp.nan], [1.0, 0.0, 1.0])])
    out = ev(jnp.zeros((3, 48)))
    np.testing.assert_array_equal(np.asarray(out["cost"])[:2], [3.0, 4.0])
    assert np.isnan(float(out["cost"][2]))  # a diverged rollout wins (and is sanitized)
    np.testing.assert_array_equal(np.asarray(out["fell"]), [1.0, 0.0, 1.0])


def test_check_dts_validation():
    with pytest.raises(ValueError, match="check_dts"):
        _cfg(check_dts=(0.0,)).validate()
    with pytest.raises(ValueError, match="multiple of dt"):  # 0.4 ms does not divide 5 ms
        optimize.Optimizer(_cfg(check_dts=(0.0004,)), params.default_table().nominal,
                           "unused", log=lambda *_: None)


@pytest.mark.slow
def test_check_dts_cost_is_worst_over_step_sizes(tmp_path):
    import jax

    walk = params.load(params.ASSETS / "params" / "walk_1p3_tightrope.toml")
    cfg = _cfg(check_dts=(0.001,), duration=1.0)
    opt = optimize.Optimizer(cfg, walk, tmp_path / "c", log=lambda *_: None)
    env_f, n_f = opt.check_envs[0]
    assert env_f.cfg.dt == 0.001 and 2 * n_f == opt.n_steps
    pop = jnp.asarray(np.stack([walk, walk]), jnp.float32)
    coarse = population.make_population_eval(opt.env, opt.phys, opt.n_steps)
    fine = population.make_population_eval(env_f, opt.phys, n_f)
    a, b, c = (np.asarray(jax.jit(f)(pop)["cost"])
               for f in (coarse, fine, opt.population_eval()))
    assert np.all(np.abs(a - b) > 1e-3)  # the step size changes the outcome
    np.testing.assert_allclose(c, np.maximum(a, b))


def _kernel_check_optimizer(tmp_path, monkeypatch):
    """An optimizer with check_kernels=("off",) on the C kernel, its combined
    evaluation, the real population-eval builder and the kernels it was called with."""
    opt = optimize.Optimizer(_cfg(check_kernels=("off",), step_kernel="c"),
                             params.default_table().nominal, tmp_path / "k",
                             log=lambda *_: None)
    real, kernels = population.make_population_eval, []

    def spy(*a, **kw):
        kernels.append(kw.get("step_kernel"))
        return real(*a, **kw)

    monkeypatch.setattr(population, "make_population_eval", spy)
    return opt, opt.population_eval(), real, kernels


def test_check_kernels_add_one_evaluation_per_kernel(tmp_path, monkeypatch):
    """check_kernels=("off",) adds an evaluation on the XLA step after the main one
    (the C kernel here); an unknown kernel is one clear error."""
    with pytest.raises(ValueError, match="bogus"):
        _cfg(check_kernels=("bogus",)).validate()
    _, _, _, kernels = _kernel_check_optimizer(tmp_path, monkeypatch)
    assert kernels == ["c", "off"]


@pytest.mark.slow
def test_check_kernels_cost_is_worst_over_kernels(tmp_path, monkeypatch):
    """The combined cost is each individual's worst of its C-kernel and XLA rollouts."""
    opt, combined, real, _ = _kernel_check_optimizer(tmp_path, monkeypatch)
    off = np.clip(opt.start + population.replica_offsets(opt.table, 3, 0.05, seed=1),
                  opt.table.lo, opt.table.hi)
    pop = jnp.asarray(off, jnp.float32)
    a, b, c = (np.asarray(jax.jit(f)(pop)["cost"]) for f in (
        real(opt.env, opt.phys, opt.n_steps, step_kernel="c"),
        real(opt.env, opt.phys, opt.n_steps, step_kernel="off"), combined))
    np.testing.assert_allclose(c, np.maximum(a, b))


def test_tampered_checkpoints_are_refused(tmp_path, capsys):
    """A checkpoint is arrays and JSON: a pickle, an object array, a changed shape or
    missing counters are refused with one clear error, and nothing is executed."""
    import pickle

    table = params.default_table()
    cfg = optimize.OptimizeConfig(popsize=4, generations=1, duration=0.05)
    opt = optimize.Optimizer(cfg, table.nominal, tmp_path / "run", log=lambda *_: None)
    tpl = opt._state_template(4)
    state = jax.tree.map(lambda a: np.zeros(a.shape, a.dtype), tpl)
    ck = {"gen": 3, "restart": 0, "popsize": 4, "best_cost": 1.5, "best_gen": 2,
          "last_improve": 2, "state": state, "best_z": np.zeros(opt.n_free, np.float32)}
    run = tmp_path / "run"
    run.mkdir()
    optimize.write_checkpoint(run / optimize.CHECKPOINT, ck)
    got = optimize.read_checkpoint(run, opt._state_template)
    assert got["gen"] == 3 and got["best_cost"] == 1.5
    assert optimize.checkpoint_generation(run) == 3

    class Boom:  # what a malicious pickle would run on load
        def __reduce__(self):
            return (exec, ("raise SystemExit('executed')",))

    path = run / optimize.CHECKPOINT
    with open(path, "wb") as f:  # an object array: loadable only through pickle
        np.savez(f, meta=np.array(["x"]), best_z=np.array([Boom()], dtype=object))
    with pytest.raises(optimize.CheckpointError, match="Python objects"):
        optimize.read_checkpoint(run, opt._state_template)
    path.unlink()
    with open(run / "checkpoint.pkl", "wb") as f:  # an old pickled checkpoint
        pickle.dump(Boom(), f)
    with pytest.raises(optimize.CheckpointError, match="pickle"):
        optimize.read_checkpoint(run, opt._state_template)
    # arrays of the wrong shape
    bad = dict(ck, state=jax.tree.map(lambda a: np.zeros((*a.shape, 2), a.dtype), tpl))
    optimize.write_checkpoint(path, bad)
    with pytest.raises(optimize.CheckpointError, match="state array"):
        optimize.read_checkpoint(run, opt._state_template)
    # counters missing
    with open(path, "wb") as f:
        np.savez(f, meta=np.array('{"gen": 1}'), best_z=np.zeros(3))
    with pytest.raises(optimize.CheckpointError, match="not a reflex-mjx checkpoint"):
        optimize.read_checkpoint(run, opt._state_template)
    # `reflex-mjx optimize --resume` reports it in one line and exits 2
    import dataclasses
    import json

    from reflex_mjx import cli

    (run / "config.json").write_text(json.dumps(
        {"optimize": dataclasses.asdict(cfg),
         "start": dict(zip(table.names, map(float, table.nominal), strict=True))}))
    with open(path, "wb") as f:
        np.savez(f, meta=np.array(["x"]), best_z=np.array([Boom()], dtype=object))
    assert cli.main(["optimize", "--resume", str(run)]) == 2
    assert "refused" in capsys.readouterr().err


@pytest.mark.skipif(not ckernel.available(), reason="no C compiler")
@pytest.mark.parametrize("sigma", [0.1, 0.6])  # 0.6: many values clipped to their bounds
def test_saved_best_re_simulates_to_the_recorded_cost(tmp_path, sigma):
    """best.toml holds the float32 values the generation walked, bit for bit, so the C
    kernel (whose walkers are independent of their batch) re-simulates it alone to
    exactly the cost the search recorded. Mapping the unit-cube point again outside
    the jitted generation gave values that differ in their last bits."""
    from reflex_mjx import api

    cfg = _cfg(popsize=8, generations=2, duration=2.0, sigma=sigma, step_kernel="c")
    opt = optimize.Optimizer(cfg, params.default_table().nominal, tmp_path,
                             log=lambda *_: None)
    ck = opt.run()
    best = params.load(tmp_path / "best.toml")
    r = api.simulate_batch(best[None], cfg.duration, opt.sim_cfg, step_kernel="c")
    # before the fix: 198.94 (the re-mapped vector falls) against the recorded 101.88
    assert float(np.asarray(r["cost"])[0]) == ck["best_cost"]
