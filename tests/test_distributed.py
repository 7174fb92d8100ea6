"""Population sharding over 2 host CPU devices and over 2 processes."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HELPERS = Path(__file__).parent / "helpers"


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def _two_devices(tmp_path, mode: str) -> dict:
    r = subprocess.run([sys.executable, str(HELPERS / "devices_worker.py"), str(tmp_path),
                        mode], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return _last_json(r.stdout)


@pytest.mark.slow
def test_two_host_devices_match_one_device(tmp_path):
    """Same fitness of every walker on 1 and 2 host devices (5 walkers on 2
    devices: one pad, which never wins). Slow: on CPUs the default evaluation
    (the C step kernel) uses the cores with threads, not host devices; the XLA
    step's sharding is what this checks."""
    res = _two_devices(tmp_path, "eval")
    c1, c2 = np.array(res["cost_1"]), np.array(res["cost_2"])
    assert len(set(np.round(c1, 3))) > 1  # the population really differs
    np.testing.assert_allclose(c2, c1, rtol=1e-5, atol=1e-4)


@pytest.mark.slow
def test_two_host_devices_same_cmaes_trajectory(tmp_path):
    """The same CMA-ES trajectory on 1 and 2 host devices.

    Different per-device batch shapes vectorize differently (float rounding,
    mjx_guide section 13), which a chaotic gait can amplify into a different fall
    time over long horizons; the optimizer comparison therefore uses a short
    horizon where falls are decided early. (With 3 generations of this setup a
    walker at the fall threshold already flips: 5 vs 4 walkers in generation 2.)
    """
    res = _two_devices(tmp_path, "optimize")
    np.testing.assert_allclose(res["best_2"], res["best_1"], rtol=1e-5)
    np.testing.assert_allclose(res["mean_2"], res["mean_1"], atol=1e-5)
    np.testing.assert_allclose(res["gen_mean_2"], res["gen_mean_1"], rtol=1e-5)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_equal_one_process(tmp_path):
    """jax.distributed on localhost (CPU): same generations as one process."""
    worker = str(HELPERS / "multihost_worker.py")
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    single = subprocess.Popen([sys.executable, worker, "x", "1", "0", str(tmp_path / "one")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=env)
    addr = f"127.0.0.1:{_free_port()}"
    procs = [subprocess.Popen([sys.executable, worker, addr, "2", str(i),
                               str(tmp_path / "two")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=env) for i in range(2)]
    outs = []
    for p in [single, *procs]:
        o, e = p.communicate(timeout=900)
        assert p.returncode == 0, e[-3000:]
        outs.append(_last_json(o))
    one, p0, p1 = outs
    assert p0["n"] == 2 and p1["n"] == 2
    assert p0["best_cost"] == p1["best_cost"] == one["best_cost"]
    np.testing.assert_allclose(p0["mean"], one["mean"], atol=1e-6)
    np.testing.assert_array_equal(p0["mean"], p1["mean"])
    strip = lambda h: [r.split(",")[:9] for r in h.splitlines()]  # noqa: E731
    assert strip(p0["history"]) == strip(one["history"])
    # only process 0 writes the run directory: both wrote into the same folder
    assert (tmp_path / "two" / "history.csv").is_file()
