/*
 * process_host.c - a C host for tests/test_host_process.py: what the FMU does
 * to the host's process over many instances, across fork(), and with the
 * callbacks a host passes.  Links nothing but libdl and libpthread; run with
 * an empty environment (`env -i`).
 *
 * usage: process_host <mode> <extracted FMU dir> <modelIdentifier> <guid> ...
 *
 *   cycles <warm-up> <n>   fmi2Instantiate and fmi2FreeInstance <warm-up>
 *                          times, then <n> times more; prints
 *                          "rss_growth_per_cycle=<bytes>" (resident set
 *                          size over the <n> cycles, from /proc/self/statm)
 *   fork <vr>              a thread instantiates, initialises and then calls
 *                          fmi2DoStep (1 ms) in a loop; the main thread forks
 *                          while it does; the child calls fmi2GetReal of <vr>
 *                          on that instance under alarm(20) and prints
 *                          "child: status <s> value <v>" (a hang ends it by
 *                          SIGALRM: exit status 142 in the parent's report)
 *   memory <MiB>           sets the address-space limit (setrlimit RLIMIT_AS)
 *                          to <MiB>, then fmi2Instantiate, and when that
 *                          gives an instance, 5 steps; prints "instance
 *                          NULL" or "instance created" and "steps <status>"
 *   memory-next <MiB> <dir> <modelIdentifier> <guid>
 *                          an instance of the first FMU starts Python; then
 *                          the limit is set <MiB> above what the process
 *                          maps and the second FMU (another folder) is
 *                          loaded and instantiated: "instance NULL" or
 *                          "instance created"
 *   callbacks <which>      fmi2Instantiate with the callbacks changed as
 *                          <which> says (no-allocate, no-free, all-null,
 *                          null-struct, or trapping: an allocateMemory and
 *                          a freeMemory that abort the process when called)
 *                          and prints "instance NULL" or "instance created"
 *                          (then fmi2FreeInstance)
 *
 * Messages of the FMU's logger go to stdout, "[log STATUS INSTANCE
 * CATEGORY] text" (host_common.h).
 */
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "host_common.h"

static fmi2InstantiateTYPE *Instantiate;
static fmi2FreeInstanceTYPE *FreeInstance;
static fmi2SetupExperimentTYPE *SetupExperiment;
static fmi2EnterInitializationModeTYPE *EnterInitializationMode;
static fmi2ExitInitializationModeTYPE *ExitInitializationMode;
static fmi2DoStepTYPE *DoStep;
static fmi2GetRealTYPE *GetReal;

static char uri[PATH_MAX + 16];
static const char *guid;
static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static long resident_bytes(void)
{
    long size = 0, resident = 0;
    FILE *statm = fopen("/proc/self/statm", "r");
    if (statm == NULL)
        return -1;
    if (fscanf(statm, "%ld %ld", &size, &resident) != 2)
        resident = -1;
    fclose(statm);
    return resident * sysconf(_SC_PAGESIZE);
}

static int limit_address_space(long bytes)
{
    struct rlimit limit = {(rlim_t)bytes, (rlim_t)bytes};
    if (setrlimit(RLIMIT_AS, &limit) != 0) {
        perror("setrlimit");
        return 0;
    }
    return 1;
}

static fmi2Component instance_or_null(const char *name)
{
    fmi2Component c = Instantiate(name, fmi2CoSimulation, guid, uri, &callbacks, fmi2False,
                                  fmi2False);
    printf(c == NULL ? "instance NULL\n" : "instance created\n");
    fflush(stdout);
    return c;
}

/* fmi2Instantiate under an address-space limit of `mib` MiB, then 5 steps. */
static int under_limit(long mib)
{
    fmi2Component c;
    fmi2Status status = fmi2OK;
    int k;
    if (!limit_address_space(mib << 20))
        return 1;
    c = instance_or_null("memory");
    if (c == NULL)
        return 0;
    status = SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    if (status <= fmi2Warning)
        status = EnterInitializationMode(c);
    if (status <= fmi2Warning)
        status = ExitInitializationMode(c);
    for (k = 0; k < 5 && status <= fmi2Warning; k++)
        status = DoStep(c, k * 1e-3, 1e-3, fmi2True);
    printf("steps %d\n", (int)status);
    FreeInstance(c);
    return 0;
}

/* An instance of this FMU, then the FMU in `dir` under a limit `mib` MiB above what is mapped. */
static int next_under_limit(long mib, const char *dir, const char *identifier, const char *next_guid)
{
    char path[PATH_MAX], next_uri[PATH_MAX + 16];
    fmi2InstantiateTYPE *instantiate_next;
    fmi2Component first = instance_or_null("first"), c;
    long size = 0;
    FILE *statm = fopen("/proc/self/statm", "r");
    void *next;
    if (first == NULL || statm == NULL || fscanf(statm, "%ld", &size) != 1)
        return 1;
    fclose(statm);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, identifier);
    snprintf(next_uri, sizeof next_uri, "file://%s/resources", dir);
    if (!limit_address_space(size * sysconf(_SC_PAGESIZE) + (mib << 20)))
        return 1;
    if ((next = dlopen(path, RTLD_NOW | RTLD_LOCAL)) == NULL) {
        printf("dlopen of the second FMU failed: %s\n", dlerror());
        return 0;
    }
    *(void **)&instantiate_next = load_function(next, "fmi2Instantiate");
    c = instantiate_next("memory", fmi2CoSimulation, next_guid, next_uri, &callbacks, fmi2False,
                         fmi2False);
    printf(c == NULL ? "instance NULL\n" : "instance created\n");
    return 0;
}

static int cycle(long count)
{
    long k;
    for (k = 0; k < count; k++) {
        fmi2Component c = Instantiate("cycle", fmi2CoSimulation, guid, uri, &callbacks, fmi2False,
                                      fmi2False);
        if (c == NULL) {
            printf("instantiate returned NULL at cycle %ld\n", k);
            return 0;
        }
        FreeInstance(c);
    }
    return 1;
}

static fmi2Component stepped;
static volatile int started;

static void *step_forever(void *unused)
{
    double t = 0.0;
    (void)unused;
    stepped = Instantiate("stepping", fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (stepped == NULL || SetupExperiment(stepped, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK
        || EnterInitializationMode(stepped) != fmi2OK || ExitInitializationMode(stepped) != fmi2OK) {
        printf("thread: cannot initialise\n");
        exit(1);
    }
    for (;;) {
        started = 1;
        if (DoStep(stepped, t, 1e-3, fmi2True) > fmi2Warning) {
            printf("thread: fmi2DoStep failed\n");
            exit(1);
        }
        t += 1e-3;
    }
    return NULL;
}

static int fork_while_stepping(fmi2ValueReference vr)
{
    pthread_t thread;
    pid_t child;
    int status = 0;
    if (pthread_create(&thread, NULL, step_forever, NULL) != 0)
        return 1;
    while (!started)
        usleep(1000);
    usleep(20000);
    fflush(stdout);
    child = fork();
    if (child == 0) {
        fmi2Real value = -1.0;
        fmi2Status result;
        alarm(20);
        result = GetReal(stepped, &vr, 1, &value);
        printf("child: status %d value %.17g\n", (int)result, value);
        fflush(stdout);
        _exit(0);
    }
    if (child < 0 || waitpid(child, &status, 0) != child)
        return 1;
    if (WIFSIGNALED(status))
        printf("child: killed by signal %d\n", WTERMSIG(status));
    else
        printf("child: exit status %d\n", WEXITSTATUS(status));
    fflush(stdout);
    _exit(0); /* the stepping thread is still inside the FMU */
}

static void *trap_allocate(size_t n, size_t size)
{
    (void)n;
    (void)size;
    printf("allocateMemory called\n");
    fflush(stdout);
    abort();
}

static void trap_free(void *object)
{
    (void)object;
    printf("freeMemory called\n");
    fflush(stdout);
    abort();
}

static int instantiate_with(const char *which)
{
    fmi2CallbackFunctions trapping = {logger, trap_allocate, trap_free, NULL, NULL};
    fmi2CallbackFunctions no_allocate = {logger, NULL, free, NULL, NULL};
    fmi2CallbackFunctions no_free = {logger, calloc, NULL, NULL, NULL};
    fmi2CallbackFunctions all_null = {NULL, NULL, NULL, NULL, NULL};
    const fmi2CallbackFunctions *given;
    fmi2Component c;
    if (strcmp(which, "no-allocate") == 0)
        given = &no_allocate;
    else if (strcmp(which, "no-free") == 0)
        given = &no_free;
    else if (strcmp(which, "all-null") == 0)
        given = &all_null;
    else if (strcmp(which, "null-struct") == 0)
        given = NULL;
    else if (strcmp(which, "trapping") == 0)
        given = &trapping;
    else
        return 1;
    c = Instantiate("callbacks", fmi2CoSimulation, guid, uri, given, fmi2False, fmi2False);
    printf(c == NULL ? "instance NULL\n" : "instance created\n");
    if (c != NULL)
        FreeInstance(c);
    return 0;
}

int main(int argc, char **argv)
{
    char path[PATH_MAX];
    void *lib;
    if (argc < 6) {
        fprintf(stderr, "usage: %s <mode> <fmu dir> <modelIdentifier> <guid> ...\n", argv[0]);
        return 1;
    }
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[2], argv[3]);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[2]);
    guid = argv[4];
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 1;
    }
    *(void **)&Instantiate = load_function(lib, "fmi2Instantiate");
    *(void **)&FreeInstance = load_function(lib, "fmi2FreeInstance");
    *(void **)&SetupExperiment = load_function(lib, "fmi2SetupExperiment");
    *(void **)&EnterInitializationMode = load_function(lib, "fmi2EnterInitializationMode");
    *(void **)&ExitInitializationMode = load_function(lib, "fmi2ExitInitializationMode");
    *(void **)&DoStep = load_function(lib, "fmi2DoStep");
    *(void **)&GetReal = load_function(lib, "fmi2GetReal");

    if (strcmp(argv[1], "cycles") == 0 && argc == 7) {
        long before;
        long n = strtol(argv[6], NULL, 10);
        if (!cycle(strtol(argv[5], NULL, 10)))
            return 1;
        before = resident_bytes();
        if (!cycle(n))
            return 1;
        printf("rss_growth_per_cycle=%.1f\n", (double)(resident_bytes() - before) / (double)n);
        return 0;
    }
    if (strcmp(argv[1], "fork") == 0 && argc == 6)
        return fork_while_stepping((fmi2ValueReference)strtoul(argv[5], NULL, 10));
    if (strcmp(argv[1], "memory") == 0 && argc == 6)
        return under_limit(strtol(argv[5], NULL, 10));
    if (strcmp(argv[1], "memory-next") == 0 && argc == 9)
        return next_under_limit(strtol(argv[5], NULL, 10), argv[6], argv[7], argv[8]);
    if (strcmp(argv[1], "callbacks") == 0 && argc == 6)
        return instantiate_with(argv[5]);
    fprintf(stderr, "bad arguments\n");
    return 1;
}
