/*
 * fmi2_shim.c - FMI 2.0 Co-Simulation and Model Exchange front end for
 * pythonfmu FMUs.
 *
 * This library becomes binaries/linux64/<modelIdentifier>.so of an FMU built
 * by pythonfmu 0.7.0.  It forwards every fmi2 call to the original pythonfmu
 * library, which fmu_build.shim.install_shim() stores beside it as
 * binaries/linux64/pythonfmu-export.so, and adds what that library lacks:
 *
 *  1. Status from log messages.  pythonfmu turns every Python exception into
 *     fmi2Fatal and has no way to return fmi2Error.  The shim therefore
 *     creates the inner instance with its own logger and loggingOn = true:
 *     while a forwarded call runs, every message the inner library logs with
 *     status S raises that call's result to max(result, S).  A slave calling
 *     self.log(msg, Fmi2Status.error) thus makes the current call return
 *     fmi2Error (and a do_step that logs an error and returns False gives
 *     fmi2Error instead of fmi2Discard).  A message of pythonfmu's
 *     fmi2Instantiate that says memory ran out (its thread's stack could
 *     not be mapped, MemoryError; no category, no call named) is held back
 *     and, when no instance was made, replaced by one fmi2Error message
 *     naming the call, the FMU and the instance (out_of_memory_text).
 *
 *  2. A self-sufficient, isolated Python.  pythonfmu's library leaves the
 *     Python C-API undefined and expects to be loaded into a Python process.
 *     Before the inner library is even loaded, the shim has
 *     libfmukit-python.so.1 (fmukit_python.c, beside the shim, one copy per
 *     process: the one already loaded, else the FMU's own, loaded by the
 *     absolute path of the shim's folder, so no search path such as
 *     LD_LIBRARY_PATH can substitute it; see start_library) make Python
 *     available: the process's own, or in a C host a
 *     CPython it finds (the build's, or a compatible one of the machine),
 *     loaded RTLD_GLOBAL (so the inner library's undefined Py* symbols
 *     resolve against it) and started isolated, once per process whatever
 *     the thread, and never finalised (see "Who owns the interpreter").
 *
 *  3. A call-sequence guard: a per-instance state machine following the FMI
 *     2.0 Co-Simulation state table (section 4.2.4), or the Model Exchange
 *     one (section 3.2.3) for an instance instantiated for Model Exchange.
 *     Calls the standard forbids in the current state are refused with
 *     fmi2Error and a log message and are NOT forwarded (pythonfmu would
 *     happily run do_step before initialization), and so are the functions
 *     of the other interface (fmi2DoStep of a Model Exchange instance,
 *     fmi2SetTime of a Co-Simulation one).  A refused call does not change
 *     the state.  After fmi2Fatal every call but fmi2FreeInstance returns
 *     fmi2Fatal without being forwarded.
 *
 *  4. A safe process exit (see "pythonfmu's exit-time use-after-free").
 *
 *  5. Direct calls (see "Direct calls" below): fmi2GetReal, fmi2GetInteger,
 *     fmi2SetReal, fmi2SetInteger and fmi2DoStep of an fmu_kit slave go
 *     straight to its Python methods, without pythonfmu's per-call layer;
 *     so does fmi2GetDirectionalDerivative, which pythonfmu does not have.
 *
 *  6. Argument checks (see "Arguments" below): no argument a host passes
 *     aborts or crashes the process, fmi2Instantiate refuses another FMU's
 *     GUID or resources, an FMU state is used only if the instance issued it
 *     (see "FMU states" below), and serialised FMU states carry a checksum.
 *
 *  7. Model Exchange (see "Model Exchange" below), which pythonfmu does not
 *     have at all: the Model Exchange functions of an fmu_kit slave are
 *     direct calls of its Python methods.
 *
 * Who owns the interpreter
 * ------------------------
 * Left alone, pythonfmu 0.7.0 initialises Python on first fmi2Instantiate:
 * a static std::shared_ptr<PyState> starts a worker thread that calls
 * Py_Initialize (if !Py_IsInitialized()), releases the GIL and waits; when
 * the PyState is destroyed (library unload or process exit) that thread
 * calls Py_Finalize.  In a C host this meant Py_Finalize ran on a second
 * thread in the middle of exit(), tearing down numpy & co. while the rest of
 * the process was being destroyed, and unloading one FMU would finalise the
 * interpreter under every other FMU of the process.
 *
 * So in a process without an initialised Python the shim's start-up library
 * initialises it itself, once per process, on the thread calling the first
 * fmi2Instantiate of any fmu_kit FMU: isolated, without Python signal
 * handlers (the host keeps SIGINT etc.), then PyEval_SaveThread() to
 * release the GIL.  Every pythonfmu call
 * takes the GIL with PyGILState_Ensure, which works on this thread (it finds
 * the saved thread state) and on any other.  pythonfmu's worker then sees
 * Py_IsInitialized() and returns at once: it neither initialises nor
 * finalises anything (checked against PyState::Worker in PythonFMU's
 * PyState.hpp and the 0.7.0 binary).
 *
 * The interpreter is deliberately never finalised, not even at exit.  This
 * is the usual choice for plugins that embed Python: Py_Finalize cannot be
 * undone reliably (extension modules such as numpy do not support a second
 * initialisation), it must not run while any FMU of the process may still
 * call Python, a plugin cannot know when that is, and at process exit the
 * operating system reclaims everything anyway.  Skipping it only skips
 * Python-level atexit handlers and object finalisers at exit.
 *
 * In a Python process (fmpy, ...) the shim changes nothing: that process's
 * interpreter is used and pythonfmu's worker likewise does nothing.
 *
 * A host may fork() while another of its threads is inside an FMU call: the
 * start-up library's fork handlers hand the child a usable interpreter (see
 * fmukit_python.c), and the child gets load_lock anew.
 *
 * pythonfmu's exit-time use-after-free
 * ------------------------------------
 * pythonfmu 0.7.0 (PySlaveInstance.cpp) releases its static
 * `std::shared_ptr<PyState> pyState` twice: its C++ destructor is registered
 * with __cxa_atexit when the library is loaded, and an
 * __attribute__((destructor)) function (onLibraryUnload ->
 * finalizePythonInterpreter) does `pyState = nullptr`.  At dlclose the
 * destructor function runs first and all is well, but at exit() the atexit
 * handlers run before the ELF destructors (_dl_fini): ~shared_ptr frees the
 * control block without clearing the pointer, then `pyState = nullptr`
 * decrements the use count inside the freed block (and would call a
 * "virtual" dispose through garbage if it read 1).  Whether that corrupts
 * the heap depends on where malloc put the freed chunk (in a tcache bin the
 * decremented word is only the tcache key; in the unsorted bin it is the bk
 * link), which is why C hosts died intermittently after their last call with
 * "free(): corrupted unsorted chunks": the heap layout, and so the outcome,
 * changes with things as remote as the length of the FMU's path (valgrind
 * shows the invalid read in finalizePythonInterpreter every time).  The shim therefore registers an
 * atexit handler right after loading the inner library (atexit handlers run
 * last-registered first, so it runs before pythonfmu's ~shared_ptr) that
 * calls the inner finalizePythonInterpreter: the shared_ptr is then released
 * once, through the proper path, and is null when the C++ destructor and
 * onLibraryUnload look at it later.
 *
 * Direct calls
 * ------------
 * A forwarded fmi2GetReal costs 2-4 us, most of it in pythonfmu 0.7.0's C++
 * layer: it builds its arguments with Py_BuildValue per value, looks the
 * method up by a C string, and drains the log queue through four freshly
 * built attribute names, in every call; the Python method itself costs
 * about 1 us.  For the five calls a co-simulation master makes at every
 * step the shim therefore calls the slave's Python methods itself
 * (get_real, get_integer, set_real, set_integer, do_step), with the same
 * arguments pythonfmu would pass, through the Python C-API looked up in the
 * process (dlsym, so the shim stays independent of the Python version).
 *
 * The shim needs the Python object for that.  fmu_kit.slave.FmuSlave
 * records each new slave per thread, and fmu_kit.slave._claim_new_slave()
 * hands it over, called through the FMU's own entry module (named in
 * resources/slavemodule.txt, which imports it), so that each FMU reaches its
 * own copy of fmu_kit: the shim claims once before forwarding fmi2Instantiate
 * (discarding anything older) and once after, so the object claimed is the
 * one pythonfmu created in that call, on that thread.  A slave of another
 * kind is never recorded, and its instance simply forwards every call.
 * fmi2Reset (which makes pythonfmu create a new object) claims again.
 *
 * Fast paths
 * ----------
 * Most of those calls need no Python code at all: a master reading outputs
 * that are up to date, or setting real inputs within their declared ranges.
 * At fmi2Instantiate and fmi2Reset the shim asks the slave for its tables
 * (fmu_kit.slave.FmuSlave._shim_tables: per value reference whether
 * get_real or get_integer returns the stored value, whether set_values
 * stores a value within the variable's bounds and whether that makes the
 * outputs stale, in Co-Simulation and in Model Exchange, and those bounds).  An fmi2GetReal or fmi2GetInteger whose
 * references all qualify then calls the slave's _refresh_outputs() only if
 * its _outputs_stale is true (as get_real does) and reads the values from
 * the slave's list `values` itself; an fmi2SetReal whose references all
 * qualify and whose values all lie within their bounds (NaN and +-inf never
 * do) stores them in that list and sets _outputs_stale when one of them
 * feeds the outputs.  Every other call (a reference of another variable or
 * none, a value out of range, a local variable of Model Exchange, whose
 * value get_real computes first) goes to the slave's method, so each
 * refusal and its message stay those of fmu_kit; a slave whose class
 * replaces get_real, get_integer or set_values gives no tables and has its
 * methods called.  The values stored and read are the same Python objects
 * and doubles as through the methods, so the results are bit-identical.
 *
 * fmi2GetDirectionalDerivative, which pythonfmu 0.7.0 answers "not
 * supported", is always a direct call of an fmu_kit slave's
 * get_directional_derivative (fmu_kit.slave, fmu_kit.jacobian): it returns
 * the derivatives, or None after logging why it refuses the call (a
 * reference that is not a Real output or input, a seed that is not finite,
 * a call before the end of initialisation, derivatives that are not
 * finite).  dvUnknown is written only with nUnknown finite numbers; a
 * refusal is fmi2Error and, since it changes nothing in the instance, no
 * change of state (like a refused argument, below).
 *
 * Everything else stays pythonfmu's: when a direct call leaves messages in
 * the slave's log queue, the shim forwards an empty fmi2SetReal (a no-op
 * for every fmu_kit slave), whose end drains the queue through pythonfmu's
 * own logging, into inner_logger and the call's status.  A Python exception
 * escaping a direct call (which fmu_kit slaves never let happen) is logged
 * and gives fmi2Fatal, as it would through pythonfmu.  fmi2GetRealStatus
 * (fmi2LastSuccessfulTime) is answered from the instance's time (see
 * "Time").  Setting the environment variable FMU_KIT_SHIM_FORWARD_ALL=1
 * before fmi2Instantiate forwards every call pythonfmu can answer (for
 * comparisons): all but fmi2GetDirectionalDerivative, fmi2GetRealStatus and
 * the Model Exchange functions; an fmi2OK message at fmi2Instantiate and
 * fmi2Reset says so, since the calls are then slower.  How the calls are
 * made is otherwise not logged.
 *
 * Model Exchange
 * --------------
 * pythonfmu 0.7.0 knows Co-Simulation only, so fmi2Instantiate with
 * fmi2ModelExchange still has it create its instance for Co-Simulation (the
 * slave object, its variables, logging and FMU states are the same), then
 * tells the new slave: it calls the slave's _begin_model_exchange() and asks
 * me_sizes() for its numbers of continuous states (nx) and event indicators
 * (nz), which the instance keeps.  An FMU whose slave is not an fmu_kit one
 * cannot do that, and fmi2Instantiate(fmi2ModelExchange) refuses it (NULL,
 * with an fmi2Error message).  fmi2Reset, whose new slave knows nothing of
 * it, tells it again.  The instance remembers its interface for its life.
 *
 * The state machine follows the Model Exchange table:
 * fmi2ExitInitializationMode leads to eventMode, fmi2EnterContinuousTimeMode
 * to continuousTimeMode and fmi2EnterEventMode back; the common functions
 * (fmi2GetReal, fmi2Terminate, fmi2Reset, ...) are allowed in the states
 * the table names (the masks mirror those of the Modelica Reference-FMUs),
 * the Co-Simulation ones nowhere, and those of Model Exchange nowhere in a
 * Co-Simulation instance (each refusal says which interface the instance
 * has).  fmi2Get/SetFMUstate and the serialised states work in the Model
 * Exchange states too and bring the state machine back to the state they
 * were taken in; a state of the other interface is refused.
 *
 * Every Model Exchange function (fmi2SetTime, fmi2SetContinuousStates,
 * fmi2GetDerivatives, fmi2GetEventIndicators, fmi2GetContinuousStates,
 * fmi2GetNominalsOfContinuousStates, fmi2EnterEventMode,
 * fmi2NewDiscreteStates, fmi2EnterContinuousTimeMode and
 * fmi2CompletedIntegratorStep) is a direct call of one method of the slave
 * (me_set_time, me_get_derivatives, ..., all of fmu_kit.slave.FmuSlave),
 * also with FMU_KIT_SHIM_FORWARD_ALL=1, since pythonfmu has nothing to
 * forward them to.  Before calling, the shim
 * checks the count argument (nx, ni) against the slave's count and the
 * pointers (NULL only with a count of 0); a mismatch is fmi2Error with a
 * message naming both counts, like a NULL argument: nothing is called,
 * nothing changes.  An array or fmi2EventInfo is written only when the
 * slave's whole answer is good: a list or tuple of exactly the expected
 * number of finite floats (or flags), else nothing is written and the call
 * is fmi2Error (a value that is not finite) or fmi2Fatal (an answer of the
 * wrong shape, as for fmi2GetDirectionalDerivative).  A slave refuses a call
 * by logging an error and returning None: fmi2Error, nothing written, and,
 * since it changed nothing, no change of state.  fmi2GetReal, fmi2SetReal,
 * fmi2GetDirectionalDerivative (whose unknowns may then be derivatives and
 * knowns states) and the rest are the same calls as in Co-Simulation.
 *
 * Arguments
 * ---------
 * fmi2Instantiate refuses (NULL, with an fmi2Error message when there is a
 * logger) a NULL instanceName or fmuGUID (pythonfmu would abort the process
 * building a std::string from NULL), and an FMU mix-up, by this rule: the
 * host's fmuGUID must equal the GUID fmu_build.shim.install_shim wrote into
 * <resources>/fmu_guid.txt (so TrackModule's library pointed at Chassis's
 * resources refuses, and so do resources without the file), and, when this
 * library finds its own modelDescription.xml at <binary dir>/../../, the
 * guid attribute of its fmiModelDescription.  NULL functions, a NULL logger
 * (the FMU then tells nobody) and a NULL or unusable fmuResourceLocation
 * (<fmu>/resources is taken) are accepted.  So are a NULL allocateMemory
 * and freeMemory, on purpose: the FMU never calls the host's (Python and
 * pythonfmu allocate their own memory; the inner library is handed calloc
 * and free), and its model description says so with
 * canNotUseMemoryManagementFunctions="true", under which FMI 2.0 lets the
 * host pass NULL for them.  The Modelica Reference-FMUs likewise never call
 * them (they refuse only a NULL functions or logger).
 *
 * pythonfmu 0.7.0 crashes (a NULL Python string) on an instanceName or a
 * resources path that is not UTF-8.  So Python gets the name with each byte
 * that is not part of a valid UTF-8 sequence written as \xNN (the slave's
 * messages show that), while the shim's messages and every message's
 * instance argument keep the host's bytes; and a resources folder whose path
 * is not UTF-8 is opened once (O_PATH, kept open for the process) and given
 * to pythonfmu as /proc/self/fd/<n>, the same folder by an ASCII name.
 *
 * Every other function refuses a NULL pointer it would have to read or
 * write (vr, value, order, FMUstate, size, status values, ...) with fmi2Error
 * and a message, and an array length (nvr, nUnknown, nKnown) greater than
 * the number of ScalarVariable elements of that modelDescription.xml (1 << 20
 * when it cannot be read): every variable once is the most a call can mean,
 * and SIZE_MAX would have pythonfmu fail fatally or read far past the array.
 * These refusals do nothing, not even change the state, like a call out of
 * order; the nvr test is one comparison, the only cost in the direct calls.
 * fmi2Get/SetBoolean and fmi2Get/SetString of an FMU without variables of
 * that type (none of fmu_kit's has any) are answered here: nvr = 0 is
 * fmi2OK, any reference is fmi2Error naming it, with no change of state
 * (pythonfmu raises: fmi2Fatal).  A status inquiry the FMU cannot answer,
 * anything but fmi2GetRealStatus(fmi2LastSuccessfulTime), is fmi2Discard
 * with a message (FMI 2.0: a status that is not available), again without
 * a change of state (pythonfmu 0.7.0 says fmi2Error, "not supported").
 *
 * A serialised FMU state is "FKS4", the CRC-32 of every byte after it, the
 * state machine's state, the length of pythonfmu's bytes, the instance's
 * time, then those bytes.
 * fmi2SerializeFMUstate writes only into a buffer of exactly the size
 * fmi2SerializedFMUstateSize gives (any other is fmi2Error, nothing
 * written), and fmi2DeSerializeFMUstate refuses bytes of another size than
 * the header's (cut or padded) or whose checksum does not match (a bit
 * flipped anywhere), with fmi2Error before anything reaches Python.
 *
 * FMU states
 * ----------
 * An fmi2FMUstate is the address of a wrapper (ShimFMUstate) around
 * pythonfmu's state.  Each instance keeps a list of the wrappers it handed
 * out (fmi2GetFMUstate, fmi2DeSerializeFMUstate) and the host has not freed,
 * and every function compares a state it is given with that list before it
 * reads anything through it: a pointer that is not on it (garbage, a state
 * already freed, another instance's state, the address of the host's
 * variable instead of its value) is refused with fmi2Error and a message
 * naming it, without a change of state.  The functions that take the
 * address of the host's variable (fmi2FMUstate *) refuse an issued state
 * given in its place (fmusim 0.0.39 passes the state to fmi2FreeFMUstate);
 * what that variable holds must be NULL or an issued state, except in
 * fmi2DeSerializeFMUstate, which writes it and frees only an issued state it
 * held.  The address itself must be one the host can read and write, as for
 * every pointer argument.  fmi2FreeInstance frees the states the host left.
 *
 * Time
 * ----
 * Each instance keeps its own time: the startTime of fmi2SetupExperiment (0
 * before one and after fmi2Reset), then the end t + h of each successful
 * fmi2DoStep, or the time of the FMU state fmi2SetFMUstate restores
 * (serialised states carry it).  fmi2DoStep refuses a currentCommunicationPoint
 * that is NaN or lies farther than 1e-9 max(1 s, |time|) from that time (a
 * master that goes back or jumps), and a step whose end t + h is not
 * finite, with fmi2Error and a message naming the point and the time,
 * without a change of state; the slave refuses a step size that is not
 * finite and > 0.  The tolerance takes in how masters compute their points
 * (t + h accumulated, start + k h, integer nanoseconds converted as libcosim
 * does), which differ from the instance's t + h by a few units in the last
 * place, 2.2e-16 relative each; below 1 s it is 1e-9 s.  The point the
 * master passes is the one the slave gets, and t + h of it becomes the
 * time, so an accepted point changes no result.  fmi2LastSuccessfulTime is
 * that time, finite always.  fmi2SetupExperiment refuses, with fmi2Error and
 * without a change of state, a startTime that is not finite, a defined
 * stopTime that is not finite or before startTime, and a defined tolerance
 * that is not finite or negative.
 *
 * Build: cc -O2 -Wall -Wextra -fPIC -shared fmi2_shim.c -o <id>.so -ldl
 *        -lpthread
 */

#define _GNU_SOURCE /* dladdr, RTLD_DEFAULT */

#include <dlfcn.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stddef.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "fmi2Functions.h"
#include "fmukit_python.h"

/* File names agreed with fmu_build/shim.py. */
#define INNER_LIBRARY_NAME  "pythonfmu-export.so"
#define GUID_FILE_NAME      "fmu_guid.txt"

/* The most values one call may name when the FMU's modelDescription.xml
   cannot be read (see "Arguments" in the top comment). */
#define MAX_NVR_WITHOUT_DESCRIPTION ((size_t)1 << 20)

/* ------------------------------------------------------------------------ */
/* The inner (original pythonfmu) library                                    */
/* ------------------------------------------------------------------------ */

/* Every inner function the shim forwards to.  X-macro so that the table of
   pointers and the dlsym loop cannot drift apart. */
#define INNER_FUNCTIONS(X)                                                    \
    X(Instantiate) X(FreeInstance) X(SetDebugLogging) X(SetupExperiment)      \
    X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate)         \
    X(Reset) X(GetReal) X(GetInteger) X(GetBoolean) X(GetString) X(SetReal)   \
    X(SetInteger) X(SetBoolean) X(SetString) X(GetFMUstate) X(SetFMUstate)    \
    X(FreeFMUstate) X(SerializedFMUstateSize) X(SerializeFMUstate)            \
    X(DeSerializeFMUstate) X(GetDirectionalDerivative)                        \
    X(SetRealInputDerivatives) X(GetRealOutputDerivatives) X(DoStep)          \
    X(CancelStep) X(GetStatus) X(GetRealStatus) X(GetIntegerStatus)           \
    X(GetBooleanStatus) X(GetStringStatus)

typedef struct {
#define DECLARE_POINTER(name) fmi2##name##TYPE *name;
    INNER_FUNCTIONS(DECLARE_POINTER)
#undef DECLARE_POINTER
} InnerApi;

/* One inner library per shim file (i.e. per FMU); every instance of this FMU
   shares it.  It is never dlclose'd: unloading it gains nothing, Python may
   still hold state created through it (the slave's modules, instances leaked
   after fmi2Fatal), and its library destructor is the one that would finalise
   the interpreter if pythonfmu had ever initialised it. */
static InnerApi inner;
static int inner_loaded;
static int python_resolved; /* resolve_python() has run (under load_lock) */

/* The inner library's finalizePythonInterpreter (NULL if it has none), called
   by release_inner_py_state() at exit; see the top comment. */
static void (*inner_finalize_py_state)(void);

static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;

/* ------------------------------------------------------------------------ */
/* Per-instance data and the state machine                                   */
/* ------------------------------------------------------------------------ */

/* States of FMI 2.0 Co-Simulation (section 4.2.4) and Model Exchange
   (section 3.2.3), as bits so that each function can name the set of states
   it is allowed in.  An instance only ever is in the states of its interface
   plus the common ones (instantiated, initializationMode, terminated, error,
   fatal), so one mask serves both.  stepInProgress and stepCanceled never
   occur (pythonfmu's fmi2DoStep is synchronous) but are kept so the masks
   read like the standard's tables.  The values are those of the serialised
   FMU state's header: new states get new bits. */
typedef enum {
    ST_INSTANTIATED      = 1 << 0,
    ST_INITIALIZATION    = 1 << 1,
    ST_STEP_COMPLETE     = 1 << 2,
    ST_STEP_IN_PROGRESS  = 1 << 3,
    ST_STEP_FAILED       = 1 << 4,
    ST_STEP_CANCELED     = 1 << 5,
    ST_TERMINATED        = 1 << 6,
    ST_ERROR             = 1 << 7,
    ST_FATAL             = 1 << 8,
    ST_EVENT_MODE        = 1 << 9,  /* Model Exchange only */
    ST_CONTINUOUS_TIME   = 1 << 10  /* Model Exchange only */
} ShimState;

#define KEEP_STATE 0 /* "no transition" for finish_call() */

/* The states only one interface has. */
#define CS_STATES           (ST_STEP_COMPLETE | ST_STEP_IN_PROGRESS | ST_STEP_FAILED | \
                             ST_STEP_CANCELED)
#define ME_STATES           (ST_EVENT_MODE | ST_CONTINUOUS_TIME)

/* Not states: a mask with one of these refuses the call on an instance of
   the other interface, whatever its state (see check_call). */
#define CS_ONLY             (1u << 30)
#define ME_ONLY             (1u << 29)

/* Allowed-state masks, from the FMI 2.0 state tables (Co-Simulation and
   Model Exchange, mirroring the masks of the Modelica Reference-FMUs). */
#define MASK_ANY_BUT_FATAL  (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | \
                             ST_STEP_IN_PROGRESS | ST_STEP_FAILED | ST_STEP_CANCELED | \
                             ST_TERMINATED | ST_ERROR | ME_STATES)
/* fmi2Reset, fmi2FreeInstance and the FMU-state functions. */
#define MASK_SETTABLE       (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | \
                             ST_STEP_FAILED | ST_STEP_CANCELED | ST_TERMINATED | ST_ERROR | \
                             ME_STATES)
#define MASK_GET            (ST_INITIALIZATION | ST_STEP_COMPLETE | ST_STEP_FAILED | \
                             ST_STEP_CANCELED | ST_TERMINATED | ST_ERROR | ME_STATES)
/* fmi2SetInteger, -Boolean, -String; fmi2SetReal also in continuousTimeMode
   (for continuous-time inputs). */
#define MASK_SET            (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | \
                             ST_EVENT_MODE)
#define MASK_SET_REAL       (MASK_SET | ST_CONTINUOUS_TIME)
#define MASK_TERMINATE      (ST_STEP_COMPLETE | ST_STEP_FAILED | ME_STATES)

/* Co-Simulation only. */
#define MASK_INPUT_DERIVS   (CS_ONLY | ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE)
#define MASK_OUTPUT_DERIVS  (CS_ONLY | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_STEP_CANCELED | \
                             ST_TERMINATED | ST_ERROR)
#define MASK_DO_STEP        (CS_ONLY | ST_STEP_COMPLETE)
#define MASK_CANCEL_STEP    (CS_ONLY | ST_STEP_IN_PROGRESS)
#define MASK_GET_STATUS     (CS_ONLY | ST_STEP_COMPLETE | ST_STEP_IN_PROGRESS | ST_STEP_FAILED | \
                             ST_TERMINATED)

/* Model Exchange only: fmi2EnterEventMode, fmi2SetTime; fmi2NewDiscreteStates,
   fmi2EnterContinuousTimeMode; fmi2SetContinuousStates,
   fmi2CompletedIntegratorStep; fmi2GetContinuousStates,
   fmi2GetEventIndicators; fmi2GetDerivatives; fmi2GetNominalsOfContinuousStates. */
#define MASK_ENTER_EVENT    (ME_ONLY | ME_STATES)
#define MASK_SET_TIME       (ME_ONLY | ME_STATES)
#define MASK_EVENT_MODE     (ME_ONLY | ST_EVENT_MODE)
#define MASK_CONTINUOUS     (ME_ONLY | ST_CONTINUOUS_TIME)
#define MASK_GET_STATES     (ME_ONLY | ST_INITIALIZATION | ME_STATES | ST_TERMINATED | ST_ERROR)
#define MASK_DERIVATIVES    (ME_ONLY | ME_STATES | ST_TERMINATED | ST_ERROR)
#define MASK_NOMINALS       (ME_ONLY | ST_INSTANTIATED | ME_STATES | ST_TERMINATED | ST_ERROR)

typedef struct {
    fmi2Component inner;              /* pythonfmu's instance                  */
    ShimState state;
    int inner_fatal;                  /* the inner library itself returned
                                         fmi2Fatal: its instance is unusable  */
    char *name;                       /* instance name (our copy)              */
    size_t max_nvr;                   /* the most values one call may name (see
                                         "Arguments" in the top comment)      */
    int counted_variables;            /* max_nvr is the number of variables   */
    int answers_booleans;             /* the FMU has no Boolean variables: the
                                         shim answers fmi2Get/SetBoolean      */
    int answers_strings;              /* ... and String ones                  */
    char entry[256];                  /* the FMU's entry module (slavemodule.txt) */
    int model_exchange;               /* instantiated for Model Exchange (see
                                         the top comment), with the slave's
                                         numbers of continuous states and of
                                         event indicators (me_sizes()), which
                                         the count arguments must equal       */
    size_t nx, nz;

    /* The host's logger, kept to forward messages to. */
    fmi2CallbackLogger host_logger;
    fmi2ComponentEnvironment host_env;
    fmi2Boolean host_logging_on;      /* fmi2Instantiate / fmi2SetDebugLogging */
    size_t n_categories;              /* 0: all categories                     */
    char **categories;

    /* Callbacks handed to the inner library; componentEnvironment points back
       at this struct.  pythonfmu keeps the pointer, so it lives here. */
    fmi2CallbackFunctions inner_callbacks;

    /* Highest status logged by the inner library during the current call. */
    fmi2Status call_status;

    /* While pythonfmu creates the instance (fmi2Instantiate): a message of
       it that says memory ran out, held back (see out_of_memory_text). */
    int instantiating;
    fmi2Status held_status;
    char held_category[64];
    char held[1024];

    /* Direct calls (see the top comment): the slave's Python object and its
       log queue (strong references; NULL: every call is forwarded), whether
       the five per-step calls go to it (not with FMU_KIT_SHIM_FORWARD_ALL=1). */
    void *slave;
    void *log_queue;
    int direct_calls;
    /* The fast paths (see "Fast paths" in the top comment): per value
       reference its FAST_* flags, and the bounds within which fmi2SetReal
       stores a real input; NULL (fast_count 0) when the slave gives none. */
    unsigned char *fast_flags;
    double *fast_low, *fast_high;
    size_t fast_count;

    /* The instance's time (see "Time" in the top comment): the start time
       (fmi2SetupExperiment; 0 before), then the end of the last successful
       step or a restored state's time; fmi2LastSuccessfulTime. */
    fmi2Real last_successful_time;

    /* Every FMU state this instance handed out and the host has not freed
       (a list through ShimFMUstate.next): a pointer is used as a state only
       when it is one of them (see "FMU states" in the top comment). */
    struct ShimFMUstate *states;
} Shim;

/* Wrapper around pythonfmu's FMU state that remembers the shim state it was
   taken in, so that fmi2SetFMUstate restores the state machine as well. */
typedef struct ShimFMUstate {
    fmi2FMUstate inner;
    ShimState state;
    fmi2Real time;                    /* the instance's time then             */
    struct ShimFMUstate *next;        /* the instance's next issued state     */
} ShimFMUstate;

/* Serialized states start with this header: the magic, the CRC-32 of every
   byte after it, the shim state (both little-endian 32-bit words), the
   length of pythonfmu's bytes that follow (little-endian, 64 bits), the
   instance's time (the bits of the double, little-endian); see
   fmi2SerializeFMUstate. */
#define SERIAL_MAGIC "FKS4"
#define SERIAL_HEADER_SIZE 28
#define SERIAL_CHECKED_FROM 8 /* the checksum covers bytes 8 .. size - 1 */
#define SERIAL_LENGTH_AT 12
#define SERIAL_TIME_AT 20

static const char *state_name(ShimState st)
{
    switch (st) {
    case ST_INSTANTIATED:     return "instantiated";
    case ST_INITIALIZATION:   return "initializationMode";
    case ST_STEP_COMPLETE:    return "stepComplete";
    case ST_STEP_IN_PROGRESS: return "stepInProgress";
    case ST_STEP_FAILED:      return "stepFailed";
    case ST_STEP_CANCELED:    return "stepCanceled";
    case ST_TERMINATED:       return "terminated";
    case ST_ERROR:            return "error";
    case ST_FATAL:            return "fatal";
    case ST_EVENT_MODE:       return "eventMode";
    case ST_CONTINUOUS_TIME:  return "continuousTimeMode";
    }
    return "unknown";
}

/* ------------------------------------------------------------------------ */
/* Logging                                                                   */
/* ------------------------------------------------------------------------ */

/* pythonfmu's log categories, used for the shim's own messages. */
static const char *category_for(fmi2Status status)
{
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error:   return "logStatusError";
    case fmi2Fatal:   return "logStatusFatal";
    default:          return "logAll";
    }
}

/* Messages with status >= fmi2Warning always reach the host; fmi2OK messages
   only when the host asked for logging and (if it narrowed the categories
   with fmi2SetDebugLogging) the category is one it enabled. */
static int host_wants(const Shim *s, fmi2Status status, const char *category)
{
    size_t i;
    if (s->host_logger == NULL)
        return 0;
    if (status != fmi2OK)
        return 1;
    if (!s->host_logging_on)
        return 0;
    if (s->n_categories == 0)
        return 1;
    for (i = 0; category != NULL && i < s->n_categories; i++)
        if (strcmp(s->categories[i], category) == 0)
            return 1;
    return 0;
}

/* The host logger is printf-like; the text is always passed as the argument
   of "%s" so that a '%' in a (Python) message cannot be taken as a format. */
static void emit(fmi2CallbackLogger logger, fmi2ComponentEnvironment env,
                 const char *instance, fmi2Status status, const char *category,
                 const char *text)
{
    if (logger != NULL)
        logger(env, instance ? instance : "", status, category ? category : "", "%s",
               text ? text : "");
}

static void vformat_and_emit(fmi2CallbackLogger logger, fmi2ComponentEnvironment env,
                             const char *instance, fmi2Status status,
                             const char *fmt, va_list ap)
{
    char text[2048];
    vsnprintf(text, sizeof text, fmt, ap);
    emit(logger, env, instance, status, category_for(status), text);
}

/* A message from the shim itself about an instance. */
__attribute__((format(printf, 3, 4)))
static void shim_log(const Shim *s, fmi2Status status, const char *fmt, ...)
{
    va_list ap;
    if (!host_wants(s, status, category_for(status)))
        return;
    va_start(ap, fmt);
    vformat_and_emit(s->host_logger, s->host_env, s->name, status, fmt, ap);
    va_end(ap);
}

/* A message from the shim before an instance exists (fmi2Instantiate). */
__attribute__((format(printf, 4, 5)))
static void host_log(const fmi2CallbackFunctions *functions, const char *instance,
                     fmi2Status status, const char *fmt, ...)
{
    va_list ap;
    if (functions == NULL || functions->logger == NULL)
        return;
    va_start(ap, fmt);
    vformat_and_emit(functions->logger, functions->componentEnvironment, instance, status,
                     fmt, ap);
    va_end(ap);
}

/* Whether a message of pythonfmu says that memory ran out: its thread could
   not be started (std::system_error, EAGAIN), Python raised MemoryError, C++
   threw std::bad_alloc, or a call failed with ENOMEM.  pythonfmu logs these
   without a category or a call named; fmi2Instantiate says it in its own
   words when the instance was not created. */
static int out_of_memory_text(const char *message)
{
    static const char *const SIGNS[] = {"Resource temporarily unavailable", "MemoryError",
                                        "bad_alloc", "Cannot allocate memory"};
    size_t i;
    for (i = 0; message != NULL && i < sizeof SIGNS / sizeof SIGNS[0]; i++)
        if (strstr(message, SIGNS[i]) != NULL)
            return 1;
    return 0;
}

/* The logger given to the inner library.  pythonfmu passes its (already
   formatted, possibly '%'-containing) message as the format argument with no
   further arguments, so `message` is used as plain text and never formatted. */
static void inner_logger(fmi2ComponentEnvironment env, fmi2String instance,
                         fmi2Status status, fmi2String category, fmi2String message, ...)
{
    Shim *s = (Shim *)env;
    (void)instance; /* pythonfmu's copy of the name, perhaps escaped: the host's is s->name */
    if (s == NULL)
        return;
    if (status <= fmi2Fatal && status > s->call_status)
        s->call_status = status;
    if (s->instantiating && s->held[0] == '\0' && out_of_memory_text(message)) {
        s->held_status = status;
        snprintf(s->held_category, sizeof s->held_category, "%s", category ? category : "");
        snprintf(s->held, sizeof s->held, "%s", message);
        return;
    }
    if (host_wants(s, status, category))
        emit(s->host_logger, s->host_env, s->name, status, category, message);
}

/* ------------------------------------------------------------------------ */
/* Forwarding helpers                                                        */
/* ------------------------------------------------------------------------ */

/* Refuse calls on a NULL instance, on a dead (fatal) instance, on an
   instance of the other interface (a mask with CS_ONLY or ME_ONLY), and in
   states the standard does not allow them in. */
static fmi2Status check_call(const Shim *s, const char *fn, unsigned allowed)
{
    if (s == NULL)
        return fmi2Error; /* no instance, hence no logger to tell */
    if (s->state == ST_FATAL) {
        shim_log(s, fmi2Fatal, "%s: refused, the instance is in state 'fatal' after an "
                 "earlier fmi2Fatal; only fmi2FreeInstance is possible", fn);
        return fmi2Fatal;
    }
    if ((allowed & ME_ONLY) && !s->model_exchange) {
        shim_log(s, fmi2Error, "%s is a Model Exchange function; this instance was "
                 "instantiated for Co-Simulation; call ignored", fn);
        return fmi2Error;
    }
    if ((allowed & CS_ONLY) && s->model_exchange) {
        shim_log(s, fmi2Error, "%s is a Co-Simulation function; this instance was "
                 "instantiated for Model Exchange; call ignored", fn);
        return fmi2Error;
    }
    if (!(s->state & allowed)) {
        shim_log(s, fmi2Error, "%s: not allowed in state '%s' (FMI 2.0 %s "
                 "calling sequence); call ignored", fn, state_name(s->state),
                 s->model_exchange ? "model exchange" : "co-simulation");
        return fmi2Error;
    }
    return fmi2OK;
}

/* Opens every forwarding function: defines `s` and returns early when the
   call is refused. */
#define GUARD(fn, allowed)                                      \
    Shim *const s = (Shim *)c;                                  \
    do {                                                        \
        fmi2Status guard_status_ = check_call(s, fn, (allowed)); \
        if (guard_status_ != fmi2OK)                            \
            return guard_status_;                               \
    } while (0)

static fmi2Status null_argument(const Shim *s, const char *fn, const char *what)
{
    shim_log(s, fmi2Error, "%s: argument %s is NULL", fn, what);
    return fmi2Error;
}

#define REQUIRE(fn, ptr)                                \
    do {                                                \
        if ((ptr) == NULL)                              \
            return null_argument(s, fn, #ptr);          \
    } while (0)

/* An array length no call of this FMU can mean (see "Arguments" in the top
   comment), refused like a NULL argument: before anything is read, and
   without a change of state. */
static fmi2Status too_many_values(const Shim *s, const char *fn, const char *what, size_t n)
{
    if (s->counted_variables)
        shim_log(s, fmi2Error, "%s: %s = %zu is more than the %zu variables of this FMU; "
                 "call ignored", fn, what, n, s->max_nvr);
    else
        shim_log(s, fmi2Error, "%s: %s = %zu is more than %zu, the most values one call "
                 "may name; call ignored", fn, what, n, s->max_nvr);
    return fmi2Error;
}

#define REQUIRE_COUNT(fn, n)                                \
    do {                                                    \
        if ((n) > s->max_nvr)                               \
            return too_many_values(s, fn, #n, (n));         \
    } while (0)

/* Forwards one inner call: clears the per-call log status, evaluates the
   call, then merges the logged status into the result. */
#define FORWARD(call, on_ok, on_discard) \
    (s->call_status = fmi2OK, finish_call(s, inner.call, (on_ok), (on_discard)))

/* Result = max(inner result, worst logged status); then the state machine:
   Fatal -> fatal, Error -> error, Discard -> on_discard (if given),
   OK/Warning -> on_ok (if given). */
static fmi2Status finish_call(Shim *s, fmi2Status inner_status, unsigned on_ok,
                              unsigned on_discard)
{
    fmi2Status status = inner_status;
    if (s->call_status > status)
        status = s->call_status;
    if (inner_status == fmi2Fatal)
        s->inner_fatal = 1;

    if (status == fmi2Fatal)
        s->state = ST_FATAL;
    else if (status == fmi2Error)
        s->state = ST_ERROR;
    else if (status == fmi2Discard && on_discard != KEEP_STATE)
        s->state = (ShimState)on_discard;
    else if (status <= fmi2Warning && on_ok != KEEP_STATE)
        s->state = (ShimState)on_ok;
    return status;
}

/* ------------------------------------------------------------------------ */
/* Direct calls to an fmu_kit slave (see "Direct calls" in the top comment)  */
/* ------------------------------------------------------------------------ */

typedef void PyObj; /* PyObject, used only through the functions below */

/* The Python C-API functions the direct calls use, looked up in the process
   once Python is there.  X-macro: (return type, name, parameter list). */
#define PYTHON_FUNCTIONS(X)                                                   \
    X(int, PyGILState_Ensure, (void))                                         \
    X(void, PyGILState_Release, (int))                                        \
    X(PyObj *, PyUnicode_InternFromString, (const char *))                    \
    X(PyObj *, PyImport_GetModuleDict, (void))                                \
    X(PyObj *, PyDict_GetItemString, (PyObj *, const char *))                 \
    X(PyObj *, PyObject_CallMethodObjArgs, (PyObj *, PyObj *, ...))           \
    X(PyObj *, PyObject_GetAttr, (PyObj *, PyObj *))                          \
    X(int, PyObject_SetAttr, (PyObj *, PyObj *, PyObj *))                     \
    X(char *, PyBytes_AsString, (PyObj *))                                    \
    X(ptrdiff_t, PyBytes_Size, (PyObj *))                                     \
    X(PyObj *, PyList_New, (ptrdiff_t))                                       \
    X(int, PyList_SetItem, (PyObj *, ptrdiff_t, PyObj *))                     \
    X(PyObj *, PyList_GetItem, (PyObj *, ptrdiff_t))                          \
    X(ptrdiff_t, PyList_Size, (PyObj *))                                      \
    X(PyObj *, PyTuple_GetItem, (PyObj *, ptrdiff_t))                         \
    X(ptrdiff_t, PyTuple_Size, (PyObj *))                                     \
    X(int, PyObject_IsInstance, (PyObj *, PyObj *))                           \
    X(PyObj *, PyLong_FromUnsignedLong, (unsigned long))                      \
    X(PyObj *, PyLong_FromLong, (long))                                       \
    X(long, PyLong_AsLong, (PyObj *))                                         \
    X(PyObj *, PyFloat_FromDouble, (double))                                  \
    X(double, PyFloat_AsDouble, (PyObj *))                                    \
    X(int, PyObject_IsTrue, (PyObj *))                                        \
    X(PyObj *, PyErr_Occurred, (void))                                        \
    X(void, PyErr_Fetch, (PyObj **, PyObj **, PyObj **))                      \
    X(void, PyErr_Clear, (void))                                              \
    X(PyObj *, PyObject_Repr, (PyObj *))                                      \
    X(const char *, PyUnicode_AsUTF8, (PyObj *))                              \
    X(void, Py_DecRef, (PyObj *))

static struct {
#define DECLARE_PYTHON_POINTER(type, name, parameters) type (*name) parameters;
    PYTHON_FUNCTIONS(DECLARE_PYTHON_POINTER)
#undef DECLARE_PYTHON_POINTER
    PyObj *none, *true_, *list_type, *tuple_type;
    /* Interned method names. */
    PyObj *claim_new_slave, *get_log_queue, *get_real, *get_integer, *set_real,
          *set_integer, *do_step, *get_directional_derivative;
    /* ... and those of the fast paths: methods and attributes. */
    PyObj *shim_tables, *refresh_outputs, *values, *outputs_stale;
    /* ... and those of Model Exchange (see the top comment). */
    PyObj *begin_model_exchange, *me_sizes, *me_set_time, *me_set_continuous_states,
          *me_get_continuous_states, *me_get_nominals, *me_get_derivatives,
          *me_get_event_indicators, *me_enter_event_mode, *me_new_discrete_states,
          *me_enter_continuous_time_mode, *me_completed_integrator_step;
} py;
static int py_ready; /* py is complete: direct calls are possible */

/* Looks up the C-API and interns the method names; called once, with
   load_lock held, after Python is initialised.  Leaves py_ready 0 when
   anything is missing (every call is then forwarded, as before). */
static void resolve_python(void)
{
    int gil;
#define RESOLVE_PYTHON(type, name, parameters)                                \
    *(void **)(&py.name) = dlsym(RTLD_DEFAULT, #name);                        \
    if (py.name == NULL)                                                      \
        return;
    PYTHON_FUNCTIONS(RESOLVE_PYTHON)
#undef RESOLVE_PYTHON
    py.none = dlsym(RTLD_DEFAULT, "_Py_NoneStruct");
    py.true_ = dlsym(RTLD_DEFAULT, "_Py_TrueStruct");
    py.list_type = dlsym(RTLD_DEFAULT, "PyList_Type");
    py.tuple_type = dlsym(RTLD_DEFAULT, "PyTuple_Type");
    if (py.none == NULL || py.true_ == NULL || py.list_type == NULL || py.tuple_type == NULL)
        return;
    gil = py.PyGILState_Ensure();
    py.claim_new_slave = py.PyUnicode_InternFromString("_claim_new_slave");
    py.get_log_queue = py.PyUnicode_InternFromString("_get_log_queue");
    py.get_real = py.PyUnicode_InternFromString("get_real");
    py.get_integer = py.PyUnicode_InternFromString("get_integer");
    py.set_real = py.PyUnicode_InternFromString("set_real");
    py.set_integer = py.PyUnicode_InternFromString("set_integer");
    py.do_step = py.PyUnicode_InternFromString("do_step");
    py.get_directional_derivative = py.PyUnicode_InternFromString("get_directional_derivative");
    py.shim_tables = py.PyUnicode_InternFromString("_shim_tables");
    py.refresh_outputs = py.PyUnicode_InternFromString("_refresh_outputs");
    py.values = py.PyUnicode_InternFromString("values");
    py.outputs_stale = py.PyUnicode_InternFromString("_outputs_stale");
    py.begin_model_exchange = py.PyUnicode_InternFromString("_begin_model_exchange");
    py.me_sizes = py.PyUnicode_InternFromString("me_sizes");
    py.me_set_time = py.PyUnicode_InternFromString("me_set_time");
    py.me_set_continuous_states = py.PyUnicode_InternFromString("me_set_continuous_states");
    py.me_get_continuous_states = py.PyUnicode_InternFromString("me_get_continuous_states");
    py.me_get_nominals = py.PyUnicode_InternFromString("me_get_nominals");
    py.me_get_derivatives = py.PyUnicode_InternFromString("me_get_derivatives");
    py.me_get_event_indicators = py.PyUnicode_InternFromString("me_get_event_indicators");
    py.me_enter_event_mode = py.PyUnicode_InternFromString("me_enter_event_mode");
    py.me_new_discrete_states = py.PyUnicode_InternFromString("me_new_discrete_states");
    py.me_enter_continuous_time_mode =
        py.PyUnicode_InternFromString("me_enter_continuous_time_mode");
    py.me_completed_integrator_step =
        py.PyUnicode_InternFromString("me_completed_integrator_step");
    py_ready = py.claim_new_slave && py.get_log_queue && py.get_real && py.get_integer
               && py.set_real && py.set_integer && py.do_step && py.get_directional_derivative
               && py.shim_tables && py.refresh_outputs && py.values && py.outputs_stale
               && py.begin_model_exchange && py.me_sizes && py.me_set_time
               && py.me_set_continuous_states && py.me_get_continuous_states
               && py.me_get_nominals && py.me_get_derivatives && py.me_get_event_indicators
               && py.me_enter_event_mode && py.me_new_discrete_states
               && py.me_enter_continuous_time_mode && py.me_completed_integrator_step;
    py.PyErr_Clear();
    py.PyGILState_Release(gil);
}

static void py_release(PyObj *object)
{
    if (object != NULL)
        py.Py_DecRef(object);
}

/* <entry>._claim_new_slave(), the entry module's import of fmu_kit's: the
   slave this thread created since the last claim (a new reference), or NULL
   (none, or an entry module that is not fmu_kit's).  Call with the GIL held;
   leaves no Python error set. */
static PyObj *claim_new_slave(const char *entry)
{
    PyObj *module = py.PyDict_GetItemString(py.PyImport_GetModuleDict(), entry);
    PyObj *slave = module ? py.PyObject_CallMethodObjArgs(module, py.claim_new_slave, NULL)
                          : NULL;
    py.PyErr_Clear();
    if (slave == py.none) {
        py_release(slave);
        slave = NULL;
    }
    return slave;
}

/* Drops the instance's references to its slave (GIL taken here). */
static void release_slave(Shim *s)
{
    int gil;
    if (s->slave == NULL)
        return;
    gil = py.PyGILState_Ensure();
    py_release(s->slave);
    py_release(s->log_queue);
    py.PyGILState_Release(gil);
    s->slave = s->log_queue = NULL;
    s->direct_calls = 0;
    free(s->fast_flags);
    free(s->fast_low);
    free(s->fast_high);
    s->fast_flags = NULL;
    s->fast_low = s->fast_high = NULL;
    s->fast_count = 0;
}

/* The slave's _shim_tables() into the instance (see "Fast paths" in the top
   comment): three bytes objects, n flags and n low and n high bounds as
   doubles.  Anything else (None: a slave whose methods the fast paths would
   bypass) leaves the instance without fast paths.  Call with the GIL held;
   leaves no Python error set. */
static void take_fast_tables(Shim *s)
{
    PyObj *tables = py.PyObject_CallMethodObjArgs(s->slave, py.shim_tables, NULL);
    PyObj *flags = NULL, *low = NULL, *high = NULL;
    ptrdiff_t n = -1;
    int is_tuple = 0;
    if (tables != NULL && py.PyObject_IsInstance(tables, py.tuple_type) == 1
        && py.PyTuple_Size(tables) == 3) {
        is_tuple = 1;
        flags = py.PyTuple_GetItem(tables, 0);
        low = py.PyTuple_GetItem(tables, 1);
        high = py.PyTuple_GetItem(tables, 2);
        n = flags ? py.PyBytes_Size(flags) : -1;
    }
    if (is_tuple && n > 0 && py.PyBytes_Size(low) == n * (ptrdiff_t)sizeof(double)
        && py.PyBytes_Size(high) == n * (ptrdiff_t)sizeof(double)) {
        s->fast_flags = malloc((size_t)n);
        s->fast_low = malloc((size_t)n * sizeof(double));
        s->fast_high = malloc((size_t)n * sizeof(double));
        if (s->fast_flags && s->fast_low && s->fast_high) {
            memcpy(s->fast_flags, py.PyBytes_AsString(flags), (size_t)n);
            memcpy(s->fast_low, py.PyBytes_AsString(low), (size_t)n * sizeof(double));
            memcpy(s->fast_high, py.PyBytes_AsString(high), (size_t)n * sizeof(double));
            s->fast_count = (size_t)n;
        } else {
            free(s->fast_flags);
            free(s->fast_low);
            free(s->fast_high);
            s->fast_flags = NULL;
            s->fast_low = s->fast_high = NULL;
        }
    }
    py_release(tables);
    py.PyErr_Clear();
}

/* Discards an unclaimed slave of this thread before a forwarded call that
   creates one (fmi2Instantiate, fmi2Reset). */
static void forget_new_slave(const Shim *s)
{
    int gil;
    if (!py_ready)
        return;
    gil = py.PyGILState_Ensure();
    py_release(claim_new_slave(s->entry));
    py.PyGILState_Release(gil);
}

/* After a forwarded fmi2Instantiate or fmi2Reset (`fn`): takes the slave that
   call created for the direct calls, the five per-step ones unless
   FMU_KIT_SHIM_FORWARD_ALL is set, which an fmi2OK message then names
   (logged if the host asked for logging): the calls are slower with it. */
static void take_new_slave(Shim *s, const char *fn)
{
    const char *forward_all = getenv("FMU_KIT_SHIM_FORWARD_ALL");
    PyObj *slave, *queue = NULL;
    int gil;
    release_slave(s);
    if (!py_ready)
        return;
    gil = py.PyGILState_Ensure();
    slave = claim_new_slave(s->entry);
    if (slave != NULL)
        queue = py.PyObject_CallMethodObjArgs(slave, py.get_log_queue, NULL);
    py.PyErr_Clear();
    if (queue == NULL) {
        py_release(slave);
    } else {
        s->slave = slave;
        s->log_queue = queue;
        s->direct_calls = !(forward_all != NULL && strcmp(forward_all, "1") == 0);
        if (s->direct_calls)
            take_fast_tables(s);
    }
    py.PyGILState_Release(gil);
    if (s->slave != NULL && !s->direct_calls)
        shim_log(s, fmi2OK, "%s: FMU_KIT_SHIM_FORWARD_ALL=1: every call goes through pythonfmu's "
                 "own layer, which is slower (meant for comparisons)", fn);
}

/* A list of n Python ints (value references or fmi2Integer values) or floats,
   NULL with a Python error set if it cannot be made. */
static PyObj *py_list(size_t n, const fmi2ValueReference *refs, const fmi2Integer *integers,
                      const fmi2Real *reals)
{
    PyObj *list = py.PyList_New((ptrdiff_t)n);
    size_t i;
    for (i = 0; list != NULL && i < n; i++) {
        PyObj *item = refs ? py.PyLong_FromUnsignedLong(refs[i])
                    : integers ? py.PyLong_FromLong(integers[i])
                    : py.PyFloat_FromDouble(reals[i]);
        if (item == NULL || py.PyList_SetItem(list, (ptrdiff_t)i, item) != 0) {
            py_release(list);
            list = NULL;
        }
    }
    return list;
}

/* Ends a direct call, with the GIL held: a Python error (there should be
   none) is logged as fatal; messages the slave logged are noted.  Releases
   the GIL, then has pythonfmu deliver those messages (see the top comment),
   which raises s->call_status as in a forwarded call. */
static void end_direct_call(Shim *s, const char *fn, int gil)
{
    int logged = py.PyList_Size(s->log_queue) > 0;
    if (py.PyErr_Occurred() != NULL) {
        PyObj *type = NULL, *value = NULL, *traceback = NULL, *text;
        const char *utf8;
        py.PyErr_Fetch(&type, &value, &traceback);
        text = py.PyObject_Repr(value ? value : type);
        utf8 = text ? py.PyUnicode_AsUTF8(text) : NULL;
        shim_log(s, fmi2Fatal, "%s: the slave raised %s", fn, utf8 ? utf8 : "an exception");
        s->call_status = fmi2Fatal;
        py_release(text);
        py_release(type);
        py_release(value);
        py_release(traceback);
        py.PyErr_Clear();
    }
    py.PyGILState_Release(gil);
    if (logged)
        inner.SetReal(s->inner, NULL, 0, NULL);
}

/* get_real / get_integer: fills `reals` or `integers` (one of them NULL). */
static void direct_get(Shim *s, const char *fn, PyObj *method, const fmi2ValueReference vr[],
                       size_t nvr, fmi2Real reals[], fmi2Integer integers[])
{
    int gil = py.PyGILState_Ensure();
    PyObj *refs = py_list(nvr, vr, NULL, NULL);
    PyObj *result = refs ? py.PyObject_CallMethodObjArgs(s->slave, method, refs, NULL) : NULL;
    size_t i;
    py_release(refs);
    if (result != NULL && py.PyList_Size(result) >= (ptrdiff_t)nvr) {
        for (i = 0; i < nvr && py.PyErr_Occurred() == NULL; i++) {
            PyObj *item = py.PyList_GetItem(result, (ptrdiff_t)i);
            if (reals != NULL)
                reals[i] = py.PyFloat_AsDouble(item);
            else
                integers[i] = (fmi2Integer)py.PyLong_AsLong(item);
        }
    } else if (result != NULL && py.PyErr_Occurred() == NULL) {
        shim_log(s, fmi2Fatal, "%s: the slave returned fewer than %zu values", fn, nvr);
        s->call_status = fmi2Fatal;
    }
    py_release(result);
    end_direct_call(s, fn, gil);
}

/* set_real / set_integer of `reals` or `integers` (one of them NULL). */
static void direct_set(Shim *s, const char *fn, PyObj *method, const fmi2ValueReference vr[],
                       size_t nvr, const fmi2Real reals[], const fmi2Integer integers[])
{
    int gil = py.PyGILState_Ensure();
    PyObj *refs = py_list(nvr, vr, NULL, NULL);
    PyObj *values = refs ? py_list(nvr, NULL, integers, reals) : NULL;
    PyObj *result = values ? py.PyObject_CallMethodObjArgs(s->slave, method, refs, values, NULL)
                           : NULL;
    py_release(refs);
    py_release(values);
    py_release(result);
    end_direct_call(s, fn, gil);
}

/* The flags of Shim.fast_flags, those of fmu_kit.slave's SHIM_* (see "Fast
   paths" in the top comment). */
#define FAST_GET_REAL        1u /* get_real returns the stored value            */
#define FAST_GET_INTEGER     2u /* get_integer returns the stored value         */
#define FAST_SET_REAL        4u /* set_values stores a value within the bounds  */
#define FAST_FEEDS_CS        8u /* ... and then the outputs are stale in       */
#define FAST_FEEDS_ME       16u /*     Co-Simulation, in Model Exchange        */

/* Whether every reference has `flag`, and so the fast path answers the call
   as the slave's method would; then `feeds` is whether setting one of them
   makes the outputs stale in the instance's interface. */
static int fast_call(const Shim *s, const fmi2ValueReference vr[], size_t nvr, unsigned flag,
                     int *feeds)
{
    unsigned all = 0;
    size_t i;
    if (s->fast_flags == NULL)
        return 0;
    for (i = 0; i < nvr; i++) {
        unsigned flags = vr[i] < s->fast_count ? s->fast_flags[vr[i]] : 0u;
        if (!(flags & flag))
            return 0;
        all |= flags;
    }
    *feeds = (all & (s->model_exchange ? FAST_FEEDS_ME : FAST_FEEDS_CS)) != 0;
    return 1;
}

/* The fast path of get_real / get_integer: the outputs refreshed if they are
   stale (_refresh_outputs, as the methods do), then the stored values read
   from the slave's value list. */
static void fast_get(Shim *s, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                     fmi2Real reals[], fmi2Integer integers[])
{
    int gil = py.PyGILState_Ensure();
    PyObj *stale = py.PyObject_GetAttr(s->slave, py.outputs_stale);
    PyObj *values = NULL;
    size_t i;
    if (stale != NULL && py.PyObject_IsTrue(stale) == 1)
        py_release(py.PyObject_CallMethodObjArgs(s->slave, py.refresh_outputs, NULL));
    py_release(stale);
    if (py.PyErr_Occurred() == NULL)
        values = py.PyObject_GetAttr(s->slave, py.values);
    for (i = 0; values != NULL && i < nvr; i++) {
        PyObj *item = py.PyList_GetItem(values, (ptrdiff_t)vr[i]);
        if (item == NULL)
            break;
        if (reals != NULL) {
            reals[i] = py.PyFloat_AsDouble(item);
            if (reals[i] == -1.0 && py.PyErr_Occurred() != NULL)
                break;
        } else {
            integers[i] = (fmi2Integer)py.PyLong_AsLong(item);
            if (integers[i] == -1 && py.PyErr_Occurred() != NULL)
                break;
        }
    }
    py_release(values);
    end_direct_call(s, fn, gil);
}

/* The fast path of set_values: when every value lies within its bounds (NaN
   and +-inf never do), all are stored in the slave's value list, and the
   outputs made stale if one of them feeds them; 0 (nothing done) otherwise. */
static int fast_set_real(Shim *s, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2Real value[], int feeds)
{
    int gil;
    PyObj *values;
    size_t i;
    for (i = 0; i < nvr; i++)
        if (!(s->fast_low[vr[i]] <= value[i] && value[i] <= s->fast_high[vr[i]]))
            return 0;
    gil = py.PyGILState_Ensure();
    values = py.PyObject_GetAttr(s->slave, py.values);
    for (i = 0; values != NULL && i < nvr; i++) {
        PyObj *item = py.PyFloat_FromDouble(value[i]);
        if (item == NULL || py.PyList_SetItem(values, (ptrdiff_t)vr[i], item) != 0)
            break;
    }
    if (feeds && py.PyErr_Occurred() == NULL)
        py.PyObject_SetAttr(s->slave, py.outputs_stale, py.true_);
    py_release(values);
    end_direct_call(s, "fmi2SetReal", gil);
    return 1;
}

/* fmi2GetReal, fmi2GetInteger and fmi2SetReal of a direct instance: the fast
   path where it answers the call, else the slave's method. */
static void get_reals(Shim *s, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    int feeds;
    if (fast_call(s, vr, nvr, FAST_GET_REAL, &feeds))
        fast_get(s, "fmi2GetReal", vr, nvr, value, NULL);
    else
        direct_get(s, "fmi2GetReal", py.get_real, vr, nvr, value, NULL);
}

static void get_integers(Shim *s, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    int feeds;
    if (fast_call(s, vr, nvr, FAST_GET_INTEGER, &feeds))
        fast_get(s, "fmi2GetInteger", vr, nvr, NULL, value);
    else
        direct_get(s, "fmi2GetInteger", py.get_integer, vr, nvr, NULL, value);
}

static void set_reals(Shim *s, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    int feeds;
    if (!(fast_call(s, vr, nvr, FAST_SET_REAL, &feeds) && fast_set_real(s, vr, nvr, value, feeds)))
        direct_set(s, "fmi2SetReal", py.set_real, vr, nvr, value, NULL);
}

/* do_step: fmi2OK if it returned True, fmi2Discard if False (as pythonfmu). */
static fmi2Status direct_step(Shim *s, fmi2Real time, fmi2Real step)
{
    int gil = py.PyGILState_Ensure();
    PyObj *t = py.PyFloat_FromDouble(time), *h = py.PyFloat_FromDouble(step);
    PyObj *result = t && h ? py.PyObject_CallMethodObjArgs(s->slave, py.do_step, t, h, NULL)
                           : NULL;
    int done = result ? py.PyObject_IsTrue(result) : 0;
    py_release(t);
    py_release(h);
    py_release(result);
    end_direct_call(s, "fmi2DoStep", gil);
    return done > 0 ? fmi2OK : fmi2Discard;
}

/* get_directional_derivative (see "Direct calls" in the top comment): fills
   `derivatives` and returns fmi2OK if the slave gave n_unknown finite numbers;
   otherwise writes nothing and returns fmi2Error (the slave has logged why,
   or the shim logs it here). */
static fmi2Status direct_derivative(Shim *s, const fmi2ValueReference unknowns[],
                                    size_t n_unknown, const fmi2ValueReference knowns[],
                                    size_t n_known, const fmi2Real seeds[],
                                    fmi2Real derivatives[])
{
    const char *fn = "fmi2GetDirectionalDerivative";
    int gil = py.PyGILState_Ensure();
    PyObj *u = py_list(n_unknown, unknowns, NULL, NULL);
    PyObj *k = u ? py_list(n_known, knowns, NULL, NULL) : NULL;
    PyObj *d = k ? py_list(n_known, NULL, NULL, seeds) : NULL;
    PyObj *result = d ? py.PyObject_CallMethodObjArgs(s->slave, py.get_directional_derivative,
                                                      u, k, d, NULL)
                      : NULL;
    fmi2Real *values = malloc((n_unknown > 0 ? n_unknown : 1) * sizeof *values);
    fmi2Status status = fmi2Error;
    size_t i = 0;
    py_release(u);
    py_release(k);
    py_release(d);
    if (values == NULL) {
        shim_log(s, fmi2Error, "%s: out of memory", fn);
    } else if (result != NULL && result != py.none) { /* None: refused, the slave said why */
        if (py.PyList_Size(result) != (ptrdiff_t)n_unknown && py.PyErr_Occurred() == NULL) {
            shim_log(s, fmi2Fatal, "%s: the slave returned no list of %zu values", fn,
                     n_unknown);
            s->call_status = fmi2Fatal;
        }
        for (i = 0; i < n_unknown && py.PyErr_Occurred() == NULL && s->call_status < fmi2Fatal;
             i++) {
            values[i] = py.PyFloat_AsDouble(py.PyList_GetItem(result, (ptrdiff_t)i));
            if (py.PyErr_Occurred() == NULL && !isfinite(values[i])) {
                shim_log(s, fmi2Error, "%s: the derivative of value reference %u is %g, not "
                         "finite; nothing written", fn, (unsigned)unknowns[i], values[i]);
                break;
            }
        }
        if (i == n_unknown && py.PyErr_Occurred() == NULL && s->call_status < fmi2Fatal) {
            if (n_unknown > 0) /* dvUnknown may be NULL then */
                memcpy(derivatives, values, n_unknown * sizeof *values);
            status = fmi2OK;
        }
    }
    free(values);
    py_release(result);
    end_direct_call(s, fn, gil);
    return status;
}

/* ------------------------------------------------------------------------ */
/* Model Exchange: direct calls (see "Model Exchange" in the top comment)    */
/* ------------------------------------------------------------------------ */

/* What a Model Exchange method of fmu_kit.slave.FmuSlave is given and returns:
   nothing, a float (the time) or a list of floats (the states); nothing
   (None; a refusal is a logged error), a list or tuple of floats, or a tuple
   of booleans (and, for me_new_discrete_states, the next event time after
   them). */
typedef enum { GIVEN_NOTHING, GIVEN_TIME, GIVEN_STATES } MeArgument;
typedef enum { RETURNS_NOTHING, RETURNS_REALS, RETURNS_FLAGS } MeResult;

typedef struct {
    const char *fn;                   /* the FMI function, for messages        */
    PyObj *method;                    /* the slave's method (interned name)    */
    MeArgument given;
    fmi2Real time;                    /* GIVEN_TIME                            */
    const fmi2Real *x;                /* GIVEN_STATES: n values (NULL if n = 0) */
    MeResult returns;
    size_t n;                         /* GIVEN_STATES, RETURNS_REALS: how many  */
    fmi2Real *reals;                  /* RETURNS_REALS: written when all are good */
    const char *what;                 /* RETURNS_REALS: one of them, in messages */
    fmi2Boolean *flags;               /* RETURNS_FLAGS: n_flags of them ...     */
    size_t n_flags;
    fmi2Real *next_time;              /* ... and then a float (NULL: none), read
                                         only when the last flag is true (0 if not) */
} MeCall;

/* The length of a list or tuple (and which it is), -1 for anything else. */
static ptrdiff_t sequence_length(PyObj *object, int *is_tuple)
{
    *is_tuple = 0;
    if (py.PyObject_IsInstance(object, py.list_type) == 1)
        return py.PyList_Size(object);
    if (py.PyObject_IsInstance(object, py.tuple_type) == 1) {
        *is_tuple = 1;
        return py.PyTuple_Size(object);
    }
    py.PyErr_Clear();
    return -1;
}

/* The slave's result for a RETURNS_REALS or RETURNS_FLAGS call into `values`
   (flags as 0 / 1), with the GIL held: fmi2OK; fmi2Error if a float is not
   finite (logged); fmi2Fatal if the result has the wrong shape (logged) or
   an item is no number (a Python error, which end_direct_call reports). */
static fmi2Status parse_me_result(Shim *s, const MeCall *call, PyObj *result, fmi2Real values[])
{
    size_t expected = call->returns == RETURNS_REALS
                          ? call->n : call->n_flags + (call->next_time != NULL);
    int is_tuple;
    size_t i;
    if (sequence_length(result, &is_tuple) != (ptrdiff_t)expected) {
        shim_log(s, fmi2Fatal, "%s: the slave returned no list or tuple of %zu values",
                 call->fn, expected);
        s->call_status = fmi2Fatal;
        return fmi2Fatal;
    }
    for (i = 0; i < expected; i++) {
        PyObj *item = is_tuple ? py.PyTuple_GetItem(result, (ptrdiff_t)i)
                               : py.PyList_GetItem(result, (ptrdiff_t)i);
        if (call->returns == RETURNS_FLAGS && i < call->n_flags) {
            int truth = py.PyObject_IsTrue(item);
            if (truth < 0)
                return fmi2Fatal;
            values[i] = truth;
            continue;
        }
        if (call->returns == RETURNS_FLAGS && values[call->n_flags - 1] == 0) {
            values[i] = 0.0; /* no next event time: the float is not read */
            continue;
        }
        values[i] = py.PyFloat_AsDouble(item);
        if (py.PyErr_Occurred() != NULL)
            return fmi2Fatal;
        if (!isfinite(values[i])) {
            if (call->returns == RETURNS_REALS)
                shim_log(s, fmi2Error, "%s: %s %zu of %zu is %g, not finite; nothing written",
                         call->fn, call->what, i, expected, values[i]);
            else
                shim_log(s, fmi2Error, "%s: the next event time is %g, not finite; nothing "
                         "written", call->fn, values[i]);
            s->call_status = fmi2Error;
            return fmi2Error;
        }
    }
    return fmi2OK;
}

/* One Model Exchange call of the slave, always direct: fmi2OK after writing
   the outputs, or fmi2Error (a refusal: None, or an error the slave logged,
   or a float that is not finite) or fmi2Fatal with nothing written.  The
   call's logged status (s->call_status) is merged in. */
static fmi2Status direct_me(Shim *s, const MeCall *call)
{
    size_t n_values = call->returns == RETURNS_REALS ? call->n : call->n_flags + 1;
    fmi2Real *values = malloc((n_values > 0 ? n_values : 1) * sizeof *values);
    fmi2Status status = fmi2Error;
    int gil = py.PyGILState_Ensure();
    PyObj *argument = call->given == GIVEN_TIME ? py.PyFloat_FromDouble(call->time)
                    : call->given == GIVEN_STATES ? py_list(call->n, NULL, NULL, call->x)
                    : NULL;
    PyObj *result = call->given == GIVEN_NOTHING
                        ? py.PyObject_CallMethodObjArgs(s->slave, call->method, NULL)
                    : argument != NULL
                        ? py.PyObject_CallMethodObjArgs(s->slave, call->method, argument, NULL)
                        : NULL;
    size_t i;
    py_release(argument);
    if (values == NULL) {
        shim_log(s, fmi2Error, "%s: out of memory", call->fn);
        s->call_status = fmi2Error;
    } else if (result == NULL)
        ; /* a Python error: end_direct_call reports it */
    else if (call->returns == RETURNS_NOTHING)
        status = fmi2OK;
    else if (result != py.none) /* None: refused, the slave said why */
        status = parse_me_result(s, call, result, values);
    py_release(result);
    end_direct_call(s, call->fn, gil);
    if (s->call_status > status)
        status = s->call_status;
    if (status == fmi2Error && s->call_status < fmi2Error) /* None, and no message */
        shim_log(s, fmi2Error, "%s: the slave refused the call; nothing written", call->fn);
    if (status <= fmi2Warning) {
        if (call->returns == RETURNS_REALS && call->n > 0)
            memcpy(call->reals, values, call->n * sizeof *values);
        for (i = 0; call->returns == RETURNS_FLAGS && i < call->n_flags; i++)
            call->flags[i] = values[i] != 0 ? fmi2True : fmi2False;
        if (call->returns == RETURNS_FLAGS && call->next_time != NULL)
            *call->next_time = values[call->n_flags];
    }
    free(values);
    return status;
}

/* _begin_model_exchange() and me_sizes() of the instance's new slave, after
   fmi2Instantiate or fmi2Reset (`fn`) of a Model Exchange instance: 1 when
   the slave is an fmu_kit slave that took it and told its sizes, else 0
   (after logging why). */
static int begin_model_exchange(Shim *s, const char *fn)
{
    PyObj *begun, *sizes;
    long nx = -1, nz = -1;
    int gil, is_tuple;
    if (s->slave == NULL) {
        shim_log(s, fmi2Error, "%s: Model Exchange needs an fmu_kit slave, and this FMU's "
                 "slave is none (it can be instantiated for Co-Simulation only); refused", fn);
        return 0;
    }
    s->call_status = fmi2OK;
    gil = py.PyGILState_Ensure();
    begun = py.PyObject_CallMethodObjArgs(s->slave, py.begin_model_exchange, NULL);
    sizes = begun ? py.PyObject_CallMethodObjArgs(s->slave, py.me_sizes, NULL) : NULL;
    if (sizes != NULL && sequence_length(sizes, &is_tuple) == 2) {
        nx = py.PyLong_AsLong(is_tuple ? py.PyTuple_GetItem(sizes, 0)
                                       : py.PyList_GetItem(sizes, 0));
        nz = py.PyLong_AsLong(is_tuple ? py.PyTuple_GetItem(sizes, 1)
                                       : py.PyList_GetItem(sizes, 1));
    }
    py_release(begun);
    py_release(sizes);
    end_direct_call(s, fn, gil);
    if (s->call_status > fmi2Warning)
        return 0; /* the slave said why */
    if (nx < 0 || nz < 0 || (size_t)nx > MAX_NVR_WITHOUT_DESCRIPTION
        || (size_t)nz > MAX_NVR_WITHOUT_DESCRIPTION) {
        shim_log(s, fmi2Error, "%s: the slave's me_sizes() gave no two counts of continuous "
                 "states and event indicators; refused", fn);
        return 0;
    }
    s->nx = (size_t)nx;
    s->nz = (size_t)nz;
    shim_log(s, fmi2OK, "%s: Model Exchange with %zu continuous states and %zu event "
             "indicators", fn, s->nx, s->nz);
    return 1;
}

/* ------------------------------------------------------------------------ */
/* Locating and loading the inner library and Python                        */
/* ------------------------------------------------------------------------ */

/* Directory of this shim library (binaries/linux64), via dladdr on one of its
   own symbols.  Returns 0 on failure. */
static int own_directory(char *dir, size_t size)
{
    Dl_info info;
    char resolved[PATH_MAX];
    char *slash;
    if (dladdr((void *)&own_directory, &info) == 0 || info.dli_fname == NULL)
        return 0;
    /* dli_fname is the name the host passed to dlopen, possibly relative. */
    if (realpath(info.dli_fname, resolved) == NULL)
        return 0;
    slash = strrchr(resolved, '/');
    if (slash == NULL)
        return 0;
    *slash = '\0';
    return snprintf(dir, size, "%s", resolved) < (int)size;
}

/* This FMU's model identifier: the name of this library without ".so"
   (binaries/linux64/<modelIdentifier>.so), "?" if it cannot be told. */
static void own_identifier(char *identifier, size_t size)
{
    Dl_info info;
    const char *name, *slash;
    size_t length;
    snprintf(identifier, size, "?");
    if (dladdr((void *)&own_identifier, &info) == 0 || info.dli_fname == NULL)
        return;
    slash = strrchr(info.dli_fname, '/');
    name = slash ? slash + 1 : info.dli_fname;
    length = strlen(name);
    if (length > 3 && strcmp(name + length - 3, ".so") == 0)
        length -= 3;
    snprintf(identifier, size, "%.*s", (int)length, name);
}

static int hex_value(char ch)
{
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* file:///a/b%20c, file://localhost/a/b and file:/a/b -> /a/b c.  Returns 0
   if the URI is not a local file URI. */
static int uri_to_path(const char *uri, char *path, size_t size)
{
    const char *p;
    size_t n = 0;
    if (uri == NULL || strncmp(uri, "file:", 5) != 0)
        return 0;
    p = uri + 5;
    if (strncmp(p, "//", 2) == 0) {
        p += 2;
        if (strncmp(p, "localhost/", 10) == 0)
            p += 9;
        else if (*p != '/')
            return 0; /* file://host/... : not a local path */
    }
    if (*p != '/')
        return 0;
    while (*p != '\0') {
        char ch = *p++;
        if (ch == '%' && hex_value(p[0]) >= 0 && hex_value(p[1]) >= 0) {
            ch = (char)(hex_value(p[0]) * 16 + hex_value(p[1]));
            p += 2;
        }
        if (n + 1 >= size)
            return 0;
        path[n++] = ch;
    }
    while (n > 1 && path[n - 1] == '/') /* no trailing slash */
        n--;
    path[n] = '\0';
    return 1;
}

/* atexit handler, registered right after the inner library is loaded so
   that it runs before pythonfmu's own static destructor of its PyState
   shared_ptr: releases that shared_ptr through finalizePythonInterpreter
   (which nulls it) instead of letting the C++ destructor free it and
   finalizePythonInterpreter then write into the freed block (see
   "pythonfmu's exit-time use-after-free" in the top comment).  The PyState
   owns no interpreter (the shim or the host does), so this only joins
   pythonfmu's already finished worker thread.  If the host dlclose's the
   shim, glibc runs this handler then (atexit in a shared object is tied to
   it); the inner library stays loaded and creates a new PyState on the next
   fmi2Instantiate, which is also fine. */
static void release_inner_py_state(void)
{
    if (inner_finalize_py_state != NULL)
        inner_finalize_py_state();
}

/* fmukit_python_ensure_v1 of the process's start-up library: the copy of
   libfmukit-python.so.1 loaded first in the process, which serves every
   fmu_kit FMU (fmukit_python.h), or else this FMU's own, loaded by the
   absolute path of this library's folder, so that no search path
   (LD_LIBRARY_PATH, RUNPATH, the cache) can put another copy in its place.
   RTLD_NOLOAD looks the soname up among the loaded libraries only; after
   loading its own the shim looks again, so two FMUs loading theirs at once
   from two threads both take the first one of the process's list.  NULL,
   with `why`, when the library cannot be loaded. */
static fmukit_python_ensure_v1_type *start_library(char *why, size_t size)
{
    char dir[PATH_MAX], path[PATH_MAX + 32];
    void *handle = dlopen(FMUKIT_PYTHON_SONAME, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD);
    fmukit_python_ensure_v1_type *ensure;
    if (handle == NULL) {
        if (!own_directory(dir, sizeof dir)
            || snprintf(path, sizeof path, "%s/%s", dir, FMUKIT_PYTHON_SONAME) >= (int)sizeof path) {
            snprintf(why, size, "cannot locate %s beside the FMU binary", FMUKIT_PYTHON_SONAME);
            return NULL;
        }
        if (dlopen(path, RTLD_NOW | RTLD_GLOBAL) == NULL) {
            snprintf(why, size, "cannot load %s: %s", path, dlerror());
            return NULL;
        }
        handle = dlopen(FMUKIT_PYTHON_SONAME, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD);
    }
    *(void **)(&ensure) = handle != NULL ? dlsym(handle, "fmukit_python_ensure_v1") : NULL;
    if (ensure == NULL)
        snprintf(why, size, "%s has no fmukit_python_ensure_v1", FMUKIT_PYTHON_SONAME);
    return ensure;
}

/* pthread_atfork's child handler: a thread of the parent that was loading
   this FMU's libraries does not exist in the child, so the child gets
   load_lock anew (what it had loaded is kept: the flags are set last). */
static void unlock_load_lock_in_child(void)
{
    pthread_mutex_init(&load_lock, NULL);
}

/* Makes the Python C-API available through the process-wide start-up of
   libfmukit-python (fmukit_python.c: the process's own Python, or an
   isolated CPython found for this FMU).  Logs what it says: why not, naming
   the FMU and the instance (and returns 0), or a warning. */
static int ensure_python(const fmi2CallbackFunctions *functions, const char *instance,
                         const char *resources)
{
    char message[8192], identifier[256];
    fmukit_python_ensure_v1_type *ensure = start_library(message, sizeof message);
    int result = ensure != NULL ? ensure(resources, message, sizeof message) : FMUKIT_PYTHON_FAILED;
    if (result == FMUKIT_PYTHON_FAILED) {
        own_identifier(identifier, sizeof identifier);
        host_log(functions, instance, fmi2Error, "fmi2Instantiate: %s '%s': %s", identifier,
                 instance, message);
        return 0;
    }
    if (result == FMUKIT_PYTHON_WARNING)
        host_log(functions, instance, fmi2Warning, "fmi2Instantiate: %s", message);
    return 1;
}

/* The first line of <folder>/<name>, without its line end, into `line`
   (empty for an empty file); returns 0 (and an empty line) if the file
   cannot be opened. */
static int read_first_line(const char *folder, const char *name, char *line, size_t size)
{
    char file_name[PATH_MAX + 64];
    FILE *file;
    line[0] = '\0';
    snprintf(file_name, sizeof file_name, "%s/%s", folder, name);
    file = fopen(file_name, "r");
    if (file == NULL)
        return 0;
    if (fgets(line, (int)size, file) == NULL)
        line[0] = '\0';
    line[strcspn(line, "\r\n")] = '\0';
    fclose(file);
    return 1;
}

/* The whole of a text file (NUL-terminated, to be freed), NULL if unreadable. */
static char *read_file(const char *file_name)
{
    FILE *file = fopen(file_name, "rb");
    char *text = NULL;
    long length;
    if (file == NULL)
        return NULL;
    if (fseek(file, 0, SEEK_END) == 0 && (length = ftell(file)) >= 0
        && fseek(file, 0, SEEK_SET) == 0 && (text = malloc((size_t)length + 1)) != NULL) {
        if (fread(text, 1, (size_t)length, file) == (size_t)length) {
            text[length] = '\0';
        } else {
            free(text);
            text = NULL;
        }
    }
    fclose(file);
    return text;
}

/* The number of elements <tag ...> in `xml`. */
static size_t count_elements(const char *xml, const char *tag)
{
    size_t n = 0, len = strlen(tag);
    const char *p;
    for (p = strstr(xml, tag); p != NULL; p = strstr(p + len, tag)) {
        char next = p[len];
        if (next == ' ' || next == '\t' || next == '\r' || next == '\n' || next == '>'
            || next == '/')
            n++;
    }
    return n;
}

/* The value of attribute `name` of the first element <tag ...> in `xml`
   (without entity decoding: a GUID has none), into `value`.  Returns 0 if
   there is no such element or attribute. */
static int xml_attribute(const char *xml, const char *tag, const char *name, char *value,
                         size_t size)
{
    const char *p = strstr(xml, tag), *end;
    size_t len = strlen(name);
    if (p == NULL)
        return 0;
    end = strchr(p, '>');
    for (p += strlen(tag); end != NULL && p < end; p++) {
        const char *q = p + 1 + len;
        char quote;
        const char *close;
        if (!(*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n')
            || strncmp(p + 1, name, len) != 0)
            continue;
        while (*q == ' ' || *q == '\t' || *q == '\r' || *q == '\n')
            q++;
        if (*q++ != '=')
            continue;
        while (*q == ' ' || *q == '\t' || *q == '\r' || *q == '\n')
            q++;
        quote = *q++;
        if ((quote != '"' && quote != '\'') || (close = strchr(q, quote)) == NULL
            || close > end || (size_t)(close - q) >= size)
            return 0;
        memcpy(value, q, (size_t)(close - q));
        value[close - q] = '\0';
        return 1;
    }
    return 0;
}

/* Which FMU the host, this library and the resources belong to (see
   "Arguments" in the top comment): refuses (0, after logging why) unless
   fmuGUID equals the GUID the build wrote into the resources and, when this
   library's own <fmu>/modelDescription.xml is there, its GUID.  Sets the
   instance's limit on array lengths and whether it answers Boolean and
   String accesses itself from that modelDescription.xml. */
static int check_identity(const fmi2CallbackFunctions *functions, const char *instance,
                          const char *guid, const char *dir, const char *resources, Shim *s)
{
    char file_name[PATH_MAX + 64], own[128], theirs[128];
    char *text;

    s->max_nvr = MAX_NVR_WITHOUT_DESCRIPTION;
    snprintf(file_name, sizeof file_name, "%s/../../modelDescription.xml", dir);
    text = read_file(file_name);
    if (text != NULL) {
        int found = xml_attribute(text, "<fmiModelDescription", "guid", own, sizeof own);
        size_t variables = count_elements(text, "<ScalarVariable");
        if (variables > 0) {
            s->max_nvr = variables;
            s->counted_variables = 1;
            s->answers_booleans = count_elements(text, "<Boolean") == 0;
            s->answers_strings = count_elements(text, "<String") == 0;
        }
        free(text);
        if (!found) {
            host_log(functions, instance, fmi2Error, "fmi2Instantiate: %s has no guid "
                     "attribute; refused", file_name);
            return 0;
        }
        if (strcmp(guid, own) != 0) {
            host_log(functions, instance, fmi2Error, "fmi2Instantiate: fmuGUID '%s' is not "
                     "this FMU's GUID '%s' (its modelDescription.xml); refused", guid, own);
            return 0;
        }
    }
    if (!read_first_line(resources, GUID_FILE_NAME, theirs, sizeof theirs)) {
        host_log(functions, instance, fmi2Error, "fmi2Instantiate: the resources '%s' are "
                 "not this FMU's: they have no %s; refused", resources, GUID_FILE_NAME);
        return 0;
    }
    if (strcmp(guid, theirs) != 0) {
        host_log(functions, instance, fmi2Error, "fmi2Instantiate: the resources '%s' are "
                 "those of the FMU with GUID '%s', not of this one (fmuGUID '%s'); refused",
                 resources, theirs, guid);
        return 0;
    }
    return 1;
}

static int load_inner(const fmi2CallbackFunctions *functions, const char *instance,
                      const char *dir)
{
    char path[PATH_MAX + 32];
    void *handle;

    snprintf(path, sizeof path, "%s/%s", dir, INNER_LIBRARY_NAME);
    /* RTLD_LOCAL: every FMU keeps its own copy of pythonfmu's fmi2 symbols. */
    handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (handle == NULL) {
        host_log(functions, instance, fmi2Error, "fmi2Instantiate: cannot load %s: %s",
                 path, dlerror());
        return 0;
    }
#define RESOLVE(name)                                                              \
    *(void **)(&inner.name) = dlsym(handle, "fmi2" #name);                         \
    if (inner.name == NULL) {                                                      \
        host_log(functions, instance, fmi2Error,                                   \
                 "fmi2Instantiate: %s does not export fmi2" #name, path);          \
        return 0;                                                                  \
    }
    INNER_FUNCTIONS(RESOLVE)
#undef RESOLVE
    /* Optional (other pythonfmu versions may not have it); see
       release_inner_py_state().  Registered once per load of the shim. */
    *(void **)(&inner_finalize_py_state) = dlsym(handle, "finalizePythonInterpreter");
    if (inner_finalize_py_state != NULL && atexit(release_inner_py_state) != 0)
        inner_finalize_py_state = NULL; /* could not register: nothing to do */
    inner_loaded = 1;
    return 1;
}

/* ------------------------------------------------------------------------ */
/* FMI 2.0 functions: common                                                 */
/* ------------------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void free_categories(Shim *s)
{
    size_t i;
    for (i = 0; i < s->n_categories; i++)
        free(s->categories[i]);
    free(s->categories);
    s->categories = NULL;
    s->n_categories = 0;
}

static void free_shim(Shim *s)
{
    free_categories(s);
    free(s->name);
    free(s);
}

/* The length of the valid UTF-8 sequence at `p` (RFC 3629: no overlong
   form, no surrogate, nothing above U+10FFFF), 0 if there is none. */
static size_t utf8_sequence(const unsigned char *p)
{
    size_t n, i;
    unsigned long code;
    if (p[0] < 0x80)
        return 1;
    if (p[0] >= 0xC2 && p[0] <= 0xDF)
        n = 2, code = p[0] & 0x1Fu;
    else if (p[0] >= 0xE0 && p[0] <= 0xEF)
        n = 3, code = p[0] & 0x0Fu;
    else if (p[0] >= 0xF0 && p[0] <= 0xF4)
        n = 4, code = p[0] & 0x07u;
    else
        return 0;
    for (i = 1; i < n; i++) {
        if ((p[i] & 0xC0) != 0x80) /* also the terminating NUL */
            return 0;
        code = code << 6 | (p[i] & 0x3Fu);
    }
    if ((n == 3 && code < 0x800) || (n == 4 && (code < 0x10000 || code > 0x10FFFF))
        || (code >= 0xD800 && code <= 0xDFFF))
        return 0;
    return n;
}

/* `text` as valid UTF-8, each byte that is not part of a valid sequence
   written as \xNN (to be freed; NULL when out of memory).  pythonfmu 0.7.0
   makes Python strings of the instance name with PyUnicode_FromString and
   crashes on the NULL it gives for bytes that are not UTF-8. */
static char *escaped_utf8(const char *text)
{
    const unsigned char *p = (const unsigned char *)text;
    char *copy = malloc(4 * strlen(text) + 1), *out = copy;
    while (copy != NULL && *p != '\0') {
        size_t n = utf8_sequence(p);
        if (n == 0) {
            out += sprintf(out, "\\x%02x", (unsigned)*p++);
        } else {
            memcpy(out, p, n);
            out += n;
            p += n;
        }
    }
    if (copy != NULL)
        *out = '\0';
    return copy;
}

static int valid_utf8(const char *text)
{
    const unsigned char *p = (const unsigned char *)text;
    size_t n;
    while (*p != '\0') {
        if ((n = utf8_sequence(p)) == 0)
            return 0;
        p += n;
    }
    return 1;
}

/* The resource URI pythonfmu gets for a resources folder whose path is not
   UTF-8 (which pythonfmu 0.7.0 cannot make a Python string of): the folder
   opened once (O_PATH) and named /proc/self/fd/<n>, an ASCII path to the
   same folder.  The descriptor stays open for the process, as Python may
   import from the folder whenever it likes.  Returns 0 if it cannot be
   opened. */
static int resources_by_descriptor(const char *resources, char *uri, size_t size)
{
    static char opened[PATH_MAX];
    static int descriptor = -1;
    int ok;
    pthread_mutex_lock(&load_lock);
    if (descriptor < 0 || strcmp(opened, resources) != 0) {
        int fd = open(resources, O_PATH | O_DIRECTORY | O_CLOEXEC);
        if (fd >= 0) { /* an earlier one stays open: its modules may be imported later */
            descriptor = fd;
            snprintf(opened, sizeof opened, "%s", resources);
        }
    }
    ok = descriptor >= 0 && strcmp(opened, resources) == 0;
    if (ok)
        snprintf(uri, size, "file:///proc/self/fd/%d", descriptor);
    pthread_mutex_unlock(&load_lock);
    return ok;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    char dir[PATH_MAX], resources[PATH_MAX], resource_uri[PATH_MAX + 8];
    char *python_name;
    int ready;
    Shim *s, identity = {0};

    /* FMI 2.0 requires both (pythonfmu would abort the process building a
       std::string from NULL). */
    if (instanceName == NULL) {
        host_log(functions, "", fmi2Error, "fmi2Instantiate: instanceName is NULL; refused");
        return NULL;
    }
    if (fmuGUID == NULL) {
        host_log(functions, instanceName, fmi2Error, "fmi2Instantiate: fmuGUID is NULL; "
                 "refused");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        host_log(functions, instanceName, fmi2Error, "fmi2Instantiate: fmuType %d is neither "
                 "fmi2ModelExchange nor fmi2CoSimulation; refused", (int)fmuType);
        return NULL;
    }
    if (!own_directory(dir, sizeof dir)) {
        host_log(functions, instanceName, fmi2Error,
                 "fmi2Instantiate: cannot determine the location of the FMU binary");
        return NULL;
    }
    /* No (usable) resource URI: fall back to the standard FMU layout
       <fmu>/binaries/linux64/ -> <fmu>/resources. */
    if (!uri_to_path(fmuResourceLocation, resources, sizeof resources)
        && snprintf(resources, sizeof resources, "%s/../../resources", dir)
               >= (int)sizeof resources) {
        host_log(functions, instanceName, fmi2Error, "fmi2Instantiate: path too long");
        return NULL;
    }
    if (!check_identity(functions, instanceName, fmuGUID, dir, resources, &identity))
        return NULL;

    pthread_mutex_lock(&load_lock);
    ready = inner_loaded || (ensure_python(functions, instanceName, resources)
                             && load_inner(functions, instanceName, dir));
    if (ready && !python_resolved) {
        resolve_python();
        python_resolved = 1;
        pthread_atfork(NULL, NULL, unlock_load_lock_in_child);
    }
    pthread_mutex_unlock(&load_lock);
    if (!ready)
        return NULL;

    s = calloc(1, sizeof *s);
    if (s == NULL || (s->name = strdup(instanceName)) == NULL) {
        free(s);
        host_log(functions, instanceName, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    if (functions != NULL) {
        s->host_logger = functions->logger;
        s->host_env = functions->componentEnvironment;
    }
    s->host_logging_on = loggingOn;
    s->state = ST_INSTANTIATED;
    s->max_nvr = identity.max_nvr;
    s->counted_variables = identity.counted_variables;
    s->answers_booleans = identity.answers_booleans;
    s->answers_strings = identity.answers_strings;
    /* the module pythonfmu imports; unreadable: every call is forwarded */
    read_first_line(resources, "slavemodule.txt", s->entry, sizeof s->entry);
    {
        /* The struct has const members: build it, then copy it in place. */
        fmi2CallbackFunctions callbacks = {
            inner_logger, calloc, free, NULL, (fmi2ComponentEnvironment)s
        };
        memcpy(&s->inner_callbacks, &callbacks, sizeof callbacks);
    }

    /* pythonfmu only strips "file://" and decodes "%20" itself; hand it the
       already decoded path so that other escapes and spellings work too. */
    snprintf(resource_uri, sizeof resource_uri, "file://%s", resources);
    if (!valid_utf8(resources)
        && !resources_by_descriptor(resources, resource_uri, sizeof resource_uri)) {
        host_log(functions, instanceName, fmi2Error, "fmi2Instantiate: cannot open the resources "
                 "'%s'; refused", resources);
        free_shim(s);
        return NULL;
    }
    s->call_status = fmi2OK;
    forget_new_slave(s);
    /* loggingOn = true: pythonfmu drops every message, even fatal ones, when
       logging is off; the shim filters for the host itself.  Always
       fmi2CoSimulation, the only type pythonfmu knows (see "Model Exchange"
       in the top comment).  The name Python gets is valid UTF-8; the shim's
       messages keep the host's bytes. */
    python_name = escaped_utf8(instanceName);
    s->instantiating = 1;
    s->inner = python_name == NULL ? NULL
             : inner.Instantiate(python_name, fmi2CoSimulation, fmuGUID, resource_uri,
                                 &s->inner_callbacks, visible, fmi2True);
    s->instantiating = 0;
    free(python_name);
    if (s->inner == NULL && s->held[0] != '\0') {
        char identifier[256], *line;
        for (line = s->held; (line = strchr(line, '\n')) != NULL;)
            *line = ' '; /* one line */
        own_identifier(identifier, sizeof identifier);
        host_log(functions, instanceName, fmi2Error, "fmi2Instantiate: %s '%s': out of memory "
                 "creating the instance (pythonfmu: %s)", identifier, instanceName, s->held);
    } else if (s->held[0] != '\0' && host_wants(s, s->held_status, s->held_category)) {
        emit(s->host_logger, s->host_env, s->name, s->held_status, s->held_category, s->held);
    }
    if (s->inner == NULL) {
        /* pythonfmu has logged the Python error (through inner_logger). */
        forget_new_slave(s);
        free_shim(s);
        return NULL;
    }
    take_new_slave(s, "fmi2Instantiate");
    if (fmuType == fmi2ModelExchange) {
        s->model_exchange = 1;
        if (!begin_model_exchange(s, "fmi2Instantiate")) {
            release_slave(s);
            s->call_status = fmi2OK;
            inner.FreeInstance(s->inner);
            free_shim(s);
            return NULL;
        }
    }
    return s;
}

static void release_all_states(Shim *s);

void fmi2FreeInstance(fmi2Component c)
{
    Shim *s = (Shim *)c;
    if (s == NULL)
        return;
    release_all_states(s);
    release_slave(s);
    if (s->inner_fatal) {
        /* pythonfmu 0.7.0's handle_py_exception() already released the
           instance's Python objects (cleanPyObject) without clearing the
           pointers; its fmi2FreeInstance would release them a second time and
           crash the process.  So the inner instance is deliberately leaked. */
        shim_log(s, fmi2OK, "fmi2FreeInstance: inner pythonfmu instance not freed after "
                 "fmi2Fatal (it cannot be freed safely); leaking it");
    } else {
        s->call_status = fmi2OK;
        inner.FreeInstance(s->inner);
    }
    free_shim(s);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    size_t i;
    GUARD("fmi2SetDebugLogging", MASK_ANY_BUT_FATAL);
    if (nCategories > 0)
        REQUIRE("fmi2SetDebugLogging", categories);

    free_categories(s);
    s->host_logging_on = loggingOn;
    if (nCategories > 0) {
        s->categories = calloc(nCategories, sizeof *s->categories);
        if (s->categories == NULL)
            return fmi2Error;
        for (i = 0; i < nCategories; i++) {
            s->categories[i] = strdup(categories[i] ? categories[i] : "");
            if (s->categories[i] == NULL) {
                s->n_categories = i;
                return fmi2Error;
            }
        }
        s->n_categories = nCategories;
    }
    /* Passed through, but with logging on and no category filter: pythonfmu
       would otherwise also drop error and fatal messages (their categories
       are logStatusError etc., and exception messages have none), and the
       shim could no longer derive the status from them. */
    return FORWARD(SetDebugLogging(s->inner, fmi2True, 0, NULL), KEEP_STATE, KEEP_STATE);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    fmi2Status status;
    GUARD("fmi2SetupExperiment", ST_INSTANTIATED);
    /* Refused without a change of state (see "Time" in the top comment). */
    if (!isfinite(startTime)) {
        shim_log(s, fmi2Error, "fmi2SetupExperiment: startTime = %g is not a finite number; "
                 "call ignored", startTime);
        return fmi2Error;
    }
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime)) {
        shim_log(s, fmi2Error, "fmi2SetupExperiment: stopTime = %.17g s %s startTime = %.17g s; "
                 "call ignored", stopTime, isfinite(stopTime) ? "is before" : "is not a finite "
                 "number, with", startTime);
        return fmi2Error;
    }
    if (toleranceDefined && !(isfinite(tolerance) && tolerance >= 0.0)) {
        shim_log(s, fmi2Error, "fmi2SetupExperiment: tolerance = %g is not a finite number "
                 ">= 0; call ignored", tolerance);
        return fmi2Error;
    }
    status = FORWARD(SetupExperiment(s->inner, toleranceDefined, tolerance, startTime,
                                     stopTimeDefined, stopTime), KEEP_STATE, KEEP_STATE);
    if (status <= fmi2Warning)
        s->last_successful_time = startTime;
    return status;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    GUARD("fmi2EnterInitializationMode", ST_INSTANTIATED);
    return FORWARD(EnterInitializationMode(s->inner), ST_INITIALIZATION, KEEP_STATE);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    GUARD("fmi2ExitInitializationMode", ST_INITIALIZATION);
    return FORWARD(ExitInitializationMode(s->inner),
                   s->model_exchange ? ST_EVENT_MODE : ST_STEP_COMPLETE, KEEP_STATE);
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    GUARD("fmi2Terminate", MASK_TERMINATE);
    return FORWARD(Terminate(s->inner), ST_TERMINATED, KEEP_STATE);
}

fmi2Status fmi2Reset(fmi2Component c)
{
    /* pythonfmu re-creates the Python slave object (start values again). */
    fmi2Status status;
    GUARD("fmi2Reset", MASK_SETTABLE);
    forget_new_slave(s);
    status = FORWARD(Reset(s->inner), ST_INSTANTIATED, KEEP_STATE);
    take_new_slave(s, "fmi2Reset");
    s->last_successful_time = 0.0; /* the start time until fmi2SetupExperiment */
    /* The new slave is told again; without one that takes it the instance
       can do nothing more (error, or fatal if the slave raised). */
    if (s->model_exchange && status <= fmi2Warning && !begin_model_exchange(s, "fmi2Reset"))
        status = finish_call(s, fmi2Error, KEEP_STATE, KEEP_STATE);
    return status;
}

/* fmi2Get/Set{Real,Integer,Boolean,String}: identical apart from the types.
   The Real and Integer ones call an instance's slave directly when it has
   one (see the top comment): `direct` is that call. */
#define VALUE_ACCESS_CHECKS(Name, allowed)                                          \
        GUARD("fmi2" #Name, allowed);                                               \
        if (nvr > 0) {                                                              \
            REQUIRE_COUNT("fmi2" #Name, nvr);                                       \
            REQUIRE("fmi2" #Name, vr);                                              \
            REQUIRE("fmi2" #Name, value);                                           \
        }

#define DEFINE_DIRECT_VALUE_ACCESS(Name, ValueType, allowed, direct)                \
    fmi2Status fmi2##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                          ValueType value[])                                        \
    {                                                                               \
        VALUE_ACCESS_CHECKS(Name, allowed)                                          \
        if (!s->direct_calls)                                                       \
            return FORWARD(Name(s->inner, vr, nvr, value), KEEP_STATE, KEEP_STATE); \
        s->call_status = fmi2OK;                                                    \
        direct;                                                                     \
        return finish_call(s, fmi2OK, KEEP_STATE, KEEP_STATE);                      \
    }

DEFINE_DIRECT_VALUE_ACCESS(GetReal,    fmi2Real,          MASK_GET, get_reals(s, vr, nvr, value))
DEFINE_DIRECT_VALUE_ACCESS(GetInteger, fmi2Integer,       MASK_GET, get_integers(s, vr, nvr, value))
DEFINE_DIRECT_VALUE_ACCESS(SetReal,    const fmi2Real,    MASK_SET_REAL, set_reals(s, vr, nvr, value))
DEFINE_DIRECT_VALUE_ACCESS(SetInteger, const fmi2Integer, MASK_SET,
                           direct_set(s, "fmi2SetInteger", py.set_integer, vr, nvr, NULL, value))

/* A Boolean or String access (nvr > 0) of an FMU without variables of that
   type (see "Arguments" in the top comment): every reference names no such
   variable.  Refused with the references named, without a change of state,
   as pythonfmu would raise (fmi2Fatal). */
static fmi2Status no_variable_of_type(const Shim *s, const char *fn, const char *type,
                                      const fmi2ValueReference vr[], size_t nvr)
{
    char refs[128];
    size_t i, used = 0;
    for (i = 0; i < nvr && i < 8; i++)
        used += (size_t)snprintf(refs + used, sizeof refs - used, "%s%u", i ? ", " : "",
                                 (unsigned)vr[i]);
    if (i < nvr)
        snprintf(refs + used, sizeof refs - used, ", ... (%zu in all)", nvr);
    shim_log(s, fmi2Error, "%s: value reference%s %s: this FMU has no %s variables; "
             "call ignored", fn, nvr > 1 ? "s" : "", refs, type);
    return fmi2Error;
}

/* The Boolean and String ones: answered here when the FMU has no variable of
   the type (`answers`), forwarded otherwise. */
#define DEFINE_OPTIONAL_VALUE_ACCESS(Name, ValueType, allowed, answers, type)        \
    fmi2Status fmi2##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                          ValueType value[])                                        \
    {                                                                               \
        VALUE_ACCESS_CHECKS(Name, allowed)                                          \
        if (!s->answers)                                                            \
            return FORWARD(Name(s->inner, vr, nvr, value), KEEP_STATE, KEEP_STATE); \
        if (nvr == 0)                                                               \
            return fmi2OK;                                                          \
        return no_variable_of_type(s, "fmi2" #Name, type, vr, nvr);                 \
    }

DEFINE_OPTIONAL_VALUE_ACCESS(GetBoolean, fmi2Boolean,       MASK_GET, answers_booleans, "Boolean")
DEFINE_OPTIONAL_VALUE_ACCESS(GetString,  fmi2String,        MASK_GET, answers_strings, "String")
DEFINE_OPTIONAL_VALUE_ACCESS(SetBoolean, const fmi2Boolean, MASK_SET, answers_booleans, "Boolean")
DEFINE_OPTIONAL_VALUE_ACCESS(SetString,  const fmi2String,  MASK_SET, answers_strings, "String")

/* ------------------------------------------------------------------------ */
/* FMU state                                                                 */
/* ------------------------------------------------------------------------ */

/* Whether `pointer` is a state this instance handed out and the host has not
   freed (see "FMU states" in the top comment); nothing is read through it. */
static int issued_state(const Shim *s, const void *pointer)
{
    const ShimFMUstate *w;
    for (w = s->states; w != NULL; w = w->next)
        if ((const void *)w == pointer)
            return 1;
    return 0;
}

static void register_state(Shim *s, ShimFMUstate *w)
{
    w->next = s->states;
    s->states = w;
}

static void unregister_state(Shim *s, const ShimFMUstate *w)
{
    ShimFMUstate **at;
    for (at = &s->states; *at != NULL; at = &(*at)->next)
        if (*at == w) {
            *at = w->next;
            return;
        }
}

/* A pointer where a state was expected that is none of this instance's:
   refused like a NULL argument, without a change of state. */
static fmi2Status not_a_state(const Shim *s, const char *fn, const char *what,
                              const void *pointer)
{
    shim_log(s, fmi2Error, "%s: %s = %p is not an FMU state of this instance (one that "
             "fmi2GetFMUstate or fmi2DeSerializeFMUstate gave and fmi2FreeFMUstate has not "
             "freed); call ignored", fn, what, pointer);
    return fmi2Error;
}

#define REQUIRE_STATE(fn, pointer)                              \
    do {                                                        \
        if (!issued_state(s, (pointer)))                        \
            return not_a_state(s, fn, #pointer, (pointer));     \
    } while (0)

/* The functions that take the address of the host's state variable
   (fmi2FMUstate *) refuse a state given in its place, as fmusim 0.0.39 passes
   one to fmi2FreeFMUstate: reading or writing through it would take the
   state's own first word for the host's variable. */
#define REQUIRE_STATE_ADDRESS(fn, address)                                               \
    do {                                                                                 \
        if (issued_state(s, (address))) {                                                \
            shim_log(s, fmi2Error, "%s: FMUstate = %p is an FMU state itself, where the " \
                     "address of the variable holding it was expected (fmi2FMUstate *: "  \
                     "&state); call ignored", fn, (const void *)(address));               \
            return fmi2Error;                                                            \
        }                                                                                \
    } while (0)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    ShimFMUstate *w;
    fmi2Status status;
    GUARD("fmi2GetFMUstate", MASK_SETTABLE);
    REQUIRE("fmi2GetFMUstate", FMUstate);
    REQUIRE_STATE_ADDRESS("fmi2GetFMUstate", FMUstate);
    if (*FMUstate != NULL) /* FMI 2.0: a state to update in place */
        REQUIRE_STATE("fmi2GetFMUstate", *FMUstate);

    w = (ShimFMUstate *)*FMUstate;
    if (w != NULL) {
        /* Update an existing state in place: pythonfmu would overwrite (and
           leak) the old Python object, so release it first. */
        if (w->inner != NULL) {
            status = FORWARD(FreeFMUstate(s->inner, &w->inner), KEEP_STATE, KEEP_STATE);
            if (status > fmi2Warning)
                return status;
        }
    } else if ((w = calloc(1, sizeof *w)) == NULL) {
        return fmi2Error;
    }
    w->inner = NULL;
    w->state = s->state;
    w->time = s->last_successful_time;
    status = FORWARD(GetFMUstate(s->inner, &w->inner), KEEP_STATE, KEEP_STATE);
    if (status > fmi2Warning && *FMUstate == NULL) {
        free(w);
        return status;
    }
    if (*FMUstate == NULL)
        register_state(s, w);
    *FMUstate = w;
    return status;
}

/* A state taken in a state of the other interface (stepComplete in a Model
   Exchange instance, eventMode in a Co-Simulation one) is refused with a
   message, like a corrupt one: it would put the state machine where this
   instance can never be. */
static int foreign_state(const Shim *s, const char *fn, ShimState st)
{
    if (!(st & (s->model_exchange ? CS_STATES : ME_STATES)))
        return 0;
    shim_log(s, fmi2Error, "%s: the FMU state was taken in state '%s' of a %s instance; this "
             "instance was instantiated for %s; refused", fn, state_name(st),
             s->model_exchange ? "Co-Simulation" : "Model Exchange",
             s->model_exchange ? "Model Exchange" : "Co-Simulation");
    return 1;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    ShimFMUstate *w = (ShimFMUstate *)FMUstate;
    fmi2Status status;
    GUARD("fmi2SetFMUstate", MASK_SETTABLE);
    REQUIRE("fmi2SetFMUstate", FMUstate);
    REQUIRE_STATE("fmi2SetFMUstate", FMUstate);
    REQUIRE("fmi2SetFMUstate", w->inner); /* pythonfmu would dereference it */
    if (foreign_state(s, "fmi2SetFMUstate", w->state))
        return fmi2Error;
    status = FORWARD(SetFMUstate(s->inner, w->inner), w->state, KEEP_STATE);
    if (status <= fmi2Warning)
        s->last_successful_time = w->time;
    return status;
}

/* Releases an issued wrapper and pythonfmu's state inside it.  (A static
   helper, not a call of the exported fmi2FreeFMUstate, which another FMU's
   library loaded RTLD_GLOBAL could interpose.) */
static fmi2Status release_state(Shim *s, ShimFMUstate *w)
{
    fmi2Status status = fmi2OK;
    unregister_state(s, w);
    if (w->inner != NULL)
        status = FORWARD(FreeFMUstate(s->inner, &w->inner), KEEP_STATE, KEEP_STATE);
    free(w);
    return status;
}

/* fmi2FreeInstance: the states the host has not freed.  pythonfmu's are
   released only while its instance is usable (see fmi2FreeInstance). */
static void release_all_states(Shim *s)
{
    while (s->states != NULL) {
        ShimFMUstate *w = s->states;
        if (s->inner_fatal) {
            s->states = w->next;
            free(w);
        } else {
            release_state(s, w);
        }
    }
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    fmi2Status status;
    GUARD("fmi2FreeFMUstate", MASK_SETTABLE);
    if (FMUstate == NULL)
        return fmi2OK; /* nothing to free (the standard allows NULL) */
    REQUIRE_STATE_ADDRESS("fmi2FreeFMUstate", FMUstate);
    if (*FMUstate == NULL)
        return fmi2OK;
    REQUIRE_STATE("fmi2FreeFMUstate", *FMUstate);
    status = release_state(s, (ShimFMUstate *)*FMUstate);
    *FMUstate = NULL;
    return status;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    ShimFMUstate *w = (ShimFMUstate *)FMUstate;
    fmi2Status status;
    GUARD("fmi2SerializedFMUstateSize", MASK_SETTABLE);
    REQUIRE("fmi2SerializedFMUstateSize", FMUstate);
    REQUIRE_STATE("fmi2SerializedFMUstateSize", FMUstate);
    REQUIRE("fmi2SerializedFMUstateSize", size);
    REQUIRE("fmi2SerializedFMUstateSize", w->inner); /* a failed in-place update */
    status = FORWARD(SerializedFMUstateSize(s->inner, w->inner, size), KEEP_STATE, KEEP_STATE);
    if (status <= fmi2Warning)
        *size += SERIAL_HEADER_SIZE;
    return status;
}

/* CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320, as zlib's crc32) of
   `size` bytes, continuing from `crc` (0 to start). */
static uint32_t crc_table[256];
static pthread_once_t crc_table_once = PTHREAD_ONCE_INIT;

static void make_crc_table(void)
{
    uint32_t n, k, c;
    for (n = 0; n < 256; n++) {
        for (c = n, k = 0; k < 8; k++)
            c = c & 1 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        crc_table[n] = c;
    }
}

static uint32_t crc32_of(const unsigned char *data, size_t size)
{
    uint32_t crc = 0xFFFFFFFFu;
    size_t i;
    pthread_once(&crc_table_once, make_crc_table);
    for (i = 0; i < size; i++)
        crc = crc_table[(crc ^ data[i]) & 0xFF] ^ (crc >> 8);
    return crc ^ 0xFFFFFFFFu;
}

static void put_le32(fmi2Byte *at, uint32_t value)
{
    int i;
    for (i = 0; i < 4; i++)
        at[i] = (fmi2Byte)((value >> (8 * i)) & 0xFF);
}

static uint32_t get_le32(const fmi2Byte *at)
{
    const unsigned char *u = (const unsigned char *)at;
    return (uint32_t)u[0] | (uint32_t)u[1] << 8 | (uint32_t)u[2] << 16 | (uint32_t)u[3] << 24;
}

/* Serialized form: "FKS4", the CRC-32 of all that follows it, the shim state,
   the length of pythonfmu's bytes, the time, then those bytes.  The host's buffer must
   have exactly the size fmi2SerializedFMUstateSize gives (FMI 2.0: "size:
   the size of serializedState as provided by fmi2SerializedFMUstateSize"),
   and fmi2DeSerializeFMUstate must get that size again: any other is
   refused before anything is written or read, and a state changed anywhere
   is refused by the checksum. */
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    ShimFMUstate *w = (ShimFMUstate *)FMUstate;
    fmi2Status status;
    size_t payload = 0;
    uint64_t bits;
    GUARD("fmi2SerializeFMUstate", MASK_SETTABLE);
    REQUIRE("fmi2SerializeFMUstate", FMUstate);
    REQUIRE_STATE("fmi2SerializeFMUstate", FMUstate);
    REQUIRE("fmi2SerializeFMUstate", serializedState);
    REQUIRE("fmi2SerializeFMUstate", w->inner);
    status = FORWARD(SerializedFMUstateSize(s->inner, w->inner, &payload), KEEP_STATE,
                     KEEP_STATE);
    if (status > fmi2Warning)
        return status;
    if (size != payload + SERIAL_HEADER_SIZE) {
        shim_log(s, fmi2Error, "fmi2SerializeFMUstate: a buffer of %zu bytes, but this state "
                 "serializes into exactly %zu (fmi2SerializedFMUstateSize); nothing written",
                 size, payload + SERIAL_HEADER_SIZE);
        return fmi2Error;
    }
    memcpy(serializedState, SERIAL_MAGIC, 4);
    put_le32(serializedState + 8, (uint32_t)w->state);
    put_le32(serializedState + SERIAL_LENGTH_AT, (uint32_t)((uint64_t)payload & 0xFFFFFFFFu));
    put_le32(serializedState + SERIAL_LENGTH_AT + 4, (uint32_t)((uint64_t)payload >> 32));
    memcpy(&bits, &w->time, sizeof bits);
    put_le32(serializedState + SERIAL_TIME_AT, (uint32_t)(bits & 0xFFFFFFFFu));
    put_le32(serializedState + SERIAL_TIME_AT + 4, (uint32_t)(bits >> 32));
    status = FORWARD(SerializeFMUstate(s->inner, w->inner, serializedState + SERIAL_HEADER_SIZE,
                                       payload), KEEP_STATE, KEEP_STATE);
    if (status <= fmi2Warning)
        put_le32(serializedState + 4,
                 crc32_of((const unsigned char *)serializedState + SERIAL_CHECKED_FROM,
                          size - SERIAL_CHECKED_FROM));
    return status;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    ShimFMUstate *w;
    uint32_t st, stored, computed;
    uint64_t payload, bits;
    fmi2Real time;
    fmi2Status status;
    GUARD("fmi2DeSerializeFMUstate", MASK_SETTABLE);
    REQUIRE("fmi2DeSerializeFMUstate", serializedState);
    REQUIRE("fmi2DeSerializeFMUstate", FMUstate);
    REQUIRE_STATE_ADDRESS("fmi2DeSerializeFMUstate", FMUstate);
    if (size < SERIAL_HEADER_SIZE || memcmp(serializedState, SERIAL_MAGIC, 4) != 0) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: not a state serialized by this FMU "
                 "(no \"%s\" header)", SERIAL_MAGIC);
        return fmi2Error;
    }
    payload = (uint64_t)get_le32(serializedState + SERIAL_LENGTH_AT)
              | (uint64_t)get_le32(serializedState + SERIAL_LENGTH_AT + 4) << 32;
    if (payload != (uint64_t)(size - SERIAL_HEADER_SIZE)) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: %zu bytes given, but the state "
                 "serialized has %llu (fmi2SerializedFMUstateSize): it is cut, padded or "
                 "corrupt; refused", size, (unsigned long long)payload + SERIAL_HEADER_SIZE);
        return fmi2Error;
    }
    stored = get_le32(serializedState + 4);
    computed = crc32_of((const unsigned char *)serializedState + SERIAL_CHECKED_FROM,
                        size - SERIAL_CHECKED_FROM);
    if (stored != computed) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: checksum mismatch (CRC-32 0x%08x "
                 "stored, 0x%08x of the %zu bytes given): the state is corrupt; refused",
                 (unsigned)stored, (unsigned)computed, size);
        return fmi2Error;
    }
    st = get_le32(serializedState + 8);
    bits = (uint64_t)get_le32(serializedState + SERIAL_TIME_AT)
           | (uint64_t)get_le32(serializedState + SERIAL_TIME_AT + 4) << 32;
    memcpy(&time, &bits, sizeof time);
    if ((st & MASK_SETTABLE) == 0 || (st & (st - 1)) != 0 || !isfinite(time)) {
        shim_log(s, fmi2Error, "fmi2DeSerializeFMUstate: corrupt state header");
        return fmi2Error;
    }
    if (foreign_state(s, "fmi2DeSerializeFMUstate", (ShimState)st))
        return fmi2Error;
    w = calloc(1, sizeof *w);
    if (w == NULL)
        return fmi2Error;
    w->state = (ShimState)st;
    w->time = time;
    status = FORWARD(DeSerializeFMUstate(s->inner, serializedState + SERIAL_HEADER_SIZE,
                                         size - SERIAL_HEADER_SIZE, &w->inner),
                     KEEP_STATE, KEEP_STATE);
    if (status > fmi2Warning) {
        free(w);
        return status;
    }
    if (issued_state(s, *FMUstate)) /* replaces a state the host passed in */
        release_state(s, (ShimFMUstate *)*FMUstate);
    register_state(s, w);
    *FMUstate = w;
    return status;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
                                        const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    fmi2Status status;
    GUARD("fmi2GetDirectionalDerivative", MASK_GET);
    if (nUnknown > 0) {
        REQUIRE_COUNT("fmi2GetDirectionalDerivative", nUnknown);
        REQUIRE("fmi2GetDirectionalDerivative", vUnknown_ref);
        REQUIRE("fmi2GetDirectionalDerivative", dvUnknown);
    }
    if (nKnown > 0) {
        REQUIRE_COUNT("fmi2GetDirectionalDerivative", nKnown);
        REQUIRE("fmi2GetDirectionalDerivative", vKnown_ref);
        REQUIRE("fmi2GetDirectionalDerivative", dvKnown);
    }
    if (s->slave == NULL)
        return FORWARD(GetDirectionalDerivative(s->inner, vUnknown_ref, nUnknown, vKnown_ref,
                                                nKnown, dvKnown, dvUnknown),
                       KEEP_STATE, KEEP_STATE);
    /* A refusal (fmi2Error) changes nothing, so keeps the state (see "Direct
       calls" in the top comment); only an exception escaping the slave is
       fatal. */
    s->call_status = fmi2OK;
    status = direct_derivative(s, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown);
    if (s->call_status > status)
        status = s->call_status;
    return status == fmi2Fatal ? finish_call(s, status, KEEP_STATE, KEEP_STATE) : status;
}

/* ------------------------------------------------------------------------ */
/* FMI 2.0 functions: Co-Simulation                                          */
/* ------------------------------------------------------------------------ */

/* The arguments of fmi2SetRealInputDerivatives / fmi2GetRealOutputDerivatives. */
#define DERIVATIVE_CHECKS(fn)               \
    if (nvr > 0) {                          \
        REQUIRE_COUNT(fn, nvr);             \
        REQUIRE(fn, vr);                    \
        REQUIRE(fn, order);                 \
        REQUIRE(fn, value);                 \
    }

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    GUARD("fmi2SetRealInputDerivatives", MASK_INPUT_DERIVS);
    DERIVATIVE_CHECKS("fmi2SetRealInputDerivatives");
    return FORWARD(SetRealInputDerivatives(s->inner, vr, nvr, order, value),
                   KEEP_STATE, KEEP_STATE);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    GUARD("fmi2GetRealOutputDerivatives", MASK_OUTPUT_DERIVS);
    DERIVATIVE_CHECKS("fmi2GetRealOutputDerivatives");
    return FORWARD(GetRealOutputDerivatives(s->inner, vr, nvr, order, value),
                   KEEP_STATE, KEEP_STATE);
}

/* How far a communication point may lie from the instance's time (see "Time"
   in the top comment): TIME_TOLERANCE times max(1 s, |time|). */
#define TIME_TOLERANCE 1e-9

/* |x| (NaN stays NaN), without libm, which the shim does not link. */
static fmi2Real magnitude(fmi2Real x)
{
    return x < 0.0 ? -x : x;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    const fmi2Real t = currentCommunicationPoint, h = communicationStepSize;
    fmi2Real own, tolerance;
    fmi2Status status;
    GUARD("fmi2DoStep", MASK_DO_STEP);
    /* A point that is not the instance's time (NaN fails the comparison) and
       a step ending beyond the doubles are refused without a change of
       state; the slave refuses a step size that is not finite and > 0. */
    own = s->last_successful_time;
    tolerance = TIME_TOLERANCE * (magnitude(own) > 1.0 ? magnitude(own) : 1.0);
    if (!(magnitude(t - own) <= tolerance)) {
        shim_log(s, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %.17g s is not this "
                 "instance's time %.17g s (the end of its last step, or the start time) within "
                 "%.3g s; call ignored", t, own, tolerance);
        return fmi2Error;
    }
    if (isfinite(h) && h > 0.0 && !isfinite(t + h)) {
        shim_log(s, fmi2Error, "fmi2DoStep: the step from t = %.17g s with h = %.17g s ends at "
                 "%g s, not a finite time; call ignored", t, h, t + h);
        return fmi2Error;
    }
    /* Python do_step returning False gives fmi2Discard (-> stepFailed); with
       an error logged during the step it becomes fmi2Error (-> error). */
    if (s->direct_calls) {
        s->call_status = fmi2OK;
        status = finish_call(s, direct_step(s, t, h), ST_STEP_COMPLETE, ST_STEP_FAILED);
    } else {
        status = FORWARD(DoStep(s->inner, t, h, noSetFMUStatePriorToCurrentPoint),
                         ST_STEP_COMPLETE, ST_STEP_FAILED);
    }
    if (status <= fmi2Warning)
        s->last_successful_time = t + h;
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    /* Only allowed in stepInProgress, which a synchronous slave never has. */
    GUARD("fmi2CancelStep", MASK_CANCEL_STEP);
    return FORWARD(CancelStep(s->inner), KEEP_STATE, KEEP_STATE);
}

/* A status the FMU cannot give: fmi2Discard (FMI 2.0 section 4.2.3: a status
   that is not available gives fmi2Discard), with a message and without a
   change of state.  pythonfmu 0.7.0 answers only fmi2LastSuccessfulTime; for
   anything else it logs "not supported" and returns fmi2Error (and the shim
   would move the instance to the error state). */
static fmi2Status status_unavailable(const Shim *s, const char *fn, fmi2StatusKind kind)
{
    static const char *const names[] = {"fmi2DoStepStatus", "fmi2PendingStatus",
                                        "fmi2LastSuccessfulTime", "fmi2Terminated"};
    if ((unsigned)kind < sizeof names / sizeof names[0])
        shim_log(s, fmi2Discard, "%s: status %s is not available from this FMU", fn,
                 names[kind]);
    else
        shim_log(s, fmi2Discard, "%s: %d is not an fmi2StatusKind", fn, (int)kind);
    return fmi2Discard;
}

/* fmi2Get{,Integer,Boolean,String}Status: identical apart from types, and
   never available (the slave is synchronous: no fmi2Pending, no asynchronous
   step to ask about, and no way to say it wants to terminate). */
#define DEFINE_STATUS_INQUIRY(Name, ValueType)                                     \
    fmi2Status fmi2##Name(fmi2Component c, const fmi2StatusKind kind, ValueType *value) \
    {                                                                              \
        GUARD("fmi2" #Name, MASK_GET_STATUS);                                      \
        REQUIRE("fmi2" #Name, value);                                              \
        return status_unavailable(s, "fmi2" #Name, kind);                          \
    }

DEFINE_STATUS_INQUIRY(GetStatus,        fmi2Status)
DEFINE_STATUS_INQUIRY(GetIntegerStatus, fmi2Integer)
DEFINE_STATUS_INQUIRY(GetBooleanStatus, fmi2Boolean)
DEFINE_STATUS_INQUIRY(GetStringStatus,  fmi2String)

/* fmi2LastSuccessfulTime is the instance's time, which the shim keeps (see
   "Time" in the top comment), direct steps or not.  The other kinds are not
   available. */
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value)
{
    GUARD("fmi2GetRealStatus", MASK_GET_STATUS);
    REQUIRE("fmi2GetRealStatus", value);
    if (kind != fmi2LastSuccessfulTime)
        return status_unavailable(s, "fmi2GetRealStatus", kind);
    *value = s->last_successful_time;
    return fmi2OK;
}

/* ------------------------------------------------------------------------ */
/* FMI 2.0 functions: Model Exchange                                         */
/* ------------------------------------------------------------------------ */

/* A count argument that is not the slave's (see "Model Exchange" in the top
   comment), refused like a NULL argument: nothing is called, nothing
   changes. */
static fmi2Status wrong_count(const Shim *s, const char *fn, const char *name, size_t n,
                              size_t expected, const char *what)
{
    shim_log(s, fmi2Error, "%s: %s = %zu, but this FMU has %zu %s; call ignored", fn, name, n,
             expected, what);
    return fmi2Error;
}

static fmi2Status no_slave(const Shim *s, const char *fn)
{
    shim_log(s, fmi2Error, "%s: this instance has no fmu_kit slave (fmi2Reset could not make "
             "one); call ignored", fn);
    return fmi2Error;
}

/* After GUARD: a slave to call; and, for an array of `n` values, `n` equal
   to the slave's count `expected` and the array not NULL (unless n = 0). */
#define NEED_SLAVE(fn)                                                  \
    do {                                                                \
        if (s->slave == NULL)                                           \
            return no_slave(s, fn);                                     \
    } while (0)

#define ME_CHECKS(fn, n, expected, what, array)                         \
    do {                                                                \
        NEED_SLAVE(fn);                                                 \
        if ((n) != (expected))                                          \
            return wrong_count(s, fn, #n, (n), (expected), (what));     \
        if ((n) > 0)                                                    \
            REQUIRE(fn, array);                                         \
    } while (0)

/* Runs the call: fmi2Fatal -> fatal; a refusal (fmi2Discard, fmi2Error)
   has changed nothing, so keeps the state (as a refused argument does);
   otherwise the state becomes `on_ok` (KEEP_STATE: unchanged). */
static fmi2Status me_call(Shim *s, const MeCall *call, unsigned on_ok)
{
    fmi2Status status;
    s->call_status = fmi2OK;
    status = direct_me(s, call);
    if (status == fmi2Fatal)
        s->state = ST_FATAL;
    else if (status <= fmi2Warning && on_ok != KEEP_STATE)
        s->state = (ShimState)on_ok;
    return status;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    MeCall call = {"fmi2SetTime", NULL, GIVEN_TIME, 0.0, NULL, RETURNS_NOTHING, 0, NULL, NULL,
                   NULL, 0, NULL};
    GUARD("fmi2SetTime", MASK_SET_TIME);
    NEED_SLAVE("fmi2SetTime");
    call.method = py.me_set_time;
    call.time = time;
    return me_call(s, &call, KEEP_STATE);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    MeCall call = {"fmi2SetContinuousStates", NULL, GIVEN_STATES, 0.0, NULL, RETURNS_NOTHING, 0,
                   NULL, NULL, NULL, 0, NULL};
    GUARD("fmi2SetContinuousStates", MASK_CONTINUOUS);
    ME_CHECKS("fmi2SetContinuousStates", nx, s->nx, "continuous states", x);
    call.method = py.me_set_continuous_states;
    call.x = x;
    call.n = nx;
    return me_call(s, &call, KEEP_STATE);
}

/* The four "get a vector of reals" functions share one signature: `allowed`,
   the slave's method, the names of the array and count arguments, the Shim
   member the count must equal, what one value is, and what the whole count
   is. */
#define DEFINE_MODEL_EXCHANGE_VECTOR(Name, allowed, py_name, array, n_arg, member, one, whole) \
    fmi2Status fmi2##Name(fmi2Component c, fmi2Real array[], size_t n_arg)         \
    {                                                                              \
        MeCall call = {"fmi2" #Name, NULL, GIVEN_NOTHING, 0.0, NULL, RETURNS_REALS, \
                       0, NULL, one, NULL, 0, NULL};                               \
        GUARD("fmi2" #Name, allowed);                                              \
        ME_CHECKS("fmi2" #Name, n_arg, s->member, whole, array);                   \
        call.method = py.py_name;                                                  \
        call.n = n_arg;                                                            \
        call.reals = array;                                                        \
        return me_call(s, &call, KEEP_STATE);                                      \
    }

DEFINE_MODEL_EXCHANGE_VECTOR(GetDerivatives, MASK_DERIVATIVES, me_get_derivatives, derivatives,
                             nx, nx, "derivative", "continuous states")
DEFINE_MODEL_EXCHANGE_VECTOR(GetEventIndicators, MASK_GET_STATES, me_get_event_indicators,
                             eventIndicators, ni, nz, "event indicator", "event indicators")
DEFINE_MODEL_EXCHANGE_VECTOR(GetContinuousStates, MASK_GET_STATES, me_get_continuous_states, x,
                             nx, nx, "continuous state", "continuous states")
DEFINE_MODEL_EXCHANGE_VECTOR(GetNominalsOfContinuousStates, MASK_NOMINALS, me_get_nominals,
                             x_nominal, nx, nx, "nominal", "continuous states")

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    MeCall call = {"fmi2EnterEventMode", NULL, GIVEN_NOTHING, 0.0, NULL, RETURNS_NOTHING, 0,
                   NULL, NULL, NULL, 0, NULL};
    GUARD("fmi2EnterEventMode", MASK_ENTER_EVENT);
    NEED_SLAVE("fmi2EnterEventMode");
    call.method = py.me_enter_event_mode;
    return me_call(s, &call, ST_EVENT_MODE);
}

/* eventInfo is filled only when the slave's whole answer is good. */
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    fmi2Boolean flags[5];
    fmi2Real next_time = 0.0;
    fmi2Status status;
    MeCall call = {"fmi2NewDiscreteStates", NULL, GIVEN_NOTHING, 0.0, NULL, RETURNS_FLAGS, 0,
                   NULL, NULL, NULL, 5, NULL};
    GUARD("fmi2NewDiscreteStates", MASK_EVENT_MODE);
    NEED_SLAVE("fmi2NewDiscreteStates");
    REQUIRE("fmi2NewDiscreteStates", eventInfo);
    call.method = py.me_new_discrete_states;
    call.flags = flags;
    call.next_time = &next_time;
    status = me_call(s, &call, KEEP_STATE);
    if (status <= fmi2Warning) {
        eventInfo->newDiscreteStatesNeeded = flags[0];
        eventInfo->terminateSimulation = flags[1];
        eventInfo->nominalsOfContinuousStatesChanged = flags[2];
        eventInfo->valuesOfContinuousStatesChanged = flags[3];
        eventInfo->nextEventTimeDefined = flags[4];
        eventInfo->nextEventTime = next_time;
    }
    return status;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    MeCall call = {"fmi2EnterContinuousTimeMode", NULL, GIVEN_NOTHING, 0.0, NULL,
                   RETURNS_NOTHING, 0, NULL, NULL, NULL, 0, NULL};
    GUARD("fmi2EnterContinuousTimeMode", MASK_EVENT_MODE);
    NEED_SLAVE("fmi2EnterContinuousTimeMode");
    call.method = py.me_enter_continuous_time_mode;
    return me_call(s, &call, ST_CONTINUOUS_TIME);
}

/* noSetFMUStatePriorToCurrentPoint is not used: the slave keeps no history. */
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    fmi2Boolean flags[2];
    fmi2Status status;
    MeCall call = {"fmi2CompletedIntegratorStep", NULL, GIVEN_NOTHING, 0.0, NULL,
                   RETURNS_FLAGS, 0, NULL, NULL, NULL, 2, NULL};
    (void)noSetFMUStatePriorToCurrentPoint;
    GUARD("fmi2CompletedIntegratorStep", MASK_CONTINUOUS);
    NEED_SLAVE("fmi2CompletedIntegratorStep");
    REQUIRE("fmi2CompletedIntegratorStep", enterEventMode);
    REQUIRE("fmi2CompletedIntegratorStep", terminateSimulation);
    call.method = py.me_completed_integrator_step;
    call.flags = flags;
    status = me_call(s, &call, KEEP_STATE);
    if (status <= fmi2Warning) {
        *enterEventMode = flags[0];
        *terminateSimulation = flags[1];
    }
    return status;
}
