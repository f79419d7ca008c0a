"""Where the obstacles are at time t: static (the paper, Eq. 62), at a constant velocity, or along waypoints.

An obstacle of a scenario starts at its ``center``.  With ``velocity`` (vx, vy) it moves at that constant
velocity; with ``waypoints`` and ``speed`` it moves along the polyline [center, waypoints...] at that speed
and stops at the last point.  ``ObstacleMotion`` holds this for the compiled kernels, and
``obstacle_state`` writes positions and velocities; both plants move the same cylinders by it (MuJoCo as
mocap bodies that vehicles can hit), and the controller sees the current positions and velocities.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from icvs_mj.control.fastcall import kernel


class ObstacleMotion(NamedTuple):
    """Obstacle trajectories as the compiled kernels take them (N_o obstacles, paths of M points)."""

    path: np.ndarray  # (N_o, M, 2) polyline from the centre, padded with its last point
    cum: np.ndarray  # (N_o, M) arc length at each point
    speed: np.ndarray  # (N_o,) m/s along the path
    velocity: np.ndarray  # (N_o, 2) constant velocity (0 for a path)
    moving: bool  # any obstacle moves

    @classmethod
    def from_scenario(cls, scenario) -> ObstacleMotion:
        obs = scenario.obstacles
        m = max([1 + len(getattr(o, "waypoints", ())) for o in obs], default=1)
        path = np.zeros((len(obs), m, 2))
        cum = np.zeros((len(obs), m))
        speed = np.zeros(len(obs))
        velocity = np.zeros((len(obs), 2))
        for k, o in enumerate(obs):
            pts = np.array([o.center, *getattr(o, "waypoints", ())], dtype=float)
            path[k, :len(pts)] = pts
            path[k, len(pts):] = pts[-1]
            seg = np.linalg.norm(np.diff(path[k], axis=0), axis=1)
            cum[k, 1:] = np.cumsum(seg)
            speed[k] = float(getattr(o, "speed", 0.0))
            velocity[k] = getattr(o, "velocity", (0.0, 0.0))
        moving = bool(np.any(velocity != 0) or np.any((speed > 0) & (cum[:, -1] > 0)))
        return cls(path, cum, speed, velocity, moving)

    def positions(self, t: np.ndarray) -> np.ndarray:
        """Positions (K, N_o, 2) at the times ``t`` (K,)."""
        out = np.zeros((len(t), self.path.shape[0], 2))
        vel = np.zeros((self.path.shape[0], 2))
        for k, tk in enumerate(np.asarray(t, dtype=float)):
            obstacle_state(float(tk), self, out[k], vel)
        return out


@kernel
def obstacle_state(t, motion, pos, vel):
    """Positions and velocities (N_o, 2) of every obstacle at time t."""
    path, cum, speed, velocity = motion.path, motion.cum, motion.speed, motion.velocity
    for k in range(path.shape[0]):
        if velocity[k, 0] != 0.0 or velocity[k, 1] != 0.0:
            pos[k, 0] = path[k, 0, 0] + velocity[k, 0] * t
            pos[k, 1] = path[k, 0, 1] + velocity[k, 1] * t
            vel[k, 0] = velocity[k, 0]
            vel[k, 1] = velocity[k, 1]
            continue
        m = path.shape[1]
        s = speed[k] * max(t, 0.0)
        if speed[k] <= 0.0 or s >= cum[k, m - 1]:  # static, or arrived
            pos[k, 0] = path[k, m - 1, 0] if speed[k] > 0.0 else path[k, 0, 0]
            pos[k, 1] = path[k, m - 1, 1] if speed[k] > 0.0 else path[k, 0, 1]
            vel[k, 0] = 0.0
            vel[k, 1] = 0.0
            continue
        j = 0
        while j < m - 2 and cum[k, j + 1] <= s:
            j += 1
        length = cum[k, j + 1] - cum[k, j]
        u = (s - cum[k, j]) / length
        dx = path[k, j + 1, 0] - path[k, j, 0]
        dy = path[k, j + 1, 1] - path[k, j, 1]
        pos[k, 0] = path[k, j, 0] + u * dx
        pos[k, 1] = path[k, j, 1] + u * dy
        vel[k, 0] = speed[k] * dx / length
        vel[k, 1] = speed[k] * dy / length


@kernel
def centre_distances(q, centres, out):
    """out[k, i, o] := ‖q[k, i, :2] - centres[k, o]‖ for samples k, vehicles i, obstacles o: sqrt(dx² + dy²),
    the same numbers as ``numpy.linalg.norm`` over the last axis of the differences, without their
    temporaries."""
    for k in range(q.shape[0]):
        for i in range(q.shape[1]):
            for o in range(centres.shape[1]):
                dx = q[k, i, 0] - centres[k, o, 0]
                dy = q[k, i, 1] - centres[k, o, 1]
                out[k, i, o] = math.sqrt(dx * dx + dy * dy)


def obstacle_speed_bound(motion: ObstacleMotion) -> float:
    """The largest obstacle speed (m/s)."""
    v = np.hypot(motion.velocity[:, 0], motion.velocity[:, 1])
    return float(max(v.max(initial=0.0), motion.speed.max(initial=0.0)))


__all__ = ["ObstacleMotion", "centre_distances", "obstacle_state", "obstacle_speed_bound"]
