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
 *     fmi3_get_output_derivatives_into(vrs, orders, values)   fmi3GetOutputDerivatives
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
 *   0 "SBCFMU3\0"  8 u32 version=2  12 u32 header size=72  16 u64 FNV-1a(token)
 *   24 f64 time  32 f64 last successful time  40 u32 state  44 u32 flags (1 ME,
 *   2 gave up)  48 u32 last doStep status  52 u32 0 (checked)
 *   56 u64 payload size  64 u64 FNV-1a(bytes 0..63, payload)  72 payload = _fmu_state_to_bytes
 * Truncated, foreign or corrupted bytes are rejected with fmi3Error before Python
 * sees the payload.
 *
 * Build: cc -O2 -fPIC -shared -fvisibility=hidden -Wall -Wextra -I<dir> -o X.so fmi3.c
 * sbc_native.c -ldl -lpthread, <dir> holding sbc_helpers_text.h (fmus.native.helper_header:
 * fmus/native/helpers.py as a C string)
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
/* the XML elements of the T_* codes (helpers.describe3 maps Enumeration to Int64) */
static const char *const type_tags[T_COUNT] = {
    "Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64",
    "UInt64", "Boolean", "String", "Binary", "Clock"};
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
    N_FGETX, N_FSETX, N_FDERIV, N_FDOUT, N_COUNT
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
    "fmi3_set_continuous_states_from", "fmi3_get_continuous_state_derivatives_into",
    "fmi3_get_output_derivatives_into"};
static PyObject *names[N_COUNT];

/* ----------------------------------------------------------------- instance */
enum { P_INSTANTIATED = 1, P_INIT = 2, P_EVENT = 4, P_STEP = 8, P_CONTINUOUS = 16,
       P_TERMINATED = 32, P_ERROR = SBC_PH_ERROR, P_FATAL = SBC_PH_FATAL };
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
/* fast-protocol methods, in the order of method_names from N_FGET_F64: fast[F_x] says
 * the slave has the method names[FAST_NAME(F_x)] */
enum { F_GET_F64, F_GET_I32, F_SET_F64, F_SET_I32, F_GET_STATES, F_SET_STATES,
       F_GET_DERIVATIVES, F_GET_OUTPUT_DERIVATIVES, F_COUNT };
#define FAST_NAME(f) (N_FGET_F64 + (f))
typedef char fast_order_matches_names[N_COUNT - N_FGET_F64 == F_COUNT ? 1 : -1];
enum { F_ME = 1, F_GAVE_UP = 2 };

typedef struct {
    uint32_t magic;
    SbcSlave s;
    int me, event_mode_used;         /* the interface this instance serves */
    int phase;
    int fast[F_COUNT]; /* the slave has the fast-protocol method (F_*) */
    SbcClock k;                      /* time, last successful time, discarded steps */
    Var *vars;
    size_t nvars, n_states, n_indicators;
} Instance;


#define logf_(I, ...) sbc_log(&(I)->s, __VA_ARGS__)
#define finish(I, fn, res, kind) ((fmi3Status)sbc_finish(&(I)->s, fn, res, kind))

static void emit3(const SbcSlave *s, int status, const char *category, const char *msg) {
    ((fmi3LogMessageCallback)s->logger)(s->env, (fmi3Status)status, category, msg);
}

/* names of the states P_* by bit */
static const char *const phase_names[] = {"Instantiated", "Initialization Mode", "Event Mode",
                                          "Step Mode", "Continuous-Time Mode", "Terminated"};
#define phase_name(ph) sbc_phase_name(phase_names, 6, ph)
#define settle(I, st) ((fmi3Status)sbc_settle(&(I)->phase, (int)(st)))
#define as_instance(c) ((Instance *)sbc_instance(c, INSTANCE_MAGIC))

/* what the shared layer needs to know of this binary (sbc_native.h SbcBinary) */
static void state_fields(const void *inst, uint32_t f[3]);
static void restore_fields(void *inst, const SbcState *S);
static const char *fields_problem(const void *inst, const uint32_t f[3]);
static const char *machine(const void *inst) {
    return ((const Instance *)inst)->me ? "model-exchange" : "co-simulation";
}
#define STATE_TAG "SBCFMU3" /* with its NUL: 8 bytes */
static const SbcBinary BINARY = {
    .magic = INSTANCE_MAGIC, .slave_at = offsetof(Instance, s),
    .phase_at = offsetof(Instance, phase), .clock_at = offsetof(Instance, k),
    .phase_names = phase_names, .n_phases = sizeof phase_names / sizeof *phase_names,
    .machine = machine, .names = names, .get_state = N_GETSTATE, .set_state = N_SETSTATE,
    .to_bytes = N_TOBYTES, .from_bytes = N_FROMBYTES, .any_phase = P_ANY_BUT_FATAL,
    .state_tag = STATE_TAG, .state_fields = state_fields, .restore_fields = restore_fields,
    .fields_problem = fields_problem};

/* the start of every instance function: the instance, or NULL and *st to return */
static Instance *begin(fmi3Instance c, const char *fn, int mask, fmi3Status *st) {
    int status;
    Instance *I = sbc_begin(&BINARY, c, fn, mask, &status);
    *st = (fmi3Status)status;
    return I;
}

/* the interface check of model-exchange-only and co-simulation-only functions */
static fmi3Status need_interface(Instance *I, const char *fn, int me) {
    if (I->me == me) return fmi3OK;
    logf_(I, fmi3Error, "%s: a %s function, this instance is %s", fn,
          me ? "model-exchange" : "co-simulation",
          I->me ? "fmi3InstantiateModelExchange's" : "fmi3InstantiateCoSimulation's");
    return settle(I, fmi3Error);
}

static fmi3Status unsupported(fmi3Instance c, const char *fn, const char *why) {
    fmi3Status st_;
    Instance *I = begin(c, fn, P_ANY_BUT_FATAL, &st_);
    if (!I) return st_;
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
    sbc_drop_all(f, 8);
    return rc;
}

/* the slave object was (re)installed; GIL held */
static void adopted(void *inst) {
    Instance *I = inst;
    sbc_has_methods(I->s.obj, method_names + FAST_NAME(0), F_COUNT, I->fast);
    I->phase = P_INSTANTIATED;
    I->k.gave_up = 0;
    I->k.last_step = fmi3OK;
    I->k.time = I->k.last_ok = 0.0;
}

static void free_instance_memory(Instance *I) {
    size_t i;
    for (i = 0; i < I->nvars; i++) free(I->vars[i].name);
    free(I->vars);
    sbc_free_memory(&I->s);
    sbc_clear_magic(&I->magic);
    free(I);
}

static Instance *instantiate(const char *fn, int me, fmi3String instanceName, fmi3String token,
                             fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                             fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
                             int event_mode_used, const char *refuse) {
    SbcStart spec = {
        .fn = fn, .refuse = refuse, .location = resourcePath, .decode = sbc_native_path,
        .token = token, .describe = &sbc_h_describe3, .type_tags = type_tags,
        .n_types = T_COUNT,
        .pattern = "^class\\s+(\\w+)\\s*\\(([^)]*\\bFmi3Slave(?:Base)?\\b[^)]*)\\)\\s*:",
        .method_names = method_names, .n_methods = N_COUNT, .names = names,
        .take = take_description, .adopted = adopted};
    Instance *I = calloc(1, sizeof *I);
    if (!I) return NULL;
    I->magic = INSTANCE_MAGIC;
    I->me = me;
    I->event_mode_used = event_mode_used;
    if (sbc_start(&I->s, I, &spec, instanceName, (void *)logMessage, env, emit3, 3, loggingOn,
                  visible) != 0 ||
        sbc_live_add(I, SBC_LIVE_INSTANCE) != 0) {
        if (I->s.obj) sbc_release(&I->s);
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
    Instance *I = c;
    if (!sbc_live_remove(c, SBC_LIVE_INSTANCE)) return; /* NULL, freed or not ours: ignored */
    sbc_release(&I->s);
    free_instance_memory(I);
}

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                                      const fmi3String categories[]) {
    fmi3Status st_;
    Instance *I = begin(c, "fmi3SetDebugLogging", P_ANY_BUT_FATAL, &st_);
    if (!I) return st_;
    return settle(I, (fmi3Status)sbc_set_debug_logging(&I->s, "fmi3SetDebugLogging", loggingOn,
                                                       nCategories, categories));
}

/* obj.<name>(x) -> status; GIL taken */
static fmi3Status call_with_float(Instance *I, const char *fn, int name, double x) {
    PyGILState_STATE g = py.PyGILState_Ensure();
    PyObject *a = py.PyFloat_FromDouble(x), *res = NULL;
    fmi3Status s;
    if (a) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[name], a, NULL);
    s = finish(I, fn, res, SBC_R_PLAIN);
    sbc_drop(a);
    py.PyGILState_Release(g);
    return s;
}

EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                              fmi3Float64 tolerance, fmi3Float64 startTime,
                                              fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    fmi3Status s;
    fmi3Status st_;
    Instance *I = begin(c, "fmi3EnterInitializationMode", P_INSTANTIATED, &st_);
    if (!I) return st_;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime)) ||
        (toleranceDefined && !(tolerance > 0.0))) {
        logf_(I, fmi3Error, "fmi3EnterInitializationMode: invalid startTime %.17g, stopTime "
              "%.17g or tolerance %.17g", startTime, stopTime, tolerance);
        return settle(I, fmi3Error);
    }
    s = call_with_float(I, "fmi3EnterInitializationMode (setup_experiment)", N_SETUP, startTime);
    if (s <= fmi3Warning) {
        fmi3Status s2 = (fmi3Status)sbc_call0(&I->s, "fmi3EnterInitializationMode", names[N_ENTER]);
        s = s2 > s ? s2 : s;
    }
    if (s <= fmi3Warning) {
        I->phase = P_INIT;
        I->k.time = I->k.last_ok = startTime;
    }
    return settle(I, s);
}

EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    fmi3Status s;
    fmi3Status st_;
    Instance *I = begin(c, "fmi3ExitInitializationMode", P_INIT, &st_);
    if (!I) return st_;
    s = (fmi3Status)sbc_call0(&I->s, "fmi3ExitInitializationMode", names[N_EXIT]);
    if (s <= fmi3Warning) I->phase = I->me ? P_EVENT : P_STEP;
    return settle(I, s);
}

EXPORT fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    fmi3Status s;
    fmi3Status st_;
    Instance *I = begin(c, "fmi3EnterEventMode", P_CONTINUOUS | P_STEP, &st_);
    if (!I) return st_;
    if ((s = need_interface(I, "fmi3EnterEventMode", 1)) != fmi3OK) return s;
    I->phase = P_EVENT;
    return fmi3OK;
}

EXPORT fmi3Status fmi3Terminate(fmi3Instance c) {
    fmi3Status s;
    Instance *J = as_instance(c);
    if (J && !sbc_python_alive() && (J->phase & (P_STEP | P_EVENT | P_CONTINUOUS))) {
        J->phase = P_TERMINATED;          /* as fmi2Terminate at interpreter shutdown */
        logf_(J, fmi3Warning, "fmi3Terminate: the Python interpreter is shutting down; "
              "terminated without calling the slave's terminate()");
        return fmi3Warning;
    }
    fmi3Status st_;
    Instance *I = begin(c, "fmi3Terminate", P_STEP | P_EVENT | P_CONTINUOUS, &st_);
    if (!I) return st_;
    s = (fmi3Status)sbc_call0(&I->s, "fmi3Terminate", names[N_TERMINATE]);
    if (s <= fmi3Warning) I->phase = P_TERMINATED;
    return settle(I, s);
}

EXPORT fmi3Status fmi3Reset(fmi3Instance c) {
    fmi3Status st_;
    Instance *I = begin(c, "fmi3Reset", P_ANY_BUT_FATAL, &st_);
    if (!I) return st_;
    return settle(I, (fmi3Status)sbc_reset(&I->s, "fmi3Reset", adopted, I));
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
    if (nvr && accessor[type] < 0) {
        logf_(I, fmi3Error, "%s: pythonfmu3 slaves have no %s accessor", fn, type_names[type]);
        return fmi3Error;
    }
    for (i = 0; setting && (type == T_STR || type == T_BIN) && i < nValues; i++)
        if (!((const void *const *)values)[i]) {
            logf_(I, fmi3Error, "%s: values[%zu] is NULL", fn, i);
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
static int store(int type, PyObject *x, void *values, size_t i, char **strs) {
    PyObject *ix;
    long long v;
    int rc;
    switch (type) {
    case T_F64:
        ((double *)values)[i] = py.PyFloat_AsDouble(x);
        return py.PyErr_Occurred() ? -1 : 0;
    case T_BOOL: {
        int t = py.PyObject_IsTrue(x);
        ((bool *)values)[i] = t > 0;
        return t < 0 ? -1 : 0;
    }
    case T_STR: /* an owned copy in the instance's string slots (strs) */
        if (!py.PyUnicode_AsUTF8AndSize(x, NULL)) return -1;
        ((const char **)values)[i] = strs[i] = sbc_utf8_copy(x);
        return strs[i] ? 0 : -1;
    default: /* Int32, Int64, UInt64 (pythonfmu3 wraps UInt64 in ctypes.c_uint64) */
        ix = py.PyNumber_Index(x);
        if (!ix && type == T_U64) {
            PyObject *val = py.PyObject_GetAttrString(x, "value");
            py.PyErr_Clear();
            ix = val ? py.PyNumber_Index(val) : NULL;
            sbc_drop(val);
        }
        if (!ix) return -1;
        if (type == T_I32) {
            rc = sbc_int_in(ix, INT32_MIN, INT32_MAX, "fmi3Int32", &v);
            if (rc == 0) ((int32_t *)values)[i] = (int32_t)v;
            sbc_drop(ix);
            return rc;
        }
        if (type == T_I64) ((int64_t *)values)[i] = (int64_t)py.PyLong_AsLongLong(ix);
        else ((uint64_t *)values)[i] = (uint64_t)py.PyLong_AsUnsignedLongLong(ix);
        sbc_drop(ix);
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
        sbc_keep(b);
        return b;
    }
    default: return py.PyUnicode_FromString(((const char *const *)values)[i]);
    }
}

/* fmi3Get<Type> (setting = 0) and fmi3Set<Type> (setting = 1) */
static fmi3Status access(fmi3Instance c, const char *fn, int type, const fmi3ValueReference vr[],
                         size_t nvr, void *values, size_t nValues, int setting) {
    PyGILState_STATE g;
    PyObject *vrs, *vals = NULL, *res = NULL;
    Py_ssize_t n = 0;
    fmi3Status s;
    size_t i;
    int fast = type == T_F64 ? (setting ? F_SET_F64 : F_GET_F64)
             : type == T_I32 ? (setting ? F_SET_I32 : F_GET_I32) : -1;
    fmi3Status st_;
    Instance *I = begin(c, fn, setting ? P_SETTABLE : P_GETTABLE, &st_);
    if (!I) return st_;
    if ((s = check_refs(I, fn, type, vr, nvr, values, nValues, setting)) != fmi3OK || nvr == 0)
        return settle(I, s);
    g = py.PyGILState_Ensure();
    if (fast >= 0 && I->fast[fast]) {
        s = (fmi3Status)sbc_fast_call(&I->s, fn, names[FAST_NAME(fast)],
                                      vr, nvr * sizeof *vr, values, nValues * width(type),
                                      !setting);
        py.PyGILState_Release(g);
        return settle(I, s);
    }
    vrs = sbc_uint_list(vr, nvr);
    if (setting && vrs) { /* set_<type>(vrs, values) */
        vals = py.PyList_New((Py_ssize_t)nValues);
        for (i = 0; vals && i < nValues; i++) {
            PyObject *x = load(type, values, i);
            if (!x || py.PyList_SetItem(vals, (Py_ssize_t)i, x) != 0) {
                sbc_clear(&vals);
            }
        }
        if (vals)
            res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_SET0 + accessor[type]], vrs,
                                                vals, NULL);
    } else if (vrs) { /* values = get_<type>(vrs) */
        res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_GET0 + accessor[type]], vrs, NULL);
        if (res && (n = py.PySequence_Size(res)) != (Py_ssize_t)nValues) {
            if (n < 0) py.PyErr_Clear();
            sbc_clear(&res);
            sbc_drain_log(&I->s);
            logf_(I, fmi3Error, "%s: the slave returned %zd values for %zu elements", fn,
                  (ssize_t)n, nValues);
            s = fmi3Error;
        }
        if (res && type == T_STR && !sbc_string_slots(&I->s, nValues)) {
            sbc_drop(res); /* strings valid until the next fmi3GetString */
            res = NULL;
            logf_(I, fmi3Error, "%s: out of memory", fn);
            s = fmi3Error;
        }
        for (i = 0; res && i < nValues; i++) {
            PyObject *x = py.PySequence_GetItem(res, (Py_ssize_t)i);
            int bad = !x || store(type, x, values, i, I->s.strs) != 0;
            sbc_drop(x);
            if (bad) {
                sbc_clear(&res); /* -> exception path in finish */
            }
        }
    }
    sbc_drop(vrs);
    sbc_drop(vals);
    if (s == fmi3OK) s = finish(I, fn, res, setting ? SBC_R_PLAIN : SBC_R_VALUE);
    py.PyGILState_Release(g);
    return settle(I, s);
}

#define ACCESSORS(Name, code, ctype)                                                          \
    EXPORT fmi3Status fmi3Get##Name(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                                    ctype values[], size_t nValues) {                          \
        return access(c, "fmi3Get" #Name, code, vr, nvr, (void *)values, nValues, 0);        \
    }                                                                                          \
    EXPORT fmi3Status fmi3Set##Name(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, \
                                    const ctype values[], size_t nValues) {                    \
        return access(c, "fmi3Set" #Name, code, vr, nvr, (void *)values, nValues, 1);        \
    }
#define TYPES(X)                                                                          \
    X(Float32, T_F32, fmi3Float32) X(Float64, T_F64, fmi3Float64) X(Int8, T_I8, fmi3Int8)       \
    X(UInt8, T_U8, fmi3UInt8) X(Int16, T_I16, fmi3Int16) X(UInt16, T_U16, fmi3UInt16)           \
    X(Int32, T_I32, fmi3Int32) X(UInt32, T_U32, fmi3UInt32) X(Int64, T_I64, fmi3Int64)          \
    X(UInt64, T_U64, fmi3UInt64) X(Boolean, T_BOOL, fmi3Boolean) X(String, T_STR, fmi3String)
TYPES(ACCESSORS)

EXPORT fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    fmi3Status st_;
    Instance *I = begin(c, "fmi3GetBinary", P_GETTABLE, &st_);
    if (!I) return st_;
    (void)valueSizes;
    return settle(I, check_refs(I, "fmi3GetBinary", T_BIN, vr, nvr, values, nValues, 0));
}

EXPORT fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const size_t valueSizes[], const fmi3Binary values[],
                                size_t nValues) {
    fmi3Status st_;
    Instance *I = begin(c, "fmi3SetBinary", P_SETTABLE, &st_);
    if (!I) return st_;
    (void)valueSizes;
    return settle(I, check_refs(I, "fmi3SetBinary", T_BIN, vr, nvr, values, nValues, 1));
}

/* fmi3GetOutputDerivatives (FMI 3.0 4.1.2): continuous Float64 outputs, orders >= 1 (the
 * slave checks its maxOutputDerivativeOrder), nValues = the sum of the listed variables'
 * sizes (a reference repeated for each order); forwarded to the slave's
 * fmi3_get_output_derivatives_into(vrs, orders, values) (fast array protocol; orders is a
 * view over the host's fmi3Int32 array).  A slave without it: fmi3Error. */
EXPORT fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[],
                                           size_t nvr, const fmi3Int32 orders[],
                                           fmi3Float64 values[], size_t nValues) {
    static const char fn[] = "fmi3GetOutputDerivatives";
    PyGILState_STATE g;
    fmi3Status s;
    size_t i;
    Instance *I = begin(c, fn, P_GETTABLE, &s);
    if (!I || (s = need_interface(I, fn, 0)) != fmi3OK) return s;
    if (!I->fast[F_GET_OUTPUT_DERIVATIVES]) {
        logf_(I, fmi3Error, "%s: not supported by this FMU (maxOutputDerivativeOrder is 0)", fn);
        return settle(I, fmi3Error);
    }
    if ((s = check_refs(I, fn, T_F64, vr, nvr, values, nValues, 0)) != fmi3OK)
        return settle(I, s);
    if (nvr && !orders) {
        logf_(I, fmi3Error, "%s: orders is NULL with nValueReferences = %zu", fn, nvr);
        return settle(I, fmi3Error);
    }
    for (i = 0; i < nvr; i++) {
        const Var *v = &I->vars[vr[i]];
        if (v->causality != C_OUTPUT || v->variability != V_CONTINUOUS || orders[i] < 1) {
            logf_(I, fmi3Error, "%s: variable '%s' (value reference %u) with order %d: "
                  "derivatives of order >= 1 of continuous outputs only", fn, v->name, vr[i],
                  (int)orders[i]);
            return settle(I, fmi3Error);
        }
    }
    if (nvr == 0) return fmi3OK;
    g = py.PyGILState_Ensure();
    s = (fmi3Status)sbc_fast_call_orders(&I->s, fn, names[FAST_NAME(F_GET_OUTPUT_DERIVATIVES)],
                                         vr, nvr * sizeof *vr,
                                         orders, nvr * sizeof *orders, values,
                                         nValues * sizeof *values, 1);
    py.PyGILState_Release(g);
    return settle(I, s);
}

/* ------------------------------------------------------------ model exchange */

EXPORT fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    fmi3Status st_;
    Instance *I = begin(c, "fmi3EnterContinuousTimeMode", P_EVENT, &st_);
    if (!I) return st_;
    if ((st_ = need_interface(I, "fmi3EnterContinuousTimeMode", 1)) != fmi3OK) return st_;
    I->phase = P_CONTINUOUS;
    return fmi3OK;
}

EXPORT fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c,
                                              fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                              fmi3Boolean *enterEventMode,
                                              fmi3Boolean *terminateSimulation) {
    fmi3Status st_;
    Instance *I = begin(c, "fmi3CompletedIntegratorStep", P_CONTINUOUS, &st_);
    if (!I) return st_;
    if ((st_ = need_interface(I, "fmi3CompletedIntegratorStep", 1)) != fmi3OK) return st_;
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
    fmi3Status s;
    fmi3Status st_;
    Instance *I = begin(c, "fmi3SetTime", P_EVENT | P_CONTINUOUS, &st_);
    if (!I) return st_;
    if ((st_ = need_interface(I, "fmi3SetTime", 1)) != fmi3OK) return st_;
    if (!isfinite(time)) {
        logf_(I, fmi3Error, "fmi3SetTime: time %.17g is not finite", time);
        return settle(I, fmi3Error);
    }
    s = call_with_float(I, "fmi3SetTime", N_SETTIME, time);
    if (s <= fmi3Warning) I->k.time = time;
    return settle(I, s);
}

/* the model-exchange array functions: a float64 array method of the slave (fast view
 * protocol where the slave has it, else list in / list out) */
enum { A_GETX, A_SETX, A_DERIV, A_INDICATORS, A_NOMINALS };
static fmi3Status me_array(fmi3Instance c, const char *fn, int what, double *values, size_t n) {
    static const int masks[] = {P_EVALUATE, P_CONTINUOUS, P_EVALUATE, P_EVALUATE, P_EVALUATE};
    static const int fast_of[] = {F_GET_STATES, F_SET_STATES, F_GET_DERIVATIVES, -1, -1};
    static const int slow_names[] = {N_GETX, N_SETX, N_DERIV, N_INDICATORS, N_NOMINALS};
    PyGILState_STATE g;
    PyObject *res = NULL, *arg = NULL;
    size_t expected, i;
    fmi3Status st_;
    Instance *I = begin(c, fn, masks[what], &st_);
    if (!I) return st_;
    if ((st_ = need_interface(I, fn, 1)) != fmi3OK) return st_;
    expected = what == A_INDICATORS ? I->n_indicators : I->n_states;
    if (n != expected || (n && !values)) {
        logf_(I, fmi3Error, "%s: the array has %zu elements%s, the FMU has %zu", fn, n,
              values ? "" : " at NULL", expected);
        return settle(I, fmi3Error);
    }
    if (!n) return fmi3OK;
    g = py.PyGILState_Ensure();
    if (fast_of[what] >= 0 && I->fast[fast_of[what]]) { /* A_GETX, A_SETX, A_DERIV */
        st_ = (fmi3Status)sbc_fast_call(&I->s, fn, names[FAST_NAME(fast_of[what])], NULL, 0, values,
                                        n * 8, what != A_SETX);
    } else if (what == A_SETX) {
        arg = py.PyList_New((Py_ssize_t)n);
        for (i = 0; arg && i < n; i++) {
            PyObject *x = py.PyFloat_FromDouble(values[i]);
            if (!x || py.PyList_SetItem(arg, (Py_ssize_t)i, x) != 0) {
                sbc_clear(&arg);
            }
        }
        if (arg) res = py.PyObject_CallMethodObjArgs(I->s.obj, names[N_SETX], arg, NULL);
        st_ = finish(I, fn, res, SBC_R_PLAIN);
    } else {
        if (what == A_NOMINALS) arg = py.PyLong_FromUnsignedLong((unsigned long)n);
        if (what != A_NOMINALS || arg)
            res = py.PyObject_CallMethodObjArgs(I->s.obj, names[slow_names[what]], arg, NULL);
        st_ = (fmi3Status)sbc_read_doubles(&I->s, fn, res, values, n);
    }
    sbc_drop(arg);
    py.PyGILState_Release(g);
    return settle(I, st_);
}

#define ME_ARRAY(Name, what, qualifier)                                                   \
    EXPORT fmi3Status fmi3##Name(fmi3Instance c, qualifier fmi3Float64 values[], size_t n) { \
        return me_array(c, "fmi3" #Name, what, (double *)values, n);                       \
    }
ME_ARRAY(SetContinuousStates, A_SETX, const)
ME_ARRAY(GetContinuousStates, A_GETX, )
ME_ARRAY(GetContinuousStateDerivatives, A_DERIV, )
ME_ARRAY(GetEventIndicators, A_INDICATORS, )
ME_ARRAY(GetNominalsOfContinuousStates, A_NOMINALS, )

EXPORT fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *nEventIndicators) {
    fmi3Status st_;
    Instance *I = begin(c, "fmi3GetNumberOfEventIndicators", P_ANY_BUT_FATAL, &st_);
    if (!I) return st_;
    if (!nEventIndicators) return settle(I, fmi3Error);
    *nEventIndicators = I->n_indicators;
    return fmi3OK;
}

EXPORT fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nContinuousStates) {
    fmi3Status st_;
    Instance *I = begin(c, "fmi3GetNumberOfContinuousStates", P_ANY_BUT_FATAL, &st_);
    if (!I) return st_;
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
        sbc_drop(v);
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
    fmi3Status st_;
    Instance *I = begin(c, "fmi3UpdateDiscreteStates", P_EVENT, &st_);
    if (!I) return st_;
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
        sbc_clear(&res);
    }
    if (res && f[4]) {
        PyObject *t = py.PyObject_GetAttrString(res, "nextEventTime");
        next = t ? py.PyFloat_AsDouble(t) : NAN;
        sbc_drop(t);
        if (py.PyErr_Occurred()) {
            sbc_clear(&res);
        }
    }
    s = finish(I, "fmi3UpdateDiscreteStates", res, SBC_R_VALUE);
    py.PyGILState_Release(g);
    if (s <= fmi3Warning && f[4] && !(isfinite(next) && next >= I->k.time)) {
        logf_(I, fmi3Error, "fmi3UpdateDiscreteStates: nextEventTime %.17g is not a finite time "
              ">= %.17g", next, I->k.time);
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
    fmi3Status s;
    int term = 0;
    fmi3Status st_;
    Instance *I = begin(c, "fmi3DoStep", P_STEP, &st_);
    if (!I) return st_;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        logf_(I, fmi3Error, "fmi3DoStep: an output argument is NULL");
        return settle(I, fmi3Error);
    }
    s = (fmi3Status)sbc_do_step(&I->s, &I->k, "fmi3DoStep", names[N_DOSTEP],
                                currentCommunicationPoint, communicationStepSize,
                                "terminateSimulation", &term);
    *eventHandlingNeeded = *earlyReturn = false; /* no event mode, never early */
    *lastSuccessfulTime = I->k.last_ok;
    *terminateSimulation = (s == fmi3Discard && I->k.gave_up) || term > 0;
    return settle(I, s);
}

/* ------------------------------------------------------------ FMU state */
/* SbcState fields: state-machine state, flags (F_*), last doStep status */
static void state_fields(const void *inst, uint32_t f[3]) {
    const Instance *I = inst;
    f[0] = (uint32_t)I->phase;
    f[1] = (uint32_t)((I->me ? F_ME : 0) | (I->k.gave_up ? F_GAVE_UP : 0));
    f[2] = (uint32_t)I->k.last_step;
}

static void restore_fields(void *inst, const SbcState *S) {
    Instance *I = inst;
    I->phase = (int)S->f[0];
    I->k.gave_up = (S->f[1] & F_GAVE_UP) != 0;
    I->k.last_step = (int)S->f[2];
}

static const char *fields_problem(const void *inst, const uint32_t f[3]) {
    const Instance *I = inst;
    if (!(f[0] & P_ANY_BUT_FATAL) || (f[0] & (f[0] - 1)) || f[1] > 3 || f[2] > fmi3Fatal)
        return "invalid header fields";
    if (((f[1] & F_ME) != 0) != (I->me != 0))
        return "a state of the other interface (model exchange / co-simulation)";
    return NULL;
}

SBC_FMU_STATE_EXPORTS(fmi3Status, fmi3Instance, fmi3FMUState, fmi3Byte, &BINARY, fmi3GetFMUState,
                      fmi3SetFMUState, fmi3FreeFMUState, fmi3SerializedFMUStateSize,
                      fmi3SerializeFMUState, fmi3DeserializeFMUState)

/* ------------------------------------------------------- not provided */
#define NOT_PROVIDED(Name, why, ...)                              \
    EXPORT fmi3Status fmi3##Name(fmi3Instance c, __VA_ARGS__) {    \
        return unsupported(c, "fmi3" #Name, why);                 \
    }
/* their arguments are unused by contract: the call is refused whatever they are */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#define NO_DEPENDENCIES "dependencies are in the modelDescription's ModelStructure"
#define NO_CLOCKS "the FMU has no clocks"
NOT_PROVIDED(GetNumberOfVariableDependencies, NO_DEPENDENCIES, fmi3ValueReference valueReference,
             size_t *nDependencies)
NOT_PROVIDED(GetVariableDependencies, NO_DEPENDENCIES, fmi3ValueReference dependent,
             size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
             size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
             size_t nDependencies)
NOT_PROVIDED(GetDirectionalDerivative, "providesDirectionalDerivatives is false",
             const fmi3ValueReference unknowns[], size_t nUnknowns,
             const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
             size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
NOT_PROVIDED(GetAdjointDerivative, "providesAdjointDerivatives is false",
             const fmi3ValueReference unknowns[], size_t nUnknowns,
             const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
             size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
NOT_PROVIDED(ActivateModelPartition, "no scheduled execution", fmi3ValueReference clockReference,
             fmi3Float64 activationTime)
NOT_PROVIDED(GetClock, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[])
NOT_PROVIDED(SetClock, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
             const fmi3Clock values[])
NOT_PROVIDED(GetIntervalDecimal, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
             fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
NOT_PROVIDED(GetIntervalFraction, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
             fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[])
NOT_PROVIDED(GetShiftDecimal, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
             fmi3Float64 shifts[])
NOT_PROVIDED(GetShiftFraction, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
             fmi3UInt64 counters[], fmi3UInt64 resolutions[])
NOT_PROVIDED(SetIntervalDecimal, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
             const fmi3Float64 intervals[])
NOT_PROVIDED(SetIntervalFraction, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
             const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
NOT_PROVIDED(SetShiftDecimal, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
             const fmi3Float64 shifts[])
NOT_PROVIDED(SetShiftFraction, NO_CLOCKS, const fmi3ValueReference vr[], size_t nvr,
             const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
#pragma GCC diagnostic pop

EXPORT fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterConfigurationMode", "the FMU has no structural parameters");
}

EXPORT fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3ExitConfigurationMode", "the FMU has no structural parameters");
}

EXPORT fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    return unsupported(c, "fmi3EvaluateDiscreteStates", NO_CLOCKS);
}
