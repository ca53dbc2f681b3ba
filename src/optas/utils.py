"""Small numeric helpers exported at the top level of ``optas``."""

from __future__ import annotations

import casadi as cs
import numpy as np

from .spatialmath import ArrayType, CasADiArrayType, arrayify_args


@arrayify_args
def deg2rad(x: ArrayType) -> CasADiArrayType:
    """Degrees to radians."""
    return x * (np.pi / 180.0)


@arrayify_args
def rad2deg(x: ArrayType) -> CasADiArrayType:
    """Radians to degrees."""
    return x * (180.0 / np.pi)


@arrayify_args
def clip(x: ArrayType, lo: ArrayType, hi: ArrayType) -> CasADiArrayType:
    """Elementwise ``min(max(x, lo), hi)``."""
    return cs.fmin(cs.fmax(x, lo), hi)
