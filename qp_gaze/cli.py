"""``qp-gaze`` — the command line.

    qp-gaze run TASKS [--mode qp|pinv|placo] [--sim kinematic|mujoco]
                      [--set key.path=value …] [--out DIR]
    qp-gaze compare [--out DIR] [--quick] [--workers N] [--address ADDR]
                    [--only EXPERIMENT …] [--heads N] [--rendered-heads M]
    qp-gaze sweep SWEEP.yaml [--workers N] [--address ADDR] [--out DIR]
    qp-gaze calibrate TASKS.yaml [--set key.path=value …] [--poses N] [--images DIR]
                      [--save-images DIR] --out DIR
    qp-gaze bench [--ticks N] [--json FILE] [--set key.path=value …]
    qp-gaze soak [--hours H] [--modes …] [--json FILE]
    qp-gaze demo [--host H] [--port P] [--tasks FILE]
    qp-gaze robot TASKS.yaml [--set key.path=value …] [--out DIR] [--duration S]
    qp-gaze run TASKS.yaml --robot ros2 …       # the head over ROS 2 (docs/ros2.md)
    qp-gaze ros2-bench [TASKS.yaml] [--duration S] [--set …] [--out DIR] [--no-reference]

TASKS is a task file, or the name of one shipped with qp_gaze (``qp-gaze run nodding``).
Every command runs inside :func:`main`, which turns errors into one line on stderr: exit code 2
for bad input (the message names the file, the key path and what is allowed; also a dependency
that cannot load a file, or MuJoCo that cannot render here), 3 no robot, robot lost, or another
controller commands it (``--robot ros2``), 1 for anything unexpected, 130 interrupted (a sweep
keeps its finished runs: run the same command again to go on). ``--debug`` (anywhere on the
line) adds the traceback.

A new command is a function ``cmd_<name>(args) -> int`` registered in :func:`_parser` with
:func:`_command`; a command with its own ``argparse`` (bench, soak, demo) is registered as
``passthrough`` and gets the rest of the line as ``args.argv``.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import traceback
from collections.abc import Callable
from pathlib import Path

from qp_gaze import resources
from qp_gaze.controllers import MODES
from qp_gaze.errors import ConfigError, QpGazeError, one_line

Handler = Callable[[argparse.Namespace], int]


def _command(sub: argparse._SubParsersAction, name: str, help: str, handler: Handler,
             passthrough: bool = False) -> argparse.ArgumentParser:
    """Register a command: ``--debug`` is accepted after its name too; a ``passthrough``
    command parses the rest of the line itself (``args.argv``, ``-h`` included)."""
    p = sub.add_parser(name, help=help, add_help=not passthrough)
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show the traceback of an error")
    p.set_defaults(handler=handler, passthrough=passthrough)
    return p


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="qp-gaze", description=__doc__.splitlines()[0])
    p.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = _command(sub, "run", "run one task file and write log.csv + summary.json", cmd_run)
    run.add_argument("tasks", help="a task file, or a shipped one by name: "
                     f"{', '.join(resources.task_names())}")
    run.add_argument("--mode", choices=MODES, help="controller (default: controller.mode)")
    run.add_argument("--sim", choices=("kinematic", "mujoco"), help="default: sim.kind")
    run.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a YAML key, e.g. tasks.gaze.kp=12")
    run.add_argument("--out", type=Path, default=None, help="output folder (default: out/<name>)")
    run.add_argument("--quiet", action="store_true", help="no progress bar, no summary print")
    _add_ros2(sub, run)

    cmp_ = _command(sub, "compare", "every experiment in every mode → report.md", cmd_compare)
    cmp_.add_argument("--out", type=Path, default=Path("out/compare"))
    cmp_.add_argument("--quick", action="store_true", help="short versions (for tests)")
    cmp_.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_engine_arguments(cmp_)
    cmp_.add_argument("--only", nargs="+", metavar="EXPERIMENT", default=None,
                      help="run only these: distance_sweep nodding joint_limits far_targets "
                      "saccades model_errors calibration")
    cmp_.add_argument("--heads", type=int, default=None, metavar="N",
                      help="heads of the calibration study (default 100; --quick 1)")
    cmp_.add_argument("--rendered-heads", type=int, default=None, metavar="M",
                      help="of those, run through the rendered closed loop too (default 10)")

    swp = _command(sub, "sweep", "many runs of one task file (grid, random draws, repeats) on "
                   "local cores or a Dask cluster → results.csv, report.md", cmd_sweep)
    swp.add_argument("sweep", type=Path, help="a sweep file, e.g. tasks/sweeps/example.yaml")
    swp.add_argument("--out", type=Path, default=None, help="output folder (default: "
                     "out/<name>); re-running skips the runs already done there")
    swp.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_engine_arguments(swp)

    cal = _command(sub, "calibrate", "chessboard calibration: intrinsics, wide→narrow, "
                   "joint zeros → calibration.yaml", cmd_calibrate)
    cal.add_argument("tasks", type=Path, help="a task file; its model_errors perturb the "
                     "simulated head that is calibrated")
    cal.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a YAML key, e.g. model_errors.seed=3")
    cal.add_argument("--poses", type=int, default=20, metavar="N",
                     help="views per stage and eye (default 20)")
    cal.add_argument("--images", type=Path, default=None, metavar="DIR",
                     help="calibrate from real images instead: DIR/board/NNN_<camera>.png, "
                     "DIR/head/NNN_<camera>.png + DIR/head/joints.csv")
    cal.add_argument("--save-images", type=Path, default=None, metavar="DIR",
                     help="also write the rendered images there, in the --images layout")
    cal.add_argument("--workers", type=int, default=None, metavar="N",
                     help="corner-detection processes (default: one per core, at most 2; "
                     "0: none)")
    cal.add_argument("--out", type=Path, required=True, help="output folder")
    cal.add_argument("--quiet", action="store_true", help="no progress")

    _command(sub, "bench", "time the control tick of every mode against placo", cmd_bench,
             passthrough=True)
    _command(sub, "soak", "hours of random hostile targets per controller", cmd_soak,
             passthrough=True)
    _command(sub, "demo", "the browser demo (viser) on http://127.0.0.1:8080", cmd_demo,
             passthrough=True)
    return p


def _add_engine_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: every core; 1: inline, debuggable)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="a Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: "
                   "$DASK_SCHEDULER_ADDRESS; unset: run locally)")


# --------------------------------------------------------------------------- commands


def task_path(name: str) -> Path:
    """The task file ``qp-gaze run NAME`` means (:func:`qp_gaze.resources.task_file`).

    Raises:
        ConfigError: no such file, and no shipped task file of that name.
    """
    try:
        path = resources.task_file(name)
    except ValueError as exc:
        raise ConfigError(name, "", str(exc)) from None
    if not path.exists():
        raise ConfigError(str(path), "", "file does not exist, and no task file shipped with "
                          f"qp_gaze has that name (shipped: {', '.join(resources.task_names())})")
    return path


def cmd_run(args: argparse.Namespace) -> int:
    from qp_gaze.experiment import run_experiment

    tasks = task_path(args.tasks)
    out = args.out or Path("out") / tasks.stem
    echo = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    res = run_experiment(tasks, args.overrides, args.mode, args.sim, out,
                         progress=not args.quiet and not args.robot, robot=args.robot,
                         echo=echo)
    if not args.quiet:
        s = res.summary
        print(json.dumps({k: s[k] for k in ("mode", "sim", "perception", "pixel_error",
                                             "limit_violations", "solver_failures", "tick_us")},
                         indent=1))
        print(f"wrote {out / 'log.csv'} and {out / 'summary.json'}")
    return 0


def _add_ros2(sub: argparse._SubParsersAction, run: argparse.ArgumentParser) -> None:
    """``run --robot ros2`` and ``robot`` (qp_gaze.ros2)."""
    run.add_argument("--robot", choices=("ros2",), help="drive a ROS 2 robot on the DDS "
                     "domain ($ROS_DOMAIN_ID) instead of a simulation (see qp-gaze robot)")
    robot = _command(sub, "robot", "serve the MuJoCo head of a task file as a ROS 2 robot, in "
                     "real time (Ctrl-C stops)", cmd_robot)
    robot.add_argument("tasks", type=Path, help="a task file, e.g. tasks/nodding.yaml")
    robot.add_argument("--set", dest="overrides", action="append", default=[],
                       metavar="KEY=VALUE", help="override a YAML key")
    robot.add_argument("--out", type=Path, default=None,
                       help="write log.csv + summary.json (the robot's side) here at the end")
    robot.add_argument("--duration", type=float, default=None, metavar="S",
                       help="stop after S seconds of sim time (default: run until stopped)")
    robot.add_argument("--quiet", action="store_true", help="print nothing but errors")
    _command(sub, "ros2-bench", "an experiment through qp-gaze robot and run --robot ros2, "
             "measured (rates, latency, error against one process)", cmd_ros2_bench,
             passthrough=True)


def cmd_robot(args: argparse.Namespace) -> int:
    from qp_gaze.ros2.robot import serve_task_file

    if args.duration is not None and not args.duration > 0:
        raise ConfigError("--duration", "", f"{args.duration} s; give a positive time")
    serve_task_file(args.tasks, args.overrides, args.out, args.duration, args.quiet)
    return 0


def cmd_ros2_bench(args: argparse.Namespace) -> int:
    from qp_gaze.ros2.bench import main as ros2_bench_main

    return ros2_bench_main(args.argv)


def cmd_compare(args: argparse.Namespace) -> int:
    from qp_gaze.compare import Compare

    Compare(args.out, quick=args.quick, progress=not args.quiet, workers=args.workers,
            address=args.address, only=args.only, heads=args.heads,
            rendered_heads=args.rendered_heads).run()
    print(f"wrote {args.out / 'report.md'} and {args.out / 'summary.json'}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from qp_gaze.sweep.cli import run

    return run(args)


def cmd_calibrate(args: argparse.Namespace) -> int:
    from qp_gaze.calibration.run import Options, calibrate

    if args.workers is not None and args.workers < 0:
        raise ConfigError("--workers", "", f"must be 0 or more, got {args.workers}")
    opts = Options(poses=args.poses, save_images=args.save_images, progress=not args.quiet,
                   workers=args.workers)  # None: one per core, at most 2
    log = None if args.quiet else (lambda s: print(s, file=sys.stderr))
    res = calibrate(args.tasks, args.overrides, args.out, args.images, opts, log)
    if not args.quiet:
        s = res.summary
        print(json.dumps({c: {"rms_px": round(d["reprojection_rms_px"], 4),
                              "views": d["views_used"]} for c, d in s["cameras"].items()}))
    print(f"wrote {res.calibration_path}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from qp_gaze.bench import main as bench_main

    return bench_main(args.argv)


def cmd_soak(args: argparse.Namespace) -> int:
    from qp_gaze.soak import main as soak_main

    return soak_main(args.argv)


def cmd_demo(args: argparse.Namespace) -> int:
    """The browser demo: ``web/app.py`` of the checkout, or the copy an installed wheel ships
    (:mod:`qp_gaze.resources`); its folder's parent goes on ``sys.path`` for ``web.*``."""
    import importlib

    if not (resources.WEB / "app.py").is_file():
        raise QpGazeError(f"the browser demo is missing: no {resources.WEB / 'app.py'} (a "
                          "wheel built without web/?)")
    if str(resources.ROOT) not in sys.path:
        sys.path.insert(0, str(resources.ROOT))
    return int(importlib.import_module("web.app").main(args.argv))


# --------------------------------------------------------------------------- the wrapper


class _Notice(logging.Handler):
    """qp_gaze's notices (``logging.getLogger("qp_gaze")``, INFO and up) as ``qp-gaze: …``."""

    def emit(self, record: logging.LogRecord) -> None:
        print(f"qp-gaze: {record.getMessage()}", file=sys.stderr)


def _show_notices() -> None:
    log = logging.getLogger("qp_gaze")
    if not any(isinstance(h, _Notice) for h in log.handlers):
        log.addHandler(_Notice())
    log.setLevel(logging.INFO)


def main(argv: list[str] | None = None) -> int:
    """Parse the line, run the command, and turn what it raises into one line and an exit
    code: 2 for :class:`~qp_gaze.errors.QpGazeError` (bad input), 1 for anything else, 130
    for Ctrl-C; ``--debug`` prints the traceback first."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = _parser()
    args, rest = parser.parse_known_args(argv)  # every command's parser knows --debug
    if args.passthrough:
        args.argv = rest
    elif rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    _show_notices()
    try:
        return int(args.handler(args))
    except KeyboardInterrupt:
        print("qp-gaze: interrupted", file=sys.stderr)
        return 130
    except QpGazeError as exc:
        if args.debug:
            traceback.print_exc()
        print(f"qp-gaze: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return exc.exit_code
    except Exception as exc:  # a bug, or the machine: one line unless asked for more
        if args.debug:
            traceback.print_exc()
        hint = "" if args.debug else " (--debug shows the traceback)"
        print(f"qp-gaze: error: unexpected {one_line(exc)}{hint}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
