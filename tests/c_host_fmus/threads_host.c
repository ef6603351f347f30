/*
 * threads_host.c - a C importer that cold-starts several FMUs at once, one
 * thread each, used by tests/test_host_boundary.py under `env -i`.
 *
 * usage: threads_host <serial|threads> <dir> <modelIdentifier> <guid> <vr> [<dir> ...]
 *
 * Per FMU (groups of four arguments): dlopen its binary, then, released
 * together by a barrier in "threads" mode or one after the other in
 * "serial" mode: fmi2Instantiate, initialisation, three fmi2DoStep of 1 ms
 * and fmi2GetReal of <vr>.  Prints "<modelIdentifier> <vr>=<value>" (%.17g)
 * per FMU in argument order and "host done".  Exit status 0 when every call
 * returned fmi2OK, 1 otherwise.  It links libdl and libpthread only.
 */
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_FMUS 8

typedef struct {
    const char *dir, *identifier, *guid;
    fmi2ValueReference vr;
    void *lib;
    fmi2Real value;
    int ok;
} Job;

static pthread_barrier_t barrier;
static int use_barrier;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    (void)category;
    fprintf(stderr, "[log %d %s] %s\n", (int)status, instance ? instance : "?", message);
}

static void *run(void *argument)
{
    Job *job = argument;
    char uri[PATH_MAX + 32];
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    int i;
#define LOAD(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(job->lib, "fmi2" #name)
    LOAD(Instantiate); LOAD(SetupExperiment); LOAD(EnterInitializationMode);
    LOAD(ExitInitializationMode); LOAD(DoStep); LOAD(GetReal); LOAD(Terminate);
    LOAD(FreeInstance);
#undef LOAD
    snprintf(uri, sizeof uri, "file://%s/resources", job->dir);
    if (use_barrier)
        pthread_barrier_wait(&barrier);
    c = Instantiate(job->identifier, fmi2CoSimulation, job->guid, uri, &callbacks, fmi2False,
                    fmi2False);
    if (c == NULL)
        return NULL;
    if (SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK
        || EnterInitializationMode(c) != fmi2OK || ExitInitializationMode(c) != fmi2OK)
        return NULL;
    for (i = 0; i < 3; i++)
        if (DoStep(c, i * 1e-3, 1e-3, fmi2True) != fmi2OK)
            return NULL;
    if (GetReal(c, &job->vr, 1, &job->value) != fmi2OK || Terminate(c) != fmi2OK)
        return NULL;
    FreeInstance(c);
    job->ok = 1;
    return NULL;
}

int main(int argc, char **argv)
{
    Job jobs[MAX_FMUS];
    pthread_t threads[MAX_FMUS];
    int n = (argc - 2) / 4, i, failed = 0;
    char path[PATH_MAX + 64];

    if (argc < 6 || (argc - 2) % 4 != 0 || n > MAX_FMUS) {
        fprintf(stderr, "usage: threads_host <serial|threads> <dir> <id> <guid> <vr> ...\n");
        return 1;
    }
    use_barrier = strcmp(argv[1], "threads") == 0;
    pthread_barrier_init(&barrier, NULL, (unsigned)n);
    for (i = 0; i < n; i++) {
        memset(&jobs[i], 0, sizeof jobs[i]);
        jobs[i].dir = argv[2 + 4 * i];
        jobs[i].identifier = argv[3 + 4 * i];
        jobs[i].guid = argv[4 + 4 * i];
        jobs[i].vr = (fmi2ValueReference)strtoul(argv[5 + 4 * i], NULL, 10);
        snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", jobs[i].dir, jobs[i].identifier);
        jobs[i].lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (jobs[i].lib == NULL) {
            fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
            return 1;
        }
    }
    for (i = 0; i < n; i++) {
        if (use_barrier)
            pthread_create(&threads[i], NULL, run, &jobs[i]);
        else
            run(&jobs[i]);
    }
    for (i = 0; use_barrier && i < n; i++)
        pthread_join(threads[i], NULL);
    for (i = 0; i < n; i++) {
        if (jobs[i].ok)
            printf("%s %u=%.17g\n", jobs[i].identifier, (unsigned)jobs[i].vr, jobs[i].value);
        else
            failed = 1;
    }
    printf("host done\n");
    return failed;
}
