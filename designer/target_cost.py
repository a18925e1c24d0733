"""Cost of the generated step on an emulated Cortex-M: instructions and estimated cycles.

* :func:`measure_step` counts guest instructions per ``step`` under QEMU's ``-icount shift=0``
  (1 instruction = 1 ns of virtual time) with the board's 25 MHz FPGA counter: one counter
  tick is 40 instructions; :func:`calibrate` checks this on loops of known length.
* :func:`profile_step` estimates cycles from the executed instructions (divides and square
  roots, branches, multiple loads and stores counted as the Cortex-M4 takes them).
* :func:`measure_baseline` and :func:`measure_libm` price a hand-written reference step and
  the libm calls the core pulls in.

The builds and the QEMU runs are :mod:`designer.target`'s; see ``docs/target.md``.
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from designer import law
from designer.codegen.render import environment
from designer.design import Design
from designer.target import (
    QEMU,
    BuildOptions,
    Cpu,
    Sizes,
    TargetError,
    _c_array,
    _f32,
    _hexf,
    _run,
    build_elf,
    closed_loop,
    f32_sources,
    numpy_replay,
    params_f32,
    run_qemu,
    sizes,
)


def _ticks(text: str) -> dict[str, int]:
    out = {}
    for line in text.splitlines():
        if line.startswith("T "):
            _, name, ticks = line.split()
            out[name] = int(ticks)
    return out


@dataclass(frozen=True)
class Calibration:
    """Counted ticks vs the known instruction count of calibration loops."""

    expected: dict[str, int]  # instructions
    measured: dict[str, float]  # ticks * instructions_per_tick

    def max_error(self) -> float:
        return max(abs(self.measured[k] - v) for k, v in self.expected.items())


CALIBRATION_LOOPS = (10_000, 100_000, 1_000_000)
CALIBRATION_NOPS = 40_000


def calibrate(cpu: Cpu, workdir: Path) -> Calibration:
    """Time loops of known length (2 instructions per ``subs``/``bne`` iteration, a block of
    nops) under -icount shift=0; the measured counts must equal the expected ones to within
    one counter tick."""
    opts = BuildOptions(cpu=cpu)
    main = environment().get_template("target/calibrate.c.j2").render(
        loops=CALIBRATION_LOOPS, nops=CALIBRATION_NOPS)
    elf = build_elf({}, main, opts, workdir, "calibrate")
    ticks = _ticks(run_qemu(elf, cpu, icount=True))
    ipt = cpu.instructions_per_tick
    base = ticks["empty"]
    expected = {f"loop{n}": 2 * n for n in CALIBRATION_LOOPS} | {"nops": CALIBRATION_NOPS}
    measured = {k: (ticks[k] - base) * ipt for k in expected}
    return Calibration(expected, measured)


@dataclass(frozen=True)
class StepCost:
    """Instructions per call of the step function under test (QEMU icount, not cycles)."""

    options: BuildOptions
    instructions: float  # per step, loop and call overhead subtracted
    resolution: float  # one counter tick per step, in instructions
    calls: int
    core: Sizes  # object sizes of the translation unit under test
    linked_text: int  # .text of the linked ELF minus harness, semihosting and startup objects:
    #                   the core plus the libm / libgcc code it pulls in


def _bench_inputs(design: Design, n_steps: int) -> dict[str, np.ndarray]:
    sc = closed_loop(design, n_steps + 8, landed_steps=8)
    # the optional inputs as PX4 feeds them: a yaw-rate feed-forward and the torque the
    # allocator achieved (here: the reference controller's torque of the previous sample)
    torque = numpy_replay(design, sc)[:, law.OUTPUTS.offset("torque"):][:, :3]
    sc["torque_applied"] = _f32(np.concatenate([np.zeros((1, 3)), torque[:-1]]))
    t = np.arange(len(sc["dt"])) * design.dt
    sc["rate_ff"] = _f32(np.stack([0 * t, 0 * t, 0.2 * np.sin(3 * t)], axis=1))
    return {k: v[8:] for k, v in sc.items()}


def render_bench(design: Design, n_steps: int, repeats: int, ff_mask: int = 0,
                 use_applied: bool = False) -> str:
    """The step-cost harness (``bench.c.j2``) on the in-flight closed-loop samples."""
    sc = _bench_inputs(design, n_steps)
    return environment().get_template("target/bench.c.j2").render(
        prefix="ctsm_f32", n_steps=n_steps, repeats=repeats, ff_mask=ff_mask,
        use_applied=use_applied,
        sc={k: _c_array(sc[k]) for k in ("q", "omega", "q_sp", "rate_ff", "torque_applied")},
        sc_dt=", ".join(_hexf(v) for v in sc["dt"]))


def measure_step(design: Design, sources: Mapping[str, str], opts: BuildOptions, workdir: Path,
                 n_steps: int = 400, repeats: int = 5, ff_mask: int = 0,
                 use_applied: bool = False) -> StepCost:
    """Instructions per ``P_step`` of the float32 core on the emulated CPU.

    The harness fills one input struct per in-flight sample of the closed-loop scenario before
    timing, then runs ``repeats`` passes over the ``n_steps`` samples through ``P_step`` and
    through an empty function with the same loop, reading the FPGA counter around each; the
    difference times 40 (ns per tick at 25 MHz, 1 ns per instruction) divided by the number of
    calls is the count per step.  ``ff_mask`` and ``use_applied`` set the optional inputs (a
    yaw-rate feed-forward is ``ff_mask=4``; the applied torque is the previous sample's).
    """
    main = render_bench(design, n_steps, repeats, ff_mask, use_applied)
    core = f32_sources(sources)
    elf = build_elf(core, main, opts, workdir, "bench")
    text = run_qemu(elf, opts.cpu, icount=True)
    return _cost(text, opts, elf, workdir / "ctsm_f32.o", n_steps * repeats)


def _cost(text: str, opts: BuildOptions, elf: Path, obj: Path, calls: int) -> StepCost:
    status = re.search(r"^status (\d+)$", text, re.M)
    if status is None or status.group(1) != "0":
        raise TargetError(f"{elf.name}: a timed step failed\n{text[-500:]}")
    t = _ticks(text)
    ipt = opts.cpu.instructions_per_tick
    per = (t["step"] - t["empty"]) * ipt / calls
    harness = sum(sizes(elf.parent / f"{n}.o").text for n in (elf.stem, "semihost", "startup"))
    return StepCost(opts, per, ipt / calls, calls, sizes(obj), sizes(elf).text - harness)


# ----------------------------------------------------------------------------- cycles (estimate)

# Cortex-M4 cycles per executed instruction (ARM Cortex-M4 TRM r0p1: section 3.3 "Instruction set
# summary" and table 7-1 "FPU instruction set"), for an estimate only: no memory wait states
# (code and data at zero wait states), single loads and stores 2 cycles (the TRM's figure, before
# the pipelining of neighbouring ones), no overlap of VDIV/VSQRT with later instructions, IT not
# folded, a taken branch 1 + P with the pipeline refill P = 2 (1..3 on the core).  Mnemonics are
# matched without their condition and size suffixes; anything not listed takes 1 cycle.
M4_CYCLES: dict[str, int] = {
    "vdiv": 14, "vsqrt": 14,
    "vfma": 3, "vfms": 3, "vfnma": 3, "vfnms": 3, "vmla": 3, "vmls": 3, "vnmla": 3, "vnmls": 3,
    "vldr": 2, "vstr": 2, "ldr": 2, "ldrb": 2, "ldrh": 2, "ldrsb": 2, "ldrsh": 2, "ldrd": 3,
    "str": 2, "strb": 2, "strh": 2, "strd": 3, "mla": 2, "mls": 2, "sdiv": 12, "udiv": 12,
}
M4_BRANCH_REFILL = 2
_MULTI = re.compile(r"^(v?push|v?pop|v?ldm\w*|v?stm\w*)$")
_BRANCH = re.compile(r"^(b|bl|blx|bx|cbz|cbnz|tbb|tbh)(eq|ne|cs|hs|cc|lo|mi|pl|vs|vc|hi|ls|ge|lt|"
                     r"gt|le|al)?(\.[nw])?$")
_COND = re.compile(r"(eq|ne|cs|hs|cc|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le)$")


@dataclass(frozen=True)
class StepProfile:
    """Executed instructions of ``P_step`` by mnemonic (QEMU ``-singlestep -d exec`` trace of the
    bench harness), and the cycle estimate of :data:`M4_CYCLES`; all figures per step."""

    options: BuildOptions
    steps: int
    instructions: float  # inside P_step and what it calls
    mnemonics: dict[str, float]
    taken_branches: float
    divides: float  # vdiv.f32 executed
    square_roots: float  # vsqrt.f32 executed
    cycles: float  # M4_CYCLES estimate
    static_divides: int  # vdiv in the disassembly of P_step and P_graph_step (every path,
    #                      inlined helpers)
    static_square_roots: int
    # per step, by the innermost (inlined) function of the source line (addr2line -i of the
    # same build with -g, which does not change the code): the graph, each helper, the checks
    by_function: dict[str, float] = dataclasses.field(default_factory=dict)
    literal_loads: float = 0.0  # vldr / ldr from the literal pool (constants)

    @property
    def simple_cycles(self) -> float:
        """One cycle per instruction, 14 per divide and square root."""
        return self.instructions + 13.0 * (self.divides + self.square_roots)


def _disassembly(elf: Path) -> tuple[dict[int, tuple[str, str, int]], dict[str, tuple[int, int]]]:
    """address -> (mnemonic, operands, size) and function -> (start, end) of an ELF."""
    out = _run(["arm-none-eabi-objdump", "-d", "--no-show-raw-insn", str(elf)]).stdout
    insn: dict[int, tuple[str, str]] = {}
    funcs: dict[str, tuple[int, int]] = {}
    name, start, last = None, 0, 0
    for line in out.splitlines():
        m = re.match(r"^([0-9a-f]+) <(.+)>:$", line)
        if m:
            if name is not None:
                funcs[name] = (start, last)
            name, start = m.group(2), int(m.group(1), 16)
            continue
        m = re.match(r"^\s+([0-9a-f]+):\s+(\S+)\s*(.*)$", line)
        if m and not m.group(2).startswith("."):
            last = int(m.group(1), 16)
            insn[last] = (m.group(2), m.group(3))
    if name is not None:
        funcs[name] = (start, last)
    # size from the next address; before a literal pool (a gap) 4: only a branch or a return
    # precedes a pool, and those leave the fall-through address anyway
    addrs = sorted(insn)
    sized = {a: (*insn[a], (b - a) if b - a in (2, 4) else 4)
             for a, b in zip(addrs, [*addrs[1:], addrs[-1] + 4], strict=True)}
    return sized, funcs


def _cycles(mnemonic: str, operands: str, taken: bool) -> int:
    base = mnemonic.split(".")[0]
    if _MULTI.match(base):
        regs = re.findall(r"[rsd]\d+|lr|pc|ip|sp", operands.split("{")[-1].split("}")[0])
        if "-" in operands:  # {d8-d15}
            m = re.search(r"([rsd])(\d+)-[rsd](\d+)", operands)
            if m:
                regs = ["x"] * ((int(m.group(3)) - int(m.group(2)) + 1)
                                * (2 if m.group(1) == "d" else 1))
        n = 1 + len(regs)
        return n + (M4_BRANCH_REFILL if "pc" in operands and base.endswith("pop") else 0)
    key = base if base in M4_CYCLES else _COND.sub("", base)
    c = M4_CYCLES.get(key, 1)
    if taken:
        c += M4_BRANCH_REFILL
    return c


def profile_step(design: Design, sources: Mapping[str, str], opts: BuildOptions, workdir: Path,
                 n_steps: int = 50, ff_mask: int = 0, use_applied: bool = False,
                 timeout: float = 120.0) -> StepProfile:
    """Trace ``P_step`` instruction by instruction on the emulated CPU (``-singlestep -d
    exec,nochain``): what it executes per in-flight step, by mnemonic, with the vdiv/vsqrt
    counts and a cycle estimate (:data:`M4_CYCLES`; meaningful for the M4F only: the M7 is
    dual-issue with other latencies).  Every instruction executed between entering ``P_step``
    and returning to the harness counts (inlined helpers and any callee, e.g. libm)."""
    workdir.mkdir(parents=True, exist_ok=True)
    main = render_bench(design, n_steps, 1, ff_mask, use_applied)
    elf = build_elf(f32_sources(sources), main, opts.replace(extra=(*opts.extra, "-g")),
                    workdir, "bench")
    log = workdir / "exec.log"
    cmd = [QEMU, "-M", opts.cpu.machine, "-nographic", "-monitor", "none", "-serial", "none",
           "-semihosting-config", "enable=on,target=native", "-kernel", str(elf), "-singlestep",
           "-d", "exec,nochain", "-D", str(log)]
    try:
        subprocess.run(cmd, capture_output=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired as exc:
        raise TargetError(f"QEMU trace timed out after {timeout} s") from exc
    insn, funcs = _disassembly(elf)
    step_lo, step_hi = funcs["ctsm_f32_step"]
    harness = [funcs[f] for f in funcs
               if f.startswith(("call_step", "call_empty", "timed", "main"))]
    pcs = []
    for line in log.read_text().splitlines():
        m = re.search(r"\[[0-9a-f]+/([0-9a-f]+)/", line)
        if m:
            pcs.append(int(m.group(1), 16) & ~1)
    mnem: dict[str, int] = {}
    per_pc: dict[int, int] = {}
    entries, total, taken, cycles = 0, 0, 0, 0
    inside = False
    for k, pc in enumerate(pcs):
        if pc == step_lo:
            entries += 1
            inside = entries > 1  # the first call initialises the state (not in-flight)
        elif inside and any(lo <= pc <= hi for lo, hi in harness):
            inside = False
        if not inside or pc not in insn:
            continue
        name, ops, size = insn[pc]
        nxt = pcs[k + 1] if k + 1 < len(pcs) else pc + size
        was_taken = bool(_BRANCH.match(name) or "pc" in ops.split(",")[0]) and nxt != pc + size
        total += 1
        taken += was_taken
        mnem[name] = mnem.get(name, 0) + 1
        per_pc[pc] = per_pc.get(pc, 0) + 1
        cycles += _cycles(name, ops, was_taken and not _MULTI.match(name.split(".")[0]))
    steps = entries - 1
    if steps != n_steps:
        raise TargetError(f"trace: {steps} timed steps, expected {n_steps}")
    per = {k: v / steps for k, v in sorted(mnem.items(), key=lambda kv: -kv[1])}
    # the step and its graph (out of line since issue 24), every path
    spans = [funcs[f] for f in ("ctsm_f32_step", "ctsm_f32_graph_step") if f in funcs]
    static = [insn[a][0] for a in insn if any(lo <= a <= hi for lo, hi in spans)]
    fn_of = _inlined_functions(elf, sorted(per_pc))
    by_fn: dict[str, float] = {}
    for pc, c in per_pc.items():
        by_fn[fn_of.get(pc, "?")] = by_fn.get(fn_of.get(pc, "?"), 0.0) + c / steps
    literal = sum(c for pc, c in per_pc.items()
                  if insn[pc][0].startswith(("vldr", "ldr")) and "[pc" in insn[pc][1]) / steps
    return StepProfile(
        opts, steps, total / steps, per, taken / steps,
        sum(v for k, v in per.items() if k.startswith("vdiv")),
        sum(v for k, v in per.items() if k.startswith("vsqrt")),
        cycles / steps,
        sum(n.startswith("vdiv") for n in static), sum(n.startswith("vsqrt") for n in static),
        dict(sorted(by_fn.items(), key=lambda kv: -kv[1])), literal)


def _inlined_functions(elf: Path, pcs: Sequence[int]) -> dict[int, str]:
    """address -> the innermost function of its source line (``addr2line -i -f``), e.g. a
    helper inlined into the step."""
    out: dict[int, str] = {}
    for i in range(0, len(pcs), 2000):
        chunk = pcs[i:i + 2000]
        text = _run(["arm-none-eabi-addr2line", "-a", "-i", "-f", "-e", str(elf),
                     *(hex(a) for a in chunk)]).stdout.splitlines()
        for k, line in enumerate(text):  # 0x<address>, then (function, file:line) pairs
            if line.startswith("0x") and k + 1 < len(text):
                out[int(line, 16)] = text[k + 1]
    return out


# ----------------------------------------------------------------------------- casadi baseline


def baseline_sources(design: Design) -> dict[str, str]:
    """casadi's own C code of ``build_graphs(design).step`` with ``casadi_real`` = float."""
    step = law.build_graphs(design).step
    syms = [ca.SX.sym(step.name_in(i), step.size1_in(i), step.size2_in(i))
            for i in range(step.n_in())]
    fn = ca.Function("cas_step", syms, step(*syms), step.name_in(), step.name_out())
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator("cas_step.c", {"casadi_real": "float", "with_header": True})
        cg.add(fn)
        cg.generate(tmp + "/")
        files = {p.name: p.read_text() for p in Path(tmp).iterdir()}
    return files


def measure_baseline(design: Design, opts: BuildOptions, workdir: Path, n_steps: int = 400,
                     repeats: int = 5) -> StepCost:
    """Instructions per call of the casadi-generated float step (warnings not fatal)."""
    graphs = law.build_graphs(design)
    fn = graphs.step
    sc = _bench_inputs(design, n_steps)
    derived = np.array(graphs.derive(params_f32(design))).ravel()
    x0 = np.array(graphs.init(sc["q"][0], sc["omega"][0])).ravel()
    main = environment().get_template("target/bench_casadi.c.j2").render(
        n_steps=n_steps, repeats=repeats,
        sc={k: _c_array(sc[k]) for k in ("q", "omega", "q_sp")},
        sc_dt=", ".join(_hexf(v) for v in sc["dt"]),
        x0=", ".join(_hexf(v) for v in x0), derived=", ".join(_hexf(v) for v in derived),
        state_size=law.STATE.size, output_size=law.OUTPUTS.size,
        sz_arg=fn.sz_arg(), sz_res=fn.sz_res(), sz_iw=max(1, fn.sz_iw()), sz_w=max(1, fn.sz_w()))
    loose = opts.replace(werror=False, standard=("-std=c99",), warnings=("-w",))
    hopts = opts.replace(opt="-O2")
    elf = build_elf(baseline_sources(design), main, loose, workdir, "bench_casadi",
                    harness_opts=hopts)
    text = run_qemu(elf, opts.cpu, icount=True)
    return _cost(text, opts, elf, workdir / "cas_step.o", n_steps * repeats)


# ----------------------------------------------------------------------------- libm costs

# (name, C expression on const float *a): a[0] in [-3, 3], a[1] in [1e-3, 3].  The double
# versions are what casadi's float code calls.
LIBM_FUNCTIONS: tuple[tuple[str, str], ...] = (
    ("powf", "powf(a[1], 0.5385f)"),
    ("sinf", "sinf(a[0])"),
    ("cosf", "cosf(a[0])"),
    ("atan2f", "atan2f(a[0], a[1])"),
    ("asinf", "asinf(0.3f * a[0])"),
    ("sqrtf", "sqrtf(a[1])"),
    ("floorf", "floorf(a[0])"),
    ("fmaxf", "fmaxf(a[0], a[1])"),
    ("fminf", "fminf(a[0], a[1])"),
    ("pow", "(float)pow((double)a[1], 0.5385)"),
    ("sin", "(float)sin((double)a[0])"),
    ("atan2", "(float)atan2((double)a[0], (double)a[1])"),
    ("sqrt", "(float)sqrt((double)a[1])"),
)


def measure_libm(opts: BuildOptions, workdir: Path, n_args: int = 200,
                 repeats: int = 2) -> dict[str, float]:
    """Instructions per call of each LIBM_FUNCTIONS entry (newlib), wrapper call subtracted."""
    rng = np.random.default_rng(3)
    args = np.stack([rng.uniform(-3.0, 3.0, n_args), rng.uniform(1e-3, 3.0, n_args)], axis=1)
    main = environment().get_template("target/bench_libm.c.j2").render(
        n_args=n_args, repeats=repeats, args=_c_array(args), functions=LIBM_FUNCTIONS)
    elf = build_elf({}, main, opts.replace(opt="-O2"), workdir, "bench_libm")
    t = _ticks(run_qemu(elf, opts.cpu, icount=True))
    ipt = opts.cpu.instructions_per_tick
    return {name: (t[name] - t["empty"]) * ipt / (n_args * repeats) for name, _ in LIBM_FUNCTIONS}


def libm_calls(c_source: str, function: str) -> dict[str, int]:
    """Calls of each float libm function in the body of ``function`` of a C source."""
    m = re.search(rf"^[^\n]*\b{re.escape(function)}\([^)]*\)\s*\{{(.*?)^\}}", c_source,
                  re.S | re.M)
    if m is None:
        raise TargetError(f"function {function} not found")
    names = {n for n, _ in LIBM_FUNCTIONS if n.endswith("f")} | {"fabsf", "copysignf"}
    return {n: c for n in sorted(names) if (c := len(re.findall(rf"\b{n}\(", m.group(1))))}
