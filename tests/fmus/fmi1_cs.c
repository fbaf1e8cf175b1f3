/* A native FMI 1.0 co-simulation test FMU (model identifier fmi1cs): the first-order lag
 * dy/dt = -k y + u, integrated exactly across each step with u held, y(0) = y0.
 * FMI 1.0 names its functions after the model identifier (fmi1cs_fmiDoStep, ...).
 * Value references: 0 k, 1 y0, 2 u, 3 y. */
#include <math.h>
#include <stdlib.h>
#include "fmi1Functions.h"

#define F(name) fmi1cs_##name
typedef struct { double k, y0, u, y; } Inst;

const char *F(fmiGetVersion)(void) { return "1.0"; }
const char *F(fmiGetTypesPlatform)(void) { return "standard32"; }
fmi1Component F(fmiInstantiateSlave)(fmi1String name, fmi1String guid, fmi1String location, fmi1String mime,
                                     fmi1Real timeout, fmi1Boolean visible, fmi1Boolean interactive,
                                     fmi1CallbackFunctions functions, fmi1Boolean logging) {
    Inst *s = calloc(1, sizeof(Inst));
    s->k = 2.0; s->y0 = 1.0;
    return s;
}
fmi1Status F(fmiInitializeSlave)(fmi1Component c, fmi1Real t0, fmi1Boolean stopDefined, fmi1Real t1) {
    Inst *s = c; s->y = s->y0; return fmi1OK;
}
fmi1Status F(fmiTerminateSlave)(fmi1Component c) { return fmi1OK; }
fmi1Status F(fmiResetSlave)(fmi1Component c) { return fmi1Error; }  /* optional in FMI 1.0: not here */
void F(fmiFreeSlaveInstance)(fmi1Component c) { free(c); }
fmi1Status F(fmiSetDebugLogging)(fmi1Component c, fmi1Boolean on) { return fmi1OK; }
fmi1Status F(fmiGetReal)(fmi1Component c, const fmi1ValueReference vr[], size_t n, fmi1Real v[]) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) { case 0: v[i] = s->k; break; case 1: v[i] = s->y0; break; case 2: v[i] = s->u; break;
                         case 3: v[i] = s->y; break; default: return fmi1Error; }
    }
    return fmi1OK;
}
fmi1Status F(fmiSetReal)(fmi1Component c, const fmi1ValueReference vr[], size_t n, const fmi1Real v[]) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) { case 0: s->k = v[i]; break; case 1: s->y0 = v[i]; break; case 2: s->u = v[i]; break;
                         default: return fmi1Error; }
    }
    return fmi1OK;
}
fmi1Status F(fmiDoStep)(fmi1Component c, fmi1Real t, fmi1Real h, fmi1Boolean newStep) {
    Inst *s = c;
    double steady = s->u / s->k;
    s->y = steady + (s->y - steady) * exp(-s->k * h);
    return fmi1OK;
}
#define NO(name) int F(name)(void) { return fmi1Error; }
NO(fmiGetInteger) NO(fmiGetBoolean) NO(fmiGetString) NO(fmiSetInteger) NO(fmiSetBoolean) NO(fmiSetString)
NO(fmiSetRealInputDerivatives) NO(fmiGetRealOutputDerivatives) NO(fmiCancelStep) NO(fmiGetStatus)
NO(fmiGetRealStatus) NO(fmiGetIntegerStatus) NO(fmiGetBooleanStatus) NO(fmiGetStringStatus)
