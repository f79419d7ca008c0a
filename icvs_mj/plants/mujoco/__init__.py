"""The MuJoCo plant: the scene composer (``scene``), the exact nonholonomic vehicle model (``vehicle``), the
realizations that turn τ into wheel torques (``realization``) and the closed loop (``plant``)."""

from icvs_mj.plants.mujoco.plant import MuJoCoPlant

__all__ = ["MuJoCoPlant"]
