"""The 48-parameter table, parameter files and the unit-cube map (spec F.4)."""

from __future__ import annotations

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from reflex_mjx import params

SAGITTAL = ["S0_SOL", "S0_TA", "S0_GAS", "S0_VAS", "S0_BAL", "G_SOL", "G_TA", "l_off_TA",
            "G_SOLTA", "G_GAS", "G_VAS", "k_phi", "phi_k_off", "theta_ref", "k_p", "k_d",
            "k_bw", "dS", "S0_TA_sw", "S0_VAS_sw", "S0_HAM_sw", "S0_GLU_sw", "S0_HFL_sw",
            "G_HFL", "l_off_HFL", "G_HAMHFL", "l_off_HAM", "k_lean", "G_HAM", "G_GLU"]
LATERAL = ["p_HL_st", "d_HL_st", "p_HL_sw", "d_HL_sw", "c_theta0", "c_d", "c_v",
           "S0_HAB", "S0_HAD"]


def test_shipped_table_has_48_parameters(param_table):
    t = param_table
    assert len(t) == 48 and len(set(t.names)) == 48
    groups = [s.group for s in t.specs]
    assert groups.count("sagittal") == 30
    assert groups.count("lateral") == 9
    assert groups.count("initial") == 9
    assert [s.name for s in t.specs if s.group == "sagittal"] == SAGITTAL
    assert [s.name for s in t.specs if s.group == "lateral"] == LATERAL
    assert np.all(t.lo < t.hi)
    assert np.all((t.lo <= t.nominal) & (t.nominal <= t.hi))
    assert int(t.mask(("lateral",)).sum()) == 9
    assert int(t.mask(("sagittal", "initial")).sum()) == 39
    assert t.index("G_SOL") == 5
    assert params.default_table().names == t.names


def test_nominal_values_follow_gh2010(param_table):
    p = params.as_dict(param_table.nominal, param_table)
    assert p["G_SOL"] == pytest.approx(1.2 / 4000.0)
    assert p["G_VAS"] == pytest.approx(1.15 / 6000.0)
    assert p["k_bw"] == pytest.approx(1.2 / (80.0 * 9.81))
    assert p["phi_k_off"] == pytest.approx(math.radians(170.0))
    assert p["theta_ref"] == pytest.approx(math.radians(6.0))
    assert p["v_x0"] == pytest.approx(1.3)


def test_unknown_name_is_an_error(param_table, tmp_path):
    with pytest.raises(params.ParamError, match="unknown parameter name 'G_XYZ'"):
        params.from_mapping({"G_XYZ": 1.0}, param_table)
    f = tmp_path / "p.toml"
    f.write_text("G_XYZ = 1.0\n")
    with pytest.raises(params.ParamError, match="G_XYZ"):
        params.load(f, param_table)
    with pytest.raises(params.ParamError, match="unknown parameter group"):
        param_table.mask(("frontal",))


@pytest.mark.parametrize("n", [47, 49, 0])
def test_wrong_vector_length(param_table, n):
    with pytest.raises(params.ParamError, match=r"expected \(48,\)"):
        params.validate(np.zeros(n), param_table)


def test_wrong_vector_length_in_json(param_table, tmp_path):
    f = tmp_path / "v.json"
    f.write_text(json.dumps({"vector": [0.0] * 47}))
    with pytest.raises(params.ParamError, match=r"\(47,\)"):
        params.load(f, param_table)


def test_out_of_bounds_and_nan(param_table, tmp_path):
    v = param_table.nominal.copy()
    v[param_table.index("k_p")] = 100.0
    with pytest.raises(params.ParamError, match=r"k_p = 100 outside \[0, 8\]"):
        params.validate(v, param_table)
    v = param_table.nominal.copy()
    v[param_table.index("G_TA")] = math.nan
    with pytest.raises(params.ParamError, match="G_TA is nan"):
        params.validate(v, param_table)
    v[param_table.index("G_TA")] = math.inf
    with pytest.raises(params.ParamError, match="G_TA is inf"):
        params.validate(v, param_table)
    f = tmp_path / "nan.toml"
    f.write_text("[k_d]\nvalue = nan\n")
    with pytest.raises(params.ParamError, match="k_d is nan"):
        params.load(f, param_table)
    f = tmp_path / "nan.json"
    f.write_text('{"params": {"k_d": NaN}}')
    with pytest.raises(params.ParamError, match="k_d is nan"):
        params.load(f, param_table)
    f = tmp_path / "big.json"
    f.write_text('{"k_d": 5.0}')
    with pytest.raises(params.ParamError, match="k_d = 5 outside"):
        params.load(f, param_table)
    with pytest.raises(params.ParamError, match="non-numeric"):
        params.from_mapping({"k_d": "fast"}, param_table)


def test_missing_file(param_table, tmp_path):
    with pytest.raises(params.ParamError, match="not found"):
        params.load(tmp_path / "nope.toml", param_table)
    with pytest.raises(params.ParamError, match="not found"):
        params.load_table(tmp_path / "nope.toml")
    f = tmp_path / "p.yaml"
    f.write_text("k_d: 0.1\n")
    with pytest.raises(params.ParamError, match="unsupported"):
        params.load(f, param_table)


def test_malformed_files(param_table, tmp_path):
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[k_d\nvalue = = 0.1\n")
    with pytest.raises(params.ParamError, match="malformed TOML") as e:
        params.load(bad_toml, param_table)
    assert "\n" not in str(e.value)  # one-line message
    with pytest.raises(params.ParamError, match="malformed TOML"):
        params.load_table(bad_toml)
    bad_json = tmp_path / "bad.json"
    bad_json.write_text('{"params": {"k_d": 0.1,}')
    with pytest.raises(params.ParamError, match="malformed JSON"):
        params.load(bad_json, param_table)
    not_obj = tmp_path / "list.json"
    not_obj.write_text("[1, 2]")
    with pytest.raises(params.ParamError, match="JSON object"):
        params.load(not_obj, param_table)
    incomplete = tmp_path / "table.toml"
    incomplete.write_text("[k_d]\nvalue = 0.1\nlo = 0.0\n")
    with pytest.raises(params.ParamError, match="lacks 'hi'"):
        params.load_table(incomplete)


def test_partial_files_keep_nominal_values(param_table, tmp_path):
    f = tmp_path / "partial.toml"
    f.write_text("k_p = 2.5\n[G_TA]\nvalue = 1.7\nlo = -99.0\n")
    v = params.load(f, param_table)
    expected = param_table.nominal.copy()
    expected[param_table.index("k_p")] = 2.5
    expected[param_table.index("G_TA")] = 1.7
    np.testing.assert_array_equal(v, expected)


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_save_load_round_trip(param_table, tmp_path, suffix):
    rng = np.random.default_rng(7)
    v = param_table.lo + rng.uniform(0, 1, 48) * (param_table.hi - param_table.lo)
    f = tmp_path / f"sub/out{suffix}"
    params.save(f, v, param_table, header="optimized\nby a test")
    np.testing.assert_array_equal(params.load(f, param_table), v)  # exact (repr floats)
    if suffix == ".toml":  # a saved TOML is a full table again
        t2 = params.load_table(f)
        assert t2.names == param_table.names
        np.testing.assert_array_equal(t2.nominal, v)
        np.testing.assert_array_equal(t2.lo, param_table.lo)
        np.testing.assert_array_equal(t2.hi, param_table.hi)
        assert [s.unit for s in t2.specs] == [s.unit for s in param_table.specs]
        assert [s.source for s in t2.specs] == [s.source for s in param_table.specs]
    leftovers = [p.name for p in f.parent.iterdir() if p.name != f.name]
    assert leftovers == []  # atomic write leaves no temp file


def test_save_refuses_invalid_vector(param_table, tmp_path):
    v = param_table.nominal.copy()
    v[0] = -1.0
    with pytest.raises(params.ParamError):
        params.save(tmp_path / "x.toml", v, param_table)
    assert not (tmp_path / "x.toml").exists()


def test_unit_cube_round_trip(param_table):
    rng = np.random.default_rng(0)
    v = param_table.lo + rng.uniform(0, 1, 48) * (param_table.hi - param_table.lo)
    z = params.to_unit(v, param_table)
    assert np.all((z >= 0) & (z <= 1))
    np.testing.assert_allclose(params.from_unit(z, param_table), v, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(params.to_unit(param_table.lo, param_table), 0.0)
    np.testing.assert_allclose(params.to_unit(param_table.hi, param_table), 1.0)
    # from_unit clips to the bounds and works on jax arrays
    np.testing.assert_allclose(params.from_unit(np.full(48, 1.5), param_table), param_table.hi)
    zj = jnp.asarray(z, jnp.float32)
    back = np.asarray(params.from_unit(zj, param_table))
    np.testing.assert_allclose(back, v, rtol=1e-5, atol=1e-6 * np.abs(param_table.hi).max())


def test_as_dict_is_traceable(param_table):
    vec = jnp.asarray(param_table.nominal, jnp.float32)
    d = params.as_dict(vec, param_table)
    assert list(d) == list(param_table.names)
    assert float(d["k_p"]) == pytest.approx(1.91, rel=1e-6)


def test_save_escapes_strings(param_table, tmp_path):
    import dataclasses

    specs = list(param_table.specs)
    specs[0] = dataclasses.replace(specs[0], source='Geyer "2006" C:\\models')
    table = params.ParamTable(tuple(specs))
    f = tmp_path / "quoted.toml"
    params.save(f, table.nominal, table)
    assert params.load_table(f).specs[0].source == specs[0].source


@pytest.mark.parametrize("ext", [".toml", ".json"])
def test_sim_options_round_trip(tmp_path, ext):
    table = params.default_table()
    path = tmp_path / f"p{ext}"
    opts = {"contact.legs": "shanks", "reflex.stance_threshold": 78.5}
    params.save(path, table.nominal, table, "header", sim_options=opts)
    assert params.load_sim_options(path) == opts
    np.testing.assert_allclose(params.load(path, table), table.nominal)
    bare = tmp_path / f"q{ext}"
    params.save(bare, table.nominal, table)
    assert params.load_sim_options(bare) == {}


def test_with_bounds_narrows_only_the_named_parameters(param_table):
    t = params.with_bounds(param_table, (("S0_SOL", 0.0, 0.05), ("G_TA", 0.5, 2.0)))
    i, j = t.index("S0_SOL"), t.index("G_TA")
    assert (t.lo[i], t.hi[i], t.lo[j], t.hi[j]) == (0.0, 0.05, 0.5, 2.0)
    others = np.ones(len(t), bool)
    others[[i, j]] = False
    assert np.array_equal(t.lo[others], param_table.lo[others])
    assert np.array_equal(t.hi[others], param_table.hi[others])
    # a nominal value outside the new range is moved onto it; the mapping form works too
    t2 = params.with_bounds(param_table, {"S0_VAS": (0.1, 0.2)})
    assert t2.nominal[t2.index("S0_VAS")] == 0.1


@pytest.mark.parametrize("bad, msg", [
    ((("NOPE", 0.0, 1.0),), "unknown parameter"),
    ((("S0_SOL", 0.0, 0.5),), "not inside"),
    ((("S0_SOL", 0.05, 0.05),), "lo < hi"),
    ((("S0_SOL", float("nan"), 0.1),), "lo < hi"),
])
def test_with_bounds_errors(param_table, bad, msg):
    with pytest.raises(params.ParamError, match=msg):
        params.with_bounds(param_table, bad)
