"""The ``sense`` stage: what the controller measures of the plant state.

``ideal`` (the paper's assumption): the measured state is the plant state.
"""

from __future__ import annotations

from icvs_mj.pipeline.stages import Stage, SwarmState


class IdealSensing(Stage):
    """Exact state measurement."""

    name = "ideal"
    passthrough = True

    def sense(self, t: float, state: SwarmState, out: SwarmState) -> None:
        out.q[...] = state.q
        out.qd[...] = state.qd
