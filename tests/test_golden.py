"""The paper runs give, metric for metric, the numbers recorded before the loop became a pipeline of stages
(tests/data/paper_runs_before_pipeline.json): a refactoring of the loop must not change a single result.

The MuJoCo defaults have since gained ``mujoco.heading_traction`` (the robust term inside the tires' yaw
budget, issue 11); the golden runs are those of the configuration they were recorded on, so they pin it
off (``LEGACY_MUJOCO``), and tests/test_mujoco_plant.py checks the paper course under the new default."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from conftest import SCENARIOS

from icvs_mj.metrics import compute_metrics
from icvs_mj.runner import simulate
from icvs_mj.scenario import load_scenario

GOLDEN = json.loads((Path(__file__).parent / "data" / "paper_runs_before_pipeline.json").read_text())["runs"]
RTOL = 1e-12
#: the MuJoCo defaults of the recording, where they have changed since
LEGACY_MUJOCO = ["mujoco.heading_traction=0"]


def _compare(expected, actual, path):
    if isinstance(expected, dict):
        for key, value in expected.items():
            _compare(value, actual[key], f"{path}.{key}")
    elif isinstance(expected, list):
        assert len(expected) == len(actual), path
        for i, (e, a) in enumerate(zip(expected, actual, strict=True)):
            _compare(e, a, f"{path}[{i}]")
    elif isinstance(expected, float) and not isinstance(expected, bool):
        assert actual is not None and math.isclose(actual, expected, rel_tol=RTOL, abs_tol=0.0), \
            f"{path}: {actual!r} != {expected!r}"
    else:
        assert actual == expected, f"{path}: {actual!r} != {expected!r}"


@pytest.mark.parametrize("case", sorted(GOLDEN))
def test_paper_run_metrics_are_unchanged(case):
    plant, realization, controller = case.split("-")
    overrides = [] if realization == "none" else [f"mujoco.realization={realization}", *LEGACY_MUJOCO]
    s = load_scenario(SCENARIOS / "paper.toml", overrides)
    m = compute_metrics(simulate(s, plant, controller), s)
    expected = {k: v for k, v in GOLDEN[case].items() if not k.endswith("wall_time_s")}
    _compare(expected, m, case)
