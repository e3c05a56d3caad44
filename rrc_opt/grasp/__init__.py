"""Grasps: contact forces, force closure and wrench distribution."""

from .forces import ForceResult, WrenchDistributor, force_closure_margin, is_force_closure

__all__ = ["is_force_closure", "force_closure_margin", "WrenchDistributor", "ForceResult"]
