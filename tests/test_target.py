"""On-target proof: the float32 core cross-compiled for Cortex-M4F / M7 and run under QEMU."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from designer import target, target_cost
from designer.design import Design, default_design

NEEDS_TOOLS = pytest.mark.skipif(
    target.missing_tools(qemu=False) is not None,
    reason=f"cross toolchain missing: {target.missing_tools(qemu=False)}",
)
NEEDS_QEMU = pytest.mark.skipif(
    target.missing_tools() is not None, reason=f"on-target run impossible: {target.missing_tools()}"
)
CPU_NAMES = sorted(target.CPUS)


@pytest.fixture(scope="module")
def design() -> Design:
    return default_design()


@pytest.fixture(scope="module")
def sources(design: Design) -> dict[str, str]:
    return target.core_sources(design)


@pytest.fixture(scope="module")
def core_dir(sources: dict[str, str], tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("core")
    for rel, text in sources.items():
        (d / Path(rel).name).write_text(text)
    return d


# ----------------------------------------------------------------------------- pure Python


def test_forbidden_symbols_classifies_double_libm_and_allocation():
    ok = ["powf", "sinf", "cosf", "atan2f", "asinf", "sqrtf", "fabsf", "copysignf", "memcpy",
          "memset", "__aeabi_fadd", "__aeabi_f2iz"]
    bad = ["pow", "sqrt", "fabs", "atan2", "powl", "__aeabi_dmul", "__aeabi_f2d", "__aeabi_d2f",
           "__aeabi_i2d", "__aeabi_dcmplt", "__adddf3", "__extendsfdf2", "malloc", "free",
           "calloc", "realloc", "_sbrk"]
    assert target.forbidden_symbols(ok) == []
    assert target.forbidden_symbols(bad) == bad


def test_hex_literals_round_trip_exactly():
    v = np.array([0.1, -1.0 / 3.0, 0.0, -0.0, 1e-40, 3.4e38, 12345.678], dtype=np.float32)
    lits = [target._hexf(float(x)) for x in v]
    back = np.array([float.fromhex(s[:-1]) for s in lits], dtype=np.float64)
    assert np.array_equal(back.astype(np.float32).view(np.uint32), v.view(np.uint32))
    words = " ".join(f"{int(w):08x}" for w in v.view(np.uint32))
    assert np.array_equal(target._words(words).view(np.uint32), v.view(np.uint32))


def test_build_options_are_a_parameter():
    o = target.BuildOptions(cpu=target.CPUS["m7"], opt="-Os", extra=("-ffast-math",))
    flags = o.cflags()
    for f in ("-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard", "-Os", "-std=c99",
              "-pedantic", "-Werror", "-Wdouble-promotion", "-Wfloat-conversion", "-ffast-math"):
        assert f in flags
    assert "-Werror" not in o.replace(werror=False).cflags()


# ----------------------------------------------------------------------------- cross build


@NEEDS_TOOLS
def test_px4_flags_reject_implicit_double(tmp_path):
    src = tmp_path / "promo.c"
    src.write_text("float half(float x);\nfloat half(float x) { return x * 0.5; }\n")
    with pytest.raises(target.TargetError, match="double"):
        target.compile_c(src, tmp_path / "promo.o", target.BuildOptions())


@NEEDS_TOOLS
def test_checker_finds_double_helpers_and_malloc(tmp_path):
    src = tmp_path / "bad.c"
    src.write_text(
        "#include <math.h>\n#include <stdlib.h>\n"
        "float bad(float x, float a);\nfloat *grab(void);\nvoid drop(float *p);\n"
        "float bad(float x, float a) { return (float)pow(x, a) + (float)((double)x / 3.0); }\n"
        "float *grab(void) { return malloc(4); }\nvoid drop(float *p) { free(p); }\n"
    )
    opts = target.BuildOptions(werror=False, warnings=())
    r = target.check_object(src, opts, tmp_path)
    assert {"pow", "malloc", "free", "__aeabi_f2d"} <= set(r.forbidden)
    r7 = target.check_object(src, opts.replace(cpu=target.CPUS["m7"]), tmp_path)
    assert r7.f64_instructions  # the M7 does double in hardware: caught by the disassembly


@NEEDS_TOOLS
@pytest.mark.parametrize("cpu", CPU_NAMES)
@pytest.mark.parametrize("opt", ["-O2", "-Os"])
def test_f32_core_is_single_precision_and_static_free(core_dir, cpu, opt):
    opts = target.BuildOptions(cpu=target.CPUS[cpu], opt=opt)
    r = target.check_object(core_dir / "ctsm_f32.c", opts, core_dir)
    print(r.summary())
    assert r.forbidden == [], f"float32 core needs {r.forbidden}"
    assert r.f64_instructions == [], r.f64_instructions[:5]
    assert r.sizes.data == 0 and r.sizes.bss == 0, "no static mutable state allowed"
    assert 1000 < r.sizes.text < 64 * 1024
    assert all(s.endswith("f") or s.startswith(("mem", "__aeabi_f", "__aeabi_i", "__aeabi_ui"))
               for s in r.undefined), r.undefined


@NEEDS_TOOLS
@pytest.mark.parametrize("cpu", CPU_NAMES)
def test_f64_core_builds_with_px4_flags(core_dir, cpu):
    opts = target.BuildOptions(cpu=target.CPUS[cpu])
    r = target.check_object(core_dir / "ctsm_f64.c", opts, core_dir)
    print(r.summary())
    assert not set(r.undefined) & target.ALLOCATION
    assert r.sizes.data == 0 and r.sizes.bss == 0


# ----------------------------------------------------------------------------- QEMU


@NEEDS_QEMU
def test_fault_is_reported(tmp_path):
    main = ('#include <stdint.h>\n#include "semihost.h"\n'
            "int main(void) { return (int)*(volatile uint32_t *)0xF0000000u; }\n")
    elf = target.build_elf({}, main, target.BuildOptions(), tmp_path, "fault")
    with pytest.raises(target.TargetError, match="FAULT"):
        target.run_qemu(elf, target.CPUS["m4f"], timeout=10)


@NEEDS_QEMU
@pytest.mark.parametrize("cpu", CPU_NAMES)
def test_instruction_count_calibration(cpu, tmp_path):
    c = target.CPUS[cpu]
    cal = target_cost.calibrate(c, tmp_path)
    print(cpu, {k: (cal.expected[k], cal.measured[k]) for k in cal.expected})
    assert cal.max_error() <= c.instructions_per_tick


# -std=c99 implies -ffp-contract=off; PX4's gnu dialects fuse into vfma: both must pass.
VARIANTS = [("-O2", ()), ("-Os", ()), ("-O2", ("-ffp-contract=fast",))]


@NEEDS_QEMU
@pytest.mark.parametrize("cpu", CPU_NAMES)
@pytest.mark.parametrize(("opt", "extra"), VARIANTS)
def test_f32_core_matches_double_references_on_target(design, sources, cpu, opt, extra,
                                                      tmp_path):
    opts = target.BuildOptions(cpu=target.CPUS[cpu], opt=opt, extra=extra)
    r = target.run_vectors(design, sources, opts.cpu, tmp_path, opts=opts)
    print(opts.label, r.summary())
    print(f"bounds: step {target.STEP_BOUND:.2e}, replay {target.REPLAY_BOUND:.2e}")
    assert r.max_step_error_graph < target.STEP_BOUND
    assert r.max_step_error_numpy < target.STEP_BOUND
    assert r.max_replay_error_graph < target.REPLAY_BOUND
    assert r.max_replay_error_numpy < target.REPLAY_BOUND
    assert r.max_step_error_graph > 0.0  # really float32, not compared with itself
    assert r.nan_ok, "NaN input must give ENONFINITE and zero outputs"


@NEEDS_QEMU
@pytest.mark.parametrize("cpu", CPU_NAMES)
def test_step_instruction_count(design, sources, cpu, tmp_path):
    opts = target.BuildOptions(cpu=target.CPUS[cpu], opt="-O2")
    a = target_cost.measure_step(design, sources, opts, tmp_path / "a", n_steps=100, repeats=2)
    b = target_cost.measure_step(design, sources, opts, tmp_path / "b", n_steps=100, repeats=2)
    print(f"{opts.label}: {a.instructions:.1f} instructions/step, core {a.core}")
    assert a.instructions == b.instructions  # icount is deterministic
    assert 300 < a.instructions < 20_000


@NEEDS_QEMU
def test_casadi_baseline_runs(design, tmp_path):
    opts = target.BuildOptions(cpu=target.CPUS["m4f"])
    b = target_cost.measure_baseline(design, opts, tmp_path, n_steps=50, repeats=1)
    print(f"casadi float baseline {opts.label}: {b.instructions:.1f} instructions/step")
    assert b.instructions > 300


# ----------------------------------------------------------------------------- fast maths


@pytest.fixture(scope="module")
def fast_sources(design: Design) -> dict[str, str]:
    return target.core_sources(design, math="fast")


@NEEDS_TOOLS
@pytest.mark.parametrize("cpu", CPU_NAMES)
@pytest.mark.parametrize("opt", ["-O2", "-Os"])
def test_fast_core_is_single_precision_without_libm_calls(fast_sources, cpu, opt, tmp_path):
    """PX4 flags, no double; the step calls no powf/atan2f/asinf/floorf/fminf/fmaxf (powf is
    derive's, once per parameter set) and fmaf is inlined as vfma."""
    for rel, text in target.f32_sources(fast_sources).items():
        (tmp_path / rel).write_text(text)
    r = target.check_object(tmp_path / "ctsm_f32.c", target.BuildOptions(
        cpu=target.CPUS[cpu], opt=opt), tmp_path)
    print(r.summary())
    assert r.forbidden == [] and r.f64_instructions == []
    assert set(r.undefined) <= {"powf", "sqrtf", "memcpy", "memset"}, r.undefined


@NEEDS_QEMU
@pytest.mark.parametrize("cpu", CPU_NAMES)
def test_fast_core_matches_double_references_on_target(design, fast_sources, cpu, tmp_path):
    """Same bounds as the exact core: the helpers' errors are a few ulps (docs/target.md)."""
    r = target.run_vectors(design, fast_sources, target.CPUS[cpu], tmp_path)
    print("fast", r.summary())
    assert r.max_step_error_graph < target.STEP_BOUND
    assert r.max_step_error_numpy < target.STEP_BOUND
    assert r.max_replay_error_graph < target.REPLAY_BOUND
    assert r.max_replay_error_numpy < target.REPLAY_BOUND
    assert r.nan_ok


@NEEDS_QEMU
@pytest.mark.parametrize("cpu", CPU_NAMES)
@pytest.mark.parametrize("math", ["exact", "fast"])
def test_core_matches_double_references_under_px4_flags(design, cpu, math, tmp_path):
    """PX4's own C flags (GNU C11: fused vfma; -freciprocal-math, -fno-signed-zeros,
    -fno-math-errno, ...): the unchanged bounds still hold and NaN still fails safe."""
    opts = target.px4_options(target.CPUS[cpu])
    assert "-std=gnu11" in opts.cflags() and "-freciprocal-math" in opts.cflags()
    r = target.run_vectors(design, target.core_sources(design, math=math), opts.cpu, tmp_path,
                           opts=opts)
    print(math, opts.label, r.summary())
    assert r.max_step_error_graph < target.STEP_BOUND
    assert r.max_step_error_numpy < target.STEP_BOUND
    assert r.max_replay_error_graph < target.REPLAY_BOUND
    assert r.max_replay_error_numpy < target.REPLAY_BOUND
    assert r.nan_ok


@NEEDS_QEMU
def test_trace_counts_what_icount_counts_and_the_long_operations(design, fast_sources, tmp_path):
    """profile_step's instruction trace agrees with the icount measurement (up to the few
    instructions of the harness's call and the counter's 40-instruction tick over 20 calls) and
    finds the divides and square roots the fast step executes; the cycle estimate adds their
    14 cycles and the multi-cycle instructions."""
    opts = target.px4_options(target.CPUS["m4f"])
    pr = target_cost.profile_step(design, fast_sources, opts, tmp_path / "t", n_steps=20)
    c = target_cost.measure_step(design, fast_sources, opts, tmp_path / "c", n_steps=20, repeats=1)
    print(f"trace {pr.instructions:.1f}, icount {c.instructions:.1f}; vdiv {pr.divides:.1f} "
          f"vsqrt {pr.square_roots:.1f} (static {pr.static_divides}/{pr.static_square_roots}); "
          f"cycles {pr.simple_cycles:.0f} simple, {pr.cycles:.0f} model")
    assert abs(pr.instructions - c.instructions) <= 8
    assert sum(pr.mnemonics.values()) == pytest.approx(pr.instructions)
    # per step: 4 atan2 + 2 asin, the Euler rates' one reciprocal and the reaching law's
    # 1 / (1 + h mu) (GCC shares it between the axes under -freciprocal-math); 3 sig^(1/2) +
    # 2 asin + cos(pitch) square roots
    assert 8 <= pr.divides <= pr.static_divides and 6 <= pr.square_roots <= 12
    assert pr.instructions < pr.simple_cycles < pr.cycles
    assert pr.cycles <= FAST_CYCLES_BOUND  # the cycle model can only improve (issue 24)
    assert pr.simple_cycles == pytest.approx(pr.instructions + 13 * (pr.divides + pr.square_roots))
    # where they go: every executed instruction attributed to a function of the core, the
    # graph and the helpers among them
    assert sum(pr.by_function.values()) == pytest.approx(pr.instructions)
    assert "?" not in pr.by_function and "ctsm_f32_graph_step" in pr.by_function
    assert {"ctsm_f32_atan2_q", "ctsm_f32_fmax", "ctsm_f32_wrap"} <= pr.by_function.keys()
    assert 0 < pr.literal_loads < pr.mnemonics.get("vldr", 0) + pr.mnemonics.get("ldr", 0) + 1


@NEEDS_QEMU
def test_step_cost_with_the_optional_inputs(design, fast_sources, tmp_path):
    """The harness also feeds the applied torque and a yaw feed-forward (as the PX4 module
    does): every timed step still returns OK, at a cost near the plain step's."""
    opts = target.px4_options(target.CPUS["m4f"])
    plain = target_cost.measure_step(design, fast_sources, opts, tmp_path / "p", 100, 1)
    full = target_cost.measure_step(design, fast_sources, opts, tmp_path / "f", 100, 1, ff_mask=4,
                               use_applied=True)
    print(f"plain {plain.instructions:.1f}, applied + yaw feed-forward {full.instructions:.1f}")
    assert plain.instructions < full.instructions < plain.instructions + 200


# Issue 24's budgets on the M4F under PX4's flags (-O2) with the module's inputs (the applied
# torque and a yaw feed-forward): per step, against PX4's own att+rate step (991 M4F
# instructions), and the flash of the core object (.text + .rodata).  The goals met are
# asserted as goals (exact <= 2 500 instructions); the others are held at today's figures
# (docs/results/target_costs.md) so that they can only improve: the goals, fast <= 991
# instructions, fast flash <= 12 KB and exact flash <= 6 KB, are not met.
EXACT_STEP_GOAL = 2500
FAST_STEP_BOUND = 1368  # measured 1 362.4 (8 divides, graph out of line, into out); goal 991
EXACT_FLASH_BOUND = 8_500  # measured 8 451 B; goal 6 KB
FAST_FLASH_BOUND = 21_550  # measured 21 491 B; goal 12 KB
# the cycle model of the plain fast step over the trace test's 20 samples: measured 2 283
# (with the module's inputs over 50, bench_target: see docs); goal 2 006 (PX4's att+rate)
FAST_CYCLES_BOUND = 2_300


# the fast core with CTSM_F32_SMALL_POW_TABLES=1 (the powers' exponent tables halved, the
# same bits): measured 1 388.8 instructions, 18 579 B
FAST_SMALL_STEP_BOUND = 1395
FAST_SMALL_FLASH_BOUND = 18_650


@NEEDS_QEMU
@pytest.mark.parametrize("math", ["exact", "fast", "fast-small"])
def test_step_cost_and_flash_budgets(design, math, tmp_path):
    opts = target.px4_options(target.CPUS["m4f"])
    if math == "fast-small":
        opts = opts.replace(extra=(*opts.extra, "-DCTSM_F32_SMALL_POW_TABLES=1"))
    c = target_cost.measure_step(design, target.core_sources(design, math=math.split("-")[0]), opts,
                                 tmp_path, 50, 1, ff_mask=4, use_applied=True)
    print(f"{math}: {c.instructions:.1f} instructions per step with the module's inputs, flash "
          f"{c.core.text} B")
    step, flash = {"exact": (EXACT_STEP_GOAL, EXACT_FLASH_BOUND),
                   "fast": (FAST_STEP_BOUND, FAST_FLASH_BOUND),
                   "fast-small": (FAST_SMALL_STEP_BOUND, FAST_SMALL_FLASH_BOUND)}[math]
    assert c.instructions <= step
    assert c.core.text <= flash
