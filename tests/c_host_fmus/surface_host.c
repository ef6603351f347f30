/*
 * surface_host.c - a C importer that calls the FMI 2.0 surface of a real FMU
 * the way a careless or hostile host would, used by tests/test_fmi_surface.py
 * (run under `env -i`, like fmu_host.c, and linked with nothing but libdl).
 *
 * usage: surface_host <extracted FMU dir> <modelIdentifier> <guid> <scenario> [arguments]
 *
 * Scenarios (each prints one "<label>: <result>" line per call, the FMU's
 * log messages as "[log <status> <instance> <category>] <text>" lines in
 * between, and "host done" at the end):
 *
 *   instantiate <other resources dir>
 *       fmi2Instantiate with a NULL instanceName, a NULL fmuGUID, a wrong
 *       fmuGUID, another FMU's resources, NULL functions, a NULL logger and a
 *       NULL fmuResourceLocation; result "NULL" or "instance" (an instance is
 *       initialised, stepped once and freed, each status printed)
 *   nulls
 *       every fmi2 function of an initialised instance with a NULL pointer
 *       argument; result the status
 *   nvr <limit> <Real output vr> <Real input vr>
 *       every function with an array length: `limit` values (accepted), one
 *       more than `limit`, SIZE_MAX / sizeof(double) and SIZE_MAX
 *   types <vr>
 *       fmi2Get/SetBoolean and fmi2Get/SetString of `vr` and of no variable
 *   status
 *       every status inquiry with every status kind (and one that is none)
 *   state
 *       a serialised FMU state with each bit flipped in turn, deserialised;
 *       prints "flipped: <refused> of <tried> refused, <accepted> accepted,
 *       <fatal> fatal" and the worst status
 *   sizes
 *       fmi2SerializeFMUstate into buffers of N - 1, N / 2, 13 and N + 100
 *       bytes (N from fmi2SerializedFMUstateSize), each in a larger buffer
 *       of canary bytes ("untouched <label>: yes" when none changed), and
 *       fmi2DeSerializeFMUstate of the good bytes cut or padded to those
 *       sizes with the checksum made right again; then the good ones
 *   time
 *       fmi2SetupExperiment of a fresh instance with a start that is NaN or
 *       inf, a stop that is NaN, inf or before the start, a tolerance that is
 *       NaN or negative, then start 2 s; fmi2DoStep at points that go back
 *       (0, -5), jump (100) or are NaN, at 2 s but rounded, then ten steps
 *       at accumulated and at multiplied points; "last time <label>: <t>"
 *       (fmi2LastSuccessfulTime) after each; a step whose end overflows
 *   names <Real input vr>
 *       instance names that are not UTF-8 ("Motor_\xe4", "\xff", "\xc0\xaf",
 *       "\xed\xa0\x80"): each instantiated, initialised, given NaN for the
 *       input (a refusal the slave logs) and stepped; "<label>: NULL" or
 *       "<label>: instance" and each status
 *   registry
 *       pointers that are not states the instance issued, to every FMU-state
 *       function: the state itself where its address is expected (as fmusim
 *       passes it to fmi2FreeFMUstate), garbage, a freed state, another
 *       instance's state; then the good state is set and freed
 *
 * Every scenario but "instantiate" ends with an fmi2DoStep ("final step")
 * of the same instance, to show that it goes on.  Exit status 0 unless the
 * host itself could not run (1), or the first instance could not be made (2).
 */
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host_common.h"

static void *lib;

static const char *guid;
static char uri[PATH_MAX + 16];
static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void report(const char *label, fmi2Status status)
{
    printf("%s: %d\n", label, (int)status);
    fflush(stdout);
}

/* Says which call comes next, so that its log messages can be told apart. */
static void announce(const char *label)
{
    printf("call %s\n", label);
    fflush(stdout);
}

#define CALL(label, call)         \
    do {                          \
        announce(label);          \
        report(label, (call));    \
    } while (0)

static double h = 1e-3;
static double now = 0.0; /* the next communication point */

static fmi2Status step(fmi2Component c)
{
    fmi2Status status = f.DoStep(c, now, h, fmi2True);
    if (status <= fmi2Warning)
        now += h;
    return status;
}

/* Set up, initialise; NULL if fmi2Instantiate refused. */
static fmi2Component initialised(const char *name, const fmi2CallbackFunctions *functions,
                                 const char *resource_uri)
{
    fmi2Component c = f.Instantiate(name, fmi2CoSimulation, guid, resource_uri, functions,
                                    fmi2False, fmi2False);
    if (c == NULL)
        return NULL;
    report("setup", f.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    report("enter", f.EnterInitializationMode(c));
    report("exit", f.ExitInitializationMode(c));
    return c;
}

static void try_instance(const char *label, const char *name, const char *fmu_guid,
                         const char *resource_uri, const fmi2CallbackFunctions *functions)
{
    fmi2Component c;
    fmi2ValueReference vr = 0;
    announce(label);
    c = f.Instantiate(name, fmi2CoSimulation, fmu_guid, resource_uri, functions, fmi2False,
                      fmi2False);
    printf("%s: %s\n", label, c ? "instance" : "NULL");
    fflush(stdout);
    if (c == NULL)
        return;
    report("setup", f.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    report("enter", f.EnterInitializationMode(c));
    report("exit", f.ExitInitializationMode(c));
    report("step", f.DoStep(c, 0.0, h, fmi2True));
    report("refused get", f.GetReal(c, &vr, 1, NULL)); /* no logger to tell: just the status */
    report("terminate", f.Terminate(c));
    f.FreeInstance(c);
}

static void scenario_instantiate(const char *other_resources)
{
    char other_uri[PATH_MAX + 16];
    fmi2CallbackFunctions no_logger = {NULL, calloc, free, NULL, NULL};
    snprintf(other_uri, sizeof other_uri, "file://%s", other_resources);
    try_instance("null instanceName", NULL, guid, uri, &callbacks);
    try_instance("null fmuGUID", "c_host", NULL, uri, &callbacks);
    try_instance("wrong fmuGUID", "c_host", "{00000000-0000-0000-0000-000000000000}", uri,
                 &callbacks);
    try_instance("other resources", "c_host", guid, other_uri, &callbacks);
    try_instance("null functions", "c_host", guid, uri, NULL);
    try_instance("null logger", "c_host", guid, uri, &no_logger);
    try_instance("null fmuResourceLocation", "c_host", guid, NULL, &callbacks);
    try_instance("good", "c_host", guid, uri, &callbacks);
}

static void scenario_nulls(fmi2Component c)
{
    fmi2ValueReference vr[1] = {0};
    fmi2Real real[1] = {0.0};
    fmi2Integer integer[1] = {0}, order[1] = {1};
    fmi2Boolean boolean[1] = {fmi2False};
    fmi2String string[1] = {NULL};
    fmi2String categories[1] = {NULL};
    fmi2FMUstate state = NULL, other = NULL;
    fmi2Byte buffer[16] = {0};
    size_t size = 0;

    report("get state", f.GetFMUstate(c, &state));
    CALL("GetReal vr", f.GetReal(c, NULL, 1, real));
    CALL("GetReal value", f.GetReal(c, vr, 1, NULL));
    CALL("SetReal vr", f.SetReal(c, NULL, 1, real));
    CALL("SetReal value", f.SetReal(c, vr, 1, NULL));
    CALL("GetInteger vr", f.GetInteger(c, NULL, 1, integer));
    CALL("GetInteger value", f.GetInteger(c, vr, 1, NULL));
    CALL("SetInteger vr", f.SetInteger(c, NULL, 1, integer));
    CALL("SetInteger value", f.SetInteger(c, vr, 1, NULL));
    CALL("GetBoolean vr", f.GetBoolean(c, NULL, 1, boolean));
    CALL("GetBoolean value", f.GetBoolean(c, vr, 1, NULL));
    CALL("SetBoolean vr", f.SetBoolean(c, NULL, 1, boolean));
    CALL("SetBoolean value", f.SetBoolean(c, vr, 1, NULL));
    CALL("GetString vr", f.GetString(c, NULL, 1, string));
    CALL("GetString value", f.GetString(c, vr, 1, NULL));
    CALL("SetString vr", f.SetString(c, NULL, 1, string));
    CALL("SetString value", f.SetString(c, vr, 1, NULL));
    CALL("SetDebugLogging categories", f.SetDebugLogging(c, fmi2True, 1, NULL));
    CALL("SetDebugLogging category", f.SetDebugLogging(c, fmi2False, 1, categories));
    CALL("GetFMUstate", f.GetFMUstate(c, NULL));
    CALL("SetFMUstate", f.SetFMUstate(c, NULL));
    CALL("FreeFMUstate", f.FreeFMUstate(c, NULL));
    CALL("FreeFMUstate of NULL", f.FreeFMUstate(c, &other));
    CALL("SerializedFMUstateSize state", f.SerializedFMUstateSize(c, NULL, &size));
    CALL("SerializedFMUstateSize size", f.SerializedFMUstateSize(c, state, NULL));
    CALL("SerializeFMUstate state", f.SerializeFMUstate(c, NULL, buffer, sizeof buffer));
    CALL("SerializeFMUstate buffer", f.SerializeFMUstate(c, state, NULL, sizeof buffer));
    CALL("DeSerializeFMUstate buffer", f.DeSerializeFMUstate(c, NULL, sizeof buffer, &other));
    CALL("DeSerializeFMUstate state", f.DeSerializeFMUstate(c, buffer, sizeof buffer, NULL));
    CALL("GetDirectionalDerivative unknowns",
         f.GetDirectionalDerivative(c, NULL, 1, vr, 1, real, real));
    CALL("GetDirectionalDerivative knowns",
         f.GetDirectionalDerivative(c, vr, 1, NULL, 1, real, real));
    CALL("GetDirectionalDerivative dvKnown",
         f.GetDirectionalDerivative(c, vr, 1, vr, 1, NULL, real));
    CALL("GetDirectionalDerivative dvUnknown",
         f.GetDirectionalDerivative(c, vr, 1, vr, 1, real, NULL));
    CALL("SetRealInputDerivatives vr", f.SetRealInputDerivatives(c, NULL, 1, order, real));
    CALL("SetRealInputDerivatives order", f.SetRealInputDerivatives(c, vr, 1, NULL, real));
    CALL("SetRealInputDerivatives value", f.SetRealInputDerivatives(c, vr, 1, order, NULL));
    CALL("GetRealOutputDerivatives vr", f.GetRealOutputDerivatives(c, NULL, 1, order, real));
    CALL("GetRealOutputDerivatives order", f.GetRealOutputDerivatives(c, vr, 1, NULL, real));
    CALL("GetRealOutputDerivatives value", f.GetRealOutputDerivatives(c, vr, 1, order, NULL));
    CALL("GetStatus", f.GetStatus(c, fmi2DoStepStatus, NULL));
    CALL("GetRealStatus", f.GetRealStatus(c, fmi2LastSuccessfulTime, NULL));
    CALL("GetIntegerStatus", f.GetIntegerStatus(c, fmi2DoStepStatus, NULL));
    CALL("GetBooleanStatus", f.GetBooleanStatus(c, fmi2Terminated, NULL));
    CALL("GetStringStatus", f.GetStringStatus(c, fmi2PendingStatus, NULL));
    CALL("NewDiscreteStates", f.NewDiscreteStates(c, NULL));
    CALL("CompletedIntegratorStep", f.CompletedIntegratorStep(c, fmi2True, NULL, NULL));
    CALL("GetDerivatives", f.GetDerivatives(c, NULL, 3));
    CALL("SetContinuousStates", f.SetContinuousStates(c, NULL, 3));
    report("free state", f.FreeFMUstate(c, &state));
}

static void scenario_nvr(fmi2Component c, size_t limit, fmi2ValueReference output,
                         fmi2ValueReference input)
{
    const size_t lengths[] = {limit, limit + 1, SIZE_MAX / sizeof(double), SIZE_MAX};
    const char *names[] = {"limit", "limit+1", "SIZE_MAX/8", "SIZE_MAX"};
    fmi2ValueReference *outputs = calloc(limit + 1, sizeof *outputs);
    fmi2ValueReference *inputs = calloc(limit + 1, sizeof *inputs);
    fmi2Real *reals = calloc(limit + 1, sizeof *reals);
    fmi2Integer *integers = calloc(limit + 1, sizeof *integers);
    fmi2Boolean *booleans = calloc(limit + 1, sizeof *booleans);
    fmi2String *strings = calloc(limit + 1, sizeof *strings);
    char label[128];
    size_t i, k;

    if (!outputs || !inputs || !reals || !integers || !booleans || !strings)
        exit(1);
    for (i = 0; i <= limit; i++) {
        outputs[i] = output;
        inputs[i] = input;
        reals[i] = 1.0;
        strings[i] = "";
    }
    for (k = 0; k < sizeof lengths / sizeof lengths[0]; k++) {
        size_t n = lengths[k];
#define NVR_CALL(name, call)                                       \
        snprintf(label, sizeof label, "%s %s", name, names[k]);    \
        CALL(label, call)
        NVR_CALL("GetReal", f.GetReal(c, outputs, n, reals));
        NVR_CALL("SetReal", f.SetReal(c, inputs, n, reals));
        if (k == 0)
            continue; /* the others have no variables of their own to take `limit` of */
        NVR_CALL("GetInteger", f.GetInteger(c, outputs, n, integers));
        NVR_CALL("SetInteger", f.SetInteger(c, inputs, n, integers));
        NVR_CALL("GetBoolean", f.GetBoolean(c, outputs, n, booleans));
        NVR_CALL("SetBoolean", f.SetBoolean(c, inputs, n, booleans));
        NVR_CALL("GetString", f.GetString(c, outputs, n, strings));
        NVR_CALL("SetString", f.SetString(c, inputs, n, strings));
        NVR_CALL("GetDirectionalDerivative",
                 f.GetDirectionalDerivative(c, outputs, n, inputs, 1, reals, reals));
        NVR_CALL("SetRealInputDerivatives",
                 f.SetRealInputDerivatives(c, inputs, n, integers, reals));
        NVR_CALL("GetRealOutputDerivatives",
                 f.GetRealOutputDerivatives(c, outputs, n, integers, reals));
#undef NVR_CALL
    }
    free(outputs);
    free(inputs);
    free(reals);
    free(integers);
    free(booleans);
    free(strings);
}

static void scenario_types(fmi2Component c, fmi2ValueReference vr)
{
    const fmi2ValueReference refs[3] = {vr, 4000000000u, vr};
    fmi2Boolean booleans[3] = {fmi2True, fmi2True, fmi2True};
    fmi2String strings[3] = {"a", "b", "c"};
    CALL("GetBoolean", f.GetBoolean(c, refs, 1, booleans));
    CALL("SetBoolean", f.SetBoolean(c, refs, 1, booleans));
    CALL("GetString", f.GetString(c, refs, 1, strings));
    CALL("SetString", f.SetString(c, refs, 1, strings));
    CALL("GetBoolean unknown", f.GetBoolean(c, refs + 1, 2, booleans));
    CALL("SetString unknown", f.SetString(c, refs + 1, 2, strings));
    CALL("GetBoolean none", f.GetBoolean(c, NULL, 0, NULL));
    CALL("SetBoolean none", f.SetBoolean(c, NULL, 0, NULL));
    CALL("GetString none", f.GetString(c, NULL, 0, NULL));
    CALL("SetString none", f.SetString(c, NULL, 0, NULL));
    printf("boolean value: %d\n", (int)booleans[0]);
}

static void scenario_status(fmi2Component c)
{
    const int kinds[] = {fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime,
                         fmi2Terminated, 99};
    const char *kind_names[] = {"DoStepStatus", "PendingStatus", "LastSuccessfulTime",
                                "Terminated", "99"};
    char label[128];
    size_t k;
    report("step", step(c));
    for (k = 0; k < sizeof kinds / sizeof kinds[0]; k++) {
        fmi2StatusKind kind = (fmi2StatusKind)kinds[k];
        fmi2Status status_value = fmi2Fatal;
        fmi2Real real_value = -1.0;
        fmi2Integer integer_value = -1;
        fmi2Boolean boolean_value = -1;
        fmi2String string_value = NULL;
#define STATUS_CALL(name, call)                                     \
        snprintf(label, sizeof label, "%s %s", name, kind_names[k]); \
        CALL(label, call)
        STATUS_CALL("GetStatus", f.GetStatus(c, kind, &status_value));
        STATUS_CALL("GetRealStatus", f.GetRealStatus(c, kind, &real_value));
        STATUS_CALL("GetIntegerStatus", f.GetIntegerStatus(c, kind, &integer_value));
        STATUS_CALL("GetBooleanStatus", f.GetBooleanStatus(c, kind, &boolean_value));
        STATUS_CALL("GetStringStatus", f.GetStringStatus(c, kind, &string_value));
#undef STATUS_CALL
        if (kinds[k] == fmi2LastSuccessfulTime)
            printf("last successful time: %.17g\n", real_value);
    }
}

static void scenario_state(fmi2Component c)
{
    fmi2FMUstate state = NULL, restored = NULL;
    fmi2Byte *good, *bad;
    size_t size = 0, i, refused = 0, accepted = 0, fatal = 0;
    fmi2Status worst = fmi2OK;
    int k;
    for (k = 0; k < 5; k++)
        report("step", step(c));
    report("get state", f.GetFMUstate(c, &state));
    report("size", f.SerializedFMUstateSize(c, state, &size));
    printf("serialized size: %zu\n", size);
    good = malloc(size);
    bad = malloc(size);
    if (good == NULL || bad == NULL)
        exit(1);
    report("serialize", f.SerializeFMUstate(c, state, good, size));
    for (i = 0; i < 8 * size; i++) {
        fmi2Status status;
        memcpy(bad, good, size);
        bad[i / 8] = (fmi2Byte)(bad[i / 8] ^ (1 << (i % 8)));
        status = f.DeSerializeFMUstate(c, bad, size, &restored);
        if (status > worst)
            worst = status;
        if (status == fmi2Error)
            refused++;
        else if (status == fmi2Fatal)
            fatal++;
        else
            accepted++;
        if (status <= fmi2Warning && restored != NULL)
            f.FreeFMUstate(c, &restored);
    }
    printf("flipped: %zu of %zu refused, %zu accepted, %zu fatal\n", refused, 8 * size,
           accepted, fatal);
    report("worst", worst);
    report("deserialize good", f.DeSerializeFMUstate(c, good, size, &restored));
    report("set good", f.SetFMUstate(c, restored));
    report("free restored", f.FreeFMUstate(c, &restored));
    report("free state", f.FreeFMUstate(c, &state));
    free(good);
    free(bad);
}

/* CRC-32 as zlib's crc32 (and the shim's), to seal cut or padded states. */
static uint32_t crc32_of(const fmi2Byte *data, size_t size)
{
    uint32_t crc = 0xFFFFFFFFu;
    size_t i;
    int k;
    for (i = 0; i < size; i++) {
        crc ^= (unsigned char)data[i];
        for (k = 0; k < 8; k++)
            crc = crc & 1 ? 0xEDB88320u ^ (crc >> 1) : crc >> 1;
    }
    return crc ^ 0xFFFFFFFFu;
}

static void scenario_sizes(fmi2Component c)
{
    fmi2FMUstate state = NULL, restored = NULL;
    fmi2Byte *good, *buffer;
    size_t size = 0, sizes[4], i, k;
    const char *labels[4] = {"N-1", "N/2", "13", "N+100"};
    char label[64];
    uint32_t crc;
    report("step", step(c));
    report("get state", f.GetFMUstate(c, &state));
    report("size", f.SerializedFMUstateSize(c, state, &size));
    sizes[0] = size - 1;
    sizes[1] = size / 2;
    sizes[2] = 13;
    sizes[3] = size + 100;
    good = calloc(size + 100, 1);
    buffer = malloc(size + 200);
    if (good == NULL || buffer == NULL)
        exit(1);
    for (k = 0; k < 4; k++) {
        int untouched = 1;
        memset(buffer, 0xAB, size + 200);
        snprintf(label, sizeof label, "serialize %s", labels[k]);
        CALL(label, f.SerializeFMUstate(c, state, buffer, sizes[k]));
        for (i = 0; i < size + 200; i++)
            untouched = untouched && (unsigned char)buffer[i] == 0xAB;
        printf("untouched %s: %s\n", labels[k], untouched ? "yes" : "no");
    }
    report("serialize good", f.SerializeFMUstate(c, state, good, size));
    for (k = 0; k < 4; k++) {
        memcpy(buffer, good, size + 100); /* N + 100: the good bytes and zeros */
        if (sizes[k] > 8) {
            crc = crc32_of(buffer + 8, sizes[k] - 8);
            for (i = 0; i < 4; i++)
                buffer[4 + i] = (fmi2Byte)((crc >> (8 * i)) & 0xFF);
        }
        snprintf(label, sizeof label, "deserialize %s", labels[k]);
        CALL(label, f.DeSerializeFMUstate(c, buffer, sizes[k], &restored));
        if (restored != NULL)
            f.FreeFMUstate(c, &restored);
    }
    report("deserialize good", f.DeSerializeFMUstate(c, good, size, &restored));
    report("set good", f.SetFMUstate(c, restored));
    report("free restored", f.FreeFMUstate(c, &restored));
    report("free state", f.FreeFMUstate(c, &state));
    free(good);
    free(buffer);
}

static void last_time(fmi2Component c, const char *label)
{
    fmi2Real value = -1.0;
    fmi2Status status = f.GetRealStatus(c, fmi2LastSuccessfulTime, &value);
    printf("last time %s: %.17g (%d)\n", label, value, (int)status);
}

static void scenario_time(void)
{
    const double nan = strtod("nan", NULL), inf = strtod("inf", NULL);
    const double start = 2.0, h = 0.1;
    double t = start;
    char label[64];
    int k;
    fmi2Component d = f.Instantiate("timed", fmi2CoSimulation, guid, uri, &callbacks, fmi2False,
                                    fmi2False), e;
    if (d == NULL)
        exit(1);
    CALL("setup start NaN", f.SetupExperiment(d, fmi2False, 0.0, nan, fmi2False, 0.0));
    CALL("setup start inf", f.SetupExperiment(d, fmi2False, 0.0, inf, fmi2False, 0.0));
    CALL("setup stop NaN", f.SetupExperiment(d, fmi2False, 0.0, start, fmi2True, nan));
    CALL("setup stop inf", f.SetupExperiment(d, fmi2False, 0.0, start, fmi2True, inf));
    CALL("setup stop before start", f.SetupExperiment(d, fmi2False, 0.0, start, fmi2True, 1.5));
    CALL("setup tolerance NaN", f.SetupExperiment(d, fmi2True, nan, start, fmi2False, 0.0));
    CALL("setup tolerance negative", f.SetupExperiment(d, fmi2True, -1e-6, start, fmi2False, 0.0));
    CALL("setup", f.SetupExperiment(d, fmi2True, 1e-6, start, fmi2True, 10.0));
    report("enter", f.EnterInitializationMode(d));
    report("exit", f.ExitInitializationMode(d));
    last_time(d, "start");
    CALL("step back to 0", f.DoStep(d, 0.0, h, fmi2True));
    last_time(d, "back to 0");
    CALL("step back to -5", f.DoStep(d, -5.0, h, fmi2True));
    CALL("step jump to 100", f.DoStep(d, 100.0, h, fmi2True));
    last_time(d, "jump to 100");
    CALL("step NaN", f.DoStep(d, nan, h, fmi2True));
    last_time(d, "NaN");
    CALL("step start rounded", f.DoStep(d, start * (1.0 + 1e-12), h, fmi2True));
    t = start * (1.0 + 1e-12) + h;
    for (k = 0; k < 10; k++) {
        snprintf(label, sizeof label, "step accumulated %d", k);
        CALL(label, f.DoStep(d, t, h, fmi2True));
        t += h;
    }
    for (k = 11; k < 21; k++) {
        snprintf(label, sizeof label, "step multiplied %d", k);
        CALL(label, f.DoStep(d, start + k * h, h, fmi2True));
    }
    last_time(d, "after the steps");
    CALL("step tiny", f.DoStep(d, start + 21 * h, 5e-324, fmi2True));
    report("terminate timed", f.Terminate(d));
    f.FreeInstance(d);

    e = f.Instantiate("late", fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (e == NULL)
        exit(1);
    report("setup late", f.SetupExperiment(e, fmi2False, 0.0, 1.5e308, fmi2False, 0.0));
    report("enter late", f.EnterInitializationMode(e));
    report("exit late", f.ExitInitializationMode(e));
    CALL("step beyond the doubles", f.DoStep(e, 1.5e308, 1e308, fmi2True));
    last_time(e, "late");
    f.FreeInstance(e);
}

static void scenario_names(fmi2ValueReference input)
{
    const char *names[4] = {"Motor_\xe4", "\xff", "\xc0\xaf", "\xed\xa0\x80"};
    const char *labels[4] = {"latin-1", "ff", "overlong", "surrogate"};
    const fmi2Real nan = strtod("nan", NULL);
    char label[64];
    int k;
    for (k = 0; k < 4; k++) {
        fmi2Component d;
        snprintf(label, sizeof label, "instantiate %s", labels[k]);
        announce(label);
        d = f.Instantiate(names[k], fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
        printf("%s: %s\n", label, d ? "instance" : "NULL");
        fflush(stdout);
        if (d == NULL)
            continue;
        report("setup", f.SetupExperiment(d, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        report("enter", f.EnterInitializationMode(d));
        report("exit", f.ExitInitializationMode(d));
        report("step", f.DoStep(d, 0.0, h, fmi2True));
        snprintf(label, sizeof label, "set NaN %s", labels[k]);
        CALL(label, f.SetReal(d, &input, 1, &nan));
        snprintf(label, sizeof label, "step again %s", labels[k]);
        CALL(label, f.DoStep(d, h, h, fmi2True)); /* refused: the error state (a shim message) */
        f.FreeInstance(d);
    }
}

static void scenario_registry(fmi2Component c)
{
    fmi2FMUstate state = NULL, freed = NULL, foreign = NULL, stale, held;
    fmi2FMUstate garbage = (fmi2FMUstate)(uintptr_t)0x10;
    unsigned char ones[64], zeros[64];
    fmi2Byte buffer[256];
    size_t size = 0;
    fmi2Component other;
    memset(ones, 0xff, sizeof ones);
    memset(zeros, 0, sizeof zeros);
    memset(buffer, 0, sizeof buffer);
    report("step", step(c));
    report("get state", f.GetFMUstate(c, &state));
    report("get freed", f.GetFMUstate(c, &freed));
    stale = freed;
    report("free freed", f.FreeFMUstate(c, &freed));
    other = f.Instantiate("other", fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (other == NULL)
        exit(1);
    report("get foreign", f.GetFMUstate(other, &foreign));
    /* fmusim 0.0.39: the state where its address belongs */
    CALL("FreeFMUstate the state itself", f.FreeFMUstate(c, (fmi2FMUstate *)state));
    CALL("GetFMUstate the state itself", f.GetFMUstate(c, (fmi2FMUstate *)state));
    CALL("DeSerializeFMUstate the state itself",
         f.DeSerializeFMUstate(c, buffer, sizeof buffer, (fmi2FMUstate *)state));
    /* the address of the host's variable where the state belongs */
    CALL("SetFMUstate the address", f.SetFMUstate(c, (fmi2FMUstate)&state));
    CALL("SerializedFMUstateSize the address",
         f.SerializedFMUstateSize(c, (fmi2FMUstate)&state, &size));
#define BAD_STATE(name, pointer)                                                                \
    CALL("SetFMUstate " name, f.SetFMUstate(c, (pointer)));                                      \
    CALL("SerializedFMUstateSize " name, f.SerializedFMUstateSize(c, (pointer), &size));         \
    CALL("SerializeFMUstate " name, f.SerializeFMUstate(c, (pointer), buffer, sizeof buffer));   \
    held = (pointer);                                                                           \
    CALL("FreeFMUstate " name, f.FreeFMUstate(c, &held));                                        \
    held = (pointer);                                                                           \
    CALL("GetFMUstate " name, f.GetFMUstate(c, &held));
    BAD_STATE("garbage", garbage)
    BAD_STATE("ones", (fmi2FMUstate)ones)
    BAD_STATE("zeros", (fmi2FMUstate)zeros)
    BAD_STATE("freed", stale)
    BAD_STATE("foreign", foreign)
#undef BAD_STATE
    report("free foreign", f.FreeFMUstate(other, &foreign));
    f.FreeInstance(other);
    report("set state", f.SetFMUstate(c, state));
    report("free state", f.FreeFMUstate(c, &state));
    printf("state after free: %s\n", state == NULL ? "NULL" : "kept");
}

int main(int argc, char **argv)
{
    char path[PATH_MAX];
    const char *scenario;
    fmi2Component c;

    if (argc < 5) {
        fprintf(stderr, "usage: %s <fmu dir> <modelIdentifier> <guid> <scenario> [arguments]\n",
                argv[0]);
        return 1;
    }
    guid = argv[3];
    scenario = argv[4];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 1;
    }
    load_functions(lib);
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);

    if (strcmp(scenario, "instantiate") == 0 && argc > 5) {
        scenario_instantiate(argv[5]);
        printf("host done\n");
        return 0;
    }
    c = initialised("c_host", &callbacks, uri);
    if (c == NULL) {
        printf("instantiate returned NULL\n");
        return 2;
    }
    if (strcmp(scenario, "nulls") == 0)
        scenario_nulls(c);
    else if (strcmp(scenario, "nvr") == 0 && argc > 7)
        scenario_nvr(c, strtoul(argv[5], NULL, 10), (fmi2ValueReference)strtoul(argv[6], NULL, 10),
                     (fmi2ValueReference)strtoul(argv[7], NULL, 10));
    else if (strcmp(scenario, "types") == 0 && argc > 5)
        scenario_types(c, (fmi2ValueReference)strtoul(argv[5], NULL, 10));
    else if (strcmp(scenario, "status") == 0)
        scenario_status(c);
    else if (strcmp(scenario, "state") == 0)
        scenario_state(c);
    else if (strcmp(scenario, "registry") == 0)
        scenario_registry(c);
    else if (strcmp(scenario, "sizes") == 0)
        scenario_sizes(c);
    else if (strcmp(scenario, "time") == 0)
        scenario_time();
    else if (strcmp(scenario, "names") == 0 && argc > 5)
        scenario_names((fmi2ValueReference)strtoul(argv[5], NULL, 10));
    else {
        fprintf(stderr, "unknown scenario or missing arguments: %s\n", scenario);
        return 1;
    }
    report("final step", step(c));
    report("terminate", f.Terminate(c));
    f.FreeInstance(c);
    printf("host done\n");
    return 0;
}
