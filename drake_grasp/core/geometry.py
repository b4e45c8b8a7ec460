"""Planar grasp geometry both systems use."""

from __future__ import annotations

import math

import numpy as np


def wrap_half_turn(a):
    """Angle(s) wrapped into [-π/2, π/2)."""
    return (np.asarray(a, dtype=float) + math.pi / 2) % math.pi - math.pi / 2
