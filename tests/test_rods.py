"""The seed's five-rod chain.  Truths: the upright equilibrium, the energy balance, the seed's
290 s time constant, the exact impulse of a mechanical system."""

import numpy as np
import pytest

import sailctrl
from sailctrl import ModelFileError
from sailctrl.gramians import _impulse_state


def test_equilibrium_is_upright(rods5):
    assert rods5.nstates == 10 and rods5.ninputs == 1 and rods5.noutputs == 1
    assert np.max(np.abs(rods5.dynamics(0.0, np.zeros(10), [0.0]))) == 0.0
    assert rods5.output(0.0, np.zeros(10), [0.0])[0] == 0.0


def test_slowest_mode_time_constant(rods5):
    """The seed: the slowest mode decays with a time constant of about 290 s."""
    A = rods5.linearize_matrices()[0]
    ev = np.linalg.eigvals(A)
    assert np.all(ev.real < 0)
    tau = -1.0 / np.max(ev.real)
    assert 270 < tau < 310


def test_energy_never_increases_and_balances_dissipation(rods5):
    """dE/dt = -c |joint rates|^2 without input: energy is non-increasing and the
    integrated dissipation equals the energy lost (to the integration accuracy)."""
    x0 = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.0, -0.3, 0.1, 0.4])
    res = sailctrl.simulate(rods5, 60.0, dt=0.01, x0=x0)
    E = rods5.energy(res.x)
    assert np.max(np.diff(E)) <= 1e-12 * E[0]
    D = np.linalg.inv(np.tril(np.ones((5, 5))))
    djoint = res.x[:, 5:] @ D.T
    power = 0.5 * np.sum(djoint**2, axis=1)          # c = 0.5
    lost = np.sum(0.5 * (power[1:] + power[:-1])) * 0.01
    assert abs((E[0] - E[-1]) - lost) <= 1e-4 * (E[0] - E[-1])


def test_torque_work_balances_energy(rods5):
    """With a constant torque tau at the ground pin: E(T) - E(0) = int (tau dtheta1 - dissipation)."""
    res = sailctrl.simulate(rods5, 20.0, dt=0.005, u=[0.2])
    E = rods5.energy(res.x)
    D = np.linalg.inv(np.tril(np.ones((5, 5))))
    djoint = res.x[:, 5:] @ D.T
    power = 0.2 * res.x[:, 5] - 0.5 * np.sum(djoint**2, axis=1)
    work = np.sum(0.5 * (power[1:] + power[:-1])) * 0.005
    assert abs((E[-1] - E[0]) - work) <= 1e-4 * abs(E[-1] - E[0])


def test_exact_impulse_is_a_velocity_jump(rods5):
    """Truth: an impulse c at the pin changes the rates by M(q)^-1 e1 c, not the angles."""
    g = rods5.linearize_matrices()[1]           # B = [0; M^-1 e1] at q = 0
    x = _impulse_state(rods5, rods5, np.zeros(10), np.array([0.4]))
    np.testing.assert_allclose(x, 0.4 * g[:, 0], rtol=1e-12, atol=1e-14)


def test_relative_coordinates_are_the_same_physics():
    """Both coordinate sets give the same tip motion (same Lagrangian)."""
    a = sailctrl.load_model("rods5")
    r = sailctrl.load_model("rods5", **{"rods.coordinates": "relative"})
    th = np.array([0.2, 0.1, -0.1, 0.3, 0.0])
    dth = np.array([0.1, 0.0, 0.2, -0.1, 0.1])
    D = np.linalg.inv(np.tril(np.ones((5, 5))))
    ya = sailctrl.simulate(a, 10.0, dt=0.01, x0=np.r_[th, dth]).y
    yr = sailctrl.simulate(r, 10.0, dt=0.01, x0=np.r_[D @ th, D @ dth]).y
    np.testing.assert_allclose(ya, yr, atol=1e-10)


def test_model_file_errors_name_the_key(tmp_path):
    src = (sailctrl.models.MODELS_DIR / "rods5.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(src.replace("mass = 1.0", "mas = 1.0"))
    with pytest.raises(ModelFileError, match=r"unknown key 'rods.mas'.*did you mean 'mass'"):
        sailctrl.load_model(bad)
    bad.write_text(src.replace("mass = 1.0", "mass = -1.0"))
    with pytest.raises(ModelFileError, match=r"rods.mass: must be > 0, got -1.0"):
        sailctrl.load_model(bad)
    bad.write_text(src.replace("count = 5", "count = 'five'"))
    with pytest.raises(ModelFileError, match=r"rods.count: expected int"):
        sailctrl.load_model(bad)
    with pytest.raises(ModelFileError, match=r"unknown key 'rods.springs'"):
        sailctrl.load_model("rods5", **{"rods.springs": 2.0})
    with pytest.raises(ModelFileError, match="built-in"):
        sailctrl.load_model("rods6")
    assert bad.read_text().count("count = 'five'") == 1    # the file is left as it was


def test_closed_form_equations_equal_the_lagrangian_derivation():
    """The written-out absolute-angle equations (used by rods5) are CasADi's Lagrangian ones."""
    import casadi as ca
    from sailctrl.plants.rods import rod_chain_expressions
    fa, fb = (ca.Function("f", [e[0], e[1]], [e[2], e[3], e[4]]) for e in (
        rod_chain_expressions(5, 1.0, 1.0, 3.0, 0.5, "absolute", closed_form=cf)
        for cf in (True, False)))
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, u = rng.standard_normal(10), rng.standard_normal()
        for a, b in zip(fa(x, u), fb(x, u)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-12)


def test_an_input_sequence_equals_the_same_inputs_as_feedback(rods5):
    """``simulate(u=(N, m) array)``: the input held over each sample, in one batch run; the
    same trajectory as the callable that returns those inputs (exact: the same steps), and a
    sequence of the wrong length is refused with both shapes named."""
    n = 40
    rng = np.random.default_rng(1)
    seq = 0.1 * rng.standard_normal((n, rods5.ninputs))
    a = sailctrl.simulate(rods5, n * 0.05, dt=0.05, u=seq)
    b = sailctrl.simulate(rods5, n * 0.05, dt=0.05,
                          u=lambda t, y: seq[min(int(round(t / 0.05)), n - 1)])
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a.u[:-1], seq)
    with pytest.raises(sailctrl.errors.ShapeError, match=r"\(40, 1\).*\(39, 1\)"):
        sailctrl.simulate(rods5, n * 0.05, dt=0.05, u=seq[:-1])
    # a constant input given as one row is still a constant input
    c1 = sailctrl.simulate(rods5, n * 0.05, dt=0.05, u=[[0.1]])
    c0 = sailctrl.simulate(rods5, n * 0.05, dt=0.05, u=[0.1])
    np.testing.assert_array_equal(c1.x, c0.x)
