"""What ``designer tune`` writes: the report (tune.md), the Pareto table and plot, the tuned
design and the trials (CSV, JSON), from a :class:`designer.tune.TuneResult`."""

from __future__ import annotations

import datetime
import json
from dataclasses import replace
from pathlib import Path

from designer.cache import write_text_atomic
from designer.design import AXES, Design, design_to_toml
from designer.laws import loading
from designer.tune import Candidate, TuneResult, TuneSpec

# The first line of every tuned design file starts with MARKER: how `designer tune` knows a file
# is its own and may be replaced by a later run's -o (any other existing file is refused).
MARKER = "# Tuned by `designer tune`"


def written_by_tune(path: Path) -> bool:
    """Whether the file at ``path`` starts with :data:`MARKER` (a tuned design file)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(len(MARKER.encode())) == MARKER.encode()
    except OSError:
        return False


def header(result: TuneResult, start: Design) -> str:
    s, b = result.spec, result.best
    lines = [
        f"{MARKER} on {datetime.date.today().isoformat()} from {start.source} "
        f"(design hash {start.digest()}).",
        f"# Objective: {s.objective.text}; plant preset {s.plant}; scenarios "
        f"{', '.join(s.scenarios)}; {s.flights} Monte-Carlo flights per scenario (seed {s.seed}).",
        f"# Budget {s.budget} candidates in batches of {s.batch}, optuna TPE seed {s.seed}; "
        f"{len(result.candidates)} evaluated, {len(result.rejected)} rejected by a check FAIL or "
        "a divergence" + (" (interrupted)" if result.interrupted else "") + ".",
        f"# Constraints: {constraints_text(result)}.",
    ]
    if b is not None:
        sc = b.score
        lines.append(f"# Result: candidate {b.number}, J = {sc['J']:.4g} (start "
                     f"{result.start.score['J']:.4g}), "
                     f"ISE x{sc['ise_ratio']:.3g}, motor IADU x{sc['iadu_ratio']:.3g} of the "
                     "start; " + ("meets every constraint" if b.feasible else
                                  "does NOT meet every constraint (see tune.md)")
                     + ("; every check PASS." if sc["all_pass"] else "; WARN: " + ", ".join(
                         r["check"] for r in b.evaluation["checks"] if r["verdict"] == "WARN")
                        + "."))
    return "\n".join(lines) + "\n"


def seeds_text(spec: TuneSpec) -> str:
    n = spec.hover_seeds
    return (f"noise seed {spec.seed}" if n == 1 else
            f"noise seeds {spec.seed}–{spec.seed + n - 1}, the worst counting")


def constraints_text(result: TuneResult) -> str:
    s, ex = result.spec, result.exempt
    warn = ("no WARN row (--require-pass)" if s.require_pass else
            "no WARN row" + (f" but {' and '.join(ex)} (no candidate can change "
                             f"{'it' if len(ex) == 1 else 'them'}; --require-pass refuses "
                             f"{'it' if len(ex) == 1 else 'them'})" if ex else ""))
    return (f"no scenario's ISE worse than the start's, {warn}, no limit cycle above 1 Hz in "
            f"the {s.plant} preset's hover at {seeds_text(s)}")


def check_markdown(rows: list[dict]) -> str:
    lines = ["| check | verdict | value |", "|---|---|---|"]
    lines += [f"| {r['check']} | {r['verdict']} | {r['value'].replace('|', '/')} |" for r in rows]
    return "\n".join(lines)


def _cycles_text(ev: dict) -> str:
    """The worst cycle per axis, and per seed when there are several."""
    def one(cyc: list) -> str:
        return ", ".join(f"{a} none" if c is None else f"{a} {c[0]:.3g} Hz {c[1]:.2g} N m"
                         for a, c in zip(AXES, cyc or [None] * 3, strict=True))
    by_seed = ev.get("cycles_by_seed") or []
    text = one(ev.get("cycles"))
    if len(by_seed) > 1:
        text += " (worst of the seeds; per seed: " + "; ".join(one(c) for c in by_seed) + ")"
    return text


def _L_values(d: Design) -> tuple[float, ...]:
    """observer.L as written: one number, or one per axis."""
    L = d.observer.L
    return L if isinstance(L, tuple) else (L,)


def _zone_gains(d: Design) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """kp, kd per axis of a design with a linear zone (k1 eps_e^(alpha1 - 1), k2
    eps_r^(alpha2 - 1))."""
    c = d.controller
    eps_e, eps_r = c.linear_zone
    if not (eps_e > 0 and eps_r > 0):
        return (), ()
    return (tuple(k * eps_e ** (c.alpha1 - 1.0) for k in c.k1),
            tuple(k * eps_r ** (c.alpha2 - 1.0) for k in c.k2))


def _law_param_rows(result: TuneResult, b: Candidate) -> list[str]:
    """A law's searched elements: start, tuned (as the tuned file writes it) and range."""
    lines = ["| parameter | start | tuned | range |", "|---|---|---|---|"]
    for k, (lo, hi) in result.space.items():
        lines.append(f"| {k} | {result.start.params[k]:.4g} | {b.params[k]:.4g} | "
                     f"{lo:.3g}–{hi:.3g} |")
    sd, bd = result.start.design, b.design
    if sd.vehicle.torque_max != bd.vehicle.torque_max:
        lines.append(f"| torque_max | {', '.join(f'{x:.4g}' for x in sd.vehicle.torque_max)} | "
                     f"{', '.join(f'{x:.4g}' for x in bd.vehicle.torque_max)} | the frame's "
                     "hover torque (--torque-max hover) |")
    return lines


def _param_rows(result: TuneResult, b: Candidate) -> list[str]:
    if result.law is not None:
        return _law_param_rows(result, b)
    lines = ["| parameter | start | tuned | range |", "|---|---|---|---|"]
    sd, bd = result.start.design, b.design
    sp = result.space
    kpkd = "kp_roll" in sp
    pairs = [("k1", sd.controller.k1, bd.controller.k1), ("k2", sd.controller.k2,
                                                           bd.controller.k2)]
    if kpkd:
        (kp0, kd0), (kp1, kd1) = _zone_gains(sd), _zone_gains(bd)
        pairs += [("kp", kp0, kp1), ("kd", kd0, kd1)]
    pairs += [("rho", sd.observer.rho, bd.observer.rho),
              ("L", _L_values(sd), _L_values(bd))]
    if "eps_e" in sp:
        pairs.append(("linear_zone", sd.controller.linear_zone, bd.controller.linear_zone))
    if "nu" in sp:
        pairs.append(("nu", (sd.controller.nu,), (bd.controller.nu,)))
    if any(k.startswith("cutoff_") for k in sp):
        pairs.append(("torque_cutoff", sd.controller.torque_cutoff,
                      bd.controller.torque_cutoff))
    if any(k.startswith("rated_") for k in sp):
        pairs.append(("rate_d", sd.controller.rate_d, bd.controller.rate_d))
    if sd.vehicle.torque_max != bd.vehicle.torque_max:
        pairs.append(("torque_max", sd.vehicle.torque_max, bd.vehicle.torque_max))
    derived = {"k1": "kp eps_e^(1 - alpha1) (--gains kpkd)",
               "k2": "kd eps_r^(1 - alpha2) (--gains kpkd)"}
    for name, a, c in pairs:
        keys = {"linear_zone": ["eps_e", "eps_r"],
                "torque_cutoff": [f"cutoff_{x}" for x in AXES if f"cutoff_{x}" in sp],
                "rate_d": [f"rated_{x}" for x in AXES if f"rated_{x}" in sp],
                "L": [k for k in sp if k == "L" or k.startswith("L_")]}.get(
                    name, [k for k in sp if k.startswith(name + "_")
                           or (name == "rho" and k.startswith("rho")) or k == name])
        rng = ("; ".join(f"{k.split('_')[1] + ' ' if name in ('torque_cutoff', 'rate_d') else ''}"
                         f"{sp[k][0]:.3g}–{sp[k][1]:.3g}" for k in keys)
               or (derived[name] if kpkd and name in derived
                   else "the frame's hover torque (--torque-max hover)"))
        lines.append(f"| {name} | {', '.join(f'{x:.4g}' for x in a) or '–'} | "
                     f"{', '.join(f'{x:.4g}' for x in c)} | {rng} |")
    if sd.observer.torque_input != bd.observer.torque_input:
        lines.append(f"| torque_input | {sd.observer.torque_input} | "
                     f"{bd.observer.torque_input} | --torque-input |")
    if sd.controller.rate_source != bd.controller.rate_source:
        lines.append(f"| rate_source | {', '.join(sd.controller.rate_source)} | "
                     f"{', '.join(bd.controller.rate_source)} | --rate-observer |")
    return lines


def mc_markdown(result: TuneResult, b: Candidate) -> list[str]:
    stat = result.spec.objective.statistic
    lines = [f"| scenario | metric | axis | start p50 / {stat} | tuned p50 / {stat} |",
             "|---|---|---|---|---|"]
    for s in result.spec.scenarios:
        for metric in ("ise", "iadu_applied", "iadu", "max_error_deg"):
            for a in AXES:
                st0 = result.start.evaluation["mc"][s][metric][a]
                st1 = b.evaluation["mc"][s][metric][a]
                lines.append(f"| {s} | {metric} | {a} | {st0['p50']:.3g} / {st0[stat]:.3g} | "
                             f"{st1['p50']:.3g} / {st1[stat]:.3g} |")
    return lines


def _law_pareto_markdown(result: TuneResult, feasible: bool) -> list[str]:
    """The Pareto table of a law's search: its searched elements as columns."""
    b, keys = result.best, list(result.space)
    lines = ["| candidate | ISE ratio | motor IADU ratio | J | constraints met | "
             + " | ".join(keys) + " |", "|---|---|---|---|---|" + "---|" * len(keys)]
    for c in result.pareto(feasible):
        name = "start" if c.number < 0 else str(c.number)
        if b is not None and c is b:
            name += " (result)"
        lines.append(f"| {name} | {c.score['ise_ratio']:.3f} | {c.score['iadu_ratio']:.3f} | "
                     f"{c.score['J']:.3f} | {'yes' if c.feasible else 'no'} | "
                     + " | ".join(f"{c.params[k]:.4g}" for k in keys) + " |")
    return lines


def pareto_markdown(result: TuneResult, feasible: bool = False) -> list[str]:
    if result.law is not None:
        return _law_pareto_markdown(result, feasible)
    b = result.best
    zone = "eps_e" in result.space
    cut = any(k.startswith("cutoff_") for k in result.space)
    rd = any(k.startswith("rated_") for k in result.space)
    lines = ["| candidate | ISE ratio | motor IADU ratio | J | constraints met | k1 | k2 | rho | "
             "L |" + (" linear_zone |" if zone else "") + (" torque_cutoff |" if cut else "")
             + (" rate_d |" if rd else ""),
             "|---|---|---|---|---|---|---|---|---|" + ("---|" if zone else "")
             + ("---|" if cut else "") + ("---|" if rd else "")]
    for c in result.pareto(feasible):
        d = c.design
        name = "start" if c.number < 0 else str(c.number)
        if b is not None and c is b:
            name += " (result)"
        lines.append(
            f"| {name} | {c.score['ise_ratio']:.3f} | {c.score['iadu_ratio']:.3f} | "
            f"{c.score['J']:.3f} | {'yes' if c.feasible else 'no'} | "
            f"{', '.join(f'{x:g}' for x in d.controller.k1)} | "
            f"{', '.join(f'{x:g}' for x in d.controller.k2)} | "
            f"{', '.join(f'{x:g}' for x in d.observer.rho)} | "
            f"{', '.join(f'{x:g}' for x in _L_values(d))} |"
            + (f" {', '.join(f'{x:g}' for x in d.controller.linear_zone)} |" if zone else "")
            + (f" {', '.join(f'{x:g}' for x in d.controller.torque_cutoff)} |" if cut else "")
            + (f" {', '.join(f'{x:g}' for x in d.controller.rate_d)} |" if rd else ""))
    return lines


def pareto_sections(result: TuneResult) -> list[str]:
    """Both fronts: of every candidate that passed the checks, and of those meeting every
    constraint (where the result lies)."""
    return (["Every candidate that passed the checks:", ""] + pareto_markdown(result)
            + ["", "Candidates meeting every constraint:", ""]
            + (pareto_markdown(result, True) if any(c.feasible for c in result.candidates)
               else ["(none)"]))


def pareto_plot(result: TuneResult, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    acc = result.accepted
    feas = [c for c in acc if c.feasible]
    other = [c for c in acc if not c.feasible]
    for group, style, label in ((other, dict(color="0.7", marker="o", s=14),
                                 "passed the checks, a constraint not met"),
                                (feas, dict(color="tab:blue", marker="o", s=18),
                                 "every constraint met")):
        if group:
            ax.scatter([c.score["ise_ratio"] for c in group],
                       [c.score["iadu_ratio"] for c in group], label=label, **style)
    front = result.pareto()
    ax.plot([c.score["ise_ratio"] for c in front], [c.score["iadu_ratio"] for c in front],
            "-", color="tab:red", lw=1.2, drawstyle="steps-post",
            label="Pareto front (passed the checks)")
    front = result.pareto(feasible=True)
    if front:
        ax.plot([c.score["ise_ratio"] for c in front], [c.score["iadu_ratio"] for c in front],
                "-", color="tab:blue", lw=1.2, drawstyle="steps-post",
                label="Pareto front (every constraint met)")
    if result.start.accepted:
        ax.scatter([1.0], [1.0], marker="s", color="k", s=40, label="start", zorder=5)
    b = result.best
    if b is not None:
        ax.scatter([b.score["ise_ratio"]], [b.score["iadu_ratio"]], marker="*", s=160,
                   color="tab:orange", edgecolor="k", label=f"result ({b.number})", zorder=6)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"{result.spec.objective.statistic} ISE / start's (mean over scenarios)")
    ax.set_ylabel(f"{result.spec.objective.statistic} motor IADU / start's")
    ax.set_title(f"designer tune: {result.spec.plant} preset, {len(result.candidates)} "
                 f"candidates, seed {result.spec.seed}", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def report_markdown(result: TuneResult, start: Design) -> str:
    s, b = result.spec, result.best
    n_fail = sum(1 for c in result.rejected if c.evaluation["rejected"].startswith("check"))
    law = "" if result.law is None else f", law {result.law}"
    lines = [f"## designer tune: {start.source}{law} on the {s.plant} preset", "",
             f"Objective: {s.objective.text}.  Constraints: {constraints_text(result)}.  "
             f"Scenarios {', '.join(s.scenarios)}, {s.flights} Monte-Carlo flights each, seed "
             f"{s.seed}.",
             "",
             f"{len(result.candidates)} of {s.budget} candidates evaluated in "
             f"{result.seconds:.0f} s" + (" (interrupted: the best so far)"
                                          if result.interrupted else "")
             + f"; {len(result.rejected)} rejected ({n_fail} by a check FAIL, "
             f"{len(result.rejected) - n_fail} diverged or refused by the core), "
             f"{len(result.accepted)} accepted, {sum(c.feasible for c in result.candidates)} "
             "meeting every constraint.", ""]
    lines += ["### Start design", "", f"J = {result.start.score['J']:.4g}; limit cycles "
              f"({s.plant} hover): {_cycles_text(result.start.evaluation)}", "",
              check_markdown(result.start.evaluation["checks"]), ""]
    if b is None:
        lines += ["No candidate passed the checks.", ""]
        return "\n".join(lines)
    sc = b.score
    lines += [f"### Result: candidate {b.number}" + ("" if b.feasible else
                                                     " (does NOT meet every constraint)"), "",
              f"J = {sc['J']:.4g}; ISE ×{sc['ise_ratio']:.3g} of the start ("
              + ", ".join(f"{k} ×{v:.3g}" for k, v in sc["ise_by_scenario"].items())
              + f"), motor IADU ×{sc['iadu_ratio']:.3g} ("
              + ", ".join(f"{k} ×{v:.3g}" for k, v in sc["iadu_by_scenario"].items())
              + f"); limit cycles ({s.plant} hover): {_cycles_text(b.evaluation)}; WARN rows: "
              + (", ".join(r["check"] for r in b.evaluation["checks"] if r["verdict"] == "WARN")
                 or "none (every check PASS)") + ".", ""]
    lines += _param_rows(result, b) + [""]
    lines += ["Checks of the result:", "", check_markdown(b.evaluation["checks"]), ""]
    lines += ["Monte-Carlo, start beside result:", ""] + mc_markdown(result, b) + [""]
    lines += ["### Pareto front (ISE against motor IADU, relative to the start)", ""]
    lines += pareto_sections(result) + ["", "![Pareto front](pareto.png)", ""]
    return "\n".join(lines)


def _jsonable(c: Candidate) -> dict:
    return {"number": c.number, "params": c.params, "accepted": c.accepted,
            "feasible": c.feasible, "score": c.score, "rejected": c.evaluation["rejected"],
            "cycles": c.evaluation["cycles"],
            "cycles_by_seed": c.evaluation.get("cycles_by_seed"),
            "seconds": c.evaluation["seconds"],
            "design_digest": c.design.digest()}


def _law_named(design: Design, target: Path) -> Design:
    """The tuned design naming its law file relative to the tuned file's folder (a law
    search's candidates name it by its absolute path)."""
    if not design.law.endswith(".py") or not Path(design.law).is_absolute():
        return design
    return replace(design, law=loading.relative(Path(design.law), target.parent))


def write_outputs(result: TuneResult, start: Design, out_dir: Path,
                  tuned_path: Path | None = None) -> dict[str, Path]:
    """tuned.toml (with its header), tune.md, tune.json, trials.csv, pareto.md, pareto.png;
    the tuned design only when a candidate passed the checks."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    b = result.best
    if b is not None:
        tuned = tuned_path or out_dir / "tuned.toml"
        write_text_atomic(tuned, header(result, start) + design_to_toml(_law_named(b.design,
                                                                                  tuned)))
        files["tuned"] = tuned
        files["pareto.png"] = pareto_plot(result, out_dir / "pareto.png")
        (out_dir / "pareto.md").write_text("\n".join(pareto_sections(result)) + "\n",
                                           encoding="utf-8")
        files["pareto.md"] = out_dir / "pareto.md"
    md = out_dir / "tune.md"
    md.write_text(report_markdown(result, start), encoding="utf-8")
    files["tune.md"] = md
    doc = {"spec": result.spec.to_dict(), "start_digest": start.digest(), "law": result.law,
           "exempt_warns": list(result.exempt),
           "space": result.space, "interrupted": result.interrupted,
           "seconds": result.seconds, "start": _jsonable(result.start),
           "best": None if b is None else b.number,
           "candidates": [_jsonable(c) for c in result.candidates]}
    (out_dir / "tune.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    files["tune.json"] = out_dir / "tune.json"
    keys = list(result.space)
    rows = ["number,status,J,ise_ratio,iadu_ratio,constraints_met,cycles,reason,"
            + ",".join(keys)]
    for c in [result.start] + result.candidates:
        sc = c.score or {}
        status = "accepted" if c.accepted else "rejected"
        cyc = ";".join(AXES[i] for i, x in enumerate(c.evaluation["cycles"] or []) if x)
        reason = (c.evaluation["rejected"] or "").replace(",", ";").replace("\n", " ")
        rows.append(",".join([str(c.number), status, f"{sc.get('J', float('nan')):.6g}",
                              f"{sc.get('ise_ratio', float('nan')):.6g}",
                              f"{sc.get('iadu_ratio', float('nan')):.6g}",
                              str(c.feasible).lower(), cyc, reason]
                             + [f"{c.params[k]:.6g}" for k in keys]))
    (out_dir / "trials.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    files["trials.csv"] = out_dir / "trials.csv"
    return files
