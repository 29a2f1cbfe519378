"""Time integrators of sailctrl (the energy-momentum method for finite-element plants)."""

from .energy_momentum import EMMResult, EnergyMomentumIntegrator

__all__ = ["EnergyMomentumIntegrator", "EMMResult"]
