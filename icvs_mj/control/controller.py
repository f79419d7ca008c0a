"""The generalized Udwadia-Kalaba constraint-following controller (Eqs. 22, 25-26, 30-34, 40-43, 70).

    τ = τ_g + τ_s + τ_r                                                                    (22)
    q̈ = Γ + χ μ,  Γ = M̄^{-1/2}(A M̄^{-1/2})⁺(b_a + A M̄⁻¹C̄q̇) - M̄⁻¹C̄q̇,  χ = I - A⁺A = diag(1,1,0)   (25-26)
    τ_g = M̄(Γ + χμ*) + C̄q̇ = τ_g1 + τ_g2                                                   (32)
    τ_s = -k_β M̄ Aᵀ(AAᵀ)⁻¹ P⁻¹ β                                                           (34)
    τ_r = -M̄ Aᵀ(AAᵀ)⁻¹ P⁻¹ β ω(Π) (α Π)²,   α̇ = k1 Π ω(Π) |β| - k2 α                       (42-43)
    Π_i = (|q̇_i| + 1)² (Eq. 40, per vehicle),  ω = 1 for Π ≥ ε_ω, sin(Π/ε_ω · π/2) below   (41)
    τ_L = -κ M̄ [0, 0, K_L (ψ̇ - ψ̇^a)]ᵀ  replaces τ_r for the LQR comparison                (70)

Everything except the barrier is block-diagonal per vehicle, and with A = [0 0 1] the UK pseudo-inverses
have closed forms: M̄^{-1/2}(A M̄^{-1/2})⁺ = M̄⁻¹Aᵀ/(M̄⁻¹)_33, so with a = -M̄⁻¹C̄q̇,
Γ = a + M̄⁻¹e3 (b_a - a_3)/(M̄⁻¹)_33, i.e. Γ_ψ = b_a and Γ_xy = a_xy - (w/m)(b_a - a_3) with w = (M13, M23).
The controller knows nothing about the plant: it maps (t, q, q̇, α) to τ, its parts and α̇.

Named deviations from the paper (all off by default): ``robust_gain_cap`` bounds ω(αΠ)² (a sampled loop
cannot hold an unbounded gain); ``heading_offset`` regularises ψ^a where |f| → 0 (see ``guidance``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from icvs_mj.control.barrier import ring_barrier, transformed_constraint_input
from icvs_mj.control.guidance import apf_guidance, desired_heading
from icvs_mj.control.heading import heading_constraint
from icvs_mj.control.model import VARIANTS, mass_multiply, mass_solve, velocity_terms
from icvs_mj.control.reference import ReferenceCurve, attraction_point
from icvs_mj.control.spacing import PROFILES, reference_distance
from icvs_mj.scenario import Scenario

WORK_ROWS = 34
CONTROLLERS = {"nominal": 0, "arc": 1, "lqr": 2}

# Layout of the float parameter vector handed to the compiled kernel (one place, named).
_PARAM_NAMES = (
    "m", "inertia", "ell", "sign23",
    "k_a", "k_v", "k_v_bar", "d_min", "d_max", "k_o", "do_min", "do_max",
    "lambda_a", "P", "k_beta", "k1", "k2", "eps_omega", "Kp", "Kd", "kappa", "K_L",
    "robust_gain_cap", "heading_offset", "coupling", "lateral_offset",
    "ebar", "sp_value", "sp_amplitude", "sp_frequency", "sp_rate", "eta_max",
    "ref_speed", "ref_length", "ref_ds",
)
(_M, _INERTIA, _ELL, _SIGN23, _KA, _KV, _KVB, _DMIN, _DMAX, _KO, _DOMIN, _DOMAX, _LAMBDA, _P, _KBETA,
 _K1, _K2, _EPS, _KP, _KD, _KAPPA, _KL, _CAP, _F0, _COUPLING, _LAT, _EBAR, _SPV, _SPA, _SPF, _SPR, _ETAMAX,
 _RSPEED, _RLEN, _RDS) = range(len(_PARAM_NAMES))


@njit(cache=True, inline="always")
def smoothing_factor(Pi: float, eps: float) -> float:
    """ω(|Π|) of Eq. 41."""
    a = abs(Pi)
    if a >= eps:
        return 1.0
    return math.sin(a / eps * 0.5 * math.pi)


@njit(cache=True)
def control_kernel(t, q, qd, alpha, prm, kinds, obstacles, ref_xs, ref_dxs, ref_c, ref_dc,
                   tau, tau_g1, tau_g2, tau_s, tau_r, alpha_dot, beta, psi_a, f, xi, d, work):
    """One evaluation of the controller for all N vehicles.  Inputs q, qd (N, 3), alpha (N,); outputs
    written in place; ``work`` is a (WORK_ROWS, N) scratch array.  Returns the number of clamped barrier pairs."""
    n = q.shape[0]
    ctrl = kinds[0]
    sp_kind = kinds[1]
    heading_nullspace = kinds[2] != 0
    m = prm[_M]
    inertia = prm[_INERTIA]
    ell = prm[_ELL] * prm[_COUPLING]
    sg = prm[_SIGN23]

    pax, pay, pavx, pavy = attraction_point(t, prm[_RSPEED], prm[_RLEN], prm[_RDS], ref_xs, ref_dxs,
                                            ref_c, ref_dc)
    pa = work[20, :2]
    pad = work[21, :2]
    pa[0] = pax
    pa[1] = pay
    pad[0] = pavx
    pad[1] = pavy
    df, dfd, dfdd = reference_distance(t, sp_kind, prm[_SPV], prm[_SPA], prm[_SPF], prm[_SPR])

    p = q[:, :2]
    pd = qd[:, :2]
    fd = work[8:10].T  # (N, 2) views into scratch rows
    apf_guidance(p, pd, pa, pad, obstacles, prm[_KA], prm[_KV], prm[_KVB], prm[_DMIN], prm[_DMAX],
                 prm[_KO], prm[_DOMIN], prm[_DOMAX], f, fd)

    gamma_p = work[10:12].T
    nu = work[12:14].T
    nvec = work[14:17].T  # C̄ q̇ per vehicle
    ks_all = work[32]  # heading-acceleration feedback of τ_s per vehicle: M̄⁻¹τ_s = -ks e3
    kr_all = work[33]  # ... and of τ_r (ARC) or τ_L (LQR)
    lat = prm[_LAT]
    for i in range(n):
        psi = q[i, 2]
        pa_i, pad_i = desired_heading(f[i, 0], f[i, 1], fd[i, 0], fd[i, 1], psi, qd[i, 2], prm[_F0])
        psi_a[i] = pa_i
        b, b_a, bet = heading_constraint(psi, qd[i, 2], pa_i, pad_i, prm[_LAMBDA])
        beta[i] = bet
        if prm[_COUPLING] != 0.0:
            n1, n2, n3 = velocity_terms(m, ell, psi, qd[i, 0], qd[i, 1], qd[i, 2])
        else:
            n1, n2, n3 = 0.0, 0.0, 0.0
        nvec[i, 0] = n1
        nvec[i, 1] = n2
        nvec[i, 2] = n3
        a1, a2, a3 = mass_solve(m, inertia, ell, psi, sg, -n1, -n2, -n3)
        # Γ = a + M̄⁻¹e3 λ with λ chosen so that Γ_ψ = b_a (Eq. 26 in closed form)
        w1 = m * ell * math.sin(psi)
        w2 = sg * m * ell * math.cos(psi)
        gamma_p[i, 0] = a1 - w1 / m * (b_a - a3)
        gamma_p[i, 1] = a2 - w2 / m * (b_a - a3)
        work[17, i] = b_a  # Γ_ψ
        work[18, i] = pad_i  # ψ̇^a, for τ_L
        # β feedback of τ_s (Eq. 34) and τ_r (Eqs. 40-43) or τ_L (Eq. 70), as heading accelerations
        ks = 0.0
        kr = 0.0
        alpha_dot[i] = 0.0
        if ctrl == 1:  # ARC
            ks = prm[_KBETA] * bet / prm[_P]
            v2 = qd[i, 0] * qd[i, 0] + qd[i, 1] * qd[i, 1] + qd[i, 2] * qd[i, 2]
            Pi = (math.sqrt(v2) + 1.0) ** 2
            om = smoothing_factor(Pi, prm[_EPS])
            gain = om * (alpha[i] * Pi) ** 2
            if gain > prm[_CAP]:
                gain = prm[_CAP]
            kr = bet / prm[_P] * gain
            alpha_dot[i] = prm[_K1] * Pi * om * abs(bet) - prm[_K2] * alpha[i]
        elif ctrl == 2:  # LQR comparison
            ks = prm[_KBETA] * bet / prm[_P]
            kr = prm[_KAPPA] * prm[_KL] * (qd[i, 2] - pad_i)
        ks_all[i] = ks
        kr_all[i] = kr
        # ν of Eq. 31: drive the translational velocity toward the guidance vector
        nx = -prm[_LAMBDA] * (pd[i, 0] - f[i, 0])
        ny = -prm[_LAMBDA] * (pd[i, 1] - f[i, 1])
        if heading_nullspace:
            # keep the paper's ν (on a look-ahead control point it steers the heading toward f) and add the
            # β feedback of τ_s and τ_r / τ_L as the lateral acceleration L ψ̈ that it takes at c = p + L h
            nx += lat * (ks + kr) * math.sin(psi)
            ny -= lat * (ks + kr) * math.cos(psi)
        nu[i, 0] = nx
        nu[i, 1] = ny

    u = work[0:2].T
    ddot = work[2]
    kappa = work[3]
    xid = work[4]
    dxi = work[5]
    ddxi = work[6]
    edot = work[7]
    clamped = ring_barrier(p, pd, df, dfd, prm[_EBAR], prm[_ETAMAX], d, u, ddot, kappa, xi, xid, dxi, ddxi,
                           edot)
    mu = work[22:24].T
    h1 = work[19]
    transformed_constraint_input(u, kappa, xi, xid, dxi, ddxi, edot, dfdd, gamma_p, nu, prm[_KP], prm[_KD],
                                 mu, h1, work[24:32])
    for i in range(n):
        psi = q[i, 2]
        g1, g2, g3 = mass_multiply(m, inertia, ell, psi, sg, gamma_p[i, 0], gamma_p[i, 1], work[17, i])
        tau_g1[i, 0] = g1 + nvec[i, 0]
        tau_g1[i, 1] = g2 + nvec[i, 1]
        tau_g1[i, 2] = g3 + nvec[i, 2]
        s1, s2, s3 = mass_multiply(m, inertia, ell, psi, sg, mu[i, 0], mu[i, 1], 0.0)
        tau_g2[i, 0] = s1
        tau_g2[i, 1] = s2
        tau_g2[i, 2] = s3
        # M̄ Aᵀ(AAᵀ)⁻¹ = M̄ e3 = third column of M̄
        e1, e2, e3 = mass_multiply(m, inertia, ell, psi, sg, 0.0, 0.0, 1.0)
        ks = ks_all[i]
        kr = kr_all[i]
        tau_s[i, 0] = -ks * e1
        tau_s[i, 1] = -ks * e2
        tau_s[i, 2] = -ks * e3
        tau_r[i, 0] = -kr * e1
        tau_r[i, 1] = -kr * e2
        tau_r[i, 2] = -kr * e3
        for k in range(3):
            tau[i, k] = tau_g1[i, k] + tau_g2[i, k] + tau_s[i, k] + tau_r[i, k]
    return clamped


@dataclass(frozen=True)
class Command:
    """What the controller asks for at one instant; shapes (N, 3) unless noted."""

    tau: np.ndarray
    tau_g1: np.ndarray
    tau_g2: np.ndarray
    tau_s: np.ndarray
    tau_r: np.ndarray  # τ_r (ARC), τ_L (LQR) or zeros (nominal)
    alpha_dot: np.ndarray  # (N,)
    beta: np.ndarray  # (N,)
    psi_a: np.ndarray  # (N,)
    f: np.ndarray  # (N, 2)
    xi: np.ndarray  # (N,) ring pairs
    d_adj: np.ndarray  # (N,) ring pairs
    clamped: int  # ring pairs whose barrier argument was clamped at ±η_max


class Controller:
    """The paper's controller for one scenario: ``controller(t, q, qd, alpha) -> Command``.

    ``q``, ``qd``: (N, 3) generalized coordinates [x, y, ψ] and rates, ``alpha``: (N,) adaptive estimates.
    The nominal model is the scenario's vehicle (m̄, Ī, ℓ) with the scenario's model variant.

    ``heading_lateral_offset`` L > 0 (not the paper's; set by the MuJoCo ``lookahead`` realization, which
    hands the controller control points c = p + L h instead of axle points) pursues the heading task inside
    the barrier's null space: the β feedback of τ_s and τ_r (or τ_L), a heading acceleration -(k_s + k_r),
    is added to ν as the lateral acceleration -L (k_s + k_r) h⊥ it takes at c.  ``eta_max`` overrides the
    barrier clamp (see ``barrier``).
    """

    #: |η| at which the barrier is clamped (see ``barrier``); 1 - 1e-9 keeps ξ finite (|ξ| ≤ 10.7).
    eta_max = 1.0 - 1e-9

    def __init__(self, scenario: Scenario, controller: str | None = None, *, heading_lateral_offset: float = 0.0,
                 eta_max: float | None = None):
        self.scenario = scenario
        c = scenario.control
        name = controller or c.controller
        if name not in CONTROLLERS:
            raise ValueError(f"unknown controller {name!r}; choose one of {sorted(CONTROLLERS)}")
        self.name = name
        self.n = scenario.n_vehicles
        ref = scenario.reference
        self.reference = ReferenceCurve.from_points(ref.points, degree=ref.degree, speed=ref.speed,
                                                    traverse_time=ref.traverse_time)
        v, a, sp = scenario.vehicle, scenario.apf, scenario.spacing
        sign23, coupling = VARIANTS[scenario.model.variant]
        values = dict(
            m=v.mass, inertia=v.inertia, ell=v.com_offset, sign23=sign23, coupling=coupling,
            lateral_offset=heading_lateral_offset,
            k_a=a.k_a, k_v=a.k_v, k_v_bar=a.k_v_bar, d_min=a.d_min, d_max=a.d_max, k_o=a.k_o,
            do_min=a.do_min, do_max=a.do_max,
            lambda_a=c.lambda_a, P=c.P, k_beta=c.k_beta, k1=c.k1, k2=c.k2, eps_omega=c.eps_omega, Kp=c.Kp,
            Kd=c.Kd, kappa=c.kappa, K_L=c.K_L, robust_gain_cap=c.robust_gain_cap,
            heading_offset=c.heading_offset,
            ebar=sp.error_bound, sp_value=sp.value, sp_amplitude=sp.amplitude, sp_frequency=sp.frequency,
            sp_rate=sp.rate, eta_max=self.eta_max if eta_max is None else eta_max,
            ref_speed=self.reference.speed, ref_length=self.reference.length, ref_ds=self.reference.ds,
        )
        self.params = np.array([values[k] for k in _PARAM_NAMES], dtype=float)
        self.kinds = np.array([CONTROLLERS[name], PROFILES[sp.profile], int(heading_lateral_offset > 0)],
                              dtype=np.int64)
        self.obstacles = np.ascontiguousarray(scenario.obstacle_centers())
        self._work = np.zeros((WORK_ROWS, self.n))
        self.adaptive = name == "arc"

    def alpha0(self) -> np.ndarray:
        return np.full(self.n, self.scenario.control.alpha0)

    def reference_distance(self, t: float) -> tuple[float, float, float]:
        sp = self.scenario.spacing
        return reference_distance(t, PROFILES[sp.profile], sp.value, sp.amplitude, sp.frequency, sp.rate)

    def compute_into(self, t: float, q: np.ndarray, qd: np.ndarray, alpha: np.ndarray, out: Command) -> int:
        """Evaluate into the arrays of ``out`` (no allocation): the fast path for plants."""
        r = self.reference
        return control_kernel(t, q, qd, alpha, self.params, self.kinds, self.obstacles, r.xs, r.dxs, r.coeffs,
                              r.dcoeffs, out.tau, out.tau_g1, out.tau_g2, out.tau_s, out.tau_r, out.alpha_dot,
                              out.beta, out.psi_a, out.f, out.xi, out.d_adj, self._work)

    def new_command(self) -> Command:
        n = self.n
        z3 = lambda: np.zeros((n, 3))  # noqa: E731
        return Command(z3(), z3(), z3(), z3(), z3(), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, 2)),
                       np.zeros(n), np.zeros(n), 0)

    def __call__(self, t: float, q: np.ndarray, qd: np.ndarray, alpha: np.ndarray | None = None) -> Command:
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.ascontiguousarray(qd, dtype=float)
        alpha = self.alpha0() if alpha is None else np.ascontiguousarray(alpha, dtype=float)
        out = self.new_command()
        clamped = self.compute_into(float(t), q, qd, alpha, out)
        return Command(**{**out.__dict__, "clamped": int(clamped)})
