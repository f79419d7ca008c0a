"""The ``icvs-mj`` command line: a thin layer over importable functions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import ICVSError


def _add_run(sub):
    p = sub.add_parser("run", help="run one scenario on a plant and write its outputs")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--plant", default="analytic", help="analytic (default) or mujoco")
    p.add_argument("--controller", default=None,
                   help="arc, lqr or nominal (default: the scenario's); a comma list runs each and overlays")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a scenario field, e.g. --set control.k_beta=10 (repeatable)")
    p.add_argument("--out", default=None, help="output folder (default runs/<scenario>-<plant>)")
    p.add_argument("--force", action="store_true", help="overwrite an output folder that holds results")
    p.add_argument("--no-recording", action="store_true", help="do not write run.rrd")
    p.add_argument("--no-figures", action="store_true", help="do not write PNG figures")
    p.set_defaults(func=cmd_run)


def cmd_run(args) -> int:
    from .runner import prepare_output, run, summary_table
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario, args.overrides)
    controllers = [c.strip() for c in args.controller.split(",")] if args.controller else [None]
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-{args.plant}"
    if len(controllers) == 1:
        o = run(scenario, args.plant, controllers[0], out, force=args.force, figures=not args.no_figures,
                recording=not args.no_recording)
        print(summary_table(o.metrics))
        print(f"outputs in {out}")
        return 0
    prepare_output(out, args.force)
    results = []
    for c in controllers:
        o = run(scenario, args.plant, c, out / c, figures=not args.no_figures, recording=not args.no_recording)
        print(summary_table(o.metrics))
        print()
        results.append(o.result)
    if not args.no_figures:
        from .figures import run_figures

        run_figures(out, scenario, results)
    print(f"outputs in {out} ({', '.join(controllers)} in subfolders; overlay figures at the top)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="icvs-mj", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ICVSError as exc:
        print(f"icvs-mj: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("icvs-mj: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
