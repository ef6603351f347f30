/*
 * fmu_host.c - a plain FMI 2.0 co-simulation importer in C, used by
 * tests/test_c_host_fmus.py to run the project's real FMUs (TrackModule,
 * Chassis, CletracTransmission, ...) in a process without Python, started
 * with an empty environment (`env -i`).  It links nothing but libdl: the
 * FMU's shared library has to find and start the Python it was built with.
 *
 * usage: fmu_host <extracted FMU dir> <modelIdentifier> <guid> <step [s]> <steps>
 *                 [s:<vr>=<value> ...] [g:<vr> ...]
 *
 *   s:<vr>=<value>  fmi2SetReal before initialisation (parameters and inputs,
 *                   held over the whole run)
 *   g:<vr>          a Real output to read with fmi2GetReal after every step
 *
 * Calls: fmi2Instantiate, fmi2SetReal, fmi2SetupExperiment,
 * fmi2EnterInitializationMode, fmi2ExitInitializationMode, then <steps> times
 * fmi2DoStep and fmi2GetReal, then fmi2Terminate and fmi2FreeInstance.
 * Prints "t=<time> <vr>=<value> ..." (%.17g) after initialisation and after
 * every step, and "host done" at the end.  Exit status: 0 when every call
 * returned fmi2OK, 2 when fmi2Instantiate returned NULL (the FMU's log
 * message, printed by the logger, says why), 1 on any other failure.
 */
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host_common.h"

#define MAX_VARIABLES 256

#define LOAD(name)                                                          \
    fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (name == NULL) {                                                     \
        fprintf(stderr, "missing fmi2" #name "\n");                        \
        return 1;                                                           \
    }

#define CHECK(call)                                                                   \
    do {                                                                              \
        fmi2Status st_ = (call);                                                      \
        if (st_ != fmi2OK) {                                                          \
            fprintf(stderr, "%s returned %d\n", #call, (int)st_);                    \
            return 1;                                                                 \
        }                                                                             \
    } while (0)

static void print_outputs(double t, size_t n, const fmi2ValueReference *vr, const fmi2Real *value)
{
    size_t i;
    printf("t=%.17g", t);
    for (i = 0; i < n; i++)
        printf(" %u=%.17g", (unsigned)vr[i], value[i]);
    printf("\n");
}

int main(int argc, char **argv)
{
    char path[PATH_MAX], uri[PATH_MAX + 16];
    fmi2ValueReference set_vr[MAX_VARIABLES], get_vr[MAX_VARIABLES];
    fmi2Real set_value[MAX_VARIABLES], get_value[MAX_VARIABLES];
    size_t n_set = 0, n_get = 0;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    double step, t = 0.0;
    long steps, k;
    void *lib;
    int i;

    if (argc < 6) {
        fprintf(stderr, "usage: %s <fmu dir> <modelIdentifier> <guid> <step> <steps> "
                        "[s:<vr>=<value> ...] [g:<vr> ...]\n", argv[0]);
        return 1;
    }
    step = strtod(argv[4], NULL);
    steps = strtol(argv[5], NULL, 10);
    for (i = 6; i < argc; i++) {
        unsigned vr;
        double value;
        if (n_set < MAX_VARIABLES && sscanf(argv[i], "s:%u=%lf", &vr, &value) == 2) {
            set_vr[n_set] = vr;
            set_value[n_set++] = value;
        } else if (n_get < MAX_VARIABLES && sscanf(argv[i], "g:%u", &vr) == 1) {
            get_vr[n_get++] = vr;
        } else {
            fprintf(stderr, "bad argument '%s'\n", argv[i]);
            return 1;
        }
    }

    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 1;
    }
    {
        LOAD(Instantiate) LOAD(FreeInstance) LOAD(SetupExperiment) LOAD(EnterInitializationMode)
        LOAD(ExitInitializationMode) LOAD(SetReal) LOAD(GetReal) LOAD(DoStep) LOAD(Terminate)

        snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
        c = Instantiate("c_host", fmi2CoSimulation, argv[3], uri, &callbacks, fmi2False, fmi2False);
        if (c == NULL) {
            printf("instantiate returned NULL\n");
            return 2;
        }
        if (n_set > 0)
            CHECK(SetReal(c, set_vr, n_set, set_value));
        CHECK(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(EnterInitializationMode(c));
        CHECK(ExitInitializationMode(c));
        CHECK(GetReal(c, get_vr, n_get, get_value));
        print_outputs(t, n_get, get_vr, get_value);
        for (k = 0; k < steps; k++) {
            CHECK(DoStep(c, t, step, fmi2True));
            t = (double)(k + 1) * step;
            CHECK(GetReal(c, get_vr, n_get, get_value));
            print_outputs(t, n_get, get_vr, get_value);
        }
        CHECK(Terminate(c));
        FreeInstance(c);
    }
    printf("host done\n");
    return 0;
}
