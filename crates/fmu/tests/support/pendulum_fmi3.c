/* The pendulum of pendulum.h as an FMI 3.0 FMU: Model Exchange and Co-Simulation (no event
   mode), behind the 75 functions of fmi3Functions.h, as fmi-rs loads them all. The ones the
   pendulum has no use for (other types, FMU state, partial derivatives, clocks, scheduled
   execution) return fmi3Error. The headers in include/ are the standard's, as fmi-rs 0.3.4
   ships them (templates/; BSD-2-Clause, the licence in each file).

   cc -shared -fPIC -ffp-contract=off -Iinclude pendulum_fmi3.c -lm -o Pendulum.so */

#include "fmi3Functions.h"
#include "pendulum.h"

#define TOKEN "{8c4e810f-3df3-4a00-8276-176fa3c9f000}"

typedef struct {
    Pendulum p; /* first: a Pendulum* is an Instance* */
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Instance;

static void log_error(Pendulum *p, const char *message) {
    Instance *i = (Instance *)p;
    if (i->log) {
        i->log(i->env, fmi3Error, "logStatusError", message);
    }
}

#define P ((Pendulum *)instance)
#define CHECK(call, mask)                                                                      \
    do {                                                                                       \
        if (!instance) return fmi3Error;                                                       \
        if (!in_mode(P, call, mask)) return fmi3Error;                                         \
    } while (0)
#define ME_ONLY(call)                                                                          \
    do {                                                                                       \
        if (P->co_simulation) {                                                                \
            fail(P, "%s called on a Co-Simulation instance", call);                           \
            return fmi3Error;                                                                  \
        }                                                                                      \
    } while (0)
#define ANY (BIT(MODE_INSTANTIATED) | BIT(MODE_INITIALIZATION) | BIT(MODE_EVENT) |             \
             BIT(MODE_CONTINUOUS) | BIT(MODE_STEP) | BIT(MODE_TERMINATED))
#define RUNNING (BIT(MODE_EVENT) | BIT(MODE_CONTINUOUS) | BIT(MODE_STEP))

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)loggingOn, (void)nCategories, (void)categories;
    return instance ? fmi3OK : fmi3Error;
}

static fmi3Instance instantiate(fmi3String instanceName, fmi3String instantiationToken,
                                fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                int co_simulation) {
    Instance *i = calloc(1, sizeof *i);
    if (!i) {
        return NULL;
    }
    i->env = env;
    i->log = log;
    snprintf(i->p.name, sizeof i->p.name, "%s", instanceName ? instanceName : "?");
    i->p.log_error = log_error;
    if (!instantiationToken || strcmp(instantiationToken, TOKEN) != 0) {
        fail(&i->p, "the instantiation token %s is not this FMU's",
             instantiationToken ? instantiationToken : "(null)");
        free(i);
        return NULL;
    }
    pendulum_reset(&i->p);
    i->p.co_simulation = co_simulation;
    return i;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath, (void)visible, (void)loggingOn;
    return instantiate(instanceName, instantiationToken, instanceEnvironment, logMessage, 0);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath, (void)visible, (void)loggingOn, (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables, (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    if (eventModeUsed) {
        if (logMessage) {
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "this FMU's Co-Simulation has no event mode");
        }
        return NULL;
    }
    return instantiate(instanceName, instantiationToken, instanceEnvironment, logMessage, 1);
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    CHECK("fmi3EnterInitializationMode", BIT(MODE_INSTANTIATED));
    P->v[VR_TIME] = startTime;
    P->mode = MODE_INITIALIZATION;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK("fmi3ExitInitializationMode", BIT(MODE_INITIALIZATION));
    P->mode = P->co_simulation ? MODE_STEP : MODE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    CHECK("fmi3EnterEventMode", BIT(MODE_CONTINUOUS));
    ME_ONLY("fmi3EnterEventMode");
    P->mode = MODE_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK("fmi3Terminate", RUNNING);
    P->mode = MODE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    CHECK("fmi3Reset", ANY);
    int cs = P->co_simulation;
    pendulum_reset(P);
    P->co_simulation = cs;
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    CHECK("fmi3GetFloat64", BIT(MODE_INITIALIZATION) | RUNNING | BIT(MODE_TERMINATED));
    if (nValues != nValueReferences) {
        fail(P, "fmi3GetFloat64: %zu values for %zu scalars", nValues, nValueReferences);
        return fmi3Error;
    }
    return pendulum_get(P, valueReferences, nValueReferences, values) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    CHECK("fmi3SetFloat64", ANY);
    if (nValues != nValueReferences) {
        fail(P, "fmi3SetFloat64: %zu values for %zu scalars", nValues, nValueReferences);
        return fmi3Error;
    }
    return pendulum_set(P, valueReferences, nValueReferences, values) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    CHECK("fmi3UpdateDiscreteStates", BIT(MODE_EVENT));
    ME_ONLY("fmi3UpdateDiscreteStates");
    int changed;
    pendulum_discrete(P, &changed);
    *discreteStatesNeedUpdate = fmi3False;
    *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = changed ? fmi3True : fmi3False;
    *nextEventTimeDefined = fmi3False;
    *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    CHECK("fmi3EnterContinuousTimeMode", BIT(MODE_EVENT));
    ME_ONLY("fmi3EnterContinuousTimeMode");
    P->mode = MODE_CONTINUOUS;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK("fmi3CompletedIntegratorStep", BIT(MODE_CONTINUOUS));
    ME_ONLY("fmi3CompletedIntegratorStep");
    *enterEventMode = pendulum_kick_due(P) ? fmi3True : fmi3False;
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    CHECK("fmi3SetTime", BIT(MODE_EVENT) | BIT(MODE_CONTINUOUS));
    ME_ONLY("fmi3SetTime");
    P->v[VR_TIME] = time;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    CHECK("fmi3SetContinuousStates", BIT(MODE_CONTINUOUS));
    ME_ONLY("fmi3SetContinuousStates");
    return pendulum_set_states(P, continuousStates, nContinuousStates) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    CHECK("fmi3GetContinuousStateDerivatives", EVALUATE);
    ME_ONLY("fmi3GetContinuousStateDerivatives");
    return pendulum_get_derivatives(P, derivatives, nContinuousStates) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    CHECK("fmi3GetEventIndicators", EVALUATE);
    ME_ONLY("fmi3GetEventIndicators");
    return pendulum_get_event_indicators(P, eventIndicators, nEventIndicators) ? fmi3OK
                                                                               : fmi3Error;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    CHECK("fmi3GetContinuousStates", EVALUATE);
    ME_ONLY("fmi3GetContinuousStates");
    return pendulum_get_states(P, continuousStates, nContinuousStates) ? fmi3OK : fmi3Error;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    CHECK("fmi3GetNominalsOfContinuousStates", ANY);
    for (size_t k = 0; k < nContinuousStates; k++) {
        nominals[k] = 1.0;
    }
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    CHECK("fmi3GetNumberOfEventIndicators", ANY);
    *nEventIndicators = 1;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    CHECK("fmi3GetNumberOfContinuousStates", ANY);
    *nContinuousStates = NX;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    CHECK("fmi3EnterStepMode", BIT(MODE_EVENT));
    P->mode = MODE_STEP;
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK("fmi3DoStep", BIT(MODE_STEP));
    pendulum_do_step(P, currentCommunicationPoint, communicationStepSize);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = P->v[VR_TIME];
    return fmi3OK;
}

/* What the pendulum has no use for. */

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible,
        (void)loggingOn, (void)instanceEnvironment, (void)logMessage, (void)clockUpdate,
        (void)lockPreemption, (void)unlockPreemption;
    return NULL;
}

fmi3Status fmi3GetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float32 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                       size_t nValueReferences, fmi3Int8 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3UInt8 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int16 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3UInt16 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3UInt32 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int64 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3UInt64 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3String values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)valueSizes, (void)values,
        (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values;
    return fmi3Error;
}

fmi3Status fmi3SetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float32 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                       size_t nValueReferences, const fmi3Int8 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3UInt8 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int16 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3UInt16 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3UInt32 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int64 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3UInt64 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3String values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values, (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)valueSizes, (void)values,
        (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)values;
    return fmi3Error;
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t* nDependencies) {
    (void)instance, (void)valueReference, (void)nDependencies;
    return fmi3Error;
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)instance, (void)dependent, (void)elementIndicesOfDependent, (void)independents,
        (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    return fmi3Error;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState* FMUState) {
    (void)instance, (void)FMUState;
    return fmi3Error;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    (void)instance, (void)FMUState;
    return fmi3Error;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState* FMUState) {
    (void)instance, (void)FMUState;
    return fmi3Error;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t* size) {
    (void)instance, (void)FMUState, (void)size;
    return fmi3Error;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    (void)instance, (void)FMUState, (void)serializedState, (void)size;
    return fmi3Error;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState* FMUState) {
    (void)instance, (void)serializedState, (void)size, (void)FMUState;
    return fmi3Error;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance,
                                        const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)instance, (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed,
        (void)nSeed, (void)sensitivity, (void)nSensitivity;
    return fmi3Error;
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)instance, (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed,
        (void)nSeed, (void)sensitivity, (void)nSensitivity;
    return fmi3Error;
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    (void)instance;
    return fmi3Error;
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    (void)instance;
    return fmi3Error;
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)intervals,
        (void)qualifiers;
    return fmi3Error;
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)counters,
        (void)resolutions, (void)qualifiers;
    return fmi3Error;
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)shifts;
    return fmi3Error;
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)counters,
        (void)resolutions;
    return fmi3Error;
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)intervals;
    return fmi3Error;
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)counters,
        (void)resolutions;
    return fmi3Error;
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)shifts;
    return fmi3Error;
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)counters,
        (void)resolutions;
    return fmi3Error;
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    (void)instance;
    return fmi3Error;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)instance, (void)valueReferences, (void)nValueReferences, (void)orders, (void)values,
        (void)nValues;
    return fmi3Error;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)instance, (void)clockReference, (void)activationTime;
    return fmi3Error;
}
