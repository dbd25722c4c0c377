"""Parameters: the study's derived values, the file format and its errors."""

import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from conftest import fresh_env

import gyrofit
from gyrofit import ParamsError
from gyrofit._runtime.data import data_path

STUDY_FILE = data_path("gyroscope.toml")


def study_doc():
    return tomllib.loads(STUDY_FILE.read_text())


def test_study_derived_values(params):
    # The study's section 1.1 with Table 1, as the issue quotes them.
    assert float(params.m_rotor) * 1e3 == pytest.approx(39.596, abs=5e-4)
    assert float(params.m_frame) * 1e3 == pytest.approx(28.404, abs=5e-4)
    assert float(params.L) == pytest.approx(0.044, rel=1e-12)
    assert float(params.g) == 9.81
    np.testing.assert_allclose(
        np.asarray(params.I_frame) * 1e5, [1.6029, 2.3449, 1.3675], atol=5e-5
    )
    np.testing.assert_allclose(
        np.asarray(params.I_rotor) * 1e5, [1.4165, 1.4165, 2.8120], atol=5e-5
    )
    assert float(params.bearing_damping) == 0.0 and float(params.pivot_damping) == 0.0


def test_masses_add_up():
    # The rotor's rod moves to the frame: total mass equals the two measured masses.
    values = gyrofit.derive(study_doc()["measured"])
    assert values["m_rotor_kg"] + values["m_frame_kg"] == pytest.approx(0.068, rel=1e-12)
    assert sum(values["parts_kg"].values()) == pytest.approx(values["m_frame_kg"], rel=1e-12)


def test_torus_volume_against_pappus():
    # 2 pi^2 R r^2 is Pappus: circumference of the centre circle times the tube's cross-section.
    R, r = 0.0265, 0.00325
    assert gyrofit.model._params.torus_volume(R, r) == pytest.approx(
        2 * math.pi * R * math.pi * r**2
    )


def test_derived_overrides():
    doc = study_doc()
    doc["derived"] = {"L_m": 0.05, "I_rotor_kgm2": [1e-5, 1e-5, 2e-5], "g_mps2": 9.80665}
    doc["dissipation"] = {"bearing_damping_Nms": 1e-7}
    p = gyrofit.params_from_dict(doc)
    assert float(p.L) == 0.05 and float(p.g) == 9.80665
    np.testing.assert_array_equal(np.asarray(p.I_rotor), [1e-5, 1e-5, 2e-5])
    assert float(p.bearing_damping) == 1e-7


def test_params_is_a_pytree(params):
    import jax

    leaves = jax.tree_util.tree_leaves(params)
    assert all(leaf.dtype == np.float64 for leaf in leaves)
    doubled = jax.tree_util.tree_map(lambda x: 2 * x, params)
    assert float(doubled.L) == 2 * float(params.L)


def _mutated(table, key, value):
    doc = study_doc()
    doc.setdefault(table, {})
    if value is ...:
        del doc[table][key]
    else:
        doc[table][key] = value
    return doc


@pytest.mark.parametrize(
    "table, key, value, message",
    [
        ("measured", "h_rod_mm", ..., "missing key 'h_rod_mm'"),
        ("measured", "h_rod_cm", 8.8, "unknown key 'h_rod_cm'"),
        ("measured", "m_rotor_g", "45", "m_rotor_g = '45' is not a number"),
        ("measured", "m_rotor_g", True, "m_rotor_g = True is not a number"),
        ("measured", "m_frame_g", 0.0, "m_frame_g = 0.0 must be positive"),
        ("measured", "r_rot_mm", -2.0, "r_rot_mm = -2.0 must be positive"),
        ("measured", "R_min_rotor_mm", 30.0, "R_min_rotor_mm = 30.0 must be smaller"),
        ("derived", "L_m", -0.01, "L_m = -0.01 must be positive"),
        ("derived", "I_frame_kgm2", [1e-5, 1e-5, 3e-5], "violates the triangle inequality"),
        ("derived", "I_frame_kgm2", [1e-5, 1e-5], "list of three numbers"),
        ("derived", "I_rotor_kgm2", [1e-5, 0.0, 1e-5], "has a moment <= 0"),
        ("derived", "mass_kg", 1.0, "unknown key 'mass_kg' in [derived]"),
        ("dissipation", "pivot_damping_Nms", -1.0, "must be >= 0"),
    ],
)
def test_bad_values_name_the_key(table, key, value, message):
    with pytest.raises(ParamsError, match=None) as err:
        gyrofit.params_from_dict(_mutated(table, key, value), source="my.toml")
    assert message in str(err.value)
    assert str(err.value).startswith("my.toml")


def test_bad_files(tmp_path):
    with pytest.raises(ParamsError, match="cannot read parameters file"):
        gyrofit.load_params(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[measured\nm_rotor_g = 45")
    with pytest.raises(ParamsError, match="not valid TOML"):
        gyrofit.load_params(bad)
    extra = tmp_path / "extra.toml"
    extra.write_text(STUDY_FILE.read_text() + "\n[colour]\nrotor = 'red'\n")
    with pytest.raises(ParamsError, match="unknown table or key 'colour'"):
        gyrofit.load_params(extra)


def test_presets_in_si():
    x0 = np.asarray(gyrofit.preset("cw_top"))
    np.testing.assert_allclose(x0[:4], np.radians([90, 3, 45, 360]))
    np.testing.assert_array_equal(x0[4:], [2, 0, -7.13, -400])
    assert gyrofit.preset_view("ccw_iso") == "iso"
    with pytest.raises(gyrofit.InputError, match="unknown preset 'ccw_side'"):
        gyrofit.preset("ccw_side")


def test_float64_needs_no_program_for_a_host_value(monkeypatch):
    # gyrofit._runtime.arrays.float64 puts a host value on the device as it is:
    # jnp.asarray(v, dtype=...) lowered and compiled a conversion program for each, at every
    # command's start
    import jax
    import jax.numpy as jnp
    from jax._src.interpreters import mlir

    from gyrofit._runtime.arrays import float64

    lowered = []
    lower = mlir.lower_jaxpr_to_module
    monkeypatch.setattr(
        mlir,
        "lower_jaxpr_to_module",
        lambda name, *a, **k: lowered.append(name) or lower(name, *a, **k),
    )
    for value in (1.5, 3, [1.0, 2.0], np.arange(3, dtype=np.float32)):
        array = float64(value)
        assert isinstance(array, jax.Array) and array.dtype == jnp.float64
        np.testing.assert_array_equal(array, np.asarray(value, dtype=np.float64))
    params = gyrofit.load_params()
    assert params.m_rotor.dtype == jnp.float64
    assert lowered == []
    kept = float64(np.arange(2.0))
    assert float64(kept) is kept  # a float64 array stays as it is
    # a traced value converts inside its trace
    doubled = jax.jit(lambda n: 2 * float64(n))(jnp.int32(4))
    assert doubled.dtype == jnp.float64 and float(doubled) == 8.0


# A fresh process: the dtype a plain JAX array gets, with gyrofit imported before JAX or after.
FLOAT64_CHECK = """
import sys
if sys.argv[1] == "jax first":
    import jax.numpy as jnp
    import gyrofit
else:
    import gyrofit
    assert "jax" not in sys.modules  # (importing gyrofit loads no JAX)
    import jax.numpy as jnp
print(jnp.ones(3).dtype, jnp.asarray(0.1).dtype)
"""


@pytest.mark.parametrize("order", ["gyrofit first", "jax first"])
def test_importing_gyrofit_turns_float64_on(order):
    """Importing gyrofit turns on float64 at once, not at its first call: a notebook's own
    arrays do not change dtype mid-session."""
    done = subprocess.run(
        [sys.executable, "-c", FLOAT64_CHECK, order],
        env=fresh_env(), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["float64", "float64"]


@pytest.mark.parametrize(
    ("table", "key", "value", "slip"),
    [
        ("measured", "h_rod_mm", 0.088, "0.088 mm is an unlikely length for a toy gyroscope"),
        ("measured", "R_maj_rotor_mm", 21000.0, "did you mean 21 mm?"),
        ("measured", "m_rotor_g", 0.045, "did you mean 45 g?"),
        ("measured", "m_frame_g", 0.023, "did you mean 23 g?"),
        ("derived", "L_m", 44.0, "L_m = 44 m is an unlikely length"),
        ("derived", "m_rotor_kg", 45.0, "did you mean 0.045 kg?"),
    ],
)
def test_a_slip_of_units_is_warned_about(table, key, value, slip):
    doc = study_doc()
    doc.setdefault(table, {})[key] = value
    with pytest.warns(gyrofit.ParamsWarning) as caught:
        gyrofit.params_from_dict(doc, source="toy.toml")
    said = [str(w.message) for w in caught]
    assert any(f"[{table}] {key} = " in m and slip in m for m in said), said


def test_a_light_rotor_is_warned_about_and_the_study_toy_is_not():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", gyrofit.ParamsWarning)
        gyrofit.params_from_dict(study_doc())  # the study's Table 1: nothing unlikely
    doc = study_doc()
    doc["measured"]["m_rotor_g"] = 2.0  # (plausible alone, but a tenth of the frame's 23 g)
    with pytest.warns(gyrofit.ParamsWarning, match="lighter than a tenth of the frame"):
        gyrofit.params_from_dict(doc)


def test_the_command_prints_a_params_warning_as_one_line(tmp_path):
    toy = tmp_path / "toy.toml"
    toy.write_text(STUDY_FILE.read_text().replace("h_rod_mm = 88.0", "h_rod_mm = 0.088"))
    done = subprocess.run(
        [sys.executable, "-m", "gyrofit", "simulate", "--preset", "ccw_top", "--t-end", "0.1",
         "--params", str(toy), "--out", str(tmp_path / "t.csv")],
        env=fresh_env(), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = [line for line in done.stderr.splitlines() if "warning" in line]
    assert lines == [
        "gyrofit simulate: warning: toy.toml: [measured] h_rod_mm = 0.088 mm is an unlikely "
        "length for a toy gyroscope (1-1000 mm): did you mean 88 mm?"
    ]
