"""The hot paths' kernels run without numba's reference counts (``icvs_mj.control.fastcall.kernel``).  That is
safe only while no kernel hands an array back (it would come without its count) and while every view a
kernel gets from another compiled function is made inside it (inlined).  These tests check both rules on the
kernels that the MuJoCo loop, the analytic plant and its Jacobians actually compile, and that repeated runs
leave no memory held."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from numba import types

from icvs_mj.control.fastcall import KERNELS
from icvs_mj.plants.analytic import AnalyticPlant
from icvs_mj.plants.mujoco.plant import MuJoCoPlant
from icvs_mj.resources import scenario_path
from icvs_mj.scenario import load_scenario


def _holds_array(ty) -> bool:
    if isinstance(ty, types.Array):
        return True
    if isinstance(ty, types.BaseTuple):
        return any(_holds_array(t) for t in ty.types)
    return isinstance(ty, (types.List, types.DictType, types.ListType, types.Buffer))


def test_no_kernel_returns_an_array():
    short = ["simulation.horizon=0.5"]
    mj = MuJoCoPlant(load_scenario(scenario_path("paper"), short))
    mj.run(mj.make_controller())
    for jac in ("fd", "structured"):
        an = AnalyticPlant(load_scenario(scenario_path("paper"), short + [f"simulation.jacobian={jac}"]))
        an.run(an.make_controller())
    checked = set()
    for dispatcher in KERNELS:
        for sig, cres in dispatcher.overloads.items():
            assert not _holds_array(cres.signature.return_type), (
                f"{dispatcher.py_func.__qualname__}{sig} returns {cres.signature.return_type}: a kernel compiled "
                "without reference counts must not return an array")
            checked.add(dispatcher.py_func.__name__)
    # the check is about the functions the plants run: they must have been compiled here
    assert {"run_periods", "control_kernel", "monitor", "apf_guidance_to", "closed_loop_rhs",
            "closed_loop_rhs_columns", "structured_jacobian"} <= checked, sorted(checked)


LEAK_PROBE = textwrap.dedent("""
    import json
    from numba.core.runtime import rtsys
    from icvs_mj.plants.analytic import AnalyticPlant
    from icvs_mj.plants.mujoco.plant import MuJoCoPlant
    from icvs_mj.resources import scenario_path
    from icvs_mj.scenario import load_scenario

    short = ["simulation.horizon=1.0"]
    mj = MuJoCoPlant(load_scenario(scenario_path("paper"), short))
    an = AnalyticPlant(load_scenario(scenario_path("paper"), short))
    held = []
    for _ in range(3):
        mj.run(mj.make_controller())
        an.run(an.make_controller())
        s = rtsys.get_allocation_stats()
        held.append([s.alloc - s.free, s.mi_alloc - s.mi_free])
    print(json.dumps(held))
""")


def test_repeated_runs_hold_no_memory():
    """numba's own allocation counters (NUMBA_NRT_STATS) after each of three runs of both plants: what
    compiled code holds must not grow from run to run (a count taken without its release would hold a
    buffer, and the Python array behind it, for ever)."""
    out = subprocess.run([sys.executable, "-c", LEAK_PROBE], capture_output=True, text=True, timeout=600,
                         env={**__import__("os").environ, "NUMBA_NRT_STATS": "1"})
    assert out.returncode == 0, out.stderr[-2000:]
    held = json.loads(out.stdout.strip().splitlines()[-1])
    assert held[1] == held[0] and held[2] == held[0], held
