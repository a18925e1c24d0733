"""P_step writes its outputs straight into ``*out`` when ``out`` overlaps neither the context
nor the input, and through a local buffer copied at the end when it does (the API lets ``out``
overlap them): both give the same outputs, bit for bit, as a separate ``out``.

A host driver runs the float32 and float64 cores (exact and fast maths) over a short flight
with three contexts fed the same samples: ``out`` separate; ``out`` at the address of the
input (a union of the two, the input written before each call); ``out`` over the start of a
context (a union with a copy of the first context taken just before the call).  Cheap: one
compile per core, 200 steps.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from designer.codegen.c_core import render_c
from designer.design import default_design

CC = shutil.which("cc") or shutil.which("gcc")

DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "ctsm_@P@.h"

typedef ctsm_@P@_real real;

static void sample(ctsm_@P@_input *in, int k)
{
    const real t = (real)k * (real)0.0025;
    const real a = (real)0.3 * (real)sin(3.0 * (double)t);
    memset(in, 0, sizeof *in);
    in->q[0] = (real)cos(0.5 * (double)a);
    in->q[1] = (real)sin(0.5 * (double)a);
    in->q_sp[0] = (real)1.0;
    in->omega[0] = (real)0.9 * (real)cos(3.0 * (double)t);
    in->omega[2] = (real)0.05;
    in->dt = (real)0.0025;
    in->ff_mask = (k / 50) % 2 ? 4 : 0;
    in->rate_ff[2] = (real)0.1;
    in->use_applied = k > 100;
    in->torque_applied[0] = (real)0.01;
    in->landed = k < 3;
}

int main(void)
{
    ctsm_@P@_params p;
    ctsm_@P@_ctx c1, c2;
    ctsm_@P@_input in;
    ctsm_@P@_output o1;
    union { ctsm_@P@_input in; ctsm_@P@_output out; } ui;
    union { ctsm_@P@_ctx c; ctsm_@P@_output out; } uc;
    int k, s1, s2, s3, bad = 0;
    ctsm_@P@_params_default(&p);
    if (ctsm_@P@_init(&c1, &p) != 0 || ctsm_@P@_init(&c2, &p) != 0) {
        return 2;
    }
    for (k = 0; k < 200; ++k) {
        sample(&in, k);
        memcpy(&uc.c, &c1, sizeof c1); /* the first context, overlapped by out */
        s1 = ctsm_@P@_step(&c1, &in, &o1);
        memcpy(&ui.in, &in, sizeof in);
        s2 = ctsm_@P@_step(&c2, &ui.in, &ui.out);
        s3 = ctsm_@P@_step(&uc.c, &in, &uc.out);
        bad |= (s1 != s2) | (s1 != s3) | (memcmp(&o1, &ui.out, sizeof o1) != 0)
            | (memcmp(&o1, &uc.out, sizeof o1) != 0) | (memcmp(&c1, &c2, sizeof c1) != 0);
    }
    printf("%s %d\n", bad ? "DIFFER" : "SAME", s1);
    return bad;
}
"""


@pytest.mark.skipif(CC is None, reason="no host C compiler")
@pytest.mark.parametrize("math", ["exact", "fast"])
@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_out_overlapping_the_input_or_the_context_gives_the_same_outputs(
        tmp_path: Path, math: str, precision: str) -> None:
    files = render_c(default_design(), math=math)
    for rel, text in files.items():
        (tmp_path / Path(rel).name).write_text(text)
    (tmp_path / "driver.c").write_text(DRIVER.replace("@P@", precision))
    exe = tmp_path / "driver"
    subprocess.run([CC, "-O2", "-std=c99", "-I", str(tmp_path), str(tmp_path / "driver.c"),
                    str(tmp_path / f"ctsm_{precision}.c"), "-lm", "-o", str(exe)],
                   check=True, capture_output=True, timeout=120)
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and run.stdout.startswith("SAME"), run.stdout + run.stderr
