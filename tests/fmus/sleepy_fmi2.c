/* A native FMI 2.0 co-simulation FMU whose simulations take wall time but almost no CPU: a
 * stand-in for a cluster's costly FMUs (benchmarks/bench_cluster.py, tests/test_cluster_batches.py).
 *
 * Each design sleeps for its own duration in all, spread over its doSteps in proportion to the
 * step's length: duration = median_s * exp(sigma * z), z a standard normal drawn from a hash of
 * the design's parameters p and q (their bits), so the same design always takes the same time and
 * the durations of many designs are lognormal (sigma = ln 2: a 2x spread). median_s = 0 makes the
 * FMU cost nothing (it returns at once). Compiled with -DMEDIAN_S=... for another default median.
 *
 * Outputs, constant over the simulation: f1 = p and f2 = g (1 - sqrt(p / g)) with g = 1 + 9 q
 * (ZDT1 in two variables: a convex front at q = 0), and duration_s, the design's own duration.
 * p = 0.5 with q > 0.99 never returns from its first doStep (a hanging design, for timeouts).
 * Value references: 0 p, 1 q, 2 median_s, 3 sigma, 4 f1, 5 f2, 6 duration_s. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "fmi2Functions.h"
#include "fmi2_unsupported.h"

#ifndef MEDIAN_S
#define MEDIAN_S 0.05
#endif

enum { P, Q, MEDIAN, SIGMA, F1, F2, DURATION, N_VARS };
typedef struct { double v[N_VARS]; double start, stop; } Inst;

static uint64_t splitmix64(uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
}

/* a standard normal from the design's parameters (Box-Muller over two hashed uniforms) */
static double normal_of(double p, double q) {
    uint64_t a, b;
    memcpy(&a, &p, sizeof a);
    memcpy(&b, &q, sizeof b);
    uint64_t h1 = splitmix64(a ^ splitmix64(b)), h2 = splitmix64(h1);
    double u1 = ((h1 >> 11) + 0.5) / 9007199254740992.0, u2 = (h2 >> 11) / 9007199254740992.0;
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

static void sleep_s(double seconds) {
    if (seconds <= 0) return;
    struct timespec ts = {(time_t)seconds, (long)((seconds - floor(seconds)) * 1e9)};
    while (nanosleep(&ts, &ts) != 0) {}  /* interrupted by a signal: sleep the rest */
}

static void defaults(Inst *s) {
    memset(s, 0, sizeof *s);
    s->v[P] = 0.5; s->v[Q] = 0.5; s->v[MEDIAN] = MEDIAN_S; s->v[SIGMA] = 0.6931471805599453;
    s->stop = 1.0;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Inst *s = malloc(sizeof(Inst));
    defaults(s);
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol, fmi2Real t, fmi2Real t0, fmi2Boolean stop,
                               fmi2Real t1) {
    Inst *s = c;
    s->start = t0;
    if (stop) s->stop = t1;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *s = c;
    double p = s->v[P], q = s->v[Q], g = 1.0 + 9.0 * q;
    s->v[F1] = p;
    s->v[F2] = g * (1.0 - sqrt(fmax(p, 0.0) / g));
    s->v[DURATION] = s->v[MEDIAN] * exp(s->v[SIGMA] * normal_of(p, q));
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { defaults(c); return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    for (size_t i = 0; i < n; i++) { if (vr[i] >= N_VARS) return fmi2Error; value[i] = ((Inst *)c)->v[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    for (size_t i = 0; i < n; i++) { if (vr[i] > SIGMA) return fmi2Error; ((Inst *)c)->v[vr[i]] = value[i]; }
    return fmi2OK;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) { return fmi2Error; }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Inst *s = c;
    if (s->v[P] == 0.5 && s->v[Q] > 0.99)
        for (;;) sleep_s(3600.0);  /* the hanging design */
    double span = s->stop - s->start;
    sleep_s(span > 0 ? s->v[DURATION] * h / span : 0.0);
    return fmi2OK;
}
