"""The spinning square solar sail (IKAROS class) on the finite-element engine.

``kind = "solar_sail"`` model files (``models/ikaros.toml``) are built by
:func:`~sailctrl.sail.builder.build_sail`: petals, bridges, center and tip
tethers, tip masses and a rigid-cluster hub meshed into a
:class:`~sailctrl.fem.Structure`; the spinning relative equilibrium found in
the rotating frame (:mod:`~sailctrl.sail.equilibrium`); a
:class:`~sailctrl.sail.plant.SailPlant` with hub-frame outputs, solar
radiation pressure (:mod:`~sailctrl.sail.srp`) and simulation products
(:mod:`~sailctrl.sail.report`).
"""

from .builder import SCHEMA, SailGeometry, build_sail, sail_spec
from .equilibrium import spinning_equilibrium
from .deployment import DeploymentResult, deployment, deployment_release
from .modes import SpinningModes, spinning_modes
from .plant import OUTPUTS, SailPlant

__all__ = ["SCHEMA", "SailGeometry", "build_sail", "sail_spec", "spinning_equilibrium",
           "OUTPUTS", "SailPlant", "SpinningModes", "spinning_modes", "DeploymentResult",
           "deployment", "deployment_release"]


def _register():
    from ..models import register_kind
    register_kind("solar_sail", SCHEMA, build_sail)


_register()
