"""Reference adjacent distance d_f(t) and its derivatives (Eqs. 71, 74, 75)."""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit

from icvs_mj.control.fastcall import kernel
from icvs_mj.registry import SPACING_PROFILES


class SpacingProfile(NamedTuple):
    """d_f(t) as the compiled kernels take it; ``kind`` is the code of ``SPACING_PROFILES``."""

    kind: int
    value: float
    amplitude: float
    frequency: float
    rate: float

    @classmethod
    def from_scenario(cls, spacing) -> SpacingProfile:
        """From a scenario's ``[spacing]`` section."""
        return cls(SPACING_PROFILES[spacing.profile], float(spacing.value), float(spacing.amplitude),
                   float(spacing.frequency), float(spacing.rate))


@kernel
def reference_distance(t: float, sp: SpacingProfile):
    """(d_f, ḋ_f, d̈_f) at time t.

    constant (Eq. 71):     d_f = value
    cosine (Eq. 74):       d_f = value + amplitude cos(frequency t)
    exponential (Eq. 75):  d_f = value + amplitude exp(-rate t)
    """
    if sp.kind == 1:
        c = math.cos(sp.frequency * t)
        s = math.sin(sp.frequency * t)
        return (sp.value + sp.amplitude * c, -sp.amplitude * sp.frequency * s,
                -sp.amplitude * sp.frequency * sp.frequency * c)
    if sp.kind == 2:
        e = math.exp(-sp.rate * t)
        return sp.value + sp.amplitude * e, -sp.amplitude * sp.rate * e, sp.amplitude * sp.rate * sp.rate * e
    return sp.value, 0.0, 0.0


@njit(cache=True)
def reference_distances(t, sp: SpacingProfile, out):
    """d_f at every time of ``t`` into ``out`` (the result arrays' ``d_f``)."""
    for k in range(t.shape[0]):
        out[k] = reference_distance(t[k], sp)[0]
    return out


def smallest_reference_distance(spacing) -> float:
    """inf over t ≥ 0 of d_f(t) for a scenario's ``[spacing]`` section (the formation at its most compact):
    constant: value; cosine: value - |amplitude| (value + amplitude when frequency = 0); exponential:
    min(value + amplitude, value) for rate > 0 (the limit), value + amplitude for rate = 0, and -inf for a
    negative rate with a negative amplitude (d_f decreases without bound)."""
    v, a = float(spacing.value), float(spacing.amplitude)
    kind = SPACING_PROFILES[spacing.profile]
    if kind == 1:
        return v - abs(a) if spacing.frequency != 0.0 else v + a
    if kind == 2:
        if spacing.rate > 0.0:
            return min(v + a, v)
        if spacing.rate == 0.0 or a >= 0.0:
            return v + a
        return -math.inf
    return v
