"""The benchmark tools' parsers: kernels of a compiled loop body read back from
HLO text (benchmarks/kernels.py --read), and the kernel events and busy time of
a profiler trace (benchmarks/profile_step.py), and the stance segmentation of the
time-step study (benchmarks/dt_study.py)."""

import importlib.util
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

BENCH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_kernels_read_finds_the_loop_body(tmp_path, capsys, monkeypatch):
    kernels = _load("kernels")

    def f(x):
        def body(c, _):
            return jnp.sin(c) * 2.0 + jnp.cumsum(c, axis=1), None
        return jax.lax.scan(body, x, None, length=7)[0]

    text = jax.jit(f).lower(jnp.ones((4, 3), jnp.float32)).compile().as_text()
    hlo = tmp_path / "m.txt"
    hlo.write_text(text)
    (tmp_path / "noloop.txt").write_text(
        jax.jit(jnp.sin).lower(jnp.ones(3)).compile().as_text())
    monkeypatch.setattr("sys.argv", ["kernels.py", "--read", str(hlo),
                                     str(tmp_path / "noloop.txt")])
    assert kernels.main() == 0
    rows = [json.loads(ln) for ln in capsys.readouterr().out.splitlines()]
    assert len(rows) == 1  # the loop-free module is skipped
    row = rows[0]
    assert row["file"] == "m.txt" and row["param0"].startswith("f32[4,3]")
    assert row["kernels"] >= 1 and sum(row["by_kind"].values()) == row["kernels"]
    assert sum(row["by_line"].values()) == row["kernels"]


def test_profile_kernel_events_and_busy_time():
    prof = _load("profile_step")
    trace = {"traceEvents": [
        {"ph": "M", "pid": 1, "name": "process_name", "args": {"name": "/host:CPU"}},
        {"ph": "M", "pid": 2, "name": "process_name", "args": {"name": "/device:GPU:0"}},
        {"ph": "X", "pid": 1, "name": "$python", "ts": 0.0, "dur": 100.0},
        {"ph": "X", "pid": 2, "name": "loop_add_fusion", "ts": 0.0, "dur": 4.0},
        {"ph": "X", "pid": 2, "name": "input_reduce_fusion", "ts": 2.0, "dur": 4.0},
        {"ph": "X", "pid": 2, "name": "MemcpyD2H", "ts": 10.0, "dur": 5.0},
        {"ph": "X", "pid": 2, "name": "loop_add_fusion", "ts": 20.0, "dur": 1.0},
    ]}
    ks, source = prof.kernel_events(trace)
    assert source == "gpu streams"
    assert [e["name"] for e in ks] == ["loop_add_fusion", "input_reduce_fusion",
                                       "loop_add_fusion"]
    # overlapping [0, 4] and [2, 6] count once, plus [20, 21]
    assert prof._union_us([(e["ts"], e["ts"] + e["dur"]) for e in ks]) == 7.0
    # without a GPU process the host's XLA thunks are the kernels
    cpu = {"traceEvents": [e for e in trace["traceEvents"] if e["pid"] == 1] + [
        {"ph": "X", "pid": 1, "name": "ThunkExecutor::Execute", "ts": 0.0, "dur": 9.0},
        {"ph": "X", "pid": 1, "name": "add_fusion", "ts": 1.0, "dur": 2.0}]}
    ks, source = prof.kernel_events(cpu)
    assert source == "cpu thunks" and [e["name"] for e in ks] == ["add_fusion"]


def test_dt_study_stance_peaks_close_short_dips():
    dt_study = _load("dt_study")
    t = np.arange(0.0, 4.0, 0.001)
    fz = np.zeros((len(t), 2))
    # foot 0: stances of 0.6 s from 1.2 s and 2.6 s, impact 1500 N, push-off 900 N,
    # a 20 ms unloading dip inside the first; foot 1: a 0.1 s touch (no stance)
    for t0 in (1.2, 2.6):
        k = (t >= t0) & (t < t0 + 0.6)
        fz[k, 0] = 600.0
        fz[(t >= t0) & (t < t0 + 0.05), 0] = 1500.0
        fz[(t >= t0 + 0.45) & (t < t0 + 0.5), 0] = 900.0
    fz[(t >= 1.5) & (t < 1.52), 0] = 0.0
    fz[(t >= 2.0) & (t < 2.1), 1] = 700.0
    alive = np.ones(len(t), bool)
    impact, push, n = dt_study.stance_peaks(t, fz, alive)
    assert n == 2 and impact == 1500.0 and push == 900.0
    alive[t > 2.0] = False  # a fall ends the record: only the first stance counts
    assert dt_study.stance_peaks(t, fz, alive)[2] == 1
    assert dt_study.stance_peaks(t, np.zeros_like(fz), alive) == (None, None, 0)
