"""Issue 11: the swarm family (rings of N vehicles on the paper course) and the traction-aware demand shaping."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from icvs_mj.control.traction import feasible_fraction, shape_demands, traction_constants, wheel_loads
from icvs_mj.metrics import pair_distances
from icvs_mj.plants.mujoco.realization import sampled_gain_limit
from icvs_mj.runner import simulate
from icvs_mj.studies.family import Member, family_scenario, ring_poses

K = traction_constants(50.0, 0.3, 12.5, 0.08, 0.35, 0.0048, 111.5, 1.0, 0.8, 20.0, 50.0, 0.3)


def _fits(ax, ay, c, s, v, w, k=K, tol=1e-9):
    FL, FR, lam, uL, uR = wheel_loads(ax, ay, c, s, v, w, k)
    return (FL ** 2 + lam ** 2 / 4 <= k[0] ** 2 * (1 + tol) and FR ** 2 + lam ** 2 / 4 <= k[1] ** 2 * (1 + tol)
            and abs(uL) <= 20 + 1e-9 and abs(uR) <= 20 + 1e-9)


def test_feasible_fraction_is_the_edge_of_the_friction_circle():
    rng = np.random.default_rng(1)
    for _ in range(200):
        psi, v, w = rng.uniform(-3, 3), rng.uniform(-1, 1.5), rng.uniform(-0.5, 0.5)
        c, s = math.cos(psi), math.sin(psi)
        dx, dy = rng.normal(0, 5, 2)
        frac = feasible_fraction(0.0, 0.0, dx, dy, c, s, v, w, K)
        if frac < 0:
            assert not _fits(0.0, 0.0, c, s, v, w)
            continue
        assert _fits(frac * dx, frac * dy, c, s, v, w)
        if frac < 1:  # a little more does not fit
            assert not _fits((frac + 1e-6) * dx, (frac + 1e-6) * dy, c, s, v, w, tol=0.0)


def test_shaping_keeps_the_barrier_part_and_cuts_the_attraction_first():
    q = np.zeros((1, 3))
    qd = np.zeros((1, 3))
    mu_b = np.array([[0.5, 0.0]])
    d1 = np.array([[0.5, 0.0]])
    d2 = np.array([[50.0, 0.0]])  # far beyond the tires
    mu, frac = np.zeros((1, 2)), np.zeros((1, 3))
    assert shape_demands(q, qd, mu_b, d1, d2, K, mu, frac) == 0
    assert frac[0, 0] == 1.0 and frac[0, 1] == 1.0 and 0.0 < frac[0, 2] < 0.1
    assert mu[0, 0] > 1.0 and _fits(mu[0, 0], mu[0, 1], 1.0, 0.0, 0.0, 0.0)


def test_sampled_gain_limit_is_margin_over_period_minus_k_beta():
    s = family_scenario(Member(3), horizon=1.0)
    assert sampled_gain_limit(s) == math.inf  # the default: off
    import dataclasses

    s1 = dataclasses.replace(s, mujoco=dataclasses.replace(s.mujoco, sampled_gain_margin=1.0))
    assert sampled_gain_limit(s1) == pytest.approx(1.0 / s.mujoco.control_period - s.control.k_beta / s.control.P)


@pytest.mark.parametrize("n", [3, 5, 8, 12, 16])
def test_ring_starts_keep_clear_of_the_obstacles(n):
    s = family_scenario(Member(n, disturbance=2.0), horizon=1.0)
    q = s.q0()
    d = np.linalg.norm(q[:, None, :2] - s.obstacle_centers()[None], axis=-1)
    assert len(s.obstacles) == 3 and d.min() > s.apf.do_min
    adj = np.linalg.norm(q[:, :2] - np.roll(q[:, :2], -1, axis=0), axis=1)
    np.testing.assert_allclose(adj, 4.0, rtol=1e-12)
    table2 = ((2.0, 1.5, 0.40), (1.6, 2.0, 0.35), (2.2, 1.8, 0.45), (1.8, 2.4, 0.50))
    assert s.uncertainty.amplitude == tuple(tuple(2.0 * a for a in table2[k % 4]) for k in range(n))
    assert ring_poses(s, n, s.obstacles) == tuple(tuple(p) for p in s.vehicles.poses)


def _safety(result, s):
    q = result.arrays["q"]
    d_adj = result.arrays["d_adj"]
    return (result.meta["completed"], float(pair_distances(q).min()), float(d_adj.min()), float(d_adj.max()))


# the horizon passes the first obstacle (x = 15 m): p_a reaches it at about 9 s
RING_HORIZON = 14.0


def formation_options(s):
    """The named options that make the rings of N ≥ 6 hold on MuJoCo (docs/mujoco-vehicle.md, section 7.3):
    each vehicle attracted to its own slot, Eq. 8's cohesion on ring neighbours only, the repulsion held
    inside d̲ + 0.3 m, and demand shaping at ρ = 0.8."""
    return dataclasses.replace(
        s, apf=dataclasses.replace(s.apf, attraction="slots", cohesion="adjacent", repulsion_hold=0.3),
        mujoco=dataclasses.replace(s.mujoco, traction_utilisation=0.8))


# N = 8 and 12 run on the ``clear`` obstacles: the paper's curve passes 6 m from each obstacle centre, which
# leaves no room for a ring of circumradius ≥ 4 m (N ≥ 6) outside d̲_o = 4 m (docs/family.md: with these
# options rings of N ≥ 6 touch an obstacle on the paper's course at 14-51 s)
@pytest.mark.parametrize("controller", ["arc", "lqr"])
@pytest.mark.parametrize("n,obstacles", [(3, "paper"), (5, "paper"), (8, "clear"), (12, "clear")])
def test_mujoco_ring_family_keeps_every_pair_apart(n, obstacles, controller):
    s = formation_options(family_scenario(Member(n, obstacles=obstacles), horizon=RING_HORIZON))
    r = simulate(s, "mujoco", controller)
    completed, pair_min, adj_min, adj_max = _safety(r, s)
    assert completed, [e.message for e in r.events]
    assert not any(e.kind == "collision" for e in r.events)
    assert pair_min > 2 * s.vehicle.envelope_radius
    assert s.apf.d_min < adj_min and adj_max < s.apf.d_max
    assert float(np.nanmin(r.arrays["d_obs"])) > s.apf.do_min


@pytest.mark.xfail(strict=True, reason="measured limit (issue 11): with the paper's guidance (one attraction point, "
                                       "Eq. 8's cohesion over every pair) an 8-ring is pulled toward its centre "
                                       "and two non-adjacent vehicles meet (5.3 s); formation_options() holds it")
def test_mujoco_ring_of_8_with_the_paper_guidance_fails():
    s = family_scenario(Member(8, obstacles="clear"), horizon=RING_HORIZON)
    r = simulate(s, "mujoco", "arc")
    completed, pair_min, adj_min, adj_max = _safety(r, s)
    assert completed and pair_min > 2 * s.vehicle.envelope_radius and s.apf.d_min < adj_min and adj_max < s.apf.d_max


def test_low_friction_commands_stay_inside_the_friction_circle_and_wheels_roll():
    s = family_scenario(Member(3, friction=0.3), horizon=RING_HORIZON)
    s = dataclasses.replace(s, mujoco=dataclasses.replace(s.mujoco, traction_utilisation=0.8))  # opt-in shaping
    r = simulate(s, "mujoco", "arc")
    assert r.meta["completed"]
    a = r.arrays
    slip = np.abs(a["wheel_slip"])
    assert np.percentile(slip, 99) < 0.01
    # the logged command c̈ = τ_xy / m̄ at the logged control-point state fits ρ μ N of every wheel
    k = traction_constants(50.0, 0.3, 12.5, 0.08, 0.35, 0.0048, 111.5, 0.3, s.mujoco.traction_utilisation, 20.0,
                           50.0, s.mujoco.lookahead)
    m = s.nominal_vehicle.mass
    worst = 0.0
    for t_k in range(0, len(a["t"]), 10):
        for i in range(s.n_vehicles):
            psi = a["q"][t_k, i, 2]
            c, sn = math.cos(psi), math.sin(psi)
            v = c * a["qd"][t_k, i, 0] + sn * a["qd"][t_k, i, 1]
            FL, FR, lam, _, _ = wheel_loads(a["tau"][t_k, i, 0] / m, a["tau"][t_k, i, 1] / m, c, sn, v,
                                            a["qd"][t_k, i, 2], k)
            worst = max(worst, math.hypot(FL, lam / 2) / k[0], math.hypot(FR, lam / 2) / k[1])
    assert worst <= 1.0 + 1e-6


@pytest.mark.parametrize("formation", [False, True])
@pytest.mark.parametrize("n", [3, 5, 8, 12])
def test_analytic_plant_completes_the_family(n, formation):
    s = family_scenario(Member(n, disturbance=2.0), horizon=6.0)
    if formation:
        s = formation_options(s)
    r = simulate(s, "analytic", "arc")
    assert r.meta["completed"], [e.message for e in r.events]
    if formation:  # the same options keep every pair apart on the reduced model too
        completed, pair_min, adj_min, adj_max = _safety(r, s)
        assert pair_min > s.apf.d_min and s.apf.d_min < adj_min and adj_max < s.apf.d_max
