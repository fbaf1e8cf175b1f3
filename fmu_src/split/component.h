/* What the split half car's C components share: the whole FMI 2.0 co-simulation interface around a
 * small model that the including file defines. Build them with fmu_src/split/build.py, which
 * writes the model descriptions and passes the start values (-DSTART_VALUES=...), so that the
 * XML and the binary cannot disagree (with the declared numbers of variables, which are checked).
 *
 * Value references: parameters 0..NP-1, inputs NP..NP+NU-1, outputs NP+NU..NP+NU+NY-1.
 * Before including this file, the model defines:
 *   NP, NU, NX, NY                     numbers of parameters, inputs, states, outputs
 *   STATE_NAMES                        {"z", ...}: for the message when a state is no longer finite
 *   static int check(const double *p, char *why, size_t n)
 *                                      0 if the parameters are usable, else 1 with the reason in why
 *   static void rhs(const double *p, const double *u, const double *x, double *dx)
 *   static void outputs(const double *p, const double *u, const double *x, double *y)
 *
 * Inside a step the inputs follow u(t_k + s) = u + s du + s^2/2 ddu (fmi2SetRealInputDerivatives,
 * orders 1 and 2); the states are integrated with classic RK4 in sub-steps of at most MAX_SUBSTEP_S.
 * After the step the inputs hold their extrapolated values and the derivatives are zero again,
 * so a master that sets only values gets inputs held constant across each step. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#if !defined(START_VALUES) || !defined(DECLARED_NP) || !defined(DECLARED_NU) || !defined(DECLARED_NY)
#error "build with fmu_src/split/build.py: it passes the start values and the declared variable counts"
#endif
_Static_assert(NP == DECLARED_NP && NU == DECLARED_NU && NY == DECLARED_NY,
               "the model description declares other numbers of parameters, inputs or outputs");
#define NV (NP + NU)                /* the variables that can be set */
#define NX_ALLOC (NX > 0 ? NX : 1)  /* a model without states still needs a valid array */
#define MAX_SUBSTEP_S 1e-4

static const double START[NV] = {START_VALUES};
_Static_assert(sizeof((double[]){START_VALUES}) == sizeof START, "one start value per parameter and input");
typedef enum { INSTANTIATED, INITIALISING, STEPPING, TERMINATED } Mode;
typedef struct {
    double v[NV], du[NU], ddu[NU], x[NX_ALLOC], time;
    Mode mode;
    fmi2CallbackFunctions cb;
    char *name;
} Instance;

static void fail(Instance *in, const char *format, ...) {
    char message[512];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    for (char *c = message; *c; c++) if (*c == '%') *c = ' ';  /* the logger takes it as a format */
    if (in->cb.logger) in->cb.logger(in->cb.componentEnvironment, in->name, fmi2Error, "logStatusError", message);
}

static void start(Instance *in) {
    memcpy(in->v, START, sizeof START);
    memset(in->du, 0, sizeof in->du);
    memset(in->ddu, 0, sizeof in->ddu);
    memset(in->x, 0, sizeof in->x);  /* the states are measured from static equilibrium */
    in->time = 0.0;
    in->mode = INSTANTIATED;
}

/* the inputs s seconds into the current step */
static void inputs_at(const Instance *in, double s, double *u) {
    for (int i = 0; i < NU; i++) u[i] = in->v[NP + i] + s * in->du[i] + 0.5 * s * s * in->ddu[i];
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    Instance *in = calloc(1, sizeof(Instance));
    if (!in) return NULL;
    if (cb) in->cb = *cb;
    in->name = strdup(name ? name : "");
    if (type != fmi2CoSimulation) {
        fail(in, "this FMU supports co-simulation only, not model exchange");
        free(in->name); free(in);
        return NULL;
    }
    start(in);
    return in;
}
void fmi2FreeInstance(fmi2Component c) {
    Instance *in = c;
    if (!in) return;
    free(in->name);
    free(in);
}
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol, fmi2Real tolerance, fmi2Real t0,
                               fmi2Boolean stop, fmi2Real t1) {
    ((Instance *)c)->time = t0;
    return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ((Instance *)c)->mode = INITIALISING;
    return fmi2OK;
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *in = c;
    char why[256] = "";
    if (check(in->v, why, sizeof why)) {
        fail(in, "bad parameter: %s", why);
        return fmi2Error;
    }
    in->mode = STEPPING;
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) {
    ((Instance *)c)->mode = TERMINATED;
    return fmi2OK;
}
fmi2Status fmi2Reset(fmi2Component c) {
    start(c);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance *in = c;
    double y[NY];
    outputs(in->v, in->v + NP, in->x, y);  /* at the current inputs: some outputs feed them through */
    for (size_t i = 0; i < n; i++) {
        if (vr[i] < NV) value[i] = in->v[vr[i]];
        else if (vr[i] < NV + NY) value[i] = y[vr[i] - NV];
        else { fail(in, "fmi2GetReal: no variable has value reference %u", (unsigned)vr[i]); return fmi2Error; }
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Instance *in = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NV) {
            fail(in, "fmi2SetReal: value reference %u is not a parameter or an input", (unsigned)vr[i]);
            return fmi2Error;
        }
        if (vr[i] < NP && in->mode != INSTANTIATED && in->mode != INITIALISING) {
            fail(in, "fmi2SetReal: the parameters are fixed once initialised (value reference %u); reset first",
                 (unsigned)vr[i]);
            return fmi2Error;
        }
        if (!isfinite(value[i])) {
            fail(in, "fmi2SetReal: value reference %u set to a non-finite value", (unsigned)vr[i]);
            return fmi2Error;
        }
        in->v[vr[i]] = value[i];
    }
    return fmi2OK;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    Instance *in = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] < NP || vr[i] >= NV || order[i] < 1 || order[i] > 2) {
            fail(in, "fmi2SetRealInputDerivatives: value reference %u order %d: only orders 1 and 2 of inputs",
                 (unsigned)vr[i], (int)order[i]);
            return fmi2Error;
        }
        if (!isfinite(value[i])) {
            fail(in, "fmi2SetRealInputDerivatives: value reference %u given a non-finite derivative", (unsigned)vr[i]);
            return fmi2Error;
        }
        if (order[i] == 1) in->du[vr[i] - NP] = value[i]; else in->ddu[vr[i] - NP] = value[i];
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *in = c;
    if (in->mode != STEPPING) { fail(in, "fmi2DoStep called before fmi2ExitInitializationMode"); return fmi2Error; }
    if (!(h >= 0.0) || !isfinite(h)) { fail(in, "fmi2DoStep: communication step %g must be >= 0", h); return fmi2Error; }
#if NX > 0
    const double *p = in->v;
    int n = (int)ceil(h / MAX_SUBSTEP_S - 1e-9);
    double dt = n > 0 ? h / n : 0.0, k1[NX], k2[NX], k3[NX], k4[NX], xt[NX], u[NU];
    for (int j = 0; j < n; j++) {
        double s = j * dt;
        inputs_at(in, s, u); rhs(p, u, in->x, k1);
        for (int i = 0; i < NX; i++) xt[i] = in->x[i] + 0.5 * dt * k1[i];
        inputs_at(in, s + 0.5 * dt, u); rhs(p, u, xt, k2);
        for (int i = 0; i < NX; i++) xt[i] = in->x[i] + 0.5 * dt * k2[i];
        rhs(p, u, xt, k3);
        for (int i = 0; i < NX; i++) xt[i] = in->x[i] + dt * k3[i];
        inputs_at(in, s + dt, u); rhs(p, u, xt, k4);
        for (int i = 0; i < NX; i++) in->x[i] += dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
    static const char *const state_names[NX] = STATE_NAMES;
    for (int i = 0; i < NX; i++) {
        if (!isfinite(in->x[i])) {
            fail(in, "state %s is no longer finite at t = %g s (unstable parameters or inputs?)", state_names[i], t + h);
            return fmi2Error;
        }
    }
#endif
    double end[NU];
    inputs_at(in, h, end);
    memcpy(in->v + NP, end, sizeof end);
    memset(in->du, 0, sizeof in->du);
    memset(in->ddu, 0, sizeof in->ddu);
    in->time = t + h;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (k != fmi2LastSuccessfulTime) return fmi2Error;
    *v = ((Instance *)c)->time;
    return fmi2OK;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    if (k != fmi2Terminated) return fmi2Error;
    *v = fmi2False;  /* these components never ask to stop */
    return fmi2OK;
}

/* the rest of the interface, which these components do not support (FMPy binds every function) */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *st) { return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate st) { return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *st) { return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate st, size_t *n) { return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate st, fmi2Byte b[], size_t n) { return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *st) { return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) { return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) { return fmi2Error; }
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { return fmi2Error; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { return fmi2Error; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { return fmi2Error; }
