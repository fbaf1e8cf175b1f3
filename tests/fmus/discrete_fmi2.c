/* A native FMI 2.0 co-simulation test FMU with discrete parameters and a state's start value:
 * a ball dropped from height h (a state, initial="exact": its start value is the drop height),
 * falling freely (exact steps). Parameters: n (Integer), doubled (Boolean), mode (Enumeration,
 * items 1, 2, 3). Outputs: y = n * (doubled ? 2 : 1) * mode, so that it shows the values the
 * importer set as the FMU received them, and z = h / n.
 * Value references: Real 0 h, 1 v, 2 y, 3 z; Integer 0 n, 1 mode; Boolean 0 doubled. */
#include <stdlib.h>
#include "fmi2Functions.h"
#define HAS_INTEGERS_AND_BOOLEANS
#include "fmi2_unsupported.h"

#define G 9.81

typedef struct {
    double r[4];  /* h, v, y, z */
    int i[2];     /* n, mode */
    int doubled;
} Inst;

static void start_values(Inst *s) {
    s->r[0] = 10.0; s->r[1] = 0.0; s->r[2] = s->r[3] = 0.0;
    s->i[0] = 2; s->i[1] = 1; s->doubled = 0;
}

static void outputs(Inst *s) {
    s->r[2] = (double)s->i[0] * (s->doubled ? 2.0 : 1.0) * (double)s->i[1];
    s->r[3] = s->r[0] / (double)s->i[0];
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Inst *s = calloc(1, sizeof(Inst));
    start_values(s);
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol, fmi2Real t, fmi2Real t0, fmi2Boolean stop, fmi2Real t1) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *s = c;
    if (s->i[0] < 1 || s->i[1] < 1 || s->i[1] > 3) return fmi2Error;
    outputs(s);
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { start_values(c); return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Inst *s = c;
    for (size_t k = 0; k < n; k++) { if (vr[k] > 3) return fmi2Error; value[k] = s->r[vr[k]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Inst *s = c;
    for (size_t k = 0; k < n; k++) { if (vr[k] > 1) return fmi2Error; s->r[vr[k]] = value[k]; }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    Inst *s = c;
    for (size_t k = 0; k < n; k++) { if (vr[k] > 1) return fmi2Error; value[k] = s->i[vr[k]]; }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    Inst *s = c;
    for (size_t k = 0; k < n; k++) { if (vr[k] > 1) return fmi2Error; s->i[vr[k]] = value[k]; }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    Inst *s = c;
    for (size_t k = 0; k < n; k++) { if (vr[k] != 0) return fmi2Error; value[k] = s->doubled; }
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    Inst *s = c;
    for (size_t k = 0; k < n; k++) { if (vr[k] != 0) return fmi2Error; s->doubled = value[k] != 0; }
    return fmi2OK;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) { return fmi2Error; }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Inst *s = c;
    s->r[0] += s->r[1] * h - 0.5 * G * h * h;
    s->r[1] -= G * h;
    outputs(s);
    return fmi2OK;
}
