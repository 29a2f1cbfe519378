"""Cases an outside audit of api.md's names met (session 27), each against a truth:
discrete-time systems, untraceable stiff systems, coarse gramian steps, noisy ranks,
unstable systems, bad argument types."""
import math
import warnings

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla

import sailctrl
from sailctrl.errors import (GramianQuadratureWarning, OrderError, ParameterError, ShapeError,
                             UnstableSystemWarning)


def _fast_decay_numeric(lam=-40.0):
    # float(): CasADi cannot trace it, so sailctrl calls it from numpy (and its impulse is
    # a pulse of one quadrature step)
    return ct.nlsys(lambda t, x, u, p: [lam * float(x[0]) + float(u[0])],
                    lambda t, x, u, p: [float(x[0])], states=1, inputs=1, outputs=1)


# -- discrete-time systems: x[k+1] = f(x[k], u[k]) ---------------------------------------
def test_simulate_steps_a_discrete_time_system():
    ss = ct.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=0.1)
    res = sailctrl.simulate(ss, 0.3, x0=[1.0])
    assert np.allclose(res.t, [0, 0.1, 0.2, 0.3]) and np.allclose(res.x[:, 0], 0.5 ** np.arange(4))
    assert res.info["method"] == "discrete"
    nl = ct.nlsys(lambda t, x, u, p: 0.5 * x + u, lambda t, x, u, p: x, states=1, inputs=1,
                  outputs=1, dt=0.1)
    # feedback u = -0.25 y: x[k+1] = 0.25 x[k]
    res = sailctrl.simulate(nl, 0.4, x0=[1.0], u=lambda t, y: -0.25 * y)
    assert np.allclose(res.x[:, 0], 0.25 ** np.arange(5), rtol=0, atol=1e-15)
    assert np.allclose(res.u[:4, 0], -0.25 * res.x[:4, 0])
    # an unspecified step (dt=True) takes the one asked for
    free = ct.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=True)
    assert np.allclose(sailctrl.simulate(free, 3.0, dt=1.0, x0=[2.0]).x[:, 0], [2, 1, 0.5, 0.25])
    with pytest.raises(ParameterError, match="dt: a discrete-time system steps at its own dt"):
        sailctrl.simulate(ss, 1.0, dt=0.05, x0=[1.0])
    with pytest.raises(ParameterError, match="whole number of the discrete-time"):
        sailctrl.simulate(ss, 0.25, x0=[1.0])


def test_continuous_time_operations_refuse_discrete_systems_alike():
    ss = ct.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=0.1)
    for call in (lambda: sailctrl.empirical_gramians(ss, t_final=1.0, dt=0.1, progress=False),
                 lambda: sailctrl.balanced_truncation(ss, order=1, t_final=1.0, dt=0.1)):
        with pytest.raises(ParameterError, match="continuous-time"):
            call()


# -- numeric systems: substeps from their rates -------------------------------------------
def test_simulate_numeric_stiff_system_chooses_substeps():
    # x' = -40 x at dt = 0.05 (dt |lam| = 2): one RK4 step per sample gave 0.333 for e^-2
    res = sailctrl.simulate(_fast_decay_numeric(), 0.5, dt=0.05, x0=[1.0])
    assert res.info["substeps"] > 1 and res.status == 0
    assert np.allclose(res.x[:, 0], np.exp(-40.0 * res.t), rtol=0, atol=2e-5)


def test_feedback_that_returns_nan_is_named():
    sys_ = ct.ss([[0.0, 1.0], [-1.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])
    with pytest.raises(ShapeError, match=r"u\(t, y\) must return 1 finite values"):
        sailctrl.simulate(sys_, 1.0, dt=0.1, x0=[1.0, 0.0], u=lambda t, y: [np.nan])


def test_simulate_refuses_a_result_larger_than_memory():
    sys_ = ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(ParameterError, match="GiB for the result"):
        sailctrl.simulate(sys_, 1e9, dt=1e-9)


# -- gramians: the quadrature follows the system's rates ----------------------------------
@pytest.mark.parametrize("numeric", [False, True])
def test_gramians_of_a_fast_decay_at_a_coarse_step_are_lyapunovs(numeric):
    # x' = -40 x + u, y = x: Wc = Wo = 1 / 80.  On the 0.05 s sample grid alone the
    # trapezoid rule gave 0.0259 (twice); the quadrature grid is refined to dt rho <= 0.1
    sys_ = _fast_decay_numeric() if numeric else ct.ss([[-40.0]], [[1.0]], [[1.0]], [[0.0]])
    g = sailctrl.empirical_gramians(sys_, t_final=2.0, dt=0.05,
                                    executor="serial", progress=False)
    assert g.options["quadrature_dt"] <= 0.1 / 40.0 + 1e-15
    assert g.wc[0, 0] == pytest.approx(1 / 80, rel=5e-3)
    assert g.wo[0, 0] == pytest.approx(1 / 80, rel=5e-3)


def test_gramians_warn_when_the_refined_quadrature_would_not_fit(monkeypatch):
    import sailctrl.gramians as G
    monkeypatch.setattr(G, "QUADRATURE_MAX_VALUES", 400)
    sys_ = ct.ss([[-40.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.warns(GramianQuadratureWarning, match="coarse for the system's fastest rate"):
        g = sailctrl.empirical_gramians(sys_, t_final=2.0, dt=0.05, executor="serial",
                                        progress=False)
    assert g.options["quadrature_dt"] == pytest.approx(0.05 / 9)


def test_gramians_keep_the_sample_grid_for_slow_systems():
    sys_ = ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])          # dt rho = 0.05
    g = sailctrl.empirical_gramians(sys_, t_final=20.0, dt=0.05, executor="serial",
                                    progress=False)
    assert g.options["quadrature_dt"] == 0.05
    # the trapezoid rule on exp(-2t) sampled at dt: (dt / 2) coth(dt) exactly
    assert g.wc[0, 0] == pytest.approx(0.025 / math.tanh(0.05), rel=1e-6)


@pytest.mark.parametrize("kw, name", [({"t_final": "a"}, "t_final"), ({"dt": None}, "dt"),
                                      ({"magnitudes": "a"}, "magnitudes"),
                                      ({"x_eq": "a"}, "x_eq")])
def test_gramian_arguments_of_the_wrong_type_are_named(kw, name):
    sys_ = ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    args = dict(t_final=1.0, dt=0.1, executor="serial", progress=False)
    args.update(kw)
    with pytest.raises(ParameterError, match=f"^{name} must"):
        sailctrl.empirical_gramians(sys_, **args)
    if name == "x_eq":
        with pytest.raises(ParameterError, match="^x0 must be an array of numbers"):
            sailctrl.simulate(sys_, 1.0, x0="a")


# -- balanced truncation: usable rank, unstable systems -----------------------------------
def test_rank_of_noisy_gramians_is_an_order_that_projects():
    # a non-minimal system: one state uncontrollable, one unobservable; its empirical
    # gramians' third Hankel value is noise (truth 1.9e-8) - the rank stops where the
    # balancing bases stop being biorthogonal, and every order up to it reduces
    rng = np.random.default_rng(9)
    A = np.diag([-1.0, -2.0, -0.7, -3.0])
    A[0, 1] = 0.5
    B = np.array([[1.0], [1.0], [0.0], [0.5]])
    C = np.array([[1.0, 0.3, 1.0, 0.0]])
    T = np.linalg.qr(rng.standard_normal((4, 4)))[0]
    sys_ = ct.ss(T @ A @ T.T, T @ B, C @ T.T, [[0.7]])
    g = sailctrl.empirical_gramians(sys_, t_final=40.0, dt=0.01, executor="serial",
                                    progress=False)
    red = sailctrl.reduction.BalancedTruncationReductor(sys_, gramians=g)
    r = red.rank()
    Wc = sla.solve_continuous_lyapunov(sys_.A, -sys_.B @ sys_.B.T)
    Wo = sla.solve_continuous_lyapunov(sys_.A.T, -sys_.C.T @ sys_.C)
    truth = np.sort(np.sqrt(np.abs(np.linalg.eigvals(Wc @ Wo))))[::-1]
    assert r >= 2
    for k in range(1, r + 1):
        rom = red.reduce(order=k)
        assert rom.nstates == k
    assert rom.hsv[:2] == pytest.approx(truth[:2], rel=1e-3)
    with pytest.raises(OrderError, match=f"choose order <= {r}"):
        red.reduce(order=r + 1)


def test_unstable_linear_system_has_no_error_bound():
    un = ct.ss([[0.5, 0.0], [0.0, -1.0]], [[1.0], [1.0]], [[1.0, 1.0]], [[0.0]])
    with pytest.warns(UnstableSystemWarning, match=r"max Re eig\(A\) = 0.5"):
        rom = sailctrl.balanced_truncation(un, order=1, t_final=20.0, dt=0.1,
                                           executor="serial", progress=False)
    assert rom.error_bound is None and any("unstable" in n for n in rom.notes)
    stable = ct.ss([[-0.5, 0.0], [0.0, -1.0]], [[1.0], [1.0]], [[1.0, 1.0]], [[0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnstableSystemWarning)
        rom = sailctrl.balanced_truncation(stable, order=1, t_final=40.0, dt=0.05,
                                           executor="serial", progress=False)
    assert rom.error_bound == pytest.approx(2 * rom.hsv[1])


# -- python-control's tools on sailctrl's systems: linearize with exact Jacobians --------
def test_control_linearize_uses_the_exact_jacobian(tmp_path):
    # a 1 kg mass on a 100 N / 1 m truss from a fixed node (penalty constraint): its axial
    # frequency sqrt(EA / (L m)) = 10 rad/s, less the penalty's series compliance.  python-control's forward differences
    # (eps = 1e-6) met the penalty stiffness and were 3 % low on gossamer_case2's lowest
    # flexible mode
    f = tmp_path / "spring.toml"
    f.write_text("""kind = "structure"
dim = 2
[nodes]
position = [[0.0, 0.0], [1.0, 0.0]]
mass = [1.0, 1.0]
[[element]]
type = "truss"
nodes = [[0, 1]]
EA = 100.0
[[constraint]]
type = "fixed"
nodes = [0]
stiffness = 1.0e7
[[output]]
name = "x1"
node = 1
quantity = "position"
direction = [1.0, 0.0]
""")
    with pytest.raises(ParameterError, match="has no inputs"):
        ct.linearize(sailctrl.load_model(str(f)), None)
    f.write_text(f.read_text() + """[[input]]
name = "fx1"
node = 1
direction = [1.0, 0.0]
""")
    plant = sailctrl.load_model(str(f))
    lin = ct.linearize(plant, plant.x_eq, 0.0)
    assert isinstance(lin, ct.StateSpace) and lin.nstates == plant.nstates
    w = np.abs(np.linalg.eigvals(lin.A).imag)
    slow = w[(w > 1.0) & (w < 100.0)]
    # the two masses along x: the truss (100 N/m) in series with the penalty (1e7 N/m)
    k, kp = 100.0, 1.0e7
    truth = np.sqrt(np.linalg.eigvalsh(np.array([[k + kp, -k], [-k, k]])))[0]
    assert abs(truth - 10.0) < 1e-3
    assert slow.size == 2 and np.allclose(slow, truth, rtol=1e-9)
    A, B, C, D = plant.linearize_matrices()
    assert np.array_equal(lin.A, A) and np.array_equal(lin.B, B) and np.array_equal(lin.C, C)
    gc = sailctrl.load_model("gossamer_case2", **{"lattice.rod_damping": 0.0})
    assert np.array_equal(ct.linearize(gc, gc.x_eq, [0.0]).A, gc.linearize_matrices()[0])
    named = plant.linearize(copy_names=True, name="lin")
    assert named.name == "lin" and named.output_labels == plant.output_labels


def test_a_controller_files_plant_override_typo_names_plant_overrides(tmp_path):
    from sailctrl.control.design import design_job
    from sailctrl.errors import ModelFileError
    from pathlib import Path
    src = Path(__file__).resolve().parents[1] / "controllers" / "nutation_rate.toml"
    text = src.read_text().replace(
        'nutation_deg = 5.0', 'nutation_deg = 5.0\noverrides = {"spin.rate_rmp" = 1.5}')
    f = tmp_path / "typo.toml"
    f.write_text(text)
    with pytest.raises(ModelFileError, match=r"plant\.overrides = .*rate_rmp.*did you mean"):
        design_job(str(f), str(tmp_path / "out"))
    assert not (tmp_path / "out").exists()


# -- sailctrl simulate: where a run starts ------------------------------------------------
def test_simulate_command_starts_where_asked(tmp_path, capsys):
    import json
    from sailctrl.cli import main
    # membrane10 from the seed's excited state (from x_eq every output is exactly 0)
    assert main(["simulate", "membrane10", "--t-final", "0.2", "--excited", "--quiet",
                 "--out", str(tmp_path / "m")]) == 0
    z = np.load(tmp_path / "m" / "simulation.npz")
    plant = sailctrl.load_model("membrane10")
    x0 = plant.meta["x0_excited"]
    assert np.allclose(z["x"][0], x0) and np.abs(z["y"]).max() > 0.1
    # energy without damping: the excited membrane's, kept
    E = [plant.energy(x) for x in z["x"]]
    assert np.ptp(E) <= 1e-6 * abs(E[0])
    # the rigid craft with a 5 deg nutation: its first output says so
    assert main(["simulate", "rigid_sail", "--t-final", "2", "--nutation-deg", "5", "--quiet",
                 "--out", str(tmp_path / "r")]) == 0
    z = np.load(tmp_path / "r" / "simulation.npz")
    nut = z["y"][0, list(z["output_labels"]).index("nutation")]
    assert np.degrees(nut) == pytest.approx(5.0, abs=1e-9)
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["start"]["nutation_deg"] == 5.0
    # a constant torque on rods5, recorded in the summary and held in the run
    assert main(["simulate", "rods5", "--t-final", "1", "--u", "0.5", "--quiet",
                 "--out", str(tmp_path / "u")]) == 0
    assert json.loads((tmp_path / "u" / "summary.json").read_text())["start"]["u"] == [0.5]
    assert np.all(np.load(tmp_path / "u" / "simulation.npz")["u"] == 0.5)
    capsys.readouterr()
    for argv, msg in ((["--u", "1,2"], "--u must give 1 finite values"),
                      (["--u", "a"], "--u must be numbers"),
                      (["--excited"], "has no excited state"),
                      (["--nutation-deg", "-1"], "--nutation-deg must be")):
        assert main(["simulate", "rods5", "--t-final", "1", "--out",
                     str(tmp_path / "bad")] + argv) == 2
        assert msg in capsys.readouterr().err
        assert not (tmp_path / "bad").exists()


# -- from the review of the above (session 27) --------------------------------------------
def test_reduced_model_linearizes_about_its_own_equilibrium():
    # x1' = -x1^3 + u about x = (1, 0), u = 1: A = -3 there (a full-order Galerkin model
    # took z = x_eq, the full offset, and gave -12)
    full = ct.nlsys(lambda t, x, u, p: np.array([-x[0] ** 3 + u[0], -x[1]]),
                    lambda t, x, u, p: x, states=2, inputs=1, outputs=2)
    rom = sailctrl.galerkin_projection(full, np.eye(2), x_eq=[1.0, 0.0], u_eq=[1.0])
    assert rom.linearize().A[0, 0] == pytest.approx(-3.0, rel=1e-12)
    small = sailctrl.galerkin_projection(full, np.eye(2)[:, :1], x_eq=[1.0, 0.0], u_eq=[1.0])
    assert small.linearize().A.shape == (1, 1)
    assert small.linearize().A[0, 0] == pytest.approx(-3.0, rel=1e-12)
    # python-control's argument forms: a list of an array and a scalar, joined (z = 0 is
    # x = x_eq; z = (1, 0) is x = (2, 0), where A = -12)
    assert ct.linearize(rom, [np.array([0.0]), 0.0], 1.0).A[0, 0] == pytest.approx(-3.0)
    assert ct.linearize(rom, [np.array([1.0]), 0.0], 1.0).A[0, 0] == pytest.approx(-12.0)


def test_numeric_system_with_a_kink_or_huge_rates_keeps_a_sane_substep_count():
    from sailctrl.integrate_batch import NUMERIC_MAX_SUBSTEPS, spectral_radius

    def friction(t, x, u, p):          # Coulomb friction at rest: a kink at v = 0
        q, v = x
        fr = 0.5 * (1.0 if v > 0 else (-1.0 if v < 0 else 0.0))
        return [v, -q - fr + u[0]]
    kink = ct.nlsys(friction, lambda t, x, u, p: x[:1], states=2, inputs=1, outputs=1)
    assert spectral_radius(kink, [1.0, 0.0], [0.0]) is None      # not 1e7 from the kink
    assert sailctrl.simulate(kink, 0.05, dt=0.01, x0=[1.0, 0.0]).info["substeps"] == 1
    stiff = ct.nlsys(lambda t, x, u, p: [-1e7 * float(x[0]) + float(u[0])],
                     lambda t, x, u, p: [float(x[0])], states=1, inputs=1, outputs=1)
    # 4e5 wanted; at the cap (h rho = 100) RK4 diverges, and the run says so
    with pytest.warns(RuntimeWarning, match="substeps per sample"), np.errstate(all="ignore"):
        res = sailctrl.simulate(stiff, 0.01, dt=0.01, x0=[1.0])
    assert res.info["substeps"] == NUMERIC_MAX_SUBSTEPS
    assert res.status == -1 and "pass substeps=N" in res.message


def test_a_free_structures_rigid_modes_are_not_unstable():
    # a free-free spring-mass chain: a double eigenvalue at 0 computed ~1e-8 rho off the axis
    k, c, N = 1e4, 1.0, 4
    K = np.zeros((N, N))
    for i in range(N - 1):
        K[i:i + 2, i:i + 2] += k * np.array([[1, -1], [-1, 1]])
    A = np.block([[np.zeros((N, N)), np.eye(N)], [-K, -c / k * K]])
    B = np.zeros((2 * N, 1))
    B[N] = 1.0
    C = np.zeros((1, 2 * N))
    C[0, 0] = 1.0
    sys_ = ct.ss(A, B, C, 0)
    assert np.max(np.linalg.eigvals(A).real) > 1e-9 * np.max(np.abs(np.linalg.eigvals(A)))
    M = np.random.default_rng(0).standard_normal((2 * N, 2 * N))
    red = sailctrl.reduction.BalancedTruncationReductor(sys_, gramians=(M @ M.T, M.T @ M))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnstableSystemWarning)
        rom = red.reduce(order=2)
    assert rom.error_bound is not None


def test_discrete_systems_take_no_integrator_and_are_refused_alike():
    ss = ct.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=0.1)
    with pytest.raises(ParameterError, match="stepped by its own map"):
        sailctrl.simulate(ss, 0.3, x0=[1.0], substeps=4)
    nl = ct.nlsys(lambda t, x, u, p: 0.5 * x + u, lambda t, x, u, p: x, states=1, inputs=1,
                  outputs=1, dt=0.1)
    for sys_ in (ss, nl):
        with pytest.raises(ParameterError, match="continuous-time"):
            sailctrl.reduction.BalancedTruncationReductor(sys_, t_final=1.0, dt=0.1)


def test_a_controller_files_plant_model_typo_names_plant_model(tmp_path):
    from pathlib import Path
    from sailctrl.control.design import design_job
    from sailctrl.errors import ModelFileError
    src = Path(__file__).resolve().parents[1] / "controllers" / "nutation_rate.toml"
    text = src.read_text().replace('model = "rigid_sail"', 'model = "rigid_sial"').replace(
        'nutation_deg = 5.0', 'nutation_deg = 5.0\noverrides = {"spin.rate_rpm" = 1.5}')
    f = tmp_path / "typo.toml"
    f.write_text(text)
    with pytest.raises(ModelFileError, match=r"plant\.model = 'rigid_sial': model 'rigid_sial'"):
        design_job(str(f), str(tmp_path / "out"))


# -- a prestressed structure's x_eq is an equilibrium to round-off -------------------------
LATTICE = """kind = "structure"
dim = 2
name = "lattice"
[nodes]
position = [[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [1.5, 0.0], [2.0, 0.0], [0.0, 0.3], [0.5, 0.3], [1.0, 0.3], [1.5, 0.3], [2.0, 0.3]]
mass = 0.05
[[element]]
type = "truss"
name = "bars"
nodes = [[0, 1], [5, 6], [0, 6], [1, 2], [6, 7], [1, 7], [2, 3], [7, 8], [2, 8], [3, 4], [8, 9], [3, 9], [1, 6], [2, 7], [3, 8], [4, 9]]
EA = 2000.0
damping = 0.8
[[element]]
type = "cable"
name = "diag"
nodes = [[1, 5], [2, 6], [3, 7], [4, 8]]
EA = 500.0
damping = 0.3
rest_length = 0.5772642375896847
[[constraint]]
type = "fixed"
nodes = [0, 5]
[[input]]
name = "fy_tip"
node = 9
direction = [0.0, 1.0]
[[input]]
name = "fx_mid"
node = 2
direction = [1.0, 0.0]
[[output]]
name = "dy_tip"
node = 4
quantity = "displacement"
direction = [0.0, 1.0]
[[output]]
name = "vx_mid"
node = 7
quantity = "velocity"
direction = [1.0, 0.0]
"""


def test_prestressed_lattice_rests_at_its_x_eq(tmp_path):
    # cables 1 % short of their diagonals (about 5 N of tension): the static equilibrium's
    # tolerance, scaled by the penalty springs (1e3 x the stiffest element) times the size,
    # let Newton stop at 6.7e-4 N, and the structure drifted from its x_eq without input
    f = tmp_path / "lattice.toml"
    f.write_text(LATTICE)
    plant = sailctrl.load_model(str(f))
    s = plant.structure
    q = plant.x_eq[:s.ndof]
    cable = [g for g in s.groups if getattr(g, "name", "") == "cable"][0]
    tension = np.abs(cable.axial_force(q))
    assert tension.min() > 1.0                          # prestressed
    assert np.abs(s.internal_force(q)).max() < 1e-9 * tension.max()
    assert np.abs(plant.dynamics(0.0, plant.x_eq, [0.0, 0.0])).max() < 1e-8
    with warnings.catch_warnings():
        warnings.simplefilter("error")                  # "x_eq, u_eq is not an equilibrium"
        sailctrl.empirical_gramians(plant, t_final=0.01, dt=1e-3, magnitudes=[1e-3],
                                    which="wc", executor="serial", progress=False)


def test_reduce_command_prints_every_outputs_impulse_error(tmp_path, capsys):
    import json
    from sailctrl.cli import main
    f = tmp_path / "lattice.toml"
    f.write_text(LATTICE + """[reduction]
t_final = 0.05
dt = 1.0e-3
magnitudes = [1.0e-3]
order = 5
[impulse]
magnitude = 1.0e-3
t_end = 0.05
""")
    assert main(["reduce", str(f), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    out = capsys.readouterr().out
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["output_labels"] == ["dy_tip", "vx_mid"]
    (label, errs), = s["impulse_nrmse"].items()
    assert f"dy_tip {100 * errs[0]:.2f} %, vx_mid {100 * errs[1]:.2f} %" in out
    assert "impulse_response.npz" in out


def test_a_node_at_a_rigid_bodys_centre_is_bound_to_it(tmp_path):
    # a node where the body's generated centre node stands is pinned to it (a zero-length
    # link has no direction; before, "use a pin", and a pin cannot name the generated node)
    f = tmp_path / "hub_arm.toml"
    f.write_text("""kind = "structure"
dim = 3
[nodes]
position = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
mass = [0.5, 0.2]
[[element]]
type = "truss"
nodes = [[0, 1]]
EA = 1.0e3
[[rigid]]
name = "hub"
centre = [0.0, 0.0, 0.0]
mass = 10.0
inertia = [[3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, 4.0]]
nodes = [0]
[[input]]
name = "tz"
rigid = "hub"
axis = [0.0, 0.0, 1.0]
[[output]]
name = "x1"
node = 1
quantity = "position"
direction = [1.0, 0.0, 0.0]
""")
    plant = sailctrl.load_model(str(f))
    tau, T = 0.2, 2.0
    res = sailctrl.simulate(plant, T, dt=0.01, u=[tau])
    assert res.status == 0
    # free structure under a pure torque: H_z = tau t, the centre stays put
    Hz = np.array([plant.angular_momentum(x)[2] for x in res.x])
    assert np.allclose(Hz, tau * res.t, rtol=0, atol=1e-9)
    P = plant.positions(res.x[-1])
    assert np.abs(P[0]).max() < 1e-6
    # the hub turns by tau t^2 / (2 J_z) (J_z = 4 kg m2; node 0's 0.5 kg sits on the axis);
    # the bar is pin-jointed at the centre (a truss has no bending), so the arm stays
    P0 = plant.positions(res.x[0])
    r0, r1 = P0[3] - P0[2], P[3] - P[2]          # a generated cluster node about the centre
    turn = np.arctan2(r0[0] * r1[1] - r0[1] * r1[0], r0[:2] @ r1[:2])
    assert turn == pytest.approx(tau * T ** 2 / (2 * 4.0), rel=1e-3)
    assert np.allclose(P[1], [1.0, 0.0, 0.0], atol=1e-9)
