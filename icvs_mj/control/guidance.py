"""Artificial potential field guidance (Eqs. 5-9) and its exact time derivative.

    f_i = f_i^a + f_i^v + f_i^o                                                         (5)
    f_i^a = k^a (p_a - p_i)                                                             (6)
    f_i^v = Σ_j g_v(d_ij) (p_i - p_j),   f_i^o = Σ_k g_o(d_ik^o) (p_i - p_k^o)          (8)

with the scalar gains of Eq. 8 (``[s]_+ = max(s, 0)``, Eq. 7)

    g_v(d) = k̲^v/(d (d - d̲)²) [1/(d - d̲) - 1/(d̄ - d̲)]_+  -  (k̄^v/d) [d - d̄]_+
    g_o(d) = k^o/(d (d - d̲_o)²) [1/(d - d̲_o) - 1/(d̄_o - d̲_o)]_+ .

Inside the lower bound (d ≤ d̲) the bracket is negative and the repulsion is zero, as printed.  f depends
on every position and on p_a(t), so ḟ_i = Σ_j (∂f_i/∂p_j) ṗ_j + (∂f_i/∂p_a) ṗ_a; for a pair term
d/dt[g(d) Δp] = g'(d) ḋ Δp + g(d) Δṗ with ḋ = (Δp·Δṗ)/d.

ψ_i^a = atan2(f_i^y, f_i^x) (Eq. 9) and ψ̇_i^a = (f^x ḟ^y - f^y ḟ^x)/|f|².  With ``heading_offset`` f0 > 0
(a named deviation, off in the paper) the direction is taken of F = f + f0 h(ψ_i), which stays defined
when |f| → 0; then Ḟ = ḟ + f0 ψ̇ h⊥.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit


class APFGains(NamedTuple):
    """The potential field of Eqs. 5-8 (Table 3): gains and the distance bounds, m."""

    k_a: float  # attraction gain, 1/s
    k_v: float  # k̲^v, lower-bound (collision avoidance) gain
    k_v_bar: float  # k̄^v, upper-bound (cohesion) gain
    d_min: float  # d̲
    d_max: float  # d̄
    k_o: float  # obstacle repulsion gain
    do_min: float  # d̲_o, obstacle safety distance
    do_max: float  # d̄_o, obstacle activation radius

    @classmethod
    def from_scenario(cls, apf) -> APFGains:
        """From a scenario's ``[apf]`` section."""
        return cls(*(float(getattr(apf, name)) for name in cls._fields))


@njit(cache=True, inline="always")
def lower_bound_gain(d: float, k: float, lo: float, hi: float):
    """g(d) = k/(d (d-lo)²) [1/(d-lo) - 1/(hi-lo)]_+ and dg/dd (Eq. 8's repulsive factor)."""
    s = d - lo
    if s <= 0.0:
        return 0.0, 0.0
    c = 1.0 / (hi - lo)
    br = 1.0 / s - c
    if br <= 0.0:
        return 0.0, 0.0
    g = k * br / (d * s * s)
    # d/dd [1/(d s³)] = -(s + 3d)/(d² s⁴),  d/dd [1/(d s²)] = -(s + 2d)/(d² s³)
    dg = k * (-(s + 3.0 * d) / (d * d * s ** 4) + c * (s + 2.0 * d) / (d * d * s ** 3))
    return g, dg


@njit(cache=True, inline="always")
def cohesion_gain(d: float, k: float, hi: float):
    """-(k/d)[d - hi]_+ and its derivative (Eq. 8's cohesion factor)."""
    if d <= hi:
        return 0.0, 0.0
    return -k * (d - hi) / d, -k * hi / (d * d)


@njit(cache=True)
def apf_guidance(p: np.ndarray, pd: np.ndarray, pa: np.ndarray, pad: np.ndarray, obstacles: np.ndarray,
                 apf: APFGains, f: np.ndarray, fd: np.ndarray, obstacle_velocity: np.ndarray | None = None):
    """f_i (Eq. 5) and ḟ_i for all vehicles; p, pd, f, fd are (N, 2), pa, pad (2,), obstacles (N_o, 2) and
    their velocities (N_o, 2; None: static) — for a moving obstacle the relative velocity enters ḟ."""
    k_a, k_v, k_v_bar, d_min, d_max, k_o, do_min, do_max = apf
    n = p.shape[0]
    for i in range(n):
        f[i, 0] = k_a * (pa[0] - p[i, 0])
        f[i, 1] = k_a * (pa[1] - p[i, 1])
        fd[i, 0] = k_a * (pad[0] - pd[i, 0])
        fd[i, 1] = k_a * (pad[1] - pd[i, 1])
    for i in range(n):
        for j in range(i + 1, n):
            dx = p[i, 0] - p[j, 0]
            dy = p[i, 1] - p[j, 1]
            dvx = pd[i, 0] - pd[j, 0]
            dvy = pd[i, 1] - pd[j, 1]
            d = math.sqrt(dx * dx + dy * dy)
            g1, dg1 = lower_bound_gain(d, k_v, d_min, d_max)
            g2, dg2 = cohesion_gain(d, k_v_bar, d_max)
            g = g1 + g2
            if g == 0.0 and dg1 + dg2 == 0.0:
                continue
            ddot = (dx * dvx + dy * dvy) / d
            gd = (dg1 + dg2) * ddot
            tx = gd * dx + g * dvx
            ty = gd * dy + g * dvy
            f[i, 0] += g * dx
            f[i, 1] += g * dy
            f[j, 0] -= g * dx
            f[j, 1] -= g * dy
            fd[i, 0] += tx
            fd[i, 1] += ty
            fd[j, 0] -= tx
            fd[j, 1] -= ty
    for i in range(n):
        for k in range(obstacles.shape[0]):
            dx = p[i, 0] - obstacles[k, 0]
            dy = p[i, 1] - obstacles[k, 1]
            d = math.sqrt(dx * dx + dy * dy)
            g, dg = lower_bound_gain(d, k_o, do_min, do_max)
            if g == 0.0 and dg == 0.0:
                continue
            vx = pd[i, 0]
            vy = pd[i, 1]
            if obstacle_velocity is not None:
                vx -= obstacle_velocity[k, 0]
                vy -= obstacle_velocity[k, 1]
            ddot = (dx * vx + dy * vy) / d
            f[i, 0] += g * dx
            f[i, 1] += g * dy
            fd[i, 0] += dg * ddot * dx + g * vx
            fd[i, 1] += dg * ddot * dy + g * vy


@njit(cache=True, inline="always")
def desired_heading(fx: float, fy: float, fdx: float, fdy: float, psi: float, psid: float, f0: float):
    """ψ^a = atan2(F_y, F_x) (Eq. 9) and ψ̇^a, with F = f + f0 h(ψ) (f0 = 0: the paper)."""
    c = math.cos(psi)
    s = math.sin(psi)
    Fx = fx + f0 * c
    Fy = fy + f0 * s
    Fdx = fdx - f0 * psid * s
    Fdy = fdy + f0 * psid * c
    n2 = Fx * Fx + Fy * Fy
    if n2 == 0.0:
        return psi, 0.0  # undefined direction: hold the current heading
    return math.atan2(Fy, Fx), (Fx * Fdy - Fy * Fdx) / n2
