"""Metrics of a run (Eqs. 72-73 and the safety figures), computed from a :class:`RunResult` only.

Every number written here is finite: a quantity that cannot be computed (e.g. no obstacles) is ``None``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from icvs_mj.result import RunResult
from icvs_mj.scenario import Scenario

#: the swarm's centroid must end this close to the reference curve's end point for the course to count
COURSE_END_RADIUS = 5.0


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _min(a: np.ndarray) -> float | None:
    """The smallest finite entry of ``a``; None when there is none (an empty run, or only non-finite)."""
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.min()) if a.size else None


def _max(a: np.ndarray) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _last(a: np.ndarray) -> np.ndarray:
    """The last sample of ``a`` (K, ...), NaN for a run without samples."""
    return a[-1] if len(a) else np.full(a.shape[1:], np.nan)


def accumulated_constraint_error(result: RunResult) -> np.ndarray:
    """W_i^β = ∫_0^T |ψ̇_i + λ_a (ψ_i - ψ_i^a)| dt (Eq. 72), per vehicle, from the plant's own quadrature."""
    return _last(result.arrays["W_beta_cum"])


def averaged_distance_error(result: RunResult) -> float:
    """W̄_d = 1/(N T) Σ_k ∫_0^T |d_k - d_f| dt (Eq. 73) over the ring pairs, T the simulated time."""
    wd = _last(result.arrays["W_d_cum"])
    T = float(result.arrays["t"][-1]) if result.arrays["t"].size else 0.0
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
    per_obstacle = [_min(d_obs[:, :, k]) for k in range(d_obs.shape[-1])]
    centroid_end = _last(a["q"])[:, :2].mean(axis=0)
    min_obstacle, min_pair = _min(d_obs), _min(pairs)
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
        "W_beta_mean": _f(np.mean(W)) if W.size else None,
        "W_d": _f(averaged_distance_error(result)),
        "min_obstacle_distance": min_obstacle,
        "min_obstacle_distance_per_obstacle": per_obstacle,
        "min_pair_distance": min_pair,
        "adjacent_distance_min": _min(d_adj),
        "adjacent_distance_max": _max(d_adj),
        "time_outside_barrier_bounds_s": time_outside(t, outside_barrier),
        "time_outside_apf_bounds_s": time_outside(t, outside_apf),
        "max_active_vehicles": int(activation_count(result, apf.do_max).max()) if t.size else 0,
        "centroid_end_distance": _f(np.linalg.norm(centroid_end - end)),
        "course_completed": bool(result.meta.get("completed", False)
                                 and np.linalg.norm(centroid_end - end) < COURSE_END_RADIUS
                                 and not any(e.kind == "collision" for e in result.events)),
        "max_wheel_torque": _max(np.abs(a["u"])),
        "safety": {
            "obstacle_clearance_held": bool(min_obstacle is None or min_obstacle > apf.do_min),
            "pair_clearance_held": bool(min_pair is None or min_pair > apf.d_min),
            "adjacent_bounds_held": bool(not outside_apf.any()),
        },
        "events": [e.to_dict() for e in result.events],
        "wall_time_s": _f(result.meta.get("wall_time_s", float("nan"))),
    }
    for key in ("nfev", "solver", "realization"):
        if key in result.meta:
            m[key] = result.meta[key]
    if "W_beta_ctrl_cum" in a:  # MuJoCo: β against the controller's own (regularised) heading reference
        w_ctrl = _last(a["W_beta_ctrl_cum"])
        m["W_beta_ctrl"] = [_f(w) for w in w_ctrl]
        m["W_beta_ctrl_mean"] = _f(np.mean(w_ctrl)) if w_ctrl.size else None
    if "wheel_slip" in a:
        slip = np.abs(a["wheel_slip"])
        m["max_wheel_slip"] = _max(slip)
        m["wheel_slip_p99"] = _f(np.percentile(slip, 99)) if slip.size else None
        m["time_wheel_slip_over_10pct_s"] = time_outside(t, np.any(slip > 0.1, axis=(1, 2)))
        m["max_lateral_slip_speed"] = _max(np.abs(a["lateral_slip"]))
        m["barrier_events"] = [e.to_dict() for e in result.events if e.kind == "barrier"]
    return m
