"""The hot paths' kernels run without numba's reference counts (``icvs_mj.control.fastcall.kernel``).  That is
safe only while no kernel hands an array back (it would come without its count): the decorator refuses such
a kernel when it is compiled, checked here on kernels made to break the rule and on every kernel the plants
compile.  (Allocation needs no test of ours: numba refuses to compile one without its runtime, in the kernel
and in every function it compiles for the kernel.)"""

from __future__ import annotations

import numpy as np
import pytest

from icvs_mj.control.fastcall import KERNELS, holds_array, kernel
from icvs_mj.plants.analytic import AnalyticPlant
from icvs_mj.plants.mujoco.plant import MuJoCoPlant
from icvs_mj.resources import scenario_path
from icvs_mj.scenario import load_scenario


def test_a_kernel_that_returns_an_array_is_refused():
    """The rule is enforced where it matters, when a kernel is compiled (or loaded from the cache): a view
    handed back without its reference count would be freed under its new owner."""

    @kernel(cache=False)
    def scaled(a):  # hands back the caller's own array (numba itself refuses to return a new view here)
        a[0] = 2.0 * a[0]
        return a

    @kernel(cache=False)
    def scaled_and_sum(a):
        a[0] = 2.0 * a[0]
        return a, a.sum()

    @kernel(cache=False)
    def total(a):
        return a.sum(), a.shape[0]

    for bad in (scaled, scaled_and_sum):
        with pytest.raises(TypeError, match=f"{bad.py_func.__name__}.*must not return an array"):
            bad(np.arange(3.0))
        assert not bad.overloads
    assert total(np.arange(3.0)) == (3.0, 3)


def test_the_plants_kernels_return_no_array():
    """Every kernel specialisation the plants compiled or loaded in this process (short runs of both plants
    and both Jacobians) returns no array, and the entries of the hot paths are among them."""
    short = ["simulation.horizon=0.5"]
    mj = MuJoCoPlant(load_scenario(scenario_path("paper"), short))
    mj.run(mj.make_controller())
    for jac in ("fd", "structured"):
        an = AnalyticPlant(load_scenario(scenario_path("paper"), short + [f"simulation.jacobian={jac}"]))
        an.run(an.make_controller())
    checked = set()
    for dispatcher in KERNELS:
        for sig, cres in dispatcher.overloads.items():
            assert not holds_array(cres.signature.return_type), (dispatcher.py_func.__qualname__, sig)
            checked.add(dispatcher.py_func.__name__)
    assert {"run_periods", "control_kernel", "closed_loop_rhs", "closed_loop_rhs_columns",
            "structured_jacobian"} <= checked, sorted(checked)
