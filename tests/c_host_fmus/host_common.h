/* What the C test hosts share: the FMI logger, the lookup of an FMI function
 * and the table of the FMI functions.
 *
 * logger prints each message as one line on stdout,
 * "[log STATUS INSTANCE CATEGORY] text", flushed at once so that the lines
 * keep their order with the host's own output; load_function looks up a
 * function of the FMU's library and stops the host (exit 1) when it is
 * missing.  f holds every FMI 2.0 function the hosts call (the X-macro
 * FMI_FUNCTIONS, one list for the pointers and their lookup), filled by
 * load_functions.  All are static inline or unused-tolerant, so a host that
 * uses one only compiles warning-free.
 */
#ifndef HOST_COMMON_H
#define HOST_COMMON_H

#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

static inline void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                          fmi2String category, fmi2String message, ...)
{
    va_list ap;
    (void)env;
    printf("[log %d %s %s] ", (int)status, instance ? instance : "?", category ? category : "");
    va_start(ap, message);
    vprintf(message, ap);
    va_end(ap);
    printf("\n");
    fflush(stdout);
}

static inline void *load_function(void *library, const char *name)
{
    void *f = dlsym(library, name);
    if (f == NULL) {
        fprintf(stderr, "missing %s\n", name);
        exit(1);
    }
    return f;
}

/* Every FMI function a host calls through f. */
#define FMI_FUNCTIONS(X)                                                              \
    X(Instantiate) X(FreeInstance) X(SetupExperiment) X(EnterInitializationMode)      \
    X(ExitInitializationMode) X(Terminate) X(SetDebugLogging) X(GetReal) X(SetReal)   \
    X(GetInteger) X(SetInteger) X(GetBoolean) X(SetBoolean) X(GetString) X(SetString) \
    X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate) X(SerializedFMUstateSize)           \
    X(SerializeFMUstate) X(DeSerializeFMUstate) X(GetDirectionalDerivative)           \
    X(SetRealInputDerivatives) X(GetRealOutputDerivatives) X(DoStep) X(GetStatus)     \
    X(GetRealStatus) X(GetIntegerStatus) X(GetBooleanStatus) X(GetStringStatus)       \
    X(NewDiscreteStates) X(CompletedIntegratorStep) X(GetDerivatives)                 \
    X(SetContinuousStates) X(Reset) X(SetTime) X(GetEventIndicators)                  \
    X(GetContinuousStates) X(GetNominalsOfContinuousStates) X(EnterEventMode)         \
    X(EnterContinuousTimeMode)

static struct {
#define FMI_DECLARE(name) fmi2##name##TYPE *name;
    FMI_FUNCTIONS(FMI_DECLARE)
#undef FMI_DECLARE
} f __attribute__((unused));

/* Looks up every function of FMI_FUNCTIONS in `library` into f (exit 1 if one is missing). */
static inline void load_functions(void *library)
{
#define FMI_LOAD(name) *(void **)(&f.name) = load_function(library, "fmi2" #name);
    FMI_FUNCTIONS(FMI_LOAD)
#undef FMI_LOAD
}

#endif
