"""``qp-gaze`` — the command line.

    qp-gaze run TASKS.yaml [--mode qp|pinv|placo] [--sim kinematic|mujoco]
                           [--set key.path=value …] [--out DIR]

Exit codes: 0 done, 2 bad input (the message names file, key path and what is allowed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from qp_gaze.config import load_config
from qp_gaze.controllers import MODES
from qp_gaze.errors import ConfigError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="qp-gaze", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one task file and write log.csv + summary.json")
    run.add_argument("tasks", type=Path, help="a task file, e.g. tasks/nodding.yaml")
    run.add_argument("--mode", choices=MODES, help="controller (default: controller.mode)")
    run.add_argument("--sim", choices=("kinematic", "mujoco"), help="default: sim.kind")
    run.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a YAML key, e.g. tasks.gaze.kp=12")
    run.add_argument("--out", type=Path, default=None, help="output folder (default: out/<name>)")
    run.add_argument("--quiet", action="store_true", help="no progress bar, no summary print")
    return p


def cmd_run(args: argparse.Namespace) -> int:
    from qp_gaze.loop import Loop
    from qp_gaze.metrics import summarise, write_outputs
    from qp_gaze.system import build

    cfg = load_config(args.tasks, args.overrides)
    system = build(cfg, mode=args.mode, sim=args.sim)
    out = args.out or Path("out") / args.tasks.stem
    log = Loop(system).run(progress=not args.quiet)
    summary = summarise(log, system.model, cfg.run.settle_s, {
        "tasks": str(args.tasks), "mode": system.controller.name,
        "sim": args.sim or cfg.sim.kind, "overrides": list(args.overrides),
        "nodding": system.tasks.nodding.mode,
    })
    write_outputs(out, log, summary)
    if not args.quiet:
        print(json.dumps({k: summary[k] for k in ("mode", "pixel_error", "limit_violations",
                                                    "solver_failures", "tick_us")}, indent=1))
        print(f"wrote {out / 'log.csv'} and {out / 'summary.json'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            return cmd_run(args)
    except ConfigError as exc:
        print(f"qp-gaze: error: {exc}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
