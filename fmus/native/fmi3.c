/*
 * sbcontrol native FMI 3.0 binary (co-simulation and model exchange) for
 * pythonfmu3-authored slaves.
 *
 * pythonfmu3 (0.3.4) stays the authoring layer: resources/ holds the generated
 * slave module (named in resources/slavemodule.txt) with the class written as
 * "class <Name>(...Fmi3Slave or Fmi3SlaveBase...):", its variables and the
 * modelDescription.xml.  This file replaces pythonfmu3's stock C++ binary in
 * binaries/x86_64-linux/<modelIdentifier>.so (one file per identifier: the
 * CoSimulation and the ModelExchange one) and drives the same Python methods:
 *
 *   cls(instance_name=, resources=, visible=)     fmi3Instantiate*, fmi3Reset
 *   setup_experiment(start) + enter_initialization_mode()   fmi3EnterInitializationMode
 *   exit_initialization_mode()                    fmi3ExitInitializationMode
 *   do_step(t, h) -> bool | status | Fmi3StepResult(status, ..., terminateSimulation)
 *   terminate()                                   fmi3Terminate
 *   get_/set_ float64|int32|int64|uint64|boolean|string(vrs[, values])   fmi3Get/Set*
 *   update_discrete_states() -> object with the flags (either pythonfmu3 spelling)
 *   set_time(t), get_/set_continuous_states, get_continuous_state_derivatives(),
 *   get_event_indicators(), get_nominals_of_continuous_states(n)     model exchange
 *   _get_fmu_state() / _set_fmu_state(state), _fmu_state_to_bytes / _from_bytes
 *   _get_log_queue()  list of LogMsg(status, category, msg), drained after each call
 * Results: None/True -> fmi3OK, an int 0..4 is the status, do_step False -> fmi3Discard;
 * a Python exception -> fmi3Error, traceback logged, no Python object released.
 *
 * Fast array protocol (no Python object per value), used where the slave has it:
 *     fmi3_get_float64_into(vrs, values)   fmi3_set_float64_from(vrs, values)
 *     fmi3_get_int32_into(vrs, values)     fmi3_set_int32_from(vrs, values)
 *     fmi3_get_continuous_states_into(values)  fmi3_set_continuous_states_from(values)
 *     fmi3_get_continuous_state_derivatives_into(values)
 * vrs: read-only memoryview (format 'B') over the host's uint32 value references,
 * values: memoryview over the host's nValues float64 / int32 (writable for *_into),
 * valid during the call only (a view the slave keeps is an fmi3Error).  Value
 * references, types, element counts (nValues = the sum of the variables' sizes)
 * and the permission to set are checked here, from modelDescription.xml, first.
 *
 * Python runtime, logging (messages with status >= Warning always reach the
 * logger; fmi3OK ones with loggingOn and their category on), no finalization, the
 * GIL per call: as in fmi2_cs.c (sbc_native.c).  FMI 3 passes resourcePath as a
 * native absolute path (a file: URI is decoded too); NULL, relative or missing ->
 * NULL with a logged message.
 *
 * State machine (FMI 3.0 sections 3.2 and 4.2; no Configuration Mode, no Clocks,
 * Event Mode of co-simulation not provided: eventModeUsed must be false).
 *   Instantiated -EnterInitializationMode-> InitializationMode -Exit-> StepMode (CS)
 *   or EventMode (ME); ME: EventMode <-> ContinuousTimeMode (EnterContinuousTimeMode,
 *   EnterEventMode); Terminate from Step/Event/ContinuousTime Mode -> Terminated.
 * A call not allowed in the current state -> fmi3Error with a message; every
 * fmi3Error puts the instance into an error state where only getters (diagnosis),
 * FMU-state functions, fmi3Reset and fmi3FreeInstance are accepted;
 * fmi3SetFMUState or fmi3Reset leave it.  fmi3Fatal is final.
 * Settable: before fmi3ExitInitializationMode variables that are not constant,
 * independent or calculated parameters and are inputs, (structural) parameters or
 * have initial exact/approx; in Step/Event Mode inputs and tunable parameters; in
 * Continuous-Time Mode continuous inputs.  fmi3DoStep needs h > 0 and
 * currentCommunicationPoint = the FMU's time (tolerance 1e-9 max(1, |t|)); after
 * fmi3Discard (nothing committed, lastSuccessfulTime = the FMU's time) the step may
 * be retried; the same step discarded twice sets terminateSimulation.
 * fmi3UpdateDiscreteStates writes every output flag (false unless the slave's
 * result says otherwise), so masters that start them at true terminate.
 *
 * FMU states: C objects (owning FMU's GUID hash, clock, state-machine state,
 * the Python state).  Serialized (native byte order), 72-byte header:
 *   0 "SBCFMU3\0"  8 u32 version=1  12 u32 header size=72  16 u64 FNV-1a(token)
 *   24 f64 time  32 f64 last successful time  40 u32 state  44 u32 flags (1 ME,
 *   2 gave up, 4 step discarded)  48 u32 last doStep status  52 u32 0
 *   56 u64 payload size  64 u64 FNV-1a(payload)  72 payload = _fmu_state_to_bytes
 * Truncated, foreign or corrupted bytes are rejected with fmi3Error before Python
 * sees the payload.
 *
 * Build: cc -O2 -fPIC -shared -fvisibility=hidden -o X.so fmi3.c sbc_native.c -ldl -lpthread
 * (fmus/native/__init__.py: compile_binary(fmi=3) / install_into_fmu).
 */
#define _GNU_SOURCE
#include <math.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sbc_native.h"

/* ------------------------------------------------------------ FMI 3.0 types */
typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef void *fmi3FMUState;
typedef uint32_t fmi3ValueReference;
typedef float fmi3Float32;
typedef double fmi3Float64;
typedef int8_t fmi3Int8;
typedef uint8_t fmi3UInt8;
typedef int16_t fmi3Int16;
typedef uint16_t fmi3UInt16;
typedef int32_t fmi3Int32;
typedef uint32_t fmi3UInt32;
typedef int64_t fmi3Int64;
typedef uint64_t fmi3UInt64;
typedef bool fmi3Boolean;
typedef char fmi3Char;
typedef const fmi3Char *fmi3String;
typedef uint8_t fmi3Byte;
typedef const fmi3Byte *fmi3Binary;
typedef bool fmi3Clock;
typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;
typedef enum { fmi3Independent, fmi3Constant, fmi3Fixed, fmi3Tunable, fmi3Discrete,
               fmi3Dependent } fmi3DependencyKind;
typedef enum { fmi3IntervalNotYetKnown, fmi3IntervalUnchanged,
               fmi3IntervalChanged } fmi3IntervalQualifier;
typedef void (*fmi3LogMessageCallback)(fmi3InstanceEnvironment, fmi3Status, fmi3String,
                                       fmi3String);
typedef void (*fmi3IntermediateUpdateCallback)(fmi3InstanceEnvironment, fmi3Float64, fmi3Boolean,
                                               fmi3Boolean, fmi3Boolean, fmi3Boolean,
                                               fmi3Boolean *, fmi3Float64 *);
typedef void (*fmi3ClockUpdateCallback)(fmi3InstanceEnvironment);
typedef void (*fmi3LockPreemptionCallback)(void);
typedef void (*fmi3UnlockPreemptionCallback)(void);

#define EXPORT SBC_EXPORT
EXPORT const char sbcontrol_fmi3_native_version[] = "sbcontrol-fmi3-native 1";

/* ------------------------------------------------------------ variable types */
enum { T_F32, T_F64, T_I8, T_U8, T_I16, T_U16, T_I32, T_U32, T_I64, T_U64, T_BOOL, T_STR,
       T_BIN, T_CLOCK, T_COUNT };
static const char *const type_names[T_COUNT] = {
    "Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
    "Int64 (or Enumeration)", "UInt64", "Boolean", "String", "Binary", "Clock"};
/* the pythonfmu3 accessor of each type (index into the get/set names), -1: none */
static const int accessor[T_COUNT] = {-1, 0, -1, -1, -1, -1, 1, -1, 2, 3, 4, 5, -1, -1};
enum { C_PARAMETER, C_CALCULATED, C_INPUT, C_OUTPUT, C_LOCAL, C_INDEPENDENT, C_STRUCTURAL };
enum { V_CONSTANT, V_FIXED, V_TUNABLE, V_DISCRETE, V_CONTINUOUS };
enum { I_NONE, I_EXACT, I_APPROX, I_CALCULATED };
static const char *const causality_names[] = {"parameter", "calculatedParameter", "input",
                                              "output", "local", "independent",
                                              "structuralParameter"};

/* interned method names; process lifetime */
enum {
    N_SETUP, N_ENTER, N_EXIT, N_DOSTEP, N_TERMINATE, N_GETSTATE, N_SETSTATE, N_TOBYTES,
    N_FROMBYTES, N_UPDATE, N_SETTIME, N_GETX, N_SETX, N_DERIV, N_INDICATORS, N_NOMINALS,
    N_GET0, N_SET0 = N_GET0 + 6, N_FGET_F64 = N_SET0 + 6, N_FGET_I32, N_FSET_F64, N_FSET_I32,
    N_FGETX, N_FSETX, N_FDERIV, N_COUNT
};
static const char *const method_names[N_COUNT] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
    "terminate", "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes",
    "_fmu_state_from_bytes", "update_discrete_states", "set_time", "get_continuous_states",
    "set_continuous_states", "get_continuous_state_derivatives", "get_event_indicators",
    "get_nominals_of_continuous_states",
    "get_float64", "get_int32", "get_int64", "get_uint64", "get_boolean", "get_string",
    "set_float64", "set_int32", "set_int64", "set_uint64", "set_boolean", "set_string",
    "fmi3_get_float64_into", "fmi3_get_int32_into", "fmi3_set_float64_from",
    "fmi3_set_int32_from", "fmi3_get_continuous_states_into",
    "fmi3_set_continuous_states_from", "fmi3_get_continuous_state_derivatives_into"};
static PyObject *names[N_COUNT];

/* ----------------------------------------------------------------- instance */
enum { P_INSTANTIATED = 1, P_INIT = 2, P_EVENT = 4, P_STEP = 8, P_CONTINUOUS = 16,
       P_TERMINATED = 32, P_ERROR = 64, P_FATAL = 128 };
#define P_ANY_BUT_FATAL (P_INSTANTIATED | P_INIT | P_EVENT | P_STEP | P_CONTINUOUS | \
                         P_TERMINATED | P_ERROR)
#define P_GETTABLE (P_INIT | P_EVENT | P_STEP | P_CONTINUOUS | P_TERMINATED | P_ERROR)
#define P_SETTABLE (P_INSTANTIATED | P_INIT | P_EVENT | P_STEP | P_CONTINUOUS)
#define P_EVALUATE (P_INIT | P_EVENT | P_CONTINUOUS | P_TERMINATED | P_ERROR)

typedef struct {
    unsigned char defined, type, causality, variability, initial;
    size_t size;
    char *name;
} Var;

#define INSTANCE_MAGIC 0x53424933u /* "SBI3" */
#define STATE_MAGIC 0x53425333u    /* "SBS3" */
enum { F_ME = 1, F_GAVE_UP = 2, F_DISCARDED = 4 };

typedef struct {
    uint32_t magic;
    SbcSlave s;
    int me, event_mode_used;         /* the interface this instance serves */
    int phase, gave_up, discarded;   /* gave_up: the same step was discarded twice */
    int fast_get[2], fast_set[2], fast_x[3]; /* Float64, Int32; states, set states, derivatives */
    fmi3Status last_step;
    double time, last_ok, discard_t, discard_h;
    Var *vars;
    size_t nvars, n_states, n_indicators;
} Instance;

typedef struct {
    uint32_t magic;
    uint64_t guid_hash;
    PyObject *py, *bytes;
    double time, last_ok;
    int phase, flags;
    fmi3Status last_step;
} State;

#define logf_(I, ...) sbc_log(&(I)->s, __VA_ARGS__)
#define finish(I, fn, res, kind) ((fmi3Status)sbc_finish(&(I)->s, fn, res, kind))

static void emit3(const SbcSlave *s, int status, const char *category, const char *msg) {
    ((fmi3LogMessageCallback)s->logger)(s->env, (fmi3Status)status, category, msg);
}

static const char *phase_name(int ph) {
    switch (ph) {
    case P_INSTANTIATED: return "Instantiated";
    case P_INIT: return "Initialization Mode";
    case P_EVENT: return "Event Mode";
    case P_STEP: return "Step Mode";
    case P_CONTINUOUS: return "Continuous-Time Mode";
    case P_TERMINATED: return "Terminated";
    case P_ERROR: return "error";
    default: return "fatal";
    }
}

/* fmi3Error -> error state, fmi3Fatal -> fatal state */
static fmi3Status settle(Instance *I, fmi3Status s) {
    if (s == fmi3Fatal) I->phase = P_FATAL;
    else if (s == fmi3Error && I->phase != P_FATAL) I->phase = P_ERROR;
    return s;
}

static Instance *as_instance(fmi3Instance c) {
    Instance *I = c;
    return (I && I->magic == INSTANCE_MAGIC) ? I : NULL;
}

static fmi3Status allowed(Instance *I, const char *fn, int mask) {
    if (I->phase & mask) return fmi3OK;
    if (I->phase == P_FATAL) {
        logf_(I, fmi3Fatal, "%s: the instance is in the fatal state; only fmi3FreeInstance is "
                            "allowed", fn);
        return fmi3Fatal;
    }
    if (I->phase == P_ERROR)
        logf_(I, fmi3Error, "%s: not allowed in the error state (call fmi3Reset or restore an "
                            "FMU state with fmi3SetFMUState)", fn);
    else
        logf_(I, fmi3Error, "%s: not allowed in %s (FMI 3.0 %s state machine)", fn,
              phase_name(I->phase), I->me ? "model-exchange" : "co-simulation");
    return settle(I, fmi3Error);
}

#define BEGIN(fn, mask)                                                          \
    Instance *I = as_instance(c);                                                \
    fmi3Status st_;                                                              \
    if (!I) return fmi3Error;                                                    \
    if (!sbc_python_alive()) {                                                   \
        logf_(I, fmi3Error, "%s: the Python interpreter is shutting down", fn);  \
        return fmi3Error;                                                        \
    }                                                                            \
    if ((st_ = allowed(I, fn, mask)) != fmi3OK) return st_;

/* the interface check of model-exchange-only and co-simulation-only functions */
static fmi3Status need_interface(Instance *I, const char *fn, int me) {
    if (I->me == me) return fmi3OK;
    logf_(I, fmi3Error, "%s: a %s function, this instance is %s", fn,
          me ? "model-exchange" : "co-simulation",
          I->me ? "fmi3InstantiateModelExchange's" : "fmi3InstantiateCoSimulation's");
    return settle(I, fmi3Error);
}

static fmi3Status unsupported(fmi3Instance c, const char *fn, const char *why) {
    BEGIN(fn, P_ANY_BUT_FATAL);
    logf_(I, fmi3Error, "%s: not supported (%s)", fn, why);
    return settle(I, fmi3Error);
}

/* ------------------------------------------------------ instance lifecycle */
/* describe3() = (token, rows, categories, has CS, has ME, n states, n event indicators,
 * CS hasEventMode); GIL held; 0 or -1 with err */
static int take_description(void *inst, PyObject *desc, const char *token, char *err, size_t n) {
    Instance *I = inst;
    PyObject *f[8];
    long v[5] = {0, 0, 0, 0, 0}, nrows = -1, i;
    SbcRow *r = NULL;
    int rc = -1, k;
    size_t maxvr = 0;
    for (k = 0; k < 8; k++) f[k] = py.PySequence_GetItem(desc, k);
    for (k = 0; k < 5; k++) v[k] = f[k + 3] ? py.PyLong_AsLong(f[k + 3]) : -1;
    if (py.PyErr_Occurred() || !f[0] || !f[1] || !f[2]) goto done;
    if (sbc_take_identity(&I->s, f[0], f[2], token, "instantiationToken", err, n) != 0) goto done;
    if (!(I->me ? v[1] : v[0])) {
        snprintf(err, n, "the modelDescription declares no %s interface",
                 I->me ? "ModelExchange" : "CoSimulation");
        goto done;
    }
    if (I->event_mode_used && !v[4]) {
        snprintf(err, n, "eventModeUsed is true, but the FMU has no Event Mode in "
                 "co-simulation (hasEventMode is false)");
        goto done;
    }
    I->n_states = v[2] > 0 ? (size_t)v[2] : 0;
    I->n_indicators = v[3] > 0 ? (size_t)v[3] : 0;
    if ((nrows = sbc_rows(f[1], &r)) < 0) goto done;
    for (i = 0; i < nrows; i++) {
        if (r[i].type < 0 || r[i].type >= T_COUNT || r[i].causality < 0 || r[i].causality > 6) {
            snprintf(err, n, "unsupported type or causality of variable '%s'", r[i].name);
            goto done;
        }
        if ((size_t)r[i].vr + 1 > maxvr) maxvr = (size_t)r[i].vr + 1;
    }
    if (maxvr && !(I->vars = calloc(maxvr, sizeof *I->vars))) goto done;
    I->nvars = maxvr;
    for (i = 0; i < nrows; i++) {
        Var *x = &I->vars[r[i].vr];
        if (x->defined) {
            snprintf(err, n, "valueReference %ld is used twice (FMI 3 has no aliases)", r[i].vr);
            goto done;
        }
        x->defined = 1;
        x->type = (unsigned char)r[i].type;
        x->causality = (unsigned char)r[i].causality;
        x->variability = (unsigned char)r[i].variability;
        x->initial = (unsigned char)r[i].initial;
        x->size = (size_t)r[i].size;
        x->name = r[i].name;
        r[i].name = NULL;
    }
    rc = 0;
done:
    if (rc != 0 && err[0] == '\0') snprintf(err, n, "cannot read the modelDescription's variables");
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    sbc_free_rows(r, nrows);
    for (k = 0; k < 8; k++)
        if (f[k]) py.Py_DecRef(f[k]);
    return rc;
}

/* the slave object was (re)installed; GIL held */
static void adopted(Instance *I) {
    int k;
    for (k = 0; k < 2; k++) {
        I->fast_get[k] = py.PyObject_HasAttrString(I->s.obj, method_names[N_FGET_F64 + k]);
        I->fast_set[k] = py.PyObject_HasAttrString(I->s.obj, method_names[N_FSET_F64 + k]);
    }
    for (k = 0; k < 3; k++)
        I->fast_x[k] = py.PyObject_HasAttrString(I->s.obj, method_names[N_FGETX + k]);
    I->phase = P_INSTANTIATED;
    I->gave_up = I->discarded = 0;
    I->last_step = fmi3OK;
    I->time = I->last_ok = 0.0;
}

static void free_instance_memory(Instance *I) {
    size_t i;
    for (i = 0; i < I->nvars; i++) free(I->vars[i].name);
    free(I->vars);
    sbc_free_memory(&I->s);
    I->magic = 0;
    free(I);
}

static Instance *instantiate(const char *fn, int me, fmi3String instanceName, fmi3String token,
                             fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                             fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
                             int event_mode_used, const char *refuse) {
    SbcSlave pre; /* logs before the instance exists */
    const char *why = NULL;
    char err[1024], *path = NULL, *module = NULL;
    Instance *I = NULL;
    PyGILState_STATE g;
    int rc;
    memset(&pre, 0, sizeof pre);
    pre.name = (char *)(instanceName ? instanceName : "");
    pre.logger = (void *)logMessage;
    pre.env = env;
    pre.emit = emit3;
    pre.fmi = 3;
    err[0] = '\0';
    if (!instanceName || !instanceName[0]) {
        snprintf(err, sizeof err, "%s: instanceName must be a non-empty string", fn);
    } else if (refuse) {
        snprintf(err, sizeof err, "%s: %s", fn, refuse);
    } else if (!(path = sbc_native_path(resourcePath, &why))) {
        snprintf(err, sizeof err, "%s: %s: '%s'", fn, why, resourcePath ? resourcePath : "(null)");
    } else if ((module = sbc_slave_module(path, fn, err, sizeof err)) != NULL &&
               sbc_ensure_python(method_names, N_COUNT, names, err, sizeof err) == 0 &&
               (I = calloc(1, sizeof *I)) == NULL) {
        snprintf(err, sizeof err, "%s: out of memory", fn);
    }
    if (!I) {
        sbc_log(&pre, fmi3Error, "%s", err[0] ? err : "instantiation failed");
        free(path);
        free(module);
        return NULL;
    }
    I->magic = INSTANCE_MAGIC;
    I->s = pre;
    I->s.name = sbc_dupstr(pre.name);
    I->s.resources = path;
    I->s.logging_on = loggingOn;
    I->s.visible = visible;
    I->me = me;
    I->event_mode_used = event_mode_used;
    g = py.PyGILState_Ensure();
    rc = sbc_open(&I->s, fn, sbc_h_describe3,
                  "^class\\s+(\\w+)\\s*\\(([^)]*\\bFmi3Slave(?:Base)?\\b[^)]*)\\)\\s*:", module,
                  token, take_description, I);
    if (rc == 0) adopted(I);
    py.PyGILState_Release(g);
    free(module);
    if (rc != 0) {
        free_instance_memory(I);
        return NULL;
    }
    return I;
}

EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                                 fmi3String instantiationToken,
                                                 fmi3String resourcePath, fmi3Boolean visible,
                                                 fmi3Boolean loggingOn,
                                                 fmi3InstanceEnvironment instanceEnvironment,
                                                 fmi3LogMessageCallback logMessage) {
    return instantiate("fmi3InstantiateModelExchange", 1, instanceName, instantiationToken,
                       resourcePath, visible, loggingOn, instanceEnvironment, logMessage, 0, NULL);
}

EXPORT fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)earlyReturnAllowed; /* never returns early: allowed either way */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    return instantiate("fmi3InstantiateCoSimulation", 0, instanceName, instantiationToken,
                       resourcePath, visible, loggingOn, instanceEnvironment, logMessage,
                       eventModeUsed,
                       nRequiredIntermediateVariables
                           ? "requiredIntermediateVariables given, but the FMU provides no "
                             "intermediate update (providesIntermediateUpdate is false)"
                           : NULL);
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    return instantiate("fmi3InstantiateScheduledExecution", 0, instanceName, instantiationToken,
                       resourcePath, visible, loggingOn, instanceEnvironment, logMessage, 0,
                       "scheduled execution is not provided (the modelDescription has no "
                       "ScheduledExecution element)");
}

EXPORT void fmi3FreeInstance(fmi3Instance c) {
    Instance *I = as_instance(c);
    if (!I) return;
    sbc_release(&I->s);
    free_instance_memory(I);
}

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                                      const fmi3String categories[]) {
    BEGIN("fmi3SetDebugLogging", P_ANY_BUT_FATAL);
    return settle(I, (fmi3Status)sbc_set_debug_logging(&I->s, "fmi3SetDebugLogging", loggingOn,
                                                       nCategories, categories));
}

EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                              fmi3Float64 tolerance, fmi3Float64 startTime,
                                              fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    PyGILState_STATE g;
    PyObject *a, *res = NULL;
    fmi3Status s;
    BEGIN("fmi3EnterInitializationMode", P_INSTANTIATED);
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime)) ||
        (toleranceDefined && !(tolerance > 0.0))) {
        logf_(I, fmi3Error, "fmi3EnterInitializationMode: invalid startTime %.17g, stopTime "
              "%.17g or tolerance %.17g", startTime, stopTime, tolerance);
        return settle(I, fmi3Error);
    }
    g = py.PyGILState_Ensure();
    a = py.PyFloat_FromDouble(startTime);
    if (a) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_SETUP], a, NULL);
    s = finish(I, "fmi3EnterInitializationMode (setup_experiment)", res, SBC_R_PLAIN);
    if (a) py.Py_DecRef(a);
    py.PyGILState_Release(g);
    if (s <= fmi3Warning) {
        fmi3Status s2 = (fmi3Status)sbc_call0(&I->s, "fmi3EnterInitializationMode", names[N_ENTER]);
        s = s2 > s ? s2 : s;
    }
    if (s <= fmi3Warning) {
        I->phase = P_INIT;
        I->time = I->last_ok = startTime;
    }
    return settle(I, s);
}

EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    fmi3Status s;
    BEGIN("fmi3ExitInitializationMode", P_INIT);
    s = (fmi3Status)sbc_call0(&I->s, "fmi3ExitInitializationMode", names[N_EXIT]);
    if (s <= fmi3Warning) I->phase = I->me ? P_EVENT : P_STEP;
    return settle(I, s);
}

EXPORT fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    fmi3Status s;
    BEGIN("fmi3EnterEventMode", P_CONTINUOUS | P_STEP);
    if ((s = need_interface(I, "fmi3EnterEventMode", 1)) != fmi3OK) return s;
    I->phase = P_EVENT;
    return fmi3OK;
}

EXPORT fmi3Status fmi3Terminate(fmi3Instance c) {
    fmi3Status s;
    BEGIN("fmi3Terminate", P_STEP | P_EVENT | P_CONTINUOUS);
    s = (fmi3Status)sbc_call0(&I->s, "fmi3Terminate", names[N_TERMINATE]);
    if (s <= fmi3Warning) I->phase = P_TERMINATED;
    return settle(I, s);
}

EXPORT fmi3Status fmi3Reset(fmi3Instance c) {
    PyGILState_STATE g;
    PyObject *obj;
    BEGIN("fmi3Reset", P_ANY_BUT_FATAL);
    g = py.PyGILState_Ensure();
    sbc_drain_log(&I->s);
    obj = sbc_make_slave(&I->s, "fmi3Reset (constructing a new slave)");
    if (obj) { /* the old slave is released only after the new one exists */
        sbc_adopt(&I->s, obj);
        adopted(I);
    }
    sbc_drain_log(&I->s);
    py.PyGILState_Release(g);
    return obj ? fmi3OK : settle(I, fmi3Error);
}

/* ------------------------------------------------------------ get and set */
static int settable(const Instance *I, const Var *v) {
    if (v->variability == V_CONSTANT || v->causality == C_INDEPENDENT ||
        v->causality == C_CALCULATED)
        return 0;
    if (I->phase & (P_INSTANTIATED | P_INIT))
        return v->causality == C_INPUT || v->causality == C_PARAMETER ||
               v->causality == C_STRUCTURAL || v->initial == I_EXACT || v->initial == I_APPROX;
    if (I->phase == P_CONTINUOUS)
        return v->causality == C_INPUT && v->variability == V_CONTINUOUS;
    return v->causality == C_INPUT || (v->causality == C_PARAMETER && v->variability == V_TUNABLE);
}

static fmi3Status check_refs(Instance *I, const char *fn, int type, const fmi3ValueReference vr[],
                             size_t nvr, const void *values, size_t nValues, int setting) {
    size_t i, total = 0;
    if (nvr == 0 && nValues == 0) return fmi3OK;
    if ((nvr && !vr) || (nValues && !values)) {
        logf_(I, fmi3Error, "%s: valueReferences or values is NULL (nValueReferences = %zu, "
              "nValues = %zu)", fn, nvr, nValues);
        return fmi3Error;
    }
    for (i = 0; i < nvr; i++) {
        const Var *v = vr[i] < I->nvars ? &I->vars[vr[i]] : NULL;
        if (!v || !v->defined || v->type != type) {
            logf_(I, fmi3Error, "%s: %u is not the value reference of a %s variable", fn, vr[i],
                  type_names[type]);
            return fmi3Error;
        }
        if (setting && !settable(I, v)) {
            logf_(I, fmi3Error, "%s: variable '%s' (causality %s%s) cannot be set in %s", fn,
                  v->name, causality_names[v->causality],
                  v->variability == V_FIXED ? ", variability fixed" :
                  v->variability == V_CONSTANT ? ", constant" : "", phase_name(I->phase));
            return fmi3Error;
        }
        total += v->size;
    }
    if (total != nValues) {
        logf_(I, fmi3Error, "%s: nValues is %zu, the %zu variables have %zu elements", fn,
              nValues, nvr, total);
        return fmi3Error;
    }
    return fmi3OK;
}

static size_t width(int type) {
    switch (type) {
    case T_I8: case T_U8: return 1;
    case T_I16: case T_U16: return 2;
    case T_F32: case T_I32: case T_U32: return 4;
    case T_BOOL: case T_CLOCK: return sizeof(bool);
    case T_STR: case T_BIN: return sizeof(void *);
    default: return 8;
    }
}

/* one Python value -> values[i] of the type; -1 with a Python error set; GIL held */
static int store(int type, PyObject *x, void *values, size_t i) {
    PyObject *ix;
    switch (type) {
    case T_F64:
        ((double *)values)[i] = py.PyFloat_AsDouble(x);
        return py.PyErr_Occurred() ? -1 : 0;
    case T_BOOL: {
        int t = py.PyObject_IsTrue(x);
        ((bool *)values)[i] = t > 0;
        return t < 0 ? -1 : 0;
    }
    case T_STR:
        ((const char **)values)[i] = py.PyUnicode_AsUTF8AndSize(x, NULL); /* held by str_hold */
        return ((const char **)values)[i] ? 0 : -1;
    default: /* Int32, Int64, UInt64 (pythonfmu3 wraps UInt64 in ctypes.c_uint64) */
        ix = py.PyNumber_Index(x);
        if (!ix && type == T_U64) {
            PyObject *val = py.PyObject_GetAttrString(x, "value");
            py.PyErr_Clear();
            ix = val ? py.PyNumber_Index(val) : NULL;
            if (val) py.Py_DecRef(val);
        }
        if (!ix) return -1;
        if (type == T_I32) ((int32_t *)values)[i] = (int32_t)py.PyLong_AsLong(ix);
        else if (type == T_I64) ((int64_t *)values)[i] = (int64_t)py.PyLong_AsLongLong(ix);
        else ((uint64_t *)values)[i] = (uint64_t)py.PyLong_AsUnsignedLongLong(ix);
        py.Py_DecRef(ix);
        return py.PyErr_Occurred() ? -1 : 0;
    }
}

/* values[i] of the type -> a new Python object; GIL held */
static PyObject *load(int type, const void *values, size_t i) {
    switch (type) {
    case T_F64: return py.PyFloat_FromDouble(((const double *)values)[i]);
    case T_I32: return py.PyLong_FromLong(((const int32_t *)values)[i]);
    case T_I64: return py.PyLong_FromLongLong(((const int64_t *)values)[i]);
    case T_U64: return py.PyLong_FromUnsignedLongLong(((const uint64_t *)values)[i]);
    case T_BOOL: {
        PyObject *b = ((const bool *)values)[i] ? py.True : py.False;
        py.Py_IncRef(b);
        return b;
    }
    default: return py.PyUnicode_FromString(((const char *const *)values)[i]);
    }
}

static fmi3Status get_values(fmi3Instance c, const char *fn, int type, const fmi3ValueReference vr[],
                             size_t nvr, void *values, size_t nValues) {
    PyGILState_STATE g;
    PyObject *vrs, *res = NULL;
    Py_ssize_t n;
    fmi3Status s;
    size_t i;
    int fast = type == T_F64 ? 0 : type == T_I32 ? 1 : -1;
    BEGIN(fn, P_GETTABLE);
    if ((s = check_refs(I, fn, type, vr, nvr, values, nValues, 0)) != fmi3OK) return settle(I, s);
    if (nvr == 0) return fmi3OK;
    if (accessor[type] < 0) {
        logf_(I, fmi3Error, "%s: pythonfmu3 slaves have no %s accessor", fn, type_names[type]);
        return settle(I, fmi3Error);
    }
    g = py.PyGILState_Ensure();
    if (fast >= 0 && I->fast_get[fast]) {
        s = (fmi3Status)sbc_fast_call(&I->s, fn, names[N_FGET_F64 + fast], vr, nvr * sizeof *vr,
                                      values, nValues * width(type), 1);
        py.PyGILState_Release(g);
        return settle(I, s);
    }
    vrs = sbc_uint_list(vr, nvr);
    if (vrs) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_GET0 + accessor[type]], vrs, NULL);
    if (vrs) py.Py_DecRef(vrs);
    if (res && (n = py.PySequence_Size(res)) != (Py_ssize_t)nValues) {
        if (n < 0) py.PyErr_Clear();
        py.Py_DecRef(res);
        sbc_drain_log(&I->s);
        logf_(I, fmi3Error, "%s: the slave returned %zd values for %zu elements", fn, (ssize_t)n,
              nValues);
        py.PyGILState_Release(g);
        return settle(I, fmi3Error);
    }
    if (res && type == T_STR) {
        if (I->s.str_hold) py.Py_DecRef(I->s.str_hold); /* strings of the previous call */
        I->s.str_hold = res;
        py.Py_IncRef(res);
    }
    for (i = 0; res && i < nValues; i++) {
        PyObject *x = py.PySequence_GetItem(res, (Py_ssize_t)i);
        int bad = !x || store(type, x, values, i) != 0;
        if (x) py.Py_DecRef(x);
        if (bad) {
            py.Py_DecRef(res);
            res = NULL; /* -> exception path in finish */
        }
    }
    s = finish(I, fn, res, SBC_R_VALUE);
    py.PyGILState_Release(g);
    return settle(I, s);
}

static fmi3Status set_values(fmi3Instance c, const char *fn, int type, const fmi3ValueReference vr[],
                             size_t nvr, const void *values, size_t nValues) {
    PyGILState_STATE g;
    PyObject *vrs, *vals = NULL, *res = NULL;
    fmi3Status s;
    size_t i;
    int fast = type == T_F64 ? 0 : type == T_I32 ? 1 : -1;
    BEGIN(fn, P_SETTABLE);
    if ((s = check_refs(I, fn, type, vr, nvr, values, nValues, 1)) != fmi3OK) return settle(I, s);
    if (nvr == 0) return fmi3OK;
    if (accessor[type] < 0) {
        logf_(I, fmi3Error, "%s: pythonfmu3 slaves have no %s accessor", fn, type_names[type]);
        return settle(I, fmi3Error);
    }
    if (type == T_STR)
        for (i = 0; i < nValues; i++)
            if (!((const fmi3String *)values)[i]) {
                logf_(I, fmi3Error, "%s: values[%zu] is NULL", fn, i);
                return settle(I, fmi3Error);
            }
    g = py.PyGILState_Ensure();
    if (fast >= 0 && I->fast_set[fast]) {
        s = (fmi3Status)sbc_fast_call(&I->s, fn, names[N_FSET_F64 + fast], vr, nvr * sizeof *vr,
                                      (void *)values, nValues * width(type), 0);
        py.PyGILState_Release(g);
        return settle(I, s);
    }
    vrs = sbc_uint_list(vr, nvr);
    if (vrs) vals = py.PyList_New((Py_ssize_t)nValues);
    for (i = 0; vals && i < nValues; i++) {
        PyObject *x = load(type, values, i);
        if (!x || py.PyList_SetItem(vals, (Py_ssize_t)i, x) != 0) {
            py.Py_DecRef(vals);
            vals = NULL;
        }
    }
    if (vrs && vals)
        res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_SET0 + accessor[type]], vrs, vals, NULL);
    if (vrs) py.Py_DecRef(vrs);
    if (vals) py.Py_DecRef(vals);
    s = finish(I, fn, res, SBC_R_PLAIN);
    py.PyGILState_Release(g);
    return settle(I, s);
}

#define ACCESSORS(Name, code, ctype)                                                          \
    EXPORT fmi3Status fmi3Get##Name(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                                    ctype values[], size_t nValues) {                          \
        return get_values(c, "fmi3Get" #Name, code, vr, nvr, (void *)values, nValues);         \
    }                                                                                          \
    EXPORT fmi3Status fmi3Set##Name(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                                    const ctype values[], size_t nValues) {                    \
        return set_values(c, "fmi3Set" #Name, code, vr, nvr, values, nValues);                 \
    }
ACCESSORS(Float32, T_F32, fmi3Float32)
ACCESSORS(Float64, T_F64, fmi3Float64)
ACCESSORS(Int8, T_I8, fmi3Int8)
ACCESSORS(UInt8, T_U8, fmi3UInt8)
ACCESSORS(Int16, T_I16, fmi3Int16)
ACCESSORS(UInt16, T_U16, fmi3UInt16)
ACCESSORS(Int32, T_I32, fmi3Int32)
ACCESSORS(UInt32, T_U32, fmi3UInt32)
ACCESSORS(Int64, T_I64, fmi3Int64)
ACCESSORS(UInt64, T_U64, fmi3UInt64)
ACCESSORS(Boolean, T_BOOL, fmi3Boolean)
ACCESSORS(String, T_STR, fmi3String)

EXPORT fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    fmi3Status s;
    BEGIN("fmi3GetBinary", P_GETTABLE);
    (void)valueSizes;
    if ((s = check_refs(I, "fmi3GetBinary", T_BIN, vr, nvr, values, nValues, 0)) != fmi3OK ||
        nvr == 0)
        return settle(I, s);
    logf_(I, fmi3Error, "fmi3GetBinary: pythonfmu3 slaves have no Binary accessor");
    return settle(I, fmi3Error);
}

EXPORT fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const size_t valueSizes[], const fmi3Binary values[],
                                size_t nValues) {
    fmi3Status s;
    BEGIN("fmi3SetBinary", P_SETTABLE);
    (void)valueSizes;
    if ((s = check_refs(I, "fmi3SetBinary", T_BIN, vr, nvr, values, nValues, 1)) != fmi3OK ||
        nvr == 0)
        return settle(I, s);
    logf_(I, fmi3Error, "fmi3SetBinary: pythonfmu3 slaves have no Binary accessor");
    return settle(I, fmi3Error);
}

EXPORT fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Clock values[]) {
    (void)vr; (void)nvr; (void)values;
    return unsupported(c, "fmi3GetClock", "the FMU has no clocks");
}

EXPORT fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Clock values[]) {
    (void)vr; (void)nvr; (void)values;
    return unsupported(c, "fmi3SetClock", "the FMU has no clocks");
}

/* ------------------------------------------------------------ model exchange */
/* a float64 array method of the slave: fast view protocol, else list in / list out */
static fmi3Status x_call(Instance *I, const char *fn, int fast, int fast_name, int name,
                         double *values, size_t n, int writing, PyObject *arg) {
    PyGILState_STATE g = py.PyGILState_Ensure();
    PyObject *res = NULL, *list = NULL;
    fmi3Status s;
    size_t i;
    if (fast) {
        s = (fmi3Status)sbc_fast_call(&I->s, fn, names[fast_name], NULL, 0, values, n * 8,
                                      !writing);
    } else if (writing) {
        list = py.PyList_New((Py_ssize_t)n);
        for (i = 0; list && i < n; i++) {
            PyObject *x = py.PyFloat_FromDouble(values[i]);
            if (!x || py.PyList_SetItem(list, (Py_ssize_t)i, x) != 0) {
                py.Py_DecRef(list);
                list = NULL;
            }
        }
        if (list) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[name], list, NULL);
        if (list) py.Py_DecRef(list);
        s = finish(I, fn, res, SBC_R_PLAIN);
    } else {
        res = py.PyObject_CallMethodObjArgs(I->s.obj, names[name], arg, NULL);
        s = (fmi3Status)sbc_read_doubles(&I->s, fn, res, values, n);
    }
    py.PyGILState_Release(g);
    return s;
}

static fmi3Status check_n(Instance *I, const char *fn, const void *p, size_t n, size_t expected,
                          const char *what) {
    if (n != expected) {
        logf_(I, fmi3Error, "%s: %s is %zu, the FMU has %zu", fn, what, n, expected);
        return fmi3Error;
    }
    if (n && !p) {
        logf_(I, fmi3Error, "%s: the array is NULL", fn);
        return fmi3Error;
    }
    return fmi3OK;
}

#define ME_BEGIN(fn, mask)                                                             \
    BEGIN(fn, mask);                                                                   \
    if ((st_ = need_interface(I, fn, 1)) != fmi3OK) return st_;

EXPORT fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    ME_BEGIN("fmi3EnterContinuousTimeMode", P_EVENT);
    I->phase = P_CONTINUOUS;
    return fmi3OK;
}

EXPORT fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c,
                                              fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                              fmi3Boolean *enterEventMode,
                                              fmi3Boolean *terminateSimulation) {
    ME_BEGIN("fmi3CompletedIntegratorStep", P_CONTINUOUS);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!enterEventMode || !terminateSimulation) {
        logf_(I, fmi3Error, "fmi3CompletedIntegratorStep: an output argument is NULL");
        return settle(I, fmi3Error);
    }
    *enterEventMode = false; /* no step events */
    *terminateSimulation = false;
    return fmi3OK;
}

EXPORT fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    PyGILState_STATE g;
    PyObject *a, *res = NULL;
    fmi3Status s;
    ME_BEGIN("fmi3SetTime", P_EVENT | P_CONTINUOUS);
    if (!isfinite(time)) {
        logf_(I, fmi3Error, "fmi3SetTime: time %.17g is not finite", time);
        return settle(I, fmi3Error);
    }
    g = py.PyGILState_Ensure();
    a = py.PyFloat_FromDouble(time);
    if (a) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_SETTIME], a, NULL);
    s = finish(I, "fmi3SetTime", res, SBC_R_PLAIN);
    if (a) py.Py_DecRef(a);
    py.PyGILState_Release(g);
    if (s <= fmi3Warning) I->time = time;
    return settle(I, s);
}

EXPORT fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 continuousStates[],
                                          size_t nContinuousStates) {
    fmi3Status s;
    ME_BEGIN("fmi3SetContinuousStates", P_CONTINUOUS);
    if ((s = check_n(I, "fmi3SetContinuousStates", continuousStates, nContinuousStates,
                     I->n_states, "nContinuousStates")) != fmi3OK)
        return settle(I, s);
    if (!nContinuousStates) return fmi3OK;
    return settle(I, x_call(I, "fmi3SetContinuousStates", I->fast_x[1], N_FSETX, N_SETX,
                            (double *)continuousStates, nContinuousStates, 1, NULL));
}

EXPORT fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 continuousStates[],
                                          size_t nContinuousStates) {
    fmi3Status s;
    ME_BEGIN("fmi3GetContinuousStates", P_EVALUATE);
    if ((s = check_n(I, "fmi3GetContinuousStates", continuousStates, nContinuousStates,
                     I->n_states, "nContinuousStates")) != fmi3OK)
        return settle(I, s);
    if (!nContinuousStates) return fmi3OK;
    return settle(I, x_call(I, "fmi3GetContinuousStates", I->fast_x[0], N_FGETX, N_GETX,
                            continuousStates, nContinuousStates, 0, NULL));
}

EXPORT fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 derivatives[],
                                                    size_t nContinuousStates) {
    fmi3Status s;
    ME_BEGIN("fmi3GetContinuousStateDerivatives", P_EVALUATE);
    if ((s = check_n(I, "fmi3GetContinuousStateDerivatives", derivatives, nContinuousStates,
                     I->n_states, "nContinuousStates")) != fmi3OK)
        return settle(I, s);
    if (!nContinuousStates) return fmi3OK;
    return settle(I, x_call(I, "fmi3GetContinuousStateDerivatives", I->fast_x[2], N_FDERIV,
                            N_DERIV, derivatives, nContinuousStates, 0, NULL));
}

EXPORT fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 eventIndicators[],
                                         size_t nEventIndicators) {
    fmi3Status s;
    ME_BEGIN("fmi3GetEventIndicators", P_EVALUATE);
    if ((s = check_n(I, "fmi3GetEventIndicators", eventIndicators, nEventIndicators,
                     I->n_indicators, "nEventIndicators")) != fmi3OK)
        return settle(I, s);
    if (!nEventIndicators) return fmi3OK;
    return settle(I, x_call(I, "fmi3GetEventIndicators", 0, 0, N_INDICATORS, eventIndicators,
                            nEventIndicators, 0, NULL));
}

EXPORT fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[],
                                                    size_t nContinuousStates) {
    PyGILState_STATE g;
    PyObject *n;
    fmi3Status s;
    ME_BEGIN("fmi3GetNominalsOfContinuousStates", P_EVALUATE);
    if ((s = check_n(I, "fmi3GetNominalsOfContinuousStates", nominals, nContinuousStates,
                     I->n_states, "nContinuousStates")) != fmi3OK)
        return settle(I, s);
    if (!nContinuousStates) return fmi3OK;
    g = py.PyGILState_Ensure();
    n = py.PyLong_FromUnsignedLong((unsigned long)nContinuousStates);
    py.PyGILState_Release(g);
    s = x_call(I, "fmi3GetNominalsOfContinuousStates", 0, 0, N_NOMINALS, nominals,
               nContinuousStates, 0, n);
    g = py.PyGILState_Ensure();
    if (n) py.Py_DecRef(n);
    py.PyGILState_Release(g);
    return settle(I, s);
}

EXPORT fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *nEventIndicators) {
    BEGIN("fmi3GetNumberOfEventIndicators", P_ANY_BUT_FATAL);
    if (!nEventIndicators) return settle(I, fmi3Error);
    *nEventIndicators = I->n_indicators;
    return fmi3OK;
}

EXPORT fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nContinuousStates) {
    BEGIN("fmi3GetNumberOfContinuousStates", P_ANY_BUT_FATAL);
    if (!nContinuousStates) return settle(I, fmi3Error);
    *nContinuousStates = I->n_states;
    return fmi3OK;
}

/* read one flag of update_discrete_states()'s result under either name; GIL held */
static int flag(PyObject *res, const char *a, const char *b, int *out) {
    const char *nm[2] = {a, b};
    int k;
    for (k = 0; k < 2; k++) {
        PyObject *v;
        int t;
        if (!nm[k] || !py.PyObject_HasAttrString(res, nm[k])) continue;
        if (!(v = py.PyObject_GetAttrString(res, nm[k]))) return -1;
        t = py.PyObject_IsTrue(v);
        py.Py_DecRef(v);
        if (t < 0) return -1;
        *out |= t;
    }
    return 0;
}

EXPORT fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                           fmi3Boolean *terminateSimulation,
                                           fmi3Boolean *nominalsOfContinuousStatesChanged,
                                           fmi3Boolean *valuesOfContinuousStatesChanged,
                                           fmi3Boolean *nextEventTimeDefined,
                                           fmi3Float64 *nextEventTime) {
    PyGILState_STATE g;
    PyObject *res;
    int f[5] = {0, 0, 0, 0, 0};
    double next = 0.0;
    fmi3Status s;
    BEGIN("fmi3UpdateDiscreteStates", P_EVENT);
    if (!discreteStatesNeedUpdate || !terminateSimulation || !nominalsOfContinuousStatesChanged ||
        !valuesOfContinuousStatesChanged || !nextEventTimeDefined || !nextEventTime) {
        logf_(I, fmi3Error, "fmi3UpdateDiscreteStates: an output argument is NULL");
        return settle(I, fmi3Error);
    }
    g = py.PyGILState_Ensure();
    res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_UPDATE], NULL);
    if (res && res != py.None &&
        (flag(res, "discreteStatesNeedUpdate", "discreteStateNeedsUpdate", &f[0]) != 0 ||
         flag(res, "terminateSimulation", NULL, &f[1]) != 0 ||
         flag(res, "nominalsOfContinuousStatesChanged", "nominalContinuousStatesChanged",
              &f[2]) != 0 ||
         flag(res, "valuesOfContinuousStatesChanged", NULL, &f[3]) != 0 ||
         flag(res, "nextEventTimeDefined", NULL, &f[4]) != 0)) {
        py.Py_DecRef(res);
        res = NULL;
    }
    if (res && f[4]) {
        PyObject *t = py.PyObject_GetAttrString(res, "nextEventTime");
        next = t ? py.PyFloat_AsDouble(t) : NAN;
        if (t) py.Py_DecRef(t);
        if (py.PyErr_Occurred()) {
            py.Py_DecRef(res);
            res = NULL;
        }
    }
    s = finish(I, "fmi3UpdateDiscreteStates", res, SBC_R_VALUE);
    py.PyGILState_Release(g);
    if (s <= fmi3Warning && f[4] && !(isfinite(next) && next >= I->time)) {
        logf_(I, fmi3Error, "fmi3UpdateDiscreteStates: nextEventTime %.17g is not a finite time "
              ">= %.17g", next, I->time);
        s = fmi3Error;
    }
    /* every flag written, also on failure (a master may have started them at true) */
    *discreteStatesNeedUpdate = s <= fmi3Warning && f[0];
    *terminateSimulation = s <= fmi3Warning ? f[1] != 0 : true;
    *nominalsOfContinuousStatesChanged = s <= fmi3Warning && f[2];
    *valuesOfContinuousStatesChanged = s <= fmi3Warning && f[3];
    *nextEventTimeDefined = s <= fmi3Warning && f[4];
    *nextEventTime = *nextEventTimeDefined ? next : 0.0;
    return settle(I, s);
}

/* ------------------------------------------------------------ co-simulation */
EXPORT fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterStepMode", "the FMU has no Event Mode in co-simulation "
                       "(eventModeUsed must be false): it is in Step Mode after "
                       "fmi3ExitInitializationMode");
}

EXPORT fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint,
                             fmi3Float64 communicationStepSize,
                             fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                             fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                             fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    PyGILState_STATE g;
    PyObject *a, *b, *res = NULL;
    fmi3Status s;
    double t = currentCommunicationPoint, h = communicationStepSize;
    int term = 0;
    BEGIN("fmi3DoStep", P_STEP);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        logf_(I, fmi3Error, "fmi3DoStep: an output argument is NULL");
        return settle(I, fmi3Error);
    }
    *eventHandlingNeeded = *terminateSimulation = *earlyReturn = false;
    *lastSuccessfulTime = I->time;
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0)) {
        logf_(I, fmi3Error, "fmi3DoStep: currentCommunicationPoint %.17g and "
              "communicationStepSize %.17g must be finite with a step > 0", t, h);
        return settle(I, fmi3Error);
    }
    if (fabs(t - I->time) > 1e-9 * fmax(1.0, fabs(I->time))) {
        logf_(I, fmi3Error, "fmi3DoStep: currentCommunicationPoint %.17g differs from the FMU's "
              "time %.17g (start time plus the accepted steps)", t, I->time);
        return settle(I, fmi3Error);
    }
    g = py.PyGILState_Ensure();
    a = py.PyFloat_FromDouble(t);
    b = py.PyFloat_FromDouble(h);
    if (a && b) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_DOSTEP], a, b, NULL);
    if (res && py.PyObject_HasAttrString(res, "status")) { /* Fmi3StepResult */
        PyObject *st = py.PyObject_GetAttrString(res, "status");
        if (flag(res, "terminateSimulation", NULL, &term) != 0 && st) {
            py.Py_DecRef(st);
            st = NULL;
        }
        py.Py_DecRef(res);
        res = st;
    }
    s = finish(I, "fmi3DoStep", res, SBC_R_DOSTEP);
    if (a) py.Py_DecRef(a);
    if (b) py.Py_DecRef(b);
    py.PyGILState_Release(g);
    if (s <= fmi3Warning) {
        I->time = I->last_ok = t + h;
        I->gave_up = I->discarded = 0;
    } else if (s == fmi3Discard) {
        if (I->discarded && t == I->discard_t && h == I->discard_h && !I->gave_up) {
            I->gave_up = 1;
            logf_(I, fmi3Warning, "fmi3DoStep: the step from t = %.17g with h = %.17g was "
                  "discarded twice; terminateSimulation is true until a step succeeds (set "
                  "other inputs, change the step, restore an FMU state or reset)", t, h);
        }
        I->discarded = 1;
        I->discard_t = t;
        I->discard_h = h;
        I->last_ok = I->time;
    }
    I->last_step = s;
    *lastSuccessfulTime = I->last_ok;
    *terminateSimulation = (s == fmi3Discard && I->gave_up) || term;
    return settle(I, s);
}

EXPORT fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[],
                                           size_t nvr, const fmi3Int32 orders[],
                                           fmi3Float64 values[], size_t nValues) {
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return unsupported(c, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder is 0");
}

EXPORT fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference,
                                             fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return unsupported(c, "fmi3ActivateModelPartition", "no scheduled execution");
}

/* ------------------------------------------------------------ FMU state */
static State *as_state(fmi3FMUState st) {
    State *S = st;
    return (S && S->magic == STATE_MAGIC) ? S : NULL;
}

static int flags_of(const Instance *I) {
    return (I->me ? F_ME : 0) | (I->gave_up ? F_GAVE_UP : 0) | (I->discarded ? F_DISCARDED : 0);
}

EXPORT fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    PyGILState_STATE g;
    PyObject *res;
    State *S;
    fmi3Status s;
    BEGIN("fmi3GetFMUState", P_ANY_BUT_FATAL);
    if (!FMUState) {
        logf_(I, fmi3Error, "fmi3GetFMUState: FMUState is NULL");
        return settle(I, fmi3Error);
    }
    if (*FMUState && !as_state(*FMUState)) {
        logf_(I, fmi3Error, "fmi3GetFMUState: *FMUState is neither NULL nor a state of this FMU");
        return settle(I, fmi3Error);
    }
    g = py.PyGILState_Ensure();
    res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_GETSTATE], NULL);
    if (res) py.Py_IncRef(res); /* finish() drops one reference */
    s = finish(I, "fmi3GetFMUState", res, SBC_R_VALUE);
    if (s > fmi3Warning || !(S = *FMUState ? (State *)*FMUState : calloc(1, sizeof *S))) {
        if (res) py.Py_DecRef(res);
        py.PyGILState_Release(g);
        if (s <= fmi3Warning) logf_(I, fmi3Error, "fmi3GetFMUState: out of memory");
        return settle(I, s > fmi3Warning ? s : fmi3Error);
    }
    if (S->py) py.Py_DecRef(S->py); /* reuse: replace the previous content */
    if (S->bytes) py.Py_DecRef(S->bytes);
    py.PyGILState_Release(g);
    S->magic = STATE_MAGIC;
    S->guid_hash = I->s.guid_hash;
    S->py = res;
    S->bytes = NULL;
    S->time = I->time;
    S->last_ok = I->last_ok;
    S->phase = I->phase;
    S->flags = flags_of(I);
    S->last_step = I->last_step;
    *FMUState = S;
    return s;
}

static fmi3Status check_state(Instance *I, const char *fn, fmi3FMUState st, State **out) {
    State *S = as_state(st);
    if (!S) {
        logf_(I, fmi3Error, "%s: not an FMU state of this binary (NULL or freed)", fn);
        return fmi3Error;
    }
    if (S->guid_hash != I->s.guid_hash) {
        logf_(I, fmi3Error, "%s: the FMU state belongs to another FMU (instantiationToken "
              "differs)", fn);
        return fmi3Error;
    }
    if (((S->flags & F_ME) != 0) != (I->me != 0)) {
        logf_(I, fmi3Error, "%s: the FMU state is one of a %s instance", fn,
              (S->flags & F_ME) ? "model-exchange" : "co-simulation");
        return fmi3Error;
    }
    *out = S;
    return fmi3OK;
}

EXPORT fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState FMUState) {
    PyGILState_STATE g;
    PyObject *res;
    State *S;
    fmi3Status s;
    BEGIN("fmi3SetFMUState", P_ANY_BUT_FATAL);
    if ((s = check_state(I, "fmi3SetFMUState", FMUState, &S)) != fmi3OK) return settle(I, s);
    g = py.PyGILState_Ensure();
    res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_SETSTATE], S->py, NULL);
    s = finish(I, "fmi3SetFMUState", res, SBC_R_PLAIN);
    py.PyGILState_Release(g);
    if (s == fmi3Discard) s = fmi3Error; /* a rejected state: the call failed */
    if (s <= fmi3Warning) {
        I->time = S->time;
        I->last_ok = S->last_ok;
        I->phase = S->phase;
        I->gave_up = (S->flags & F_GAVE_UP) != 0;
        I->discarded = (S->flags & F_DISCARDED) != 0;
        I->last_step = S->last_step;
    }
    return settle(I, s);
}

EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *FMUState) {
    Instance *I = as_instance(c);
    State *S;
    PyGILState_STATE g;
    if (!I) return fmi3Error;
    if (!FMUState || !*FMUState) return fmi3OK;
    if (!(S = as_state(*FMUState))) {
        logf_(I, fmi3Error, "fmi3FreeFMUState: not an FMU state of this binary (already freed?)");
        return settle(I, fmi3Error);
    }
    if (sbc_python_alive()) {
        g = py.PyGILState_Ensure();
        if (S->py) py.Py_DecRef(S->py);
        if (S->bytes) py.Py_DecRef(S->bytes);
        py.PyGILState_Release(g);
    }
    S->magic = 0;
    free(S);
    *FMUState = NULL;
    return fmi3OK;
}

#define HDR 72u
#define SER_VERSION 1u
#define STATE_TAG "SBCFMU3" /* with its NUL: 8 bytes */

/* the state's payload bytes (cached); GIL held */
static fmi3Status state_bytes(Instance *I, const char *fn, State *S, char **data, Py_ssize_t *n) {
    if (!S->bytes) {
        PyObject *res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_TOBYTES], S->py, NULL);
        fmi3Status s;
        if (res) py.Py_IncRef(res);
        s = finish(I, fn, res, SBC_R_VALUE);
        if (s > fmi3Warning) {
            if (res) py.Py_DecRef(res);
            return s;
        }
        S->bytes = res;
    }
    if (py.PyBytes_AsStringAndSize(S->bytes, data, n) != 0) {
        py.PyErr_Clear();
        py.Py_DecRef(S->bytes);
        S->bytes = NULL;
        logf_(I, fmi3Error, "%s: _fmu_state_to_bytes did not return bytes", fn);
        return fmi3Error;
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState FMUState, size_t *size) {
    PyGILState_STATE g;
    State *S;
    char *data;
    Py_ssize_t n = 0;
    fmi3Status s;
    BEGIN("fmi3SerializedFMUStateSize", P_ANY_BUT_FATAL);
    if (!size) {
        logf_(I, fmi3Error, "fmi3SerializedFMUStateSize: size is NULL");
        return settle(I, fmi3Error);
    }
    if ((s = check_state(I, "fmi3SerializedFMUStateSize", FMUState, &S)) != fmi3OK)
        return settle(I, s);
    g = py.PyGILState_Ensure();
    s = state_bytes(I, "fmi3SerializedFMUStateSize", S, &data, &n);
    py.PyGILState_Release(g);
    if (s == fmi3OK) *size = HDR + (size_t)n;
    return settle(I, s);
}

EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState FMUState,
                                        fmi3Byte serializedState[], size_t size) {
    PyGILState_STATE g;
    State *S;
    char *data, *p = (char *)serializedState;
    Py_ssize_t n = 0;
    fmi3Status s;
    BEGIN("fmi3SerializeFMUState", P_ANY_BUT_FATAL);
    if ((s = check_state(I, "fmi3SerializeFMUState", FMUState, &S)) != fmi3OK) return settle(I, s);
    if (!p) {
        logf_(I, fmi3Error, "fmi3SerializeFMUState: serializedState is NULL");
        return settle(I, fmi3Error);
    }
    g = py.PyGILState_Ensure();
    s = state_bytes(I, "fmi3SerializeFMUState", S, &data, &n);
    if (s == fmi3OK && size < HDR + (size_t)n) {
        logf_(I, fmi3Error, "fmi3SerializeFMUState: size %zu is smaller than the serialized "
              "state (%zu bytes, see fmi3SerializedFMUStateSize)", size, HDR + (size_t)n);
        s = fmi3Error;
    }
    if (s == fmi3OK) {
        memset(p, 0, HDR);
        sbc_putd(p + 24, S->time);
        sbc_putd(p + 32, S->last_ok);
        sbc_put32(p + 40, (uint32_t)S->phase);
        sbc_put32(p + 44, (uint32_t)S->flags);
        sbc_put32(p + 48, (uint32_t)S->last_step);
        sbc_state_header(p, STATE_TAG, SER_VERSION, HDR, S->guid_hash, data, (size_t)n);
    }
    py.PyGILState_Release(g);
    return settle(I, s);
}

EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serializedState[],
                                          size_t size, fmi3FMUState *FMUState) {
    PyGILState_STATE g;
    const char *p = (const char *)serializedState, *why;
    PyObject *b, *res = NULL;
    State *S;
    fmi3Status s;
    uint32_t phase = 0, flags = 0, last = 0;
    BEGIN("fmi3DeserializeFMUState", P_ANY_BUT_FATAL);
    why = !FMUState ? "NULL argument"
                    : sbc_state_check(p, size, STATE_TAG, SER_VERSION, HDR, I->s.guid_hash);
    if (!why) {
        phase = sbc_get32(p + 40);
        flags = sbc_get32(p + 44);
        last = sbc_get32(p + 48);
        if (!(phase & P_ANY_BUT_FATAL) || (phase & (phase - 1)) || flags > 7 ||
            last > fmi3Fatal || !isfinite(sbc_getd(p + 24)) || !isfinite(sbc_getd(p + 32)))
            why = "invalid header fields";
        else if (((flags & F_ME) != 0) != (I->me != 0))
            why = "state of the other interface (model exchange / co-simulation)";
    }
    if (why) {
        logf_(I, fmi3Error, "fmi3DeserializeFMUState: rejected %zu bytes: %s", size, why);
        return settle(I, fmi3Error);
    }
    g = py.PyGILState_Ensure();
    b = py.PyBytes_FromStringAndSize(p + HDR, (Py_ssize_t)(size - HDR));
    if (b) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_FROMBYTES], b, NULL);
    if (res) py.Py_IncRef(res);
    s = finish(I, "fmi3DeserializeFMUState", res, SBC_R_VALUE);
    if (s > fmi3Warning || !(S = calloc(1, sizeof *S))) {
        if (res) py.Py_DecRef(res);
        if (b) py.Py_DecRef(b);
        py.PyGILState_Release(g);
        return settle(I, s > fmi3Warning ? s : fmi3Error);
    }
    S->magic = STATE_MAGIC;
    S->guid_hash = I->s.guid_hash;
    S->py = res;
    S->bytes = b; /* the payload it was made from */
    S->time = sbc_getd(p + 24);
    S->last_ok = sbc_getd(p + 32);
    S->phase = (int)phase;
    S->flags = (int)flags;
    S->last_step = (fmi3Status)last;
    py.PyGILState_Release(g);
    *FMUState = S;
    return s;
}

/* ------------------------------------------------------- not provided */
EXPORT fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c,
                                                      fmi3ValueReference valueReference,
                                                      size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    return unsupported(c, "fmi3GetNumberOfVariableDependencies",
                       "dependencies are in the modelDescription's ModelStructure");
}

EXPORT fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                              size_t elementIndicesOfDependent[],
                                              fmi3ValueReference independents[],
                                              size_t elementIndicesOfIndependents[],
                                              fmi3DependencyKind dependencyKinds[],
                                              size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return unsupported(c, "fmi3GetVariableDependencies",
                       "dependencies are in the modelDescription's ModelStructure");
}

EXPORT fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                               size_t nUnknowns, const fmi3ValueReference knowns[],
                                               size_t nKnowns, const fmi3Float64 seed[],
                                               size_t nSeed, fmi3Float64 sensitivity[],
                                               size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(c, "fmi3GetDirectionalDerivative", "providesDirectionalDerivatives is false");
}

EXPORT fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                           size_t nUnknowns, const fmi3ValueReference knowns[],
                                           size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                           fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(c, "fmi3GetAdjointDerivative", "providesAdjointDerivatives is false");
}

EXPORT fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterConfigurationMode", "the FMU has no structural parameters");
}

EXPORT fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3ExitConfigurationMode", "the FMU has no structural parameters");
}

EXPORT fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                         fmi3Float64 intervals[],
                                         fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    return unsupported(c, "fmi3GetIntervalDecimal", "the FMU has no clocks");
}

EXPORT fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                          fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                          fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    return unsupported(c, "fmi3GetIntervalFraction", "the FMU has no clocks");
}

EXPORT fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                      fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    return unsupported(c, "fmi3GetShiftDecimal", "the FMU has no clocks");
}

EXPORT fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                       fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return unsupported(c, "fmi3GetShiftFraction", "the FMU has no clocks");
}

EXPORT fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                         const fmi3Float64 intervals[]) {
    (void)vr; (void)nvr; (void)intervals;
    return unsupported(c, "fmi3SetIntervalDecimal", "the FMU has no clocks");
}

EXPORT fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                          const fmi3UInt64 counters[],
                                          const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return unsupported(c, "fmi3SetIntervalFraction", "the FMU has no clocks");
}

EXPORT fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                      const fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    return unsupported(c, "fmi3SetShiftDecimal", "the FMU has no clocks");
}

EXPORT fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                       const fmi3UInt64 counters[],
                                       const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return unsupported(c, "fmi3SetShiftFraction", "the FMU has no clocks");
}

EXPORT fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    return unsupported(c, "fmi3EvaluateDiscreteStates", "the FMU has no clocks");
}
