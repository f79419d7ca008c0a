"""The closed loop as named stages with typed hand-offs, the same on both plants:

    plant state → sense → communicate → control → filter → realize → actuate

``stages`` holds the hand-off types and the stage contracts; ``sense``, ``communicate`` and ``filter`` the
built-in stages (``ideal`` sensing and communication and the ``none`` filter, which pass their input on);
the control stage is :class:`icvs_mj.control.Controller`; realizations are per plant (the identity on the
analytic plant, ``icvs_mj.plants.mujoco.realization`` on MuJoCo) and ``actuate`` is the plant's own.  Stages
are selected by name from the registries in ``icvs_mj.registry`` (``[sensing] model``, ``[communication]
model``, ``[filter] kind``) or handed to a plant directly (``plant.make_pipeline(filter=...)``).
"""

from icvs_mj.pipeline.communicate import IdealCommunication
from icvs_mj.pipeline.filter import PassThrough
from icvs_mj.pipeline.sense import IdealSensing
from icvs_mj.pipeline.stages import Communication, Filter, Pipeline, Sensing, SwarmState, build_pipeline

__all__ = ["Communication", "Filter", "IdealCommunication", "IdealSensing", "PassThrough", "Pipeline", "Sensing",
           "SwarmState", "build_pipeline"]
