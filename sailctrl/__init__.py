"""sailctrl: control design for spinning solar sails and gossamer spacecraft.

The public names below are those of the project's interface (api.md).
"""

from .errors import *  # noqa: F401,F403
from .models import load_model
from .systems import SymbolicSystem, as_symbolic, is_symbolic
from .gramians import Gramians, empirical_gramians, SerialExecutor
from .integrate_batch import CasadiRK, CasadiRK4, NumpyRK4, PlantIntegrator
from .simulation import SimulationResult, simulate
from .reduction import balanced_truncation, pod, ReducedModel, galerkin_projection
from .export.files import load_rom

__version__ = "0.1.0"

__all__ = ["load_model", "SymbolicSystem", "as_symbolic", "is_symbolic", "__version__",
           "Gramians", "empirical_gramians", "SerialExecutor", "CasadiRK", "CasadiRK4", "NumpyRK4",
           "PlantIntegrator", "SimulationResult", "simulate",
           "balanced_truncation", "pod", "ReducedModel", "galerkin_projection", "load_rom"]
