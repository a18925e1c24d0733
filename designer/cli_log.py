"""``designer log``: the flight-log commands' dispatch (:mod:`designer.flightlog`), apart
from :mod:`designer.cli`.  Like it, every function imports the modules it runs on inside it
(``designer --help`` stays fast)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

EXIT_OK, EXIT_USAGE = 0, 2


def cmd_log(args: argparse.Namespace, _err: Callable[[str], None], width: int) -> int:
    """``designer log``: read the logs, then the mode its flags choose (the report, --table2,
    --replay or --mission, --px4-match); ``_err`` prints a message to stderr, ``width``
    is the terminal's."""
    from designer.flightlog import LogError, compute_metrics, read_ulog
    from designer.flightlog.report import report_text, write_outputs
    from designer.geometry import torque_authority
    from designer.laws import loading

    out = Path(args.out) if args.out else None
    if out is not None and out.exists() and not out.is_dir():
        _err(f"--out {out}: exists and is not a directory")
        return EXIT_USAGE
    # a law's section read as check reads it
    design = loading.load(args.design, getattr(args, "law", None))[0] if args.design else None
    authority = None if design is None else torque_authority(design.vehicle)
    logs, bad = [], False
    for path in args.ulog:
        try:
            logs.append(read_ulog(path))
        except LogError as exc:
            _err(str(exc))
            bad = True
    if bad:
        return EXIT_USAGE
    chosen = [f for f, on in (("--replay", args.replay), ("--mission", args.mission),
                              ("--table2", args.table2), ("--px4-match", args.px4_match)) if on]
    if len(chosen) > 1:
        _err(f"{' and '.join(chosen)}: choose one")
        return EXIT_USAGE
    if args.px4_match:
        from designer.flightlog.px4_match import command as match_command

        return match_command(logs, out, _err)
    if args.replay or args.mission:
        from designer.flightlog.replay import command as replay_command

        return replay_command(logs, design, args.plant, args.controller,
                              None if out is None else out, _err, with_mission=args.mission)
    if args.table2:
        from designer.flightlog.table2 import command

        return command(logs, authority, None if design is None else design.loop.rate_hz,
                       args.experiment, out, _err)
    metrics = []
    for log in logs:
        if log.corrupt:
            _err(f"{log.path}: cut or damaged ({log.damage}); read up to the damage")
        try:
            metrics.append(compute_metrics(log))
        except Exception as exc:  # a log the metrics cannot handle: name it, no traceback
            _err(f"{log.path}: cannot evaluate ({type(exc).__name__}: {exc}); "
                 "this is a designer bug, please report it with the log")
            return EXIT_USAGE
        for w in metrics[-1].slow_logging:
            _err(f"{log.path}: warning: {w}")
    print(report_text(metrics, authority, width))
    if out is not None:
        try:
            write_outputs(metrics, out, authority)
        except OSError as exc:
            _err(f"--out {out}: cannot write ({exc.strerror or exc})")
            return EXIT_USAGE
        _err(f"wrote {out}")
    return EXIT_OK
