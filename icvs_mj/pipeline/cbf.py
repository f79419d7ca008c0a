"""The ``cbf`` filter stage: a control-barrier-function QP beside the paper's barrier (docs/safety-filter.md).

The controller's τ is changed minimally so that every barrier condition holds (Ames et al.; the Robotarium's
barrier certificates).  One QP per call over all vehicles:

    min ‖a - a_nom‖²  over the planar accelerations a (N, 2) of the controlled points,
    s.t. one exponential CBF row per distance constraint, and the wheel-torque box where the plant has one.

**Decision variable, per plant** (``bind``):

* analytic plant, and MuJoCo's ``paper`` realization: the planar acceleration of each axle point in the
  controller's nominal reduced model (``[nominal]``, ``model.variant``; Eqs. 65-67 with Ω = 0, which the
  controller does not know), a_nom = [M̄⁻¹(τ - C̄ q̇)]_xy.  A correction Δa is applied as Δτ = M̄(q) [Δa, 0]:
  the yaw acceleration stays as commanded and the axle point's acceleration changes by exactly Δa in the
  nominal model.  (On MuJoCo's ``paper`` realization u = T⁺τ drops the lateral force, so the certificate
  holds for the reduced model only.)
* MuJoCo's ``lookahead`` realization: the controller's τ_xy/m̄ *is* the commanded acceleration c̈ of the
  control point c = p + L h, which the realization makes exactly (up to the motors); a = c̈, Δτ_xy = m̄ Δa,
  τ_ψ untouched (the realization does not read it).  Distances are taken between control points with the
  bounds moved by the offset (|d_axle - d_c| ≤ 2L, |d_o,axle - d_o,c| ≤ L), so a certified control-point
  distance is a certified axle distance.  The wheel torques are affine in c̈ before saturation, so the
  motor limit |u| ≤ ``mujoco.torque_limit`` is a linear row too (the motors' speed envelope is not in it).

**Constraints** (h ≥ 0 each; every distance is of relative degree two in a):

* every pair i < j:           h = ‖p_i - p_j‖ - (2 R_v + 2L + margin_pair)
* every vehicle and obstacle: h = ‖p_i - c_o‖ - (max(d̲_o, R_o + R_v) + L + margin_obstacle)
* every ring pair k:          h = d_k - (d̲ + 2L + margin_adjacent),  h = (d̄ - 2L - margin_adjacent) - d_k

each as an exponential CBF with a double pole at -γ (Nguyen & Sreenath 2016; the HOCBF of Xiao & Belta with
linear class-K functions α₁(h) = α₂(h) = γ h):  ḧ + 2γ ḣ + γ² h ≥ δ_row, with γ the family's gain.  For
h = ±(‖r‖ - D), ḣ = ±n·ṙ and ḧ = ±(n·r̈ + (‖ṙ‖² - (n·ṙ)²)/‖r‖), linear in a.  δ_row makes the row robust to
an acceleration the filter's model does not know (Ω, the mass variation) of norm ≤ ``filter.disturbance_bound``
per vehicle: 2δ for a pair (both vehicles), δ for an obstacle.  Without it (δ = 0) a persistent unmodelled
acceleration w moves h's equilibrium to -|w|/γ²: the bound is crossed by that much.

**Never silent.**  The nominal command is returned exactly (bit for bit) when it satisfies every row.  Else
the QP is solved (``filter.solver``) and its solution is checked against every row (``filter.tolerance``).
When the QP is infeasible, or the solver fails, the fallback is the least-violation QP: every CBF row gets a
slack s ≥ 0 at ``filter.slack_weight``, and the wheel-torque rows stay hard (the wheels can give no more; the
command that zeroes every wheel torque satisfies them, so it is feasible).  Only if that fails are the
torque rows relaxed too (weight 1).  (Should that fail too, the nominal τ is applied.)  Either is an event
(``filter_infeasible`` at the start of each infeasible stretch, naming the most violated row and by how
much) and a flag in the per-call records (``records``): time, whether the command changed, by how much
(max_i ‖τ_i - τ_nom,i‖), whether the QP was infeasible, and the largest row violation of what was applied.
The records cover every call since ``reset``: every control step on MuJoCo; on the analytic plant, whose
solver calls the stage at trial states too, the plant resets the stage before its output pass, so the
records are the output samples.

The stage is a deterministic function of (t, state, command): the analytic plant calls it inside the stiff
solver's right-hand side and finite-difference Jacobian.
"""

from __future__ import annotations

import math

import numpy as np

from icvs_mj.control.model import ReducedModel, mass_multiply, reduced_accelerations
from icvs_mj.errors import ScenarioError
from icvs_mj.pipeline.stages import Stage, SwarmState
from icvs_mj.result import Event

#: a distance below this is treated as this (the normal of two coincident points is undefined)
MIN_DISTANCE = 1e-9
#: the wheel rows' slack weight in the fallback: torque limits give way before any CBF row does
TORQUE_SLACK_WEIGHT = 1.0


class ReducedPoints:
    """Axle points of the nominal reduced model: a = [M̄⁻¹(τ - C̄q̇)]_xy, Δτ = M̄ [Δa, 0] (module docstring)."""

    offset = 0.0

    def __init__(self, model: ReducedModel, n: int, wheels=None):
        self.model = model
        self.wheels = wheels  # (q, qd, tau (K, 3), u (K, 2)) -> None, the unsaturated wheel map, or None
        self._zeros = np.zeros((n, 3))
        self._qdd = np.zeros((n, 3))

    def points(self, state: SwarmState):
        return state.q[:, :2], state.qd[:, :2]

    def nominal(self, state: SwarmState, tau: np.ndarray):
        """(a_nom (N, 2), B (N, 3, 2)) with τ(a) = τ + B (a - a_nom)."""
        m = self.model
        reduced_accelerations(state.q, state.qd, np.ascontiguousarray(tau), m, 1.0, 1.0, self._zeros, self._qdd)
        n = state.q.shape[0]
        B = np.zeros((n, 3, 2))
        ell = m.ell * m.coupling
        for i in range(n):
            B[i, :, 0] = mass_multiply(m.m, m.inertia, ell, state.q[i, 2], m.sign23, 1.0, 0.0, 0.0)
            B[i, :, 1] = mass_multiply(m.m, m.inertia, ell, state.q[i, 2], m.sign23, 0.0, 1.0, 0.0)
        return self._qdd[:, :2].copy(), B


class ControlPoints:
    """MuJoCo ``lookahead``: a = c̈ = τ_xy/m̄ of the control points c = p + L h (module docstring)."""

    def __init__(self, realization, n: int, wheels=None):
        self.realization = realization
        self.offset = float(realization.offset)
        self.m_cmd = float(realization.veh[5])
        self.wheels = wheels
        self._qc, self._qdc = np.zeros((n, 3)), np.zeros((n, 3))
        B = np.zeros((n, 3, 2))
        B[:, 0, 0] = B[:, 1, 1] = self.m_cmd
        self._B = B

    def points(self, state: SwarmState):
        self.realization.controller_state(np.ascontiguousarray(state.q), np.ascontiguousarray(state.qd), self._qc,
                                          self._qdc)
        return self._qc[:, :2], self._qdc[:, :2]

    def nominal(self, state: SwarmState, tau: np.ndarray):
        return tau[:, :2] / self.m_cmd, self._B


def unsaturated_wheels(realization):
    """The realization's wheel map without the torque limit (affine in τ at a fixed state)."""
    from icvs_mj.plants.mujoco.realization import heading_vectors, realize

    data = realization.data

    def wheels(q, qd, tau, u):
        h = np.empty((q.shape[0], 2))
        heading_vectors(q, h)
        realize(data.kind, h, qd, tau, data.offset, data.veh, math.inf, data.yaw_priority, u)

    return wheels


class Rows:
    """The constraint rows at one state, in the correction x = a - a_nom (2N,):  G x ≤ c."""

    __slots__ = ("G", "c", "is_torque", "names")

    def __init__(self, G, c, is_torque, names):
        self.G, self.c, self.is_torque, self.names = G, c, is_torque, names

    def residual(self, x: np.ndarray) -> np.ndarray:
        """G x - c: ≤ 0 where a row holds."""
        return self.G @ x - self.c


def distance_rows(p, v, a, i, j, other, D, sign, gamma):
    """Exponential-CBF rows for h = sign (‖p_i - o‖ - D), o = p_j (j ≥ 0) or ``other[k]`` (j < 0), vectorised
    over the rows.  Returns (coefficient of x_i (K, 2), c (K,), h (K,)); the coefficient of x_j is its negative."""
    pi, vi, ai = p[i], v[i], a[i]
    veh = j >= 0
    jj = np.where(veh, j, 0)
    pj = np.where(veh[:, None], p[jj], other)
    vj = np.where(veh[:, None], v[jj], 0.0)
    aj = np.where(veh[:, None], a[jj], 0.0)
    r, rd, rdd = pi - pj, vi - vj, ai - aj
    d = np.maximum(np.hypot(r[:, 0], r[:, 1]), MIN_DISTANCE)
    nrm = r / d[:, None]
    dd = np.einsum("ij,ij->i", nrm, rd)
    kappa = (np.einsum("ij,ij->i", rd, rd) - dd * dd) / d
    h = sign * (d - D)
    # ḧ + 2γḣ + γ²h ≥ 0 with ḧ = sign (n·(r̈_nom + x_i - x_j) + κ)
    c = sign * kappa + 2.0 * gamma * sign * dd + gamma * gamma * h + sign * np.einsum("ij,ij->i", nrm, rdd)
    return -sign[:, None] * nrm, c, h


class CBFFilter(Stage):
    """Exponential-CBF QP safety filter over all vehicles (see the module docstring)."""

    name = "cbf"
    passthrough = False

    def __init__(self, scenario):
        super().__init__(scenario)
        from icvs_mj.registry import QP_SOLVERS

        self.config = scenario.filter
        self.solve = QP_SOLVERS[self.config.solver]
        self.points = None
        self.n = scenario.n_vehicles
        self.reset(self.n)

    # -- set-up ------------------------------------------------------------------------------------------
    def bind(self, plant) -> None:
        """Take the plant's realization of τ: what the decision variable is (the module docstring)."""
        s, n = self.scenario, self.scenario.n_vehicles
        realization = getattr(plant, "realization", None)
        if realization is None:  # the analytic plant: τ is the reduced model's generalized force
            self.points = ReducedPoints(ReducedModel.of(s.nominal_vehicle, s.model.variant), n)
            self.limit = None
        else:
            wheels = unsaturated_wheels(realization) if self.config.torque_limits else None
            if realization.offset > 0:
                self.points = ControlPoints(realization, n, wheels)
            else:
                self.points = ReducedPoints(ReducedModel.of(s.nominal_vehicle, s.model.variant), n, wheels)
            self.limit = float(realization.limit)
        self._layout(n)

    def _layout(self, n: int) -> None:
        """Which rows exist (fixed for a run): their index arrays, bounds, gains and names."""
        s, f = self.scenario, self.config
        L = self.points.offset
        rv = s.vehicle.envelope_radius
        ii, jj = np.triu_indices(n, 1)
        nob = len(s.obstacles)
        oi = np.repeat(np.arange(n), nob)
        ok = np.tile(np.arange(nob), n)
        ring_i = np.arange(n)
        ring_j = (ring_i + 1) % n
        radii = s.obstacle_radii()
        d_obs = np.maximum(s.apf.do_min, radii + rv) + L + f.margin_obstacle
        lo = s.apf.d_min + 2 * L + f.margin_adjacent
        hi = s.apf.d_max - 2 * L - f.margin_adjacent
        if not lo < hi:
            raise ScenarioError(f"filter.margin_adjacent: {f.margin_adjacent:g} leaves no room between the ring rows' "
                                f"bounds (apf.d_min + 2L + margin = {lo:g} >= apf.d_max - 2L - margin = {hi:g}, "
                                f"L = {L:g})", field="filter.margin_adjacent", value=f.margin_adjacent)
        self.i = np.concatenate([ii, oi, ring_i, ring_i])
        self.j = np.concatenate([jj, np.full(oi.size, -1), ring_j, ring_j])
        self.other = np.zeros((self.i.size, 2))
        if nob:
            self.other[ii.size:ii.size + oi.size] = s.obstacle_centers()[ok]
        self.D = np.concatenate([np.full(ii.size, 2 * rv + 2 * L + f.margin_pair), d_obs[ok] if nob else [],
                                 np.full(n, lo), np.full(n, hi)])
        self.sign = np.concatenate([np.ones(ii.size + oi.size + n), -np.ones(n)])
        # robust rows: an unmodelled acceleration of norm ≤ δ per vehicle moves n·r̈ by up to 2δ (pair), δ (obstacle)
        self.robust = f.disturbance_bound * np.concatenate([np.full(ii.size, 2.0), np.ones(oi.size), np.full(2 * n, 2.0)])
        self.gamma = np.concatenate([np.full(ii.size, f.gain_pair), np.full(oi.size, f.gain_obstacle),
                                     np.full(2 * n, f.gain_adjacent)])
        names = ([f"pair ({a}, {b}) ≥ {2 * rv + 2 * L + f.margin_pair:g} m" for a, b in zip(ii, jj, strict=True)]
                 + [f"vehicle {a} - obstacle {b} ≥ {d_obs[b]:g} m" for a, b in zip(oi, ok, strict=True)]
                 + [f"ring pair ({k}, {(k + 1) % n}) ≥ {lo:g} m" for k in range(n)]
                 + [f"ring pair ({k}, {(k + 1) % n}) ≤ {hi:g} m" for k in range(n)])
        kinds = ([("pair", (int(a), int(b))) for a, b in zip(ii, jj, strict=True)]
                 + [("vehicle", int(a)) for a in oi] + [("pair", (k, (k + 1) % n)) for k in range(n)] * 2)
        if self.points.wheels is not None:
            names += [f"vehicle {i} wheel {w} {sgn}u ≤ {self.limit:g} N m" for i in range(n) for w in "LR"
                      for sgn in ("+", "-")]
            kinds += [("vehicle", i) for i in range(n) for _ in range(4)]
        self.names, self.kinds = names, kinds

    def reset(self, n: int) -> None:
        self._t: list[float] = []
        self._active: list[bool] = []
        self._infeasible: list[bool] = []
        self._correction: list[float] = []
        self._violation: list[float] = []
        self._events: list[Event] = []
        self._was_infeasible = False
        self.calls = 0

    # -- the stage ---------------------------------------------------------------------------------------
    def rows(self, state: SwarmState, tau_nominal: np.ndarray) -> tuple[Rows, np.ndarray]:
        """The rows at ``state`` around the nominal τ, and B (N, 3, 2) with τ = τ_nom + B x."""
        if self.points is None:
            raise RuntimeError("the cbf filter is not bound to a plant: the plant calls filter.bind(plant) "
                               "(Pipeline.bind) before a run")
        p, v = self.points.points(state)
        a, B = self.points.nominal(state, tau_nominal)
        n = p.shape[0]
        coef, c, _ = distance_rows(p, v, a, self.i, self.j, self.other, self.D, self.sign, self.gamma)
        c = c - self.robust
        m = coef.shape[0]
        G = np.zeros((m, 2 * n))
        r = np.arange(m)
        G[r, 2 * self.i] = coef[:, 0]
        G[r, 2 * self.i + 1] = coef[:, 1]
        veh = self.j >= 0
        G[r[veh], 2 * self.j[veh]] -= coef[veh, 0]
        G[r[veh], 2 * self.j[veh] + 1] -= coef[veh, 1]
        torque = np.zeros(m, dtype=bool)
        if self.points.wheels is not None:
            Gw, cw = self.wheel_rows(state, tau_nominal, B)
            G, c = np.vstack([G, Gw]), np.concatenate([c, cw])
            torque = np.concatenate([torque, np.ones(cw.size, dtype=bool)])
        return Rows(G, c, torque, self.names), B

    def wheel_rows(self, state: SwarmState, tau: np.ndarray, B: np.ndarray):
        """|u_w| ≤ limit as rows in x, scaled by 1/limit: u(x) = u_nom + J x per vehicle (affine, exact)."""
        n = tau.shape[0]
        q3 = np.ascontiguousarray(np.tile(state.q, (3, 1)))
        qd3 = np.ascontiguousarray(np.tile(state.qd, (3, 1)))
        taus = np.concatenate([tau, tau + B[:, :, 0], tau + B[:, :, 1]])
        u = np.zeros((3 * n, 2))
        self.points.wheels(q3, qd3, taus, u)
        u0 = u[:n]
        J = np.stack([u[n:2 * n] - u0, u[2 * n:] - u0], axis=-1)  # (N, 2 wheels, 2)
        G = np.zeros((4 * n, 2 * n))
        c = np.empty(4 * n)
        lim = self.limit
        for i in range(n):
            for w in range(2):
                k = 4 * i + 2 * w
                G[k, 2 * i:2 * i + 2] = J[i, w] / lim
                G[k + 1, 2 * i:2 * i + 2] = -J[i, w] / lim
                c[k] = 1.0 - u0[i, w] / lim
                c[k + 1] = 1.0 + u0[i, w] / lim
        return G, c

    def certify(self, state: SwarmState, tau_nominal: np.ndarray):
        """The filtered command at ``state``: (x (2N,), τ (N, 3), active, infeasible, violation, rows)."""
        rows, B = self.rows(state, tau_nominal)
        n = tau_nominal.shape[0]
        x = np.zeros(2 * n)
        if np.all(rows.c >= 0.0):  # the nominal command already satisfies every row
            return x, tau_nominal, False, False, 0.0, rows
        H = np.eye(2 * n)
        sol, ok = self.solve(H, np.zeros(2 * n), rows.G, rows.c)
        infeasible = True
        if ok and rows.residual(sol).max() <= self.config.tolerance:
            x, infeasible = sol, False
        else:
            x = self.least_violation(rows)
        tau = tau_nominal + np.einsum("nij,nj->ni", B, x.reshape(n, 2)) if x is not None else tau_nominal
        if x is None or not np.all(np.isfinite(tau)):  # the fallback's fallback: nominal τ
            x, tau = np.zeros(2 * n), tau_nominal
        viol = float(max(0.0, rows.residual(x).max()))
        return x, tau, True, infeasible, viol, rows

    def least_violation(self, rows: Rows):
        """The fallback: min ½‖x‖² + ½ Σ w_k s_k² s.t. G x - s ≤ c, s ≥ 0, with the wheel-torque rows kept hard
        (s = 0: the wheels can give no more, and x = the command that makes every wheel torque zero satisfies
        them, so the problem stays feasible); only if that fails are the torque rows relaxed too."""
        if np.any(rows.is_torque):
            hard = self._least_violation(rows, hard_torque=True)
            if hard is not None:
                return hard
        return self._least_violation(rows, hard_torque=False)

    def _least_violation(self, rows: Rows, hard_torque: bool):
        m, nx = rows.G.shape
        if hard_torque:
            soft = ~np.asarray(rows.is_torque)
            G_soft, c_soft = rows.G[soft], rows.c[soft]
            ms = int(soft.sum())
            H = np.diag(np.concatenate([np.ones(nx), np.full(ms, self.config.slack_weight)]))
            A = np.block([[G_soft, -np.eye(ms)], [np.zeros((ms, nx)), -np.eye(ms)],
                          [rows.G[~soft], np.zeros((m - ms, ms))]])
            b = np.concatenate([c_soft, np.zeros(ms), rows.c[~soft]])
            z, ok = self.solve(H, np.zeros(nx + ms), A, b)
            return z[:nx] if ok and np.all(np.isfinite(z)) else None
        w = np.where(rows.is_torque, TORQUE_SLACK_WEIGHT, self.config.slack_weight)
        H = np.diag(np.concatenate([np.ones(nx), w]))
        A = np.block([[rows.G, -np.eye(m)], [np.zeros((m, nx)), -np.eye(m)]])
        b = np.concatenate([rows.c, np.zeros(m)])
        z, ok = self.solve(H, np.zeros(nx + m), A, b)
        return z[:nx] if ok else None

    def filter(self, t: float, state: SwarmState, command, tau: np.ndarray) -> None:
        self.calls += 1
        tau_nominal = np.asarray(command.tau)
        x, out, active, infeasible, viol, rows = self.certify(state, tau_nominal)
        tau[...] = out
        self._t.append(float(t))
        self._active.append(active)
        self._infeasible.append(infeasible)
        self._correction.append(float(np.max(np.linalg.norm(out - tau_nominal, axis=1))) if active else 0.0)
        self._violation.append(viol)
        if infeasible and not self._was_infeasible:
            k = int(np.argmax(rows.residual(x)))
            kind, who = self.kinds[k]
            self._events.append(Event(
                float(t), "filter_infeasible",
                f"cbf filter: no command satisfies every row (QP infeasible or unsolved); fallback: the "
                f"least-violation command (wheel-torque rows relaxed first, CBF rows at weight "
                f"{self.config.slack_weight:g}); most violated: {rows.names[k]} by {viol:.3g}",
                vehicle=who if kind == "vehicle" else None, pair=who if kind == "pair" else None, value=viol))
        self._was_infeasible = infeasible

    def records(self) -> dict[str, np.ndarray]:
        """The per-call records since ``reset`` (their own time axis ``filter_t``)."""
        return {"filter_t": np.asarray(self._t, dtype=float),
                "filter_active": np.asarray(self._active, dtype=bool),
                "filter_infeasible": np.asarray(self._infeasible, dtype=bool),
                "filter_correction": np.asarray(self._correction, dtype=float),
                "filter_violation": np.asarray(self._violation, dtype=float)}

    def events(self) -> list[Event]:
        return list(self._events)


def sample_problems(n: int = 4, count: int = 200, seed: int = 0):
    """Active QPs of the filter at random states near the paper's set-up (for the solver measurement): a ring
    of ``n`` vehicles with random velocities and nominal accelerations on the analytic plant's rows."""
    from icvs_mj.resources import scenario_path
    from icvs_mj.scenario import load_scenario

    s = load_scenario(scenario_path("paper"))
    s = ring_scenario(s, n)
    f = CBFFilter(s)
    f.bind(object())
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        q, qd, tau = random_state(s, rng)
        rows, _ = f.rows(SwarmState(q, qd), tau)
        if np.any(rows.c < 0):
            out.append((np.eye(2 * n), np.zeros(2 * n), rows.G, rows.c))
    return out


def ring_scenario(s, n: int):
    """``s`` with ``n`` vehicles on a ring of adjacent distance 4 m about the first reference point."""
    import dataclasses

    R = 4.0 / (2 * math.sin(math.pi / n))
    c = s.reference.points[0]
    poses = tuple((c[0] + R * math.cos(-2 * math.pi * k / n), c[1] + R * math.sin(-2 * math.pi * k / n), 0.0)
                  for k in range(n))
    unc = dataclasses.replace(s.uncertainty, amplitude=tuple(s.uncertainty.amplitude[k % 4] for k in range(n)),
                              kind=tuple(s.uncertainty.kind[k % 4] for k in range(n)))
    return dataclasses.replace(s, vehicles=dataclasses.replace(s.vehicles, poses=poses), uncertainty=unc)


def random_state(s, rng):
    """A random swarm state near the scenario's start (positions jittered by up to 1.5 m, speeds up to 3 m/s)
    and a random nominal τ (up to 400 N): many rows close to or past active."""
    q0 = s.q0()
    n = q0.shape[0]
    q = q0 + np.column_stack([rng.uniform(-1.5, 1.5, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    qd = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-1, 1, n)])
    tau = rng.uniform(-400, 400, (n, 3))
    return q, qd, tau
