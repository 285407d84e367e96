"""The paper's reward terms (Appendix "Experiment Setup"), pure functions of paper units.

Per step ``F_SMR(V)``; at termination (collision, or t = H) ``F_CP`` and ``F_DTS`` are added (``colalib.sim.env``
docstring: units, and the two F_DTS formulas).
"""

from __future__ import annotations

import numpy as np


def f_smr(v: float) -> float:
    """Speed-maintenance reward F_SMR(V), V in paper units."""
    if v < 0:
        return -0.005
    if v <= 30:
        return v * v / 9.0
    if v <= 50:
        return 5.0 * (50.0 - v)
    return -2.0 * (v - 50.0) ** 2


def f_cp(t_terminate: int, horizon: int, n_out: int) -> float:
    """Collision penalty F_CP at the terminal step."""
    return -100.0 + (t_terminate - horizon) + 100.0 * (t_terminate == horizon) - 0.1 * n_out


def f_dts(n_slow: int, formula: str = "code") -> float:
    """Driving-too-slow penalty F_DTS at the terminal step (see module docstring for the two formulas)."""
    if formula == "code":
        return -0.005 * float(np.clip(1e-7 * np.exp(min(n_slow, 60)), 0.0, 50.0))
    if formula == "printed":
        return -0.005 * max(50.0, 1e-7 * n_slow)
    raise ValueError(f"dts_formula must be 'code' or 'printed', got {formula!r}")


