/* A native FMI 3.0 co-simulation test FMU that asks to stop at t = t_stop: the step that would
 * pass it goes to t_stop and sets terminateSimulation, lastSuccessfulTime = t_stop, status OK.
 * Its input u is a Float32 (fmi3SetFloat32 only) and u_seen, a Float32 output, the last u set
 * (read at the end of a step: the u held across it). y = t (Float64).
 * Value references: 1 t_stop, 2 u, 3 y, 4 u_seen. */
#include <stdbool.h>
#include <stdint.h>
#include <stdlib.h>
#include "fmi3FunctionTypes.h"

typedef struct { double t_stop, y; float u; bool terminated; } Inst;

const char *fmi3GetVersion(void) { return "3.0"; }
fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String location, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference required[], size_t nRequired,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback update) {
    Inst *s = calloc(1, sizeof(Inst));
    s->t_stop = 0.5;
    return s;
}
void fmi3FreeInstance(fmi3Instance c) { free(c); }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) { return fmi3OK; }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDefined, fmi3Float64 tol, fmi3Float64 start,
                                       fmi3Boolean stopDefined, fmi3Float64 stop) { return fmi3OK; }
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { Inst *s = c; s->y = 0; s->u = 0; s->terminated = false; return fmi3OK; }
fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == 1) v[i] = s->t_stop; else if (vr[i] == 3) v[i] = s->y; else return fmi3Error;
    }
    return fmi3OK;
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[], size_t nv) {
    for (size_t i = 0; i < n; i++) { if (vr[i] != 1) return fmi3Error; ((Inst *)c)->t_stop = v[i]; }
    return fmi3OK;
}
fmi3Status fmi3GetFloat32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float32 v[], size_t nv) {
    for (size_t i = 0; i < n; i++) { if (vr[i] != 4 && vr[i] != 2) return fmi3Error; v[i] = ((Inst *)c)->u; }
    return fmi3OK;
}
fmi3Status fmi3SetFloat32(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float32 v[], size_t nv) {
    for (size_t i = 0; i < n; i++) { if (vr[i] != 2) return fmi3Error; ((Inst *)c)->u = v[i]; }
    return fmi3OK;
}
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet, fmi3Boolean *event,
                      fmi3Boolean *terminate, fmi3Boolean *early, fmi3Float64 *last) {
    Inst *s = c;
    *event = *early = false;
    if (s->terminated) return fmi3Error;  /* stepped on after it asked to stop */
    double end = t + h;
    if (end > s->t_stop + 1e-12) { end = s->t_stop; s->terminated = true; }
    *terminate = s->terminated;
    *last = end;
    s->y = end;
    return fmi3OK;
}
/* the rest of the FMI 3.0 interface, which FMPy binds when it loads an FMU: not supported here */
#define NO(name) int name(void) { return fmi3Error; }
NO(fmi3ActivateModelPartition) NO(fmi3CompletedIntegratorStep) NO(fmi3DeserializeFMUState)
NO(fmi3EnterConfigurationMode) NO(fmi3EnterContinuousTimeMode) NO(fmi3EnterEventMode) NO(fmi3EnterStepMode)
NO(fmi3EvaluateDiscreteStates) NO(fmi3ExitConfigurationMode) NO(fmi3FreeFMUState) NO(fmi3GetAdjointDerivative)
NO(fmi3GetBinary) NO(fmi3GetBoolean) NO(fmi3GetClock) NO(fmi3GetContinuousStateDerivatives)
NO(fmi3GetContinuousStates) NO(fmi3GetDirectionalDerivative) NO(fmi3GetEventIndicators) NO(fmi3GetFMUState)
NO(fmi3GetInt16) NO(fmi3GetInt32) NO(fmi3GetInt64) NO(fmi3GetInt8) NO(fmi3GetIntervalDecimal)
NO(fmi3GetIntervalFraction) NO(fmi3GetNominalsOfContinuousStates) NO(fmi3GetNumberOfContinuousStates)
NO(fmi3GetNumberOfEventIndicators) NO(fmi3GetNumberOfVariableDependencies) NO(fmi3GetOutputDerivatives)
NO(fmi3GetShiftDecimal) NO(fmi3GetShiftFraction) NO(fmi3GetString) NO(fmi3GetUInt16) NO(fmi3GetUInt32)
NO(fmi3GetUInt64) NO(fmi3GetUInt8) NO(fmi3GetVariableDependencies) NO(fmi3InstantiateModelExchange)
NO(fmi3InstantiateScheduledExecution) NO(fmi3SerializeFMUState) NO(fmi3SerializedFMUStateSize) NO(fmi3SetBinary)
NO(fmi3SetBoolean) NO(fmi3SetClock) NO(fmi3SetContinuousStates) NO(fmi3SetFMUState)
NO(fmi3SetInt16) NO(fmi3SetInt32) NO(fmi3SetInt64) NO(fmi3SetInt8) NO(fmi3SetIntervalDecimal)
NO(fmi3SetIntervalFraction) NO(fmi3SetShiftDecimal) NO(fmi3SetShiftFraction) NO(fmi3SetString) NO(fmi3SetTime)
NO(fmi3SetUInt16) NO(fmi3SetUInt32) NO(fmi3SetUInt64) NO(fmi3SetUInt8) NO(fmi3UpdateDiscreteStates)
