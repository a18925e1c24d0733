"""Command-line interface: `designer init | check | generate | verify | simulate | tune | report |
log`.

Results go to stdout, errors to stderr.  Exit codes: 0 success, 1 a check or verification
failed, 2 bad input (unreadable or invalid design, bad arguments, an output path that cannot
be written), 3 an internal error (a bug: a short message, ``DESIGNER_DEBUG=1`` re-raises).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

from designer import cli_law, cli_log, cli_parser
from designer.cache import write_text_atomic
from designer.design import DesignError

# Each command imports the modules it runs on inside its ``cmd_*`` function (and the helpers
# it calls): loading the checks, the code generators or the simulator takes seconds (sympy,
# casadi, numba), so ``designer --help``, ``designer init`` and a bad argument answer at once.
# Below the CLI no module imports inside functions except for optional heavy dependencies
# (matplotlib, dask.distributed, optuna, pyulog, scipy's one use); see docs/architecture.md.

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
    return _probe(path, p)


def _probe(path: Path, folder: Path) -> str | None:
    """Why no file can be created in the existing ``folder`` (a file made and removed at once:
    /proc, /sys, a read-only mount answer here even to root), or None."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".designer-probe-", dir=folder)
    except OSError as exc:
        return f"{path}: cannot write: cannot create a file in {folder} ({exc.strerror or exc})"
    os.close(fd)
    os.unlink(probe)
    return None


def _file_target_problem(path: Path, option: str, example: str) -> str | None:
    """Why ``path`` cannot be a file written by ``option`` (init's PATH, tune's -o): empty, a
    directory, under a missing folder or a file, or in a folder that takes no new file.  A
    missing parent folder is refused, not created (``example``: the file name to suggest)."""
    if not str(path).strip():
        return f"{option}: empty path; name a file, e.g. {example}"
    if path.is_dir():
        return f"{option} {path}: is a directory; name a file inside it, e.g. {path / example}"
    parent = path.parent
    if not parent.is_dir():
        why = ("is not a directory" if parent.exists() or parent.is_symlink() or
               any(p.is_file() for p in path.parents) else "does not exist (create it first)")
        return f"{path}: cannot write: {parent} {why}"
    if path.exists() and not path.is_file():
        return f"{option} {path}: exists and is not a regular file"
    return _probe(path, parent)


def _output_dir_problem(path: Path, option: str) -> str | None:
    """Why ``path`` cannot be the output folder of ``option``: a file there, or not writable."""
    if path.exists() and not path.is_dir():
        return f"{option} {path}: exists and is not a directory (it names a folder)"
    return _unwritable(path)


def _failed_rows(design, ignore: bool, what: str, results: list | None = None) -> bool:
    """Run the checks (or take their ``results``); report FAIL rows on stderr.  True when
    ``what`` must not go on."""
    from designer.analysis.runner import run_checks
    from designer.progress import wanted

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


MIN_WIDTH = 40  # columns: narrower terminals get tables of this width


def terminal_width(stream: object) -> int:
    """The columns tables fit in: ``COLUMNS`` when set, else the terminal's (when ``stream``
    is one), else 80; never below MIN_WIDTH."""
    text = os.environ.get("COLUMNS", "").strip()
    if text.isdigit() and int(text) > 0:
        cols = int(text)
    else:
        isatty = getattr(stream, "isatty", None)
        cols = (shutil.get_terminal_size((80, 24)).columns if isatty and isatty() else 80)
    return max(MIN_WIDTH, cols)


def output_width(stream: object) -> int:
    """The check table's width: :func:`terminal_width`, at most 100 columns."""
    return min(100, terminal_width(stream))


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


def _load(args: argparse.Namespace):  # noqa: ANN202 - (Design, Law | None)
    """The design file and the law it flies (``--law`` overrides the file's ``law``); the
    law is None for the paper's, designer/law.py."""
    from designer.laws import loading

    return loading.load(args.design, getattr(args, "law", None))


def cmd_init(args: argparse.Namespace) -> int:
    from designer.laws import loading

    text = loading.init_toml(args.path, getattr(args, "law", None))
    if args.path == "-":
        sys.stdout.write(text)
        return EXIT_OK
    path = Path(args.path)
    if not args.path.strip():
        _err("init: empty path; name a file, e.g. design.toml ('-' for stdout)")
        return EXIT_USAGE
    if path.is_file() and not args.force:
        _err(f"{path}: exists; not overwritten (use --force)")
        return EXIT_USAGE
    reason = _file_target_problem(path, "init", "design.toml")
    if reason:
        _err(reason)
        return EXIT_USAGE
    try:  # a temporary file renamed into place: never a half-written design
        write_text_atomic(path, text)
    except OSError as exc:
        _err(_os_reason(path, exc, "write the design file"))
        return EXIT_USAGE
    print(path)
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    from designer.analysis.runner import cached_checks
    from designer.progress import wanted

    design, law = _load(args)
    if law is not None:
        return _check_law(args, design, law)
    # always run (a bar on stderr while they run, on a terminal), and kept for `generate`
    results, _ = cached_checks(design, progress=wanted(), refresh=True,
                               plant=_plant(args))
    return _print_checks(args, design, results, plant=getattr(args, "plant", None))


def _plant(args: argparse.Namespace):  # noqa: ANN202 - a designer.sim.plants.PlantConfig
    """The simulator preset ``--plant`` names (None: the design's own motors)."""
    name = getattr(args, "plant", None)
    if name is None:
        return None
    from designer.sim.run import plant_config

    return plant_config(name)


def _print_checks(args: argparse.Namespace, design, results: list,  # noqa: ANN001
                  law=None, plant: str | None = None) -> int:  # noqa: ANN001
    """`designer check`'s output (the table or --json) and exit status, for either law."""
    from designer.analysis import has_failure

    if args.json:
        doc = {"design": design.source, "hash": design.digest()}
        if law is not None:
            doc["law"] = law.name
        if plant is not None:
            doc["plant"] = plant
        doc |= {"ok": not has_failure(results), "checks": [r.to_dict() for r in results]}
        print(json.dumps(doc, indent=2))
    else:
        head = f"design: {design.source} ({design.digest()})"
        head = head if law is None else f"{head}, law {law.name}: {law.title}"
        print(head if plant is None else f"{head}; plant {plant}")
        print(check_table([r.to_dict() for r in results], output_width(sys.stdout),
                          args.verbose, use_colour(sys.stdout)))
        n_fail = sum(r.verdict == "FAIL" for r in results)
        n_warn = sum(r.verdict == "WARN" for r in results)
        more = "" if args.verbose else " (rules: --verbose or --json)"
        print(f"\n{len(results)} checks: {n_fail} FAIL, {n_warn} WARN{more}")
    return EXIT_FAIL if has_failure(results) else EXIT_OK


def _check_law(args: argparse.Namespace, design, law) -> int:  # noqa: ANN001
    """`designer check` of a law other than the paper's: the rows of any law
    (designer.analysis.law_checks) on its graphs and the values it would be generated with."""
    from designer.analysis.law_checks import check_law

    rows = check_law(design, law, cli_law.law_given(design, law), plant=_plant(args))
    return _print_checks(args, design, rows, law, plant=getattr(args, "plant", None))


def _refuse_on_failure(results: list, force: bool, what: str) -> bool:
    """Name every FAIL of the check rows ``results`` on stderr; True when generation must stop
    (a FAIL and no ``force``).  ``what``: "a design", "a law"."""
    failed = [r for r in results if r.verdict == "FAIL"]
    for r in failed:
        _err(f"check failed: {r.check}: {r.value} (rule: {r.rule}; fix: {r.fix})")
    if failed and not force:
        _err(f"not generating {what} that fails its checks (use --ignore-checks to override)")
        return True
    return False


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
    from designer.analysis.law_checks import check_law
    from designer.analysis.runner import cached_checks
    from designer.codegen import generate_files, generate_law_files
    from designer.codegen.output import OutputError, resolve_target, write_tree
    from designer.progress import wanted

    api = _px4_api(args.px4_api, args.px4_tree)
    if api is None:
        return EXIT_USAGE
    design, law = _load(args)
    try:  # refuse an output that can never be replaced before running anything
        resolve_target(args.output)
    except OutputError as exc:
        _err(str(exc))
        return EXIT_USAGE
    if law is None:  # the checks (or their cached rows) before anything is generated
        rows, _ = cached_checks(design, not args.no_cache, wanted(), plant=_plant(args))
        if _refuse_on_failure(rows, args.ignore_checks, "a design"):
            return EXIT_FAIL
    try:
        if law is not None:
            given = cli_law.law_given(design, law)
            if _refuse_on_failure(check_law(design, law, given, plant=_plant(args)),
                                  args.ignore_checks, "a law"):
                return EXIT_FAIL
            files = generate_law_files(law, design, given, math=args.math, px4_api=api,
                                       px4_layout=args.px4_layout)
        else:
            files = generate_files(design, px4_api=api, math=args.math,
                                   px4_layout=args.px4_layout)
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
    from designer.codegen.law_core import law_prefix
    from designer.law_verify import verify_law
    from designer.laws import loading
    from designer.progress import Steps, wanted
    from designer.verify import check_manifest, design_mismatch, inspect_output, main_verify

    design, law = _load(args)
    if not Path(args.dir).is_dir():
        if Path(args.dir).exists():
            _err(f"{args.dir}: not a directory; verify reads the folder `designer generate -o "
                 "DIR` wrote (the design is --design FILE)")
        else:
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
    named = _core_law(args.dir, info)
    if law is None and named is not None and getattr(args, "law", None) is None and \
            design.law == "ctsmbaadc":
        # the tree names its law: verify it as that law, the design read as flying it
        design, law = loading.load(args.design, named)
    if (law.name if law is not None else None) != named:
        _err(f"{args.dir}: its core is law {named or 'ctsmbaadc'}, not "
             f"{law.name if law is not None else 'ctsmbaadc'}; pass --law "
             f"{named or 'ctsmbaadc'} (or the design it was generated from)")
        return EXIT_USAGE
    edited = info.manifest is not None and check_manifest(args.dir, info.manifest)[0]
    prefix = design.module.c_prefix if law is None else law_prefix(law, design)
    mismatch = None if edited else design_mismatch(design, args.dir, info, prefix)
    if mismatch:  # (an edited file's design hash is not evidence: verify names the file)
        _err(mismatch)
        return EXIT_USAGE
    if law is not None:
        with Steps(1 + len(info.cores_of(prefix)), "verify", wanted()) as bar:
            report = verify_law(design, law, args.dir, n=args.cases, on_step=bar.start)
        ok, text = report.ok, report.table()
    else:
        with Steps(1 + len(info.cores_of(design.module.c_prefix)), "verify", wanted()) as bar:
            ok, text = main_verify(design, args.dir, n=args.cases, on_step=bar.start)
    print(text)
    return EXIT_OK if ok else EXIT_FAIL


def _core_law(gen_dir: str, info) -> str | None:  # noqa: ANN001 - verify.OutputInfo
    """The law the first C header of a generated tree names (None: the paper's law)."""
    from designer.law_verify import law_of_core

    for rel in info.cores:
        header = Path(gen_dir) / rel[:-2]
        header = header.with_name(header.name + ".h")
        if header.is_file():
            return law_of_core(header)
    return None


def cmd_simulate(args: argparse.Namespace) -> int:
    from designer.analysis.positivity import check_positivity
    from designer.analysis.runner import cached_checks
    from designer.sim.kernel import warm_up
    from designer.sim.montecarlo import (
        MonteCarloSpec,
        SchedulerError,
        dask_client,
        preset_spec,
        run_montecarlo,
        scheduler_address,
    )
    from designer.sim.run import max_montecarlo, resolve_arguments, run_simulation
    from designer.sim.simulate import Unstable

    if args.scheduler is not None:
        if not args.montecarlo:
            _err(f"--scheduler {args.scheduler}: runs the Monte-Carlo on a Dask cluster; give "
                 "--montecarlo N too")
            return EXIT_USAGE
        try:
            scheduler_address(args.scheduler)
        except SchedulerError as exc:
            _err(f"--scheduler {exc}")
            return EXIT_USAGE
    design, law = _load(args)
    if law is not None and law.name not in cli_parser.LAW_NAMES:  # a user law: flown too
        from designer import laws

        laws.register(law)  # the simulator flies it by name (designer.sim.cstep.design_law)
    out = Path(args.out)
    progress = not args.quiet and sys.stderr.isatty()
    try:  # every argument before anything runs or is written
        feed = {"feed": args.feed} if args.feed != "paper" else None
        if feed and args.montecarlo:
            raise ValueError("--feed px4 with --montecarlo: the Monte-Carlo flies the paper's "
                             "feed only (fly single flights with --feed px4)")
        scs, controllers, _ = resolve_arguments(design, args.scenario, args.controllers,
                                                args.plant, args.backend, feed)
    except KeyError as exc:
        _err(str(exc).strip("'\""))
        return EXIT_USAGE
    except ValueError as exc:
        _err(str(exc))
        return EXIT_USAGE
    if args.montecarlo:
        n_mc = len(controllers) if args.controllers else len(MonteCarloSpec().controllers)
        if law is not None and law.name not in cli_parser.LAW_NAMES and law.name not in \
                controllers:
            n_mc += 1  # the design's user law flies beside them
        if args.montecarlo > max_montecarlo(n_mc):
            _err(f"--montecarlo {args.montecarlo}: at most {max_montecarlo(n_mc)} flights for "
                 f"{n_mc} controller(s) (their per-flight results must fit 1 GiB)")
            return EXIT_USAGE
    reason = _output_dir_problem(out, "--out")
    if reason:
        _err(reason)
        return EXIT_USAGE
    client = None
    with contextlib.ExitStack() as stack:
        if args.scheduler:  # connected before anything is checked, flown or written
            try:
                client = stack.enter_context(dask_client(args.scheduler))
            except OSError as exc:  # nothing there, or not a Dask scheduler
                _err(f"--scheduler {args.scheduler}: {exc}")
                return EXIT_USAGE
        positivity = check_positivity(design)
        if positivity.verdict == "FAIL":  # no plant can be built: --ignore-checks cannot help
            _err(f"cannot simulate: {positivity.value} ({positivity.rule}); fix: "
                 f"{positivity.fix}")
            return EXIT_FAIL
        rows, _ = cached_checks(design, not args.no_cache, progress)
        if _failed_rows(design, args.ignore_checks, "simulating", rows):
            return EXIT_FAIL
        try:
            if not args.quiet and args.backend == "compiled" and (args.plant != "euler"
                                                                  or args.montecarlo):
                # the rigid-plant flights use the compiled kernel: say so when it compiles
                warm_up(design, notify=_err)
            res = run_simulation(design, args.scenario, args.controllers, out, seed=args.seed,
                                 plant=args.plant, plant_overrides=feed,
                                 progress=progress, plots=not args.no_plots,
                                 backend=args.backend, precision=args.precision,
                                 rival_tuning=args.rival_tuning)
            if args.montecarlo:
                chosen = ({} if args.controllers is None
                          else {"controllers": tuple(args.controllers)})
                # the scenarios named (each a NAME|FILE and the name its files carry), else load
                flown = (list(zip(args.scenario, scs, strict=True)) if args.scenario
                         else [(MonteCarloSpec().scenario, MonteCarloSpec().scenario)])
                for source, name in flown:  # with a client, every chunk a task of the cluster
                    spec = preset_spec(args.plant, scenario=source, precision=args.precision,
                                       rival_tuning=args.rival_tuning, **chosen)
                    run_montecarlo(design, args.montecarlo, args.seed, out, progress=progress,
                                   workers=args.workers, spec=spec, backend=args.backend,
                                   client=client, drop_diverged=args.drop_diverged,
                                   stem="montecarlo" if len(flown) == 1
                                   else f"montecarlo_{name}")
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
        except OSError as exc:  # (a cluster that went away is an OSError too)
            _err(_os_reason(out, exc, "write the simulation results") if client is None
                 else f"--scheduler {args.scheduler} or --out {out}: {exc}")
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


def _tuned_file_problem(output: str | None, out: Path, start: str | None) -> str | None:
    """Why the tuned design cannot be written to ``output`` (tune's -o; None: OUT/tuned.toml):
    the start design itself, an existing file that tune did not write (its first line is not
    tune_report.MARKER), or a path :func:`_file_target_problem` refuses."""
    from designer.tune_report import MARKER, written_by_tune

    if output is not None and not output.strip():
        return "-o: empty path; name a file, e.g. tuned.toml"
    path, option = (Path(output), "-o") if output is not None else (out / "tuned.toml", "--out")
    if output is not None:
        reason = _file_target_problem(path, "-o", "tuned.toml")
        if reason:
            return reason
    elif path.is_dir():
        return f"--out {out}: {path} is a directory; tune writes its tuned design there"
    if not path.exists():
        return None
    if start is not None and Path(start).exists() and path.samefile(start):
        return (f"{option} {path}: is the start design; tune never overwrites it (name "
                "another file, e.g. tuned.toml)")
    if not written_by_tune(path):
        return (f"{option} {path}: exists and was not written by designer tune (its first "
                f"line is not '{MARKER} ...'); not overwritten: name another file or remove it")
    return None


def cmd_tune(args: argparse.Namespace) -> int:
    from designer.sim.montecarlo import SchedulerError, dask_client, scheduler_address
    from designer.sim.run import validate_scenario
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

    if args.scheduler is not None:
        try:
            scheduler_address(args.scheduler)
        except SchedulerError as exc:
            _err(f"--scheduler {exc}")
            return EXIT_USAGE
    design, law = _load(args)
    out = Path(args.out)
    try:
        objective = Objective.parse(args.objective, args.statistic)
        names: list[str] = []
        for s in args.scenario or ["hover+load"]:
            names += SCENARIO_SETS.get(s, (s,))
        for s in names:  # the Monte-Carlo flights record nothing: one "controller" of memory
            validate_scenario(get_scenario(s), design, 1, s)
        if len(set(names)) != len(names):
            raise TuneError(f"--scenario: {', '.join(names)}: a scenario given twice")
    except (TuneError, ScenarioError) as exc:
        _err(str(exc))
        return EXIT_USAGE
    reason = _output_dir_problem(out, "--out") or _tuned_file_problem(args.output, out,
                                                                      args.design)
    if reason:  # before the search, so that an hour of it never ends in a refusal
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
                    kd_range=tuple(args.kd_range) if args.kd_range else KD_RANGE,
                    rows=tuple(args.rows))
    try:  # a bad space, or a row no candidate can PASS under --require-pass: refused before
        problem = cli_law.tune_problem(design, law, spec)  # any flight (a law's: its rule's)
        if problem is None:
            search_space(design, spec)
            exempt_warns(candidate_base(design, spec), spec)
    except TuneError as exc:
        _err(str(exc))
        return EXIT_USAGE
    progress = not args.quiet and sys.stderr.isatty()
    where = (f"the Dask cluster at {args.scheduler}" if args.scheduler else
             f"a LocalCluster of {args.workers} worker processes" if args.workers > 1
             else "this process")
    _err(f"tune: {spec.budget} candidates in batches of {spec.batch} on {where}")
    interrupted = False
    try:
        with (dask_client(args.scheduler, args.workers) if args.scheduler or args.workers > 1
              else contextlib.nullcontext()) as client:
            result = run_tune(design, spec, client=client, progress=progress,
                              on_batch=None if progress or args.quiet else _tune_log(spec),
                              problem=problem)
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
    from designer.analysis.runner import cached_checks
    from designer.progress import wanted
    from designer.sim.report import write_report

    design, law = _load(args)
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
    checks, _ = cached_checks(design, not args.no_cache, wanted())  # a bar while they run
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
    return cli_log.cmd_log(args, _err, terminal_width(sys.stdout))


def cmd_fly(args: argparse.Namespace) -> int:
    from designer.fly import main_fly

    return main_fly(args)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser, each command bound to its ``cmd_*`` function."""
    return cli_parser.build_parser({"init": cmd_init, "check": cmd_check, "generate": cmd_generate,
                   "verify": cmd_verify, "simulate": cmd_simulate, "tune": cmd_tune,
                   "report": cmd_report, "laws": cli_law.cmd_laws, "log": cmd_log,
                   "fly": cmd_fly})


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
