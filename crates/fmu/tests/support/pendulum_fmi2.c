/* The pendulum of pendulum.h as an FMI 2.0 FMU: Model Exchange and Co-Simulation, the 35 + 9
   functions of fmi2Functions.h. The headers in include/ are the standard's, as fmi-rs 0.3.4
   ships them (templates/; BSD-2-Clause, the licence in each file).

   cc -shared -fPIC -ffp-contract=off -Iinclude pendulum_fmi2.c -lm -o Pendulum.so */

#include "fmi2Functions.h"
#include "pendulum.h"

#define GUID "{8c4e810f-3df3-4a00-8276-176fa3c9f000}"

typedef struct {
    Pendulum p; /* first: a Pendulum* is a Component* */
    fmi2CallbackFunctions cb;
} Component;

static void log_error(Pendulum *p, const char *message) {
    Component *c = (Component *)p;
    if (c->cb.logger) {
        c->cb.logger(c->cb.componentEnvironment, p->name, fmi2Error, "logStatusError", "%s",
                     message);
    }
}

#define P ((Pendulum *)c)
#define CHECK(call, mask)                                                                      \
    do {                                                                                       \
        if (!c) return fmi2Error;                                                              \
        if (!in_mode(P, call, mask)) return fmi2Error;                                         \
    } while (0)
#define ME_ONLY(call)                                                                          \
    do {                                                                                       \
        if (P->co_simulation) {                                                                \
            fail(P, "%s called on a Co-Simulation instance", call);                           \
            return fmi2Error;                                                                  \
        }                                                                                      \
    } while (0)
#define ANY (BIT(MODE_INSTANTIATED) | BIT(MODE_INITIALIZATION) | BIT(MODE_EVENT) |             \
             BIT(MODE_CONTINUOUS) | BIT(MODE_STEP) | BIT(MODE_TERMINATED))
#define RUNNING (BIT(MODE_EVENT) | BIT(MODE_CONTINUOUS) | BIT(MODE_STEP))

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)loggingOn, (void)nCategories, (void)categories;
    return c ? fmi2OK : fmi2Error;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation, (void)visible, (void)loggingOn;
    if (!functions || !functions->logger) {
        return NULL;
    }
    Component *c = calloc(1, sizeof *c);
    if (!c) {
        return NULL;
    }
    c->cb = *functions; /* the struct is the importer's only during this call */
    snprintf(c->p.name, sizeof c->p.name, "%s", instanceName ? instanceName : "?");
    c->p.log_error = log_error;
    if (!fmuGUID || strcmp(fmuGUID, GUID) != 0) {
        fail(P, "fmi2Instantiate: the GUID %s is not this FMU's", fmuGUID ? fmuGUID : "(null)");
        free(c);
        return NULL;
    }
    pendulum_reset(P);
    c->p.co_simulation = fmuType == fmi2CoSimulation;
    return c;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    CHECK("fmi2SetupExperiment", BIT(MODE_INSTANTIATED));
    P->v[VR_TIME] = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK("fmi2EnterInitializationMode", BIT(MODE_INSTANTIATED));
    P->mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK("fmi2ExitInitializationMode", BIT(MODE_INITIALIZATION));
    P->mode = P->co_simulation ? MODE_STEP : MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK("fmi2Terminate", RUNNING);
    P->mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK("fmi2Reset", ANY);
    int cs = P->co_simulation;
    pendulum_reset(P);
    P->co_simulation = cs;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK("fmi2GetReal", BIT(MODE_INITIALIZATION) | RUNNING | BIT(MODE_TERMINATED));
    return pendulum_get(P, vr, nvr, value) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK("fmi2SetReal", ANY);
    return pendulum_set(P, vr, nvr, value) ? fmi2OK : fmi2Error;
}

/* No variable of these types. */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    (void)vr, (void)value;
    return c && nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    (void)vr, (void)value;
    return c && nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)vr, (void)value;
    return c && nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    (void)vr, (void)value;
    return c && nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    (void)vr, (void)value;
    return c && nvr == 0 ? fmi2OK : fmi2Error;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr, (void)value;
    return c && nvr == 0 ? fmi2OK : fmi2Error;
}

/* canGetAndSetFMUstate, canSerializeFMUstate and providesDirectionalDerivative are false. */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)c, (void)FMUstate;
    return fmi2Error;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    (void)c, (void)FMUstate;
    return fmi2Error;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)c, (void)FMUstate;
    return fmi2Error;
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)c, (void)FMUstate, (void)size;
    return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size) {
    (void)c, (void)FMUstate, (void)serialized, (void)size;
    return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    (void)c, (void)serialized, (void)size, (void)FMUstate;
    return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)c, (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown;
    (void)dvKnown, (void)dvUnknown;
    return fmi2Error;
}

/* Model Exchange */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    CHECK("fmi2EnterEventMode", BIT(MODE_CONTINUOUS));
    ME_ONLY("fmi2EnterEventMode");
    P->mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    CHECK("fmi2NewDiscreteStates", BIT(MODE_EVENT));
    ME_ONLY("fmi2NewDiscreteStates");
    int changed;
    pendulum_discrete(P, &changed);
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = changed ? fmi2True : fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    CHECK("fmi2EnterContinuousTimeMode", BIT(MODE_EVENT));
    ME_ONLY("fmi2EnterContinuousTimeMode");
    P->mode = MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK("fmi2CompletedIntegratorStep", BIT(MODE_CONTINUOUS));
    ME_ONLY("fmi2CompletedIntegratorStep");
    *enterEventMode = pendulum_kick_due(P) ? fmi2True : fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    CHECK("fmi2SetTime", BIT(MODE_EVENT) | BIT(MODE_CONTINUOUS));
    ME_ONLY("fmi2SetTime");
    P->v[VR_TIME] = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    CHECK("fmi2SetContinuousStates", BIT(MODE_CONTINUOUS));
    ME_ONLY("fmi2SetContinuousStates");
    return pendulum_set_states(P, x, nx) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    CHECK("fmi2GetDerivatives", EVALUATE);
    ME_ONLY("fmi2GetDerivatives");
    return pendulum_get_derivatives(P, derivatives, nx) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    CHECK("fmi2GetEventIndicators", EVALUATE);
    ME_ONLY("fmi2GetEventIndicators");
    return pendulum_get_event_indicators(P, eventIndicators, ni) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    CHECK("fmi2GetContinuousStates", EVALUATE);
    ME_ONLY("fmi2GetContinuousStates");
    return pendulum_get_states(P, x, nx) ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    CHECK("fmi2GetNominalsOfContinuousStates", ANY);
    for (size_t i = 0; i < nx; i++) {
        x_nominal[i] = 1.0;
    }
    return fmi2OK;
}

/* Co-Simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)c, (void)vr, (void)nvr, (void)order, (void)value;
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)c, (void)vr, (void)nvr, (void)order, (void)value;
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK("fmi2DoStep", BIT(MODE_STEP));
    pendulum_do_step(P, currentCommunicationPoint, communicationStepSize);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    (void)c;
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)c, (void)s, (void)value;
    return fmi2Discard;
}
