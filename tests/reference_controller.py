"""A straightforward, dense implementation of the paper's equations, kept for the tests only.

It transliterates Eqs. 5-9, 12, 17, 24-34, 40-43 and 70 with 3N×3N matrices, matrix square roots and
Moore-Penrose pseudo-inverses exactly as printed, and computes ḟ through the dense Jacobian ∂f/∂p whose scalar gain
derivatives come from complex steps, so it shares no code path with the optimised controller (closed
forms, cyclic solves, hand-derived ḟ).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import block_diag


def wrap(a):
    return a - 2 * np.pi * np.ceil((a - np.pi) / (2 * np.pi))


def pos(s):
    return np.maximum(s, 0.0)


def lower_gain(d, k, lo, hi):
    """Eq. 8's repulsive scalar factor; works for complex d (complex-step derivative), branch by Re d."""
    if d.real <= lo or 1 / (d.real - lo) - 1 / (hi - lo) <= 0:
        return 0.0 * d
    return k / (d * (d - lo) ** 2) * (1 / (d - lo) - 1 / (hi - lo))


def pair_gain(d, a):
    g = lower_gain(d, a.k_v, a.d_min, a.d_max)
    if d.real > a.d_max:
        g = g - a.k_v_bar / d * (d - a.d_max)
    return g


def derivative(fun, d, h=1e-30):
    """Complex-step derivative: exact to rounding for analytic branches."""
    return fun(complex(d, h)).imag / h


def apf(p, pa, obstacles, a):
    """f_i of Eqs. 5-8 and the dense Jacobian ∂f/∂p (2N×2N) for all vehicles, plain numpy."""
    n = p.shape[0]
    f = a.k_a * (pa[None, :] - p)
    Jf = -a.k_a * np.eye(2 * n)
    I2 = np.eye(2)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            dp = p[i] - p[j]
            d = np.linalg.norm(dp)
            g = pair_gain(d, a).real
            dg = derivative(lambda x: pair_gain(x, a), d)
            f[i] += g * dp
            block = g * I2 + dg * np.outer(dp, dp) / d  # ∂[g(d) Δp]/∂p_i
            Jf[2 * i:2 * i + 2, 2 * i:2 * i + 2] += block
            Jf[2 * i:2 * i + 2, 2 * j:2 * j + 2] -= block
        for o in obstacles:
            dp = p[i] - o
            d = np.linalg.norm(dp)
            gain = lambda x: lower_gain(x, a.k_o, a.do_min, a.do_max)  # noqa: E731
            g = gain(d).real
            f[i] += g * dp
            Jf[2 * i:2 * i + 2, 2 * i:2 * i + 2] += g * I2 + derivative(gain, d) * np.outer(dp, dp) / d
    return f, Jf


def inertia(m, I, ell, psi, sign23):
    return np.array([[m, 0, m * ell * np.sin(psi)],
                     [0, m, sign23 * m * ell * np.cos(psi)],
                     [m * ell * np.sin(psi), sign23 * m * ell * np.cos(psi), I]])


def coriolis_times_qd(m, ell, psi, qd):
    Y = m * (qd[0] * np.cos(psi) + qd[1] * np.sin(psi)) * qd[2]
    return np.array([m * ell * qd[2] ** 2 * np.cos(psi) - np.sin(psi) * Y,
                     m * ell * qd[2] ** 2 * np.sin(psi) + np.cos(psi) * Y,
                     -ell * Y])


def sqrtm_spd(M):
    w, V = np.linalg.eigh(M)
    return V @ np.diag(np.sqrt(w)) @ V.T


def reference_control(scenario, controller_name, t, q, qd, alpha, reference):
    """τ (N, 3), its parts and α̇ for all vehicles, as dense algebra.  ``reference`` gives (p_a, ṗ_a)."""
    a, c, v, sp = scenario.apf, scenario.control, scenario.vehicle, scenario.spacing
    sign23 = 1.0 if scenario.model.variant == "paper" else -1.0
    n = q.shape[0]
    obst = scenario.obstacle_centers()
    p, pd = q[:, :2], qd[:, :2]
    pa, pad = reference(t)
    f, Jf = apf(p, pa, obst, a)
    # ḟ = (∂f/∂p) ṗ + (∂f/∂p_a) ṗ_a with ∂f_i/∂p_a = k_a I
    fdot = (Jf @ pd.ravel()).reshape(n, 2) + a.k_a * pad[None, :]
    psi_a = np.arctan2(f[:, 1], f[:, 0])
    psid_a = (f[:, 0] * fdot[:, 1] - f[:, 1] * fdot[:, 0]) / np.sum(f * f, axis=1)
    A = block_diag(*[np.array([[0.0, 0.0, 1.0]])] * n)  # (N, 3N)
    qdv = qd.ravel()
    b = -c.lambda_a * wrap(q[:, 2] - psi_a)
    b_a = -c.lambda_a * (qd[:, 2] - psid_a)
    beta = A @ qdv - b
    M = block_diag(*[inertia(v.mass, v.inertia, v.com_offset, q[i, 2], sign23) for i in range(n)])
    Cqd = np.concatenate([coriolis_times_qd(v.mass, v.com_offset, q[i, 2], qd[i]) for i in range(n)])
    Minv = np.linalg.inv(M)
    Mih = np.linalg.inv(sqrtm_spd(M))
    Gamma = Mih @ np.linalg.pinv(A @ Mih) @ (b_a + A @ Minv @ Cqd) - Minv @ Cqd  # Eq. 26
    chi = np.eye(3 * n) - np.linalg.pinv(A) @ A
    # distance barrier (Eqs. 13-17, 27-28) on the ring
    if sp.profile == "constant":
        df, dfd, dfdd = sp.value, 0.0, 0.0
    elif sp.profile == "cosine":
        w_ = sp.frequency
        df = sp.value + sp.amplitude * np.cos(w_ * t)
        dfd = -sp.amplitude * w_ * np.sin(w_ * t)
        dfdd = -sp.amplitude * w_ ** 2 * np.cos(w_ * t)
    else:
        e_ = np.exp(-sp.rate * t)
        df, dfd, dfdd = sp.value + sp.amplitude * e_, -sp.amplitude * sp.rate * e_, sp.amplitude * sp.rate ** 2 * e_
    ebar = sp.error_bound
    J = np.zeros((n, 3 * n))  # ∂ξ/∂q
    Jdot_qd = np.zeros(n)  # d/dt(∂ξ/∂q) q̇
    xi = np.zeros(n)
    xid = np.zeros(n)
    dxi_dt_dot = np.zeros(n)  # d/dt(∂ξ/∂t)
    for k in range(n):
        j = (k + 1) % n
        dp = p[k] - p[j]
        dv = pd[k] - pd[j]
        d = np.linalg.norm(dp)
        u = dp / d
        ddot = u @ dv
        e = d - df
        eta = e / ebar
        s1 = 1 / (ebar * (1 - eta ** 2))
        s2 = 2 * eta / (ebar ** 2 * (1 - eta ** 2) ** 2)
        edot = ddot - dfd
        xi[k] = np.arctanh(eta)
        J[k, 3 * k:3 * k + 2] = s1 * u
        J[k, 3 * j:3 * j + 2] = -s1 * u
        xid[k] = s1 * edot
        udot = (dv - u * ddot) / d
        # d/dt(s1 u)·Δṗ = s2 ė (u·Δṗ) + s1 (u̇·Δṗ)
        Jdot_qd[k] = s2 * edot * ddot + s1 * (udot @ dv)
        # ∂ξ/∂t = -s1 ḋ_f, so d/dt = -s2 ė ḋ_f - s1 d̈_f
        dxi_dt_dot[k] = -s2 * edot * dfd - s1 * dfdd
    h1 = J @ Gamma + Jdot_qd + dxi_dt_dot  # Eq. 28
    h2 = J @ chi
    nu = np.zeros(3 * n)
    nu[0::3] = -c.lambda_a * (pd[:, 0] - f[:, 0])
    nu[1::3] = -c.lambda_a * (pd[:, 1] - f[:, 1])
    h2p = np.linalg.pinv(h2)
    mu = h2p @ (-h1 - c.Kd * xid - c.Kp * xi) + (np.eye(3 * n) - h2p @ h2) @ nu  # Eq. 30
    tau_g1 = M @ Gamma + Cqd
    tau_g2 = M @ chi @ mu
    At = np.linalg.pinv(A)  # = Aᵀ(AAᵀ)⁻¹ for this A ("A^inv", docs/paper-readings.md)
    zero = np.zeros(3 * n)
    alpha_dot = np.zeros(n)
    if controller_name == "nominal":
        tau_s, tau_r = zero, zero
    else:
        tau_s = -c.k_beta * M @ At @ (beta / c.P)
        if controller_name == "arc":
            Pi = (np.linalg.norm(qd, axis=1) + 1) ** 2
            om = np.where(Pi >= c.eps_omega, 1.0, np.sin(Pi / c.eps_omega * np.pi / 2))
            gain = np.minimum(om * (alpha * Pi) ** 2, c.robust_gain_cap)
            tau_r = -M @ At @ (beta / c.P * gain)
            alpha_dot = c.k1 * Pi * om * np.abs(beta) - c.k2 * alpha
        else:
            tau_r = -c.kappa * M @ At @ (c.K_L * (qd[:, 2] - psid_a))
    tau = tau_g1 + tau_g2 + tau_s + tau_r
    r = lambda x: x.reshape(n, 3)  # noqa: E731
    return dict(tau=r(tau), tau_g1=r(tau_g1), tau_g2=r(tau_g2), tau_s=r(tau_s), tau_r=r(tau_r),
                alpha_dot=alpha_dot, beta=beta, psi_a=psi_a, f=f, xi=xi)
