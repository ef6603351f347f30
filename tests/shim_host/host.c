/*
 * host.c - a minimal FMI 2.0 co-simulation importer written in C, used by
 * tests/test_shim.py to run a shimmed pythonfmu FMU in a process that has no
 * Python of its own (the test runs it under `env -i`).
 *
 * usage: host <extracted FMU folder> <modelIdentifier> [guid]
 *
 * Prints one "t=... u=... y=..." line per step and exits 0 when every call
 * behaved as expected.  Exits 2 when fmi2Instantiate returns NULL (the
 * logger has printed why), 1 on any other failure.
 */
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"
#include "../c_host_fmus/host_common.h"

#define LOAD(name)                                                          \
    fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name); \
    if (name == NULL) {                                                     \
        fprintf(stderr, "missing fmi2" #name "\n");                        \
        return 1;                                                           \
    }

#define CHECK(call, expected)                                                       \
    do {                                                                            \
        fmi2Status st_ = (call);                                                    \
        if (st_ != (expected)) {                                                    \
            fprintf(stderr, "%s returned %d, expected %d\n", #call, (int)st_,       \
                    (int)(expected));                                               \
            return 1;                                                               \
        }                                                                           \
    } while (0)

int main(int argc, char **argv)
{
    char path[PATH_MAX], uri[PATH_MAX + 16];
    const fmi2ValueReference vr_u = 0, vr_y = 1;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    fmi2Real t = 0.0, dt = 0.5, u, y;
    void *lib;
    int k;

    if (argc < 3) {
        fprintf(stderr, "usage: %s <fmu dir> <modelIdentifier> [guid]\n", argv[0]);
        return 1;
    }
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 1;
    }
    {
        LOAD(GetVersion) LOAD(Instantiate) LOAD(FreeInstance) LOAD(SetupExperiment)
        LOAD(EnterInitializationMode) LOAD(ExitInitializationMode) LOAD(SetReal)
        LOAD(GetReal) LOAD(DoStep) LOAD(Terminate)

        printf("version=%s\n", GetVersion());
        snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
        c = Instantiate("host", fmi2CoSimulation, argc > 3 ? argv[3] : "", uri, &callbacks,
                        fmi2False, fmi2True);
        if (c == NULL) {
            printf("instantiate returned NULL\n");
            return 2;
        }
        CHECK(DoStep(NULL, 0.0, dt, fmi2True), fmi2Error);    /* NULL instance */
        CHECK(DoStep(c, 0.0, dt, fmi2True), fmi2Error);       /* before initialization */
        CHECK(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
        CHECK(EnterInitializationMode(c), fmi2OK);
        u = 1.5;
        CHECK(SetReal(c, &vr_u, 1, &u), fmi2OK);
        CHECK(ExitInitializationMode(c), fmi2OK);
        for (k = 1; k <= 3; k++) {
            u = 1.5 * k;
            CHECK(SetReal(c, &vr_u, 1, &u), fmi2OK);
            CHECK(DoStep(c, t, dt, fmi2True), fmi2OK);
            t += dt;
            CHECK(GetReal(c, &vr_y, 1, &y), fmi2OK);
            printf("t=%g u=%g y=%g\n", t, u, y);
        }
        CHECK(GetReal(c, &vr_y, 1, NULL), fmi2Error);         /* NULL array */
        CHECK(Terminate(c), fmi2OK);
        CHECK(DoStep(c, t, dt, fmi2True), fmi2Error);         /* after terminate */
        FreeInstance(c);
    }
    printf("host done\n");
    return 0;
}
