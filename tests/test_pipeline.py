"""The reduce job and the command line.  Truths: the linear error bound, the seed's two-mode
claim for rods5, saved files that reload to the same model."""

import json
import subprocess
import sys

import control as ct
import numpy as np
import pytest

import sailctrl
from sailctrl.cli import main
from sailctrl.errors import ParameterError, ShapeError
from sailctrl.pipeline import nrmse, oscillation_mismatch
from conftest import random_stable


def test_empirical_reduction_respects_the_linear_error_bound():
    """||y - y_r||_2 <= 2 sum(discarded hsv) ||u||_2 with empirical gramians of a linear system."""
    sys_ = random_stable(8, 1, 1, 11)
    g = sailctrl.empirical_gramians(sys_, t_final=60.0, dt=0.005, executor="serial",
                                    progress=False)
    rng = np.random.default_rng(3)
    dt, T = 0.005, 40.0
    t = np.arange(int(T / dt) + 1) * dt
    u = np.interp(t, np.linspace(0, T, 41), rng.standard_normal(41)) * (t < 30.0)
    y = ct.forced_response(sys_, t, u).outputs
    unorm = np.sqrt(np.sum(u**2) * dt)
    for order in (2, 4, 6):
        rom = sailctrl.balanced_truncation(sys_, order=order, gramians=g)
        A, B, C, D = rom.linearize_matrices()
        yr = ct.forced_response(ct.ss(A, B, C, D), t, u).outputs
        err = np.sqrt(np.sum((y - yr) ** 2) * dt)
        assert err <= 2 * rom.hsv[order:].sum() * unorm


def test_reduce_job_rods5(tmp_path):
    """The main job: files, reloadable model, and the seed's claim that 2 modes do (NRMSE < 5%)."""
    code = main(["reduce", "rods5", "--order", "2", "--out", str(tmp_path), "--quiet"])
    assert code == 0
    for name in ("hankel_values.png", "impulse_response.png", "summary.json",
                 "impulse_response.npz"):
        assert (tmp_path / name).is_file()
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["order"] == 2 and s["full_states"] == 10
    assert s["impulse_nrmse"]["2 states"][0] < 0.05
    assert s["impulse_nrmse"]["4 states"][0] < s["impulse_nrmse"]["2 states"][0]
    rom = sailctrl.load_rom(tmp_path)
    assert rom.nstates == 2
    np.testing.assert_allclose(rom.hsv, s["hsv"], rtol=1e-12)
    data = np.load(tmp_path / "impulse_response.npz")
    assert np.allclose(nrmse(data["y_2"], data["y_full"])[0], s["impulse_nrmse"]["2 states"][0])


def test_cli_reports_bad_input(tmp_path, capsys):
    assert main(["reduce", "rods5", "--order", "11", "--out", str(tmp_path), "--quiet"]) == 2
    assert "order" in capsys.readouterr().err
    assert main(["reduce", "rods5", "--set", "rods.mas=2", "--out", str(tmp_path), "--quiet"]) == 2
    assert "rods.mas" in capsys.readouterr().err


@pytest.mark.parametrize("args,message", [
    (["reduce", "rods5", "--order", "2", "--out", "{f}"], "--out '{f}' exists and is not a directory"),
    (["reduce", "rods5", "--order", "2", "--out", "{f}/sub"], "is a file, not a directory"),
    (["simulate", "rods5", "--t-final", "1", "--out", "{f}"], "exists and is not a directory"),
    (["reduce", "rods5", "--tol", "-1", "--out", "{d}"], "--tol must be a positive number, got -1.0"),
    (["reduce", "rods5", "--order", "2", "--dt", "0", "--out", "{d}"], "--dt must be a positive"),
    (["reduce", "rods5", "--order", "2", "--method", "pod", "--out", "{d}"],
     "--method is for hub-frame models"),
    (["reduce", "rods5", "--order", "2", "--set", "rodsmass", "--out", "{d}"],
     "--set expects KEY=VALUE, got 'rodsmass'"),
    (["reduce", "rods5", "--order", "0", "--out", "{d}"], "order must be between 1 and 10"),
    (["design", "nonexist", "--out", "{d}"], "controller file 'nonexist' does not exist"),
    (["run", "--t-held-out", "-1", "--out", "{d}"], "--t-held-out must be a positive"),
])
def test_cli_refuses_before_work_and_leaves_nothing(tmp_path, capsys, args, message):
    """Every refusal: status 2, one 'sailctrl CMD: error:' line naming the option and value,
    checked before any run, and no --out directory left behind."""
    f, d = tmp_path / "afile", tmp_path / "new" / "out"
    f.write_text("x")
    args = [a.format(f=f, d=d) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"sailctrl {args[0]}: error:" in err and message.format(f=f) in err, err
    assert not (tmp_path / "new").exists()


def test_python_m_sailctrl_help():
    out = subprocess.run([sys.executable, "-m", "sailctrl", "--help"], capture_output=True,
                         text=True, check=True).stdout
    for cmd in ("reduce", "simulate", "export"):
        assert cmd in out


def test_export_command_compiles(tmp_path, capsys):
    """`sailctrl export` writes C that gcc compiles and that reproduces the Python model."""
    rom_dir = tmp_path / "rom"
    assert main(["reduce", "rods5", "--order", "2", "--out", str(rom_dir), "--quiet"]) == 0
    assert main(["export", str(rom_dir), "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "max |C - Python|" in out
    err = float(out.rsplit("=", 1)[1])
    assert err <= 1e-12
    assert (tmp_path / "c" / "manifest.json").is_file()


def test_oscillation_mismatch_separates_amplitude_and_phase():
    # reference A sin(w t) over whole periods; the output 0.8 A sin(w' t), 0.2 % slow:
    # its n-th upward crossing is 2 pi n (1/w' - 1/w) late, its envelope 0.8 of the reference's
    w = 2 * np.pi / 75.0
    w1 = w * (1 - 2e-3)
    t = np.arange(0.0, 75.0 * 24 + 1e-9, 0.05)
    ref, y = 3.0 * np.sin(w * t), 2.4 * np.sin(w1 * t)
    out = oscillation_mismatch(t, y, ref, window=150.0, t_start=10.0)
    n = np.arange(1, len(out["lag"]) + 1)
    assert len(out["lag"]) >= 22
    assert np.allclose(out["crossing_t"], 75.0 * n, atol=0.05)   # the mean over t >= 10 s
    assert np.allclose(out["lag"], 2 * np.pi * n * (1 / w1 - 1 / w), atol=0.01)
    assert np.allclose(out["ptp_ref"], 6.0, rtol=1e-4)
    assert np.allclose(out["ptp"], 4.8, rtol=1e-3)
    assert np.allclose(out["window_start"], 150.0 * np.arange(12))
    # the mean frequencies: y's is w1, 0.2 % below the reference's; the reference's period 75 s
    assert out["period_ref"] == pytest.approx(75.0, rel=1e-6)
    assert out["frequency_error"] == pytest.approx(-2e-3, abs=1e-6)
    with pytest.raises(ShapeError, match="one length"):
        oscillation_mismatch(t, y[:-1], ref, window=150.0)
    with pytest.raises(ShapeError, match="increasing"):
        oscillation_mismatch(t[::-1], y, ref, window=150.0)
    for bad in (-1.0, "200", float("nan")):
        with pytest.raises(ParameterError, match="window"):
            oscillation_mismatch(t, y, ref, window=bad)
    with pytest.raises(ParameterError, match="t_start"):
        oscillation_mismatch(t, y, ref, window=150.0, t_start=1e4)
    # sparse samples: a window between two of them is NaN, not an error
    gap = oscillation_mismatch(np.array([0.0, 1.0, 5.0]), np.zeros(3), np.ones(3), window=1.0)
    assert np.isnan(gap["ptp"][2]) and gap["ptp"][0] == 0.0


def test_nrmse_horizon_is_where_a_growing_error_reaches_the_tolerance():
    """A ramp error ``eps t`` on a unit sinusoid (range 2 from the first trough on): the
    NRMSE over the first ``n`` samples ``t_j = j h`` is ``eps h sqrt((n - 1)(2n - 1) / 6) / 2``
    (the mean of ``t_j^2`` in closed form), so the horizon is the first sample where that
    passes ``tol`` -- about ``2 sqrt(3) tol / eps``.  A second, exact column changes nothing;
    no error never leaves; ``t_min`` skips the early samples; bad input is named."""
    from sailctrl.errors import ParameterError, ShapeError
    from sailctrl.pipeline import nrmse_horizon
    h, eps, tol = 0.5, 1e-4, 0.02
    t = np.arange(0.0, 2000.0 + h / 2, h)
    ref = np.column_stack([np.sin(t), np.cos(0.3 * t)])
    y = ref.copy()
    y[:, 0] += eps * t
    n = np.arange(1, len(t) + 1)
    e = eps * h * np.sqrt((n - 1) * (2 * n - 1) / 6) / 2
    expect = t[np.nonzero((e > tol) & (t >= 3 * np.pi / 2))[0][0]]
    assert expect == pytest.approx(2 * np.sqrt(3) * tol / eps, rel=2e-3)
    assert nrmse_horizon(t, y, ref, tol=tol) == expect
    assert nrmse_horizon(t, y[:, 0], ref[:, 0], tol=tol) == expect
    assert nrmse_horizon(t, ref, ref) == np.inf
    assert nrmse_horizon(t, y, ref, tol=0.5) == np.inf
    # before its first trough the sinusoid's range is below 2: the early samples fail a tiny
    # tolerance at once; t_min = 100 s judges from there
    assert nrmse_horizon(t, y, ref, tol=1e-6) == h
    assert nrmse_horizon(t, y, ref, tol=1e-6, t_min=100.0) == 100.0
    with pytest.raises(ShapeError, match="same shape|one shape"):
        nrmse_horizon(t, y, ref[:, :1])
    with pytest.raises(ShapeError, match="increasing"):
        nrmse_horizon(t[::-1], y, ref)
    with pytest.raises(ParameterError, match="tol must be a positive number, got -0.1"):
        nrmse_horizon(t, y, ref, tol=-0.1)
    with pytest.raises(ParameterError, match="tol"):
        nrmse_horizon(t, y, ref, tol="2%")
    for bad in (None, True, float("nan")):
        with pytest.raises(ParameterError, match="tol must be a positive number"):
            nrmse_horizon(t, y, ref, tol=bad)
    with pytest.raises(ParameterError, match="t_min must be a finite number, got nan"):
        nrmse_horizon(t, y, ref, t_min=float("nan"))
    # an output that goes NaN (a diverged model) leaves the tolerance there
    yn = ref.copy()
    yn[t >= 150.0, 1] = np.nan
    assert nrmse_horizon(t, yn, ref) == 150.0


def test_frequency_error_is_the_phase_drift_of_a_long_nrmse():
    """A 47 s oscillation over 2000 s (1 s samples, issue 5's held-out runs): the frequency
    error ``e`` is recovered to 1e-6, and the NRMSE of the two runs is the phase drift's
    ``phi / (2 sqrt 6)``, ``phi = 2 pi e t_final / P`` (analytic: the error ``A phi(t)
    cos(w t)`` with ``phi`` growing linearly has RMS ``A phi / sqrt 6`` over the range
    ``2 A``), to 2 % of itself; fewer than three crossings give NaN."""
    P = 47.0
    w = 2 * np.pi / P
    t = np.arange(0.0, 2000.0 + 1e-9, 1.0)
    for e in (1e-4, 3.7e-4, -1e-3):
        ref, y = 0.01 * np.sin(w * t), 0.01 * np.sin(w * (1 + e) * t)
        out = oscillation_mismatch(t, y, ref, window=500.0)
        assert out["frequency_error"] == pytest.approx(e, abs=1e-6)
        assert out["period_ref"] == pytest.approx(P, rel=1e-5)
        phi = 2 * np.pi * abs(e) * 2000.0 / P
        assert nrmse(y, ref) == pytest.approx(phi / (2 * np.sqrt(6)), rel=0.02)
    short = oscillation_mismatch(t[:80], y[:80], ref[:80], window=50.0)
    assert np.isnan(short["frequency_error"]) and np.isnan(short["period_ref"])


def test_overrides_are_recorded_through_reduce_and_export(tmp_path):
    """A model built with --set is not the file's model: the saved ROM and the export's
    manifest name the overrides beside the file."""
    rom_dir = tmp_path / "rom"
    assert main(["reduce", "rods5", "--order", "2", "--set", "rods.mass=2.0", "--out",
                 str(rom_dir), "--quiet"]) == 0
    rom = sailctrl.load_rom(rom_dir)
    assert rom.meta["model_overrides"] == rom.model_overrides == {"rods.mass": 2.0}
    assert main(["export", str(rom_dir), "--out", str(tmp_path / "c"), "--no-check"]) == 0
    man = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert man["model_file"].endswith("rods5.toml")
    assert man["model_overrides"] == {"rods.mass": 2.0}


def test_reduce_into_an_export_directory_removes_the_stale_export(tmp_path):
    """A new model saved where a C export of another one lies: the old C, binaries and
    manifest go (with a warning), so the directory holds one consistent model; re-exporting
    the same model keeps its files."""
    d = tmp_path / "x"
    assert main(["reduce", "rods5", "--order", "2", "--out", str(d), "--quiet"]) == 0
    assert main(["export", str(d), "--out", str(d)]) == 0
    assert (d / "manifest.json").is_file() and (d / "rom_test").is_file()
    with pytest.warns(UserWarning, match="held a C export of another model"):
        assert main(["reduce", "rods5", "--order", "3", "--out", str(d), "--quiet"]) == 0
    for name in ("manifest.json", "rom.c", "rom.h", "main.c", "rom_test", "librom.so"):
        assert not (d / name).exists(), name
    assert sailctrl.load_rom(d).nstates == 3
    assert main(["export", str(d), "--out", str(d)]) == 0      # same model: nothing removed
    assert json.loads((d / "manifest.json").read_text())["signature"]["inputs"]["x"] == 3


@pytest.mark.parametrize("model", ["rods5", "ikaros"])
def test_simulate_command_lists_every_file_it_writes(tmp_path, capsys, model):
    """`sailctrl simulate` names each file it wrote, the sail's report products included."""
    out = tmp_path / "sim"
    assert main(["simulate", model, "--t-final", "2", "--out", str(out), "--quiet"]) == 0
    line = [s for s in capsys.readouterr().out.splitlines() if s.startswith("wrote ")]
    assert len(line) == 1
    listed = sorted(line[0][len("wrote "):].split(", "))
    assert listed == sorted(str(p) for p in out.iterdir())
    if model == "ikaros":
        assert len(listed) == 8 and str(out / "sail_summary.json") in listed
