/* A hand-written native half car (FMI 2.0 co-simulation, canInterpolateInputs): SPEC section 1's
 * nonlinear equations, classic RK4 with 20 sub-steps per communication step, the road across a
 * step from its height and its first and second input derivatives. For the tests and benchmarks/bench_native.py.
 * Instantiated with loggingOn, it is chatty, as many exported FMUs are: one debug message per FMI call
 * (compiled with -DALWAYS_LOG, whatever it is told, as many exported FMUs do).
 * Value references: 0..11 M I mf mr a b kf1 kr1 bf br kf2 kr2, 12 z01, 13 z02,
 * 14 acc_front, 15 acc_rear, 16 defl_front, 17 defl_rear. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"
#include "fmi2_unsupported.h"

#define NP 12
static const double START[NP] = {580, 910, 40, 30, 1.25, 1.45, 10000, 10000, 1000, 1000, 100000, 100000};
typedef struct { double p[NP], x[8], u[2], du[2], ddu[2], y[4]; } State;
typedef struct { State s; fmi2CallbackFunctions cb; fmi2String name; fmi2Boolean logging; } Car;
#define DEBUG(car, ...) do { if ((car)->logging && (car)->cb.logger) \
    (car)->cb.logger((car)->cb.componentEnvironment, (car)->name, fmi2OK, "logCalls", __VA_ARGS__); } while (0)

static void rhs(const double *p, const double *x, const double *z, double *dx, double *acc) {
    double M = p[0], I = p[1], mf = p[2], mr = p[3], a = p[4], b = p[5];
    double s = sin(x[1]), c = cos(x[1]);
    double ff = p[6] * (x[2] - x[0] - a * s) + p[8] * (x[6] - x[4] - a * x[5] * c);
    double fr = p[7] * (x[3] - x[0] + b * s) + p[9] * (x[7] - x[4] + b * x[5] * c);
    dx[0] = x[4]; dx[1] = x[5]; dx[2] = x[6]; dx[3] = x[7];
    dx[4] = (ff + fr) / M;
    dx[5] = (ff * a - fr * b) * c / I;
    dx[6] = (-p[10] * (x[2] - z[0]) - ff) / mf;
    dx[7] = (-p[11] * (x[3] - z[1]) - fr) / mr;
    if (acc) { acc[0] = dx[4] + a * dx[5]; acc[1] = dx[4] - b * dx[5]; }
}
static void road(const Car *car, double s, double *z) {
    for (int i = 0; i < 2; i++) z[i] = car->s.u[i] + s * car->s.du[i] + 0.5 * s * s * car->s.ddu[i];
}
static void outputs(Car *car, double s) {
    double z[2], dx[8], acc[2];
    road(car, s, z);
    rhs(car->s.p, car->s.x, z, dx, acc);
    double a = car->s.p[4], b = car->s.p[5], sn = sin(car->s.x[1]);
    car->s.y[0] = acc[0]; car->s.y[1] = acc[1];
    car->s.y[2] = car->s.x[2] - car->s.x[0] - a * sn; car->s.y[3] = car->s.x[3] - car->s.x[0] + b * sn;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Car *car = calloc(1, sizeof(Car));
    memcpy(car->s.p, START, sizeof START);
    car->cb = *cb; car->name = name; car->logging = logging;
#ifdef ALWAYS_LOG
    car->logging = fmi2True;
#endif
    return car;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol, fmi2Real t, fmi2Real t0, fmi2Boolean stop, fmi2Real t1) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { outputs(c, 0.0); return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Car *car = c;
    memset(&car->s, 0, sizeof car->s);
    memcpy(car->s.p, START, sizeof START);
    return fmi2OK;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Car *car = c;
    DEBUG(car, "fmi2GetReal(nvr = %d)", (int)n);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] < NP) value[i] = car->s.p[vr[i]];
        else if (vr[i] < 14) value[i] = car->s.u[vr[i] - 12];
        else if (vr[i] < 18) value[i] = car->s.y[vr[i] - 14];
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Car *car = c;
    DEBUG(car, "fmi2SetReal(nvr = %d)", (int)n);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] < NP) car->s.p[vr[i]] = value[i];
        else if (vr[i] < 14) car->s.u[vr[i] - 12] = value[i];
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    Car *car = c;
    DEBUG(car, "fmi2SetRealInputDerivatives(nvr = %d)", (int)n);
    for (size_t i = 0; i < n; i++) {
        if (vr[i] < 12 || vr[i] > 13 || order[i] < 1 || order[i] > 2) return fmi2Error;
        if (order[i] == 1) car->s.du[vr[i] - 12] = value[i]; else car->s.ddu[vr[i] - 12] = value[i];
    }
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Car *car = c;
    DEBUG(car, "fmi2DoStep(t = %g, h = %g)", t, h);
    const int n = 20;
    double dt = h / n, k1[8], k2[8], k3[8], k4[8], xt[8], z[2];
    for (int j = 0; j < n; j++) {
        double s = j * dt;
        road(car, s, z); rhs(car->s.p, car->s.x, z, k1, NULL);
        for (int i = 0; i < 8; i++) xt[i] = car->s.x[i] + 0.5 * dt * k1[i];
        road(car, s + 0.5 * dt, z); rhs(car->s.p, xt, z, k2, NULL);
        for (int i = 0; i < 8; i++) xt[i] = car->s.x[i] + 0.5 * dt * k2[i];
        rhs(car->s.p, xt, z, k3, NULL);
        for (int i = 0; i < 8; i++) xt[i] = car->s.x[i] + dt * k3[i];
        road(car, s + dt, z); rhs(car->s.p, xt, z, k4, NULL);
        for (int i = 0; i < 8; i++) car->s.x[i] += dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
    for (int i = 0; i < 2; i++) { car->s.u[i] += h * car->s.du[i] + 0.5 * h * h * car->s.ddu[i]; car->s.du[i] = car->s.ddu[i] = 0; }
    outputs(car, 0.0);
    return fmi2OK;
}
