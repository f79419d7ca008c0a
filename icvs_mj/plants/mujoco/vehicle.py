"""Exact rigid nonholonomic model of the differential-drive vehicle in ``models/vehicle.xml``.

Quasi-velocities: v, the forward speed of the axle midpoint P, and omega = psi_dot.  The wheels roll
without slipping and P has no lateral velocity.  With h = (cos psi, sin psi) and n = (-sin psi, cos psi):

* the centre of mass sits l behind P, p_c = p - l h, so its acceleration is
  a_c = (v_dot + l omega^2) h + (v omega - l omega_dot) n;
* the wheel carrying u^L sits at p - l^w n (docs/paper-readings.md, "Wheel sides"), its centre moves at
  v_L = v + l^w omega, the other at v_R = v - l^w omega; wheel spin: J_w phi_ddot = u - r F with
  r phi_dot = v_L or v_R, F the forward traction force on the wheel;
* Newton along h: m (v_dot + l omega^2) = F_L + F_R; the lateral force lambda n acts at P (both wheels'
  lateral forces lie on the axle line, so they have no moment about P); Newton along n gives
  lambda = m (v omega - l omega_dot); moments about the centre of mass:
  I_c omega_dot = l^w (F_L - F_R) + l lambda, with I = I_c + m l^2 (yaw inertia about P, wheels locked).

Eliminating lambda and the traction forces:

    (m + 2 J_w / r^2) v_dot + m l omega^2             = (u_L + u_R) / r
    (I + 2 J_w l_w^2 / r^2) omega_dot - m l v omega   = l_w (u_L - u_R) / r

Numpy only: MuJoCo is imported inside ``from_model``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NonholonomicVehicle:
    """Rigid differential drive with no lateral slip at the axle midpoint and no wheel slip.

    mass:               m, total mass (chassis and wheels), kg
    inertia:            I, yaw inertia about the vertical axis through the axle midpoint, wheels locked, kg m^2
    com_offset:         l, centre of mass behind the axle midpoint, m (negative: ahead)
    wheel_radius:       r, m
    half_track:         l^w, lateral distance from each wheel to the centreline, m
    wheel_spin_inertia: J_w, inertia of one wheel about its axle (with any rotor armature), kg m^2
    """

    mass: float
    inertia: float
    com_offset: float
    wheel_radius: float
    half_track: float
    wheel_spin_inertia: float

    def __post_init__(self):
        for name in ("mass", "inertia", "wheel_radius", "half_track"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        if not (np.isfinite(self.wheel_spin_inertia) and self.wheel_spin_inertia >= 0):
            raise ValueError(f"wheel_spin_inertia must be >= 0 and finite, got {self.wheel_spin_inertia!r}")
        if not np.isfinite(self.com_offset):
            raise ValueError(f"com_offset must be finite, got {self.com_offset!r}")

    @property
    def effective_mass(self) -> float:
        """m + 2 J_w / r^2: the forward inertia including the wheels' spin."""
        return self.mass + 2 * self.wheel_spin_inertia / self.wheel_radius**2

    @property
    def effective_inertia(self) -> float:
        """I + 2 J_w l_w^2 / r^2: the yaw inertia about the axle midpoint including the wheels' spin."""
        return self.inertia + 2 * self.wheel_spin_inertia * self.half_track**2 / self.wheel_radius**2

    def accelerations(self, v, omega, uL, uR):
        """Forward and yaw accelerations (v_dot, omega_dot) from the wheel torques (numpy broadcasting)."""
        v, omega, uL, uR = (np.asarray(a, dtype=float) for a in (v, omega, uL, uR))
        ml = self.mass * self.com_offset
        r = self.wheel_radius
        vdot = ((uL + uR) / r - ml * omega**2) / self.effective_mass
        omegadot = (self.half_track * (uL - uR) / r + ml * v * omega) / self.effective_inertia
        return vdot, omegadot

    def wheel_torques(self, v, omega, vdot, omegadot):
        """Wheel torques (u_L, u_R) that produce (v_dot, omega_dot): the inverse of ``accelerations``."""
        v, omega, vdot, omegadot = (np.asarray(a, dtype=float) for a in (v, omega, vdot, omegadot))
        ml = self.mass * self.com_offset
        force = self.effective_mass * vdot + ml * omega**2  # (u_L + u_R) / r
        moment = self.effective_inertia * omegadot - ml * v * omega  # l_w (u_L - u_R) / r
        r = self.wheel_radius
        return r / 2 * (force + moment / self.half_track), r / 2 * (force - moment / self.half_track)

    @classmethod
    def from_model(cls, model, index, vehicle: int = 0) -> NonholonomicVehicle:
        """Read the constants of vehicle ``vehicle`` from a compiled scene (``index``: a ``SceneIndex``).

        m, l and I come from the mass matrix (``mj_fullM``) of the chassis' planar dofs with the vehicle
        placed level at heading 0 (other dofs locked: M = [[m, 0, 0], [0, m, -m l], [0, -m l, I]]); J_w is
        the mass-matrix entry of a wheel hinge (spin inertia plus armature); r is the wheel contact sphere's
        radius and l^w the wheels' lateral offset in the chassis frame.
        """
        import mujoco

        data = mujoco.MjData(model)
        qa = index.root_qpos[vehicle]
        data.qpos[qa + 3 : qa + 7] = [1.0, 0.0, 0.0, 0.0]
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        x, y, yaw = index.planar_dof[vehicle]
        mass = M[x, x]
        spin = [M[k, k] for k in index.wheel_dof[vehicle]]
        radius = [model.geom_size[g][0] for g in index.wheel_geom[vehicle]]
        track = [abs(model.body_pos[model.geom_bodyid[g]][1]) for g in index.wheel_geom[vehicle]]
        for name, pair in (("spin inertia", spin), ("radius", radius), ("lateral offset", track)):
            if not np.isclose(pair[0], pair[1], rtol=1e-12, atol=0):
                raise ValueError(f"vehicle {vehicle}: the wheels' {name} differ ({pair[0]} vs {pair[1]})")
        return cls(
            mass=float(mass),
            inertia=float(M[yaw, yaw]),
            com_offset=float(-M[y, yaw] / mass),
            wheel_radius=float(radius[0]),
            half_track=float(track[0]),
            wheel_spin_inertia=float(spin[0]),
        )
