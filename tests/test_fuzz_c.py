"""The generated C cores fuzzed under AddressSanitizer and UndefinedBehaviorSanitizer.

A small C driver (below) alternates two kinds of segments, a few hundred to a few thousand
steps each, from a seeded PRNG:

* chaos: the controller stepped with NaN, +-Inf, 1e30, denormals, zero, negative and huge dt,
  bad quaternions (zero, unnormalised, NaN), implausible rates, landed flags, the optional
  feed-forward and applied-torque inputs when the header has them, resets and parameter
  changes (sometimes absurd), mixed with sane but unrelated inputs;
* flight: a vehicle whose attitude integrates its body rates (a random walk), so attitude and
  gyro agree, with a set-point near it, the optional inputs sane (ff_mask with rate_ff and
  acc_ff, use_applied with torque_applied, landed stretches), ``set_params`` during it (the
  torque limit lowered down to 1/100, gains and the filter changed; now and then an invalid
  set that must be refused and leave the old one in force), and bursts of a wrong but plausible
  gyro (a bias or a sign error on one axis) that the sensor-consistency check must report.

After every step it asserts a known status, finite outputs and state, and |torque| <= the
torque_max in force within one ulp (in flight right after a lowered limit too: on the variant
core the output low-pass then holds more than the new limit); any sanitizer finding aborts the
run (``-fno-sanitize-recover=all``).  It prints the status counts and how many parameter sets
were accepted and refused in flight, and how often a lowered limit was below the low-pass state.

The cores: the built-in design in f32, f64 and f32 fast maths, and a variant with every
design-time option on (output low-pass, the motor model, a D term, a linear zone) in f32.
10^5 steps per core in the default suite, 10^7 under ``-m slow``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import with_section

from designer.codegen.c_core import render_c
from designer.codegen.output import write_tree
from designer.design import default_design

CC = os.environ.get("CC", "gcc")
SANITIZE = ["-fsanitize=address,undefined,float-cast-overflow", "-fno-sanitize-recover=all",
            "-g", "-O1", "-fno-omit-frame-pointer"]
SAN_ENV = {"ASAN_OPTIONS": "abort_on_error=0:detect_leaks=1:strict_string_checks=1",
           "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
OPTIONAL_INPUTS = ("rate_ff", "acc_ff", "torque_applied", "ff_mask", "use_applied")
# every design-time option on: output low-pass, motor model, D term, linear zone
VARIANT = with_section(with_section(
    default_design(), "controller", torque_cutoff=(20.0, 10.0, 2.0), rate_d=(0.3, 0.0, 0.2),
    linear_zone=(0.02, 0.2)), "observer", torque_input="motors")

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
#define M(name) CAT(MPFX, name)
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

/* A flight: the attitude integrates the body rates (attitude and gyro agree). */
typedef struct {
    double q[4], w[3], sp[3];
    long burst;         /* samples of wrong gyro left */
    int burst_axis;
    double burst_bias;  /* 0: a sign error on burst_axis */
    long landed;        /* landed samples left */
} flight_t;

static void flight_start(flight_t *f) {
    int i;
    double n = 0.0;
    memset(f, 0, sizeof *f);
    for (i = 0; i < 4; ++i) { f->q[i] = between(-1.0, 1.0); n += f->q[i] * f->q[i]; }
    n = sqrt(n) + 1e-300;
    for (i = 0; i < 4; ++i) f->q[i] /= n;
    for (i = 0; i < 3; ++i) { f->w[i] = between(-1.0, 1.0); f->sp[i] = between(-0.5, 0.5); }
}

/* q <- q exp(w dt / 2) (body rates), renormalised */
static void flight_advance(flight_t *f, double dt) {
    double v[3], a = 0.0, s, d[4], r[4], n = 0.0;
    int i;
    for (i = 0; i < 3; ++i) {
        f->w[i] += between(-0.05, 0.05);  /* a random walk, |w| <= 4 rad/s */
        if (f->w[i] > 4.0) f->w[i] = 4.0;
        if (f->w[i] < -4.0) f->w[i] = -4.0;
        v[i] = 0.5 * f->w[i] * dt;
        a += v[i] * v[i];
    }
    a = sqrt(a);
    s = a > 0.0 ? sin(a) / a : 1.0;
    d[0] = cos(a); d[1] = s * v[0]; d[2] = s * v[1]; d[3] = s * v[2];
    r[0] = f->q[0] * d[0] - f->q[1] * d[1] - f->q[2] * d[2] - f->q[3] * d[3];
    r[1] = f->q[0] * d[1] + f->q[1] * d[0] + f->q[2] * d[3] - f->q[3] * d[2];
    r[2] = f->q[0] * d[2] - f->q[1] * d[3] + f->q[2] * d[0] + f->q[3] * d[1];
    r[3] = f->q[0] * d[3] + f->q[1] * d[2] - f->q[2] * d[1] + f->q[3] * d[0];
    for (i = 0; i < 4; ++i) n += r[i] * r[i];
    n = sqrt(n);
    for (i = 0; i < 4; ++i) f->q[i] = r[i] / n;
}

/* the set-point: ZYX angles sp as a quaternion */
static void euler_quaternion(const double e[3], real q[4]) {
    double cr = cos(e[0] / 2), sr = sin(e[0] / 2), cp = cos(e[1] / 2), sp = sin(e[1] / 2);
    double cy = cos(e[2] / 2), sy = sin(e[2] / 2);
    q[0] = (real)(cr * cp * cy + sr * sp * sy);
    q[1] = (real)(sr * cp * cy - cr * sp * sy);
    q[2] = (real)(cr * sp * cy + sr * cp * sy);
    q[3] = (real)(cr * cp * sy - sr * sp * cy);
}

static void chaos_input(input_t *in, real dt_min, real dt_max) {
    int i;
    unit_quaternion(in->q);
    if (chance(0.02)) bad_quaternion(in->q);
    for (i = 0; i < 4; ++i) in->q[i] = mix((double)in->q[i], 0.005);
    if (chance(0.7)) memcpy(in->q_sp, in->q, sizeof in->q_sp); else unit_quaternion(in->q_sp);
    if (chance(0.02)) bad_quaternion(in->q_sp);
    for (i = 0; i < 3; ++i) {
        double w = chance(0.01) ? between(-300.0, 300.0) : between(-5.0, 5.0);
        in->omega[i] = mix(w, 0.005);
    }
    in->dt = (real)between((double)dt_min, (double)dt_max);
    if (chance(0.05)) {
        switch (next_u64() % 8) {
        case 0: in->dt = (real)0.0; break;
        case 1: in->dt = -in->dt; break;
        case 2: in->dt = (real)1e30; break;
        case 3: in->dt = (real)10.0; break;
        default: in->dt = special(); break;
        }
    }
    in->landed = chance(0.03);
#ifdef HAVE_FF_MASK
    in->ff_mask = chance(0.2) ? (int)(next_u64() % 8) : 0;
#endif
#ifdef HAVE_RATE_FF
    for (i = 0; i < 3; ++i) in->rate_ff[i] = mix(between(-3.0, 3.0), 0.01);
#endif
#ifdef HAVE_ACC_FF
    for (i = 0; i < 3; ++i) in->acc_ff[i] = mix(between(-30.0, 30.0), 0.01);
#endif
#ifdef HAVE_USE_APPLIED
    in->use_applied = chance(0.2);
#endif
#ifdef HAVE_TORQUE_APPLIED
    for (i = 0; i < 3; ++i) in->torque_applied[i] = mix(between(-2.0, 2.0), 0.01);
#endif
}

/* a flight sample: consistent attitude and gyro (but for a wrong-gyro burst), sane optional
 * inputs, the previous torque as the applied one */
static void flight_input(flight_t *f, input_t *in, real dt_nominal, const real last[3]) {
    int i;
    double dt = (double)dt_nominal * between(0.9, 1.1);
    flight_advance(f, dt);
    for (i = 0; i < 4; ++i) in->q[i] = (real)f->q[i];
    for (i = 0; i < 3; ++i) {
        f->sp[i] += between(-0.002, 0.002);
        in->omega[i] = (real)f->w[i];
    }
    euler_quaternion(f->sp, in->q_sp);
    in->dt = (real)dt;
    if (f->burst == 0 && chance(0.0004)) {  /* a wrong but plausible gyro for 0.1-1 s */
        f->burst = (long)between(40.0, 400.0);
        f->burst_axis = (int)(next_u64() % 3);
        f->burst_bias = chance(0.5) ? between(-5.0, 5.0) : 0.0;
    }
    if (f->burst > 0) {
        f->burst--;
        if (f->burst_bias != 0.0) in->omega[f->burst_axis] += (real)f->burst_bias;
        else in->omega[f->burst_axis] = -in->omega[f->burst_axis];
    }
    if (f->landed == 0 && chance(0.0005)) f->landed = (long)between(5.0, 200.0);
    if (f->landed > 0) { f->landed--; in->landed = 1; }
#ifdef HAVE_FF_MASK
    in->ff_mask = chance(0.3) ? (int)(next_u64() % 8) : 0;
#endif
#ifdef HAVE_RATE_FF
    for (i = 0; i < 3; ++i) in->rate_ff[i] = (real)between(-1.0, 1.0);
#endif
#ifdef HAVE_ACC_FF
    for (i = 0; i < 3; ++i) in->acc_ff[i] = (real)between(-5.0, 5.0);
#endif
#ifdef HAVE_USE_APPLIED
    in->use_applied = chance(0.5);
#endif
#ifdef HAVE_TORQUE_APPLIED
    for (i = 0; i < 3; ++i) in->torque_applied[i] = last[i] * (real)between(0.8, 1.0);
#else
    (void)last;
#endif
}

int main(int argc, char **argv) {
    long steps = argc > 1 ? atol(argv[1]) : 100000, k, left = 0;
    long counts[16] = {0}, accepted = 0, refused = 0, below_state = 0;
    params_t p, cur, trial;
    ctx_t c;
    input_t in;
    output_t out;
    flight_t fl;
    real tmax[3], last[3] = {0, 0, 0};
    int i, status, flying = 0;
    rng_state = argc > 2 ? (uint64_t)strtoull(argv[2], NULL, 10) | 1u : 88172645463325252ULL;
    F(params_default)(&p);
    if (F(init)(&c, &p) != OK_CODE) { fprintf(stderr, "init refused the defaults\n"); return 1; }
    cur = p;
    memcpy(tmax, p.torque_max, sizeof tmax);
    for (k = 0; k < steps; ++k) {
        if (left-- <= 0) {  /* a new segment */
            flying = chance(0.6);
            left = (long)between(300.0, 3000.0);
            if (flying) flight_start(&fl);
        }
        memset(&in, 0, sizeof in);
        if (flying) {
            flight_input(&fl, &in, p.dt_min > (real)0.0025 ? p.dt_min : (real)0.0025, last);
            if (chance(0.003)) {  /* set_params in flight */
                trial = cur;
                for (i = 0; i < 3; ++i) {
                    double m = chance(0.5) ? between(0.01, 1.0) : between(0.5, 1.5);
                    trial.torque_max[i] = (real)(p.torque_max[i] * m);
                    if (chance(0.2)) trial.k1[i] = (real)(p.k1[i] * between(0.5, 2.0));
                }
                if (chance(0.1)) trial.sp_omega = (real)(p.sp_omega * between(0.5, 2.0));
                if (chance(0.1)) trial.torque_max[next_u64() % 3] = chance(0.5) ? special()
                                                                 : (real)-1.0;
                if (F(set_params)(&c, &trial) == OK_CODE) {
                    accepted++;
                    for (i = 0; i < 3; ++i)
                        if (fabs((double)c.x[M(X_TORQUE_F) + i]) > (double)trial.torque_max[i])
                            below_state++;
                    cur = trial;
                    memcpy(tmax, trial.torque_max, sizeof tmax);
                } else {
                    refused++;
                }
            }
        } else {
            chaos_input(&in, cur.dt_min, cur.dt_max);
            if (chance(0.001)) F(reset)(&c);
            if (chance(0.001)) {  /* new parameters: perturbed, sometimes absurd */
                trial = p;
                for (i = 0; i < 3; ++i)
                    trial.torque_max[i] = (real)(p.torque_max[i] * between(0.2, 1.5));
                if (chance(0.3)) trial.k1[next_u64() % 3] = special();
                if (chance(0.3)) trial.dt_max = special();
                if (F(set_params)(&c, &trial) == OK_CODE) {
                    cur = trial;
                    memcpy(tmax, trial.torque_max, sizeof tmax);
                }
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
        for (i = 0; i < 3; ++i)  /* within one ulp of the torque_max in force */
            if (fabs((double)out.torque[i]) > (double)NEXTAFTER(tmax[i], (real)INFINITY))
                fail(k, "|torque| > torque_max", status, &out);
        memcpy(last, out.torque, sizeof last);
    }
    printf("steps %ld", steps);
    for (i = 0; i < 16; ++i)
        if (counts[i]) printf(" %s=%ld", F(status_name)(i), counts[i]);
    printf("\nset_params in flight: accepted %ld refused %ld below_state %ld\n", accepted,
           refused, below_state);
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
    write_tree(render_c(VARIANT), root / "variant")
    return {"f32": root / "exact" / "c", "f64": root / "exact" / "c",
            "f32-fast": root / "fast" / "c", "f32-variant": root / "variant" / "c"}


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
           f"-DMPFX={prefix.upper()}_", f"-DSUFFIX={'f' if precision == 'f32' else ''}",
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
    line = summary.splitlines()[0]
    return {k.split("_")[-1]: int(v) for k, v in re.findall(r"(\w+)=(\d+)", line)}


def _in_flight(summary: str) -> dict[str, int]:
    line = summary.splitlines()[1]
    return {k: int(v) for k, v in re.findall(r"(\w+) (\d+)", line.split(":", 1)[1])}


VARIANTS = ["f32", "f64", "f32-fast", "f32-variant"]


@pytest.mark.parametrize("variant", VARIANTS)
def test_fuzz_1e5_steps(variant: str, cores: dict[str, Path], tmp_path: Path) -> None:
    exe = _build(variant, cores[variant], tmp_path)
    summary = _fuzz(exe, 100_000, seed=1)
    print(f"\n{variant}: {summary}")
    counts, flight = _statuses(summary), _in_flight(summary)
    assert counts.get("OK", 0) > 10_000, counts  # the sane path is exercised ...
    assert counts.get("ENONFINITE", 0) > 100, counts  # ... and the failsafes are
    assert counts.get("EINCONSISTENT", 0) > 10, counts  # the wrong-gyro bursts reported
    assert len(counts) >= 4, counts
    assert flight["accepted"] > 20 and flight["refused"] > 2, flight  # set_params in flight
    if variant == "f32-variant":  # a limit lowered below what the low-pass held, not exceeded
        assert flight["below_state"] > 5, flight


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
@pytest.mark.parametrize("variant", VARIANTS)
def test_fuzz_1e7_steps(variant: str, cores: dict[str, Path], tmp_path: Path) -> None:
    exe = _build(variant, cores[variant], tmp_path)
    counts = _statuses(_fuzz(exe, 10_000_000, seed=7))
    assert counts.get("OK", 0) > 1_000_000, counts
