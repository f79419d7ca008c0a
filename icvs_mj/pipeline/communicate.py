"""The ``communicate`` stage: what the controller computing the commands knows of every vehicle.

``ideal`` (the paper's assumption): every vehicle's measured state reaches every other at once.
``delayed``: each link delivers the sender's measurement ``delay`` seconds late and loses a message with
probability ``loss`` (``[communication]``); the controller then runs once per vehicle on its own picture.
"""

from __future__ import annotations

import numpy as np

from icvs_mj.pipeline.stages import Stage, SwarmState


class IdealCommunication(Stage):
    """Instant, lossless vehicle-to-vehicle links."""

    name = "ideal"
    passthrough = True

    def communicate(self, t: float, measured: SwarmState, out: SwarmState) -> None:
        out.q[...] = measured.q
        out.qd[...] = measured.qd


class DelayedCommunication(Stage):
    """Vehicle-to-vehicle links with a delay and packet loss.

    Every vehicle broadcasts its measured state at every control step.  A message sent at t arrives at
    t + ``delay`` (rounded to whole control steps), unless it is lost (probability ``loss``, drawn per link
    and message).  The controller computing vehicle i's command uses i's own measurement and, for every other
    vehicle j, the last state of j that reached i; before any message has arrived it uses j's state at t = 0.
    Draws come from a generator seeded by the scenario's ``seed`` (and ``communication.seed_offset``)."""

    name = "delayed"
    sampled = True
    per_receiver = True

    def __init__(self, scenario):
        super().__init__(scenario)
        c = scenario.communication
        self.delay, self.loss = float(c.delay), float(c.loss)
        self.dt = float(scenario.mujoco.control_period)
        self.lag = int(round(self.delay / self.dt))  # in control steps
        self.seed = (int(scenario.seed), int(c.seed_offset), 0xC0111)
        self.reset(scenario.n_vehicles)

    def reset(self, n: int) -> None:
        self.rng = np.random.default_rng(self.seed)
        depth = self.lag + 1
        self.history_q = np.zeros((depth, n, 3))  # ring buffer of sent states, by step modulo depth
        self.history_qd = np.zeros((depth, n, 3))
        self.step = 0
        self.received_q = None  # (N receivers, N senders, 3): the last state of j that reached i
        self.received_qd = None

    def communicate(self, t: float, measured: SwarmState, out) -> None:
        n = measured.q.shape[0]
        depth = self.lag + 1
        slot = self.step % depth
        self.history_q[slot] = measured.q
        self.history_qd[slot] = measured.qd
        if self.received_q is None:  # t = 0: every vehicle starts knowing the initial states
            self.received_q = np.broadcast_to(measured.q, (n, n, 3)).copy()
            self.received_qd = np.broadcast_to(measured.qd, (n, n, 3)).copy()
        elif self.step >= self.lag:
            sent = (self.step - self.lag) % depth  # the messages sent lag steps ago arrive now
            arrived = self.rng.random((n, n)) >= self.loss
            self.received_q[arrived] = np.broadcast_to(self.history_q[sent], (n, n, 3))[arrived]
            self.received_qd[arrived] = np.broadcast_to(self.history_qd[sent], (n, n, 3))[arrived]
        out.q[...] = self.received_q
        out.qd[...] = self.received_qd
        idx = np.arange(n)
        out.q[idx, idx] = measured.q  # a vehicle knows itself by its own measurement
        out.qd[idx, idx] = measured.qd
        self.step += 1
