"""The finite-element engine of sailctrl.

Vectorized element families written once for numpy and CasADi
(:mod:`~sailctrl.fem.backend`): :class:`TrussGroup` (trusses, cables, rigid
links), :class:`MembraneGroup` (CST plane-stress St Venant-Kirchhoff with
the tension-field wrinkle/slack model), :class:`PenaltySprings` (fixed
nodes, pins), rigid bodies as rigid clusters (:mod:`~sailctrl.fem.rigid`);
the :class:`Structure` that assembles them, the :class:`FEPlant` that makes
a structure a CasADi-symbolic python-control system, and the structure
files (``kind = "structure"``, plus the generators ``"gossamer"`` and
``"membrane_grid"``).
"""

from .base import ElementGroup
from .files import SCHEMA, build, check_spec, structure_from_spec
from .generators import (GOSSAMER_SCHEMA, MEMBRANE_SCHEMA, build_gossamer,
                         build_membrane_grid)
from .membrane import MembraneCST, MembraneGroup
from .plant import FEPlant
from .rigid import RigidBody, rigid_cluster
from .springs import PenaltySprings
from .structure import Assembler, InputSpec, OutputSpec, Structure
from .truss import Cable, Truss, TrussGroup

__all__ = ["ElementGroup", "TrussGroup", "Truss", "Cable", "MembraneGroup", "MembraneCST",
           "PenaltySprings", "RigidBody", "rigid_cluster", "Structure", "InputSpec",
           "OutputSpec", "Assembler", "FEPlant", "structure_from_spec", "check_spec", "build",
           "SCHEMA"]


def _register():
    from ..models import register_kind
    register_kind("structure", SCHEMA, build)
    register_kind("gossamer", GOSSAMER_SCHEMA, build_gossamer)
    register_kind("membrane_grid", MEMBRANE_SCHEMA, build_membrane_grid)


_register()
