/* A native FMI 3.0 co-simulation test FMU: y = p * t, area = the integral of the input u
 * (held across each step). p < 0.2 makes fmi3DoStep return fmi3Error at t >= 0.05 s.
 * Value references: 1 p, 2 u, 3 y, 4 area. */
#include <stdbool.h>
#include <stdint.h>
#include <stdlib.h>
#include "fmi3FunctionTypes.h"

typedef struct { double p, u, y, area, t; fmi3InstanceEnvironment env; fmi3LogMessageCallback log; } Inst;

const char *fmi3GetVersion(void) { return "3.0"; }
fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String location, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference required[], size_t nRequired,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback update) {
    Inst *s = calloc(1, sizeof(Inst));
    s->p = 0.9; s->env = env; s->log = log;
    return s;
}
void fmi3FreeInstance(fmi3Instance c) { free(c); }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) { return fmi3OK; }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDefined, fmi3Float64 tol, fmi3Float64 start,
                                       fmi3Boolean stopDefined, fmi3Float64 stop) { ((Inst *)c)->t = start; return fmi3OK; }
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { Inst *s = c; double p = s->p; s->u = s->y = s->area = s->t = 0; s->p = p; return fmi3OK; }
fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) { case 1: v[i] = s->p; break; case 2: v[i] = s->u; break; case 3: v[i] = s->y; break;
                         case 4: v[i] = s->area; break; default: return fmi3Error; }
    }
    return fmi3OK;
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 1) s->p = v[i]; else if (vr[i] == 2) s->u = v[i]; else return fmi3Error;
    }
    return fmi3OK;
}
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet, fmi3Boolean *event,
                      fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    Inst *s = c;
    *event = *terminate = *early = false;
    *last = t + h;
    if (s->p < 0.2 && t >= 0.05 - 1e-12) {
        if (s->log) s->log(s->env, fmi3Error, "logAll", "planted FMI 3 error: p < 0.2");
        return fmi3Error;
    }
    s->area += s->u * h;
    s->t = t + h;
    s->y = s->p * s->t;
    return fmi3OK;
}
/* the rest of the FMI 3.0 interface, which FMPy binds when it loads an FMU: not supported here */
#define NO(name) int name(void) { return fmi3Error; }
NO(fmi3ActivateModelPartition) NO(fmi3CompletedIntegratorStep) NO(fmi3DeserializeFMUState)
NO(fmi3EnterConfigurationMode) NO(fmi3EnterContinuousTimeMode) NO(fmi3EnterEventMode) NO(fmi3EnterStepMode)
NO(fmi3EvaluateDiscreteStates) NO(fmi3ExitConfigurationMode) NO(fmi3FreeFMUState) NO(fmi3GetAdjointDerivative)
NO(fmi3GetBinary) NO(fmi3GetBoolean) NO(fmi3GetClock) NO(fmi3GetContinuousStateDerivatives)
NO(fmi3GetContinuousStates) NO(fmi3GetDirectionalDerivative) NO(fmi3GetEventIndicators) NO(fmi3GetFMUState)
NO(fmi3GetFloat32) NO(fmi3GetInt16) NO(fmi3GetInt32) NO(fmi3GetInt64) NO(fmi3GetInt8) NO(fmi3GetIntervalDecimal)
NO(fmi3GetIntervalFraction) NO(fmi3GetNominalsOfContinuousStates) NO(fmi3GetNumberOfContinuousStates)
NO(fmi3GetNumberOfEventIndicators) NO(fmi3GetNumberOfVariableDependencies) NO(fmi3GetOutputDerivatives)
NO(fmi3GetShiftDecimal) NO(fmi3GetShiftFraction) NO(fmi3GetString) NO(fmi3GetUInt16) NO(fmi3GetUInt32)
NO(fmi3GetUInt64) NO(fmi3GetUInt8) NO(fmi3GetVariableDependencies) NO(fmi3InstantiateModelExchange)
NO(fmi3InstantiateScheduledExecution) NO(fmi3SerializeFMUState) NO(fmi3SerializedFMUStateSize) NO(fmi3SetBinary)
NO(fmi3SetBoolean) NO(fmi3SetClock) NO(fmi3SetContinuousStates) NO(fmi3SetFMUState) NO(fmi3SetFloat32)
NO(fmi3SetInt16) NO(fmi3SetInt32) NO(fmi3SetInt64) NO(fmi3SetInt8) NO(fmi3SetIntervalDecimal)
NO(fmi3SetIntervalFraction) NO(fmi3SetShiftDecimal) NO(fmi3SetShiftFraction) NO(fmi3SetString) NO(fmi3SetTime)
NO(fmi3SetUInt16) NO(fmi3SetUInt32) NO(fmi3SetUInt64) NO(fmi3SetUInt8) NO(fmi3UpdateDiscreteStates)
