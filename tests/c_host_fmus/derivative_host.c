/*
 * derivative_host.c - a C importer that asks a real FMU for its partial
 * derivatives (fmi2GetDirectionalDerivative), used by
 * tests/test_directional_derivatives.py (run under `env -i`, like
 * fmu_host.c, and linked with nothing but libdl).
 *
 * usage: derivative_host <extracted FMU dir> <modelIdentifier> <guid> <operation>...
 *
 * The operations run in order on one instance, each printing one line
 * "<operation>: <status>" (and what it reads), the FMU's log messages as
 * "[log <status>] <text>" lines in between, and "host done" at the end:
 *
 *   real:<vr>=<value>        fmi2SetReal
 *   integer:<vr>=<value>     fmi2SetInteger
 *   init                     fmi2SetupExperiment, fmi2EnterInitializationMode
 *   exit                     fmi2ExitInitializationMode
 *   step:<h>                 fmi2DoStep from the current time
 *   jacobian:<unknowns>:<knowns>
 *       one fmi2GetDirectionalDerivative per known (comma-separated value
 *       references) with the seed 1 on it, prints "J <unknown> <known> <value>"
 *   derivative:<unknowns>:<knowns>:<seeds>
 *       one call (lists may be empty; "nan" is a seed too) into a buffer
 *       filled with -12345, printed after it
 *   nulls:<unknown>:<known>
 *       the call with each pointer NULL in turn (nUnknown = nKnown = 1), with
 *       NULL arrays of length 0 (prints the derivative for no known), and
 *       with nUnknown, nKnown = 1 << 30
 *
 * Values are printed with %.17g, so they read back bit-exactly.  Exit status
 * 0 unless the host itself could not run (1), or the instance could not be
 * made (2).
 */
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host_common.h"

#define MAX_REFS 256
#define UNWRITTEN -12345.0

static void *lib;

/* Comma-separated value references into refs; returns how many. */
static size_t parse_refs(const char *text, fmi2ValueReference refs[])
{
    size_t n = 0;
    char *end;
    while (*text != '\0' && *text != ':' && n < MAX_REFS) {
        refs[n++] = (fmi2ValueReference)strtoul(text, &end, 10);
        text = *end == ',' ? end + 1 : end;
    }
    return n;
}

/* Comma-separated reals; returns how many. */
static size_t parse_reals(const char *text, fmi2Real values[])
{
    size_t n = 0;
    char *end;
    while (*text != '\0' && n < MAX_REFS) {
        values[n++] = strtod(text, &end);
        text = *end == ',' ? end + 1 : end;
    }
    return n;
}

static void report(const char *operation, fmi2Status status)
{
    printf("%s: %d\n", operation, (int)status);
    fflush(stdout);
}

static void jacobian(fmi2Component c, const char *operation, const char *arguments)
{
    fmi2ValueReference unknowns[MAX_REFS], knowns[MAX_REFS];
    fmi2Real derivatives[MAX_REFS], seed = 1.0;
    const char *colon = strchr(arguments, ':');
    size_t n_unknown = parse_refs(arguments, unknowns), n_known, i, j;
    fmi2Status worst = fmi2OK;
    if (colon == NULL) {
        fprintf(stderr, "bad operation %s\n", operation);
        exit(1);
    }
    n_known = parse_refs(colon + 1, knowns);
    for (j = 0; j < n_known; j++) {
        fmi2Status status = f.GetDirectionalDerivative(c, unknowns, n_unknown, &knowns[j], 1, &seed,
                                                       derivatives);
        if (status > worst)
            worst = status;
        for (i = 0; i < n_unknown && status == fmi2OK; i++)
            printf("J %u %u %.17g\n", (unsigned)unknowns[i], (unsigned)knowns[j], derivatives[i]);
    }
    report(operation, worst);
}

static void derivative(fmi2Component c, const char *operation, const char *arguments)
{
    fmi2ValueReference unknowns[MAX_REFS], knowns[MAX_REFS];
    fmi2Real seeds[MAX_REFS], derivatives[MAX_REFS];
    const char *first = strchr(arguments, ':'), *second = first ? strchr(first + 1, ':') : NULL;
    size_t n_unknown, n_known, i;
    fmi2Status status;
    if (second == NULL) {
        fprintf(stderr, "bad operation %s\n", operation);
        exit(1);
    }
    n_unknown = parse_refs(arguments, unknowns);
    n_known = parse_refs(first + 1, knowns);
    if (parse_reals(second + 1, seeds) != n_known) {
        fprintf(stderr, "bad seeds in %s\n", operation);
        exit(1);
    }
    for (i = 0; i < MAX_REFS; i++)
        derivatives[i] = UNWRITTEN;
    status = f.GetDirectionalDerivative(c, unknowns, n_unknown, knowns, n_known, seeds,
                                        derivatives);
    printf("%s: %d", operation, (int)status);
    for (i = 0; i < n_unknown; i++)
        printf(" %.17g", derivatives[i]);
    printf("\n");
    fflush(stdout);
}

static void nulls(fmi2Component c, const char *arguments)
{
    fmi2ValueReference unknown, known;
    fmi2Real seed = 1.0, value = UNWRITTEN;
    const fmi2ValueReference *u = &unknown, *k = &known;
    const size_t huge = (size_t)1 << 30;
    const char *colon = strchr(arguments, ':');
    fmi2Status status;
    if (colon == NULL || parse_refs(arguments, &unknown) != 1
        || parse_refs(colon + 1, &known) != 1) {
        fprintf(stderr, "bad nulls:%s\n", arguments);
        exit(1);
    }
    report("NULL vUnknown_ref", f.GetDirectionalDerivative(c, NULL, 1, k, 1, &seed, &value));
    report("NULL vKnown_ref", f.GetDirectionalDerivative(c, u, 1, NULL, 1, &seed, &value));
    report("NULL dvKnown", f.GetDirectionalDerivative(c, u, 1, k, 1, NULL, &value));
    report("NULL dvUnknown", f.GetDirectionalDerivative(c, u, 1, k, 1, &seed, NULL));
    report("NULL empty arrays", f.GetDirectionalDerivative(c, NULL, 0, NULL, 0, NULL, NULL));
    status = f.GetDirectionalDerivative(c, u, 1, NULL, 0, NULL, &value);
    printf("NULL knowns none: %d %.17g\n", (int)status, value); /* 0: no known, no change */
    report("nUnknown 1 << 30", f.GetDirectionalDerivative(c, u, huge, k, 1, &seed, &value));
    report("nKnown 1 << 30", f.GetDirectionalDerivative(c, u, 1, k, huge, &seed, &value));
}

int main(int argc, char **argv)
{
    char path[PATH_MAX], uri[PATH_MAX + 16];
    const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    double now = 0.0;
    int k;

    if (argc < 4) {
        fprintf(stderr, "usage: %s <fmu dir> <modelIdentifier> <guid> <operation>...\n", argv[0]);
        return 1;
    }
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "cannot load %s: %s\n", path, dlerror());
        return 1;
    }
    load_functions(lib);
    c = f.Instantiate("derivatives", fmi2CoSimulation, argv[3], uri, &callbacks, fmi2False,
                      fmi2False);
    if (c == NULL)
        return 2;
    for (k = 4; k < argc; k++) {
        const char *operation = argv[k];
        if (strncmp(operation, "real:", 5) == 0 || strncmp(operation, "integer:", 8) == 0) {
            const char *equals = strchr(operation, '=');
            fmi2ValueReference vr =
                (fmi2ValueReference)strtoul(strchr(operation, ':') + 1, NULL, 10);
            if (equals == NULL) {
                fprintf(stderr, "bad operation %s\n", operation);
                return 1;
            }
            if (operation[0] == 'r') {
                fmi2Real value = strtod(equals + 1, NULL);
                report(operation, f.SetReal(c, &vr, 1, &value));
            } else {
                fmi2Integer value = (fmi2Integer)strtol(equals + 1, NULL, 10);
                report(operation, f.SetInteger(c, &vr, 1, &value));
            }
        } else if (strcmp(operation, "init") == 0) {
            report("setup", f.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
            report(operation, f.EnterInitializationMode(c));
        } else if (strcmp(operation, "exit") == 0) {
            report(operation, f.ExitInitializationMode(c));
        } else if (strncmp(operation, "step:", 5) == 0) {
            double h = strtod(operation + 5, NULL);
            fmi2Status status = f.DoStep(c, now, h, fmi2True);
            if (status <= fmi2Warning)
                now += h;
            report(operation, status);
        } else if (strncmp(operation, "jacobian:", 9) == 0) {
            jacobian(c, operation, operation + 9);
        } else if (strncmp(operation, "derivative:", 11) == 0) {
            derivative(c, operation, operation + 11);
        } else if (strncmp(operation, "nulls:", 6) == 0) {
            nulls(c, operation + 6);
        } else {
            fprintf(stderr, "unknown operation %s\n", operation);
            return 1;
        }
    }
    f.Terminate(c);
    f.FreeInstance(c);
    printf("host done\n");
    return 0;
}
