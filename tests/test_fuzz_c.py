"""The generated C cores fuzzed under AddressSanitizer and UndefinedBehaviorSanitizer.

A small C driver (below) steps the controller with NaN, +-Inf, 1e30, denormals, zero, negative
and huge dt, bad quaternions (zero, unnormalised, NaN), implausible rates, landed flags, the
optional feed-forward and applied-torque inputs when the header has them, resets and
parameter changes, mixed with sane inputs from a seeded PRNG.  After every step it asserts a
known status, finite outputs and state, and |torque| <= torque_max within one ulp; any
sanitizer finding aborts the run (``-fno-sanitize-recover=all``).

10^5 steps per core in the default suite, 10^7 under ``-m slow``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from designer.codegen.c_core import render_c
from designer.codegen.output import write_tree
from designer.design import default_design

CC = os.environ.get("CC", "gcc")
SANITIZE = ["-fsanitize=address,undefined,float-cast-overflow", "-fno-sanitize-recover=all",
            "-g", "-O1", "-fno-omit-frame-pointer"]
SAN_ENV = {"ASAN_OPTIONS": "abort_on_error=0:detect_leaks=1:strict_string_checks=1",
           "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
OPTIONAL_INPUTS = ("rate_ff", "acc_ff", "torque_applied", "ff_mask", "use_applied")

DRIVER = r"""
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include CORE_HEADER

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#define F(name) CAT(PFX, name)
#define NEXTAFTER CAT(nextafter, SUFFIX)

typedef F(real) real;
typedef F(params) params_t;
typedef F(ctx) ctx_t;
typedef F(input) input_t;
typedef F(output) output_t;

static uint64_t rng_state;
static uint64_t next_u64(void) {  /* xorshift64* */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ULL;
}
static double uniform(void) { return (double)(next_u64() >> 11) * (1.0 / 9007199254740992.0); }
static double between(double lo, double hi) { return lo + (hi - lo) * uniform(); }
static int chance(double p) { return uniform() < p; }

static real special(void) {
    const double denorm = sizeof(real) == 4 ? 1e-40 : 1e-310;
    const double big = sizeof(real) == 4 ? (double)FLT_MAX : DBL_MAX;
    switch (next_u64() % 12) {
    case 0: return (real)NAN;
    case 1: return (real)-NAN;
    case 2: return (real)INFINITY;
    case 3: return (real)-INFINITY;
    case 4: return (real)1e30;
    case 5: return (real)-1e30;
    case 6: return (real)denorm;
    case 7: return (real)-denorm;
    case 8: return (real)0.0;
    case 9: return (real)-0.0;
    case 10: return (real)big;
    default: return (real)-big;
    }
}
/* a sane value, or with probability p a special one */
static real mix(double sane, double p) { return chance(p) ? special() : (real)sane; }

static void unit_quaternion(real q[4]) {
    double v[4], n = 0.0;
    int i;
    for (i = 0; i < 4; ++i) { v[i] = between(-1.0, 1.0); n += v[i] * v[i]; }
    n = sqrt(n) + 1e-300;
    for (i = 0; i < 4; ++i) q[i] = (real)(v[i] / n);
}
static void bad_quaternion(real q[4]) {
    int i;
    switch (next_u64() % 5) {
    case 0: for (i = 0; i < 4; ++i) q[i] = (real)0.0; break;
    case 1: for (i = 0; i < 4; ++i) q[i] = (real)(q[i] * 1e10); break;
    case 2: for (i = 0; i < 4; ++i) q[i] = (real)(q[i] * 1e-10); break;
    case 3: for (i = 0; i < 4; ++i) q[i] = (real)(q[i] * 1.05); break;
    default: q[next_u64() % 4] = special(); break;
    }
}

static int finite_all(const real *v, int n) {
    int i;
    for (i = 0; i < n; ++i) if (!isfinite(v[i])) return 0;
    return 1;
}

static void fail(long k, const char *what, int status, const output_t *out) {
    fprintf(stderr, "step %ld: %s (status %d %s); torque %.9g %.9g %.9g\n", k, what, status,
            F(status_name)(status), (double)out->torque[0], (double)out->torque[1],
            (double)out->torque[2]);
    exit(1);
}

int main(int argc, char **argv) {
    long steps = argc > 1 ? atol(argv[1]) : 100000, k;
    long counts[16] = {0};
    params_t p, trial;
    ctx_t c;
    input_t in;
    output_t out;
    real tmax[3], dt_min, dt_max;
    int i, status;
    rng_state = argc > 2 ? (uint64_t)strtoull(argv[2], NULL, 10) | 1u : 88172645463325252ULL;
    F(params_default)(&p);
    if (F(init)(&c, &p) != OK_CODE) { fprintf(stderr, "init refused the defaults\n"); return 1; }
    memcpy(tmax, p.torque_max, sizeof tmax);
    dt_min = p.dt_min;
    dt_max = p.dt_max;
    for (k = 0; k < steps; ++k) {
        memset(&in, 0, sizeof in);
        unit_quaternion(in.q);
        if (chance(0.02)) bad_quaternion(in.q);
        for (i = 0; i < 4; ++i) in.q[i] = mix((double)in.q[i], 0.005);
        if (chance(0.7)) memcpy(in.q_sp, in.q, sizeof in.q_sp); else unit_quaternion(in.q_sp);
        if (chance(0.02)) bad_quaternion(in.q_sp);
        for (i = 0; i < 3; ++i) {
            double w = chance(0.01) ? between(-300.0, 300.0) : between(-5.0, 5.0);
            in.omega[i] = mix(w, 0.005);
        }
        in.dt = (real)between((double)dt_min, (double)dt_max);
        if (chance(0.05)) {
            switch (next_u64() % 8) {
            case 0: in.dt = (real)0.0; break;
            case 1: in.dt = -in.dt; break;
            case 2: in.dt = (real)1e30; break;
            case 3: in.dt = (real)10.0; break;
            default: in.dt = special(); break;
            }
        }
        in.landed = chance(0.03);
#ifdef HAVE_FF_MASK
        in.ff_mask = chance(0.2) ? (int)(next_u64() % 8) : 0;
#endif
#ifdef HAVE_RATE_FF
        for (i = 0; i < 3; ++i) in.rate_ff[i] = mix(between(-3.0, 3.0), 0.01);
#endif
#ifdef HAVE_ACC_FF
        for (i = 0; i < 3; ++i) in.acc_ff[i] = mix(between(-30.0, 30.0), 0.01);
#endif
#ifdef HAVE_USE_APPLIED
        in.use_applied = chance(0.2);
#endif
#ifdef HAVE_TORQUE_APPLIED
        for (i = 0; i < 3; ++i) in.torque_applied[i] = mix(between(-2.0, 2.0), 0.01);
#endif
        if (chance(0.001)) F(reset)(&c);
        if (chance(0.001)) {  /* new parameters: perturbed, sometimes absurd */
            trial = p;
            for (i = 0; i < 3; ++i)
                trial.torque_max[i] = (real)(p.torque_max[i] * between(0.2, 1.5));
            if (chance(0.3)) trial.k1[next_u64() % 3] = special();
            if (chance(0.3)) trial.dt_max = special();
            if (F(set_params)(&c, &trial) == OK_CODE) {
                memcpy(tmax, trial.torque_max, sizeof tmax);
                dt_min = trial.dt_min;
                dt_max = trial.dt_max;
            }
        }
        status = F(step)(&c, &in, &out);
#ifdef SELFTEST_SCALE  /* the harness's own test: a core that overshoots its saturation */
        for (i = 0; i < 3; ++i) out.torque[i] = (real)(out.torque[i] * SELFTEST_SCALE);
#endif
#ifdef SELFTEST_OOB  /* the harness's own test: a heap overflow must be a finding */
        if (k == steps / 2) {
            volatile real *h = (real *)malloc(3 * sizeof(real));
            h[3] = (real)1.0;
            free((void *)h);
        }
#endif
        if (status < 0 || status > 15 || strcmp(F(status_name)(status), "unknown") == 0)
            fail(k, "unknown status", status, &out);
        counts[status]++;
        if (!finite_all(out.torque, 3) || !finite_all(out.torque_norm, 3) ||
            !finite_all(out.torque_cmd, 3) || !finite_all(out.s_hat, 3) ||
            !finite_all(out.d_hat, 3) || !finite_all(out.e, 3) || !finite_all(out.eta, 3) ||
            !finite_all(out.eta_d, 3))
            fail(k, "non-finite output", status, &out);
        if (!finite_all(c.x, (int)(sizeof c.x / sizeof c.x[0])))
            fail(k, "non-finite state", status, &out);
        for (i = 0; i < 3; ++i)  /* within one ulp of torque_max */
            if (fabs((double)out.torque[i]) > (double)NEXTAFTER(tmax[i], (real)INFINITY))
                fail(k, "|torque| > torque_max", status, &out);
    }
    printf("steps %ld", steps);
    for (i = 0; i < 16; ++i)
        if (counts[i]) printf(" %s=%ld", F(status_name)(i), counts[i]);
    printf("\n");
    return 0;
}
"""


def _probe(tmp: Path) -> str | None:
    """Why ASan+UBSan cannot be used here, or None."""
    if shutil.which(CC) is None:
        return f"{CC} not found"
    src = tmp / "probe.c"
    src.write_text("#include <stdlib.h>\nint main(void){ int *p = malloc(4); p[0] = 1;"
                   " free(p); return 0; }\n")
    r = subprocess.run([CC, *SANITIZE, str(src), "-o", str(tmp / "probe")], capture_output=True,
                       text=True)
    if r.returncode != 0:
        return f"{CC} lacks the sanitizer runtime: {r.stderr.strip()[:200]}"
    r = subprocess.run([str(tmp / "probe")], capture_output=True, text=True,
                       env={**os.environ, **SAN_ENV})
    if r.returncode != 0:
        return f"sanitized programs do not run here: {r.stderr.strip()[:200]}"
    return None


@pytest.fixture(scope="module")
def cores(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """{variant: directory of the core} for f32 exact, f64 and f32 fast maths."""
    root = tmp_path_factory.mktemp("fuzz")
    why = _probe(root)
    if why:
        pytest.skip(why)
    design = default_design()
    write_tree(render_c(design), root / "exact")
    write_tree(render_c(design, math="fast"), root / "fast")
    return {"f32": root / "exact" / "c", "f64": root / "exact" / "c",
            "f32-fast": root / "fast" / "c"}


def _optional_inputs(header: str, prefix: str) -> list[str]:
    """-DHAVE_<FIELD> for the optional input fields this header's input struct has."""
    body = header.split("typedef struct {")
    struct = next(b for b in body if f"}} {prefix}_input;" in b).split(f"}} {prefix}_input;")[0]
    return [f"-DHAVE_{f.upper()}" for f in OPTIONAL_INPUTS
            if re.search(rf"\b{f}\b\s*(\[|;)", struct)]


def _build(variant: str, core_dir: Path, out: Path, extra: list[str] | None = None) -> Path:
    precision = variant.split("-")[0]
    prefix = f"ctsm_{precision}"
    header = (core_dir / f"{prefix}.h").read_text()
    driver = out / f"driver_{variant}.c"
    driver.write_text(DRIVER)
    exe = out / f"fuzz_{variant}"
    cmd = [CC, "-std=c99", "-Wall", "-Wextra", *SANITIZE, f'-DCORE_HEADER="{prefix}.h"',
           f"-DPFX={prefix}_", f"-DOK_CODE={prefix.upper()}_OK",
           f"-DSUFFIX={'f' if precision == 'f32' else ''}",
           *_optional_inputs(header, prefix), *(extra or []), "-I", str(core_dir), str(driver),
           str(core_dir / f"{prefix}.c"), "-o", str(exe), "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return exe


def _fuzz(exe: Path, steps: int, seed: int) -> str:
    r = subprocess.run([str(exe), str(steps), str(seed)], capture_output=True, text=True,
                       env={**os.environ, **SAN_ENV}, timeout=3600)
    findings = [m for m in ("runtime error", "AddressSanitizer", "LeakSanitizer")
                if m in r.stderr]
    assert r.returncode == 0 and not findings, r.stderr[-3000:]
    assert r.stdout.startswith(f"steps {steps}"), r.stdout
    return r.stdout


def _statuses(summary: str) -> dict[str, int]:
    return {k.split("_")[-1]: int(v) for k, v in re.findall(r"(\w+)=(\d+)", summary)}


@pytest.mark.parametrize("variant", ["f32", "f64", "f32-fast"])
def test_fuzz_1e5_steps(variant: str, cores: dict[str, Path], tmp_path: Path) -> None:
    exe = _build(variant, cores[variant], tmp_path)
    counts = _statuses(_fuzz(exe, 100_000, seed=1))
    assert counts.get("OK", 0) > 10_000, counts  # the sane path is exercised ...
    assert counts.get("ENONFINITE", 0) > 100, counts  # ... and the failsafes are
    assert len(counts) >= 3, counts


@pytest.mark.parametrize(("flag", "finding"), [
    ("-DSELFTEST_SCALE=10.0", "|torque| > torque_max"),
    ("-DSELFTEST_OOB", "runtime error: store to address"),  # UBSan's object-size check
])
def test_harness_reports_a_finding(flag: str, finding: str, cores: dict[str, Path],
                                   tmp_path: Path) -> None:
    """The checks can fail: an overshooting torque and a heap overflow are both caught."""
    exe = _build("f64", cores["f64"], tmp_path, extra=[flag])
    r = subprocess.run([str(exe), "20000", "3"], capture_output=True, text=True,
                       env={**os.environ, **SAN_ENV}, timeout=600)
    assert r.returncode != 0 and finding in r.stderr, r.stderr[-2000:]
    with pytest.raises(AssertionError):
        _fuzz(exe, 20000, seed=3)


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["f32", "f64", "f32-fast"])
def test_fuzz_1e7_steps(variant: str, cores: dict[str, Path], tmp_path: Path) -> None:
    exe = _build(variant, cores[variant], tmp_path)
    counts = _statuses(_fuzz(exe, 10_000_000, seed=7))
    assert counts.get("OK", 0) > 1_000_000, counts
