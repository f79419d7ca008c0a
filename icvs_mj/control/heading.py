"""The heading constraint (Eqs. 10-12, 24, 33).

    ψ̇_i = -λ_a (ψ_i - ψ_i^a)                  (10)    i.e.  A q̇_i = b_i,  A = [0 0 1]      (11-12)
    A q̈_i = b_a,i,  b_a = ḃ - Ȧ q̇ = -λ_a (ψ̇_i - ψ̇_i^a)                                 (24)
    β_i = A q̇_i - b_i = ψ̇_i + λ_a (ψ_i - ψ_i^a)                                          (33)

The heading error uses the shortest angular difference in (-π, π] (as Eq. 10 says).  A is constant, so
Ȧ = 0 and Aᵀ(AAᵀ)⁻¹ = e3 ("A^inv" of Eqs. 34, 37, 43 read as Aᵀ, docs/paper-readings.md).
"""

from __future__ import annotations

import math

from numba import njit

TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def wrap_angle(a: float) -> float:
    """a mapped to (-π, π]."""
    return a - TWO_PI * math.ceil((a - math.pi) / TWO_PI)


@njit(cache=True, inline="always")
def heading_constraint(psi: float, psid: float, psi_a: float, psid_a: float, lambda_a: float):
    """(b_i, b_a,i, β_i) of Eqs. 12, 24 and 33."""
    b = -lambda_a * wrap_angle(psi - psi_a)
    b_a = -lambda_a * (psid - psid_a)
    return b, b_a, psid - b
