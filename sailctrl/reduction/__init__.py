"""Model reduction: balanced truncation, POD, Petrov-Galerkin projection.

Data flow: plant -> gramians (or snapshots) -> bases ``V``, ``W`` ->
:class:`ReducedModel` (the projected CasADi system) -> save / C export.

>>> import numpy as np, control as ct, sailctrl
>>> sys = ct.ss(np.diag([-1.0, -3.0]), [[1.0], [1.0]], [[1.0, 1.0]], 0)
>>> g = (ct.lyap(sys.A, sys.B @ sys.B.T), ct.lyap(sys.A.T, sys.C.T @ sys.C))
>>> rom = sailctrl.balanced_truncation(sys, order=1, gramians=g)
>>> rom.nstates, rom.hsv.shape
(1, (2,))
"""

from .balanced import (BalancedTruncationReductor, HankelPairWarning, balanced_truncation,
                       psd_factor)
from .closure import MembranePolynomial, RelaxedMembrane, relaxed_membrane
from .floating import FloatingFrameModel, relative_equilibrium
from .hyper import ECSW, ecsw, hyper_reduced_mechanical_model
from .mechanical import mechanical_projection
from .pod import pod
from .projection import galerkin_projection, petrov_galerkin_projection
from .rom import ReducedModel
from .structural import (ReducedEMM, balanced_configuration_basis, configuration_pod,
                         reduced_energy_momentum)

__all__ = ["balanced_truncation", "BalancedTruncationReductor", "HankelPairWarning",
           "psd_factor", "pod", "galerkin_projection", "mechanical_projection", "petrov_galerkin_projection",
           "ReducedModel", "ReducedEMM", "reduced_energy_momentum", "configuration_pod",
           "balanced_configuration_basis", "MembranePolynomial", "RelaxedMembrane",
           "relaxed_membrane"]
