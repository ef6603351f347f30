/*
 * me_host.c - a C importer that drives a real FMU through FMI 2.0 Model
 * Exchange, used by tests/test_model_exchange_c_host.py (run under `env -i`,
 * like fmu_host.c, and linked with nothing but libdl).
 *
 * usage: me_host <extracted FMU dir> <modelIdentifier> <guid> <nx> <nz> <scenario> [arguments]
 *
 * nx and nz are the FMU's numbers of continuous states and event indicators
 * (from its modelDescription.xml).  Every call prints one "<label>: <status>"
 * line (after a "call <label>" line, so that its log messages, printed as
 * "[log <status> <instance> <category>] <text>" lines in between, can be told
 * apart), and the host ends with "host done".  Scenarios:
 *
 *   run <h> <steps> [s:<vr>=<value>]... [g:<vr>]...
 *       the whole state machine: fmi2Instantiate(fmi2ModelExchange), the
 *       s: start values, fmi2SetupExperiment, initialisation, the event
 *       iteration (fmi2NewDiscreteStates until no new discrete states are
 *       needed), fmi2EnterContinuousTimeMode, then `steps` forward-Euler steps
 *       of size h: fmi2GetDerivatives, fmi2SetTime, fmi2SetContinuousStates,
 *       fmi2GetEventIndicators, fmi2CompletedIntegratorStep; when an
 *       indicator changes sign, the FMU asks for it, or a time event is due,
 *       fmi2EnterEventMode, the event iteration and back (printing
 *       "event t=<t> indicators=<i,...> asked=<0|1> timed=<0|1>").  After each
 *       step one line "step t=<t> x=<x,...> dx=<dx,...> z=<z,...> y=<vr>=<v>,..."
 *       (the g: outputs, fmi2GetReal); fmi2GetContinuousStates after
 *       fmi2SetContinuousStates must give back the same bits (else a line
 *       "mismatch ...").  Then fmi2Terminate and fmi2FreeInstance.
 *   refusals
 *       calls out of order, of the other interface, with wrong counts and
 *       NULL pointers, a state the slave refuses, FMU states taken and set
 *       (also serialised) across the Model Exchange states, fmi2Reset, and the
 *       Model Exchange functions of a Co-Simulation instance; after a refusal
 *       the host prints whether anything changed ("unwritten: 1" when an output
 *       array still holds its fill value, "unchanged: 1" when the states read
 *       back are those before).
 *
 * Values are printed with %.17g, so they read back bit-exactly.  Exit status
 * 0 unless the host itself could not run (1), an instance could not be made
 * (2), or a call of the run failed (3).
 */
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host_common.h"

#define MAX_VALUES 256
#define UNWRITTEN -12345.0

static const char *guid;
static char uri[PATH_MAX + 16];
static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
static size_t nx, nz;

static void announce(const char *label)
{
    printf("call %s\n", label);
    fflush(stdout);
}

static fmi2Status report(const char *label, fmi2Status status)
{
    printf("%s: %d\n", label, (int)status);
    fflush(stdout);
    return status;
}

#define CALL(label, call) (announce(label), report(label, (call)))

static void print_values(const char *name, const fmi2Real values[], size_t n)
{
    size_t i;
    printf(" %s=", name);
    for (i = 0; i < n; i++)
        printf("%s%.17g", i ? "," : "", values[i]);
}

static void fill(fmi2Real values[], size_t n)
{
    size_t i;
    for (i = 0; i < n; i++)
        values[i] = UNWRITTEN;
}

/* "unwritten: 1" if the n values still hold the fill value. */
static void print_unwritten(const fmi2Real values[], size_t n)
{
    size_t i;
    int unwritten = 1;
    for (i = 0; i < n; i++)
        unwritten = unwritten && values[i] == UNWRITTEN;
    printf("unwritten: %d\n", unwritten);
}

static int same(const fmi2Real a[], const fmi2Real b[], size_t n)
{
    return n == 0 || memcmp(a, b, n * sizeof *a) == 0;
}

static fmi2Component instantiate(const char *name, fmi2Type type)
{
    fmi2Component c;
    announce(name);
    c = f.Instantiate(name, type, guid, uri, &callbacks, fmi2False, fmi2False);
    printf("%s: %s\n", name, c ? "instance" : "NULL");
    fflush(stdout);
    return c;
}

/* fmi2NewDiscreteStates until no new discrete states are needed (at most
   100 times); returns the status of the last call. */
static fmi2Status event_iteration(fmi2Component c, fmi2EventInfo *info)
{
    fmi2Status status;
    int k = 0;
    do {
        memset(info, 0, sizeof *info);
        status = CALL("newDiscreteStates", f.NewDiscreteStates(c, info));
    } while (status <= fmi2Warning && info->newDiscreteStatesNeeded && !info->terminateSimulation
             && ++k < 100);
    if (k == 100)
        printf("event iteration did not converge\n");
    return status;
}

/* ------------------------------------------------------------------------ */
/* run                                                                       */
/* ------------------------------------------------------------------------ */

#define MUST(label, call)                   \
    do {                                    \
        if (CALL(label, call) > fmi2Warning) \
            return 3;                       \
    } while (0)

/* Quiet for the many calls of the loop: only a failure is printed. */
#define QUIET(label, call)                                  \
    do {                                                    \
        fmi2Status quiet_status_ = (call);                  \
        if (quiet_status_ > fmi2Warning) {                  \
            report(label, quiet_status_);                   \
            return 3;                                       \
        }                                                   \
    } while (0)

static int run(int argc, char **argv)
{
    fmi2ValueReference out[MAX_VALUES];
    fmi2Real x[MAX_VALUES], x_back[MAX_VALUES], dx[MAX_VALUES], z[MAX_VALUES],
             z_before[MAX_VALUES], y[MAX_VALUES];
    size_t n_out = 0, i;
    fmi2EventInfo info;
    fmi2Component c;
    double h, t = 0.0;
    long steps, k;
    int a;

    if (argc < 2) {
        fprintf(stderr, "run <h> <steps> [s:<vr>=<value>]... [g:<vr>]...\n");
        return 1;
    }
    h = strtod(argv[0], NULL);
    steps = strtol(argv[1], NULL, 10);
    c = instantiate("me", fmi2ModelExchange);
    if (c == NULL)
        return 2;
    for (a = 2; a < argc; a++) {
        if (strncmp(argv[a], "s:", 2) == 0 && strchr(argv[a], '=') != NULL) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[a] + 2, NULL, 10);
            fmi2Real value = strtod(strchr(argv[a], '=') + 1, NULL);
            MUST(argv[a], f.SetReal(c, &vr, 1, &value));
        } else if (strncmp(argv[a], "g:", 2) == 0 && n_out < MAX_VALUES) {
            out[n_out++] = (fmi2ValueReference)strtoul(argv[a] + 2, NULL, 10);
        } else {
            fprintf(stderr, "bad argument %s\n", argv[a]);
            return 1;
        }
    }
    MUST("setup", f.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    MUST("enter", f.EnterInitializationMode(c));
    MUST("exit", f.ExitInitializationMode(c));
    if (event_iteration(c, &info) > fmi2Warning)
        return 3;
    MUST("continuous", f.EnterContinuousTimeMode(c));
    MUST("states", f.GetContinuousStates(c, x, nx));
    MUST("nominals", f.GetNominalsOfContinuousStates(c, x_back, nx));
    MUST("indicators", f.GetEventIndicators(c, z_before, nz));

    for (k = 0; k < steps && !info.terminateSimulation; k++) {
        fmi2Boolean asked = fmi2False, terminate = fmi2False;
        double step = h;
        int timed = 0, crossed = 0;
        if (info.nextEventTimeDefined && info.nextEventTime <= t + h) {
            step = info.nextEventTime - t;
            timed = 1;
        }
        QUIET("derivatives", f.GetDerivatives(c, dx, nx));
        for (i = 0; i < nx; i++)
            x[i] += step * dx[i];
        t += step;
        QUIET("time", f.SetTime(c, t));
        QUIET("set states", f.SetContinuousStates(c, x, nx));
        QUIET("get states", f.GetContinuousStates(c, x_back, nx));
        if (!same(x, x_back, nx))
            printf("mismatch at t=%.17g\n", t);
        QUIET("indicators", f.GetEventIndicators(c, z, nz));
        QUIET("completed", f.CompletedIntegratorStep(c, fmi2True, &asked, &terminate));
        if (n_out > 0)
            QUIET("outputs", f.GetReal(c, out, n_out, y));
        printf("step t=%.17g", t);
        print_values("x", x, nx);
        print_values("dx", dx, nx);
        print_values("z", z, nz);
        if (n_out > 0) {
            printf(" y=");
            for (i = 0; i < n_out; i++)
                printf("%s%u=%.17g", i ? "," : "", (unsigned)out[i], y[i]);
        }
        printf("\n");
        if (terminate)
            break;
        for (i = 0; i < nz; i++)
            crossed = crossed || (z_before[i] > 0) != (z[i] > 0);
        if (crossed || asked || timed) {
            printf("event t=%.17g indicators=", t);
            for (i = 0, a = 0; i < nz; i++)
                if ((z_before[i] > 0) != (z[i] > 0))
                    printf("%s%zu", a++ ? "," : "", i);
            printf(" asked=%d timed=%d\n", asked != fmi2False, timed);
            MUST("enter event", f.EnterEventMode(c));
            if (event_iteration(c, &info) > fmi2Warning)
                return 3;
            if (info.terminateSimulation)
                break;
            MUST("continuous", f.EnterContinuousTimeMode(c));
            if (info.valuesOfContinuousStatesChanged)
                MUST("states", f.GetContinuousStates(c, x, nx));
            MUST("indicators", f.GetEventIndicators(c, z, nz));
        }
        memcpy(z_before, z, nz * sizeof *z);
    }
    MUST("terminate", f.Terminate(c));
    f.FreeInstance(c);
    return 0;
}

/* ------------------------------------------------------------------------ */
/* refusals                                                                  */
/* ------------------------------------------------------------------------ */

/* Output arrays of n values each refused with the wrong count n + 1 (and
   n - 1 and 0 when n > 0), which must leave them unwritten. */
static void wrong_counts(fmi2Component c, const char *name,
                         fmi2Status (*get)(fmi2Component, fmi2Real[], size_t), size_t n)
{
    fmi2Real values[MAX_VALUES];
    char label[128];
    size_t counts[3], k, tried = 0;
    counts[tried++] = n + 1;
    if (n > 0) {
        counts[tried++] = n - 1;
        if (n > 1)
            counts[tried++] = 0;
    }
    for (k = 0; k < tried; k++) {
        snprintf(label, sizeof label, "%s %zu", name, counts[k]);
        fill(values, MAX_VALUES);
        CALL(label, get(c, values, counts[k]));
        print_unwritten(values, MAX_VALUES);
    }
}

static int refusals(void)
{
    fmi2Real x0[MAX_VALUES], x[MAX_VALUES], dx0[MAX_VALUES], dx[MAX_VALUES], values[MAX_VALUES];
    fmi2Boolean asked = fmi2False, terminate = fmi2False;
    fmi2EventInfo info;
    fmi2FMUstate state = NULL, copy = NULL, cs_state = NULL;
    fmi2Byte *bytes = NULL;
    size_t size = 0, i;
    fmi2Integer integer = 0;
    fmi2Real real = 0.0;
    fmi2Component me, cs;

    me = instantiate("me", fmi2ModelExchange);
    cs = instantiate("cs", fmi2CoSimulation);
    if (me == NULL || cs == NULL)
        return 2;

    /* instantiated */
    CALL("instantiated SetTime", f.SetTime(me, 0.0));
    fill(values, MAX_VALUES);
    CALL("instantiated GetDerivatives", f.GetDerivatives(me, values, nx));
    print_unwritten(values, MAX_VALUES);
    CALL("instantiated EnterEventMode", f.EnterEventMode(me));
    CALL("instantiated DoStep", f.DoStep(me, 0.0, 1e-3, fmi2True));
    CALL("instantiated GetNominals", f.GetNominalsOfContinuousStates(me, values, nx));

    /* initializationMode */
    CALL("setup", f.SetupExperiment(me, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CALL("enter", f.EnterInitializationMode(me));
    CALL("initializationMode GetContinuousStates", f.GetContinuousStates(me, x0, nx));
    CALL("initializationMode GetEventIndicators", f.GetEventIndicators(me, values, nz));
    CALL("initializationMode GetDerivatives", f.GetDerivatives(me, values, nx));
    CALL("initializationMode EnterContinuousTimeMode", f.EnterContinuousTimeMode(me));
    CALL("exit", f.ExitInitializationMode(me));

    /* eventMode */
    CALL("eventMode SetContinuousStates", f.SetContinuousStates(me, x0, nx));
    CALL("eventMode CompletedIntegratorStep",
         f.CompletedIntegratorStep(me, fmi2True, &asked, &terminate));
    CALL("eventMode DoStep", f.DoStep(me, 0.0, 1e-3, fmi2True));
    CALL("eventMode GetRealStatus", f.GetRealStatus(me, fmi2LastSuccessfulTime, &real));
    CALL("eventMode SetRealInputDerivatives", f.SetRealInputDerivatives(me, NULL, 0, NULL, NULL));
    CALL("eventMode NewDiscreteStates NULL", f.NewDiscreteStates(me, NULL));
    CALL("eventMode SetInteger", f.SetInteger(me, NULL, 0, &integer));
    CALL("eventMode GetDerivatives", f.GetDerivatives(me, values, nx));
    event_iteration(me, &info);
    CALL("eventMode EnterEventMode", f.EnterEventMode(me));
    CALL("eventMode SetTime", f.SetTime(me, 0.0));
    CALL("continuous", f.EnterContinuousTimeMode(me));

    /* continuousTimeMode: what is not allowed here */
    CALL("continuousTimeMode NewDiscreteStates", f.NewDiscreteStates(me, &info));
    CALL("continuousTimeMode EnterContinuousTimeMode", f.EnterContinuousTimeMode(me));
    CALL("continuousTimeMode SetInteger", f.SetInteger(me, NULL, 0, &integer));
    CALL("continuousTimeMode SetupExperiment",
         f.SetupExperiment(me, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CALL("continuousTimeMode DoStep", f.DoStep(me, 0.0, 1e-3, fmi2True));

    /* the reference: states and derivatives now */
    CALL("states", f.GetContinuousStates(me, x0, nx));
    CALL("derivatives", f.GetDerivatives(me, dx0, nx));
    CALL("derivatives again", f.GetDerivatives(me, dx, nx));
    printf("same derivatives: %d\n", same(dx0, dx, nx));

    /* wrong counts: nothing written, nothing changed */
    wrong_counts(me, "GetDerivatives", f.GetDerivatives, nx);
    wrong_counts(me, "GetContinuousStates", f.GetContinuousStates, nx);
    wrong_counts(me, "GetNominals", f.GetNominalsOfContinuousStates, nx);
    wrong_counts(me, "GetEventIndicators", f.GetEventIndicators, nz);
    for (i = 0; i < nx; i++)
        x[i] = x0[i] + 1.0;
    CALL("SetContinuousStates nx+1", f.SetContinuousStates(me, x, nx + 1));
    if (nx > 0)
        CALL("SetContinuousStates nx-1", f.SetContinuousStates(me, x, nx - 1));
    CALL("states after counts", f.GetContinuousStates(me, x, nx));
    printf("unchanged: %d\n", same(x, x0, nx));

    /* NULL pointers */
    CALL("GetDerivatives NULL", f.GetDerivatives(me, NULL, nx));
    CALL("GetContinuousStates NULL", f.GetContinuousStates(me, NULL, nx));
    CALL("GetNominals NULL", f.GetNominalsOfContinuousStates(me, NULL, nx));
    CALL("GetEventIndicators NULL", f.GetEventIndicators(me, NULL, nz));
    CALL("SetContinuousStates NULL", f.SetContinuousStates(me, NULL, nx));
    CALL("CompletedIntegratorStep NULL enterEventMode",
         f.CompletedIntegratorStep(me, fmi2True, NULL, &terminate));
    CALL("CompletedIntegratorStep NULL terminateSimulation",
         f.CompletedIntegratorStep(me, fmi2True, &asked, NULL));

    /* a state the slave refuses (not finite), all or nothing */
    memcpy(x, x0, nx * sizeof *x);
    if (nx > 0)
        x[nx - 1] = NAN;
    CALL("SetContinuousStates nan", f.SetContinuousStates(me, x, nx));
    CALL("states after nan", f.GetContinuousStates(me, x, nx));
    printf("unchanged: %d\n", same(x, x0, nx));
    CALL("derivatives after refusals", f.GetDerivatives(me, dx, nx));
    printf("same derivatives: %d\n", same(dx0, dx, nx));
    CALL("continuousTimeMode CompletedIntegratorStep",
         f.CompletedIntegratorStep(me, fmi2True, &asked, &terminate));

    /* FMU states across the Model Exchange states */
    CALL("get state", f.GetFMUstate(me, &state));
    CALL("state size", f.SerializedFMUstateSize(me, state, &size));
    bytes = malloc(size > 0 ? size : 1);
    if (bytes == NULL)
        return 1;
    CALL("serialize", f.SerializeFMUstate(me, state, bytes, size));
    for (i = 0; i < nx; i++)
        x[i] = x0[i] + 1e-3 * dx0[i];
    CALL("time", f.SetTime(me, 1e-3));
    CALL("set states", f.SetContinuousStates(me, x, nx));
    CALL("enter event", f.EnterEventMode(me));
    CALL("terminate", f.Terminate(me));
    CALL("terminated SetTime", f.SetTime(me, 2e-3));
    CALL("terminated EnterEventMode", f.EnterEventMode(me));
    CALL("terminated GetDerivatives", f.GetDerivatives(me, values, nx));
    CALL("set state", f.SetFMUstate(me, state));
    CALL("restored CompletedIntegratorStep",
         f.CompletedIntegratorStep(me, fmi2True, &asked, &terminate));
    CALL("restored states", f.GetContinuousStates(me, x, nx));
    printf("restored: %d\n", same(x, x0, nx));
    CALL("restored derivatives", f.GetDerivatives(me, dx, nx));
    printf("same derivatives: %d\n", same(dx0, dx, nx));
    CALL("enter event again", f.EnterEventMode(me));
    CALL("deserialize", f.DeSerializeFMUstate(me, bytes, size, &copy));
    CALL("set deserialized", f.SetFMUstate(me, copy));
    CALL("deserialized CompletedIntegratorStep",
         f.CompletedIntegratorStep(me, fmi2True, &asked, &terminate));
    CALL("deserialized states", f.GetContinuousStates(me, x, nx));
    printf("restored: %d\n", same(x, x0, nx));

    /* the Co-Simulation instance: no Model Exchange, and no Model Exchange state */
    CALL("cs SetTime", f.SetTime(cs, 0.0));
    CALL("cs GetNominals", f.GetNominalsOfContinuousStates(cs, values, nx));
    CALL("cs setup", f.SetupExperiment(cs, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CALL("cs enter", f.EnterInitializationMode(cs));
    CALL("cs GetContinuousStates", f.GetContinuousStates(cs, values, nx));
    CALL("cs GetEventIndicators", f.GetEventIndicators(cs, values, nz));
    CALL("cs exit", f.ExitInitializationMode(cs));
    CALL("cs GetDerivatives", f.GetDerivatives(cs, values, nx));
    CALL("cs SetContinuousStates", f.SetContinuousStates(cs, x0, nx));
    CALL("cs EnterEventMode", f.EnterEventMode(cs));
    CALL("cs NewDiscreteStates", f.NewDiscreteStates(cs, &info));
    CALL("cs EnterContinuousTimeMode", f.EnterContinuousTimeMode(cs));
    CALL("cs CompletedIntegratorStep", f.CompletedIntegratorStep(cs, fmi2True, &asked, &terminate));
    CALL("cs deserialize", f.DeSerializeFMUstate(cs, bytes, size, &cs_state));
    CALL("cs SetFMUstate", f.SetFMUstate(cs, state));
    CALL("cs DoStep", f.DoStep(cs, 0.0, 1e-3, fmi2True));
    CALL("cs get state", f.GetFMUstate(cs, &cs_state));
    CALL("me SetFMUstate cs", f.SetFMUstate(me, cs_state));
    CALL("me CompletedIntegratorStep after cs state",
         f.CompletedIntegratorStep(me, fmi2True, &asked, &terminate));

    /* fmi2Reset: instantiated again, and Model Exchange again */
    CALL("reset", f.Reset(me));
    CALL("reset SetTime", f.SetTime(me, 0.0));
    CALL("reset setup", f.SetupExperiment(me, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CALL("reset enter", f.EnterInitializationMode(me));
    CALL("reset exit", f.ExitInitializationMode(me));
    CALL("reset NewDiscreteStates", f.NewDiscreteStates(me, &info));
    CALL("reset continuous", f.EnterContinuousTimeMode(me));
    CALL("reset states", f.GetContinuousStates(me, x, nx));
    printf("restarted: %d\n", same(x, x0, nx));

    CALL("terminate", f.Terminate(me));
    CALL("free state", f.FreeFMUstate(me, &state));
    CALL("free copy", f.FreeFMUstate(me, &copy));
    CALL("cs free state", f.FreeFMUstate(cs, &cs_state));
    free(bytes);
    f.FreeInstance(me);
    CALL("cs terminate", f.Terminate(cs));
    f.FreeInstance(cs);
    return 0;
}

int main(int argc, char **argv)
{
    char path[PATH_MAX];
    void *lib;
    int result;

    if (argc < 7) {
        fprintf(stderr, "usage: %s <fmu dir> <modelIdentifier> <guid> <nx> <nz> <scenario> "
                "[arguments]\n", argv[0]);
        return 1;
    }
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    guid = argv[3];
    nx = (size_t)strtoul(argv[4], NULL, 10);
    nz = (size_t)strtoul(argv[5], NULL, 10);
    if (nx >= MAX_VALUES || nz >= MAX_VALUES) {
        fprintf(stderr, "at most %d states and indicators\n", MAX_VALUES - 1);
        return 1;
    }
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
        return 1;
    }
    load_functions(lib);
    if (strcmp(argv[6], "run") == 0) {
        result = run(argc - 7, argv + 7);
    } else if (strcmp(argv[6], "refusals") == 0) {
        result = refusals();
    } else {
        fprintf(stderr, "unknown scenario %s\n", argv[6]);
        return 1;
    }
    if (result == 0)
        printf("host done\n");
    return result;
}
