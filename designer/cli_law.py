"""The CLI's pieces for a law other than the paper's: `designer laws`, the rows the
equal-effort rule gives a law for `check` and `generate`, what `--plant` means with `--law`,
and the law search of `designer tune --law`.  Like :mod:`designer.cli`, every function imports
the modules it runs on inside it (``designer --help`` stays fast)."""

from __future__ import annotations

import argparse
import json

EXIT_OK = 0


def law_given(design, law) -> dict:  # noqa: ANN001 - a Design, a Law
    """The rows a rule outside the law computes (:meth:`designer.laws.base.Law.rule_rows`,
    the one rule of `check`, `generate` and `simulate`): its omega by the equal-effort rule
    (:func:`designer.sim.rival_tuning.rule_given`, on the realistic rigid plant and the load
    scenario), {} when the design sets it or the law has none.  A user law named as one of
    the simulator's controllers is a LawError (exit 2)."""
    from designer.laws.loading import LawError
    from designer.sim.rival_tuning import rule_given

    if not law.rule_rows(design):
        return {}
    try:
        return rule_given(design, law)
    except ValueError as exc:
        raise LawError(f"{design.source}: {exc}") from None


def tune_problem(design, law, spec):  # noqa: ANN001, ANN201 - Design, Law, TuneSpec -> Problem
    """The search `designer tune` runs: None for the paper's law (designer.tune's own), else
    the law's (:func:`designer.tune_law.law_problem`; TuneError when it cannot be searched).
    ``--rows`` is refused for the paper's law."""
    from designer.tune import TuneError

    if law is None:
        if spec.rows:
            raise TuneError(f"--rows {','.join(spec.rows)}: names rows of a law other than the "
                            "paper's (with --law); the paper's law's search has its own "
                            "options (--gains, --no-nu, ...)")
        return None
    from designer.tune_law import law_problem

    return law_problem(design, law, spec)


def cmd_laws(args: argparse.Namespace) -> int:
    """`designer laws`: every registered law (and --law's) with its parameter rows."""
    from designer.laws import LAWS, loading
    from designer.parameters import CTSMBAADC_PARAMS

    rows = [("ctsmbaadc", "CTSMBAADC, the paper's law (designer/law.py)",
             "C core, PX4 module, checks, verify", CTSMBAADC_PARAMS)]
    rows += [(law.name, law.title, "C core (f32, f64), PX4 module, checks, verify against its "
              "graph and its numpy oracle; simulated", law.params) for law in LAWS.values()]
    extra = loading.resolve(args.law) if getattr(args, "law", None) else None
    if extra is not None and extra.name not in LAWS:
        rows.append((extra.name, extra.title, "user law: C core, PX4 module, checks, verify "
                     "against its graph (and its oracle, where it has one)", extra.params))
    if args.json:
        print(json.dumps([{"name": n, "title": title, "status": status,
                           "parameters": [{"name": p.name, "size": p.size,
                                           "design_key": p.design_key, "min": p.lo,
                                           "max": p.hi, "unit": p.unit,
                                           "px4": [p.px4 + s for s in p.suffixes]}
                                          for p in params]}
                          for n, title, status, params in rows], indent=2))
        return EXIT_OK
    for n, title, status, params in rows:
        print(f"{n}: {title}\n  {status}")
        for p in params:
            unit = f" {p.unit}" if p.unit else ""
            print(f"  {p.name:<18} {p.design_key:<28} [{p.lo:g}, {p.hi:g}]{unit}  "
                  f"<P>_{p.px4}{p.suffixes[0]}" + (" ..." if len(p.suffixes) > 1 else ""))
    return EXIT_OK
