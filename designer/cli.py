"""Command-line interface: `designer init | check | generate | verify | simulate | tune | report |
log`.

Results go to stdout, errors to stderr.  Exit codes: 0 success, 1 a check or verification
failed, 2 bad input (unreadable or invalid design, bad arguments, an output path that cannot
be written), 3 an internal error (a bug: a short message, ``DESIGNER_DEBUG=1`` re-raises).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

from designer import __version__
from designer.design import DesignError, design_to_toml, load_design

EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_BUG = 0, 1, 2, 3
BUG_HINT = ("this is a bug in designer, not in your input: please report it with the command "
            "line and the design file (DESIGNER_DEBUG=1 shows the traceback)")


def _err(msg: str) -> None:
    print(f"designer: {msg}", file=sys.stderr)


def _os_reason(path: str | Path, exc: OSError, doing: str) -> str:
    """``PATH: cannot DOING: REASON`` (the OS's words) for an output path."""
    where = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(path) else ""
    return f"{path}: cannot {doing}{where}: {exc.strerror or exc}"


def _unwritable(path: Path) -> str | None:
    """Why a directory could not be created or written at ``path`` (checked without writing:
    its first existing ancestor must be a writable directory), or None."""
    p = path.absolute()
    while not p.exists() and p != p.parent:
        if p.is_symlink():
            return f"{path}: cannot write: {p} is a dangling symbolic link"
        p = p.parent
    if not p.is_dir():
        return f"{path}: cannot write: {p} is not a directory"
    if not os.access(p, os.W_OK | os.X_OK):
        return f"{path}: cannot write: {p} is not writable"
    return None


def _output_dir_problem(path: Path, option: str) -> str | None:
    """Why ``path`` cannot be the output folder of ``option``: a file there, or not writable."""
    if path.exists() and not path.is_dir():
        return f"{option} {path}: exists and is not a directory (it names a folder)"
    return _unwritable(path)


def _failed_rows(design, ignore: bool, what: str, results: list | None = None) -> bool:
    """Run the checks (or take their ``results``); report FAIL rows on stderr.  True when
    ``what`` must not go on."""
    from designer.progress import run_checks, wanted

    results = run_checks(design, wanted()) if results is None else results
    failed = [r for r in results if r.verdict == "FAIL"]
    for r in failed:
        _err(f"check failed: {r.check}: {r.value} (rule: {r.rule}; fix: {r.fix})")
    if not failed:
        return False
    if ignore:
        _err(f"--ignore-checks: {what} a design that fails {len(failed)} check(s)")
        return False
    names = ", ".join(r.check for r in failed)
    _err(f"not {what} a design that fails its checks ({names}); fix the design, or use "
         "--ignore-checks to override")
    return True


_COLOURS = {"PASS": "32", "WARN": "33", "FAIL": "1;31"}  # green, yellow, bold red


def use_colour(stream: object) -> bool:
    """Colour only on a terminal, and never with NO_COLOR set (https://no-color.org)."""
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty()) and not os.environ.get("NO_COLOR") \
        and os.environ.get("TERM") != "dumb"


def output_width(stream: object) -> int:
    """At most 100 columns; fewer on a narrower terminal (never below 60)."""
    isatty = getattr(stream, "isatty", None)
    if not (isatty and isatty()):
        return 100
    return max(60, min(100, shutil.get_terminal_size((100, 24)).columns))


def check_table(rows: list[dict[str, str]], width: int = 100, verbose: bool = False,
                colour: bool = False) -> str:
    """CHECK, VERDICT and DETAILS (the value, and the fix of a WARN or FAIL; ``verbose`` adds
    every rule and fix) within ``width`` columns; long cells wrap in their column."""
    cw = min(20, max(len(r["check"]) for r in rows))
    vw = len("VERDICT")
    dw = width - cw - vw - 4
    lines = [f"{'CHECK':<{cw}}  {'VERDICT':<{vw}}  DETAILS", f"{'-' * cw}  {'-' * vw}  {'-' * dw}"]
    for r in rows:
        details = textwrap.wrap(r["value"], dw) or [""]
        extra = [("fix: ", r["fix"])] if r["fix"] and (verbose or r["verdict"] != "PASS") else []
        if verbose:
            extra.append(("rule: ", r["rule"]))
        for label, text in extra:
            details += textwrap.wrap(text, dw, initial_indent=label, subsequent_indent="  ")
        names = textwrap.wrap(r["check"], cw) or [""]
        verdict = f"{r['verdict']:<{vw}}"
        if colour and r["verdict"] in _COLOURS:
            verdict = f"\033[{_COLOURS[r['verdict']]}m{verdict}\033[0m"
        for k in range(max(len(details), len(names))):
            name = names[k] if k < len(names) else ""
            v = verdict if k == 0 else " " * vw
            d = details[k] if k < len(details) else ""
            lines.append(f"{name:<{cw}}  {v}  {d}".rstrip())
    return "\n".join(lines)


def cmd_init(args: argparse.Namespace) -> int:
    from designer.design import default_design

    text = design_to_toml(default_design())
    if args.path == "-":
        sys.stdout.write(text)
        return EXIT_OK
    path = Path(args.path)
    if not args.path.strip():
        _err("init: empty path; name a file, e.g. design.toml ('-' for stdout)")
        return EXIT_USAGE
    if path.is_dir():
        _err(f"{path}: is a directory; name a file inside it, e.g. {path / 'design.toml'}")
        return EXIT_USAGE
    if path.exists() and not args.force:
        _err(f"{path}: exists; not overwritten (use --force)")
        return EXIT_USAGE
    if not path.parent.is_dir():
        why = ("is not a directory" if path.parent.exists() or path.parent.is_symlink() or
               any(p.is_file() for p in path.parents) else "does not exist (create it first)")
        _err(f"{path}: cannot write: {path.parent} {why}")
        return EXIT_USAGE
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}"
    try:  # a temporary file renamed into place: never a half-written design
        with open(tmp, "x", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        if tmp.exists():
            tmp.unlink()
        _err(_os_reason(path, exc, "write the design file"))
        return EXIT_USAGE
    print(path)
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    from designer.analysis import has_failure
    from designer.progress import run_checks, wanted

    design = load_design(args.design)
    results = run_checks(design, wanted())  # a bar on stderr while they run, on a terminal
    if args.json:
        doc = {
            "design": design.source,
            "hash": design.digest(),
            "ok": not has_failure(results),
            "checks": [r.to_dict() for r in results],
        }
        print(json.dumps(doc, indent=2))
    else:
        print(f"design: {design.source} ({design.digest()})")
        print(check_table([r.to_dict() for r in results], output_width(sys.stdout),
                          args.verbose, use_colour(sys.stdout)))
        n_fail = sum(r.verdict == "FAIL" for r in results)
        n_warn = sum(r.verdict == "WARN" for r in results)
        more = "" if args.verbose else " (rules: --verbose or --json)"
        print(f"\n{len(results)} checks: {n_fail} FAIL, {n_warn} WARN{more}")
    return EXIT_FAIL if has_failure(results) else EXIT_OK


def _refuse_on_failure(design, force: bool, use_cache: bool = True) -> bool:
    """Run the checks (or read them from the check cache, designer.cache) before generating;
    True when generation must stop."""
    from designer.analysis import has_failure
    from designer.cache import cached_checks
    from designer.progress import wanted

    results, _ = cached_checks(design, use_cache, wanted())
    failed = [r for r in results if r.verdict == "FAIL"]
    for r in failed:
        _err(f"check failed: {r.check}: {r.value} (rule: {r.rule}; fix: {r.fix})")
    if failed and not force:
        _err("not generating a design that fails its checks (use --ignore-checks to override)")
        return True
    return has_failure(results) and not force


def _px4_api(api: str, tree: str | None) -> str | None:
    """The PX4 module API to generate: ``api``, or with ``auto`` the one of ``tree``'s
    module.h; None (after a message) for a missing, invalid or contradicting tree."""
    from designer.codegen.px4 import Px4TreeError, detect_api

    if tree is None:
        if api == "auto":
            _err("--px4-api auto needs --px4-tree PATH (a PX4-Autopilot checkout)")
            return None
        return api
    try:
        found = detect_api(tree)
    except Px4TreeError as exc:
        _err(str(exc))
        return None
    if api not in ("auto", found):
        _err(f"--px4-api {api} contradicts --px4-tree {tree}, whose ModuleBase is the {found} "
             "API (use --px4-api auto)")
        return None
    if api == "auto":
        _err(f"--px4-tree {tree}: ModuleBase API {found}")
    return found


def cmd_generate(args: argparse.Namespace) -> int:
    from designer.codegen import generate_files
    from designer.codegen.output import OutputError, resolve_target, write_tree

    api = _px4_api(args.px4_api, args.px4_tree)
    if api is None:
        return EXIT_USAGE
    design = load_design(args.design)
    try:  # refuse an output that can never be replaced before running anything
        resolve_target(args.output)
    except OutputError as exc:
        _err(str(exc))
        return EXIT_USAGE
    if _refuse_on_failure(design, args.ignore_checks, not args.no_cache):
        return EXIT_FAIL
    try:
        files = generate_files(design, px4_api=api, math=args.math, px4_layout=args.px4_layout)
        result = write_tree(files, args.output, force=args.force)
    except (OutputError, ValueError) as exc:
        _err(str(exc))
        return EXIT_USAGE
    if result.restored:
        _err(f"{args.output}: put back the tree a killed run had left aside")
    if result.cleaned:
        _err(f"{args.output}: removed leftovers of killed runs: {', '.join(result.cleaned)}")
    for rel in result.written:
        print(Path(args.output) / rel)
    if not result.changed:
        _err(f"{args.output}: up to date ({len(result.written)} files)")
    return EXIT_OK


def cmd_verify(args: argparse.Namespace) -> int:
    from designer.progress import Steps, wanted
    from designer.verify import check_manifest, design_mismatch, inspect_output, main_verify

    design = load_design(args.design)
    if not Path(args.dir).is_dir():
        _err(f"{args.dir}: no such directory; run `designer generate -o {args.dir}` first")
        return EXIT_USAGE
    try:
        info = inspect_output(args.dir)
    except OSError as exc:
        _err(_os_reason(args.dir, exc, "read the generated directory"))
        return EXIT_USAGE
    if not info.cores:
        _err(f"{args.dir}: holds no generated C core (c/<prefix>_f32.c); run "
             f"`designer generate -o {args.dir}` first")
        return EXIT_USAGE
    edited = info.manifest is not None and check_manifest(args.dir, info.manifest)[0]
    mismatch = None if edited else design_mismatch(design, args.dir, info)
    if mismatch:  # (an edited file's design hash is not evidence: verify names the file)
        _err(mismatch)
        return EXIT_USAGE
    with Steps(1 + len(info.cores_of(design.module.c_prefix)), "verify", wanted()) as bar:
        ok, text = main_verify(design, args.dir, n=args.cases, on_step=bar.start)
    print(text)
    return EXIT_OK if ok else EXIT_FAIL


def cmd_simulate(args: argparse.Namespace) -> int:
    from designer.analysis.positivity import check_positivity
    from designer.progress import run_checks
    from designer.sim import MonteCarloSpec, Unstable, run_montecarlo, run_simulation
    from designer.sim.montecarlo import preset_spec
    from designer.sim.run import max_montecarlo, resolve_arguments

    design = load_design(args.design)
    out = Path(args.out)
    progress = not args.quiet and sys.stderr.isatty()
    try:  # every argument before anything runs or is written
        scs, controllers, _ = resolve_arguments(design, args.scenario, args.controllers,
                                                args.plant, args.backend)
    except KeyError as exc:
        _err(str(exc).strip("'\""))
        return EXIT_USAGE
    except ValueError as exc:
        _err(str(exc))
        return EXIT_USAGE
    if args.montecarlo:
        n_mc = len(controllers) if args.controllers else len(MonteCarloSpec().controllers)
        if args.montecarlo > max_montecarlo(n_mc):
            _err(f"--montecarlo {args.montecarlo}: at most {max_montecarlo(n_mc)} flights for "
                 f"{n_mc} controller(s) (their per-flight results must fit 1 GiB)")
            return EXIT_USAGE
    reason = _output_dir_problem(out, "--out")
    if reason:
        _err(reason)
        return EXIT_USAGE
    positivity = check_positivity(design)
    if positivity.verdict == "FAIL":  # no plant can be built: --ignore-checks cannot help
        _err(f"cannot simulate: {positivity.value} ({positivity.rule}); fix: {positivity.fix}")
        return EXIT_FAIL
    if _failed_rows(design, args.ignore_checks, "simulating", run_checks(design, progress)):
        return EXIT_FAIL
    try:
        if not args.quiet and args.backend == "compiled" and (args.plant != "euler"
                                                              or args.montecarlo):
            # the rigid-plant flights use the compiled kernel: say so when it compiles
            from designer.sim.kernel import warm_up

            warm_up(design, notify=_err)
        res = run_simulation(design, args.scenario, args.controllers, out, seed=args.seed,
                             plant=args.plant, progress=progress, plots=not args.no_plots,
                             backend=args.backend, precision=args.precision,
                             rival_tuning=args.rival_tuning)
        if args.montecarlo:
            chosen = {} if args.controllers is None else {"controllers": tuple(args.controllers)}
            # the scenarios named (each a NAME|FILE and the name its files carry), else load
            flown = (list(zip(args.scenario, scs, strict=True)) if args.scenario
                     else [(MonteCarloSpec().scenario, MonteCarloSpec().scenario)])
            runs = [(preset_spec(args.plant, scenario=source, precision=args.precision,
                                 rival_tuning=args.rival_tuning, **chosen),
                     "montecarlo" if len(flown) == 1 else f"montecarlo_{name}")
                    for source, name in flown]

            def fly(client=None) -> None:  # noqa: ANN001 - a dask.distributed.Client
                for spec, stem in runs:
                    run_montecarlo(design, args.montecarlo, args.seed, out, progress=progress,
                                   workers=args.workers, spec=spec, backend=args.backend,
                                   client=client, drop_diverged=args.drop_diverged, stem=stem)

            if args.scheduler:  # every chunk of flights a task of that Dask cluster
                from designer.sim.montecarlo import dask_client

                try:
                    with dask_client(args.scheduler) as client:
                        fly(client)
                except OSError as exc:  # no scheduler there, or it went away
                    _err(f"--scheduler {args.scheduler}: {exc}")
                    return EXIT_USAGE
            else:
                fly()
            if len(flown) > 1:  # montecarlo.md: every scenario's table, in the order named
                (out / "montecarlo.md").write_text("\n".join(
                    (out / f"montecarlo_{name}.md").read_text(encoding="utf-8")
                    for _, name in flown), encoding="utf-8")
    except Unstable as exc:
        _err(f"unstable: {exc}")
        return EXIT_FAIL
    except (KeyError, ValueError) as exc:
        _err(str(exc).strip("'\""))
        return EXIT_USAGE
    except OSError as exc:
        _err(_os_reason(out, exc, "write the simulation results"))
        return EXIT_USAGE
    for name in res.tables:
        md = out / f"table2_{name}.md"
        print(md.read_text(encoding="utf-8"))
    print((out / "oscillations.md").read_text(encoding="utf-8"))
    if args.montecarlo:
        print((out / "montecarlo.md").read_text(encoding="utf-8"))
    _err(f"wrote {out}")
    return EXIT_OK


def _tune_log(spec) -> Callable:  # noqa: ANN001 - a TuneSpec
    """Progress without a terminal (a log, CI): one stderr line per tenth of the budget."""
    t0, shown = time.perf_counter(), [0]

    def log(result) -> None:  # noqa: ANN001 - a TuneResult
        n = len(result.candidates)
        if 10 * n // spec.budget <= shown[0] and n < spec.budget:
            return
        shown[0] = 10 * n // spec.budget
        dt = time.perf_counter() - t0
        best = result.best
        _err(f"tune: {n}/{spec.budget} candidates in {dt:.0f} s (ETA "
             f"{dt / n * (spec.budget - n):.0f} s), {len(result.rejected)} rejected, "
             f"{sum(c.feasible for c in result.candidates)} meeting every constraint, best J "
             + (f"{best.score['J']:.4g}" if best else "none yet"))

    return log


def cmd_tune(args: argparse.Namespace) -> int:
    from designer.sim.scenarios import ScenarioError, get_scenario
    from designer.tune import (
        CUTOFF_RANGE,
        KD_RANGE,
        KP_RANGE,
        RATE_D_RANGE,
        SCENARIO_SETS,
        Objective,
        TuneError,
        TuneSpec,
        candidate_base,
        exempt_warns,
        run_tune,
        search_space,
    )
    from designer.tune_report import write_outputs

    design = load_design(args.design)
    out = Path(args.out)
    try:
        objective = Objective.parse(args.objective, args.statistic)
        names: list[str] = []
        for s in args.scenario or ["hover+load"]:
            names += SCENARIO_SETS.get(s, (s,))
        for s in names:
            get_scenario(s)
        if len(set(names)) != len(names):
            raise TuneError(f"--scenario: {', '.join(names)}: a scenario given twice")
    except (TuneError, ScenarioError) as exc:
        _err(str(exc))
        return EXIT_USAGE
    for path, what in ((out, "--out"), (Path(args.output).parent if args.output else None,
                                        "-o")):
        if path is None:
            continue
        reason = _output_dir_problem(path, what)
        if reason:
            _err(reason)
            return EXIT_USAGE
    spec = TuneSpec(plant=args.plant, scenarios=tuple(names), objective=objective,
                    budget=args.budget, seed=args.seed, flights=args.flights, batch=args.batch,
                    linear_zone=not args.no_linear_zone, hover_seeds=args.hover_seeds,
                    nu=not args.no_nu, torque_max=args.torque_max,
                    require_pass=args.require_pass, gains=args.gains,
                    torque_input=args.torque_input, cutoff_axes=tuple(args.torque_cutoff),
                    rate_observer=tuple(args.rate_observer),
                    cutoff_range=tuple(args.cutoff_range) if args.cutoff_range else CUTOFF_RANGE,
                    rate_d_axes=tuple(args.rate_d),
                    rate_d_range=tuple(args.rate_d_range) if args.rate_d_range else RATE_D_RANGE,
                    L_range=tuple(args.L_range) if args.L_range else None,
                    zone_range=((args.zone_range[0], args.zone_range[1]),
                                (args.zone_range[2], args.zone_range[3]))
                    if args.zone_range else None,
                    L_per_axis=args.L_per_axis,
                    kp_range=tuple(args.kp_range) if args.kp_range else KP_RANGE,
                    kd_range=tuple(args.kd_range) if args.kd_range else KD_RANGE)
    try:  # a bad space, or a row no candidate can PASS under --require-pass: refused before
        search_space(design, spec)  # any flight
        exempt_warns(candidate_base(design, spec), spec)
    except TuneError as exc:
        _err(str(exc))
        return EXIT_USAGE
    progress = not args.quiet and sys.stderr.isatty()
    import contextlib

    from designer.sim.montecarlo import dask_client

    where = (f"the Dask cluster at {args.scheduler}" if args.scheduler else
             f"a LocalCluster of {args.workers} worker processes" if args.workers > 1
             else "this process")
    _err(f"tune: {spec.budget} candidates in batches of {spec.batch} on {where}")
    interrupted = False
    try:
        with (dask_client(args.scheduler, args.workers) if args.scheduler or args.workers > 1
              else contextlib.nullcontext()) as client:
            result = run_tune(design, spec, client=client, progress=progress,
                              on_batch=None if progress or args.quiet else _tune_log(spec))
    except TuneError as exc:
        _err(str(exc))
        return EXIT_USAGE
    except OSError as exc:  # e.g. a scheduler that cannot be reached
        _err(f"--scheduler {args.scheduler}: {exc}" if args.scheduler else str(exc))
        return EXIT_USAGE
    interrupted = result.interrupted
    try:
        files = write_outputs(result, design, out,
                              Path(args.output) if args.output else None)
    except OSError as exc:
        _err(_os_reason(out, exc, "write the tune results"))
        return EXIT_USAGE
    print(files["tune.md"].read_text(encoding="utf-8"))
    best = result.best
    if best is None:
        _err(f"no candidate passed the checks ({len(result.candidates)} rejected); wrote {out}")
        return 130 if interrupted else EXIT_FAIL
    if not best.feasible:
        _err("the result does not meet every constraint (see tune.md): a longer search "
             "(--budget) or another objective may")
    if result.exempt:
        _err(f"the result WARNs on {', '.join(result.exempt)}, which no candidate can change "
             "(see tune.md; --require-pass refuses it, --torque-max hover settles Actuators' "
             "torque_max)")
    _err(f"wrote {files['tuned']} and {out}" + (" (interrupted: the best so far)"
                                                if interrupted else ""))
    return 130 if interrupted else EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    from designer.progress import run_checks, wanted
    from designer.sim import write_report

    design = load_design(args.design)
    out = Path(args.out)
    results = out / "results.json"
    if not results.is_file():
        _err(f"{out}: no simulation results; run `designer simulate --out {out}` first")
        return EXIT_USAGE
    try:
        made_from = json.loads(results.read_text(encoding="utf-8")).get("design_digest")
    except (OSError, ValueError, AttributeError) as exc:
        _err(f"{results}: unreadable simulation results ({exc}); run `designer simulate "
             f"--out {out}` again")
        return EXIT_USAGE
    if made_from != design.digest():
        design_arg = "" if args.design is None else f" {args.design}"
        _err(f"{results}: simulated from design hash {made_from}, not {design.source} (hash "
             f"{design.digest()}): run `designer simulate{design_arg} --out {out}` first, or "
             "report the design that made these results")
        return EXIT_USAGE
    checks = run_checks(design, wanted())  # once, with a bar on a terminal
    if _failed_rows(design, args.ignore_checks, "reporting", checks):
        return EXIT_FAIL
    rows = [r.to_dict() for r in checks]
    try:
        md = write_report(design, out, rows)
    except OSError as exc:
        _err(_os_reason(out, exc, "write the report"))
        return EXIT_USAGE
    print(md)
    print(md.with_suffix(".html"))
    return EXIT_OK


def cmd_log(args: argparse.Namespace) -> int:
    from designer.flightlog import LogError, compute_metrics, read_ulog
    from designer.flightlog.report import report_text, write_outputs

    out = Path(args.out) if args.out else None
    if out is not None and out.exists() and not out.is_dir():
        _err(f"--out {out}: exists and is not a directory")
        return EXIT_USAGE
    authority = None
    if args.design:
        from designer.geometry import torque_authority

        authority = torque_authority(load_design(args.design).vehicle)
    logs, bad = [], False
    for path in args.ulog:
        try:
            logs.append(read_ulog(path))
        except LogError as exc:
            _err(str(exc))
            bad = True
    if bad:
        return EXIT_USAGE
    metrics = []
    for log in logs:
        if log.corrupt:
            _err(f"{log.path}: corrupt or truncated ULog; read up to the damage")
        try:
            metrics.append(compute_metrics(log))
        except Exception as exc:  # a log the metrics cannot handle: name it, no traceback
            _err(f"{log.path}: cannot evaluate ({type(exc).__name__}: {exc}); "
                 "this is a designer bug, please report it with the log")
            return EXIT_USAGE
    print(report_text(metrics, authority))
    if out is not None:
        try:
            write_outputs(metrics, out, authority)
        except OSError as exc:
            _err(f"--out {out}: cannot write ({exc.strerror or exc})")
            return EXIT_USAGE
        _err(f"wrote {out}")
    return EXIT_OK


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a positive integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a positive integer")
    return value


def _bounded_int(lo: int, hi: int, why: str):
    """argparse type: an integer in [lo, hi] (``why`` explains the upper bound)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: must be an integer in [{lo}, {hi}]") \
                from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text!r}: must be an integer in [{lo}, {hi}]"
                                             + (f" ({why})" if value > hi else ""))
        return value

    return parse


def _positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number > 0") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number > 0")
    return value


def _axes_list(text: str) -> tuple[str, ...]:
    """argparse type of tune --torque-cutoff and --rate-observer: distinct axes among roll,
    pitch, yaw."""
    from designer.design import AXES

    names = tuple(a.strip() for a in text.split(","))
    if any(a not in AXES for a in names) or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated list of distinct axes "
                                         f"among {', '.join(AXES)}")
    return names


MAX_CASES = 100_000  # verify: ~7 kB per case (0.7 GB, about a minute at the bound)
MAX_WORKERS = 256
MAX_SEED = 2**63 - 1


def _controller_list(text: str) -> list[str]:
    """argparse type of --controllers: a non-empty comma-separated list without repeats."""
    names = [c.strip() for c in text.split(",")]
    if not text.strip() or any(not c for c in names):
        raise argparse.ArgumentTypeError(
            f"{text!r}: an empty name; give a comma-separated list such as ctsmbaadc,px4")
    dupes = sorted({c for c in names if names.count(c) > 1})
    if dupes:
        raise argparse.ArgumentTypeError(f"{text!r}: {', '.join(dupes)} given twice")
    return names


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="designer",
        description="CTSMBAADC quadrotor attitude controller: design file -> stability checks "
        "-> C99 + PX4 module -> verification against the Python reference.",
        epilog="Exit status: 0 ok, 1 a check or verification failed, 2 bad input, 3 internal "
        "error (a bug; DESIGNER_DEBUG=1 shows the traceback).",
    )
    p.add_argument("--version", action="version", version=f"designer {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    s = sub.add_parser(
        "init",
        help="write the paper's design as a commented TOML file",
        description="Write the built-in (paper) design as a commented TOML file.",
    )
    s.add_argument(
        "path",
        nargs="?",
        default="design.toml",
        help="file to write (default design.toml; '-' for stdout)",
    )
    s.add_argument("--force", action="store_true", help="overwrite an existing file")
    s.set_defaults(func=cmd_init)

    s = sub.add_parser(
        "check",
        help="check the stability conditions of a design",
        description="Check Lemma 1, Hurwitz, positivity, nonsingularity, observer "
        "convergence, reaching time and the discrete closed loop.",
    )
    s.add_argument("design", nargs="?", help="design TOML (default: the built-in paper design)")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.add_argument("-v", "--verbose", action="store_true",
                   help="also every check's rule (and fix) in the table")
    s.set_defaults(func=cmd_check)

    s = sub.add_parser("generate", help="generate the C99 core and the PX4 module",
                       description="Run the checks, then write the C99 core (float32, float64) "
                       "and the PX4 module atomically into DIR.")
    s.add_argument("design", nargs="?", help="design TOML (default: the built-in paper design)")
    s.add_argument("-o", "--output", default="generated", metavar="DIR",
                   help="output directory (default: generated)")
    s.add_argument("--px4-api", choices=("main", "v1.16", "auto"), default="main",
                   help="PX4 ModuleBase flavour: main (non-template ModuleBase with a "
                   "Descriptor, current PX4; default), v1.16 (template, PX4 <= v1.16) or auto "
                   "(read from --px4-tree)")
    s.add_argument("--px4-tree", metavar="PATH",
                   help="PX4-Autopilot checkout whose platforms/common/include/"
                   "px4_platform_common/module.h --px4-api auto reads (with main or v1.16: "
                   "checked against it)")
    s.add_argument("--px4-layout", choices=("external", "in-tree"), default="external",
                   help="external: for EXTERNAL_MODULES_LOCATION (default); in-tree: for "
                   "PX4's src/modules, plus px4/<module>.px4board with the board line")
    s.add_argument("--math", choices=("exact", "fast"), default="exact",
                   help="float32 powers/atan2/asin: libm (exact, default) or the polynomial "
                        "helpers (fast; error bounds in docs/target.md)")
    s.add_argument("--ignore-checks", action="store_true",
                   help="generate even if a stability check fails")
    s.add_argument("--no-cache", action="store_true",
                   help="run the checks even when their results for this design, generator "
                   "and checks' source are cached (designer cache dir, checks/)")
    s.add_argument("--force", action="store_true",
                   help="also replace generated files that were edited by hand (a file "
                   "designer did not write is never touched)")
    s.set_defaults(func=cmd_generate)

    s = sub.add_parser("verify", help="compile the generated C and compare it with Python",
                       description="Compile DIR/c with gcc (float32, float64), load it with "
                       "ctypes and compare one step with the Python references.")
    s.add_argument("dir", nargs="?", default="generated",
                   help="directory written by `designer generate` (default: generated)")
    s.add_argument("--design", help="design TOML the code was generated from (default: built-in)")
    s.add_argument("-n", "--cases", type=_bounded_int(1, MAX_CASES, "about 7 kB of memory per "
                                                      "case"), default=10000,
                   help=f"number of random cases (default 10000, at most {MAX_CASES})")
    s.set_defaults(func=cmd_verify)

    s = sub.add_parser("simulate", help="simulate the paper's experiments against rival laws",
                       description="Closed-loop simulation of Section IV (stabilisation, tracking, "
                       "load) with CTSMBAADC and rival controllers: Table II-shaped ISE/IADU "
                       "tables on stdout, CSV/markdown/plots in --out, optional Monte-Carlo.")
    s.add_argument("design", nargs="?", help="design TOML (default: the built-in paper design)")
    s.add_argument("--scenario", action="append", metavar="NAME|FILE",
                   help="stabilisation, tracking, load or a scenario TOML (repeatable; "
                   "default: all three)")
    s.add_argument("--controllers", type=_controller_list, metavar="LIST",
                   help="comma-separated: ctsmbaadc,ctsmbaadc_ff,bssmc,bssmc_sign,tc,"
                   "tc_explicit,anftsmc,px4 (default: all)")
    s.add_argument("--plant", choices=("rigid", "euler", "ideal-rigid", "sih"),
                   default="rigid",
                   help="rigid: realistic (motors, noise, delay; default); euler: the paper's "
                   "eq. 2; ideal-rigid: rigid body without noise or lag; sih: PX4's SIH quad "
                   "(50 ms motors, its gyro noise)")
    s.add_argument("--seed", type=_bounded_int(0, MAX_SEED, "a 64-bit seed"), default=0,
                   help="random seed, a non-negative integer (default 0)")
    s.add_argument("--montecarlo", type=_positive_int, metavar="N",
                   help="also run N randomised flights per controller of --controllers on each "
                   "--scenario given, or on the load scenario without --scenario (the "
                   "documented Monte-Carlo); any scenario can be flown, as every flight's plant "
                   "carries the 117 g load at arm length in a random direction.  Randomised "
                   "around the --plant preset: rigid motor lag 8-20 ms, another preset's "
                   "+-20 %%, noise 0-2x the preset's.  Writes montecarlo.{md,csv,json}; with "
                   "several scenarios montecarlo_<scenario>.* and montecarlo.md holding all")
    s.add_argument("--drop-diverged", action="store_true",
                   help="count the Monte-Carlo flights that diverge and leave them out of the "
                   "statistics (default: a diverged flight fails the run)")
    s.add_argument("--workers", type=_bounded_int(1, MAX_WORKERS, "more threads than cores "
                                                  "only slow the run down"), default=1,
                   help="threads/processes for the Monte-Carlo (default 1)")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the Monte-Carlo on the Dask cluster of this scheduler, e.g. "
                   "tcp://10.0.0.5:8786 (same numbers as in this process)")
    s.add_argument("--backend", choices=("compiled", "numpy"), default="compiled",
                   help="rigid-plant flights in the compiled kernel, CTSMBAADC being the "
                   "generated C core (default), or the numpy model and oracle they are checked "
                   "against (slower)")
    s.add_argument("--precision", choices=("f32", "f64"), default="f32",
                   help="of the generated C core flown by the compiled kernel: f32 (what the "
                   "PX4 module runs, default) or f64 (equal to the numpy oracle to ~1e-11)")
    s.add_argument("--rival-tuning", choices=("judged", "ideal"), default="judged",
                   help="the equal-effort rule's tuning flight: judged (each scenario's own "
                   "plant and full window, default) or ideal (the former 4 s disturbed "
                   "stabilisation on the ideal Euler plant)")
    s.add_argument("--out", default="sim", metavar="DIR", help="output folder (default: sim)")
    s.add_argument("--no-plots", action="store_true", help="skip the figures")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    s.add_argument("--ignore-checks", action="store_true",
                   help="simulate even if a stability check fails (not a Positivity failure)")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("tune", help="search the gains, every candidate passing the checks",
                       description="Search k1, k2 (per axis; or kp, kd: --gains kpkd), rho, "
                       "L, nu, linear_zone (and torque_cutoff: --torque-cutoff) of a "
                       "design to minimise a Monte-Carlo objective on a plant preset; every "
                       "candidate must pass the checks (a FAIL is rejected and counted). "
                       "Writes the tuned design (-o), DIR/tune.md, pareto.md/png, trials.csv.")
    s.add_argument("design", nargs="?", help="start design TOML (default: the built-in paper "
                   "design)")
    s.add_argument("--plant", choices=("rigid", "ideal-rigid", "sih"), default="sih",
                   help="plant preset flown (default sih: PX4's SIH quad, 50 ms motors)")
    s.add_argument("--scenario", action="append", metavar="NAME|FILE",
                   help="scenario (repeatable): hover, load, stabilisation, tracking, a TOML "
                   "file, or the sets hover+load (default) and paper (the three of Section IV)")
    s.add_argument("--objective", default="ise+0.2*iadu",
                   help="'ise' or 'ise+W*iadu': the statistic of ISE plus W times that of the "
                   "motors' IADU, each relative to the start design (default ise+0.2*iadu)")
    s.add_argument("--statistic", choices=("p50", "p95", "max"), default="p95",
                   help="over the Monte-Carlo flights (default p95)")
    s.add_argument("--budget", type=_bounded_int(1, 100_000, "candidates"), default=100,
                   help="candidates to evaluate beyond the start design (default 100)")
    s.add_argument("--seed", type=_bounded_int(0, 2**32 - 1, "optuna's seed range"), default=0,
                   help="seed of the sampler and of the Monte-Carlo flights (default 0)")
    s.add_argument("--flights", type=_bounded_int(1, 10_000, "per candidate"), default=32,
                   help="Monte-Carlo flights per scenario and candidate (default 32)")
    s.add_argument("--batch", type=_bounded_int(1, 256, "candidates at a time"), default=4,
                   help="candidates asked and evaluated in parallel at a time (default 4; the "
                   "result depends on it, never on --workers)")
    s.add_argument("--workers", type=_bounded_int(1, MAX_WORKERS, "more processes than cores "
                                                  "only slow the run down"),
                   default=min(2, os.cpu_count() or 1),
                   help="worker processes of the LocalCluster on this machine (default: 2, or "
                   "the cores if fewer; 1 runs in this process)")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask cluster's scheduler, e.g. tcp://10.0.0.5:8786")
    s.add_argument("--no-linear-zone", action="store_true",
                   help="keep the start design's controller.linear_zone")
    s.add_argument("--no-nu", action="store_true",
                   help="keep the start design's controller.nu (default: searched in [1, 10] "
                   "rad/s^3, from where the Reaching time row passes)")
    s.add_argument("--hover-seeds", type=_bounded_int(1, 100, "hovers per candidate"), default=3,
                   metavar="N",
                   help="limit-cycle hovers per candidate, noise seeds SEED .. SEED+N-1 (the "
                   "flights of `designer simulate --seed`); a cycle at any seed violates the "
                   "constraint (default 3)")
    s.add_argument("--torque-max", choices=("design", "hover"), default="design",
                   help="vehicle.torque_max of every candidate: the start design's (default) "
                   "or the frame's hover torque, the Actuators row's PASS bound")
    s.add_argument("--require-pass", action="store_true",
                   help="every WARN row violates a constraint, also those no candidate can "
                   "change (then refused before the search, exit 2, with the fix); default: "
                   "those are left out and reported")
    s.add_argument("--gains", choices=("k1k2", "kpkd"), default="k1k2",
                   help="k1k2 (default): k1, k2 per axis around the start's; kpkd: the linear "
                   "zone's kp in [1, 300] 1/s^2 and kd in [1, 40] 1/s per axis, k1 = kp "
                   "eps_e^(1-alpha1), k2 = kd eps_r^(1-alpha2) (far more candidates pass the "
                   "Small-signal gain row)")
    s.add_argument("--kp-range", type=_positive_float, nargs=2, metavar=("LO", "HI"),
                   help="with --gains kpkd: range of every axis's kp, 1/s^2 (default 1 300)")
    s.add_argument("--kd-range", type=_positive_float, nargs=2, metavar=("LO", "HI"),
                   help="with --gains kpkd: range of every axis's kd, 1/s (default 1 40)")
    s.add_argument("--torque-input", choices=("design", "applied", "motors"), default="design",
                   help="observer.torque_input of every candidate: the start design's "
                   "(default), or fixed ('motors': the observer models the motor lag)")
    s.add_argument("--rate-observer", type=_axes_list, default=(), metavar="AXES",
                   help="controller.rate_source = \"observer\" on these axes of every "
                   "candidate (the law's rate from the observer's estimate), e.g. roll,pitch")
    s.add_argument("--torque-cutoff", type=_axes_list, default=(), metavar="AXES",
                   help="search controller.torque_cutoff (the output low-pass, Hz) on these "
                   "axes, e.g. yaw or roll,pitch,yaw (default: the start's, not searched)")
    s.add_argument("--cutoff-range", type=_positive_float, nargs=2, metavar=("LO", "HI"),
                   help="range of the searched torque_cutoff, Hz, log-uniform (default 0.5 5)")
    s.add_argument("--rate-d", type=_axes_list, default=(), metavar="AXES",
                   help="search controller.rate_d (the D term: phase lead against the motor "
                   "lag) on these axes, e.g. roll,pitch (default: the start's, not searched)")
    s.add_argument("--rate-d-range", type=_positive_float, nargs=2, metavar=("LO", "HI"),
                   help="range of the searched rate_d, dimensionless, log-uniform "
                   "(default 0.01 1.5)")
    s.add_argument("--L-range", dest="L_range", type=_positive_float, nargs=2,
                   metavar=("LO", "HI"),
                   help="range of observer.L, rad/s^4, log-uniform (default: 0.2-5x the "
                   "start's)")
    s.add_argument("--zone-range", type=_positive_float, nargs=4,
                   metavar=("E_LO", "E_HI", "R_LO", "R_HI"),
                   help="ranges of the searched controller.linear_zone, eps_e rad and eps_r "
                   "rad/s, log-uniform (default 0.001 0.05 0.01 1; e.g. eps_r above the gyro "
                   "noise so that the law is linear at it)")
    s.add_argument("--L-per-axis", dest="L_per_axis", action="store_true",
                   help="search observer.L per axis (roll, pitch, yaw), each in the L range; "
                   "always so when the start design has L per axis")
    s.add_argument("-o", "--output", metavar="TUNED.toml",
                   help="the tuned design file (default DIR/tuned.toml)")
    s.add_argument("--out", default="tune", metavar="DIR",
                   help="folder of the report, Pareto front and trials (default: tune)")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_tune)

    s = sub.add_parser("report", help="one markdown/HTML page: checks, comparison, plots",
                       description="Write DIR/report.md and DIR/report.html from the stability "
                       "checks and the results of `designer simulate --out DIR`.")
    s.add_argument("design", nargs="?", help="design TOML (default: the built-in paper design)")
    s.add_argument("--out", default="sim", metavar="DIR",
                   help="folder written by `designer simulate` (default: sim)")
    s.add_argument("--ignore-checks", action="store_true",
                   help="report even if a stability check fails")
    s.set_defaults(func=cmd_report)

    s = sub.add_parser("log", help="read PX4 flight logs: phases, tracking, effort, oscillations",
                       description="Read PX4 ULog files (.ulg or .ulg.xz) and print, one column "
                       "per log: flight phases, attitude-error RMS/max and ISE, torque-setpoint "
                       "IADU and variation, motor variation and saturation, the dominant "
                       "oscillation per axis, failsafes and warnings.")
    s.add_argument("ulog", nargs="+", metavar="ULOG", help="PX4 log file(s), .ulg or .ulg.xz")
    s.add_argument("--design", help="design TOML: also give torques in N m (PX4 allocator)")
    s.add_argument("--out", metavar="DIR",
                   help="also write DIR/summary.md and DIR/<log>/ (CSV, PNG plots)")
    s.set_defaults(func=cmd_log)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: 0 for --help/--version, 2 for usage errors
        return int(exc.code or 0)
    try:
        return int(args.func(args))
    except DesignError as exc:
        _err(str(exc))
        return EXIT_USAGE
    except BrokenPipeError:
        return EXIT_OK
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except Exception as exc:  # the one guard: a traceback never reaches a user
        if os.environ.get("DESIGNER_DEBUG") == "1":
            raise
        text = str(exc)
        text = text if len(text) <= 300 else text[:300] + " ..."
        _err(f"internal error: {type(exc).__name__}: {text}")
        _err(BUG_HINT)
        return EXIT_BUG


if __name__ == "__main__":
    sys.exit(main())
