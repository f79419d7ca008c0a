"""The ``filter`` stage: between the controller's τ and its realization, where a safety filter goes.

``none``: τ passes unchanged (the paper).
"""

from __future__ import annotations

import numpy as np

from icvs_mj.pipeline.stages import Stage, SwarmState


class PassThrough(Stage):
    """The applied τ is the controller's τ."""

    name = "none"
    passthrough = True

    def filter(self, t: float, state: SwarmState, command, tau: np.ndarray) -> None:
        tau[...] = command.tau
