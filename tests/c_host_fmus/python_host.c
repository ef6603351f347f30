/*
 * python_host.c - a C host that embeds Python itself, then runs an FMU from
 * another thread; used by tests/test_host_boundary.py under `env -i`.
 *
 * usage: python_host <dir> <modelIdentifier> <guid> <vr> <python home>
 *
 * The main thread starts its own interpreter (Py_InitializeFromConfig with the
 * given home), records the id of its `sys` module, releases the GIL and starts a
 * second thread, which dlopen's the FMU's binary and runs fmi2Instantiate,
 * initialisation, three fmi2DoStep of 1 ms and fmi2GetReal of <vr>.  Then
 * the main thread takes the GIL again and checks that the FMU ran in the
 * host's interpreter (the same `sys` module) and imported its slave there.
 * Prints "<modelIdentifier> <vr>=<value>" (%.17g), "same interpreter" and
 * "host done"; exit status 0 when everything worked.
 */
#include <Python.h>

#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static const char *dir, *identifier, *guid;
static fmi2ValueReference vr;
static fmi2Real value;
static int ok;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    (void)category;
    fprintf(stderr, "[log %d %s] %s\n", (int)status, instance ? instance : "?", message);
}

static void *run(void *unused)
{
    char path[PATH_MAX + 64], uri[PATH_MAX + 32];
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    void *lib;
    int i;
    (void)unused;
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, identifier);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        return NULL;
    }
#define LOAD(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name)
    LOAD(Instantiate); LOAD(SetupExperiment); LOAD(EnterInitializationMode);
    LOAD(ExitInitializationMode); LOAD(DoStep); LOAD(GetReal); LOAD(FreeInstance);
#undef LOAD
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    c = Instantiate(identifier, fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (c == NULL || SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK
        || EnterInitializationMode(c) != fmi2OK || ExitInitializationMode(c) != fmi2OK)
        return NULL;
    for (i = 0; i < 3; i++)
        if (DoStep(c, i * 1e-3, 1e-3, fmi2True) != fmi2OK)
            return NULL;
    if (GetReal(c, &vr, 1, &value) != fmi2OK)
        return NULL;
    FreeInstance(c);
    ok = 1;
    return NULL;
}

int main(int argc, char **argv)
{
    pthread_t thread;
    PyThreadState *main_state;
    PyObject *modules, *sys_before;
    PyConfig config;
    int same = 0, slaves = 0;
    Py_ssize_t i = 0;
    PyObject *key, *module;

    if (argc != 6) {
        fprintf(stderr, "usage: python_host <dir> <modelIdentifier> <guid> <vr> <home>\n");
        return 1;
    }
    dir = argv[1];
    identifier = argv[2];
    guid = argv[3];
    vr = (fmi2ValueReference)strtoul(argv[4], NULL, 10);
    PyConfig_InitPythonConfig(&config);
    config.install_signal_handlers = 0;
    if (PyStatus_Exception(PyConfig_SetBytesString(&config, &config.home, argv[5]))
        || PyStatus_Exception(Py_InitializeFromConfig(&config))) {
        fprintf(stderr, "cannot start Python\n");
        return 1;
    }
    PyConfig_Clear(&config);
    sys_before = PyImport_ImportModule("sys");
    main_state = PyEval_SaveThread();

    pthread_create(&thread, NULL, run, NULL);
    pthread_join(thread, NULL);

    PyEval_RestoreThread(main_state);
    modules = PyImport_GetModuleDict();
    same = PyDict_GetItemString(modules, "sys") == sys_before;
    while (PyDict_Next(modules, &i, &key, &module)) /* the FMU's modules, imported here */
        slaves += strstr(PyUnicode_AsUTF8(key), "fmu_kit") != NULL;
    if (ok)
        printf("%s %u=%.17g\n", identifier, (unsigned)vr, value);
    if (same && slaves > 0)
        printf("same interpreter\n");
    printf("host done\n");
    return ok && same && slaves > 0 ? 0 : 1;
}
