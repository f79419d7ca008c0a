"""Metrics of a run (Eqs. 72-73 and the safety figures), computed from a :class:`RunResult` only.

Every number written here is finite: a quantity that cannot be computed (e.g. no obstacles) is ``None``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .result import RunResult
from .scenario import Scenario

#: the swarm's centroid must end this close to the reference curve's end point for the course to count
COURSE_END_RADIUS = 5.0


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def accumulated_constraint_error(result: RunResult) -> np.ndarray:
    """W_i^β = ∫_0^T |ψ̇_i + λ_a (ψ_i - ψ_i^a)| dt (Eq. 72), per vehicle, from the plant's own quadrature."""
    return result.arrays["W_beta_cum"][-1]


def averaged_distance_error(result: RunResult) -> float:
    """W̄_d = 1/(N T) Σ_k ∫_0^T |d_k - d_f| dt (Eq. 73) over the ring pairs, T the simulated time."""
    wd = result.arrays["W_d_cum"][-1]
    T = float(result.arrays["t"][-1])
    return float(np.sum(wd) / (wd.size * T)) if T > 0 else float("nan")


def activation_count(result: RunResult, activation_radius: float) -> np.ndarray:
    """Number of vehicles within the obstacle activation radius d̄_o of any obstacle, over time (Fig. 6d)."""
    d_obs = result.arrays["d_obs"]
    if d_obs.shape[-1] == 0:
        return np.zeros(d_obs.shape[0], dtype=int)
    return np.sum(np.any(d_obs < activation_radius, axis=-1), axis=-1)


def pair_distances(q: np.ndarray) -> np.ndarray:
    """All vehicle-pair distances over time, shape (K, N(N-1)/2)."""
    p = q[..., :2]
    i, j = np.triu_indices(p.shape[1], 1)
    return np.linalg.norm(p[:, i] - p[:, j], axis=-1)


def time_outside(t: np.ndarray, outside: np.ndarray) -> float:
    """Time during which the boolean series ``outside`` (K,) holds (sample-and-hold)."""
    if t.size < 2:
        return 0.0
    return float(np.sum(np.diff(t) * outside[:-1]))


def compute_metrics(result: RunResult, scenario: Scenario) -> dict[str, Any]:
    """The metrics.json content for one run."""
    a = result.arrays
    t = a["t"]
    W = accumulated_constraint_error(result)
    apf, sp = scenario.apf, scenario.spacing
    d_adj = a["d_adj"]
    d_f = a["d_f"]
    d_obs = a["d_obs"]
    pairs = pair_distances(a["q"])
    lo, hi = d_f - sp.error_bound, d_f + sp.error_bound
    outside_barrier = np.any((d_adj <= lo[:, None]) | (d_adj >= hi[:, None]), axis=1)
    outside_apf = np.any((d_adj <= apf.d_min) | (d_adj >= apf.d_max), axis=1)
    per_obstacle = [_f(d_obs[:, :, k].min()) for k in range(d_obs.shape[-1])]
    centroid_end = a["q"][-1, :, :2].mean(axis=0)
    ref = scenario.reference
    pts = np.asarray(ref.points, dtype=float)
    coeffs = np.polyfit(pts[:, 0], pts[:, 1], len(pts) - 1 if ref.degree is None else ref.degree)
    end = np.array([pts[-1, 0], np.polyval(coeffs, pts[-1, 0])])  # where p_a(t) comes to rest
    m: dict[str, Any] = {
        "scenario": scenario.name,
        "plant": result.meta.get("plant"),
        "controller": result.meta.get("controller"),
        "model": result.meta.get("model"),
        "n_vehicles": scenario.n_vehicles,
        "completed": bool(result.meta.get("completed", False)),
        "t_end": _f(t[-1]) if t.size else 0.0,
        "W_beta": [_f(w) for w in W],
        "W_beta_mean": _f(np.mean(W)),
        "W_d": _f(averaged_distance_error(result)),
        "min_obstacle_distance": _f(d_obs.min()) if d_obs.size else None,
        "min_obstacle_distance_per_obstacle": per_obstacle,
        "min_pair_distance": _f(pairs.min()),
        "adjacent_distance_min": _f(d_adj.min()),
        "adjacent_distance_max": _f(d_adj.max()),
        "time_outside_barrier_bounds_s": time_outside(t, outside_barrier),
        "time_outside_apf_bounds_s": time_outside(t, outside_apf),
        "max_active_vehicles": int(activation_count(result, apf.do_max).max()) if t.size else 0,
        "centroid_end_distance": _f(np.linalg.norm(centroid_end - end)),
        "course_completed": bool(result.meta.get("completed", False)
                                 and np.linalg.norm(centroid_end - end) < COURSE_END_RADIUS
                                 and not any(e.kind == "collision" for e in result.events)),
        "max_wheel_torque": _f(np.abs(a["u"]).max()) if a["u"].size else None,
        "safety": {
            "obstacle_clearance_held": bool(d_obs.size == 0 or d_obs.min() > apf.do_min),
            "pair_clearance_held": bool(pairs.min() > apf.d_min),
            "adjacent_bounds_held": bool(not outside_apf.any()),
        },
        "events": [e.to_dict() for e in result.events],
        "wall_time_s": _f(result.meta.get("wall_time_s", float("nan"))),
    }
    for key in ("nfev", "solver", "realization"):
        if key in result.meta:
            m[key] = result.meta[key]
    if "W_beta_ctrl_cum" in a:  # MuJoCo: β against the controller's own (regularised) heading reference
        m["W_beta_ctrl"] = [_f(w) for w in a["W_beta_ctrl_cum"][-1]]
        m["W_beta_ctrl_mean"] = _f(np.mean(a["W_beta_ctrl_cum"][-1]))
    if "wheel_slip" in a:
        m["max_wheel_slip"] = _f(np.abs(a["wheel_slip"]).max())
        m["max_lateral_slip_speed"] = _f(np.abs(a["lateral_slip"]).max())
        m["barrier_events"] = [e.to_dict() for e in result.events if e.kind == "barrier"]
    return m
