/* What the C test hosts share: the FMI logger and the lookup of an FMI function.
 *
 * logger prints each message as one line on stdout,
 * "[log STATUS INSTANCE CATEGORY] text", flushed at once so that the lines
 * keep their order with the host's own output; load_function looks up a
 * function of the FMU's library and stops the host (exit 1) when it is
 * missing.  Both are static inline, so a host that uses one only compiles
 * warning-free.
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

#endif
