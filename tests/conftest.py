import numpy as np
import pytest


def random_stable(n, m, p, seed, margin=0.5):
    """A random stable linear system (A, B, C) with spectral abscissa -margin."""
    import control as ct
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + margin) * np.eye(n)
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    return ct.ss(A, B, C, np.zeros((p, m)))


@pytest.fixture(scope="session")
def rods5():
    import sailctrl
    return sailctrl.load_model("rods5")


def center_tethers(structure):
    """The sail's cable group and the indices of its center (hub-film) tethers in it."""
    cab = structure.group("cable")
    return cab, np.array([i for i, lab in enumerate(cab.labels)
                          if lab.startswith("center_tether")], dtype=int)
