"""The fit's programs installed with gyrofit (gyrofit/_programs, experiments/ship_programs.py):
a first run compiles one without tracing it, where it serves this installation."""

import hashlib
import json
import lzma
import pathlib

import jax.numpy as jnp
import numpy as np
import pytest

from gyrofit._runtime import programs as _kernels
from gyrofit._runtime.data import data_path
from gyrofit._runtime.programs import Kernel, NewProgram, program_seconds, stopping_at_new_programs
from gyrofit.cli import main

MUJOCO_CLIP = pathlib.Path(__file__).resolve().parent / "data" / "mujoco_top_tilted.mp4"
REMAKE = "run `python experiments/ship_programs.py` and commit gyrofit/_programs"


@pytest.fixture
def kernel_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("EQX_ON_ERROR", "nan")  # as the command sets it: kernels persist
    monkeypatch.setattr(_kernels, "_RAN", {})
    monkeypatch.setattr(_kernels, "_AHEAD", {})
    folder = tmp_path / "kernels"
    _kernels.set_kernel_folder(folder)
    _kernels.shipped_manifest.cache_clear()
    yield folder
    _kernels.set_kernel_folder(None)
    _kernels.shipped_manifest.cache_clear()


def _installed_manifest() -> dict:
    """The installed manifest, checked against this installation: a test fails where gyrofit's
    source changed since the programs were made, and is skipped where the libraries differ (a
    JAX release since: the programs serve only the versions they were made with)."""
    manifest = json.loads((_kernels.SHIPPED / _kernels.SHIPPED_MANIFEST).read_text())
    libraries = _kernels.library_versions()
    if manifest["libraries"] != libraries:
        pytest.skip(f"programs made with {manifest['libraries']}, installed: {libraries}")
    changed = [
        name
        for name, digest in manifest["files"].items()
        if not (_kernels.PACKAGE / name).is_file()
        or hashlib.sha256((_kernels.PACKAGE / name).read_bytes()).hexdigest() != digest
    ]
    assert not changed, (
        f"the fit's source changed since its programs were made ({changed}): {REMAKE}"
    )
    return manifest


def test_the_installed_programs_serve_this_installation(kernel_folder):
    manifest = _installed_manifest()
    assert _kernels.shipped_manifest() == manifest
    listed = set(manifest["programs"])
    on_disk = {path.name for path in _kernels.SHIPPED.glob("*.jax.xz")}
    assert listed == on_disk and len(listed) >= 40
    # made while nothing but the fit was loaded: the command, vision and renderer can change
    # without making them again
    assert "fit/_residuals.py" in manifest["files"]
    assert not [f for f in manifest["files"] if f.split("/")[0] in ("cli", "vision", "render")]


@pytest.mark.parametrize(
    "arguments",
    [
        [str(MUJOCO_CLIP)],  # no sidecar: self-calibrated, the shutter unknown
        [str(MUJOCO_CLIP), "--friction", "on"],
        [str(data_path("videos/cw_top.mp4"))],  # its sidecar: the camera and shutter known
    ],
    ids=["self-calibrated", "self-calibrated-friction", "camera-known"],
)
def test_the_command_finds_its_fit_installed(kernel_folder, tmp_path, arguments):
    _installed_manifest()
    with pytest.raises(NewProgram) as needed, stopping_at_new_programs():
        main(["fit", *arguments, "--out", str(tmp_path / "out")])
    assert needed.value.kernel == "fit-refine-one"
    assert needed.value.installed, f"{arguments}: its program is not installed: {REMAKE}"


def _doubled(x):
    _doubled.traced += 1
    return 2.0 * x


_doubled.traced = 0


def _ship(monkeypatch, tmp_path, kernel, *args, fingerprint=None):
    """``kernel``'s program for ``args`` installed in a folder of its own, as
    experiments/ship_programs.py installs the fit's."""
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    monkeypatch.setattr(_kernels, "SHIPPED", shipped)
    with pytest.raises(NewProgram) as needed, stopping_at_new_programs():
        kernel(*args)
    assert not needed.value.installed
    files = _kernels.loaded_sources()
    made_for = _kernels.source_fingerprint(files)
    name = _kernels.shipped_file_name(
        needed.value.kernel, needed.value.described, needed.value.specs
    )
    (shipped / name).write_bytes(lzma.compress(needed.value.export().serialize()))
    manifest = {
        "fingerprint": fingerprint or made_for,
        "files": dict.fromkeys(files, ""),
        "programs": {name: ["test"]},
    }
    (shipped / _kernels.SHIPPED_MANIFEST).write_text(json.dumps(manifest))
    _kernels.shipped_manifest.cache_clear()
    return shipped / name


def test_an_installed_program_is_compiled_without_tracing(kernel_folder, tmp_path, monkeypatch):
    x = jnp.arange(4.0)
    _ship(monkeypatch, tmp_path, Kernel("test-doubled", _doubled), x)
    traced, spent = _doubled.traced, program_seconds()
    (y,) = Kernel("test-doubled", _doubled)(x)
    np.testing.assert_array_equal(y, [0.0, 2.0, 4.0, 6.0])
    assert _doubled.traced == traced  # compiled from the installed program
    assert program_seconds()["unpacking"] > spent["unpacking"]
    assert program_seconds()["compiling"] > spent["compiling"]
    # kept beside the user's own programs, so the next run loads it compiled
    assert len(list(kernel_folder.glob("test-doubled-*.jax"))) == 1


def test_an_installed_program_for_other_source_is_not_used(kernel_folder, tmp_path, monkeypatch):
    x = jnp.arange(5.0)
    _ship(monkeypatch, tmp_path, Kernel("test-doubled", _doubled), x, fingerprint="0" * 64)
    assert _kernels.shipped_manifest() is None
    traced = _doubled.traced
    (y,) = Kernel("test-doubled", _doubled)(x)
    np.testing.assert_array_equal(y, 2.0 * np.arange(5.0))
    assert _doubled.traced == traced + 1  # traced anew


def test_installed_programs_can_be_turned_off(kernel_folder, tmp_path, monkeypatch):
    x = jnp.arange(6.0)
    _ship(monkeypatch, tmp_path, Kernel("test-doubled", _doubled), x)
    assert _kernels.shipped_manifest() is not None
    monkeypatch.setenv("GYROFIT_SHIPPED_PROGRAMS", "0")
    _kernels.shipped_manifest.cache_clear()
    assert _kernels.shipped_manifest() is None
    traced = _doubled.traced
    Kernel("test-doubled", _doubled)(x)
    assert _doubled.traced == traced + 1


def test_an_installed_file_the_manifest_does_not_list_is_not_used(
    kernel_folder, tmp_path, monkeypatch
):
    x = jnp.arange(7.0)
    shipped = _ship(monkeypatch, tmp_path, Kernel("test-doubled", _doubled), x)
    manifest_path = shipped.parent / _kernels.SHIPPED_MANIFEST
    manifest = json.loads(manifest_path.read_text())
    manifest_path.write_text(json.dumps({**manifest, "programs": {}}))  # (a leftover file)
    _kernels.shipped_manifest.cache_clear()
    traced = _doubled.traced
    Kernel("test-doubled", _doubled)(x)
    assert _doubled.traced == traced + 1
