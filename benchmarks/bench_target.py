"""Instructions per controller step on the emulated Cortex-M4F and M7 (QEMU -icount shift=0).

Prints: the calibration of the counting method, one table of instructions per step and code
sizes for (M4F, M7, x86-64 host) x (-O2, -Os) x (exact, fast maths) with the ratio to the
naive baseline (casadi's own C code with casadi_real = float, cross-compiled the same way;
host counts by valgrind callgrind, as in bench_codegen.py), the same cross builds under PX4's
own C flags (target.px4_options: GNU C11 with fused multiply-add, -freciprocal-math,
-fno-math-errno, ...), also with the optional inputs as PX4 feeds them (the allocator's achieved
torque, a yaw-rate feed-forward), an estimate of M4F cycles from an instruction trace
(target_cost.profile_step: divides and square roots counted, 14 cycles each) with where the
instructions go (by inlined function), and newlib's cost per libm call with the number of calls
in the generated step.

    python benchmarks/bench_target.py [--steps 400] [--repeats 5] [--workdir DIR] [--quick]

``--quick`` (CI): every section on the M4F at -O2 only, 50 samples, one pass.

Counts are TCG-executed guest instructions; the cycles are an estimate (docs/target.md).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from designer import target, target_cost
from designer.codegen.c_core import render_c
from designer.codegen.output import write_tree
from designer.design import default_design

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_codegen import instructions_per_step  # noqa: E402

OPTS = ("-O2", "-Os")
MATHS = ("exact", "fast")
# PX4's stock attitude + rate step (setAttitudeSetpoint + AttitudeControl::update +
# RateControl::update, PX4 main's default gains) on the same harness and samples, PX4's NuttX
# flags, M4F -O2 (issue 24; docs/target.md); and issue 24's flash goals per maths mode (bytes)
PX4_STEP_M4F = 991
PX4_CYCLES_M4F = 2006
FLASH_GOALS = {"exact": 6 * 1024, "fast": 12 * 1024}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400, help="in-flight samples per pass")
    ap.add_argument("--repeats", type=int, default=5, help="passes over the samples")
    ap.add_argument("--workdir", type=Path, default=None, help="keep the builds here")
    ap.add_argument("--quick", action="store_true",
                    help="every section, M4F at -O2 only, 50 samples, one pass (CI)")
    args = ap.parse_args(argv)
    cpus, opts_list = dict(target.CPUS), OPTS
    if args.quick:
        args.steps, args.repeats = 50, 1
        cpus, opts_list = {"m4f": target.CPUS["m4f"]}, ("-O2",)
    host_steps = 200 if args.quick else 2000
    if (why := target.missing_tools()) is not None:
        print(f"bench_target: skipped: {why}")
        return 0
    design = default_design()
    sources = target.core_sources(design)
    with tempfile.TemporaryDirectory() as tmp:
        work = args.workdir or Path(tmp)

        print("calibration (-icount shift=0, 25 MHz FPGA counter: 40 instructions per tick)")
        for name, cpu in cpus.items():
            cal = target_cost.calibrate(cpu, work / f"cal_{name}")
            cells = ", ".join(f"{k}: {cal.expected[k]} -> {cal.measured[k]:.0f}"
                              for k in cal.expected)
            print(f"  {name:4s} {cells}")

        print(f"\ninstructions per step ({args.steps} in-flight samples x {args.repeats}), "
              "float32, sizes in bytes")
        head = (f"{'cpu':4s} {'opt':4s} {'math':5s} {'ctsm insn':>10s} {'.text':>6s} "
                f"{'+libm':>6s} {'casadi insn':>11s} {'ratio':>6s}")
        print(head)
        print("-" * len(head))
        srcs = {m: target.core_sources(design, math=m) for m in MATHS}
        for name, cpu in cpus.items():
            for opt in opts_list:
                opts = target.BuildOptions(cpu=cpu, opt=opt)
                tag = f"{name}{opt}"
                b = target_cost.measure_baseline(design, opts, work / f"casadi_{tag}", args.steps,
                                            args.repeats)
                for m in MATHS:
                    c = target_cost.measure_step(design, srcs[m], opts, work / f"ctsm_{tag}_{m}",
                                            args.steps, args.repeats)
                    print(f"{name:4s} {opt:4s} {m:5s} {c.instructions:10.1f} {c.core.text:6d} "
                          f"{c.linked_text:6d} {b.instructions:11.1f} "
                          f"{b.instructions / c.instructions:6.2f}")
        print(f"\nthe same under PX4's C flags ({' '.join(target.PX4_STANDARD)} "
              f"{' '.join(target.PX4_FP_FLAGS)}; GNU C: -ffp-contract=fast)")
        head = (f"{'cpu':4s} {'opt':4s} {'math':5s} {'ctsm insn':>10s} {'.text':>6s} {'+libm':>6s} "
                f"{'applied':>8s} {'+yaw ff':>8s}")
        print(head)
        print("-" * len(head))
        px4: dict[tuple[str, str, str], tuple[float, int]] = {}  # (cpu, opt, math) -> module
        for name, cpu in cpus.items():
            for opt in opts_list:
                opts = target.px4_options(cpu, opt)
                for m in MATHS:
                    w = work / f"px4_{name}{opt}_{m}"
                    c = target_cost.measure_step(design, srcs[m], opts, w, args.steps, args.repeats)
                    a = target_cost.measure_step(design, srcs[m], opts, w, args.steps, args.repeats,
                                            use_applied=True)
                    f = target_cost.measure_step(design, srcs[m], opts, w, args.steps, args.repeats,
                                            ff_mask=4, use_applied=True)
                    px4[(name, opt, m)] = (f.instructions, c.core.text)
                    print(f"{name:4s} {opt:4s} {m:5s} {c.instructions:10.1f} {c.core.text:6d} "
                          f"{c.linked_text:6d} {a.instructions:8.1f} {f.instructions:8.1f}")
        print("(applied: use_applied with the allocator's torque; +yaw ff: and ff_mask = 4)")
        print(f"\nthe module's inputs (applied torque + yaw FF, as the PX4 module feeds them) and "
              f"flash (.text + .rodata of the core object), PX4 flags; PX4's att+rate step: "
              f"{PX4_STEP_M4F} M4F instructions, {PX4_CYCLES_M4F} cycles (model)")
        for name, cpu in cpus.items():  # the fast core with its small power tables
            for opt in opts_list:
                o = target.px4_options(cpu, opt)
                o = o.replace(extra=(*o.extra, "-DCTSM_F32_SMALL_POW_TABLES=1"))
                f = target_cost.measure_step(design, srcs["fast"], o, work / f"small_{name}{opt}",
                                             args.steps, args.repeats, ff_mask=4,
                                             use_applied=True)
                px4[(name, opt, "fast, CTSM_F32_SMALL_POW_TABLES=1")] = (f.instructions,
                                                                        f.core.text)
        for (name, opt, m), (insn, flash) in px4.items():
            goal = FLASH_GOALS[m[:5].rstrip(",")]
            met = "met" if flash <= goal else "NOT met"
            print(f"  {name} {opt} {m:5s} + applied torque + yaw FF: {insn:7.1f} instructions "
                  f"per step; flash {flash} B (goal <= {goal} B: {met})")

        print("\nM4F cycles per step, estimated from an instruction trace (PX4 flags, -O2; "
              f"{target_cost.M4_BRANCH_REFILL}-cycle branch refill, no wait states)")
        head = (f"{'math':8s} {'insn':>7s} {'vdiv':>5s} {'vsqrt':>5s} {'static':>7s} "
                f"{'simple':>7s} {'model':>7s} {'us@168MHz':>9s}")
        print(head)
        print("-" * len(head))
        profiles = {}
        for m in MATHS:
            for label, kw in ((m, {}), (f"{m}+in", {"ff_mask": 4, "use_applied": True})):
                pr = target_cost.profile_step(design, srcs[m],
                                              target.px4_options(target.CPUS["m4f"]),
                                              work / f"trace_{label}", n_steps=args.steps, **kw)
                profiles[label] = pr
                print(f"{label:8s} {pr.instructions:7.1f} {pr.divides:5.1f} "
                      f"{pr.square_roots:5.1f} {pr.static_divides:3d}/{pr.static_square_roots:<3d} "
                      f"{pr.simple_cycles:7.0f} {pr.cycles:7.0f} {pr.cycles / 168:9.2f}")
        print("(vdiv, vsqrt: executed per step; static: in the disassembly of ctsm_f32_step "
              "and its graph, every path; simple: 1 cycle per instruction, 14 per divide and "
              "square root; model: "
              "target_cost.M4_CYCLES, e.g. vfma 3, vldr 2; +in: with the module's inputs, the "
              f"applied torque and a yaw FF; PX4's att+rate: {PX4_CYCLES_M4F} cycles, 8 vdiv, "
              "5 vsqrt)")
        print("\nwhere the M4F step's instructions go (PX4 flags, -O2; by the innermost inlined "
              "function of each executed instruction, per step)")
        for m, pr in profiles.items():
            groups: dict[str, float] = {}
            for fn, n in pr.by_function.items():
                name = fn.removeprefix("ctsm_f32_")
                if name.startswith("pow_") and name.endswith("_m_times"):  # the power's body
                    name = "sig_" + name[4:-8]
                groups[name] = groups.get(name, 0.0) + n
            cells = ", ".join(f"{k} {v:.0f}" for k, v in
                              sorted(groups.items(), key=lambda kv: -kv[1]))
            print(f"  {m}: {pr.instructions:.0f} = {cells}; literal-pool loads "
                  f"{pr.literal_loads:.0f}")
        print()
        if shutil.which("valgrind") is not None:
            for m in MATHS:
                gen = work / f"host_{m}"
                write_tree(render_c(design, math=m), gen, force=True)
                for opt in opts_list:
                    ips = instructions_per_step(gen, "f32", opt, host_steps, gen)
                    print(f"{'host':4s} {opt:4s} {m:5s} {ips:10.1f} {'':>6s} {'':>6s} "
                          f"{'':>11s} {'':>6s}")
        else:
            print("(valgrind not installed: no host counts)")
        print("(ratio = casadi float baseline / generated core instructions; .text of the "
              "object; +libm: linked .text of the object and the libm/libgcc it pulls in; "
              "host: x86-64 gcc, callgrind Ir per P_step of bench_codegen's driver)")

        f32 = target.f32_sources(sources)["ctsm_f32.c"]
        calls = target_cost.libm_calls(f32, "ctsm_f32_graph_step")
        print("\nnewlib cost per call (instructions), calls per generated step")
        costs = {n: target_cost.measure_libm(target.BuildOptions(cpu=cpu), work / f"libm_{n}")
                 for n, cpu in cpus.items()}
        print(f"{'function':8s} {'calls':>5s} " + " ".join(f"{n:>7s}" for n in costs))
        for fn, _ in target_cost.LIBM_FUNCTIONS:
            row = " ".join(f"{costs[n][fn]:7.1f}" for n in costs)
            print(f"{fn:8s} {calls.get(fn, 0):5d} {row}")
        for n, cost in costs.items():
            est = sum(k * cost[fn] for fn, k in calls.items() if fn in cost)
            print(f"  {n}: calls above ~{est:.0f} instructions per step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
