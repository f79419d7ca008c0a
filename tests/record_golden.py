"""Record the golden paper runs (tests/data/golden_runs.json) for this machine's numerics environment.

    python tests/record_golden.py            # add a record for this environment
    python tests/record_golden.py --replace  # replace this environment's record

A record holds every metric of the six paper runs (both plants, ARC and LQR, both MuJoCo realizations, the
scenario as shipped) with the environment it was computed in (``icvs_mj.runtime.numerics_environment``:
MuJoCo's version, the CPU numba compiles for, OpenBLAS's kernels, the C library...).  Records of other
environments are kept: a result is reproducible to the last bit only where all of these agree, so each
environment has its own.  tests/test_golden.py reruns the record of the environment it finds itself in.
"""

from __future__ import annotations

import argparse
import datetime
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent
GOLDEN_PATH = HERE / "data" / "golden_runs.json"
SCENARIO = HERE.parent / "scenarios" / "paper.toml"
#: plant-realization-controller ("none": the analytic plant has no realization)
CASES = ("analytic-none-arc", "analytic-none-lqr", "mujoco-lookahead-arc", "mujoco-lookahead-lqr",
         "mujoco-paper-arc", "mujoco-paper-lqr")


def case_metrics(case: str) -> dict:
    """Every metric of one golden run, without the wall times (which no two runs share)."""
    from icvs_mj.metrics import compute_metrics
    from icvs_mj.runner import simulate
    from icvs_mj.scenario import load_scenario

    plant, realization, controller = case.split("-")
    s = load_scenario(SCENARIO, [] if realization == "none" else [f"mujoco.realization={realization}"])
    m = compute_metrics(simulate(s, plant, controller), s)
    return {k: v for k, v in m.items() if not k.endswith("wall_time_s")}


def load_records() -> list[dict]:
    return json.loads(GOLDEN_PATH.read_text())["records"] if GOLDEN_PATH.exists() else []


def main(argv=None) -> int:
    from icvs_mj.runtime import numerics_environment

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--replace", action="store_true", help="replace this environment's record if there is one")
    args = ap.parse_args(argv)
    env = numerics_environment()
    records = load_records()
    same = [r for r in records if r["environment"] == env]
    if same and not args.replace:
        print(f"{GOLDEN_PATH} already holds a record of this environment ({same[0]['recorded']}, commit "
              f"{same[0]['commit']}); pass --replace to replace it", file=sys.stderr)
        return 1
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True,
                                text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    runs = {case: case_metrics(case) for case in CASES}
    records = [r for r in records if r["environment"] != env]
    records.append({"environment": env, "recorded": datetime.date.today().isoformat(), "commit": commit,
                    "runs": runs})
    GOLDEN_PATH.parent.mkdir(parents=True, exist_ok=True)
    GOLDEN_PATH.write_text(json.dumps({"note": __doc__.splitlines()[0], "records": records}, indent=1) + "\n")
    print(f"recorded {len(runs)} runs for {env} in {GOLDEN_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
