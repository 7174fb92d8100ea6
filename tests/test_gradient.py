"""The smoothed-gradient estimator (reflex_mjx.gradient): exact on linear outcomes,
the smoothed gradient of a cubic, finite changes and their agreement, fallen pairs
dropped, bad input refused; on the walker (x64 marker) against float64 central
differences on a short horizon; the CLI end to end (slow)."""

import json
import math

import jax
import numpy as np
import pytest

from reflex_mjx import gradient as G
from reflex_mjx import gradient_cmd, params, sim


def _linear(z, a, b):
    return z @ a.T + b


def test_regression_is_exact_on_a_linear_outcome():
    rng = np.random.default_rng(3)
    d, k, sigma = 12, 20, 0.01
    a, b = rng.normal(size=(2, d)), rng.normal(size=2)
    z0 = rng.uniform(size=d)
    eps = G.directions(0, k, d)
    y = _linear(G.sample_points(z0, eps, sigma), a, b)
    g = G.smoothed_gradient(y, eps, sigma, "regression")
    np.testing.assert_allclose(g["grad"], a, rtol=0, atol=1e-10)
    assert g["n_pairs"] == k and np.all(g["stderr"] < 1e-8)
    # the plain mean is unbiased but noisy: within 5 standard errors
    m = G.smoothed_gradient(y, eps, sigma, "mean")
    assert np.all(np.abs(m["grad"] - a) < 5 * m["stderr"] + 1e-12)


def test_smoothed_gradient_of_a_cubic():
    """y = sum c_i z_i^3: the gradient of E[y(z + sigma eps)] is 3 c (z^2 + sigma^2)."""
    rng = np.random.default_rng(4)
    d, k, sigma = 6, 4000, 0.3
    c, z0 = rng.normal(size=d), rng.normal(size=d)
    eps = G.directions(1, k, d)
    pts = G.sample_points(z0, eps, sigma)
    y = (pts**3 @ c)[:, None]
    want = 3 * c * (z0**2 + sigma**2)
    for method in G.METHODS:
        g = G.smoothed_gradient(y, eps, sigma, method)
        assert np.all(np.abs(g["grad"][0] - want) < 5 * g["stderr"][0] + 1e-9), method
    # sigma -> 0 gives the exact gradient 3 c z^2 back
    g0 = G.smoothed_gradient((G.sample_points(z0, eps[:50], 1e-4)**3 @ c)[:, None],
                             eps[:50], 1e-4)
    np.testing.assert_allclose(g0["grad"][0], 3 * c * z0**2, rtol=1e-5, atol=1e-6)


def test_fd_changes_and_agreement_on_a_linear_outcome():
    rng = np.random.default_rng(5)
    d, steps = 8, (1e-3, 1e-2)
    a, b = rng.normal(size=(2, d)), rng.normal(size=2)
    z0 = rng.uniform(size=d)
    pts = G.fd_points(z0, steps)
    assert pts.shape == (1 + 2 * d * len(steps), d)
    fd = G.fd_changes(_linear(pts, a, b), d, steps)
    np.testing.assert_allclose(fd["base"], _linear(z0, a, b))
    names = [f"p{i}" for i in range(d)]
    for h in steps:
        np.testing.assert_allclose(fd["steps"][h]["central"], a * h, atol=1e-12)
        ag = G.agreement(a[0] * h, fd["steps"][h]["central"][0], names, top=5)
        assert ag["pearson"] == pytest.approx(1.0) and ag["all_top_signs_right"]
        assert ag["top_n"] == 5 and ag["median_rel_error"] < 1e-8
    # a wrong sign on the largest parameter is caught
    pred = a[0] * 1e-2
    i = int(np.argmax(np.abs(pred)))
    pred[i] = -pred[i]
    ag = G.agreement(pred, fd["steps"][1e-2]["central"][0], names, top=5)
    assert not ag["all_top_signs_right"] and ag["top_sign_agree"] == 4
    assert names[i] == ag["top"][0]


def test_fallen_pairs_are_dropped_and_bad_input_refused():
    rng = np.random.default_rng(6)
    d, k, sigma = 4, 30, 0.01
    a = rng.normal(size=(1, d))
    eps = G.directions(2, k, d)
    y = _linear(G.sample_points(np.zeros(d), eps, sigma), a, np.zeros(1))
    y[3] = np.nan  # a plus point fell
    ok = np.ones(2 * k, bool)
    ok[k + 7] = False  # a minus point fell
    g = G.smoothed_gradient(y, eps, sigma, ok=ok)
    assert g["n_pairs"] == k - 2
    np.testing.assert_allclose(g["grad"], a, atol=1e-10)
    with pytest.raises(ValueError, match="more than 4 usable pairs"):
        G.smoothed_gradient(y[np.r_[0:4, k:k + 4]], eps[:4], sigma)
    with pytest.raises(ValueError, match="rows for"):
        G.smoothed_gradient(y[:-1], eps, sigma)
    with pytest.raises(ValueError, match="method"):
        G.smoothed_gradient(y, eps, sigma, "median")
    with pytest.raises(ValueError, match="sigma"):
        G.sample_points(np.zeros(d), eps, 0.0)
    with pytest.raises(ValueError, match="pair"):
        G.directions(0, 0, d)
    with pytest.raises(ValueError, match="n_h"):
        G.Window(10, 0, 5e-4)
    with pytest.raises(ValueError, match="strides"):
        gradient_cmd.measure_window(sim.SimConfig(), params.default_table().nominal,
                                    -1.0, 1.0)


@pytest.mark.x64
def test_smoothed_gradient_matches_float64_fd_on_a_short_horizon():
    """On 20 ms from the initial state of the shipped gait (XLA step, float64), where
    speed and CoT are smooth in the 39 control parameters, the regression estimate
    with a small sigma equals their central finite differences (to 1e-9 m/s here).
    The 9 initial conditions are left out: moved together by 1e-6 they change the
    outcomes by about 1e-5 at this start (not smooth at that scale), though each alone
    gives consistent central differences."""
    if not jax.config.jax_enable_x64:
        pytest.skip("needs JAX_ENABLE_X64=1")
    path = params.ASSETS / "params" / "walk_1p3.toml"
    cfg = sim.with_options(sim.SimConfig(), **params.load_sim_options(path))
    win = G.Window(0, 40, cfg.dt)
    ev = gradient_cmd.Evaluator(cfg, win, step_kernel="off")
    z0 = params.to_unit(params.load(path), ev.table)
    k, sigma, h = 64, 1e-6, 1e-6
    ctrl = ~ev.table.mask(("initial",))
    eps = G.directions(0, k, int(ctrl.sum()))
    full = np.zeros((k, len(z0)))
    full[:, ctrl] = eps
    pts = np.concatenate([G.sample_points(z0, full, sigma), G.fd_points(z0, (h,))])
    y = gradient_cmd.outcome_matrix(ev(pts))
    assert np.all(np.isfinite(y))
    g = G.smoothed_gradient(y[:2 * k], eps, sigma)["grad"]
    fd = (G.fd_changes(y[2 * k:], len(z0), (h,))["steps"][h]["central"] / h)[:, ctrl]
    for j, o in enumerate(G.OUTCOMES):
        scale = np.max(np.abs(fd[j]))
        assert scale > 0, o
        np.testing.assert_allclose(g[j], fd[j], rtol=0, atol=1e-4 * scale, err_msg=o)


@pytest.mark.slow
def test_cli_smoothed_estimator_end_to_end(tmp_path):
    """reflex-mjx sensitivity --estimator smoothed --fd-check on the shipped gait
    (1 stride after 0.5 s, 64 pairs): the files, finite gradients, the check's tables."""
    from reflex_mjx import cli

    out = tmp_path / "sens"
    rc = cli.main(["sensitivity", "--params", str(params.ASSETS / "params" / "walk_1p3.toml"),
                   "--estimator", "smoothed", "--strides", "1", "--warmup", "0.5",
                   "--samples", "64", "--fd-check", "--fd-samples", "2", "--out", str(out)])
    assert rc == 0
    s = json.loads((out / "sensitivity.json").read_text())
    assert s["estimator"] == "smoothed" and s["pairs_used"] > 48
    assert (out / "sensitivity.png").stat().st_size > 10_000
    rows = (out / "sensitivity.csv").read_text().splitlines()
    assert len(rows) == 1 + 48 and rows[0].startswith("parameter,group,value,d_speed")
    assert all(math.isfinite(float(x)) for r in rows[1:] for x in r.split(",")[2:])
    fd = json.loads((out / "fd_check.json").read_text())
    for kind in ("plain", "smoothed"):
        assert set(fd[kind]) == {"0.001", "0.01"}
        for by in fd[kind].values():
            assert set(by) == set(G.OUTCOMES)
            assert all(len(a["per_param"]) == 48 for a in by.values())
