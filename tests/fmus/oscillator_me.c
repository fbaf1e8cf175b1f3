/* A native FMI 2.0 test FMU of a damped oscillator, x'' = (u - k x - c x') / m, x(0) = x0,
 * v(0) = 0, with one state event: every zero crossing of x increments `crossings` (a counter
 * changed only in event mode: each event mode entered after initialisation is a crossing, the
 * FMU having no time or step events; counting sign changes would miss the roots that CVODE
 * locates just before the crossing). Its model exchange interface is what FMPy's CVODE integrates;
 * the same library also co-simulates it (fmi2DoStep: RK4 substeps, u held, crossings counted
 * at the substeps), for an FMU with both interfaces.
 * With stop_after > 0 it asks to stop (terminateSimulation) at that many crossings.
 * Value references: 0 x, 1 v, 2 der_x, 3 der_v, 4 k, 5 c, 6 m, 7 u, 8 crossings, 9 x0, 10 stop_after. */
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"
#include "fmi2_unsupported.h"

#define N 11
typedef struct { double v[N]; double time; int sign; int in_event; } Inst;

static void derivatives(Inst *s) {
    s->v[2] = s->v[1];
    s->v[3] = (s->v[7] - s->v[4] * s->v[0] - s->v[5] * s->v[1]) / s->v[6];
}
static int sign_of(double x) { return x > 0 ? 1 : (x < 0 ? -1 : 0); }
static void count_crossing(Inst *s) {
    int now = sign_of(s->v[0]);
    if (now != 0 && now != s->sign) { if (s->sign != 0) s->v[8] += 1; s->sign = now; }
}
static void defaults(Inst *s) {
    memset(s, 0, sizeof *s);
    s->v[4] = 40.0; s->v[5] = 1.0; s->v[6] = 1.0; s->v[9] = 0.1;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Inst *s = calloc(1, sizeof(Inst));
    defaults(s);
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol, fmi2Real t, fmi2Real t0, fmi2Boolean stop, fmi2Real t1) {
    ((Inst *)c)->time = t0; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *s = c;
    s->v[0] = s->v[9]; s->v[1] = 0.0; s->v[8] = 0.0; s->sign = sign_of(s->v[0]);
    derivatives(s);
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Inst *s = c;
    double k = s->v[4], damping = s->v[5], m = s->v[6], x0 = s->v[9], stop_after = s->v[10];
    defaults(s);
    s->v[4] = k; s->v[5] = damping; s->v[6] = m; s->v[9] = x0; s->v[10] = stop_after;
    return fmi2OK;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Inst *s = c;
    derivatives(s);
    for (size_t i = 0; i < n; i++) { if (vr[i] >= N) return fmi2Error; value[i] = s->v[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] < 4 || vr[i] == 8 || vr[i] >= N) return fmi2Error;
        s->v[vr[i]] = value[i];
    }
    return fmi2OK;
}
/* model exchange */
fmi2Status fmi2EnterEventMode(fmi2Component c) { ((Inst *)c)->in_event = 1; return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Inst *s = c;
    if (s->in_event) { s->v[8] += 1; s->in_event = 0; }
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = s->v[10] > 0 && s->v[8] >= s->v[10] ? fmi2True : fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False; info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False; info->nextEventTime = 0.0;
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSet, fmi2Boolean *enter, fmi2Boolean *stop) {
    *enter = fmi2False; *stop = fmi2False; return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { ((Inst *)c)->time = t; return fmi2OK; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    Inst *s = c; s->v[0] = x[0]; s->v[1] = x[1]; return fmi2OK;
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    Inst *s = c; derivatives(s); dx[0] = s->v[2]; dx[1] = s->v[3]; return fmi2OK;
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t ni) { z[0] = ((Inst *)c)->v[0]; return fmi2OK; }
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    Inst *s = c; x[0] = s->v[0]; x[1] = s->v[1]; return fmi2OK;
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) { x[0] = x[1] = 1.0; return fmi2OK; }
/* co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) { return fmi2Error; }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Inst *s = c;
    const int substeps = 20;
    double dt = h / substeps;
    for (int i = 0; i < substeps; i++) {
        double x = s->v[0], v = s->v[1], k1x, k1v, k2x, k2v, k3x, k3v, k4x, k4v;
        derivatives(s); k1x = s->v[2]; k1v = s->v[3];
        s->v[0] = x + 0.5 * dt * k1x; s->v[1] = v + 0.5 * dt * k1v; derivatives(s); k2x = s->v[2]; k2v = s->v[3];
        s->v[0] = x + 0.5 * dt * k2x; s->v[1] = v + 0.5 * dt * k2v; derivatives(s); k3x = s->v[2]; k3v = s->v[3];
        s->v[0] = x + dt * k3x; s->v[1] = v + dt * k3v; derivatives(s); k4x = s->v[2]; k4v = s->v[3];
        s->v[0] = x + dt * (k1x + 2 * k2x + 2 * k3x + k4x) / 6;
        s->v[1] = v + dt * (k1v + 2 * k2v + 2 * k3v + k4v) / 6;
        count_crossing(s);
    }
    s->time = t + h;
    derivatives(s);
    return fmi2OK;
}
