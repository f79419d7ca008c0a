"""Plants by name: ``get_plant("analytic")``, ``get_plant("mujoco")``."""

from __future__ import annotations

from icvs_mj.plants.base import Plant


def _analytic():
    from icvs_mj.plants.analytic import AnalyticPlant

    return AnalyticPlant


def _mujoco():
    from icvs_mj.plants.mujoco.plant import MuJoCoPlant

    return MuJoCoPlant


PLANTS = {"analytic": _analytic, "mujoco": _mujoco}


def get_plant(name: str):
    """The plant class registered under ``name``; a ValueError names the known ones otherwise."""
    try:
        return PLANTS[name]()
    except KeyError:
        raise ValueError(f"unknown plant {name!r}; choose one of {sorted(PLANTS)}") from None


__all__ = ["PLANTS", "Plant", "get_plant"]
