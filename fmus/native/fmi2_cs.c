/*
 * sbcontrol native FMI 2.0 co-simulation binary for pythonfmu-authored slaves.
 *
 * pythonfmu (0.7.0) stays the authoring layer: the FMU's resources/ folder holds
 * the generated slave module (named in resources/slavemodule.txt), the class
 * written in it as "class <Name>(Fmi2Slave):", its variables and the
 * modelDescription.xml.  This file replaces pythonfmu's stock C++ binary in
 * binaries/linux64/<modelIdentifier>.so and drives the same Python methods:
 *
 *   cls(instance_name=, resources=, visible=)      fmi2Instantiate, fmi2Reset
 *   setup_experiment(start, stop|None, tol|None)   fmi2SetupExperiment
 *   enter_/exit_initialization_mode()              fmi2Enter/ExitInitializationMode
 *   do_step(t, h)                                  fmi2DoStep
 *   terminate()                                    fmi2Terminate
 *   get_/set_ real|integer|boolean|string(vrs[, values])   fmi2Get/Set*
 *   _get_fmu_state() / _set_fmu_state(state)       fmi2Get/SetFMUstate
 *   _fmu_state_to_bytes(state) / _fmu_state_from_bytes(b)  (de)serialization
 *   _get_log_queue()  list of LogMsg(status, category, msg), drained after each call
 *
 * Results of Python methods.  None, True -> fmi2OK.  An int 0..4 (not bool) is
 * the fmi2Status to return.  do_step: False (or any false value) -> fmi2Discard.
 * Any other int -> fmi2Error.  A Python exception -> fmi2Error, the traceback is
 * logged (category logStatusError), no Python object of the instance is released.
 *
 * Fast array protocol (no Python list per value).  If the slave has
 *     fmi2_get_real_into(vrs, values)     fmi2_set_real_from(vrs, values)
 *     fmi2_get_integer_into(vrs, values)  fmi2_set_integer_from(vrs, values)
 * they are called instead of get_real/set_real/...: vrs is a read-only
 * memoryview (format 'B') over the host's nvr fmi2ValueReference (uint32,
 * native byte order), values a memoryview over the host's nvr fmi2Real
 * (float64) resp. fmi2Integer (int32) array, writable for *_into, read-only for
 * *_from.  Reinterpret them, e.g. numpy.frombuffer(vrs, numpy.uint32).  The views
 * are released after the call: the method must not keep them or arrays over
 * them (a view still exported at release is reported as fmi2Error).  Value
 * references, types and the permission to set are checked here (from
 * modelDescription.xml) before Python is called.
 *
 * Input / output derivatives.  fmi2SetRealInputDerivatives (Real inputs) and
 * fmi2GetRealOutputDerivatives (Real outputs), orders >= 1, call
 *     fmi2_set_real_input_derivatives(vrs, orders, values)
 *     fmi2_get_real_output_derivatives(vrs, orders, values)
 * with views as above (orders over the host's fmi2Integer array); a slave without
 * them gets fmi2Error with a log message (declare canInterpolateInputs /
 * maxOutputDerivativeOrder only when it has them).
 *
 * Python runtime.  If the process already provides the Python C API (a Python
 * host such as fmpy, or libpython loaded RTLD_GLOBAL) that interpreter is used.
 * Otherwise an interpreter is found at the first instantiation: the executable
 * $SBCONTROL_PYTHON, else the one that built the FMU (SBC_PYTHON) if it still
 * exists, else python3 on PATH.  It is run once (sbc_native.c PROBE) for its
 * libpython, home and site directories and checked for the slave's packages at
 * the build's versions (SBC_REQUIRES: same major, at least the minor); its
 * libpython is dlopen'ed RTLD_GLOBAL and initialized with that home (unless
 * PYTHONHOME is set) and site directories.  Nothing found, or packages missing:
 * fmi2Instantiate returns NULL with one message naming what is missing and the
 * pip command.  ($SBCONTROL_LIBPYTHON, if set, is dlopen'ed directly with the
 * build's home and site directories.)  So a native host needs no LD_PRELOAD and
 * no environment, and the FMU runs on another machine with a Python that has the
 * packages.  The interpreter is never finalized (no
 * atexit handler, no destructor, no static object with a destructor): process
 * exit tears nothing down.  Every call into Python holds the GIL
 * (PyGILState_Ensure/Release), so any host thread may call.  The Python C API
 * is used only through functions resolved with dlsym (no Python.h, no macro
 * touching object layouts), so the binary does not depend on the CPython
 * minor version at the ABI level.
 *
 * State machine (FMI 2.0 section 4.2.4).  Phases instantiated, initialization
 * mode, stepComplete, stepFailed (after fmi2Discard), terminated, error, fatal.
 * A call not allowed in the current phase returns fmi2Error with a log message;
 * every fmi2Error puts the instance into the error phase (only getters, status
 * queries, FMU-state functions, fmi2Reset and fmi2FreeInstance are then
 * accepted; fmi2SetFMUstate or fmi2Reset make it usable again); fmi2Fatal is
 * final.  Deliberate leniency: after fmi2Discard (stepFailed, nothing
 * committed) inputs may be set and fmi2DoStep retried from
 * fmi2LastSuccessfulTime.  fmi2DoStep requires h > 0 and
 * currentCommunicationPoint = the FMU's time (start time plus the accepted
 * steps, or the time of a restored FMU state; tolerance 1e-9 max(1, |t|)): a
 * master that moves on to the next communication point after an fmi2Discard
 * (fmpy and fmusim do when fmi2Terminated is false) gets fmi2Error, because the
 * FMU did not advance.
 * Settable: causality input or parameter (variability fixed or tunable) before
 * fmi2ExitInitializationMode, afterwards inputs and tunable parameters only.
 * Getters from initialization mode on.  fmi2Terminated is true after
 * fmi2Terminate, and while the slave cannot continue: the same step (t, h) was
 * discarded twice in a row (fmpy retries a discarded step for ever while
 * fmi2Terminated is false); one fmi2Discard alone never sets it, a successful
 * step, fmi2SetFMUstate or fmi2Reset clears it.
 * fmi2GetStatus(fmi2DoStepStatus) is the last doStep's status.
 *
 * Logging.  Messages with status >= fmi2Warning always reach the logger;
 * fmi2OK messages only with loggingOn and their category enabled.  The message
 * is passed as the printf format with every '%' escaped as "%%" (a "%%" already
 * escaped by the slave is kept as one '%').
 *
 * The variable table, GUID and log categories come from the copy of the
 * modelDescription.xml that install_into_fmu puts into
 * resources/sbcontrol_native/ (hosts such as fmpy unzip only resources/ and
 * binaries/), else from the modelDescription.xml next to resources/.
 *
 * FMU states are C objects (magic, owning FMU's GUID hash, time, phase, the
 * Python state).  Serialized layout (native byte order), 72-byte header:
 *   0 "SBCFMU2\0"  8 u32 version=2  12 u32 header size=72  16 u64 FNV-1a(GUID)
 *   24 f64 time  32 f64 last successful time  40 u32 phase  44 u32 terminated
 *   48 u32 last doStep status  52 u32 0 (checked)  56 u64 payload size
 *   64 u64 FNV-1a(bytes 0..63, payload)
 *   72 payload = _fmu_state_to_bytes(state)
 * Truncated, foreign or corrupted bytes are rejected with fmi2Error before
 * Python sees the payload.
 *
 * fmuResourceLocation is decoded as an RFC 8089 file URI (file:///p, file:/p,
 * file://localhost/p, percent escapes; '+' is literal); failures return NULL
 * with a logged message.
 *
 * What this binary shares with the FMI 3 one (Python loading, helpers, logging,
 * slave construction, URI decoding, state-byte header): sbc_native.h / .c.
 *
 * Build: cc -O2 -fPIC -shared -fvisibility=hidden -Wall -Wextra -I<dir> -o X.so fmi2_cs.c
 * sbc_native.c -ldl -lpthread, <dir> holding sbc_helpers_text.h (fmus.native.helper_header:
 * fmus/native/helpers.py as a C string)
 * (fmus/native/__init__.py: compile_binary / install_into_fmu).
 */
#define _GNU_SOURCE
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sbc_native.h"

/* ------------------------------------------------------------ FMI 2.0 types */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
#define fmi2True 1
#define fmi2False 0
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;


#define EXPORT SBC_EXPORT
#define SBC_VERSION "sbcontrol-fmi2-native 2"

EXPORT const char sbcontrol_fmi2_native_version[] = SBC_VERSION;

/* interned method names; process lifetime */
enum {
    N_SETUP, N_ENTER, N_EXIT, N_DOSTEP, N_TERMINATE, N_GETSTATE, N_SETSTATE, N_TOBYTES,
    N_FROMBYTES, N_GET0, N_SET0 = N_GET0 + 4, N_FGET0 = N_SET0 + 4, N_FSET0 = N_FGET0 + 2,
    N_DSET = N_FSET0 + 2, N_DGET, N_COUNT
};
static const char *const method_names[N_COUNT] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
    "terminate", "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes",
    "_fmu_state_from_bytes",
    "get_real", "get_integer", "get_boolean", "get_string",
    "set_real", "set_integer", "set_boolean", "set_string",
    "fmi2_get_real_into", "fmi2_get_integer_into", "fmi2_set_real_from", "fmi2_set_integer_from",
    "fmi2_set_real_input_derivatives", "fmi2_get_real_output_derivatives"};
static PyObject *names[N_COUNT];

/* ----------------------------------------------------------------- instance */
enum { PH_INSTANTIATED = 1, PH_INIT = 2, PH_STEP_COMPLETE = 4, PH_STEP_FAILED = 8,
       PH_TERMINATED = 16, PH_ERROR = SBC_PH_ERROR, PH_FATAL = SBC_PH_FATAL };
#define PH_ANY_BUT_FATAL (PH_INSTANTIATED | PH_INIT | PH_STEP_COMPLETE | PH_STEP_FAILED | \
                          PH_TERMINATED | PH_ERROR)
#define PH_GETTABLE (PH_INIT | PH_STEP_COMPLETE | PH_STEP_FAILED | PH_TERMINATED | PH_ERROR)
#define PH_SETTABLE (PH_INSTANTIATED | PH_INIT | PH_STEP_COMPLETE | PH_STEP_FAILED)

enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING, T_COUNT };
/* the XML elements of the T_* codes (helpers.describe2 maps Enumeration to Integer) */
static const char *const type_names[T_COUNT] = {"Real", "Integer", "Boolean", "String"};
enum { C_PARAMETER, C_CALCULATED, C_INPUT, C_OUTPUT, C_LOCAL, C_INDEPENDENT };
enum { V_CONSTANT, V_FIXED, V_TUNABLE, V_DISCRETE, V_CONTINUOUS };
static const char *const causality_names[] = {"parameter", "calculatedParameter", "input",
                                              "output", "local", "independent"};

typedef struct {
    unsigned char defined, causality, variability;
    char *name;
} VarInfo;


#define INSTANCE_MAGIC 0x53424349u /* "SBCI" */
/* fast-protocol methods, in the order of method_names from N_FGET0: fast[F_x] says the
 * slave has the method names[FAST_NAME(F_x)] */
enum { F_GET_REAL, F_GET_INTEGER, F_SET_REAL, F_SET_INTEGER, F_SET_DERIVATIVES,
       F_GET_DERIVATIVES, F_COUNT };
#define FAST_NAME(f) (N_FGET0 + (f))
typedef char fast_order_matches_names[N_COUNT - N_FGET0 == F_COUNT ? 1 : -1];
/* the fast getter / setter of a type, or -1 */
static int fast_accessor(int type, int setting) {
    if (type == T_REAL) return setting ? F_SET_REAL : F_GET_REAL;
    if (type == T_INTEGER) return setting ? F_SET_INTEGER : F_GET_INTEGER;
    return -1;
}

typedef struct {
    uint32_t magic;
    SbcSlave s;                   /* name, resources, logging, Python objects */
    int fast[F_COUNT]; /* the slave has the fast-protocol method (F_*) */
    int phase, terminated;
    SbcClock k;                   /* time, last successful time, discarded steps */
    VarInfo *vars[T_COUNT];
    size_t nvars[T_COUNT];
} Instance;



#define logf_(I, ...) sbc_log(&(I)->s, __VA_ARGS__)
#define finish(I, fn, res, kind) ((fmi2Status)sbc_finish(&(I)->s, fn, res, kind))
#define call0(I, fn, name) ((fmi2Status)sbc_call0(&(I)->s, fn, names[name]))
#define drain_log(I) sbc_drain_log(&(I)->s)
#define R_PLAIN SBC_R_PLAIN
#define R_DOSTEP SBC_R_DOSTEP
#define R_VALUE SBC_R_VALUE

/* host logger: the message is passed as the printf format, '%' escaped */
static void emit2(const SbcSlave *s, int status, const char *category, const char *msg) {
    char *safe = sbc_escape_percent(msg);
    ((fmi2CallbackLogger)s->logger)(s->env, s->name ? s->name : "", (fmi2Status)status, category,
                                    safe ? safe : "(no memory)");
    free(safe);
}

/* names of the states PH_* by bit */
static const char *const phase_names[] = {"state instantiated", "initialization mode",
                                          "state stepComplete", "state stepFailed",
                                          "state terminated"};
#define phase_name(ph) sbc_phase_name(phase_names, 5, ph)
#define settle(I, st) ((fmi2Status)sbc_settle(&(I)->phase, (int)(st)))
#define as_instance(c) ((Instance *)sbc_instance(c, INSTANCE_MAGIC))

/* what the shared layer needs to know of this binary (sbc_native.h SbcBinary) */
static void state_fields(const void *inst, uint32_t f[3]);
static void restore_fields(void *inst, const SbcState *S);
static const char *fields_problem(const void *inst, const uint32_t f[3]);
static const char *machine(const void *inst) {
    (void)inst;
    return "co-simulation";
}
#define STATE_TAG "SBCFMU2" /* with its NUL: 8 bytes */
static const SbcBinary BINARY = {
    .magic = INSTANCE_MAGIC, .slave_at = offsetof(Instance, s),
    .phase_at = offsetof(Instance, phase), .clock_at = offsetof(Instance, k),
    .phase_names = phase_names, .n_phases = sizeof phase_names / sizeof *phase_names,
    .machine = machine, .names = names, .get_state = N_GETSTATE, .set_state = N_SETSTATE,
    .to_bytes = N_TOBYTES, .from_bytes = N_FROMBYTES, .any_phase = PH_ANY_BUT_FATAL,
    .state_tag = STATE_TAG, .state_fields = state_fields, .restore_fields = restore_fields,
    .fields_problem = fields_problem};

/* the start of every instance function: the instance, or NULL and *st to return */
static Instance *begin(fmi2Component c, const char *fn, int mask, fmi2Status *st) {
    int status;
    Instance *I = sbc_begin(&BINARY, c, fn, mask, &status);
    *st = (fmi2Status)status;
    return I;
}

/* ------------------------------------------------------ instance lifecycle */
static void free_vars(Instance *I) {
    int t;
    size_t i;
    for (t = 0; t < T_COUNT; t++) {
        for (i = 0; i < I->nvars[t]; i++) free(I->vars[t][i].name);
        free(I->vars[t]);
        I->vars[t] = NULL;
        I->nvars[t] = 0;
    }
}

/* describe2() = (guid, rows, categories, has CoSimulation); GIL held; 0 or -1 */
static int take_description(void *inst, PyObject *desc, const char *guid, char *err, size_t n) {
    Instance *I = inst;
    PyObject *g = py.PySequence_GetItem(desc, 0), *rows = py.PySequence_GetItem(desc, 1);
    PyObject *cats = py.PySequence_GetItem(desc, 2), *cs = py.PySequence_GetItem(desc, 3);
    SbcRow *r = NULL;
    long nrows = -1, i;
    int rc = -1, t;
    size_t maxvr[T_COUNT] = {0, 0, 0, 0};
    if (!g || !cs || !rows || !cats) goto done;
    if (sbc_take_identity(&I->s, g, cats, guid, "fmuGUID", err, n) != 0) goto done;
    if (py.PyObject_IsTrue(cs) != 1) {
        snprintf(err, n, "the modelDescription declares no CoSimulation interface");
        goto done;
    }
    if ((nrows = sbc_rows(rows, &r)) < 0) goto done;
    for (i = 0; i < nrows; i++) { /* pass 1: sizes */
        if (r[i].type < 0 || r[i].type >= T_COUNT) {
            snprintf(err, n, "unsupported type %ld in modelDescription", r[i].type);
            goto done;
        }
        if ((size_t)r[i].vr + 1 > maxvr[r[i].type]) maxvr[r[i].type] = (size_t)r[i].vr + 1;
    }
    for (t = 0; t < T_COUNT; t++) {
        if (!maxvr[t]) continue;
        if (!(I->vars[t] = calloc(maxvr[t], sizeof(VarInfo)))) goto done;
        I->nvars[t] = maxvr[t];
    }
    for (i = 0; i < nrows; i++) { /* pass 2: fill */
        VarInfo *vi = &I->vars[r[i].type][r[i].vr];
        if (!vi->defined) {
            vi->defined = 1;
            vi->causality = (unsigned char)r[i].causality;
            vi->variability = (unsigned char)r[i].variability;
            vi->name = r[i].name;
            r[i].name = NULL;
        } else if (r[i].causality == C_INPUT || r[i].causality == C_PARAMETER) {
            vi->causality = (unsigned char)r[i].causality; /* alias: settable if any is */
            vi->variability = (unsigned char)r[i].variability;
        }
    }
    rc = 0;
done:
    if (rc != 0 && err[0] == '\0') snprintf(err, n, "cannot read the modelDescription's variables");
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    sbc_free_rows(r, nrows);
    sbc_drop(g);
    sbc_drop(cs);
    sbc_drop(rows);
    sbc_drop(cats);
    return rc;
}

/* the slave object was (re)installed: fast protocol, phase, clock; GIL held */
static void adopted(void *inst) {
    Instance *I = inst;
    sbc_has_methods(I->s.obj, method_names + FAST_NAME(0), F_COUNT, I->fast);
    I->phase = PH_INSTANTIATED;
    I->terminated = I->k.gave_up = 0;
    I->k.last_step = fmi2OK;
    I->k.time = I->k.last_ok = 0.0;
}

static void free_instance_memory(Instance *I) {
    free_vars(I);
    sbc_free_memory(&I->s);
    sbc_clear_magic(&I->magic);
    free(I);
}

static const SbcStart START = {
    .fn = "fmi2Instantiate", .decode = sbc_uri_to_path, .describe = &sbc_h_describe2,
    .type_tags = type_names, .n_types = T_COUNT,
    .pattern = "^class\\s+(\\w+)\\s*\\(\\s*Fmi2Slave\\s*\\)\\s*:",
    .method_names = method_names, .n_methods = N_COUNT, .names = names,
    .take = take_description, .adopted = adopted};

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn) {
    SbcStart spec = START;
    Instance *I = calloc(1, sizeof *I);
    if (!I) return NULL;
    I->magic = INSTANCE_MAGIC;
    spec.location = fmuResourceLocation;
    spec.token = fmuGUID;
    if (fmuType != fmi2CoSimulation)
        spec.refuse = "this FMU supports fmi2CoSimulation only (fmuType is not fmi2CoSimulation)";
    if (sbc_start(&I->s, I, &spec, instanceName, functions ? (void *)functions->logger : NULL,
                  functions ? functions->componentEnvironment : NULL, emit2, 2,
                  loggingOn != fmi2False, visible != fmi2False) != 0 ||
        sbc_live_add(I, SBC_LIVE_INSTANCE) != 0) {
        if (I->s.obj) sbc_release(&I->s);
        free_instance_memory(I);
        return NULL;
    }
    return I;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *I = c;
    if (!sbc_live_remove(c, SBC_LIVE_INSTANCE)) return; /* NULL, freed or not ours: ignored */
    sbc_release(&I->s);
    free_instance_memory(I);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                      const fmi2String categories[]) {
    fmi2Status st_;
    Instance *I = begin(c, "fmi2SetDebugLogging", PH_ANY_BUT_FATAL, &st_);
    if (!I) return st_;
    return settle(I, (fmi2Status)sbc_set_debug_logging(&I->s, "fmi2SetDebugLogging",
                                                       loggingOn != fmi2False, nCategories,
                                                       categories));
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                      fmi2Real tolerance, fmi2Real startTime,
                                      fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    PyGILState_STATE g;
    PyObject *a, *b, *t, *res = NULL;
    fmi2Status s;
    fmi2Status st_;
    Instance *I = begin(c, "fmi2SetupExperiment", PH_INSTANTIATED, &st_);
    if (!I) return st_;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        logf_(I, fmi2Error, "fmi2SetupExperiment: invalid startTime %.17g / stopTime %.17g",
              startTime, stopTime);
        return settle(I, fmi2Error);
    }
    g = py.PyGILState_Ensure();
    a = py.PyFloat_FromDouble(startTime);
    b = stopTimeDefined ? py.PyFloat_FromDouble(stopTime) : sbc_keep(py.None);
    t = toleranceDefined ? py.PyFloat_FromDouble(tolerance) : sbc_keep(py.None);
    if (a && b && t) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_SETUP], a, b, t, NULL);
    s = finish(I, "fmi2SetupExperiment", res, R_PLAIN);
    sbc_drop(a);
    sbc_drop(b);
    sbc_drop(t);
    py.PyGILState_Release(g);
    if (s <= fmi2Warning) I->k.time = I->k.last_ok = startTime;
    return settle(I, s);
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    fmi2Status s;
    fmi2Status st_;
    Instance *I = begin(c, "fmi2EnterInitializationMode", PH_INSTANTIATED, &st_);
    if (!I) return st_;
    s = call0(I, "fmi2EnterInitializationMode", N_ENTER);
    if (s <= fmi2Warning) I->phase = PH_INIT;
    return settle(I, s);
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    fmi2Status s;
    fmi2Status st_;
    Instance *I = begin(c, "fmi2ExitInitializationMode", PH_INIT, &st_);
    if (!I) return st_;
    s = call0(I, "fmi2ExitInitializationMode", N_EXIT);
    if (s <= fmi2Warning) I->phase = PH_STEP_COMPLETE;
    return settle(I, s);
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c) {
    fmi2Status s;
    Instance *J = as_instance(c);
    if (J && !sbc_python_alive() && (J->phase & (PH_STEP_COMPLETE | PH_STEP_FAILED))) {
        /* a Python host ending with live instances (libcosim destroys its execution at
         * interpreter exit): the slave's terminate() cannot run, nothing is lost */
        J->phase = PH_TERMINATED;
        J->terminated = 1;
        logf_(J, fmi2Warning, "fmi2Terminate: the Python interpreter is shutting down; "
              "terminated without calling the slave's terminate()");
        return fmi2Warning;
    }
    fmi2Status st_;
    Instance *I = begin(c, "fmi2Terminate", PH_STEP_COMPLETE | PH_STEP_FAILED, &st_);
    if (!I) return st_;
    s = call0(I, "fmi2Terminate", N_TERMINATE);
    if (s <= fmi2Warning) {
        I->phase = PH_TERMINATED;
        I->terminated = 1;
    }
    return settle(I, s);
}

EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    fmi2Status st_;
    Instance *I = begin(c, "fmi2Reset", PH_ANY_BUT_FATAL, &st_);
    if (!I) return st_;
    return settle(I, (fmi2Status)sbc_reset(&I->s, "fmi2Reset", adopted, I));
}

/* ------------------------------------------------------------ get and set */
static fmi2Status check_refs(Instance *I, const char *fn, int type, const fmi2ValueReference vr[],
                             size_t nvr, const void *values, int setting) {
    size_t i;
    if (nvr == 0) return fmi2OK;
    if (!vr || !values) {
        logf_(I, fmi2Error, "%s: vr or value is NULL with nvr = %zu", fn, nvr);
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const VarInfo *v = vr[i] < I->nvars[type] ? &I->vars[type][vr[i]] : NULL;
        if (!v || !v->defined) {
            logf_(I, fmi2Error, "%s: %u is not the value reference of a %s variable", fn, vr[i],
                  type_names[type]);
            return fmi2Error;
        }
        if (setting) {
            int ok;
            if (v->variability == V_CONSTANT) ok = 0;
            else if (I->phase & (PH_INSTANTIATED | PH_INIT))
                ok = v->causality == C_INPUT || v->causality == C_PARAMETER;
            else
                ok = v->causality == C_INPUT ||
                     (v->causality == C_PARAMETER && v->variability == V_TUNABLE);
            if (!ok) {
                logf_(I, fmi2Error, "%s: variable '%s' (causality %s%s) cannot be set in "
                      "%s", fn, v->name ? v->name : "?", causality_names[v->causality],
                      v->variability == V_FIXED ? ", variability fixed" :
                      v->variability == V_CONSTANT ? ", constant" : "", phase_name(I->phase));
                return fmi2Error;
            }
        }
    }
    return fmi2OK;
}

/* fast protocol call: method(vrs_view, values_view); GIL held */
static fmi2Status fast_call(Instance *I, const char *fn, int name, const fmi2ValueReference vr[],
                            size_t nvr, void *values, size_t width, int writable) {
    return (fmi2Status)sbc_fast_call(&I->s, fn, names[name], vr, nvr * sizeof *vr, values,
                                     nvr * width, writable);
}

/* ------------------------------------------- shared buffers (sbc_native.h SbcShared)
 * The per-step Real get / set and the input / output derivatives without a call into
 * Python when the slave would only copy: reads with nothing to evaluate, sets of finite
 * inputs, derivatives of the slave's derivative group in its orders.  Everything else
 * (a non-finite value, a parameter, a rejected request) goes to the slave, which says
 * why.  The references are checked (check_refs) before. */
static const SbcShared *shared_reals(const Instance *I) {
    const SbcShared *sh = &I->s.sh;
    return sh->keep && sh->n >= I->nvars[T_REAL] ? sh : NULL;
}

/* a read of outputs while the inputs changed: the slave evaluates first (Discard: the
 * evaluation failed, logged, the outputs are NaN) */
static fmi2Status refresh_for(Instance *I, const SbcShared *sh, const char *fn,
                              const fmi2ValueReference vr[], size_t nvr) {
    size_t i;
    if (!sh->flags[SBC_SH_HOOK] || !sh->flags[SBC_SH_DIRTY]) return fmi2OK;
    for (i = 0; i < nvr; i++)
        if (I->vars[T_REAL][vr[i]].causality == C_OUTPUT)
            return (fmi2Status)sbc_refresh(&I->s, fn);
    return fmi2OK;
}

static fmi2Status direct_get(Instance *I, const SbcShared *sh, const char *fn,
                             const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    size_t i;
    fmi2Status s = refresh_for(I, sh, fn, vr, nvr);
    if (s >= fmi2Error) return settle(I, s);
    for (i = 0; i < nvr; i++) value[i] = sh->values[vr[i]];
    return fmi2OK;   /* as the slave's getter: a failed evaluation reads NaN */
}

/* 1 if done (finite inputs only), 0: the slave's turn */
static int direct_set(const Instance *I, const SbcShared *sh, const fmi2ValueReference vr[],
                      size_t nvr, const fmi2Real value[]) {
    size_t i;
    for (i = 0; i < nvr; i++)
        if (I->vars[T_REAL][vr[i]].causality != C_INPUT || !isfinite(value[i])) return 0;
    for (i = 0; i < nvr; i++) sh->values[vr[i]] = value[i];
    sh->flags[SBC_SH_DIRTY] = 1;
    return 1;
}

static fmi2Status get_values(fmi2Component c, const char *fn, int type,
                             const fmi2ValueReference vr[], size_t nvr, void *value) {
    PyGILState_STATE g;
    PyObject *vrs, *res = NULL;
    fmi2Status s;
    size_t i;
    int f;
    fmi2Status st_;
    Instance *I = begin(c, fn, PH_GETTABLE, &st_);
    if (!I) return st_;
    if ((s = check_refs(I, fn, type, vr, nvr, value, 0)) != fmi2OK) return settle(I, s);
    if (nvr == 0) return fmi2OK;
    if (type == T_REAL && shared_reals(I))
        return direct_get(I, shared_reals(I), fn, vr, nvr, (fmi2Real *)value);
    g = py.PyGILState_Ensure();
    if ((f = fast_accessor(type, 0)) >= 0 && I->fast[f]) { /* T_REAL, T_INTEGER */
        s = fast_call(I, fn, FAST_NAME(f), vr, nvr, value,
                      type == T_REAL ? sizeof(fmi2Real) : sizeof(fmi2Integer), 1);
        py.PyGILState_Release(g);
        return settle(I, s);
    }
    vrs = sbc_uint_list(vr, nvr);
    if (vrs) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_GET0 + type], vrs, NULL);
    sbc_drop(vrs);
    if (res) {
        Py_ssize_t n = py.PySequence_Size(res);
        if (n != (Py_ssize_t)nvr) {
            if (n < 0) py.PyErr_Clear();
            sbc_drop(res);
            drain_log(I);
            logf_(I, fmi2Error, "%s: the slave returned %zd values for %zu references", fn,
                  (ssize_t)n, nvr);
            py.PyGILState_Release(g);
            return settle(I, fmi2Error);
        }
        if (type == T_STRING && !sbc_string_slots(&I->s, nvr)) {
            sbc_drop(res);
            py.PyGILState_Release(g);
            logf_(I, fmi2Error, "%s: out of memory", fn);
            return settle(I, fmi2Error);
        }
        for (i = 0; i < nvr; i++) {
            PyObject *x = py.PySequence_GetItem(res, (Py_ssize_t)i);
            if (!x) break;
            if (type == T_REAL) {
                ((fmi2Real *)value)[i] = py.PyFloat_AsDouble(x);
            } else if (type == T_INTEGER) {
                PyObject *ix = py.PyNumber_Index(x);
                long long v = 0;
                if (ix && sbc_int_in(ix, INT32_MIN, INT32_MAX, "fmi2Integer", &v) == 0)
                    ((fmi2Integer *)value)[i] = (fmi2Integer)v;
                sbc_drop(ix);
            } else if (type == T_BOOLEAN) {
                int t = py.PyObject_IsTrue(x);
                ((fmi2Boolean *)value)[i] = t > 0 ? fmi2True : fmi2False;
            } else {
                if (py.PyUnicode_AsUTF8AndSize(x, NULL)) /* a str (else the error path) */
                    ((fmi2String *)value)[i] = I->s.strs[i] = sbc_utf8_copy(x);
            }
            sbc_drop(x);
            if (py.PyErr_Occurred()) break;
        }
        if (py.PyErr_Occurred()) {
            sbc_clear(&res); /* -> exception path in finish */
        }
    }
    s = finish(I, fn, res, R_VALUE);
    py.PyGILState_Release(g);
    return settle(I, s);
}

static fmi2Status set_values(fmi2Component c, const char *fn, int type,
                             const fmi2ValueReference vr[], size_t nvr, const void *value) {
    PyGILState_STATE g;
    PyObject *vrs, *vals = NULL, *res = NULL;
    fmi2Status s;
    size_t i;
    int f;
    fmi2Status st_;
    Instance *I = begin(c, fn, PH_SETTABLE, &st_);
    if (!I) return st_;
    if ((s = check_refs(I, fn, type, vr, nvr, value, 1)) != fmi2OK) return settle(I, s);
    if (nvr == 0) return fmi2OK;
    if (type == T_STRING)
        for (i = 0; i < nvr; i++)
            if (!((const fmi2String *)value)[i]) {
                logf_(I, fmi2Error, "%s: value[%zu] is NULL", fn, i);
                return settle(I, fmi2Error);
            }
    if (type == T_REAL && shared_reals(I) &&
        direct_set(I, shared_reals(I), vr, nvr, (const fmi2Real *)value))
        return fmi2OK;
    g = py.PyGILState_Ensure();
    if ((f = fast_accessor(type, 1)) >= 0 && I->fast[f]) {
        s = fast_call(I, fn, FAST_NAME(f), vr, nvr, (void *)value,
                      type == T_REAL ? sizeof(fmi2Real) : sizeof(fmi2Integer), 0);
        py.PyGILState_Release(g);
        return settle(I, s);
    }
    vrs = sbc_uint_list(vr, nvr);
    if (vrs) vals = py.PyList_New((Py_ssize_t)nvr);
    for (i = 0; vals && i < nvr; i++) {
        PyObject *x;
        if (type == T_REAL) x = py.PyFloat_FromDouble(((const fmi2Real *)value)[i]);
        else if (type == T_INTEGER) x = py.PyLong_FromLong(((const fmi2Integer *)value)[i]);
        else if (type == T_BOOLEAN) {
            x = ((const fmi2Boolean *)value)[i] ? py.True : py.False;
            sbc_keep(x);
        } else x = py.PyUnicode_FromString(((const fmi2String *)value)[i]);
        if (!x || py.PyList_SetItem(vals, (Py_ssize_t)i, x) != 0) {
            sbc_clear(&vals);
        }
    }
    if (vrs && vals) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_SET0 + type], vrs, vals, NULL);
    sbc_drop(vrs);
    sbc_drop(vals);
    s = finish(I, fn, res, R_PLAIN);
    py.PyGILState_Release(g);
    return settle(I, s);
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                              fmi2Real value[]) {
    return get_values(c, "fmi2GetReal", T_REAL, vr, nvr, value);
}
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Integer value[]) {
    return get_values(c, "fmi2GetInteger", T_INTEGER, vr, nvr, value);
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 fmi2Boolean value[]) {
    return get_values(c, "fmi2GetBoolean", T_BOOLEAN, vr, nvr, value);
}
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                fmi2String value[]) {
    return get_values(c, "fmi2GetString", T_STRING, vr, nvr, (void *)value);
}
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                              const fmi2Real value[]) {
    return set_values(c, "fmi2SetReal", T_REAL, vr, nvr, value);
}
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Integer value[]) {
    return set_values(c, "fmi2SetInteger", T_INTEGER, vr, nvr, value);
}
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Boolean value[]) {
    return set_values(c, "fmi2SetBoolean", T_BOOLEAN, vr, nvr, value);
}
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                const fmi2String value[]) {
    return set_values(c, "fmi2SetString", T_STRING, vr, nvr, value);
}

/* -------------------------------------------------------------- FMU state */
/* SbcState fields: phase, terminated, last doStep status */
static void state_fields(const void *inst, uint32_t f[3]) {
    const Instance *I = inst;
    f[0] = (uint32_t)I->phase;
    f[1] = (uint32_t)I->terminated;
    f[2] = (uint32_t)I->k.last_step;
}

static void restore_fields(void *inst, const SbcState *S) {
    Instance *I = inst;
    I->phase = (int)S->f[0];
    I->terminated = (int)S->f[1];
    I->k.last_step = (int)S->f[2];
    I->k.gave_up = 0;
}

static const char *fields_problem(const void *inst, const uint32_t f[3]) {
    (void)inst;
    if (!(f[0] & PH_ANY_BUT_FATAL) || (f[0] & (f[0] - 1)) || f[1] > 1 || f[2] > fmi2Fatal)
        return "invalid header fields";
    return NULL;
}

SBC_FMU_STATE_EXPORTS(fmi2Status, fmi2Component, fmi2FMUstate, fmi2Byte, &BINARY, fmi2GetFMUstate,
                      fmi2SetFMUstate, fmi2FreeFMUstate, fmi2SerializedFMUstateSize,
                      fmi2SerializeFMUstate, fmi2DeSerializeFMUstate)

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                               size_t nUnknown, const fmi2ValueReference vKnown[],
                                               size_t nKnown, const fmi2Real dvKnown[],
                                               fmi2Real dvUnknown[]) {
    fmi2Status st_;
    Instance *I = begin(c, "fmi2GetDirectionalDerivative", PH_ANY_BUT_FATAL, &st_);
    if (!I) return st_;
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    logf_(I, fmi2Error, "fmi2GetDirectionalDerivative: not provided "
                        "(providesDirectionalDerivative is false)");
    return settle(I, fmi2Error);
}

/* ------------------------------------------------------- co-simulation */
/* Input / output derivatives (FMI 2.0 CS 4.2.1): Real inputs resp. outputs only, orders
 * >= 1 (the slave checks its own maximum), forwarded to the slave's
 * fmi2_set_real_input_derivatives(vrs, orders, values) /
 * fmi2_get_real_output_derivatives(vrs, orders, values) (fast array protocol; orders is a
 * view over the host's fmi2Integer array).  A slave without them: fmi2Error. */
/* The derivatives in the shared buffers: 1 if done (*st the status), 0: the slave's turn
 * (references outside its derivative group, orders beyond its highest, a non-finite
 * value).  Set: u^(order) for the next step; get: after evaluating changed inputs (a
 * failed evaluation gives NaN and Error, as the slave). */
static int direct_derivatives(Instance *I, const char *fn, int setting,
                              const fmi2ValueReference vr[], size_t nvr,
                              const fmi2Integer order[], fmi2Real *value, fmi2Status *st) {
    const SbcShared *sh = shared_reals(I);
    size_t i;
    if (!sh || !sh->deriv) return 0;
    for (i = 0; i < nvr; i++)
        if (vr[i] < sh->dstart || vr[i] - sh->dstart >= sh->dn || order[i] > sh->dorder ||
            (setting && !isfinite(value[i])))
            return 0;
    *st = fmi2OK;
    if (setting) {
        for (i = 0; i < nvr; i++)
            sh->deriv[(size_t)(order[i] - 1) * sh->dn + (vr[i] - sh->dstart)] = value[i];
        if (sh->flags[SBC_SH_DEGREE] <= sh->dorder) { /* else a higher row stays non-zero */
            int64_t p = sh->dorder;
            for (; p > 0; p--) {               /* the highest row with a non-zero entry */
                const double *row = sh->deriv + (size_t)(p - 1) * sh->dn;
                for (i = 0; i < sh->dn && row[i] == 0.0; i++) {}
                if (i < sh->dn) break;
            }
            sh->flags[SBC_SH_DEGREE] = p;
        }
        return 1;
    }
    *st = refresh_for(I, sh, fn, vr, nvr);
    if (*st >= fmi2Error) return 1;
    if (*st == fmi2Discard) {          /* no derivatives of an invalid u */
        for (i = 0; i < nvr; i++) value[i] = NAN;
        *st = fmi2Error;
        return 1;
    }
    for (i = 0; i < nvr; i++)
        value[i] = sh->deriv[(size_t)(order[i] - 1) * sh->dn + (vr[i] - sh->dstart)];
    return 1;
}

static fmi2Status derivative_call(fmi2Component c, const char *fn, int setting,
                                  const fmi2ValueReference vr[], size_t nvr,
                                  const fmi2Integer order[], fmi2Real *value) {
    PyGILState_STATE g;
    fmi2Status s;
    size_t i;
    int want = setting ? C_INPUT : C_OUTPUT;
    int derivatives = setting ? F_SET_DERIVATIVES : F_GET_DERIVATIVES;
    fmi2Status st_;
    Instance *I = begin(c, fn, setting ? PH_SETTABLE : PH_GETTABLE, &st_);
    if (!I) return st_;
    if (!I->fast[derivatives]) {
        logf_(I, fmi2Error, "%s: not supported by this FMU (%s)", fn,
              setting ? "canInterpolateInputs is false" : "maxOutputDerivativeOrder is 0");
        return settle(I, fmi2Error);
    }
    if ((s = check_refs(I, fn, T_REAL, vr, nvr, value, 0)) != fmi2OK) return settle(I, s);
    if (nvr && !order) {
        logf_(I, fmi2Error, "%s: order is NULL with nvr = %zu", fn, nvr);
        return settle(I, fmi2Error);
    }
    for (i = 0; i < nvr; i++) {
        const VarInfo *v = &I->vars[T_REAL][vr[i]];
        if (v->causality != want || order[i] < 1) {
            logf_(I, fmi2Error, "%s: variable '%s' (value reference %u) with order %d: "
                  "derivatives of order >= 1 of Real %s only", fn, v->name ? v->name : "?",
                  vr[i], (int)order[i], setting ? "inputs" : "outputs");
            return settle(I, fmi2Error);
        }
    }
    if (nvr == 0) return fmi2OK;
    if (direct_derivatives(I, fn, setting, vr, nvr, order, value, &s)) return settle(I, s);
    g = py.PyGILState_Ensure();
    s = (fmi2Status)sbc_fast_call_orders(&I->s, fn, names[FAST_NAME(derivatives)], vr,
                                         nvr * sizeof *vr, order, nvr * sizeof *order, value,
                                         nvr * sizeof(fmi2Real), !setting);
    py.PyGILState_Release(g);
    return settle(I, s);
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                              size_t nvr, const fmi2Integer order[],
                                              const fmi2Real value[]) {
    return derivative_call(c, "fmi2SetRealInputDerivatives", 1, vr, nvr, order,
                           (fmi2Real *)value);
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                               size_t nvr, const fmi2Integer order[],
                                               fmi2Real value[]) {
    return derivative_call(c, "fmi2GetRealOutputDerivatives", 0, vr, nvr, order, value);
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                             fmi2Real communicationStepSize,
                             fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    fmi2Status s;
    int term;
    fmi2Status st_;
    Instance *I = begin(c, "fmi2DoStep", PH_STEP_COMPLETE | PH_STEP_FAILED, &st_);
    if (!I) return st_;
    (void)noSetFMUStatePriorToCurrentPoint;
    s = (fmi2Status)sbc_do_step(&I->s, &I->k, "fmi2DoStep", names[N_DOSTEP],
                                currentCommunicationPoint, communicationStepSize, "fmi2Terminated",
                                &term);
    if (s <= fmi2Warning) I->phase = PH_STEP_COMPLETE;
    else if (s == fmi2Discard) I->phase = PH_STEP_FAILED;
    return settle(I, s);
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c) {
    fmi2Status st_;
    Instance *I = begin(c, "fmi2CancelStep", PH_ANY_BUT_FATAL, &st_);
    if (!I) return st_;
    logf_(I, fmi2Error, "fmi2CancelStep: no asynchronous step is pending (fmi2DoStep never "
                        "returns fmi2Pending)");
    return settle(I, fmi2Error);
}

#define STATUS_PHASES (PH_STEP_COMPLETE | PH_STEP_FAILED | PH_TERMINATED | PH_ERROR)

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    fmi2Status st_;
    Instance *I = begin(c, "fmi2GetStatus", STATUS_PHASES, &st_);
    if (!I) return st_;
    if (!value) return settle(I, fmi2Error);
    if (s == fmi2DoStepStatus) {
        *value = I->k.last_step;
        return fmi2OK;
    }
    logf_(I, fmi2Discard, "fmi2GetStatus: status kind %d is not available (no pending step)", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    fmi2Status st_;
    Instance *I = begin(c, "fmi2GetRealStatus", STATUS_PHASES, &st_);
    if (!I) return st_;
    if (!value) return settle(I, fmi2Error);
    if (s == fmi2LastSuccessfulTime) {
        *value = I->k.last_ok;
        return fmi2OK;
    }
    logf_(I, fmi2Discard, "fmi2GetRealStatus: status kind %d is not a Real status", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    fmi2Status st_;
    Instance *I = begin(c, "fmi2GetIntegerStatus", STATUS_PHASES, &st_);
    if (!I) return st_;
    (void)value;
    logf_(I, fmi2Discard, "fmi2GetIntegerStatus: status kind %d is not an Integer status", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    fmi2Status st_;
    Instance *I = begin(c, "fmi2GetBooleanStatus", STATUS_PHASES, &st_);
    if (!I) return st_;
    if (!value) return settle(I, fmi2Error);
    if (s == fmi2Terminated) {
        *value = (I->terminated || I->k.gave_up) ? fmi2True : fmi2False;
        return fmi2OK;
    }
    logf_(I, fmi2Discard, "fmi2GetBooleanStatus: status kind %d is not a Boolean status", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    fmi2Status st_;
    Instance *I = begin(c, "fmi2GetStringStatus", STATUS_PHASES, &st_);
    if (!I) return st_;
    if (value) *value = "";
    logf_(I, fmi2Discard, "fmi2GetStringStatus: status kind %d is not available (no pending "
                          "step)", (int)s);
    return fmi2Discard;
}
