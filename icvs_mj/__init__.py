"""icvs_mj: safe formation control of intelligent and connected vehicle swarms.

The generalized Udwadia-Kalaba controller of Guk et al. (APF guidance, heading constraint, arctanh
distance barrier, adaptive robust term; LQR comparison) on two plants: the paper's analytic reduced model
and MuJoCo contact physics.
"""

__version__ = "0.1.0"

from .constraint_following import Command, Controller  # noqa: E402
from .errors import ICVSError, ScenarioError  # noqa: E402
from .result import Event, RunResult  # noqa: E402
from .scenario import Scenario  # noqa: E402

__all__ = ["Command", "Controller", "Event", "ICVSError", "RunResult", "Scenario", "ScenarioError",
           "__version__"]
