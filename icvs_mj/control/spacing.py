"""Reference adjacent distance d_f(t) and its derivatives (Eqs. 71, 74, 75)."""

from __future__ import annotations

import math

from numba import njit

PROFILES = {"constant": 0, "cosine": 1, "exponential": 2}


@njit(cache=True)
def reference_distance(t: float, kind: int, value: float, amplitude: float, frequency: float, rate: float):
    """(d_f, ḋ_f, d̈_f) at time t.

    kind 0, constant (Eq. 71):     d_f = value
    kind 1, cosine (Eq. 74):       d_f = value + amplitude cos(frequency t)
    kind 2, exponential (Eq. 75):  d_f = value + amplitude exp(-rate t)
    """
    if kind == 1:
        c = math.cos(frequency * t)
        s = math.sin(frequency * t)
        return (value + amplitude * c, -amplitude * frequency * s, -amplitude * frequency * frequency * c)
    if kind == 2:
        e = math.exp(-rate * t)
        return value + amplitude * e, -amplitude * rate * e, amplitude * rate * rate * e
    return value, 0.0, 0.0
