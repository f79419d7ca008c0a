"""The ``communicate`` stage: what the controller computing the commands knows of every vehicle.

``ideal`` (the paper's assumption): every vehicle's measured state reaches every other at once.
"""

from __future__ import annotations

from icvs_mj.pipeline.stages import Stage, SwarmState


class IdealCommunication(Stage):
    """Instant, lossless vehicle-to-vehicle links."""

    name = "ideal"
    passthrough = True

    def communicate(self, t: float, measured: SwarmState, out: SwarmState) -> None:
        out.q[...] = measured.q
        out.qd[...] = measured.qd
