/*
 * fmukit_python.c - one isolated CPython per process for fmu_kit FMUs.
 *
 * Built as libfmukit-python.so.1 (see fmukit_python.h for why it is a
 * library of its own, loaded once per process).  fmukit_python_ensure_v1()
 * runs under one process-wide mutex, so two FMUs instantiated at once from
 * two threads never both start the interpreter.  It ends in one of three
 * ways:
 *
 *  - The process has an initialised Python (fmpy, any Python host, or an
 *    earlier FMU): it is used as it is.  Py_IsInitialized() turns true
 *    before the interpreter has imported `site` (it may be starting on
 *    another thread), so the call waits, GIL taken and released in turns,
 *    until `site` is imported or switched off.
 *
 *  - libpython is loaded but not initialised (a host linking it): it is
 *    initialised as below, without a chosen home.
 *
 *  - No Python in the process (a C host): a CPython is chosen (below), its
 *    libpython loaded RTLD_GLOBAL (pythonfmu's library and the shim resolve
 *    the C-API against it) and initialised isolated, like `python -I -S
 *    -B`: no PYTHON* variables, no user site, no `site` (so no .pth files,
 *    no sitecustomize or usercustomize, no virtual environment from the
 *    working folder), no bytecode written into the FMU, nothing of the
 *    working folder on sys.path, UTF-8 for file names whatever the locale,
 *    no signal handlers, and as program name the interpreter's absolute
 *    path (pyvenv.cfg is looked for beside the program and one level up).
 *    sys.path is the interpreter's standard library; pythonfmu adds the
 *    FMU's resources at fmi2Instantiate.  The GIL is then released for
 *    good, and the interpreter is never finalised (see fmi2_shim.c, "Who
 *    owns the interpreter").
 *
 * Choosing the CPython, first match wins:
 *
 *  1. $FMU_KIT_PYTHON, the path of a python3.X executable (if it does not
 *     fit, the start fails: an explicit choice is never replaced; if it is
 *     not the recorded interpreter, a warning names it);
 *  2. the interpreter recorded at build time in resources/python_runtime.txt,
 *     when its executable, libpython and home all still exist;
 *  3. python3.X of the build's minor version (compiled modules), then any
 *     python3.Y >= 3.11 newest first, then python3, each looked for in the
 *     folders of $PATH (the system's default path when PATH is unset) and
 *     then /usr/local/bin, /usr/bin and /bin.  Each candidate is asked for
 *     its version, ABI flags, shared libpython and home by running
 *     `<candidate> -I -S resources/python_probe.py` with an empty
 *     environment; debug and free-threaded builds and builds without a
 *     shared libpython are passed over.
 *
 * Memory: under an address-space limit (setrlimit RLIMIT_AS) the start
 * could end anywhere, in CPython's own start-up even (which aborts the
 * process when an allocation fails).  So before starting an interpreter the
 * library checks that the limit leaves START_ADDRESS_SPACE_MIB beyond what
 * the process maps: about what CPython 3.11 and a first TrackModule instance
 * map (31 MiB measured), with a margin; if not, the start fails at once with
 * a message that says memory ran out and gives both figures.
 *
 * With another minor version than the build's, Python does not load the
 * bundled compiled modules (their file names carry the version) and runs
 * their pure-Python sources instead: the same results, slower; a warning
 * says so.  When nothing fits, the failure message lists every candidate
 * and why it was passed over.
 *
 * fork(): when this library started the interpreter (the last two cases),
 * it registers pthread_atfork handlers that do what os.fork() does: the
 * forking thread takes the start lock, the GIL (a thread inside an FMU call
 * lets it go at its next switch interval) and PyOS_BeforeFork's locks, and
 * releases them after the fork, in the child after PyOS_AfterFork_Child,
 * which drops the other threads' states.  So the child of a host that forks
 * while another thread is inside an FMU call can go on calling the FMUs;
 * the instance that thread was calling stays where its call was paused.  In
 * a process whose Python someone else started, that Python's own fork
 * handling applies (os.fork()).
 *
 * Initialisation API: the global configuration variables and
 * Py_SetProgramName/Py_SetPythonHome (3.11 to 3.14, the path tested here),
 * or PEP 741's PyInitConfig where those are gone (3.15 on; untested).
 *
 * Build: cc -O2 -fPIC -shared -Wl,-soname,libfmukit-python.so.1
 *        fmukit_python.c -o libfmukit-python.so.1 -ldl -lpthread
 */

#define _GNU_SOURCE /* RTLD_DEFAULT */

#include "fmukit_python.h"

#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <wchar.h>

#define RUNTIME_FILE_NAME "python_runtime.txt"
#define PROBE_FILE_NAME   "python_probe.py"
#define OLDEST_MINOR      11 /* CPython 3.11 */
#define NEWEST_MINOR      20 /* the newest python3.Y name looked for */
#define PROBE_TIMEOUT_MS  10000
#define WAIT_FOR_SITE_S   30
#define START_ADDRESS_SPACE_MIB 40 /* see "Memory" in the top comment */

static pthread_mutex_t start_lock = PTHREAD_MUTEX_INITIALIZER;
static int python_ready; /* set once, under start_lock */

/* A CPython: python_probe.py's fields. */
typedef struct {
    char executable[PATH_MAX];
    char version[16];
    char abiflags[16];
    char libpython[PATH_MAX];
    char home[PATH_MAX];
} Runtime;

/* Appends printf-style text to a bounded, always terminated buffer. */
__attribute__((format(printf, 3, 4)))
static void append(char *buffer, size_t size, const char *fmt, ...)
{
    size_t used = strnlen(buffer, size);
    va_list ap;
    if (used + 1 >= size)
        return;
    va_start(ap, fmt);
    vsnprintf(buffer + used, size - used, fmt, ap);
    va_end(ap);
}

static int is_file(const char *path)
{
    struct stat info;
    return path[0] != '\0' && stat(path, &info) == 0 && S_ISREG(info.st_mode);
}

static int is_directory(const char *path)
{
    struct stat info;
    return path[0] != '\0' && stat(path, &info) == 0 && S_ISDIR(info.st_mode);
}

/* Fills `rt` from `key=value` lines (python_runtime.txt, the probe's output). */
static void parse_runtime(const char *text, Runtime *rt)
{
    const char *line = text;
    memset(rt, 0, sizeof *rt);
    while (line != NULL && *line != '\0') {
        const char *end = strchr(line, '\n');
        size_t length = end ? (size_t)(end - line) : strlen(line);
        const char *equals = memchr(line, '=', length);
        if (equals != NULL) {
            size_t key = (size_t)(equals - line), value = length - key - 1;
            char *field = NULL;
            size_t capacity = 0;
#define FIELD(name)                                                       \
            if (key == strlen(#name) && strncmp(line, #name, key) == 0) { \
                field = rt->name;                                         \
                capacity = sizeof rt->name;                               \
            }
            FIELD(executable) FIELD(version) FIELD(abiflags) FIELD(libpython) FIELD(home)
#undef FIELD
            if (field != NULL && value < capacity) {
                memcpy(field, equals + 1, value);
                field[value] = '\0';
            }
        }
        line = end ? end + 1 : NULL;
    }
}

static int minor_version(const Runtime *rt)
{
    int major = 0, minor = -1;
    if (sscanf(rt->version, "%d.%d", &major, &minor) != 2 || major != 3)
        return -1;
    return minor;
}

/* Why `rt` cannot host the FMU, or NULL if it can. */
static const char *unsuitable(const Runtime *rt)
{
    if (rt->version[0] == '\0')
        return "it did not describe itself";
    if (minor_version(rt) < OLDEST_MINOR)
        return "older than CPython 3.11";
    if (strchr(rt->abiflags, 'd') != NULL || strchr(rt->abiflags, 't') != NULL)
        return "a debug or free-threaded build";
    if (!is_file(rt->libpython))
        return "no shared libpython";
    if (!is_directory(rt->home))
        return "its home folder is missing";
    return NULL;
}

/* Runs `<executable> -I -S <probe>` with an empty environment and parses its
   output into `rt`.  Returns 0 (with `why`) if it cannot be run or fails. */
static int probe(const char *executable, const char *probe_script, Runtime *rt,
                 const char **why)
{
    char *const argv[] = {(char *)executable, "-I", "-S", (char *)probe_script, NULL};
    char *const envp[] = {NULL};
    char output[4 * PATH_MAX + 256];
    size_t used = 0;
    int pipe_fds[2], status = 0, elapsed = 0;
    posix_spawn_file_actions_t actions;
    pid_t pid;

    memset(rt, 0, sizeof *rt);
    if (pipe2(pipe_fds, O_CLOEXEC) != 0) {
        *why = "cannot create a pipe";
        return 0;
    }
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, pipe_fds[1], STDOUT_FILENO);
    posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
    status = posix_spawn(&pid, executable, &actions, NULL, argv, envp);
    posix_spawn_file_actions_destroy(&actions);
    close(pipe_fds[1]);
    if (status != 0) {
        close(pipe_fds[0]);
        *why = "cannot be started";
        return 0;
    }
    for (;;) {
        struct pollfd ready = {pipe_fds[0], POLLIN, 0};
        ssize_t n;
        if (poll(&ready, 1, 100) == 0) {
            elapsed += 100;
            if (elapsed >= PROBE_TIMEOUT_MS)
                break;
            continue;
        }
        n = read(pipe_fds[0], output + used, sizeof output - 1 - used);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0)
            break;
        used += (size_t)n;
        if (used == sizeof output - 1)
            break;
    }
    close(pipe_fds[0]);
    output[used] = '\0';
    if (elapsed >= PROBE_TIMEOUT_MS)
        kill(pid, SIGKILL);
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR)
        ;
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        *why = elapsed >= PROBE_TIMEOUT_MS ? "did not answer in time" : "failed to describe itself";
        return 0;
    }
    parse_runtime(output, rt);
    *why = unsuitable(rt);
    return *why == NULL;
}

/* The folders searched for python3.X: $PATH (or the system's default path),
   then the usual system folders.  Returns them ':'-joined in `folders`. */
static void search_folders(char *folders, size_t size)
{
    const char *path = getenv("PATH");
    folders[0] = '\0';
    if (path != NULL && path[0] != '\0')
        append(folders, size, "%s", path);
    else if (confstr(_CS_PATH, folders, size) == 0)
        folders[0] = '\0';
    append(folders, size, ":/usr/local/bin:/usr/bin:/bin");
}

/* Searches python<version> in every folder; returns 1 with `rt` filled for
   the first that fits.  Every candidate tried goes into `tried`. */
static int search_name(const char *name, const char *folders, const char *probe_script,
                       Runtime *rt, char *seen, size_t seen_size, char *tried, size_t tried_size)
{
    const char *folder = folders;
    while (folder != NULL) {
        const char *end = strchr(folder, ':');
        size_t length = end ? (size_t)(end - folder) : strlen(folder);
        char candidate[PATH_MAX], resolved[PATH_MAX];
        if (length > 0 && length + strlen(name) + 2 < sizeof candidate) {
            const char *why;
            snprintf(candidate, sizeof candidate, "%.*s/%s", (int)length, folder, name);
            if (access(candidate, X_OK) == 0 && realpath(candidate, resolved) != NULL) {
                char marker[PATH_MAX + 2];
                snprintf(marker, sizeof marker, "\n%s\n", resolved);
                if (strstr(seen, marker) == NULL) { /* each interpreter once */
                    append(seen, seen_size, "%s", marker + 1);
                    if (probe(resolved, probe_script, rt, &why))
                        return 1;
                    append(tried, tried_size, "; %s: %s", candidate, why);
                }
            }
        }
        folder = end ? end + 1 : NULL;
    }
    return 0;
}

/* Chooses the CPython (see the top comment).  Returns FMUKIT_PYTHON_READY or
   _WARNING with `rt` filled (and a warning in `message`), or _FAILED. */
static int choose_python(const char *resources, Runtime *rt, char *message, size_t size)
{
    char runtime_file[PATH_MAX + 32], probe_script[PATH_MAX + 32], text[4 * PATH_MAX + 256];
    char folders[8192], seen[8192] = "\n", tried[4096] = "", name[32];
    const char *override = getenv(FMUKIT_PYTHON_VARIABLE), *why;
    Runtime recorded;
    int minor, recorded_minor;
    FILE *file;
    size_t n = 0;

    snprintf(runtime_file, sizeof runtime_file, "%s/%s", resources, RUNTIME_FILE_NAME);
    snprintf(probe_script, sizeof probe_script, "%s/%s", resources, PROBE_FILE_NAME);
    if ((file = fopen(runtime_file, "r")) != NULL) {
        n = fread(text, 1, sizeof text - 1, file);
        fclose(file);
    }
    text[n] = '\0';
    parse_runtime(text, &recorded);
    recorded_minor = minor_version(&recorded);

    if (override != NULL && override[0] != '\0') {
        char chosen_path[PATH_MAX], recorded_path[PATH_MAX];
        if (!probe(override, probe_script, rt, &why)) {
            snprintf(message, size, "%s=%s cannot run this FMU: %s", FMUKIT_PYTHON_VARIABLE,
                     override, why);
            return FMUKIT_PYTHON_FAILED;
        }
        /* The recorded interpreter itself (by its real path): nothing to say. */
        if (recorded.executable[0] != '\0' && realpath(rt->executable, chosen_path) != NULL
            && realpath(recorded.executable, recorded_path) != NULL
            && strcmp(chosen_path, recorded_path) == 0)
            return FMUKIT_PYTHON_READY;
        snprintf(message, size, "%s=%s: using %s (CPython %s) instead of the recorded %s",
                 FMUKIT_PYTHON_VARIABLE, override, rt->executable, rt->version,
                 recorded.executable[0] ? recorded.executable : "interpreter (none recorded)");
        if (minor_version(rt) != recorded_minor)
            append(message, size, ": the FMU's compiled modules are for %s, so it runs their "
                   "Python sources (same results, slower)",
                   recorded.version[0] ? recorded.version : "another version");
        return FMUKIT_PYTHON_WARNING;
    }
    if (recorded.version[0] != '\0' && is_file(recorded.executable)
        && unsuitable(&recorded) == NULL) {
        *rt = recorded;
        return FMUKIT_PYTHON_READY;
    }
    append(tried, sizeof tried, "%s unset; the recorded %s %s", FMUKIT_PYTHON_VARIABLE,
             recorded.executable[0] ? recorded.executable : "interpreter",
             n == 0 ? "(no resources/" RUNTIME_FILE_NAME ")" : "is missing");

    search_folders(folders, sizeof folders);
    if (recorded_minor >= OLDEST_MINOR) {
        snprintf(name, sizeof name, "python3.%d", recorded_minor);
        if (search_name(name, folders, probe_script, rt, seen, sizeof seen, tried, sizeof tried))
            goto found;
    }
    for (minor = NEWEST_MINOR; minor >= OLDEST_MINOR; minor--) {
        snprintf(name, sizeof name, "python3.%d", minor);
        if (search_name(name, folders, probe_script, rt, seen, sizeof seen, tried, sizeof tried))
            goto found;
    }
    if (search_name("python3", folders, probe_script, rt, seen, sizeof seen, tried, sizeof tried))
        goto found;
    snprintf(message, size, "no CPython >= 3.11 with a shared libpython found for this FMU "
             "(set %s to a python3.X executable); tried: %s; python3.%d..3.11 and python3 in "
             "%s", FMUKIT_PYTHON_VARIABLE, tried, NEWEST_MINOR, folders);
    return FMUKIT_PYTHON_FAILED;

found:
    snprintf(message, size, "the recorded interpreter %s is missing; using %s (CPython %s)",
             recorded.executable[0] ? recorded.executable : "(none)", rt->executable,
             rt->version);
    if (minor_version(rt) != recorded_minor)
        append(message, size, ": the FMU's compiled modules are for %s, so it runs their "
               "Python sources (same results, slower)",
               recorded.version[0] ? recorded.version : "another version");
    return FMUKIT_PYTHON_WARNING;
}

/* UTF-8 to wchar_t (UCS-4 on Linux), independent of the locale.  Returns 0
   on invalid input or overflow. */
static int utf8_to_wide(const char *text, wchar_t *wide, size_t size)
{
    const unsigned char *p = (const unsigned char *)text;
    size_t n = 0;
    while (*p != '\0') {
        unsigned long code;
        int extra, i;
        if (*p < 0x80) { code = *p; extra = 0; }
        else if ((*p & 0xE0) == 0xC0) { code = *p & 0x1F; extra = 1; }
        else if ((*p & 0xF0) == 0xE0) { code = *p & 0x0F; extra = 2; }
        else if ((*p & 0xF8) == 0xF0) { code = *p & 0x07; extra = 3; }
        else return 0;
        for (i = 1; i <= extra; i++) {
            if ((p[i] & 0xC0) != 0x80)
                return 0;
            code = (code << 6) | (p[i] & 0x3F);
        }
        if (n + 1 >= size)
            return 0;
        wide[n++] = (wchar_t)code;
        p += extra + 1;
    }
    wide[n] = L'\0';
    return 1;
}

/* The isolated configuration (see the top comment), once for both APIs: the
   global configuration variable and its value, the PEP 741 key and its. */
static const struct {
    const char *flag;
    int flag_value;
    const char *key;
    int key_value;
} ISOLATION[] = {
    {"Py_IsolatedFlag", 1, "isolated", 1},
    {"Py_IgnoreEnvironmentFlag", 1, "use_environment", 0},
    {"Py_NoUserSiteDirectory", 1, "user_site_directory", 0},
    {"Py_NoSiteFlag", 1, "site_import", 0},
    {"Py_DontWriteBytecodeFlag", 1, "write_bytecode", 0},
    {"Py_UTF8Mode", 1, "utf8_mode", 1},
};
#define N_ISOLATION (sizeof ISOLATION / sizeof ISOLATION[0])

/* fork() in a process whose Python this library started: the C-API
   functions of `lib` the handlers below call, looked up once. */
static struct {
    int (*gil_ensure)(void);
    void (*gil_release)(int);
    void (*before)(void);
    void (*after_parent)(void);
    void (*after_child)(void);
    void *(*save_thread)(void);
    int gil; /* the forking thread's PyGILState_Ensure result */
} fork_api;

/* pthread_atfork's prepare handler: as os.fork() does, the forking thread
   takes the start lock, the GIL (waiting until a thread inside an FMU call
   lets it go, at its next switch interval) and PyOS_BeforeFork's locks, so
   the child gets the interpreter in a consistent state, not one whose GIL or
   import lock belongs to a thread that does not exist in the child. */
static void before_fork(void)
{
    pthread_mutex_lock(&start_lock);
    fork_api.gil = fork_api.gil_ensure();
    fork_api.before();
}

static void after_fork_in_parent(void)
{
    fork_api.after_parent();
    fork_api.gil_release(fork_api.gil);
    pthread_mutex_unlock(&start_lock);
}

/* PyOS_AfterFork_Child: the interpreter's own re-initialisation of its
   locks and thread states (the other threads' are dropped), then the GIL is
   released for the child's FMU calls.  The forking thread keeps its thread
   state (PyEval_SaveThread, not PyGILState_Release): the interpreter is
   never left without one, which CPython 3.11 cannot recover from (its first
   thread state, preallocated, would be initialised twice). */
static void after_fork_in_child(void)
{
    fork_api.after_child();
    fork_api.save_thread();
    pthread_mutex_unlock(&start_lock);
}

/* Registers the fork handlers for the interpreter this library started in
   `lib` (a process whose Python someone else started forks as that one
   says: os.fork() does the same itself).  Without the functions, nothing
   is registered. */
static void handle_fork(void *lib)
{
    *(void **)(&fork_api.gil_ensure) = dlsym(lib, "PyGILState_Ensure");
    *(void **)(&fork_api.gil_release) = dlsym(lib, "PyGILState_Release");
    *(void **)(&fork_api.before) = dlsym(lib, "PyOS_BeforeFork");
    *(void **)(&fork_api.after_parent) = dlsym(lib, "PyOS_AfterFork_Parent");
    *(void **)(&fork_api.after_child) = dlsym(lib, "PyOS_AfterFork_Child");
    *(void **)(&fork_api.save_thread) = dlsym(lib, "PyEval_SaveThread");
    if (fork_api.gil_ensure && fork_api.gil_release && fork_api.before && fork_api.after_parent
        && fork_api.after_child && fork_api.save_thread)
        pthread_atfork(before_fork, after_fork_in_parent, after_fork_in_child);
}

/* Initialises the interpreter of `lib` isolated (see the top comment) with
   `rt`'s program and home (NULL: its own), then releases the GIL. */
static int initialize(void *lib, const Runtime *rt, char *message, size_t size)
{
    /* Python keeps these pointers: they must outlive the call. */
    static wchar_t program[PATH_MAX], home[PATH_MAX];
    int (*is_initialized)(void);
    void (*initialize_ex)(int);
    void *(*save_thread)(void);
    void (*set_program_name)(const wchar_t *);
    void (*set_python_home)(const wchar_t *);
    void *(*config_create)(void);
    size_t i;

    *(void **)(&is_initialized) = dlsym(lib, "Py_IsInitialized");
    *(void **)(&initialize_ex) = dlsym(lib, "Py_InitializeEx");
    *(void **)(&save_thread) = dlsym(lib, "PyEval_SaveThread");
    *(void **)(&set_program_name) = dlsym(lib, "Py_SetProgramName");
    *(void **)(&set_python_home) = dlsym(lib, "Py_SetPythonHome");
    *(void **)(&config_create) = dlsym(lib, "PyInitConfig_Create");
    if (is_initialized == NULL || save_thread == NULL) {
        snprintf(message, size, "the Python library lacks Py_IsInitialized or PyEval_SaveThread");
        return 0;
    }
    if (rt != NULL && (!utf8_to_wide(rt->executable, program, PATH_MAX)
                       || !utf8_to_wide(rt->home, home, PATH_MAX))) {
        snprintf(message, size, "the interpreter path %s is not valid UTF-8", rt->executable);
        return 0;
    }

    if (dlsym(lib, "Py_IsolatedFlag") != NULL && initialize_ex != NULL) {
        for (i = 0; i < N_ISOLATION; i++) {
            int *flag = (int *)dlsym(lib, ISOLATION[i].flag);
            if (flag != NULL)
                *flag = ISOLATION[i].flag_value;
        }
        if (rt != NULL && set_program_name != NULL)
            set_program_name(program);
        if (rt != NULL && set_python_home != NULL)
            set_python_home(home);
        initialize_ex(0); /* 0: no Python signal handlers in the host */
    } else if (config_create != NULL) {
        /* PEP 741 (CPython 3.14 on), where the global variables are gone. */
        int (*set_int)(void *, const char *, long long);
        int (*set_str)(void *, const char *, const char *);
        int (*initialize_from)(void *);
        void (*config_free)(void *);
        void *config = config_create();
        *(void **)(&set_int) = dlsym(lib, "PyInitConfig_SetInt");
        *(void **)(&set_str) = dlsym(lib, "PyInitConfig_SetStr");
        *(void **)(&initialize_from) = dlsym(lib, "Py_InitializeFromInitConfig");
        *(void **)(&config_free) = dlsym(lib, "PyInitConfig_Free");
        if (config == NULL || set_int == NULL || set_str == NULL || initialize_from == NULL
            || config_free == NULL) {
            snprintf(message, size, "the Python library lacks the PyInitConfig functions");
            return 0;
        }
        for (i = 0; i < N_ISOLATION; i++)
            set_int(config, ISOLATION[i].key, ISOLATION[i].key_value);
        set_int(config, "install_signal_handlers", 0);
        if (rt != NULL) {
            set_str(config, "program_name", rt->executable);
            set_str(config, "home", rt->home);
        }
        initialize_from(config);
        config_free(config);
    } else {
        snprintf(message, size, "the Python library has no initialisation API this FMU knows");
        return 0;
    }
    if (!is_initialized()) {
        snprintf(message, size, "Python did not initialise (home %s)", rt ? rt->home : "?");
        return 0;
    }
    /* This thread holds the GIL: release it for good (PyGILState_Ensure
       takes it in every call, on any thread).  The thread state is never
       restored: the interpreter is never finalised. */
    save_thread();
    handle_fork(lib);
    return 1;
}

/* Python is initialised (by someone else, possibly right now on another
   thread): waits until it has imported `site` or runs without it. */
static int wait_until_usable(char *message, size_t size)
{
    int (*gil_ensure)(void);
    void (*gil_release)(int);
    void *(*modules)(void);
    void *(*get_item)(void *, const char *);
    void *(*get_attr)(void *, const char *);
    void *(*sys_object)(const char *);
    int (*is_true)(void *);
    void (*decref)(void *);
    void (*clear)(void);
    int waited_ms;

    *(void **)(&gil_ensure) = dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    *(void **)(&gil_release) = dlsym(RTLD_DEFAULT, "PyGILState_Release");
    *(void **)(&modules) = dlsym(RTLD_DEFAULT, "PyImport_GetModuleDict");
    *(void **)(&get_item) = dlsym(RTLD_DEFAULT, "PyDict_GetItemString");
    *(void **)(&get_attr) = dlsym(RTLD_DEFAULT, "PyObject_GetAttrString");
    *(void **)(&sys_object) = dlsym(RTLD_DEFAULT, "PySys_GetObject");
    *(void **)(&is_true) = dlsym(RTLD_DEFAULT, "PyObject_IsTrue");
    *(void **)(&decref) = dlsym(RTLD_DEFAULT, "Py_DecRef");
    *(void **)(&clear) = dlsym(RTLD_DEFAULT, "PyErr_Clear");
    if (!gil_ensure || !gil_release || !modules || !get_item || !get_attr || !sys_object
        || !is_true || !decref || !clear) {
        snprintf(message, size, "the process's Python lacks the C-API functions this FMU uses");
        return 0;
    }
    for (waited_ms = 0; waited_ms < WAIT_FOR_SITE_S * 1000; waited_ms += 10) {
        struct timespec pause = {0, 10 * 1000 * 1000};
        int gil = gil_ensure(), usable = 0;
        void *site = get_item(modules(), "site");
        if (site != NULL) {
            void *spec = get_attr(site, "__spec__");
            void *initializing = spec ? get_attr(spec, "_initializing") : NULL;
            usable = initializing == NULL || is_true(initializing) == 0;
            if (initializing)
                decref(initializing);
            if (spec)
                decref(spec);
        } else {
            void *flags = sys_object("flags"); /* borrowed */
            void *no_site = flags ? get_attr(flags, "no_site") : NULL;
            usable = no_site != NULL && is_true(no_site) == 1;
            if (no_site)
                decref(no_site);
        }
        clear();
        gil_release(gil);
        if (usable)
            return 1;
        nanosleep(&pause, NULL);
    }
    snprintf(message, size, "the process's Python did not finish starting in %d s",
             WAIT_FOR_SITE_S);
    return 0;
}

/* 1 if the process's address-space limit leaves room to start `what` (see
   "Memory" in the top comment), else 0 with the figures in `message`. */
static int room_to_start(const char *what, char *message, size_t size)
{
    struct rlimit limit;
    unsigned long long mapped = 0, left;
    FILE *statm;
    if (getrlimit(RLIMIT_AS, &limit) != 0 || limit.rlim_cur == RLIM_INFINITY)
        return 1;
    if ((statm = fopen("/proc/self/statm", "r")) == NULL)
        return 1;
    if (fscanf(statm, "%llu", &mapped) != 1)
        mapped = 0;
    fclose(statm);
    mapped *= (unsigned long long)sysconf(_SC_PAGESIZE);
    left = limit.rlim_cur > mapped ? limit.rlim_cur - mapped : 0;
    if (left >= (unsigned long long)START_ADDRESS_SPACE_MIB << 20)
        return 1;
    snprintf(message, size, "out of memory starting the Python interpreter %s: the process's "
             "address-space limit (RLIMIT_AS, %llu MiB) leaves %llu MiB, and starting it with a "
             "first instance maps about %d MiB", what, (unsigned long long)limit.rlim_cur >> 20,
             left >> 20, START_ADDRESS_SPACE_MIB);
    return 0;
}

static int start_python(const char *resources, char *message, size_t size)
{
    int (*is_initialized)(void);
    Runtime rt;
    void *lib;
    int chosen;

    *(void **)(&is_initialized) = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (is_initialized != NULL) {
        if (is_initialized())
            return wait_until_usable(message, size) ? FMUKIT_PYTHON_READY : FMUKIT_PYTHON_FAILED;
        return room_to_start("of the process", message, size)
                       && initialize(RTLD_DEFAULT, NULL, message, size)
                   ? FMUKIT_PYTHON_READY : FMUKIT_PYTHON_FAILED;
    }
    chosen = choose_python(resources, &rt, message, size);
    if (chosen == FMUKIT_PYTHON_FAILED || !room_to_start(rt.executable, message, size))
        return FMUKIT_PYTHON_FAILED;
    lib = dlopen(rt.libpython, RTLD_NOW | RTLD_GLOBAL);
    if (lib == NULL) {
        snprintf(message, size, "cannot load %s: %s", rt.libpython, dlerror());
        return FMUKIT_PYTHON_FAILED;
    }
    if (!initialize(lib, &rt, message, size))
        return FMUKIT_PYTHON_FAILED;
    return chosen;
}

int fmukit_python_ensure_v1(const char *resources, char *message, size_t size)
{
    int result = FMUKIT_PYTHON_READY;
    if (size > 0)
        message[0] = '\0';
    pthread_mutex_lock(&start_lock);
    if (!python_ready) {
        result = start_python(resources ? resources : ".", message, size);
        python_ready = result != FMUKIT_PYTHON_FAILED;
    }
    pthread_mutex_unlock(&start_lock);
    return result;
}
