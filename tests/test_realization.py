"""The realizations' maps from τ to wheel torques, checked against the vehicle model they rely on."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SCENARIOS

from icvs_mj.control.model import input_matrix
from icvs_mj.plants.mujoco.realization import LookaheadRealization, PaperRealization, saturate
from icvs_mj.plants.mujoco.vehicle import NonholonomicVehicle
from icvs_mj.scenario import load_scenario

VEHICLE = NonholonomicVehicle(mass=50.0, inertia=12.5, com_offset=0.3, wheel_radius=0.08, half_track=0.35,
                              wheel_spin_inertia=0.0048)


def rolling_state(rng, n=4):
    """Axle states that satisfy the no-lateral-slip constraint: ṗ = v h."""
    q = np.c_[rng.normal(0, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    v, w = rng.normal(0, 1.5, n), rng.normal(0, 1.0, n)
    qd = np.c_[v * np.cos(q[:, 2]), v * np.sin(q[:, 2]), w]
    return q, qd, v, w


def test_lookahead_map_reproduces_the_commanded_control_point_acceleration():
    """Unsaturated, the torques the lookahead realization computes give, through the exact nonholonomic
    model, c̈ = (v̇ - Lω²) h + (vω + Lω̇) h⊥ equal to the commanded τ_xy / m̄."""
    s = load_scenario(SCENARIOS / "paper.toml", ["mujoco.torque_limit=1e9"])
    real = LookaheadRealization(s, VEHICLE)
    L, m = real.offset, s.vehicle.mass
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, qd, v, w = rolling_state(rng)
        c_dd = rng.normal(0, 2.0, (4, 2))
        tau = np.c_[m * c_dd, rng.normal(0, 10, 4)]  # the ψ component is not used by this realization
        u = np.zeros((4, 2))
        real.wheel_torques(q, qd, tau, u)
        vdot, wdot = VEHICLE.accelerations(v, w, u[:, 0], u[:, 1])
        h = np.c_[np.cos(q[:, 2]), np.sin(q[:, 2])]
        hp = np.c_[-h[:, 1], h[:, 0]]
        got = (vdot - L * w * w)[:, None] * h + (v * w + L * wdot)[:, None] * hp
        np.testing.assert_allclose(got, c_dd, rtol=1e-10, atol=1e-10)


def test_paper_map_is_the_pseudo_inverse_of_eq68():
    s = load_scenario(SCENARIOS / "paper.toml", ["mujoco.torque_limit=1e9"])
    real = PaperRealization(s, VEHICLE)
    rng = np.random.default_rng(1)
    q, qd, _, _ = rolling_state(rng)
    tau = rng.normal(0, 30, (4, 3))
    u = np.zeros((4, 2))
    real.wheel_torques(q, qd, tau, u)
    for i in range(4):
        T = input_matrix(VEHICLE.wheel_radius, VEHICLE.half_track, q[i, 2])
        np.testing.assert_allclose(u[i], np.linalg.pinv(T) @ tau[i], rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("uL, uR", [(30.0, -25.0), (50.0, 40.0), (-5.0, 45.0), (3.0, 1.0)])
def test_yaw_priority_saturation_keeps_the_yaw_moment_first(uL, uR):
    limit = 20.0
    sL, sR = saturate(uL, uR, limit, True)
    assert abs(sL) <= limit + 1e-12 and abs(sR) <= limit + 1e-12
    want_diff = max(-limit, min(limit, 0.5 * (uL - uR)))
    assert 0.5 * (sL - sR) == pytest.approx(want_diff)  # the differential (yaw) part survives first
    if abs(uL) <= limit and abs(uR) <= limit:
        assert (sL, sR) == (uL, uR)
    cL, cR = saturate(uL, uR, limit, False)
    assert (cL, cR) == (max(-limit, min(limit, uL)), max(-limit, min(limit, uR)))
    assert math.isfinite(sL + sR + cL + cR)
