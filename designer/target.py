"""On-target proof: cross-compile the generated C core for Cortex-M4F / M7 and run it in QEMU.

* :class:`BuildOptions` holds every compiler option (CPU, -O level, warnings, extra flags), so
  alternative builds (faster powers, -ffast-math, ...) are one parameter away.
* :func:`check_object` compiles a translation unit with PX4's warning flags and lists the
  forbidden symbols it needs (double-precision helpers, non-``f`` libm, allocation).
* :func:`run_vectors` runs the float32 core on QEMU's ``mps2-an386`` (M4F) or ``mps2-an500``
  (M7) on recorded inputs and compares the exact (hex) outputs with the double-precision
  references (casadi graph and :class:`designer.reference.Reference`).
* :mod:`designer.target_cost` counts the instructions and estimates the cycles of a step on
  the same emulated boards.

Nothing here needs the real hardware; see ``docs/target.md``.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from designer import law
from designer.attitude import quaternion_from_euler
from designer.codegen.c_core import render_c
from designer.codegen.config import MathMode
from designer.codegen.render import environment
from designer.design import Design
from designer.reference import Reference, State

TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-nm", "arm-none-eabi-size", "arm-none-eabi-objdump",
         "arm-none-eabi-addr2line")
QEMU = "qemu-system-arm"
APT_PACKAGES = ("gcc-arm-none-eabi", "libnewlib-arm-none-eabi", "qemu-system-arm")

NS_PER_S = 1_000_000_000


# ----------------------------------------------------------------------------- build options


@dataclass(frozen=True)
class Cpu:
    """A target CPU: compiler flags, the QEMU board emulating it and its counter clock."""

    name: str
    flags: tuple[str, ...]
    machine: str
    counter_hz: int = 25_000_000  # MPS2 FPGAIO COUNTER (the board's system clock in QEMU)

    @property
    def instructions_per_tick(self) -> float:
        """Guest instructions per counter tick under ``-icount shift=0`` (1 insn = 1 ns)."""
        return NS_PER_S / self.counter_hz


CPUS: dict[str, Cpu] = {
    "m4f": Cpu(
        "m4f",
        ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"),
        "mps2-an386",
    ),
    "m7": Cpu(
        "m7",
        ("-mcpu=cortex-m7", "-mthumb", "-mfpu=fpv5-d16", "-mfloat-abi=hard"),
        "mps2-an500",
    ),
}

# PX4's C warning set (cmake/px4_add_common_flags.cmake) plus -Wfloat-conversion.
PX4_WARNINGS: tuple[str, ...] = (
    "-Wall",
    "-Wextra",
    "-Warray-bounds",
    "-Wcast-align",
    "-Wdisabled-optimization",
    "-Wdouble-promotion",
    "-Wfatal-errors",
    "-Wfloat-equal",
    "-Wfloat-conversion",
    "-Wformat-security",
    "-Winit-self",
    "-Wlogical-op",
    "-Wpointer-arith",
    "-Wshadow",
    "-Wuninitialized",
    "-Wunknown-pragmas",
    "-Wunused-variable",
    "-Wbad-function-cast",
    "-Wmissing-prototypes",
    "-Wnested-externs",
    "-Wstrict-prototypes",
    "-Wno-missing-field-initializers",
    "-Wno-unused-parameter",
)
STANDARD: tuple[str, ...] = ("-std=c99", "-pedantic")
COMMON: tuple[str, ...] = ("-fno-common", "-ffunction-sections", "-fdata-sections")
# The floating-point and code options PX4 adds for every C file (cmake/px4_add_common_flags.cmake
# of current PX4-Autopilot main); that file sets no -std: the root CMakeLists.txt sets
# CMAKE_C_STANDARD 11 with CMake's extensions on, i.e. -std=gnu11, where -ffp-contract=fast is
# the default, so multiply-adds are fused into vfma.  -std=c99 -pedantic (STANDARD) stays the
# portability and warnings check.
PX4_FP_FLAGS: tuple[str, ...] = (
    "-fno-signed-zeros", "-fno-trapping-math", "-freciprocal-math", "-fno-math-errno",
    "-fno-strict-aliasing", "-fomit-frame-pointer", "-fmerge-all-constants",
)
PX4_STANDARD: tuple[str, ...] = ("-std=gnu11",)


@dataclass(frozen=True)
class BuildOptions:
    """Every option of a cross build; vary ``opt`` / ``extra`` to compare code generation."""

    cpu: Cpu = CPUS["m4f"]
    opt: str = "-O2"
    standard: tuple[str, ...] = STANDARD
    warnings: tuple[str, ...] = PX4_WARNINGS
    werror: bool = True
    extra: tuple[str, ...] = ()

    def cflags(self) -> list[str]:
        werror = ["-Werror"] if self.werror else []
        return [*self.cpu.flags, self.opt, *self.standard, *self.warnings, *werror, *COMMON,
                *self.extra]

    def replace(self, **changes: object) -> BuildOptions:
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    @property
    def label(self) -> str:
        return f"{self.cpu.name} {self.opt}" + (" " + " ".join(self.extra) if self.extra else "")


def px4_options(cpu: Cpu, opt: str = "-O2") -> BuildOptions:
    """The build as PX4 makes it for NuttX targets: GNU C11, PX4_FP_FLAGS, PX4's warnings."""
    return BuildOptions(cpu=cpu, opt=opt, standard=PX4_STANDARD, extra=PX4_FP_FLAGS)


class TargetError(RuntimeError):
    """A cross build, a QEMU run or the harness output failed; the message says which."""


def missing_tools(qemu: bool = True) -> str | None:
    """Why the on-target proof cannot run here (None: every tool is installed)."""
    need = TOOLS + ((QEMU,) if qemu else ())
    missing = [t for t in need if shutil.which(t) is None]
    if not missing:
        return None
    return (f"{', '.join(missing)} not found (apt-get install {' '.join(APT_PACKAGES)})")


def _run(cmd: Sequence[str], timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    try:
        proc = subprocess.run(list(cmd), capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        raise TargetError(f"timed out after {timeout} s: {' '.join(cmd)}") from exc
    if proc.returncode != 0:
        raise TargetError(f"{' '.join(cmd)}\nexit {proc.returncode}\n{proc.stderr}{proc.stdout}")
    return proc


# ----------------------------------------------------------------------------- toolchain


def template_dir() -> Path:
    """The shipped ``templates/target`` folder (startup, linker script, semihosting)."""
    return Path(str(resources.files("designer.templates") / "target"))


def compile_c(src: Path, obj: Path, opts: BuildOptions, include: Iterable[Path] = ()) -> Path:
    """Compile one C (or .S) file to an object with ``opts``; raises TargetError on warnings."""
    inc = [f"-I{p}" for p in include]
    flags = opts.cflags() if src.suffix == ".c" else [*opts.cpu.flags]
    _run(["arm-none-eabi-gcc", *flags, *inc, "-c", str(src), "-o", str(obj)])
    return obj


def link(objects: Iterable[Path], elf: Path, opts: BuildOptions) -> Path:
    """Link objects with the project startup and linker script (newlib libm/libc, no heap)."""
    ld = template_dir() / "mps2.ld"
    _run([
        "arm-none-eabi-gcc", *opts.cpu.flags, "-nostartfiles", "-T", str(ld), "-Wl,--gc-sections",
        *map(str, objects), "-lm", "-lc", "-lgcc", "-o", str(elf),
    ])
    return elf


@dataclass(frozen=True)
class Sizes:
    """Berkeley sizes (arm-none-eabi-size) in bytes."""

    text: int
    data: int
    bss: int


def sizes(path: Path) -> Sizes:
    """.text/.data/.bss of an object or ELF (rodata counts in .text)."""
    out = _run(["arm-none-eabi-size", "-B", str(path)]).stdout.splitlines()
    text, data, bss = (int(v) for v in out[1].split()[:3])
    return Sizes(text, data, bss)


def undefined_symbols(obj: Path) -> list[str]:
    """Symbols an object needs from elsewhere."""
    out = _run(["arm-none-eabi-nm", "-u", str(obj)]).stdout
    return sorted(line.split()[-1] for line in out.splitlines() if line.strip())


# C99 <math.h> functions by their double name; the float ones end in 'f', long double in 'l'.
DOUBLE_LIBM = frozenset(
    "acos asin atan atan2 cos sin tan acosh asinh atanh cosh sinh tanh exp exp2 expm1 frexp "
    "ilogb ldexp log log10 log1p log2 logb modf scalbn scalbln cbrt fabs hypot pow sqrt erf "
    "erfc lgamma tgamma ceil floor nearbyint rint lrint llrint round lround llround trunc fmod "
    "remainder remquo copysign nan nextafter nexttoward fdim fmax fmin fma sincos".split()
)
ALLOCATION = frozenset(
    "malloc calloc realloc free aligned_alloc posix_memalign memalign _sbrk sbrk _malloc_r "
    "_calloc_r _realloc_r _free_r".split()
)
# AEABI double helpers (__aeabi_dadd, __aeabi_f2d, __aeabi_i2d, ...) and libgcc's *df* names.
_DOUBLE_HELPER = re.compile(r"__aeabi_(d\w+|\w*2d)|__\w+df\d?|__\w+dfsf2")


def forbidden_symbols(symbols: Iterable[str]) -> list[str]:
    """The double-precision helpers, double/long double libm and allocation among symbols."""
    bad = []
    for s in symbols:
        libm_double = s in DOUBLE_LIBM or (s.endswith("l") and s[:-1] in DOUBLE_LIBM)
        if libm_double or s in ALLOCATION or _DOUBLE_HELPER.fullmatch(s):
            bad.append(s)
    return bad


def double_instructions(obj: Path) -> list[str]:
    """Disassembled double-precision FPU instructions (``.f64``) of an object (M7 has them)."""
    out = _run(["arm-none-eabi-objdump", "-d", str(obj)]).stdout
    return [line.strip() for line in out.splitlines() if ".f64" in line]


@dataclass(frozen=True)
class ObjectReport:
    """What a compiled translation unit needs and weighs."""

    options: BuildOptions
    sizes: Sizes
    undefined: list[str]
    forbidden: list[str]
    f64_instructions: list[str]

    def summary(self) -> str:
        s = self.sizes
        return (f"{self.options.label}: text {s.text} data {s.data} bss {s.bss}; "
                f"needs {', '.join(self.undefined) or 'nothing'}")


def check_object(src: Path, opts: BuildOptions, workdir: Path,
                 include: Iterable[Path] = ()) -> ObjectReport:
    """Compile ``src`` with ``opts`` and report sizes, undefined and forbidden symbols."""
    obj = compile_c(src, workdir / f"{src.stem}.{opts.cpu.name}{opts.opt}.o", opts, include)
    und = undefined_symbols(obj)
    return ObjectReport(opts, sizes(obj), und, forbidden_symbols(und), double_instructions(obj))


# ----------------------------------------------------------------------------- QEMU


def run_qemu(elf: Path, cpu: Cpu, icount: bool = False, timeout: float = 30.0) -> str:
    """Run an ELF on the CPU's MPS2 board; returns the semihosting console text.

    The guest exits through semihosting SYS_EXIT; a non-zero status (fault, failed check) or
    a missing ``END`` line raises TargetError.
    """
    cmd = [QEMU, "-M", cpu.machine, "-nographic", "-monitor", "none", "-serial", "none",
           "-semihosting-config", "enable=on,target=native", "-kernel", str(elf)]
    if icount:
        cmd[1:1] = ["-icount", "shift=0,align=off,sleep=off"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        raise TargetError(f"QEMU timed out after {timeout} s: {' '.join(cmd)}") from exc
    text = proc.stderr + proc.stdout  # QEMU writes the semihosting console to stderr
    if proc.returncode != 0 or "\nEND\n" not in "\n" + text:
        raise TargetError(f"{' '.join(cmd)}: exit {proc.returncode}\n{text[-2000:]}")
    return text


def build_elf(sources: Mapping[str, str], main: str, opts: BuildOptions, workdir: Path,
              name: str, harness_opts: BuildOptions | None = None) -> Path:
    """Write ``sources`` (core files) and the harness ``main`` into workdir and link an ELF.

    Core .c files are built with ``opts``; the harness, semihosting and startup with
    ``harness_opts`` (default: ``opts`` at -O2).
    """
    workdir.mkdir(parents=True, exist_ok=True)
    hopts = harness_opts or opts.replace(opt="-O2")
    tdir = template_dir()
    objs = [compile_c(tdir / "startup.S", workdir / "startup.o", hopts),
            compile_c(tdir / "semihost.c", workdir / "semihost.o", hopts, [tdir])]
    for rel, text in sources.items():
        path = workdir / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    for rel in sources:
        if rel.endswith(".c"):
            src = workdir / rel
            objs.append(compile_c(src, workdir / f"{src.stem}.o", opts, [src.parent]))
    harness = workdir / f"{name}.c"
    harness.write_text(main)
    inc = [tdir, *{(workdir / r).parent for r in sources}]
    objs.append(compile_c(harness, workdir / f"{name}.o", hopts, inc))
    return link(objs, workdir / f"{name}.elf", opts)


# ----------------------------------------------------------------------------- generated core


def core_sources(design: Design, math: MathMode = "exact") -> dict[str, str]:
    """The generated C core of a design (relative path -> text), float32 and float64."""
    return {rel: text for rel, text in render_c(design, math=math).items()
            if rel.endswith((".c", ".h"))}


def f32_sources(sources: Mapping[str, str], prefix: str = "ctsm_f32") -> dict[str, str]:
    """The float32 translation unit and its header, at the top of the build directory."""
    out = {Path(rel).name: text for rel, text in sources.items() if Path(rel).stem == prefix}
    if set(out) != {f"{prefix}.c", f"{prefix}.h"}:
        raise TargetError(f"{prefix}.c/.h not among generated files {sorted(sources)}")
    return out


def _hexf(v: float) -> str:
    """Exact C99 hexadecimal float literal of the float32 value of v."""
    f = float(np.float32(v))
    return f.hex() + "f"


def _c_array(values: np.ndarray) -> str:
    rows = np.asarray(values, dtype=np.float32).reshape(len(values), -1)
    return ",\n".join("    {" + ", ".join(_hexf(v) for v in row) + "}" for row in rows)


# ----------------------------------------------------------------------------- input vectors


def _f32(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def _unit(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def random_vectors(design: Design, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """n random states and inputs inside the flight envelope (|roll|, |pitch| < 60 deg)."""
    eta = rng.uniform(-1.0, 1.0, (n, 3)) * np.array([1.0, 1.0, 3.0])
    eta_sp = eta + rng.normal(0.0, 0.3, (n, 3))
    eta_sp[:, :2] = np.clip(eta_sp[:, :2], -1.0, 1.0)
    x = np.concatenate([
        rng.normal(0.0, 2.0, (n, 3)),  # gamma0 ~ eta'
        rng.normal(0.0, 1.0, (n, 3)),  # gamma1 ~ d
        rng.normal(0.0, 3.0, (n, 3)),  # gamma2
        rng.uniform(-design.controller.un_max, design.controller.un_max, (n, 3)) * 0.2,
        eta + rng.normal(0.0, 0.2, (n, 3)),  # ref
        rng.normal(0.0, 1.0, (n, 3)),  # ref_rate
    ], axis=1)
    # the states after the filter's (torque_f, ...) are torques: within the saturation
    extra = law.STATE.size - x.shape[1]
    x = np.concatenate([x, rng.uniform(-1.0, 1.0, (n, extra))
                        * np.resize(np.array(design.vehicle.torque_max), extra)], axis=1)
    x[:, 12:15] = (x[:, 12:15] + np.pi) % (2 * np.pi) - np.pi
    dt = design.dt * rng.uniform(0.8, 1.25, n)
    # the sensor-consistency state: a previous sample near this one, a gap well within its bound
    s = law.STATE.offset("att_prev")
    x[:, s:s + 7] = np.c_[eta + rng.normal(0.0, 1e-3, (n, 3)),
                          rng.uniform(-0.5, 0.5, (n, 3)) * law.ATT_GAP_BOUND, np.ones(n)]
    return {
        "x": _f32(x), "q": _f32(_unit(quaternion_from_euler(eta))),
        "omega": _f32(rng.normal(0.0, 1.5, (n, 3))),
        "q_sp": _f32(_unit(quaternion_from_euler(eta_sp))),
        "dt": _f32(dt),
    }


def closed_loop(design: Design, steps: int, landed_steps: int = 8,
                seed: int = 1) -> dict[str, np.ndarray]:
    """Inputs of a closed-loop flight: rigid body + Reference controller, float32-rounded.

    The vehicle (J omega' = tau + tau_d - omega x J omega, quaternion kinematics, RK4 with the
    torque held over each sample) starts slightly tilted and spinning, sits landed for
    ``landed_steps`` samples, then tracks setpoint steps under a sinusoidal disturbance torque.
    Returns q, omega, q_sp, dt (jittered) and landed per sample.
    """
    rng = np.random.default_rng(seed)
    ref = Reference(design)
    J = np.array(design.vehicle.inertia)
    q = _unit(quaternion_from_euler(np.array([0.1, -0.05, 0.3])))
    w = np.array([0.2, -0.1, 0.05])

    def deriv(qq: np.ndarray, ww: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qw, qx, qy, qz = qq
        p, r_, s = ww
        dq = 0.5 * np.array([-qx * p - qy * r_ - qz * s, qw * p + qy * s - qz * r_,
                             qw * r_ - qx * s + qz * p, qw * s + qx * r_ - qy * p])
        return dq, (tau - np.cross(ww, J * ww)) / J

    rec: dict[str, list] = {k: [] for k in ("q", "omega", "q_sp", "dt", "landed")}
    st = None
    t = 0.0
    for k in range(steps):
        phase = min(3, 4 * k // steps)
        eta_sp = np.array([[0.0, 0.0, 0.3], [0.35, -0.25, 0.8], [-0.3, 0.2, -0.6],
                           [0.1, 0.4, 2.9]][phase])
        q_sp = _f32(_unit(quaternion_from_euler(eta_sp)))
        dt = float(np.float32(design.dt * rng.uniform(0.9, 1.1)))
        landed = k < landed_steps
        qf, wf = _f32(q), _f32(w)
        for key, val in (("q", qf), ("omega", wf), ("q_sp", q_sp), ("dt", dt), ("landed", landed)):
            rec[key].append(val)
        st, out = ref.step(st, qf, wf, q_sp, dt, landed)
        tau = out["torque"] if not landed else np.zeros(3)
        tau_d = 0.05 * np.array([np.sin(7 * t), np.cos(5 * t), 0.2 * np.sin(3 * t)])
        h = dt
        k1 = deriv(q, w, tau + tau_d)
        k2 = deriv(q + 0.5 * h * k1[0], w + 0.5 * h * k1[1], tau + tau_d)
        k3 = deriv(q + 0.5 * h * k2[0], w + 0.5 * h * k2[1], tau + tau_d)
        k4 = deriv(q + h * k3[0], w + h * k3[1], tau + tau_d)
        q = _unit(q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]))
        w = w + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        t += h
    return {k: np.array(v, dtype=np.float64) for k, v in rec.items()}


# ----------------------------------------------------------------------------- references


def params_f32(design: Design) -> np.ndarray:
    """PARAMS rounded to float32, as P_params_default gives them on the target."""
    return _f32(np.array(law.params_vector(design)))


class GraphReference:
    """The casadi step graph evaluated in double, with P_step's init / landed / reset logic."""

    def __init__(self, design: Design) -> None:
        self.graphs = law.build_graphs(design)
        self.derived = np.array(self.graphs.derive(params_f32(design))).ravel()

    def one(self, x: np.ndarray, q: np.ndarray, omega: np.ndarray, q_sp: np.ndarray,
            dt: float) -> tuple[np.ndarray, np.ndarray]:
        z = np.zeros(3)
        xn, out = self.graphs.step(x, q, omega, q_sp, dt, z, z, z, z, 0.0, self.derived)
        return np.array(xn).ravel(), np.array(out).ravel()

    def init(self, q: np.ndarray, omega: np.ndarray) -> np.ndarray:
        return np.array(self.graphs.init(q, omega)).ravel()

    def replay(self, sc: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """States after and outputs of every sample of a scenario (P_step semantics)."""
        xs, outs = [], []
        x: np.ndarray | None = None
        for k in range(len(sc["dt"])):
            q, om, landed = sc["q"][k], sc["omega"][k], bool(sc["landed"][k])
            dt = float(sc["dt"][k])
            lo, hi = self.derived[law.DERIVED.offset("dt_min")], \
                self.derived[law.DERIVED.offset("dt_max")]
            if x is None or landed or not lo <= dt <= hi:
                x = self.init(q, om)
            x, out = self.one(x, q, om, sc["q_sp"][k], dt)
            if landed:
                x = self.init(q, om)
                for name in law.TORQUE_OUTPUTS:
                    off = law.OUTPUTS.offset(name)
                    out[off:off + 3] = 0.0
            xs.append(x)
            outs.append(out)
        return np.array(xs), np.array(outs)


def numpy_replay(design: Design, sc: Mapping[str, np.ndarray]) -> np.ndarray:
    """Outputs (OUTPUTS layout) of designer.reference.Reference along a scenario."""
    ref = Reference(design)
    st = None
    outs = []
    for k in range(len(sc["dt"])):
        st, out = ref.step(st, sc["q"][k], sc["omega"][k], sc["q_sp"][k], float(sc["dt"][k]),
                           bool(sc["landed"][k]))
        outs.append(np.concatenate([out[name] for name, _, _ in law.OUTPUTS.blocks]))
    return np.array(outs)


# ----------------------------------------------------------------------------- vectors run


def render_vectors(rand: Mapping[str, np.ndarray], sc: Mapping[str, np.ndarray],
                   prefix: str = "ctsm_f32") -> str:
    """The vectors harness: one step from each random state, then the scenario replay."""
    return environment().get_template("target/vectors.c.j2").render(
        prefix=prefix,
        n_rand=len(rand["dt"]),
        rand={k: _c_array(v) for k, v in rand.items() if k != "dt"},
        rand_dt=", ".join(_hexf(v) for v in rand["dt"]),
        n_steps=len(sc["dt"]),
        sc={k: _c_array(sc[k]) for k in ("q", "omega", "q_sp")},
        sc_dt=", ".join(_hexf(v) for v in sc["dt"]),
        sc_landed=", ".join(str(int(v)) for v in sc["landed"]),
        state_size=law.STATE.size,
        outputs=[name for name, _, _ in law.OUTPUTS.blocks],
    )


def _words(line: str) -> np.ndarray:
    return np.array([int(w, 16) for w in line.split()], dtype=np.uint32).view(np.float32)


def parse_records(text: str, tag: str) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``<tag> <index> <status> <hex float>...`` -> (status, values as float64)."""
    status, rows = [], []
    for line in text.splitlines():
        if line.startswith(tag + " "):
            _, _, st, rest = line.split(" ", 3)
            status.append(int(st))
            rows.append(_words(rest).astype(np.float64))
    return np.array(status), np.array(rows)


def error_metric(got: np.ndarray, ref: np.ndarray, scale: np.ndarray | float) -> np.ndarray:
    """|got - ref| / (scale + |ref|): relative for large values, absolute near zero."""
    return np.abs(got - ref) / (np.asarray(scale) + np.abs(ref))


# float32 bounds, in units of the unit roundoff u = 2^-24 ~ 6.0e-8 of (scale + |value|):
# one step (a few dozen roundings through the powers / atan2f / asinf, amplified by sig^alpha near 0
# and by 1/cos(pitch) in W) measures ~42 u; the bound is 256 u.  The replay feeds the float
# state back through 400 samples of a sliding-mode observer and reaching law; it measures
# ~310 u and the bound is 2048 u.
STEP_BOUND = 2.0**-16
REPLAY_BOUND = 2.0**-13


@dataclass(frozen=True)
class VectorReport:
    """Max float32 errors (error_metric) of the target against the double references."""

    cpu: str
    max_step_error_graph: float  # one step from random states vs casadi (outputs and x_next)
    max_step_error_numpy: float  # same vs designer.reference.Reference
    max_replay_error_graph: float  # closed-loop replay outputs vs casadi
    max_replay_error_numpy: float
    nan_ok: bool  # a NaN input gives P_ENONFINITE and all-zero outputs
    worst: str  # where the largest step error is

    def summary(self) -> str:
        return (f"{self.cpu}: step max err {self.max_step_error_graph:.2e} (casadi) "
                f"{self.max_step_error_numpy:.2e} (numpy), replay "
                f"{self.max_replay_error_graph:.2e} / {self.max_replay_error_numpy:.2e}; "
                f"worst {self.worst}")


def _scales(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """Per-entry absolute scales (state, outputs): torque entries by torque_max, others 1."""
    tmax = np.array(design.vehicle.torque_max)
    out = np.ones(law.OUTPUTS.size)
    for name in ("torque", "torque_cmd"):
        o = law.OUTPUTS.offset(name)
        out[o:o + 3] = tmax
    return np.ones(law.STATE.size), out


def _label(layout: law.Layout, i: int) -> str:
    off = 0
    for name, n, _ in layout.blocks:
        if i < off + n:
            return f"{name}[{i - off}]"
        off += n
    raise IndexError(i)


def run_vectors(design: Design, sources: Mapping[str, str], cpu: Cpu, workdir: Path,
                n_random: int = 200, n_steps: int = 400,
                opts: BuildOptions | None = None) -> VectorReport:
    """Run the float32 core on the emulated CPU and compare with the double references."""
    opts = opts or BuildOptions(cpu=cpu)
    rand = random_vectors(design, n_random, np.random.default_rng(0))
    sc = closed_loop(design, n_steps)
    elf = build_elf(f32_sources(sources), render_vectors(rand, sc), opts, workdir, "vectors")
    text = run_qemu(elf, cpu)
    x_scale, out_scale = _scales(design)

    st, rows = parse_records(text, "R")
    if len(rows) != n_random or np.any(st != 0):
        raise TargetError(f"random cases: {len(rows)} rows, statuses {set(st.tolist())}")
    gref = GraphReference(design)
    ref_rows = np.array([np.concatenate(gref.one(rand["x"][k], rand["q"][k], rand["omega"][k],
                                                 rand["q_sp"][k], float(rand["dt"][k])))
                         for k in range(n_random)])
    nref = Reference(design)
    num_rows = []
    for k in range(n_random):
        new, out = nref.step(State.from_vector(rand["x"][k]), rand["q"][k], rand["omega"][k],
                             rand["q_sp"][k], float(rand["dt"][k]))
        num_rows.append(np.concatenate(
            [new.as_vector(), *[out[name] for name, _, _ in law.OUTPUTS.blocks]]))
    scale = np.concatenate([x_scale, out_scale])
    eg = error_metric(rows, ref_rows, scale)
    en = error_metric(rows, np.array(num_rows), scale)
    k, i = np.unravel_index(int(np.argmax(eg)), eg.shape)
    where = (_label(law.STATE, i) if i < law.STATE.size
             else _label(law.OUTPUTS, i - law.STATE.size))

    st, outs = parse_records(text, "S")
    if len(outs) != n_steps or np.any(st != 0):
        raise TargetError(f"scenario: {len(outs)} rows, statuses {set(st.tolist())}")
    _, gouts = gref.replay(sc)
    rg = error_metric(outs, gouts, out_scale)
    rn = error_metric(outs, numpy_replay(design, sc), out_scale)

    st, nan_rows = parse_records(text, "N")
    nan_ok = len(nan_rows) == 1 and st[0] != 0 and not np.any(nan_rows)
    return VectorReport(cpu.name, float(eg.max()), float(en.max()), float(rg.max()),
                        float(rn.max()), bool(nan_ok), f"case {k} {where}")
