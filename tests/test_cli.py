"""CLI: bad input gives one line and exit status 2; simulate writes its files."""

import json
import subprocess
import sys

import pytest

from reflex_mjx import cli


def _run(args, capsys):
    code = cli.main(args)
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


@pytest.mark.parametrize(
    "content,suffix,needle",
    [
        ('{"params": {"G_XXX": 1.0}}', ".json", "unknown parameter name 'G_XXX'"),
        ('{"vector": [1, 2, 3]}', ".json", "expected (48,)"),
        ('{"params": {"k_p": 1000.0}}', ".json", "k_p = 1000 outside"),
        ('{"params": {"k_p": NaN}}', ".json", "k_p is nan"),
        ("{not json", ".json", "malformed JSON"),
        ("[k_p\nvalue = ", ".toml", "malformed TOML"),
    ],
)
def test_bad_parameter_files(tmp_path, capsys, content, suffix, needle):
    p = tmp_path / f"p{suffix}"
    p.write_text(content)
    code, err = _run(["simulate", "--params", str(p), "--out", str(tmp_path / "o")], capsys)
    assert code == 2
    assert len(err) == 1 and needle in err[0], err
    assert "Traceback" not in "\n".join(err)


def test_missing_file(tmp_path, capsys):
    code, err = _run(["simulate", "--params", str(tmp_path / "nope.toml")], capsys)
    assert code == 2 and "not found" in err[0]


@pytest.mark.parametrize("flag,value", [("--duration", "0"), ("--duration", "-1"),
                                        ("--dt", "0"), ("--duration", "abc")])
def test_non_positive_duration_or_dt(flag, value):
    r = subprocess.run([sys.executable, "-m", "reflex_mjx.cli", "simulate", flag, value],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert flag.lstrip("-") in r.stderr


def test_unknown_option(capsys):
    code, err = _run(["simulate", "--set", "reflex.nope=1"], capsys)
    assert code == 2 and "unknown option reflex.nope" in err[0]


def test_simulate_writes_outputs(tmp_path, capsys):
    out = tmp_path / "sim"
    code = cli.main(["simulate", "--duration", "0.3", "--out", str(out)])
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    for k in ("duration_s", "fell", "fall_time_s", "distance_m", "speed_mps", "n_steps",
              "dt", "wall_s", "steady", "cost"):
        assert k in s, k
    assert s["n_steps"] == 600 and s["dt"] == 0.0005
    assert len(s["speed_mps"]) == 2
    header = (out / "grf.csv").read_text().splitlines()[0]
    assert header == ("t,left_fx,left_fy,left_fz,left_mz,right_fx,right_fy,right_fz,"
                      "right_mz")
    assert (out / "grf.png").stat().st_size > 10_000


def test_bench_smoke(capsys):
    """`reflex-mjx bench` in CI size, on the default CPU path (the fused pipeline,
    the C step kernel where a C compiler is found): one JSON line per batch with the
    documented keys, the MuJoCo C baseline and its ratio. Its population of 1024
    runs to the end on the CPU (the issue's large-population check; the XLA
    path's chunking at that size is tests/test_large_population.py, -m slow)."""
    from reflex_mjx.kernels import c as ckernel

    code = cli.main(["bench", "--batch", "1024", "--duration", "0.005", "--repeats", "1",
                     "--baseline", "--set", "pipeline=\"fused\""])
    assert code == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()
            if line.startswith("{")]
    assert [r["batch"] for r in rows] == [1024]
    keys = ("batch", "duration_s", "dt", "steps_per_s", "realtime_factor", "compile_s",
            "run_s", "peak_mem_mb", "device", "baseline_steps_per_s", "ratio_to_mujoco_c")
    for r in rows:
        assert all(k in r for k in keys), r
        assert r["steps_per_s"] > 0 and r["baseline_steps_per_s"] > 0 and r["finite"]
        assert r["ratio_to_mujoco_c"] == pytest.approx(
            r["steps_per_s"] / r["baseline_steps_per_s"])
        assert r["step_kernel"] == ("c" if ckernel.available() else "off")


def test_bench_bad_option(capsys):
    code, err = _run(["bench", "--batch", "1", "--duration", "0.005", "--set",
                      "pipeline=fast"], capsys)
    assert code == 2 and "pipeline" in err[0]


@pytest.mark.parametrize("item, needle", [("S0_SOL=0.1", "NAME=LO:HI"),
                                          ("S0_SOL=a:b", "NAME=LO:HI"),
                                          ("S0_SOL=0:0.9", "not inside"),
                                          ("NOPE=0:1", "unknown parameter")])
def test_optimize_bad_bounds(tmp_path, capsys, item, needle):
    code, err = _run(["optimize", "--out", str(tmp_path / "r"), "--bounds", item], capsys)
    assert code == 2 and needle in err[0]
    assert not (tmp_path / "r").exists()


def test_a_search_runs_under_its_start_files_model_options(tmp_path, capsys):
    """`reflex-mjx optimize --params FILE` and find_walking.py --start FILE search the
    gait under the model options its file names: a preset's or config's options first,
    then the file's [sim_options], then --set (which wins)."""
    from reflex_mjx import params

    f = tmp_path / "gait.toml"
    params.save(f, params.default_table().nominal,
                sim_options={"contact.legs": "shanks", "contact.normal_factor_max": 3})
    base = {"contact.legs": "none", "cost.w_grf": 100}
    opts = cli.file_options(str(f), base, ["contact.normal_factor_max=5"], announce=True)
    assert opts == {"contact.legs": "shanks", "cost.w_grf": 100,
                    "contact.normal_factor_max": 5}
    assert "contact.normal_factor_max=3" in capsys.readouterr().out
    assert cli.file_options(None, (("cost.c1", 40),), []) == {"cost.c1": 40}
    with pytest.raises(cli.UserError, match="not found"):
        cli.file_options(str(tmp_path / "missing.toml"))
