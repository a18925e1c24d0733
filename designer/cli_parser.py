"""The argument parser of ``designer`` (its commands, options, help and argument types);
:mod:`designer.cli` holds what each command does."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable, Mapping

from designer import __version__, fly
from designer.design import AXES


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
    names = tuple(a.strip() for a in text.split(","))
    if any(a not in AXES for a in names) or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated list of distinct axes "
                                         f"among {', '.join(AXES)}")
    return names


def _names_list(text: str) -> tuple[str, ...]:
    """argparse type of tune --rows: a comma-separated list of row names."""
    names = tuple(a.strip() for a in text.split(","))
    if not all(n.isidentifier() for n in names):
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated list of row names, "
                                         "e.g. omega,k")
    return names


# what the help texts list (tests/test_bad_inputs_round3.py holds them equal to
# designer.analysis.CHECKS and designer.sim.scenarios.BUILTIN, which take seconds to import)
CHECK_ROWS = ("Lemma 1 exponents", "Hurwitz (manifold)", "Positivity", "Nonsingularity",
              "Actuators", "FTDO convergence", "Reaching time", "Discrete closed loop",
              "Small-signal gain", "Deployed closed loop", "Limit cycle", "Loop timing",
              "PX4 names")
SCENARIOS = ("stabilisation", "tracking", "load", "hover")
# the built-in laws (tests/test_law_selection.py holds it equal to
# designer.laws.loading.builtin_names(), whose import builds every law)
LAW_NAMES = ("ctsmbaadc", "bssmc", "bssmc_sign", "tc", "tc_explicit", "anftsmc", "px4_cascade")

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


def _law_option(s: argparse.ArgumentParser, what: str, replaces: bool = True) -> None:
    """``--law NAME|FILE`` on a command; ``what`` says what the law is for there."""
    s.add_argument("--law", metavar="NAME|FILE",
                   help=f"{what}: a built-in law ({', '.join(LAW_NAMES)}), an installed law "
                   "(entry point group designer.laws) or a .py file defining LAW (relative to "
                   "the working directory)" + ("; replaces the design file's `law` (default: "
                   "the file's, else ctsmbaadc)" if replaces else ""))


PLANTS = ("rigid", "euler", "ideal-rigid", "sih")  # designer.sim.run.plant_config's presets


def _plant_option(s: argparse.ArgumentParser) -> None:
    s.add_argument("--plant", choices=PLANTS, metavar="NAME",
                   help="judge the plant-dependent rows (Deployed closed loop, Limit cycle) on "
                   "this simulator preset, " + ", ".join(PLANTS) + ": its motor lag, gyro "
                   "filter and delay (and its sensor noise in the Limit cycle row); default: "
                   "the design's own motor_time_constant, noise-free")


def build_parser(handlers: Mapping[str, Callable[[argparse.Namespace], int]]
                 ) -> argparse.ArgumentParser:
    """The argument parser; ``handlers`` maps each command name to the function it runs."""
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
    _law_option(s, "the law the file names (its section written, its rows as comments)",
                replaces=False)
    s.set_defaults(func=handlers["init"])

    s = sub.add_parser(
        "check",
        help="check the stability conditions of a design",
        description="Run every check row on the design and print PASS, WARN or FAIL with the "
        "measured value (and the fix of a WARN or FAIL): " + ", ".join(CHECK_ROWS) + ".  The "
        "table fits the terminal (COLUMNS; 80 columns when unknown, at most 100).",
    )
    s.add_argument("design", nargs="?", help="design TOML (default: the built-in paper design)")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.add_argument("-v", "--verbose", action="store_true",
                   help="also every check's rule (and fix) in the table")
    _plant_option(s)
    _law_option(s, "the law checked")
    s.set_defaults(func=handlers["check"])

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
    _plant_option(s)
    _law_option(s, "the law generated")
    s.set_defaults(func=handlers["generate"])

    s = sub.add_parser("verify", help="compile the generated C and compare it with Python",
                       description="Check every file of DIR against its manifest, then compile "
                       "every copy of the core with gcc -Werror: DIR/c (float32, float64) and "
                       "the PX4 module's copy DIR/px4/<module>/<prefix>_f32.c, the one that "
                       "flies; load each with ctypes and compare one step with the casadi graph "
                       "and the Python reference on random states.")
    s.add_argument("dir", nargs="?", default="generated",
                   help="directory written by `designer generate` (default: generated)")
    s.add_argument("--design", help="design TOML the code was generated from (default: built-in)")
    s.add_argument("-n", "--cases", type=_bounded_int(1, MAX_CASES, "about 7 kB of memory per "
                                                      "case"), default=10000,
                   help=f"number of random cases (default 10000, at most {MAX_CASES})")
    _law_option(s, "the law the code was generated for")
    s.set_defaults(func=handlers["verify"])

    s = sub.add_parser("simulate", help="simulate the paper's experiments against rival laws",
                       description="Closed-loop simulation of Section IV (stabilisation, tracking, "
                       "load) with CTSMBAADC and rival controllers: Table II-shaped ISE/IADU "
                       "tables on stdout, CSV/markdown/plots in --out, optional Monte-Carlo.")
    s.add_argument("design", nargs="?", help="design TOML (default: the built-in paper design)")
    s.add_argument("--scenario", action="append", metavar="NAME|FILE",
                   help=f"{', '.join(SCENARIOS)} (a 20 s level hover), mission (the SIH "
                   "flights' takeoff, hover, 5 m with +90 deg yaw and landing, through the PX4 "
                   "feed, per phase in phases_mission.md) or a scenario TOML "
                   "(repeatable; default: the paper's stabilisation, tracking and load)")
    s.add_argument("--controllers", type=_controller_list, metavar="LIST",
                   help="comma-separated: ctsmbaadc,ctsmbaadc_ff,bssmc,bssmc_sign,tc,"
                   "tc_explicit,anftsmc,px4 (default: all); a user law the design names flies "
                   "beside them (or name it here, e.g. ctsmbaadc,pd)")
    s.add_argument("--plant", choices=("rigid", "euler", "ideal-rigid", "sih"),
                   default="rigid",
                   help="rigid: realistic (motors, noise, delay; default); euler: the paper's "
                   "eq. 2; ideal-rigid: rigid body without noise or lag; sih: PX4's SIH quad "
                   "(50 ms motors, its gyro noise through PX4's second-order low-pass, "
                   "SIH_KDW's damping)")
    s.add_argument("--feed", choices=("paper", "px4"), default="paper",
                   help="the controllers' inputs: paper (the core's input with the scenario's "
                   "exact reference, default) or px4 (the uORB fields through each core's "
                   "generated module layer, as the PX4 module passes them: set-points at 50 Hz "
                   "with the yaw rate fed forward, measured dt, the allocator's report; compiled "
                   "rigid plant, single flights)")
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
                   help="with --montecarlo: run it on the Dask cluster of this scheduler, "
                   "[tcp://]HOST:PORT, e.g. tcp://10.0.0.5:8786 (same numbers as in this "
                   "process); connected to before anything runs, a wrong address refused in "
                   "seconds")
    s.add_argument("--backend", choices=("compiled", "numpy"), default="compiled",
                   help="rigid-plant flights in the compiled kernel, every controller being "
                   "its generated C core (default), or the numpy model and oracles they are "
                   "checked against (slower)")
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
    s.add_argument("--no-cache", action="store_true",
                   help="run the checks even when their results for this design, generator "
                   "and checks' source are cached (designer cache dir, checks/)")
    _law_option(s, "the design's law, flown beside the rivals")
    s.set_defaults(func=handlers["simulate"])

    s = sub.add_parser("tune", help="search the gains, every candidate passing the checks",
                       description="Search k1, k2 (per axis; or kp, kd: --gains kpkd), rho, "
                       "L, nu, linear_zone (and torque_cutoff: --torque-cutoff) of a "
                       "design to minimise a Monte-Carlo objective on a plant preset; every "
                       "candidate must pass the checks (a FAIL is rejected and counted). "
                       "With --law, another law's rows instead (--rows; default its "
                       "bandwidth omega per axis, from the equal-effort rule's), every "
                       "candidate passing that law's rows. "
                       "Writes the tuned design (-o), DIR/tune.md, pareto.md/png, trials.csv.")
    s.add_argument("design", nargs="?", help="start design TOML (default: the built-in paper "
                   "design)")
    s.add_argument("--plant", choices=("rigid", "ideal-rigid", "sih"), default="sih",
                   help="plant preset flown (default sih: PX4's SIH quad, 50 ms motors, "
                   "PX4's gyro filter, SIH_KDW)")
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
                   help="an existing Dask cluster's scheduler, [tcp://]HOST:PORT, e.g. "
                   "tcp://10.0.0.5:8786 (a wrong address is refused in seconds)")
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
    s.add_argument("--rows", type=_names_list, default=(), metavar="ROWS",
                   help="with --law: the rows of the law's section searched, e.g. omega,k "
                   "(default: the rows the equal-effort rule gives it, omega, else every row "
                   "of its section), each element log-uniform in 0.25-4x the start's")
    s.add_argument("-o", "--output", metavar="TUNED.toml",
                   help="the tuned design file (default DIR/tuned.toml); its folder must "
                   "exist, and it may not be the start design nor an existing file tune did "
                   "not write (one whose first line is not '# Tuned by `designer tune`')")
    s.add_argument("--out", default="tune", metavar="DIR",
                   help="folder of the report, Pareto front and trials (default: tune)")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _law_option(s, "the law tuned")
    s.set_defaults(func=handlers["tune"])

    s = sub.add_parser("report", help="one markdown/HTML page: checks, comparison, plots",
                       description="Write DIR/report.md and DIR/report.html from the stability "
                       "checks and the results of `designer simulate --out DIR`.")
    s.add_argument("design", nargs="?", help="design TOML (default: the built-in paper design)")
    s.add_argument("--out", default="sim", metavar="DIR",
                   help="folder written by `designer simulate` (default: sim)")
    s.add_argument("--ignore-checks", action="store_true",
                   help="report even if a stability check fails")
    s.add_argument("--no-cache", action="store_true",
                   help="run the checks even when their results for this design, generator "
                   "and checks' source are cached (designer cache dir, checks/)")
    s.set_defaults(func=handlers["report"])

    s = sub.add_parser("laws", help="list the attitude laws and their run-time parameters",
                       description="The control laws designer knows: the paper's CTSMBAADC "
                       "and the rivals of Table II and PX4's cascade written once through the "
                       "law seam (designer/laws/, docs/laws.md), each with its C core, PX4 "
                       "module, check rows, verify against its numpy oracle, and its parameters: "
                       "design key, range, PX4 name.")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    _law_option(s, "also list this law", replaces=False)
    s.set_defaults(func=handlers["laws"])

    s = sub.add_parser("log", help="read PX4 flight logs: phases, tracking, effort, oscillations",
                       description="Read PX4 ULog files (.ulg or .ulg.xz) and print, one column "
                       "per log: flight phases, attitude-error RMS/max and ISE, torque-setpoint "
                       "IADU and variation, motor variation and saturation, the dominant "
                       "oscillation per axis, failsafes and warnings.")
    s.add_argument("ulog", nargs="+", metavar="ULOG",
                   help="PX4 log file(s), .ulg or .ulg.xz; a log cut short is read up to the "
                   "cut, a topic logged slower than the control loop is warned about")
    s.add_argument("--design", help="design TOML: also give torques in N m (PX4 allocator)")
    s.add_argument("--out", metavar="DIR",
                   help="also write DIR/summary.md and DIR/<log>/ (CSV, PNG plots); with "
                   "--table2 DIR/table2.md and DIR/table2.csv")
    s.add_argument("--table2", action="store_true",
                   help="the paper's Table II instead: ISE and IADU per axis over each "
                   "designer fly experiment's window (found from the logged set-points), "
                   "mean and range of the repeats per controller, ranks")
    s.add_argument("--experiment", choices=("stabilisation", "tracking", "load"),
                   help="with --table2: the experiment the logs flew (default: the best fit)")
    s.add_argument("--replay", action="store_true",
                   help="fly each log's airborne set-points again in the simulator (the "
                   "--design, the --plant preset, the PX4 feed through the generated module "
                   "layer) and print, per phase (takeoff, hover, move, landing), the attitude "
                   "error RMS and peak and the torque variation, flown beside simulated")
    s.add_argument("--mission", action="store_true",
                   help="fly the built-in mission scenario (designer simulate --scenario "
                   "mission: takeoff, hover, 5 m with +90 deg yaw, land) on the --design and "
                   "the --plant preset and print it per phase beside each log's phases")
    s.add_argument("--px4-match", action="store_true",
                   help="for a log of PX4's stock controllers: feed its attitude, attitude "
                   "set-points and body rates, open loop, through the generated px4_cascade "
                   "core with the log's own MC_* gains and print per axis how far its rate "
                   "set-point, torque set-point and rate integrator are from what PX4 logged "
                   "(with --out: DIR/px4_match.md and a plot per log)")
    s.add_argument("--controller", default="ctsmbaadc", metavar="NAME",
                   help="with --replay or --mission: the simulated controller, a name of "
                   "the simulator or of a law (default ctsmbaadc; px4 or px4_cascade for a log "
                   "of PX4's stock controllers or of the px4_cascade module)")
    s.add_argument("--plant", choices=("rigid", "ideal-rigid", "sih"), default="sih",
                   help="with --replay or --mission: the plant preset flown (default sih)")
    s.set_defaults(func=handlers["log"])

    s = fly.add_parser(sub)
    s.set_defaults(func=handlers["fly"])
    return p
