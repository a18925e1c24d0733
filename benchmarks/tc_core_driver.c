/* The implicit TC's f32 core alone, ns per tc_f32_step (docs/results/throughput.md, "Where the
 * implicit TC's time goes"): 64 flights x 2000 steps of a decoupled closed loop (angle' = rate,
 * rate' = torque / J) from about +-20 deg on each axis at omega = (1.1, 0.9, 0.9) rad/s; each
 * 20-step chunk timed as the fastest of 25 replays of the same flights, so a shared machine's
 * preemption drops out.  Build and run against a generated core:
 *
 *   designer generate --law tc -o out
 *   gcc -O2 -std=c99 -D_POSIX_C_SOURCE=199309L -Iout/c benchmarks/tc_core_driver.c \
 *       out/c/tc_f32.c -lm -o tc_driver && ./tc_driver
 *
 * (for tc_explicit, replace tc_f32 by tc_explicit_f32 in this file). */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "tc_f32.h"

#define NF 64     /* flights */
#define NS 2000   /* steps of each, at 1 kHz */
#define CHUNK 20  /* steps timed together */
#define REPLAYS 25

/* ZYX Euler angles (rad) -> quaternion w, x, y, z */
static void q_of(const float e[3], float q[4])
{
    float cr = cosf(e[0] / 2), sr = sinf(e[0] / 2), cp = cosf(e[1] / 2), sp = sinf(e[1] / 2);
    float cy = cosf(e[2] / 2), sy = sinf(e[2] / 2);
    q[0] = cr * cp * cy + sr * sp * sy;
    q[1] = sr * cp * cy - cr * sp * sy;
    q[2] = cr * sp * cy + sr * cp * sy;
    q[3] = cr * cp * sy - sr * sp * cy;
}

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(void)
{
    static tc_f32_ctx c[NF];
    static tc_f32_input in[NF];
    static float eta[NF][3], rate[NF][3];
    static double best[NS / CHUNK];
    tc_f32_output out;
    tc_f32_params p;
    double check = 0.0, total = 0.0;
    tc_f32_params_default(&p);
    for (int a = 0; a < 3; a++) {
        p.omega[a] = a == 0 ? 1.1f : 0.9f;
    }
    for (int k = 0; k < NS / CHUNK; k++) {
        best[k] = 1e9;
    }
    for (int rep = 0; rep < REPLAYS; rep++) {
        double t0;
        for (int i = 0; i < NF; i++) {
            tc_f32_init(&c[i], &p);
            memset(&in[i], 0, sizeof in[i]);
            in[i].q_sp[0] = 1.0f;
            in[i].dt = 0.001f;
            for (int a = 0; a < 3; a++) {
                eta[i][a] = (a == 1 ? -0.35f : 0.35f) * (1.0f + 0.01f * (float)i);
                rate[i][a] = 0.1f * (float)a - 0.05f * (float)i / NF;
            }
        }
        t0 = now();
        for (int s = 0; s < NS; s++) {
            if (s > 0 && s % CHUNK == 0) {
                double t1 = now();
                if (t1 - t0 < best[s / CHUNK - 1]) {
                    best[s / CHUNK - 1] = t1 - t0;
                }
                t0 = t1;
            }
            for (int i = 0; i < NF; i++) {
                q_of(eta[i], in[i].q);
                for (int a = 0; a < 3; a++) {
                    in[i].omega[a] = rate[i][a];
                }
                tc_f32_step(&c[i], &in[i], &out);
                for (int a = 0; a < 3; a++) {
                    rate[i][a] += 0.001f * out.torque[a] / p.J[a];
                    eta[i][a] += 0.001f * rate[i][a];
                }
                check += (double)out.torque[0];
            }
        }
        if (now() - t0 < best[NS / CHUNK - 1]) {
            best[NS / CHUNK - 1] = now() - t0;
        }
    }
    for (int k = 0; k < NS / CHUNK; k++) {
        total += best[k];
    }
    printf("%.1f ns per step (with the driver's quaternion); check %.6g, final angles %.3g %.3g\n",
           total / (NF * NS) * 1e9, check, (double)eta[0][0], (double)eta[0][1]);
    return 0;
}
