"""Saving/loading reduced models and C export.

Truths used:
- A saved and reloaded model evaluates bit for bit like the original (same CasADi graph).
- Every byte of every saved file is covered by the manifest: a flipped byte or a truncated
  or missing file raises RomFileError naming the file.
- The gcc-compiled C (executable and shared library) equals the Python model to 1e-12.
"""

import json
import shutil
import subprocess

import casadi as ca
import control as ct
import numpy as np
import pytest

import sailctrl
from sailctrl import RomFileError
from sailctrl.export.codegen import check_c, export_c
from sailctrl.export.files import (ARRAYS_FILE, FUNCTION_FILE, MANIFEST, META_FILE, ROM_FILES,
                                   sha256_array)

ALL_FILES = ROM_FILES + (MANIFEST,)
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


@pytest.fixture(scope="module")
def rods5_rom():
    sys = sailctrl.load_model("rods5")
    A, B, C, _ = sys.linearize_matrices()
    g = (ct.lyap(A, B @ B.T), ct.lyap(A.T, C.T @ C))
    return sailctrl.balanced_truncation(sys, order=4, gramians=g)


@pytest.fixture(scope="module")
def saved(rods5_rom, tmp_path_factory):
    return rods5_rom.save(tmp_path_factory.mktemp("rom") / "rods5_rom")


def points(k, m, count=8, seed=0):
    rng = np.random.default_rng(seed)
    return [(0.3 * rng.standard_normal(k), 0.5 * rng.standard_normal(m)) for _ in range(count)]


def test_roundtrip_identical(rods5_rom, saved):
    """load_rom(save(rom)) has identical dynamics, output, arrays and metadata."""
    rom2 = sailctrl.load_rom(saved)
    assert isinstance(rom2, sailctrl.ReducedModel)
    for z, u in points(4, 1):
        np.testing.assert_array_equal(rom2.dynamics(0.0, z, u), rods5_rom.dynamics(0.0, z, u))
        np.testing.assert_array_equal(rom2.output(0.0, z, u), rods5_rom.output(0.0, z, u))
        f1, f2 = rods5_rom.to_casadi(), rom2.to_casadi()
        for a, b in zip(f1(z, u), f2(z, u)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for name in ("V", "W", "x_eq", "u_eq", "hsv"):
        np.testing.assert_array_equal(getattr(rom2, name), getattr(rods5_rom, name))
    for name in ("error_bound", "method", "name", "notes", "model_file", "full_nstates",
                 "full_state_labels", "dt_hint"):
        assert getattr(rom2, name) == getattr(rods5_rom, name), name
    assert list(rom2.state_labels) == list(rods5_rom.state_labels)
    assert list(rom2.input_labels) == ["tau"] and list(rom2.output_labels) == ["tip_x"]
    x = np.random.default_rng(1).standard_normal(10)
    np.testing.assert_array_equal(rom2.reduce_state(x), rods5_rom.reduce_state(x))
    np.testing.assert_array_equal(rom2.reconstruct([1.0, 2, 3, 4]),
                                  rods5_rom.reconstruct([1.0, 2, 3, 4]))
    for M1, M2 in zip(rom2.linearize_matrices(), rods5_rom.linearize_matrices()):
        np.testing.assert_array_equal(M1, M2)
    # a saved model saves again
    rom3 = sailctrl.load_rom(rom2.save(saved.parent / "again"))
    np.testing.assert_array_equal(rom3.hsv, rods5_rom.hsv)
    assert sailctrl.load_rom(saved / MANIFEST).nstates == 4  # the manifest path works too
    out = saved.parent / "cli_out"
    rods5_rom.save(out / "rom")
    assert sailctrl.load_rom(out).nstates == 4  # --out DIR with the model in DIR/rom


def test_file_format_no_pickles(saved):
    """Arrays load with allow_pickle=False; metadata and manifest are plain JSON."""
    with np.load(saved / ARRAYS_FILE, allow_pickle=False) as npz:
        assert sorted(npz.files) == ["V", "W", "hsv", "u_eq", "x_eq"]
        assert npz["V"].dtype == np.float64 and npz["V"].shape == (10, 4)
    meta = json.loads((saved / META_FILE).read_text())
    assert meta["output_labels"] == ["tip_x"] and meta["has_hsv"] is True
    assert meta["sha256_V"] == sha256_array(np.load(saved / ARRAYS_FILE)["V"])
    man = json.loads((saved / MANIFEST).read_text())
    assert man["format"] == "sailctrl-rom" and man["version"] == 1
    assert sorted(man["files"]) == sorted(ROM_FILES)
    f = ca.Function.load(str(saved / FUNCTION_FILE))
    assert f.name_in() == ["x", "u"] and f.name_out() == ["xdot", "y"]


@pytest.mark.parametrize("name", ALL_FILES)
def test_flipped_byte_fails(saved, tmp_path, name):
    """A byte flipped anywhere (first, middle, last) in any file -> RomFileError naming it."""
    size = (saved / name).stat().st_size
    for pos in (0, size // 3, size // 2, size - 1):
        d = tmp_path / f"flip{pos}"
        shutil.copytree(saved, d)
        data = bytearray((d / name).read_bytes())
        data[pos] ^= 0x01
        (d / name).write_bytes(bytes(data))
        with pytest.raises(RomFileError, match=name.replace(".", r"\.")):
            sailctrl.load_rom(d)


@pytest.mark.parametrize("name", ALL_FILES)
def test_truncated_or_missing_file_fails(saved, tmp_path, name):
    d = tmp_path / "trunc"
    shutil.copytree(saved, d)
    data = (d / name).read_bytes()
    (d / name).write_bytes(data[: len(data) // 2])
    with pytest.raises(RomFileError, match=name.replace(".", r"\.")):
        sailctrl.load_rom(d)
    (d / name).unlink()
    with pytest.raises(RomFileError, match=name.replace(".", r"\.")):
        sailctrl.load_rom(d)


def test_bad_paths(tmp_path, rods5_rom):
    with pytest.raises(RomFileError, match="no such directory"):
        sailctrl.load_rom(tmp_path / "nothing")
    with pytest.raises(RomFileError, match="missing manifest"):
        sailctrl.load_rom(tmp_path)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(RomFileError, match="must be a directory"):
        rods5_rom.save(tmp_path / "afile")


def test_save_shares_directory(tmp_path, rods5_rom):
    """Other files in the directory are left alone; saving again replaces the model."""
    (tmp_path / "summary.json").write_text("{}")
    rods5_rom.save(tmp_path)
    pod_rom = sailctrl.galerkin_projection(sailctrl.load_model("rods5"), np.eye(10)[:, :3])
    pod_rom.save(tmp_path)
    rom = sailctrl.load_rom(tmp_path)
    assert rom.nstates == 3 and rom.hsv is None and rom.method == "galerkin"
    assert (tmp_path / "summary.json").read_text() == "{}"


def mx_system():
    """A small MX-expression (finite-element style) nonlinear system."""
    x = ca.MX.sym("x", 4)
    u = ca.MX.sym("u", 2)
    A = ca.DM([[-1, 1, 0, 0], [-1, -1, 0, 0.5], [0, 0, -2, 1], [0, 0, -1, -0.3]])
    B = ca.DM([[0, 0], [1, 0], [0, 0], [0, 1]])
    xdot = ca.mtimes(A, x) + ca.mtimes(B, u) + 0.1 * ca.sin(x) ** 2
    y = ca.vertcat(x[0] + x[2] ** 2, ca.cos(x[1]) * u[0])
    return sailctrl.SymbolicSystem(x, u, xdot, y, inputs=["a", "b"], outputs=["p", "q"],
                                   name="mxsys", x_eq=np.zeros(4))


def test_mx_system_roundtrip(tmp_path):
    sys = mx_system()
    rom = sailctrl.galerkin_projection(sys, np.linalg.qr(np.arange(8.0).reshape(4, 2) + 1)[0])
    assert rom.to_casadi().is_a("MXFunction")
    rom2 = sailctrl.load_rom(rom.save(tmp_path / "mx"))
    for z, u in points(2, 2):
        np.testing.assert_array_equal(rom2.dynamics(0.0, z, u), rom.dynamics(0.0, z, u))
        np.testing.assert_array_equal(rom2.output(0.0, z, u), rom.output(0.0, z, u))


@needs_gcc
def test_c_export_matches_python(rods5_rom, tmp_path):
    """gcc -O2 executable and shared library equal the Python model to 1e-12 (all outputs)."""
    man = export_c(rods5_rom, tmp_path / "c")
    d = tmp_path / "c"
    for f in ("rom.c", "rom.h", "main.c", "manifest.json"):
        assert (d / f).is_file()
    assert man["states"] == ["z1", "z2", "z3", "z4"]
    assert man["inputs"] == ["tau"] and man["outputs"] == ["tip_x"]
    assert man["sha256_V"] == sha256_array(rods5_rom.V)
    assert man["sha256_W"] == sha256_array(rods5_rom.W)
    assert man["model_file"].endswith("rods5.toml")
    assert man["equilibrium"]["x_eq"] == rods5_rom.x_eq.tolist()
    assert json.loads((d / "manifest.json").read_text()) == man
    err, details = check_c(d, npoints=8, return_details=True)
    assert err <= 1e-12, details
    assert set(details["errors"]) == {"xdot", "y", "dxdot_dx", "dxdot_du", "dy_dx", "dy_du"}
    # the test program without arguments evaluates the equilibrium
    out = subprocess.run([str(d / "rom_test")], capture_output=True, text=True, check=True)
    lines = {ln.split()[0]: np.array(ln.split()[1:], float) for ln in out.stdout.splitlines()}
    np.testing.assert_allclose(lines["xdot"], man["test_point"]["xdot"], atol=1e-15)
    np.testing.assert_allclose(lines["y"], man["test_point"]["y"], atol=1e-15)
    # jacobians printed column-major
    A, B, C, D = rods5_rom.linearize_matrices()
    np.testing.assert_allclose(lines["dxdot_dx"], A.reshape(-1, order="F"), atol=1e-12)
    np.testing.assert_allclose(lines["dy_dx"], C.reshape(-1, order="F"), atol=1e-12)


@needs_gcc
def test_c_check_counts_a_nan_as_a_mismatch(rods5_rom, tmp_path):
    """A generated C that returns NaN for an output the Python model has finite is reported
    as an infinite difference (max() of Python floats would drop the NaN)."""
    export_c(rods5_rom, tmp_path / "c")
    src = (tmp_path / "c" / "rom.c").read_text()
    import re
    # the y output's first assignment: res[1][0]=...;
    m = re.search(r"if \(res\[1\]!=0\) res\[1\]\[0\]=([^;]+);", src)
    assert m, "generated C layout changed"
    (tmp_path / "c" / "rom.c").write_text(src.replace(m.group(0), "if (res[1]!=0) "
                                                      "res[1][0]=0.0/0.0;", 1))
    err, details = check_c(tmp_path / "c", npoints=2, return_details=True)
    assert err == float("inf") and details["errors"]["y"] == float("inf")
    assert details["errors"]["xdot"] <= 1e-12


@needs_gcc
def test_c_export_mx_system(tmp_path):
    rom = sailctrl.galerkin_projection(mx_system(), np.eye(4)[:, :3])
    export_c(rom, tmp_path, prefix="mxrom")
    assert check_c(tmp_path, npoints=4) <= 1e-12
