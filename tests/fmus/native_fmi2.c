/* A native FMI 2.0 co-simulation test FMU that fails on purpose, by region of p:
 *   p < 0.2   fmi2DoStep returns fmi2Error at t >= 0.05 s (and logs why)
 *   p < 0.4   fmi2DoStep returns fmi2Fatal at t >= 0.05 s
 *   p < 0.6   output y becomes +infinity at t >= 0.05 s
 *   p < 0.8   the process aborts in fmi2DoStep (a crash inside the FMU)
 *   else      y = p * q * t, and area = the integral of the input u over time, computed
 *             exactly for u quadratic across each step from its value and its first and
 *             second derivatives (canInterpolateInputs), so the values the importer sends show;
 *             u_mid = u in the middle of the last step.
 * Instantiated with loggingOn, it logs a debug message every step; its errors it logs always.
 * Compiled with -DALWAYS_LOG it logs every step whatever it is told, as many exported FMUs do:
 * the debug message and a warning that prints its arguments.
 * Compiled with -DFIRST_ORDER_ONLY it refuses second derivatives, as many FMUs do.
 * Value references: 0 p, 1 q, 2 u, 3 y, 4 area, 5 last_du (the last derivative received), 6 u_mid. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"
#include "fmi2_unsupported.h"

typedef struct {
    fmi2CallbackFunctions cb;
    fmi2String name;
    fmi2Boolean logging;
    double v[7];
    double du, ddu;
} Inst;

static void say(Inst *s, fmi2Status status, const char *message) {
    if (s->cb.logger) s->cb.logger(s->cb.componentEnvironment, s->name, status, "logAll", message);
}


fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Inst *s = calloc(1, sizeof(Inst));
    s->cb = *cb;
    s->name = name;
#ifdef ALWAYS_LOG
    s->logging = fmi2True;
#else
    s->logging = logging;
#endif
    s->v[0] = 0.9; s->v[1] = 1.0;
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol, fmi2Real t, fmi2Real t0, fmi2Boolean stop, fmi2Real t1) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Inst *s = c;
    double p = s->v[0], q = s->v[1];
    memset(s->v, 0, sizeof s->v);
    s->v[0] = p; s->v[1] = q; s->du = s->ddu = 0.0;
    return fmi2OK;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] > 6) return fmi2Error; value[i] = s->v[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] > 2) return fmi2Error; s->v[vr[i]] = value[i]; }
    return fmi2OK;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) {
#ifdef FIRST_ORDER_ONLY
        if (vr[i] != 2 || order[i] != 1) { say(s, fmi2Error, "only du/dt of u (order 1)"); return fmi2Error; }
#else
        if (vr[i] != 2 || order[i] < 1 || order[i] > 2) { say(s, fmi2Error, "only u's derivatives 1, 2"); return fmi2Error; }
#endif
        if (order[i] == 1) { s->du = value[i]; s->v[5] = value[i]; } else { s->ddu = value[i]; }
    }
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Inst *s = c;
    double p = s->v[0];
    if (s->logging) say(s, fmi2OK, "fmi2DoStep: a step begins");
#ifdef ALWAYS_LOG
    s->cb.logger(s->cb.componentEnvironment, s->name, fmi2Warning, "logAll", "step %d at t = %g s, p = %s", (int)(t / h + 0.5), t, "set");
#endif
    if (t >= 0.05 - 1e-12) {
        if (p < 0.2) { say(s, fmi2Error, "planted error: p < 0.2"); return fmi2Error; }
        if (p < 0.4) { say(s, fmi2Fatal, "planted fatal: p < 0.4"); return fmi2Fatal; }
        if (p >= 0.6 && p < 0.8) abort();
    }
    s->v[6] = s->v[2] + 0.5 * h * s->du + 0.125 * h * h * s->ddu;
    s->v[4] += s->v[2] * h + 0.5 * s->du * h * h + s->ddu * h * h * h / 6.0;  /* exact for u quadratic */
    s->v[2] += s->du * h + 0.5 * s->ddu * h * h;
    s->du = s->ddu = 0.0;  /* derivatives hold for one step: the importer sends them again */
    s->v[3] = (p >= 0.4 && p < 0.6 && t >= 0.05 - 1e-12) ? INFINITY : p * s->v[1] * (t + h);
    return fmi2OK;
}
