"""sailctrl: control design for spinning solar sails and gossamer spacecraft.

The public names below are those of the project's interface (api.md).
"""

from .errors import *  # noqa: F401,F403
from .models import load_model
from .systems import SymbolicSystem, as_symbolic

__version__ = "0.1.0"

__all__ = ["load_model", "SymbolicSystem", "as_symbolic", "__version__"]
