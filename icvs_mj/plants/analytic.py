"""The analytic plant: the perturbed reduced model (Eqs. 23, 65-69, Table 2) integrated with scipy.

The state is y = [q (N×3), q̇ (N×3), α (N), W^β (N), W^d (N)] (α stays constant for LQR and nominal
control; W^β_i = ∫|β_i| dt of Eq. 72 and W^d_k = ∫|d_k - d_f| dt of Eq. 73 are quadratures integrated by the
solver itself, so the metrics do not depend on the output sampling); the
right-hand side evaluates the controller on the nominal model and the plant on the perturbed one,
M(q, t) q̈ + C(q, q̇, t) q̇ = τ + Ω(t), with m(t), I(t) of Eq. 69 and Ω of Table 2.  The integrator is a
stiff scipy method (default BDF, the closest to the paper's ode15s) with the scenario's tolerances, stepped
by hand so that an interrupted run keeps what it computed.

The run stops, with an event, when a ring distance reaches the barrier's bound (the arctanh argument
reaches ±1), when the solver fails, or when the state stops being finite.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit
from scipy.integrate import BDF, LSODA, Radau
from scipy.optimize import brentq

from icvs_mj.control.controller import _SPA, _SPF, _SPR, _SPV, Controller, control_kernel
from icvs_mj.control.model import disturbance, reduced_accelerations, variation_factors
from icvs_mj.control.spacing import reference_distance
from icvs_mj.plants.base import (
    CommandLog,
    Progress,
    assemble,
    base_meta,
    budget_event,
    collision_events,
    samples,
)
from icvs_mj.result import Event, RunResult
from icvs_mj.scenario import Scenario

METHODS = {"BDF": BDF, "Radau": Radau, "LSODA": LSODA}
#: what a scipy step raises instead of reporting failure when the state or its Jacobian is not finite
SOLVER_ERRORS = (ArithmeticError, ValueError)


@njit(cache=True)
def _rhs_kernel(t, y, n, prm, kinds, obstacles, ref_xs, ref_dxs, ref_c, ref_dc, plant, dist_amp, dist_cos,
                work, cmd3, cmd1, fbuf, dy):
    """dy/dt of the closed loop.  plant = [m̄, Ī, ℓ, sign23, coupling, mass_var, inertia_var, var_freq,
    dist_freq]."""
    q = y[:3 * n].reshape((n, 3))
    qd = y[3 * n:6 * n].reshape((n, 3))
    alpha = y[6 * n:7 * n]
    control_kernel(t, q, qd, alpha, prm, kinds, obstacles, ref_xs, ref_dxs, ref_c, ref_dc, cmd3[0], cmd3[1],
                   cmd3[2], cmd3[3], cmd3[4], cmd1[0], cmd1[1], cmd1[2], fbuf, cmd1[3], cmd1[4], work)
    km, ki = variation_factors(t, plant[5], plant[6], plant[7])
    omega = cmd3[5]
    disturbance(t, plant[8], dist_amp, dist_cos, omega)
    qdd = dy[3 * n:6 * n].reshape((n, 3))
    reduced_accelerations(q, qd, cmd3[0], plant[0] * km, plant[1] * ki, plant[2], plant[3], plant[4], omega, qdd)
    dy[:3 * n] = y[3 * n:6 * n]
    dy[6 * n:7 * n] = cmd1[0]
    df = reference_distance(t, kinds[1], prm[_SPV], prm[_SPA], prm[_SPF], prm[_SPR])[0]
    for i in range(n):
        dy[7 * n + i] = abs(cmd1[1, i])
        dy[8 * n + i] = abs(cmd1[4, i] - df)


@njit(cache=True)
def ring_margin(y, n, df, ebar):
    """ē - max_k |d_k - d_f| over the ring pairs of the state vector y: > 0 inside the barrier's bounds.
    Returns (margin, pair with the smallest margin, its distance)."""
    worst = -1.0
    kk = 0
    dk = 0.0
    for k in range(n):
        j = k + 1 if k + 1 < n else 0
        d = math.hypot(y[3 * k] - y[3 * j], y[3 * k + 1] - y[3 * j + 1])
        e = abs(d - df)
        if e > worst:
            worst, kk, dk = e, k, d
    return ebar - worst, kk, dk


STATE_PARTS = ("q", "qd", "alpha", "W_beta", "W_d")


def nonfinite_event(t: float, y: np.ndarray, n: int) -> Event:
    """The "nonfinite" event of the first non-finite entry of the state vector y (see the module docstring)."""
    i = int(np.flatnonzero(~np.isfinite(y))[0])
    if i < 6 * n:
        part, vehicle = STATE_PARTS[i // (3 * n)], (i % (3 * n)) // 3
        what = f"{part}[{('x', 'y', 'psi')[i % 3]}]"
    else:
        part, vehicle = STATE_PARTS[2 + (i - 6 * n) // n], (i - 6 * n) % n
        what = part
    return Event(t, "nonfinite", f"the state became non-finite: {what} of vehicle {vehicle} is {y[i]}",
                 vehicle=vehicle, value=None)


class AnalyticPlant:
    """Integrates the closed loop of the paper's reduced model with ``scipy.integrate.solve_ivp``."""

    name = "analytic"

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        n = scenario.n_vehicles
        v, unc = scenario.vehicle, scenario.uncertainty
        from icvs_mj.control.model import VARIANTS

        sign23, coupling = VARIANTS[scenario.model.variant]
        self.plant = np.array([v.mass, v.inertia, v.com_offset, sign23, coupling,
                               unc.mass_variation, unc.inertia_variation, unc.variation_frequency,
                               unc.disturbance_frequency])
        if unc.amplitude:
            self.dist_amp = np.array(unc.amplitude, dtype=float)
            self.dist_cos = np.array([[k == "cos" for k in row] for row in unc.kind], dtype=np.bool_)
        else:
            self.dist_amp = np.zeros((n, 3))
            self.dist_cos = np.zeros((n, 3), dtype=np.bool_)
        self.nfev = 0

    def make_controller(self, controller: str | None = None) -> Controller:
        """The paper's controller on the scenario as written."""
        return Controller(self.scenario, controller)

    def rhs_function(self, controller: Controller):
        """The closed-loop right-hand side f(t, y) for solve_ivp (allocates only the returned dy)."""
        n = self.scenario.n_vehicles
        work = np.zeros_like(controller._work)
        cmd3 = np.zeros((6, n, 3))
        cmd1 = np.zeros((5, n))
        fbuf = np.zeros((n, 2))
        r = controller.reference
        args = (n, controller.params, controller.kinds, controller.obstacles, r.xs, r.dxs, r.coeffs, r.dcoeffs,
                self.plant, self.dist_amp, self.dist_cos, work, cmd3, cmd1, fbuf)

        def rhs(t, y):
            self.nfev += 1
            y = np.ascontiguousarray(y)  # the solver's finite-difference Jacobian passes column views
            dy = np.empty_like(y)
            _rhs_kernel(t, y, *args, dy)
            return dy

        return rhs

    def initial_state(self, controller: Controller) -> np.ndarray:
        s = self.scenario
        n = s.n_vehicles
        return np.concatenate([s.q0().ravel(), s.qd0().ravel(), controller.alpha0(), np.zeros(2 * n)])

    def integrate(self, controller: Controller, progress: Progress | None = None):
        """Step the scipy solver to the horizon, sampling its dense output on the output grid.

        Returns (t, y, events, status) with status "completed", "barrier", "solver", "nonfinite" or
        "interrupted".  Stepping by hand (rather than ``solve_ivp``) keeps every finished step when the run
        is interrupted and lets the barrier event be located on the dense output.
        """
        s = self.scenario
        sim = s.simulation
        n = s.n_vehicles
        ebar = s.spacing.error_bound
        method = METHODS[sim.solver]

        def margin(t, y):  # > 0 while every ring distance is inside the barrier's bounds
            return ring_margin(y, n, controller.reference_distance(t)[0], ebar)[0]

        t_out = samples(sim.horizon, sim.output_dt)
        ys = np.empty((len(t_out), self.initial_state(controller).size))
        ys[0] = self.initial_state(controller)
        k = 1  # next output sample to fill
        events: list[Event] = []
        status = "completed"
        self.nfev = 0
        deadline = time.perf_counter() + sim.wall_time_limit
        try:
            with np.errstate(all="ignore"):
                try:
                    solver = method(self.rhs_function(controller), 0.0, ys[0].copy(), sim.horizon, rtol=sim.rtol,
                                    atol=sim.atol, max_step=sim.max_step)
                except SOLVER_ERRORS as exc:
                    status = "solver"
                    events.append(Event(0.0, "solver", f"{sim.solver} could not start: {type(exc).__name__}: {exc}"))
                    return t_out[:k], ys[:k], events, status
                while solver.status == "running":
                    t_old = solver.t
                    try:
                        msg = solver.step()
                    except SOLVER_ERRORS as exc:  # e.g. lu_factor of a non-finite Newton matrix
                        solver.status, msg = "failed", f"{type(exc).__name__}: {exc}"
                    if solver.status == "failed":
                        status = "solver"
                        events.append(Event(float(t_old), "solver", f"{sim.solver} failed at t = {t_old:.6g} s: "
                                            f"{msg}"))
                        break
                    if not np.all(np.isfinite(solver.y)):
                        status = "nonfinite"
                        events.append(nonfinite_event(float(solver.t), solver.y, n))
                        break
                    dense = solver.dense_output()
                    t_new = solver.t
                    if margin(t_new, solver.y) <= 0.0:
                        te = brentq(lambda tt: margin(tt, dense(tt)), t_old, t_new, xtol=1e-12) \
                            if margin(t_old, dense(t_old)) > 0 else t_old
                        _, kk, dk = ring_margin(dense(te), n, controller.reference_distance(te)[0], ebar)
                        events.append(Event(float(te), "barrier", f"ring pair ({kk}, {(kk + 1) % n}) reached the "
                                            f"barrier bound (d = {dk:.4f} m, |d - d_f| = ē = {ebar:g} m): the "
                                            "arctanh argument hit ±1, where the model is undefined",
                                            pair=(kk, (kk + 1) % n), value=float(dk)))
                        status = "barrier"
                        t_new = te
                    while k < len(t_out) and t_out[k] <= t_new:
                        ys[k] = dense(t_out[k])
                        k += 1
                    if status == "barrier":
                        break
                    if progress:
                        progress(t_new / sim.horizon)
                    if time.perf_counter() > deadline:
                        status = "budget"
                        events.append(budget_event(t_new, sim.wall_time_limit))
                        break
        except KeyboardInterrupt:
            status = "interrupted"
            events.append(Event(float(t_out[k - 1]), "interrupted", "the run was interrupted (Ctrl-C); the result "
                                "holds what was computed up to here"))
        return t_out[:k], ys[:k], events, status

    def run(self, controller: Controller, *, progress: Progress | None = None) -> RunResult:
        s = self.scenario
        sim = s.simulation
        n = s.n_vehicles
        start = time.perf_counter()
        t, y, events, status = self.integrate(controller, progress)
        wall = time.perf_counter() - start
        q = y[:, :3 * n].reshape(-1, n, 3)
        qd = y[:, 3 * n:6 * n].reshape(-1, n, 3)
        alpha = y[:, 6 * n:7 * n]
        integrals = {"W_beta_cum": y[:, 7 * n:8 * n], "W_d_cum": y[:, 8 * n:9 * n]}
        log = CommandLog(len(t), n)
        cmd = controller.new_command()
        for k in range(len(t)):
            controller.compute_into(float(t[k]), q[k], qd[k], alpha[k], cmd)
            log.store(k, cmd)
        arrays = assemble(s, controller, t, q, qd, alpha, log.truncate(len(t)), extra=integrals)
        events += collision_events(s, t, q)
        meta = base_meta(s, self.name, controller)
        meta.update(completed=status == "completed", status=status, interrupted=status == "interrupted",
                    solver=sim.solver, nfev=int(self.nfev), integration_wall_time_s=wall, t_end=float(t[-1]))
        return RunResult(arrays, meta, sorted(events, key=lambda e: e.time))
