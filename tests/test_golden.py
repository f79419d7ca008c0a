"""The paper runs give, metric for metric, the numbers recorded for this numerics environment
(tests/data/golden_runs.json, written by tests/record_golden.py): a refactoring of the loop must not change a
single result.

The comparison is to 1e-12, so it holds only where the record was made: the same MuJoCo release, the same
CPU for numba's code and OpenBLAS's kernels, the same C library (``icvs_mj.runtime.numerics_environment``).
Between two such environments the same code differs by about 3e-5 in the analytic plant's W^β after 60 s
and more on MuJoCo (docs/performance.md, "Reproducibility").  In an environment without a record the
cases skip and say which fields differ from the nearest record and how to record one."""

from __future__ import annotations

import math

import pytest
from record_golden import CASES, case_metrics, load_records

from icvs_mj.runtime import numerics_environment

RTOL = 1e-12
ENV = numerics_environment()
RECORDS = load_records()
RECORD = next((r for r in RECORDS if r["environment"] == ENV), None)


def _missing_record() -> str:
    def differences(r):
        return [k for k in sorted(set(ENV) | set(r["environment"])) if ENV.get(k) != r["environment"].get(k)]

    nearest = min(RECORDS, key=lambda r: len(differences(r)), default=None)
    where = "no records" if nearest is None else (
        "nearest record differs in " + ", ".join(f"{k} ({nearest['environment'].get(k)!r} there, "
                                                 f"{ENV.get(k)!r} here)" for k in differences(nearest)))
    return f"no golden record for this numerics environment: {where}; record one at a known-good commit " \
           "(`python tests/record_golden.py`), then test the change against it"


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


def test_the_golden_file_holds_every_case_in_every_record():
    assert RECORDS, "tests/data/golden_runs.json holds no record"
    for r in RECORDS:
        assert sorted(r["runs"]) == sorted(CASES), r["environment"]


@pytest.mark.parametrize("case", CASES)
def test_paper_run_metrics_are_unchanged(case):
    if RECORD is None:
        pytest.skip(_missing_record())
    _compare(RECORD["runs"][case], case_metrics(case), case)
