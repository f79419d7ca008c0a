"""The ``sense`` stage: what the controller measures of the plant state.

``ideal`` (the paper's assumption): the measured state is the plant state.  ``noisy``: Gaussian noise and a
bias on position, heading and velocity, sampled at a rate below the control rate and held (``[sensing]``).
"""

from __future__ import annotations

import numpy as np

from icvs_mj.pipeline.stages import Stage, SwarmState


class IdealSensing(Stage):
    """Exact state measurement."""

    name = "ideal"
    passthrough = True

    def sense(self, t: float, state: SwarmState, out: SwarmState) -> None:
        out.q[...] = state.q
        out.qd[...] = state.qd


class NoisySensing(Stage):
    """Measured state = plant state + Gaussian noise + bias, sampled every ``sample_period`` s and held
    between samples (zero-order hold); ``sample_period = 0`` samples at every control step.

    Noise (standard deviations): ``position_std`` on x and y, ``heading_std`` on ψ, ``velocity_std`` on ẋ and
    ẏ, ``yaw_rate_std`` on ψ̇; constant biases ``position_bias`` (x, y) and ``heading_bias``.  Every draw
    comes from a generator seeded by the scenario's ``seed`` (and ``sensing.seed_offset``), restarted by
    ``reset``, so a run is reproducible and paired runs see the same noise."""

    name = "noisy"
    sampled = True

    def __init__(self, scenario):
        super().__init__(scenario)
        c = scenario.sensing
        self.std = np.array([c.position_std, c.position_std, c.heading_std, c.velocity_std, c.velocity_std,
                             c.yaw_rate_std], dtype=float)
        self.bias = np.array([c.position_bias[0], c.position_bias[1], c.heading_bias, 0.0, 0.0, 0.0])
        self.period = float(c.sample_period)
        self.seed = (int(scenario.seed), int(c.seed_offset), 0x5E75E)
        self.reset(scenario.n_vehicles)

    def reset(self, n: int) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.next_sample = -np.inf

    def sense(self, t: float, state: SwarmState, out: SwarmState) -> None:
        if t + 1e-12 < self.next_sample:
            return  # hold the last sample
        n = state.q.shape[0]
        noise = self.rng.standard_normal((n, 6)) * self.std + self.bias
        out.q[...] = state.q + noise[:, :3]
        out.qd[...] = state.qd + noise[:, 3:]
        self.next_sample = t + self.period if self.next_sample == -np.inf else self.next_sample + self.period
