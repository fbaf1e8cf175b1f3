/* A native FMI 2.0 co-simulation test FMU that asks to stop at t = t_stop: the step that would
 * pass it goes to t_stop, returns fmi2Discard, and fmi2GetBooleanStatus(fmi2Terminated) says
 * true, fmi2GetRealStatus(fmi2LastSuccessfulTime) t_stop. Compiled with -DNO_TERMINATED_STATUS
 * it cannot say so (both status functions fail): its discard is then a plain failure.
 * y = t; area = the integral of the input u, held across each step.
 * Value references: 0 t_stop, 1 u, 2 y, 3 area. */
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"
#define FMU_HAS_STATUS
#include "fmi2_unsupported.h"

typedef struct { double v[4]; int terminated; double last; } Inst;

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Inst *s = calloc(1, sizeof(Inst));
    s->v[0] = 0.5;
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol, fmi2Real t, fmi2Real t0, fmi2Boolean stop, fmi2Real t1) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) {
    Inst *s = c;
    double t_stop = s->v[0];
    memset(s, 0, sizeof *s);
    s->v[0] = t_stop;
    return fmi2OK;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    for (size_t i = 0; i < n; i++) { if (vr[i] > 3) return fmi2Error; value[i] = ((Inst *)c)->v[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    for (size_t i = 0; i < n; i++) { if (vr[i] > 1) return fmi2Error; ((Inst *)c)->v[vr[i]] = value[i]; }
    return fmi2OK;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) { return fmi2Error; }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Inst *s = c;
    if (s->terminated) return fmi2Error;  /* stepped on after it asked to stop */
    double end = t + h;
    if (end > s->v[0] + 1e-12) { end = s->v[0]; s->terminated = 1; }
    s->v[3] += s->v[1] * (end - t);
    s->v[2] = end;
    s->last = end;
    return s->terminated ? fmi2Discard : fmi2OK;
}
#ifdef NO_TERMINATED_STATUS
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { return fmi2Error; }
#else
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k != fmi2LastSuccessfulTime) return fmi2Error;
    *v = ((Inst *)c)->last;
    return fmi2OK;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    if (k != fmi2Terminated) return fmi2Error;
    *v = ((Inst *)c)->terminated ? fmi2True : fmi2False;
    return fmi2OK;
}
#endif
