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
 * Otherwise the libpython the FMU was built with (SBC_LIBPYTHON, overridable by
 * the environment variable SBCONTROL_LIBPYTHON; then the soname) is dlopen'ed
 * RTLD_GLOBAL and initialized (home SBC_PYTHONHOME unless PYTHONHOME is set,
 * plus the build's site directories SBC_SITE_DIRS), so a native host needs no
 * LD_PRELOAD and no environment.  The interpreter is never finalized (no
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
 *   0 "SBCFMU2\0"  8 u32 version=1  12 u32 header size=72  16 u64 FNV-1a(GUID)
 *   24 f64 time  32 f64 last successful time  40 u32 phase  44 u32 terminated
 *   48 u32 last doStep status  52 u32 0  56 u64 payload size  64 u64 FNV-1a(payload)
 *   72 payload = _fmu_state_to_bytes(state)
 * Truncated, foreign or corrupted bytes are rejected with fmi2Error before
 * Python sees the payload.
 *
 * fmuResourceLocation is decoded as an RFC 8089 file URI (file:///p, file:/p,
 * file://localhost/p, percent escapes; '+' is literal); failures return NULL
 * with a logged message.
 *
 * Build: cc -O2 -fPIC -shared -fvisibility=hidden -o X.so fmi2_cs.c -ldl -lpthread
 * (fmus/native/__init__.py: compile_binary / install_into_fmu).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <wchar.h>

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

#define EXPORT __attribute__((visibility("default")))

#ifndef SBC_LIBPYTHON
#define SBC_LIBPYTHON ""
#endif
#ifndef SBC_LIBPYTHON_SONAME
#define SBC_LIBPYTHON_SONAME ""
#endif
#ifndef SBC_PYTHONHOME
#define SBC_PYTHONHOME ""
#endif
#ifndef SBC_SITE_DIRS
#define SBC_SITE_DIRS ""
#endif
#define SBC_VERSION "sbcontrol-fmi2-native 1"

EXPORT const char sbcontrol_fmi2_native_version[] = SBC_VERSION;

/* --------------------------------------------------- Python C API via dlsym */
typedef struct _object PyObject;
typedef ssize_t Py_ssize_t;
typedef int PyGILState_STATE;
#define PY_FILE_INPUT 257
#define PYBUF_READ 0x100
#define PYBUF_WRITE 0x200

static struct {
    int (*Py_IsInitialized)(void);
    void (*Py_InitializeEx)(int);
    void *(*PyEval_SaveThread)(void);
    PyGILState_STATE (*PyGILState_Ensure)(void);
    void (*PyGILState_Release)(PyGILState_STATE);
    void (*Py_IncRef)(PyObject *);
    void (*Py_DecRef)(PyObject *);
    PyObject *(*PyErr_Occurred)(void);
    void (*PyErr_Fetch)(PyObject **, PyObject **, PyObject **);
    void (*PyErr_NormalizeException)(PyObject **, PyObject **, PyObject **);
    void (*PyErr_Clear)(void);
    PyObject *(*PyImport_ImportModule)(const char *);
    PyObject *(*PyImport_AddModule)(const char *);
    PyObject *(*PyModule_GetDict)(PyObject *);
    PyObject *(*PyObject_GetAttrString)(PyObject *, const char *);
    int (*PyObject_HasAttrString)(PyObject *, const char *);
    PyObject *(*PyObject_Call)(PyObject *, PyObject *, PyObject *);
    PyObject *(*PyObject_CallMethodObjArgs)(PyObject *, PyObject *, ...);
    PyObject *(*PyObject_CallFunctionObjArgs)(PyObject *, ...);
    PyObject *(*PyObject_Str)(PyObject *);
    int (*PyObject_IsTrue)(PyObject *);
    PyObject *(*PyUnicode_FromString)(const char *);
    PyObject *(*PyUnicode_InternFromString)(const char *);
    const char *(*PyUnicode_AsUTF8AndSize)(PyObject *, Py_ssize_t *);
    PyObject *(*PyFloat_FromDouble)(double);
    double (*PyFloat_AsDouble)(PyObject *);
    PyObject *(*PyLong_FromLong)(long);
    PyObject *(*PyLong_FromUnsignedLong)(unsigned long);
    long (*PyLong_AsLong)(PyObject *);
    PyObject *(*PyNumber_Index)(PyObject *);
    PyObject *(*PyList_New)(Py_ssize_t);
    int (*PyList_SetItem)(PyObject *, Py_ssize_t, PyObject *);
    Py_ssize_t (*PySequence_Size)(PyObject *);
    PyObject *(*PySequence_GetItem)(PyObject *, Py_ssize_t);
    int (*PySequence_DelSlice)(PyObject *, Py_ssize_t, Py_ssize_t);
    PyObject *(*PyTuple_New)(Py_ssize_t);
    PyObject *(*PyDict_New)(void);
    int (*PyDict_SetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*PyDict_GetItemString)(PyObject *, const char *);
    PyObject *(*PyBytes_FromStringAndSize)(const char *, Py_ssize_t);
    int (*PyBytes_AsStringAndSize)(PyObject *, char **, Py_ssize_t *);
    PyObject *(*PyMemoryView_FromMemory)(char *, Py_ssize_t, int);
    PyObject *(*Py_CompileString)(const char *, const char *, int);
    PyObject *(*PyEval_EvalCode)(PyObject *, PyObject *, PyObject *);
    int (*Py_IsFinalizing)(void);                        /* optional (3.13: public name) */
    void (*Py_SetPythonHome)(const wchar_t *);          /* optional */
    wchar_t *(*Py_DecodeLocale)(const char *, size_t *); /* optional */
    PyObject *None, *True, *False;
} py;

/* helper functions (Python, below) and interned method names; process lifetime */
static PyObject *h_describe, *h_load, *h_format, *h_add_site;
enum {
    N_SETUP, N_ENTER, N_EXIT, N_DOSTEP, N_TERMINATE, N_GETQ, N_GETSTATE, N_SETSTATE, N_TOBYTES,
    N_FROMBYTES, N_RELEASE, N_GET0, N_SET0 = N_GET0 + 4, N_FGET0 = N_SET0 + 4, N_FSET0 = N_FGET0 + 2,
    N_DSET = N_FSET0 + 2, N_DGET, N_COUNT
};
static const char *const method_names[N_COUNT] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
    "terminate", "_get_log_queue", "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes",
    "_fmu_state_from_bytes", "release",
    "get_real", "get_integer", "get_boolean", "get_string",
    "set_real", "set_integer", "set_boolean", "set_string",
    "fmi2_get_real_into", "fmi2_get_integer_into", "fmi2_set_real_from", "fmi2_set_integer_from",
    "fmi2_set_real_input_derivatives", "fmi2_get_real_output_derivatives"};
static PyObject *names[N_COUNT];

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_ready;          /* Python usable and helpers loaded */
static int g_owned;          /* we initialized the interpreter (never finalized anyway) */

static const char HELPER_SOURCE[] =
    "import os, re, sys, traceback\n"
    "_ADDED = []\n"
    "_CAUS = {'parameter': 0, 'calculatedParameter': 1, 'input': 2, 'output': 3, 'local': 4,\n"
    "         'independent': 5}\n"
    "_VARI = {'constant': 0, 'fixed': 1, 'tunable': 2, 'discrete': 3, 'continuous': 4}\n"
    "_INIT = {None: 0, 'exact': 1, 'approx': 2, 'calculated': 3}\n"
    "_TYPES = {'Real': 0, 'Integer': 1, 'Enumeration': 1, 'Boolean': 2, 'String': 3}\n"
    "def describe(resources):\n"
    "    import xml.etree.ElementTree as ET\n"
    "    path = os.path.join(resources, 'sbcontrol_native', 'modelDescription.xml')\n"
    "    if not os.path.isfile(path):\n"
    "        path = os.path.join(os.path.dirname(resources), 'modelDescription.xml')\n"
    "    root = ET.parse(path).getroot()\n"
    "    rows = []\n"
    "    for sv in root.iter('ScalarVariable'):\n"
    "        kind = [_TYPES[c.tag] for c in sv if c.tag in _TYPES]\n"
    "        if not kind:\n"
    "            raise ValueError(f\"{path}: variable {sv.get('name')!r} has no type\")\n"
    "        rows.append((int(sv.get('valueReference')), kind[0],\n"
    "                     _CAUS[sv.get('causality', 'local')],\n"
    "                     _VARI[sv.get('variability', 'continuous')], _INIT[sv.get('initial')],\n"
    "                     str(sv.get('name'))))\n"
    "    cats = [str(c.get('name')) for c in root.iter('Category')]\n"
    "    return (str(root.get('guid') or ''), root.find('CoSimulation') is not None, rows, cats)\n"
    "def load(resources, module):\n"
    "    for d in [d for d in _ADDED if not os.path.isdir(d)]:\n"
    "        _ADDED.remove(d)\n"
    "        while d in sys.path:\n"
    "            sys.path.remove(d)\n"
    "    if resources not in sys.path:\n"
    "        sys.path.insert(0, resources)\n"
    "        _ADDED.append(resources)\n"
    "    path = os.path.join(resources, module + '.py')\n"
    "    with open(path, encoding='utf-8') as f:\n"
    "        text = f.read()\n"
    "    m = re.search(r'^class\\s+(\\w+)\\s*\\(\\s*Fmi2Slave\\s*\\)\\s*:', text, re.M)\n"
    "    if m is None:\n"
    "        raise LookupError(f\"{path} defines no 'class <Name>(Fmi2Slave):'\")\n"
    "    mod = sys.modules.get(module)\n"
    "    if mod is None or os.path.realpath(getattr(mod, '__file__', None) or '') != \\\n"
    "            os.path.realpath(path):\n"
    "        import importlib.util\n"
    "        spec = importlib.util.spec_from_file_location(module, path)\n"
    "        mod = importlib.util.module_from_spec(spec)\n"
    "        sys.modules[module] = mod\n"
    "        try:\n"
    "            spec.loader.exec_module(mod)\n"
    "        except BaseException:\n"
    "            sys.modules.pop(module, None)\n"
    "            raise\n"
    "    return getattr(mod, m.group(1))\n"
    "def format_exception(t, v, tb):\n"
    "    return ''.join(traceback.format_exception(t, v, tb))\n"
    "def add_site_dirs(dirs):\n"
    "    import site\n"
    "    for d in dirs.split(os.pathsep):\n"
    "        if d and os.path.isdir(d) and d not in sys.path:\n"
    "            site.addsitedir(d)\n";

/* ----------------------------------------------------------------- instance */
enum { PH_INSTANTIATED = 1, PH_INIT = 2, PH_STEP_COMPLETE = 4, PH_STEP_FAILED = 8,
       PH_TERMINATED = 16, PH_ERROR = 32, PH_FATAL = 64 };
#define PH_ANY_BUT_FATAL (PH_INSTANTIATED | PH_INIT | PH_STEP_COMPLETE | PH_STEP_FAILED | \
                          PH_TERMINATED | PH_ERROR)
#define PH_GETTABLE (PH_INIT | PH_STEP_COMPLETE | PH_STEP_FAILED | PH_TERMINATED | PH_ERROR)
#define PH_SETTABLE (PH_INSTANTIATED | PH_INIT | PH_STEP_COMPLETE | PH_STEP_FAILED)

enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING, T_COUNT };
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
#define STATE_MAGIC 0x53424353u    /* "SBCS" */
#define MAX_CATEGORIES 32

typedef struct {
    uint32_t magic;
    char *name, *resources;
    uint64_t guid_hash;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    int logging_on, ncats, cat_on[MAX_CATEGORIES];
    char *cats[MAX_CATEGORIES];
    int visible;
    PyObject *cls, *obj, *queue, *str_hold;
    int fast_get[2], fast_set[2]; /* Real, Integer */
    int derivatives[2];           /* slave implements N_DSET, N_DGET */
    int phase, terminated, gave_up; /* gave_up: the same step was discarded twice */
    fmi2Status last_step;
    double time, last_ok, discard_t, discard_h;
    VarInfo *vars[T_COUNT];
    size_t nvars[T_COUNT];
} Instance;

typedef struct {
    uint32_t magic;
    uint64_t guid_hash;
    PyObject *py, *bytes;
    double time, last_ok;
    int phase, terminated;
    fmi2Status last_step;
} State;

/* ---------------------------------------------------------------- utilities */
static uint64_t fnv1a(const void *data, size_t n) {
    const unsigned char *p = data;
    uint64_t h = 1469598103934665603ull;
    size_t i;
    for (i = 0; i < n; i++) {
        h ^= p[i];
        h *= 1099511628211ull;
    }
    return h;
}

static char *dupstr(const char *s) {
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

/* printf-safe copy: "%%" -> '%', then every '%' -> "%%" */
static char *escape_percent(const char *msg) {
    size_t n = 0, i;
    const char *p;
    char *out, *q;
    for (p = msg; *p; p++) n += (*p == '%') ? 2 : 1;
    out = malloc(n + 1);
    if (!out) return NULL;
    for (p = msg, q = out; *p; p++) {
        if (*p == '%') {
            *q++ = '%';
            *q++ = '%';
            if (p[1] == '%') p++;
        } else {
            *q++ = *p;
        }
    }
    *q = '\0';
    (void)i;
    return out;
}

static void emit(fmi2CallbackLogger logger, fmi2ComponentEnvironment env, const char *name,
                 fmi2Status status, const char *category, const char *msg) {
    char *safe;
    if (!logger) return;
    safe = escape_percent(msg);
    logger(env, name ? name : "", status, category ? category : "", safe ? safe : "(no memory)");
    free(safe);
}

static const char *status_category(fmi2Status s) {
    switch (s) {
    case fmi2OK: return "logAll";
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    default: return "logStatusFatal";
    }
}

static int category_enabled(const Instance *I, const char *category) {
    int i, all = -1;
    if (!I->logging_on) return 0;
    if (I->ncats == 0) return 1;
    for (i = 0; i < I->ncats; i++) {
        if (category && strcmp(I->cats[i], category) == 0) return I->cat_on[i];
        if (strcmp(I->cats[i], "logAll") == 0) all = I->cat_on[i];
    }
    return all != 0;
}

static void vlogf(const Instance *I, fmi2Status status, const char *category, const char *fmt,
                  va_list ap) {
    char small[1024], *buf = small;
    int n;
    va_list ap2;
    if (!I->logger) return;
    if (status == fmi2OK && !category_enabled(I, category)) return;
    va_copy(ap2, ap);
    n = vsnprintf(small, sizeof small, fmt, ap);
    if (n >= (int)sizeof small && (buf = malloc((size_t)n + 1)) != NULL)
        vsnprintf(buf, (size_t)n + 1, fmt, ap2);
    else if (n >= (int)sizeof small)
        buf = small;
    va_end(ap2);
    emit(I->logger, I->env, I->name, status, category ? category : status_category(status), buf);
    if (buf != small) free(buf);
}

__attribute__((format(printf, 3, 4)))
static void logf_(const Instance *I, fmi2Status status, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlogf(I, status, NULL, fmt, ap);
    va_end(ap);
}

static const char *phase_name(int ph) {
    switch (ph) {
    case PH_INSTANTIATED: return "instantiated";
    case PH_INIT: return "initialization mode";
    case PH_STEP_COMPLETE: return "stepComplete";
    case PH_STEP_FAILED: return "stepFailed";
    case PH_TERMINATED: return "terminated";
    case PH_ERROR: return "error";
    default: return "fatal";
    }
}

/* status bookkeeping: fmi2Error -> error phase, fmi2Fatal -> fatal phase */
static fmi2Status settle(Instance *I, fmi2Status s) {
    if (s == fmi2Fatal) I->phase = PH_FATAL;
    else if (s == fmi2Error && I->phase != PH_FATAL) I->phase = PH_ERROR;
    return s;
}

static Instance *as_instance(fmi2Component c) {
    Instance *I = c;
    if (!I || I->magic != INSTANCE_MAGIC) return NULL;
    return I;
}

/* phase check: fmi2OK, or the status to return (logged) */
static fmi2Status allowed(Instance *I, const char *fn, int mask) {
    if (I->phase & mask) return fmi2OK;
    if (I->phase == PH_FATAL) {
        logf_(I, fmi2Fatal, "%s: the instance is in the fatal state; only fmi2FreeInstance is "
                            "allowed", fn);
        return fmi2Fatal;
    }
    if (I->phase == PH_ERROR)
        logf_(I, fmi2Error, "%s: not allowed in the error state (call fmi2Reset or restore an "
                            "FMU state with fmi2SetFMUstate)", fn);
    else
        logf_(I, fmi2Error, "%s: not allowed in state %s (FMI 2.0 co-simulation state machine)",
              fn, phase_name(I->phase));
    return settle(I, fmi2Error);
}

/* the interpreter can still run code (a Python host may be shutting down) */
static int python_alive(void) {
    return py.Py_IsInitialized() && !(py.Py_IsFinalizing && py.Py_IsFinalizing());
}

#define BEGIN(fn, mask)                                                          \
    Instance *I = as_instance(c);                                                \
    fmi2Status st_;                                                              \
    if (!I) return fmi2Error;                                                    \
    if (!python_alive()) {                                                       \
        logf_(I, fmi2Error, "%s: the Python interpreter is shutting down", fn);  \
        return fmi2Error;                                                        \
    }                                                                            \
    if ((st_ = allowed(I, fn, mask)) != fmi2OK) return st_;

/* ------------------------------------------------------------ Python loading */
static void *resolve(void *h, const char *name, char *err, size_t n) {
    void *p = dlsym(h, name);
    if (!p && err[0] == '\0') snprintf(err, n, "libpython has no symbol %s", name);
    return p;
}

static int load_helpers(char *err, size_t n) {
    PyObject *mod, *dict, *code, *res, *builtins;
    mod = py.PyImport_AddModule("_sbcontrol_fmi2_native"); /* borrowed; shared by reloads */
    if (!mod) goto fail;
    dict = py.PyModule_GetDict(mod);
    if (!py.PyDict_GetItemString(dict, "load")) {
        builtins = py.PyImport_ImportModule("builtins");
        if (!builtins || py.PyDict_SetItemString(dict, "__builtins__", builtins) != 0) goto fail;
        py.Py_DecRef(builtins);
        code = py.Py_CompileString(HELPER_SOURCE, "<sbcontrol fmi2_cs helpers>", PY_FILE_INPUT);
        if (!code) goto fail;
        res = py.PyEval_EvalCode(code, dict, dict);
        py.Py_DecRef(code);
        if (!res) goto fail;
        py.Py_DecRef(res);
    }
    h_describe = py.PyDict_GetItemString(dict, "describe");
    h_load = py.PyDict_GetItemString(dict, "load");
    h_format = py.PyDict_GetItemString(dict, "format_exception");
    h_add_site = py.PyDict_GetItemString(dict, "add_site_dirs");
    if (!h_describe || !h_load || !h_format || !h_add_site) goto fail;
    py.Py_IncRef(h_describe);
    py.Py_IncRef(h_load);
    py.Py_IncRef(h_format);
    py.Py_IncRef(h_add_site);
    return 0;
fail:
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    snprintf(err, n, "cannot set up the Python helpers of the native FMU binary");
    return -1;
}

/* make the Python C API usable: 0 or -1 with err */
static int ensure_python(char *err, size_t n) {
    void *h = NULL;
    int rc = -1, i;
    PyGILState_STATE g;
    pthread_mutex_lock(&g_lock);
    if (g_ready) {
        pthread_mutex_unlock(&g_lock);
        return 0;
    }
    err[0] = '\0';
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") && dlsym(RTLD_DEFAULT, "PyGILState_Ensure")) {
        h = RTLD_DEFAULT;
    } else {
        const char *cands[3];
        cands[0] = getenv("SBCONTROL_LIBPYTHON");
        cands[1] = SBC_LIBPYTHON;
        cands[2] = SBC_LIBPYTHON_SONAME;
        for (i = 0; i < 3 && !h; i++)
            if (cands[i] && cands[i][0]) h = dlopen(cands[i], RTLD_NOW | RTLD_GLOBAL);
        if (!h) {
            snprintf(err, n, "cannot load libpython (tried $SBCONTROL_LIBPYTHON, '%s', '%s'): %s",
                     SBC_LIBPYTHON, SBC_LIBPYTHON_SONAME, dlerror());
            goto out;
        }
    }
#define SYM(name) (*(void **)&py.name = resolve(h, #name, err, n))
    SYM(Py_IsInitialized); SYM(Py_InitializeEx); SYM(PyEval_SaveThread);
    SYM(PyGILState_Ensure); SYM(PyGILState_Release); SYM(Py_IncRef); SYM(Py_DecRef);
    SYM(PyErr_Occurred); SYM(PyErr_Fetch); SYM(PyErr_NormalizeException); SYM(PyErr_Clear);
    SYM(PyImport_ImportModule); SYM(PyImport_AddModule); SYM(PyModule_GetDict);
    SYM(PyObject_GetAttrString); SYM(PyObject_HasAttrString); SYM(PyObject_Call);
    SYM(PyObject_CallMethodObjArgs); SYM(PyObject_CallFunctionObjArgs); SYM(PyObject_Str);
    SYM(PyObject_IsTrue); SYM(PyUnicode_FromString); SYM(PyUnicode_InternFromString);
    SYM(PyUnicode_AsUTF8AndSize); SYM(PyFloat_FromDouble); SYM(PyFloat_AsDouble);
    SYM(PyLong_FromLong); SYM(PyLong_FromUnsignedLong); SYM(PyLong_AsLong); SYM(PyNumber_Index);
    SYM(PyList_New); SYM(PyList_SetItem); SYM(PySequence_Size); SYM(PySequence_GetItem);
    SYM(PySequence_DelSlice); SYM(PyTuple_New); SYM(PyDict_New); SYM(PyDict_SetItemString);
    SYM(PyDict_GetItemString); SYM(PyBytes_FromStringAndSize); SYM(PyBytes_AsStringAndSize);
    SYM(PyMemoryView_FromMemory); SYM(Py_CompileString); SYM(PyEval_EvalCode);
#undef SYM
    py.None = dlsym(h, "_Py_NoneStruct");
    py.True = dlsym(h, "_Py_TrueStruct");
    py.False = dlsym(h, "_Py_FalseStruct");
    *(void **)&py.Py_IsFinalizing = dlsym(h, "Py_IsFinalizing");
    if (!py.Py_IsFinalizing) *(void **)&py.Py_IsFinalizing = dlsym(h, "_Py_IsFinalizing");
    *(void **)&py.Py_SetPythonHome = dlsym(h, "Py_SetPythonHome");
    *(void **)&py.Py_DecodeLocale = dlsym(h, "Py_DecodeLocale");
    if (err[0]) goto out;
    if (!py.None || !py.True || !py.False) {
        snprintf(err, n, "libpython has no _Py_NoneStruct/_Py_TrueStruct/_Py_FalseStruct");
        goto out;
    }
    if (!py.Py_IsInitialized()) {
        const char *home = getenv("PYTHONHOME");
        if ((!home || !home[0]) && SBC_PYTHONHOME[0] && py.Py_SetPythonHome && py.Py_DecodeLocale) {
            wchar_t *w = py.Py_DecodeLocale(SBC_PYTHONHOME, NULL); /* kept: Python keeps the pointer */
            if (w) py.Py_SetPythonHome(w);
        }
        py.Py_InitializeEx(0); /* no signal handlers: they belong to the host */
        if (!py.Py_IsInitialized()) {
            snprintf(err, n, "Py_InitializeEx failed");
            goto out;
        }
        g_owned = 1;
        (void)py.PyEval_SaveThread(); /* release the GIL; calls take it with PyGILState_Ensure */
    }
    g = py.PyGILState_Ensure();
    rc = load_helpers(err, n);
    for (i = 0; rc == 0 && i < N_COUNT; i++)
        if (!(names[i] = py.PyUnicode_InternFromString(method_names[i]))) rc = -1;
    if (rc == 0 && g_owned && SBC_SITE_DIRS[0]) {
        PyObject *dirs = py.PyUnicode_FromString(SBC_SITE_DIRS), *r = NULL;
        if (dirs) r = py.PyObject_CallFunctionObjArgs(h_add_site, dirs, NULL);
        if (!r) py.PyErr_Clear();
        if (r) py.Py_DecRef(r);
        if (dirs) py.Py_DecRef(dirs);
    }
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    py.PyGILState_Release(g);
    if (rc == 0) g_ready = 1;
out:
    pthread_mutex_unlock(&g_lock);
    return rc;
}

/* ------------------------------------------------------ Python call plumbing */
static char *utf8_copy(PyObject *o) {
    Py_ssize_t n = 0;
    const char *s;
    PyObject *str;
    char *out;
    if (!o) return dupstr("");
    str = py.PyObject_Str(o);
    if (!str) {
        py.PyErr_Clear();
        return dupstr("(unprintable)");
    }
    s = py.PyUnicode_AsUTF8AndSize(str, &n);
    if (!s) {
        py.PyErr_Clear();
        py.Py_DecRef(str);
        return dupstr("(undecodable)");
    }
    out = malloc((size_t)n + 1);
    if (out) {
        memcpy(out, s, (size_t)n);
        out[n] = '\0';
    }
    py.Py_DecRef(str);
    return out;
}

/* forward the slave's queued LogMsg objects to the host (GIL held) */
static void drain_log(Instance *I) {
    Py_ssize_t n, i;
    if (!I->queue) return;
    n = py.PySequence_Size(I->queue);
    if (n <= 0) {
        if (n < 0) py.PyErr_Clear();
        return;
    }
    for (i = 0; i < n; i++) {
        PyObject *item = py.PySequence_GetItem(I->queue, i), *st, *cat, *msg, *idx;
        long status = fmi2OK;
        char *ctext = NULL, *mtext;
        if (!item) {
            py.PyErr_Clear();
            continue;
        }
        st = py.PyObject_GetAttrString(item, "status");
        idx = st ? py.PyNumber_Index(st) : NULL;
        if (idx) status = py.PyLong_AsLong(idx);
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        cat = py.PyObject_GetAttrString(item, "category");
        if (!cat) py.PyErr_Clear();
        else if (cat != py.None) ctext = utf8_copy(cat);
        msg = py.PyObject_GetAttrString(item, "msg");
        if (!msg) py.PyErr_Clear();
        mtext = utf8_copy(msg);
        if (status < fmi2OK || status > fmi2Pending) status = fmi2Error;
        if (status != fmi2OK || category_enabled(I, ctext))
            emit(I->logger, I->env, I->name, (fmi2Status)status,
                 ctext ? ctext : status_category((fmi2Status)status), mtext ? mtext : "");
        free(ctext);
        free(mtext);
        if (st) py.Py_DecRef(st);
        if (idx) py.Py_DecRef(idx);
        if (cat) py.Py_DecRef(cat);
        if (msg) py.Py_DecRef(msg);
        py.Py_DecRef(item);
    }
    if (py.PySequence_DelSlice(I->queue, 0, n) != 0) py.PyErr_Clear();
}

/* log the pending Python exception (fetched) with its traceback; GIL held */
static void log_exception(const Instance *I, const char *fn, PyObject *t, PyObject *v,
                          PyObject *tb) {
    char *text = NULL;
    if (t) {
        PyObject *s;
        py.PyErr_NormalizeException(&t, &v, &tb);
        s = py.PyObject_CallFunctionObjArgs(h_format, t, v ? v : py.None, tb ? tb : py.None, NULL);
        if (s) {
            text = utf8_copy(s);
            py.Py_DecRef(s);
        } else {
            py.PyErr_Clear();
            text = utf8_copy(v);
        }
    }
    logf_(I, fmi2Error, "%s: Python exception (fmi2Error):\n%s", fn, text ? text : "unknown");
    free(text);
    if (t) py.Py_DecRef(t);
    if (v) py.Py_DecRef(v);
    if (tb) py.Py_DecRef(tb);
}

enum { R_PLAIN, R_DOSTEP, R_VALUE }; /* R_VALUE: the result is data, not a status */

/* map a method result (new reference or NULL) to a status, drain the log; GIL held */
static fmi2Status finish(Instance *I, const char *fn, PyObject *res, int kind) {
    fmi2Status s = fmi2OK;
    PyObject *t = NULL, *v = NULL, *tb = NULL;
    if (!res) py.PyErr_Fetch(&t, &v, &tb);
    drain_log(I);
    if (!res) {
        log_exception(I, fn, t, v, tb);
        return fmi2Error;
    }
    if (kind == R_VALUE) {
        s = fmi2OK;
    } else if (res == py.None || res == py.True) {
        s = fmi2OK;
    } else if (res == py.False) {
        s = kind == R_DOSTEP ? fmi2Discard : fmi2OK;
    } else {
        PyObject *idx = py.PyNumber_Index(res);
        if (idx) {
            long code = py.PyLong_AsLong(idx);
            py.Py_DecRef(idx);
            if (py.PyErr_Occurred()) py.PyErr_Clear();
            if (code >= fmi2OK && code <= fmi2Fatal) {
                s = (fmi2Status)code;
            } else {
                logf_(I, fmi2Error, "%s: the slave returned %ld, not an fmi2Status 0..4", fn, code);
                s = fmi2Error;
            }
        } else {
            py.PyErr_Clear();
            if (kind == R_DOSTEP) {
                int truth = py.PyObject_IsTrue(res);
                if (truth < 0) {
                    py.PyErr_Clear();
                    logf_(I, fmi2Error, "%s: result has no truth value", fn);
                    s = fmi2Error;
                } else {
                    s = truth ? fmi2OK : fmi2Discard;
                }
            }
        }
    }
    py.Py_DecRef(res);
    return s;
}

static fmi2Status call0(Instance *I, const char *fn, int name) {
    PyGILState_STATE g = py.PyGILState_Ensure();
    PyObject *res = py.PyObject_CallMethodObjArgs(I->obj, names[name], NULL);
    fmi2Status s = finish(I, fn, res, R_PLAIN);
    py.PyGILState_Release(g);
    return s;
}

/* ------------------------------------------------------------ URI decoding */
static int hexval(int ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* RFC 8089 file URI -> absolute path (malloc'ed, no trailing '/'); NULL + why */
static char *uri_to_path(const char *uri, const char **why) {
    const char *p, *end;
    char *out, *q;
    if (!uri || !uri[0]) {
        *why = "fmuResourceLocation is empty";
        return NULL;
    }
    if (strncasecmp(uri, "file:", 5) != 0) {
        *why = "fmuResourceLocation is not a file: URI";
        return NULL;
    }
    p = uri + 5;
    if (p[0] == '/' && p[1] == '/') {
        const char *auth = p + 2, *slash = strchr(auth, '/');
        size_t alen = slash ? (size_t)(slash - auth) : strlen(auth);
        if (!(alen == 0 || (alen == 9 && strncasecmp(auth, "localhost", 9) == 0))) {
            *why = "fmuResourceLocation names a remote host (only file:///path, "
                   "file:/path and file://localhost/path are supported)";
            return NULL;
        }
        if (!slash) {
            *why = "fmuResourceLocation has no path";
            return NULL;
        }
        p = slash;
    }
    if (p[0] != '/') {
        *why = "fmuResourceLocation is not an absolute file URI";
        return NULL;
    }
    end = p + strcspn(p, "?#");
    out = malloc((size_t)(end - p) + 2);
    if (!out) {
        *why = "out of memory";
        return NULL;
    }
    for (q = out; p < end; p++) {
        if (*p == '%') {
            int hi = p + 1 < end ? hexval((unsigned char)p[1]) : -1;
            int lo = p + 2 < end ? hexval((unsigned char)p[2]) : -1;
            if (hi < 0 || lo < 0 || (hi == 0 && lo == 0)) {
                free(out);
                *why = "fmuResourceLocation has an invalid percent escape";
                return NULL;
            }
            *q++ = (char)(hi * 16 + lo);
            p += 2;
        } else {
            *q++ = *p;
        }
    }
    *q = '\0';
    while (q - out > 1 && q[-1] == '/') *--q = '\0';
    return out;
}

static char *read_first_line(const char *path) {
    FILE *f = fopen(path, "r");
    char buf[1024];
    size_t n;
    if (!f) return NULL;
    if (!fgets(buf, sizeof buf, f)) buf[0] = '\0';
    fclose(f);
    n = strcspn(buf, "\r\n");
    buf[n] = '\0';
    while (n > 0 && (buf[n - 1] == ' ' || buf[n - 1] == '\t')) buf[--n] = '\0';
    return dupstr(buf);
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

/* variable table and categories from describe()'s result; GIL held; 0 or -1 */
static int take_description(Instance *I, PyObject *desc, const char *guid, char *err, size_t n) {
    PyObject *g = py.PySequence_GetItem(desc, 0), *cs = py.PySequence_GetItem(desc, 1);
    PyObject *rows = py.PySequence_GetItem(desc, 2), *cats = py.PySequence_GetItem(desc, 3);
    Py_ssize_t nrows, i, ncat;
    int rc = -1, t;
    size_t maxvr[T_COUNT] = {0, 0, 0, 0};
    int used[T_COUNT] = {0, 0, 0, 0};
    char *md_guid = NULL;
    if (!g || !cs || !rows || !cats) goto done;
    md_guid = utf8_copy(g);
    if (!md_guid || !guid || strcmp(md_guid, guid) != 0) {
        snprintf(err, n, "fmuGUID '%s' does not match the modelDescription's guid '%s'",
                 guid ? guid : "(null)", md_guid ? md_guid : "?");
        goto done;
    }
    I->guid_hash = fnv1a(guid, strlen(guid));
    if (py.PyObject_IsTrue(cs) != 1) {
        snprintf(err, n, "the modelDescription declares no CoSimulation interface");
        goto done;
    }
    nrows = py.PySequence_Size(rows);
    if (nrows < 0) goto done;
    for (i = 0; i < nrows; i++) { /* pass 1: sizes */
        PyObject *r = py.PySequence_GetItem(rows, i), *a, *b;
        long vr, ty;
        if (!r) goto done;
        a = py.PySequence_GetItem(r, 0);
        b = py.PySequence_GetItem(r, 1);
        vr = a ? py.PyLong_AsLong(a) : -1;
        ty = b ? py.PyLong_AsLong(b) : -1;
        if (a) py.Py_DecRef(a);
        if (b) py.Py_DecRef(b);
        py.Py_DecRef(r);
        if (vr < 0 || vr > (1L << 22) || ty < 0 || ty >= T_COUNT) {
            snprintf(err, n, "unsupported valueReference %ld or type %ld in modelDescription", vr, ty);
            goto done;
        }
        used[ty] = 1;
        if ((size_t)vr + 1 > maxvr[ty]) maxvr[ty] = (size_t)vr + 1;
    }
    for (t = 0; t < T_COUNT; t++) {
        if (!used[t]) continue;
        I->vars[t] = calloc(maxvr[t], sizeof(VarInfo));
        if (!I->vars[t]) goto done;
        I->nvars[t] = maxvr[t];
    }
    for (i = 0; i < nrows; i++) { /* pass 2: fill */
        PyObject *r = py.PySequence_GetItem(rows, i), *f[6];
        long v[5];
        int k;
        VarInfo *vi;
        if (!r) goto done;
        for (k = 0; k < 6; k++) f[k] = py.PySequence_GetItem(r, k);
        for (k = 0; k < 5; k++) v[k] = f[k] ? py.PyLong_AsLong(f[k]) : 0;
        vi = &I->vars[v[1]][v[0]];
        if (!vi->defined) {
            vi->defined = 1;
            vi->causality = (unsigned char)v[2];
            vi->variability = (unsigned char)v[3];
            vi->name = utf8_copy(f[5]);
        } else if (v[2] == C_INPUT || v[2] == C_PARAMETER) { /* alias: settable if any is */
            vi->causality = (unsigned char)v[2];
            vi->variability = (unsigned char)v[3];
        }
        for (k = 0; k < 6; k++)
            if (f[k]) py.Py_DecRef(f[k]);
        py.Py_DecRef(r);
    }
    ncat = py.PySequence_Size(cats);
    for (i = 0; i < ncat && I->ncats < MAX_CATEGORIES; i++) {
        PyObject *cname = py.PySequence_GetItem(cats, i);
        if (!cname) break;
        I->cats[I->ncats] = utf8_copy(cname);
        I->cat_on[I->ncats] = 1;
        if (I->cats[I->ncats]) I->ncats++;
        py.Py_DecRef(cname);
    }
    rc = py.PyErr_Occurred() ? -1 : 0;
done:
    if (rc != 0 && err[0] == '\0') snprintf(err, n, "cannot read the modelDescription's variables");
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    free(md_guid);
    if (g) py.Py_DecRef(g);
    if (cs) py.Py_DecRef(cs);
    if (rows) py.Py_DecRef(rows);
    if (cats) py.Py_DecRef(cats);
    return rc;
}

/* a new Python slave object (cls(instance_name=, resources=, visible=)); GIL held */
static PyObject *make_slave(Instance *I, const char *fn) {
    PyObject *args = py.PyTuple_New(0), *kw = py.PyDict_New(), *a, *b, *res = NULL;
    a = py.PyUnicode_FromString(I->name);
    b = py.PyUnicode_FromString(I->resources);
    if (args && kw && a && b && py.PyDict_SetItemString(kw, "instance_name", a) == 0 &&
        py.PyDict_SetItemString(kw, "resources", b) == 0 &&
        py.PyDict_SetItemString(kw, "visible", I->visible ? py.True : py.False) == 0)
        res = py.PyObject_Call(I->cls, args, kw);
    if (a) py.Py_DecRef(a);
    if (b) py.Py_DecRef(b);
    if (args) py.Py_DecRef(args);
    if (kw) py.Py_DecRef(kw);
    if (!res) {
        PyObject *t = NULL, *v = NULL, *tb = NULL;
        py.PyErr_Fetch(&t, &v, &tb);
        log_exception(I, fn, t, v, tb);
    }
    return res;
}

/* install obj as the instance's slave (steals obj); GIL held */
static void adopt_slave(Instance *I, PyObject *obj) {
    PyObject *old = I->obj, *oldq = I->queue, *q;
    int k;
    I->obj = obj;
    q = py.PyObject_CallMethodObjArgs(obj, names[N_GETQ], NULL);
    if (!q) py.PyErr_Clear();
    I->queue = q;
    for (k = 0; k < 2; k++) {
        I->fast_get[k] = py.PyObject_HasAttrString(obj, method_names[N_FGET0 + k]);
        I->fast_set[k] = py.PyObject_HasAttrString(obj, method_names[N_FSET0 + k]);
        I->derivatives[k] = py.PyObject_HasAttrString(obj, method_names[N_DSET + k]);
    }
    I->phase = PH_INSTANTIATED;
    I->terminated = I->gave_up = 0;
    I->last_step = fmi2OK;
    I->time = I->last_ok = 0.0;
    if (oldq) py.Py_DecRef(oldq);
    if (old) py.Py_DecRef(old);
}

static void free_instance_memory(Instance *I) {
    int i;
    free_vars(I);
    for (i = 0; i < I->ncats; i++) free(I->cats[i]);
    free(I->name);
    free(I->resources);
    I->magic = 0;
    free(I);
}

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn) {
    fmi2CallbackLogger logger = functions ? functions->logger : NULL;
    fmi2ComponentEnvironment env = functions ? functions->componentEnvironment : NULL;
    const char *name = instanceName ? instanceName : "";
    const char *why = NULL;
    char err[1024], *path = NULL, *modfile = NULL, *module = NULL, *txt;
    struct stat sb;
    Instance *I = NULL;
    PyGILState_STATE g;
    PyObject *res = NULL, *desc = NULL, *cls = NULL, *obj = NULL, *a, *b;
    err[0] = '\0';
    if (!instanceName || !instanceName[0]) {
        emit(logger, env, name, fmi2Error, "logStatusError",
             "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        emit(logger, env, name, fmi2Error, "logStatusError",
             "fmi2Instantiate: this FMU supports fmi2CoSimulation only (fmuType is not "
             "fmi2CoSimulation)");
        return NULL;
    }
    path = uri_to_path(fmuResourceLocation, &why);
    if (!path) {
        snprintf(err, sizeof err, "fmi2Instantiate: %s: '%s'", why,
                 fmuResourceLocation ? fmuResourceLocation : "(null)");
        emit(logger, env, name, fmi2Error, "logStatusError", err);
        return NULL;
    }
    if (stat(path, &sb) != 0 || !S_ISDIR(sb.st_mode)) {
        snprintf(err, sizeof err, "fmi2Instantiate: the resources folder '%s' (from '%s') does "
                 "not exist", path, fmuResourceLocation);
        goto fail_early;
    }
    modfile = malloc(strlen(path) + 32);
    if (!modfile) goto fail_early;
    sprintf(modfile, "%s/slavemodule.txt", path);
    module = read_first_line(modfile);
    if (!module || !module[0]) {
        snprintf(err, sizeof err, "fmi2Instantiate: cannot read the slave module name from '%s'",
                 modfile);
        goto fail_early;
    }
    if (ensure_python(err, sizeof err) != 0) goto fail_early;
    I = calloc(1, sizeof *I);
    if (!I) goto fail_early;
    I->magic = INSTANCE_MAGIC;
    I->name = dupstr(name);
    I->resources = path;
    path = NULL;
    I->logger = logger;
    I->env = env;
    I->logging_on = loggingOn != fmi2False;
    I->visible = visible != fmi2False;
    g = py.PyGILState_Ensure();
    a = py.PyUnicode_FromString(I->resources);
    b = py.PyUnicode_FromString(module);
    if (a) desc = py.PyObject_CallFunctionObjArgs(h_describe, a, NULL);
    if (!desc) {
        PyObject *t = NULL, *v = NULL, *tb = NULL;
        py.PyErr_Fetch(&t, &v, &tb);
        log_exception(I, "fmi2Instantiate (reading the modelDescription.xml)", t, v, tb);
    } else if (take_description(I, desc, fmuGUID, err, sizeof err) != 0) {
        logf_(I, fmi2Error, "fmi2Instantiate: %s", err);
    } else if (a && b && !(cls = py.PyObject_CallFunctionObjArgs(h_load, a, b, NULL))) {
        PyObject *t = NULL, *v = NULL, *tb = NULL;
        py.PyErr_Fetch(&t, &v, &tb);
        log_exception(I, "fmi2Instantiate (importing the slave module)", t, v, tb);
    } else if (cls) {
        I->cls = cls;
        obj = make_slave(I, "fmi2Instantiate (constructing the slave)");
        if (obj) adopt_slave(I, obj);
    }
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    if (I->obj) drain_log(I);
    if (desc) py.Py_DecRef(desc);
    if (a) py.Py_DecRef(a);
    if (b) py.Py_DecRef(b);
    res = I->obj;
    if (!res && I->cls) {
        py.Py_DecRef(I->cls);
        I->cls = NULL;
    }
    py.PyGILState_Release(g);
    free(modfile);
    free(module);
    if (!res) {
        free_instance_memory(I);
        return NULL;
    }
    return I;
fail_early:
    txt = err[0] ? err : "fmi2Instantiate: out of memory";
    emit(logger, env, name, fmi2Error, "logStatusError", txt);
    free(path);
    free(modfile);
    free(module);
    return NULL;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *I = as_instance(c);
    PyGILState_STATE g;
    if (!I) return;
    if (!python_alive()) { /* host's interpreter is gone or going: leave its objects alone */
        free_instance_memory(I);
        return;
    }
    g = py.PyGILState_Ensure();
    drain_log(I);
    if (I->str_hold) py.Py_DecRef(I->str_hold);
    if (I->queue) py.Py_DecRef(I->queue);
    if (I->obj) py.Py_DecRef(I->obj);
    if (I->cls) py.Py_DecRef(I->cls);
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    py.PyGILState_Release(g);
    free_instance_memory(I);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                      const fmi2String categories[]) {
    size_t k;
    int i, found;
    fmi2Status s = fmi2OK;
    BEGIN("fmi2SetDebugLogging", PH_ANY_BUT_FATAL);
    I->logging_on = loggingOn != fmi2False;
    if (nCategories == 0) {
        for (i = 0; i < I->ncats; i++) I->cat_on[i] = I->logging_on;
        return fmi2OK;
    }
    if (!categories) {
        logf_(I, fmi2Error, "fmi2SetDebugLogging: categories is NULL");
        return settle(I, fmi2Error);
    }
    for (k = 0; k < nCategories; k++) {
        found = 0;
        for (i = 0; i < I->ncats; i++)
            if (categories[k] && strcmp(categories[k], I->cats[i]) == 0) {
                I->cat_on[i] = loggingOn != fmi2False;
                found = 1;
            }
        if (!found) {
            logf_(I, fmi2Warning, "fmi2SetDebugLogging: unknown log category '%s' ignored",
                  categories[k] ? categories[k] : "(null)");
            s = fmi2Warning;
        }
    }
    if (loggingOn) I->logging_on = 1;
    return s;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                      fmi2Real tolerance, fmi2Real startTime,
                                      fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    PyGILState_STATE g;
    PyObject *a, *b, *t, *res = NULL;
    fmi2Status s;
    BEGIN("fmi2SetupExperiment", PH_INSTANTIATED);
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        logf_(I, fmi2Error, "fmi2SetupExperiment: invalid startTime %.17g / stopTime %.17g",
              startTime, stopTime);
        return settle(I, fmi2Error);
    }
    g = py.PyGILState_Ensure();
    a = py.PyFloat_FromDouble(startTime);
    b = stopTimeDefined ? py.PyFloat_FromDouble(stopTime) : (py.Py_IncRef(py.None), py.None);
    t = toleranceDefined ? py.PyFloat_FromDouble(tolerance) : (py.Py_IncRef(py.None), py.None);
    if (a && b && t) res = py.PyObject_CallMethodObjArgs(I->obj, names[N_SETUP], a, b, t, NULL);
    s = finish(I, "fmi2SetupExperiment", res, R_PLAIN);
    if (a) py.Py_DecRef(a);
    if (b) py.Py_DecRef(b);
    if (t) py.Py_DecRef(t);
    py.PyGILState_Release(g);
    if (s <= fmi2Warning) I->time = I->last_ok = startTime;
    return settle(I, s);
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    fmi2Status s;
    BEGIN("fmi2EnterInitializationMode", PH_INSTANTIATED);
    s = call0(I, "fmi2EnterInitializationMode", N_ENTER);
    if (s <= fmi2Warning) I->phase = PH_INIT;
    return settle(I, s);
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    fmi2Status s;
    BEGIN("fmi2ExitInitializationMode", PH_INIT);
    s = call0(I, "fmi2ExitInitializationMode", N_EXIT);
    if (s <= fmi2Warning) I->phase = PH_STEP_COMPLETE;
    return settle(I, s);
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c) {
    fmi2Status s;
    BEGIN("fmi2Terminate", PH_STEP_COMPLETE | PH_STEP_FAILED);
    s = call0(I, "fmi2Terminate", N_TERMINATE);
    if (s <= fmi2Warning) {
        I->phase = PH_TERMINATED;
        I->terminated = 1;
    }
    return settle(I, s);
}

EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    PyGILState_STATE g;
    PyObject *obj;
    BEGIN("fmi2Reset", PH_ANY_BUT_FATAL);
    g = py.PyGILState_Ensure();
    drain_log(I);
    obj = make_slave(I, "fmi2Reset (constructing a new slave)");
    if (obj) adopt_slave(I, obj); /* the old slave is released only after the new one exists */
    drain_log(I);
    py.PyGILState_Release(g);
    return obj ? fmi2OK : settle(I, fmi2Error);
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
                logf_(I, fmi2Error, "%s: variable '%s' (causality %s%s) cannot be set in state "
                      "%s", fn, v->name ? v->name : "?", causality_names[v->causality],
                      v->variability == V_FIXED ? ", variability fixed" :
                      v->variability == V_CONSTANT ? ", constant" : "", phase_name(I->phase));
                return fmi2Error;
            }
        }
    }
    return fmi2OK;
}

static PyObject *vr_list(const fmi2ValueReference vr[], size_t nvr) {
    PyObject *l = py.PyList_New((Py_ssize_t)nvr);
    size_t i;
    if (!l) return NULL;
    for (i = 0; i < nvr; i++) {
        PyObject *x = py.PyLong_FromUnsignedLong(vr[i]);
        if (!x || py.PyList_SetItem(l, (Py_ssize_t)i, x) != 0) {
            py.Py_DecRef(l);
            return NULL;
        }
    }
    return l;
}

/* drop a memoryview handed to the slave; -1 if the slave still exports it.  A view
 * only we reference dies with our reference (ob_refcnt is the first field of every
 * object in the non-free-threaded CPython ABI); one the slave kept is released. */
static int release_view(Instance *I, const char *fn, PyObject *mv) {
    PyObject *r;
    if (*(const Py_ssize_t *)mv == 1) {
        py.Py_DecRef(mv);
        return 0;
    }
    r = py.PyObject_CallMethodObjArgs(mv, names[N_RELEASE], NULL);
    py.Py_DecRef(mv);
    if (r) {
        py.Py_DecRef(r);
        return 0;
    }
    py.PyErr_Clear();
    logf_(I, fmi2Error, "%s: the slave kept a view of the host's buffer after the call "
                        "(fast array protocol violated)", fn);
    return -1;
}

/* fast protocol call: method(vrs_view[, orders_view], values_view); GIL held */
static fmi2Status fast_call_orders(Instance *I, const char *fn, int name,
                                   const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Integer *orders, void *values, size_t width,
                                   int writable) {
    PyObject *mv = py.PyMemoryView_FromMemory((char *)vr, (Py_ssize_t)(nvr * sizeof *vr), PYBUF_READ);
    PyObject *mord = orders ? py.PyMemoryView_FromMemory((char *)orders,
                                                         (Py_ssize_t)(nvr * sizeof *orders),
                                                         PYBUF_READ) : NULL;
    PyObject *mval = py.PyMemoryView_FromMemory((char *)values, (Py_ssize_t)(nvr * width),
                                                writable ? PYBUF_WRITE : PYBUF_READ);
    PyObject *res = NULL;
    fmi2Status s;
    if (mv && mval && (mord || !orders))
        res = orders ? py.PyObject_CallMethodObjArgs(I->obj, names[name], mv, mord, mval, NULL)
                     : py.PyObject_CallMethodObjArgs(I->obj, names[name], mv, mval, NULL);
    s = finish(I, fn, res, R_PLAIN);
    if (mv && release_view(I, fn, mv) != 0) s = fmi2Error;
    if (mord && release_view(I, fn, mord) != 0) s = fmi2Error;
    if (mval && release_view(I, fn, mval) != 0) s = fmi2Error;
    return s;
}

static fmi2Status fast_call(Instance *I, const char *fn, int name, const fmi2ValueReference vr[],
                            size_t nvr, void *values, size_t width, int writable) {
    return fast_call_orders(I, fn, name, vr, nvr, NULL, values, width, writable);
}

static fmi2Status get_values(fmi2Component c, const char *fn, int type,
                             const fmi2ValueReference vr[], size_t nvr, void *value) {
    PyGILState_STATE g;
    PyObject *vrs, *res = NULL;
    fmi2Status s;
    size_t i;
    BEGIN(fn, PH_GETTABLE);
    if ((s = check_refs(I, fn, type, vr, nvr, value, 0)) != fmi2OK) return settle(I, s);
    if (nvr == 0) return fmi2OK;
    g = py.PyGILState_Ensure();
    if (type <= T_INTEGER && I->fast_get[type]) {
        s = fast_call(I, fn, N_FGET0 + type, vr, nvr, value,
                      type == T_REAL ? sizeof(fmi2Real) : sizeof(fmi2Integer), 1);
        py.PyGILState_Release(g);
        return settle(I, s);
    }
    vrs = vr_list(vr, nvr);
    if (vrs) res = py.PyObject_CallMethodObjArgs(I->obj, names[N_GET0 + type], vrs, NULL);
    if (vrs) py.Py_DecRef(vrs);
    if (res) {
        Py_ssize_t n = py.PySequence_Size(res);
        if (n != (Py_ssize_t)nvr) {
            if (n < 0) py.PyErr_Clear();
            py.Py_DecRef(res);
            drain_log(I);
            logf_(I, fmi2Error, "%s: the slave returned %zd values for %zu references", fn,
                  (ssize_t)n, nvr);
            py.PyGILState_Release(g);
            return settle(I, fmi2Error);
        }
        if (type == T_STRING) {
            if (I->str_hold) py.Py_DecRef(I->str_hold); /* strings of the previous call */
            I->str_hold = res;
            py.Py_IncRef(res);
        }
        for (i = 0; i < nvr; i++) {
            PyObject *x = py.PySequence_GetItem(res, (Py_ssize_t)i);
            if (!x) break;
            if (type == T_REAL) {
                ((fmi2Real *)value)[i] = py.PyFloat_AsDouble(x);
            } else if (type == T_INTEGER) {
                PyObject *ix = py.PyNumber_Index(x);
                ((fmi2Integer *)value)[i] = ix ? (fmi2Integer)py.PyLong_AsLong(ix) : 0;
                if (ix) py.Py_DecRef(ix);
            } else if (type == T_BOOLEAN) {
                int t = py.PyObject_IsTrue(x);
                ((fmi2Boolean *)value)[i] = t > 0 ? fmi2True : fmi2False;
            } else {
                const char *sv = py.PyUnicode_AsUTF8AndSize(x, NULL); /* kept alive by str_hold */
                ((fmi2String *)value)[i] = sv;
            }
            py.Py_DecRef(x);
            if (py.PyErr_Occurred()) break;
        }
        if (py.PyErr_Occurred()) {
            py.Py_DecRef(res);
            res = NULL; /* -> exception path in finish */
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
    BEGIN(fn, PH_SETTABLE);
    if ((s = check_refs(I, fn, type, vr, nvr, value, 1)) != fmi2OK) return settle(I, s);
    if (nvr == 0) return fmi2OK;
    if (type == T_STRING)
        for (i = 0; i < nvr; i++)
            if (!((const fmi2String *)value)[i]) {
                logf_(I, fmi2Error, "%s: value[%zu] is NULL", fn, i);
                return settle(I, fmi2Error);
            }
    g = py.PyGILState_Ensure();
    if (type <= T_INTEGER && I->fast_set[type]) {
        s = fast_call(I, fn, N_FSET0 + type, vr, nvr, (void *)value,
                      type == T_REAL ? sizeof(fmi2Real) : sizeof(fmi2Integer), 0);
        py.PyGILState_Release(g);
        return settle(I, s);
    }
    vrs = vr_list(vr, nvr);
    if (vrs) vals = py.PyList_New((Py_ssize_t)nvr);
    for (i = 0; vals && i < nvr; i++) {
        PyObject *x;
        if (type == T_REAL) x = py.PyFloat_FromDouble(((const fmi2Real *)value)[i]);
        else if (type == T_INTEGER) x = py.PyLong_FromLong(((const fmi2Integer *)value)[i]);
        else if (type == T_BOOLEAN) {
            x = ((const fmi2Boolean *)value)[i] ? py.True : py.False;
            py.Py_IncRef(x);
        } else x = py.PyUnicode_FromString(((const fmi2String *)value)[i]);
        if (!x || py.PyList_SetItem(vals, (Py_ssize_t)i, x) != 0) {
            py.Py_DecRef(vals);
            vals = NULL;
        }
    }
    if (vrs && vals) res = py.PyObject_CallMethodObjArgs(I->obj, names[N_SET0 + type], vrs, vals, NULL);
    if (vrs) py.Py_DecRef(vrs);
    if (vals) py.Py_DecRef(vals);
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
static State *as_state(fmi2FMUstate s) {
    State *S = s;
    if (!S || S->magic != STATE_MAGIC) return NULL;
    return S;
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    PyGILState_STATE g;
    PyObject *res;
    State *S;
    fmi2Status s;
    BEGIN("fmi2GetFMUstate", PH_ANY_BUT_FATAL);
    if (!FMUstate) {
        logf_(I, fmi2Error, "fmi2GetFMUstate: FMUstate is NULL");
        return settle(I, fmi2Error);
    }
    if (*FMUstate && !(S = as_state(*FMUstate))) {
        logf_(I, fmi2Error, "fmi2GetFMUstate: *FMUstate is neither NULL nor a state of this FMU");
        return settle(I, fmi2Error);
    }
    g = py.PyGILState_Ensure();
    res = py.PyObject_CallMethodObjArgs(I->obj, names[N_GETSTATE], NULL);
    if (res) py.Py_IncRef(res); /* finish() drops one reference */
    s = finish(I, "fmi2GetFMUstate", res, R_VALUE);
    if (s > fmi2Warning) {
        if (res) py.Py_DecRef(res);
        py.PyGILState_Release(g);
        return settle(I, s);
    }
    S = *FMUstate ? (State *)*FMUstate : calloc(1, sizeof *S);
    if (!S) {
        py.Py_DecRef(res);
        py.PyGILState_Release(g);
        logf_(I, fmi2Error, "fmi2GetFMUstate: out of memory");
        return settle(I, fmi2Error);
    }
    if (S->py) py.Py_DecRef(S->py); /* reuse: replace the previous content */
    if (S->bytes) py.Py_DecRef(S->bytes);
    py.PyGILState_Release(g);
    S->magic = STATE_MAGIC;
    S->guid_hash = I->guid_hash;
    S->py = res;
    S->bytes = NULL;
    S->time = I->time;
    S->last_ok = I->last_ok;
    S->phase = I->phase;
    S->terminated = I->terminated;
    S->last_step = I->last_step;
    *FMUstate = S;
    return s;
}

static fmi2Status check_state(Instance *I, const char *fn, fmi2FMUstate st, State **out) {
    State *S = as_state(st);
    if (!S) {
        logf_(I, fmi2Error, "%s: not an FMU state of this binary (NULL or freed)", fn);
        return fmi2Error;
    }
    if (S->guid_hash != I->guid_hash) {
        logf_(I, fmi2Error, "%s: the FMU state belongs to another FMU (GUID differs)", fn);
        return fmi2Error;
    }
    *out = S;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    PyGILState_STATE g;
    PyObject *res;
    State *S;
    fmi2Status s;
    BEGIN("fmi2SetFMUstate", PH_ANY_BUT_FATAL);
    if ((s = check_state(I, "fmi2SetFMUstate", FMUstate, &S)) != fmi2OK) return settle(I, s);
    g = py.PyGILState_Ensure();
    res = py.PyObject_CallMethodObjArgs(I->obj, names[N_SETSTATE], S->py, NULL);
    s = finish(I, "fmi2SetFMUstate", res, R_PLAIN);
    py.PyGILState_Release(g);
    if (s <= fmi2Warning) {
        I->time = S->time;
        I->last_ok = S->last_ok;
        I->phase = S->phase;
        I->terminated = S->terminated;
        I->last_step = S->last_step;
        I->gave_up = 0;
    }
    return settle(I, s);
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *I = as_instance(c);
    State *S;
    PyGILState_STATE g;
    if (!I) return fmi2Error;
    if (!FMUstate || !*FMUstate) return fmi2OK;
    if (!(S = as_state(*FMUstate))) {
        logf_(I, fmi2Error, "fmi2FreeFMUstate: not an FMU state of this binary (already freed?)");
        return settle(I, fmi2Error);
    }
    if (python_alive()) {
        g = py.PyGILState_Ensure();
        if (S->py) py.Py_DecRef(S->py);
        if (S->bytes) py.Py_DecRef(S->bytes);
        py.PyGILState_Release(g);
    }
    S->magic = 0;
    free(S);
    *FMUstate = NULL;
    return fmi2OK;
}

#define HDR 72u
#define SER_VERSION 1u

/* the state's payload bytes (cached); GIL held; fmi2OK or error status */
static fmi2Status state_bytes(Instance *I, const char *fn, State *S, char **data, Py_ssize_t *n) {
    if (!S->bytes) {
        PyObject *res = py.PyObject_CallMethodObjArgs(I->obj, names[N_TOBYTES], S->py, NULL);
        fmi2Status s;
        if (res) py.Py_IncRef(res);
        s = finish(I, fn, res, R_VALUE);
        if (s > fmi2Warning) {
            if (res) py.Py_DecRef(res);
            return s;
        }
        S->bytes = res;
    }
    if (py.PyBytes_AsStringAndSize(S->bytes, data, n) != 0) {
        py.PyErr_Clear();
        py.Py_DecRef(S->bytes);
        S->bytes = NULL;
        logf_(I, fmi2Error, "%s: _fmu_state_to_bytes did not return bytes", fn);
        return fmi2Error;
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    PyGILState_STATE g;
    State *S;
    char *data;
    Py_ssize_t n = 0;
    fmi2Status s;
    BEGIN("fmi2SerializedFMUstateSize", PH_ANY_BUT_FATAL);
    if (!size) {
        logf_(I, fmi2Error, "fmi2SerializedFMUstateSize: size is NULL");
        return settle(I, fmi2Error);
    }
    if ((s = check_state(I, "fmi2SerializedFMUstateSize", FMUstate, &S)) != fmi2OK)
        return settle(I, s);
    g = py.PyGILState_Ensure();
    s = state_bytes(I, "fmi2SerializedFMUstateSize", S, &data, &n);
    py.PyGILState_Release(g);
    if (s == fmi2OK) *size = HDR + (size_t)n;
    return settle(I, s);
}

static void put32(char *p, uint32_t v) { memcpy(p, &v, 4); }
static void put64(char *p, uint64_t v) { memcpy(p, &v, 8); }
static void putd(char *p, double v) { memcpy(p, &v, 8); }
static uint32_t get32(const char *p) { uint32_t v; memcpy(&v, p, 4); return v; }
static uint64_t get64(const char *p) { uint64_t v; memcpy(&v, p, 8); return v; }
static double getd(const char *p) { double v; memcpy(&v, p, 8); return v; }

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                        fmi2Byte serializedState[], size_t size) {
    PyGILState_STATE g;
    State *S;
    char *data;
    Py_ssize_t n = 0;
    fmi2Status s;
    BEGIN("fmi2SerializeFMUstate", PH_ANY_BUT_FATAL);
    if ((s = check_state(I, "fmi2SerializeFMUstate", FMUstate, &S)) != fmi2OK) return settle(I, s);
    if (!serializedState) {
        logf_(I, fmi2Error, "fmi2SerializeFMUstate: serializedState is NULL");
        return settle(I, fmi2Error);
    }
    g = py.PyGILState_Ensure();
    s = state_bytes(I, "fmi2SerializeFMUstate", S, &data, &n);
    if (s == fmi2OK && size < HDR + (size_t)n) {
        logf_(I, fmi2Error, "fmi2SerializeFMUstate: size %zu is smaller than the serialized "
              "state (%zu bytes, see fmi2SerializedFMUstateSize)", size, HDR + (size_t)n);
        s = fmi2Error;
    }
    if (s == fmi2OK) {
        char *p = serializedState;
        memset(p, 0, HDR);
        memcpy(p, "SBCFMU2", 8);
        put32(p + 8, SER_VERSION);
        put32(p + 12, HDR);
        put64(p + 16, S->guid_hash);
        putd(p + 24, S->time);
        putd(p + 32, S->last_ok);
        put32(p + 40, (uint32_t)S->phase);
        put32(p + 44, (uint32_t)S->terminated);
        put32(p + 48, (uint32_t)S->last_step);
        put64(p + 56, (uint64_t)n);
        put64(p + 64, fnv1a(data, (size_t)n));
        memcpy(p + HDR, data, (size_t)n);
    }
    py.PyGILState_Release(g);
    return settle(I, s);
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                          size_t size, fmi2FMUstate *FMUstate) {
    PyGILState_STATE g;
    const char *p = serializedState, *why = NULL;
    PyObject *b, *res = NULL;
    State *S;
    fmi2Status s;
    uint32_t phase, term, last;
    BEGIN("fmi2DeSerializeFMUstate", PH_ANY_BUT_FATAL);
    if (!FMUstate || (!serializedState && size)) why = "NULL argument";
    else if (size < HDR) why = "shorter than the header (truncated)";
    else if (memcmp(p, "SBCFMU2", 8) != 0) why = "not an sbcontrol FMI 2 state (magic)";
    else if (get32(p + 8) != SER_VERSION || get32(p + 12) != HDR) why = "unsupported format version";
    else if (get64(p + 16) != I->guid_hash) why = "state of another FMU (GUID differs)";
    else if (get64(p + 56) != (uint64_t)(size - HDR)) why = "payload size does not match (truncated or padded)";
    else if (get64(p + 64) != fnv1a(p + HDR, size - HDR)) why = "checksum mismatch (corrupted)";
    phase = size >= HDR ? get32(p + 40) : 0;
    term = size >= HDR ? get32(p + 44) : 0;
    last = size >= HDR ? get32(p + 48) : 0;
    if (!why && (!(phase & PH_ANY_BUT_FATAL) || (phase & (phase - 1)) || term > 1 || last > fmi2Fatal ||
                 !isfinite(getd(p + 24)) || !isfinite(getd(p + 32))))
        why = "invalid header fields";
    if (why) {
        logf_(I, fmi2Error, "fmi2DeSerializeFMUstate: rejected %zu bytes: %s", size, why);
        return settle(I, fmi2Error);
    }
    g = py.PyGILState_Ensure();
    b = py.PyBytes_FromStringAndSize(p + HDR, (Py_ssize_t)(size - HDR));
    if (b) res = py.PyObject_CallMethodObjArgs(I->obj, names[N_FROMBYTES], b, NULL);
    if (res) py.Py_IncRef(res);
    s = finish(I, "fmi2DeSerializeFMUstate", res, R_VALUE);
    if (s > fmi2Warning || !(S = calloc(1, sizeof *S))) {
        if (res) py.Py_DecRef(res);
        if (b) py.Py_DecRef(b);
        py.PyGILState_Release(g);
        return settle(I, s > fmi2Warning ? s : fmi2Error);
    }
    S->magic = STATE_MAGIC;
    S->guid_hash = I->guid_hash;
    S->py = res;
    S->bytes = b; /* the payload it was made from */
    S->time = getd(p + 24);
    S->last_ok = getd(p + 32);
    S->phase = (int)phase;
    S->terminated = (int)term;
    S->last_step = (fmi2Status)last;
    py.PyGILState_Release(g);
    *FMUstate = S;
    return s;
}

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                               size_t nUnknown, const fmi2ValueReference vKnown[],
                                               size_t nKnown, const fmi2Real dvKnown[],
                                               fmi2Real dvUnknown[]) {
    BEGIN("fmi2GetDirectionalDerivative", PH_ANY_BUT_FATAL);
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
static fmi2Status derivative_call(fmi2Component c, const char *fn, int setting,
                                  const fmi2ValueReference vr[], size_t nvr,
                                  const fmi2Integer order[], fmi2Real *value) {
    PyGILState_STATE g;
    fmi2Status s;
    size_t i;
    int want = setting ? C_INPUT : C_OUTPUT;
    BEGIN(fn, setting ? PH_SETTABLE : PH_GETTABLE);
    if (!I->derivatives[setting ? 0 : 1]) {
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
    g = py.PyGILState_Ensure();
    s = fast_call_orders(I, fn, setting ? N_DSET : N_DGET, vr, nvr, order, value,
                         sizeof(fmi2Real), !setting);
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
    PyGILState_STATE g;
    PyObject *a, *b, *res = NULL;
    fmi2Status s;
    double t = currentCommunicationPoint, h = communicationStepSize;
    BEGIN("fmi2DoStep", PH_STEP_COMPLETE | PH_STEP_FAILED);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0)) {
        logf_(I, fmi2Error, "fmi2DoStep: currentCommunicationPoint %.17g and "
              "communicationStepSize %.17g must be finite with a step > 0", t, h);
        return settle(I, fmi2Error);
    }
    if (fabs(t - I->time) > 1e-9 * fmax(1.0, fabs(I->time))) {
        logf_(I, fmi2Error, "fmi2DoStep: currentCommunicationPoint %.17g differs from the FMU's "
              "time %.17g (start time plus the accepted steps)", t, I->time);
        return settle(I, fmi2Error);
    }
    g = py.PyGILState_Ensure();
    a = py.PyFloat_FromDouble(t);
    b = py.PyFloat_FromDouble(h);
    if (a && b) res = py.PyObject_CallMethodObjArgs(I->obj, names[N_DOSTEP], a, b, NULL);
    s = finish(I, "fmi2DoStep", res, R_DOSTEP);
    if (a) py.Py_DecRef(a);
    if (b) py.Py_DecRef(b);
    py.PyGILState_Release(g);
    if (s <= fmi2Warning) {
        I->time = I->last_ok = t + h;
        I->phase = PH_STEP_COMPLETE;
        I->gave_up = 0;
    } else if (s == fmi2Discard) {
        if (I->last_step == fmi2Discard && t == I->discard_t && h == I->discard_h && !I->gave_up) {
            I->gave_up = 1;
            logf_(I, fmi2Warning, "fmi2DoStep: the step from t = %.17g with h = %.17g was "
                  "discarded twice; fmi2Terminated is true until a step succeeds (set other "
                  "inputs, change the step, restore an FMU state or reset)", t, h);
        }
        I->discard_t = t;
        I->discard_h = h;
        I->last_ok = I->time;
        I->phase = PH_STEP_FAILED;
    }
    I->last_step = s;
    return settle(I, s);
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN("fmi2CancelStep", PH_ANY_BUT_FATAL);
    logf_(I, fmi2Error, "fmi2CancelStep: no asynchronous step is pending (fmi2DoStep never "
                        "returns fmi2Pending)");
    return settle(I, fmi2Error);
}

#define STATUS_PHASES (PH_STEP_COMPLETE | PH_STEP_FAILED | PH_TERMINATED | PH_ERROR)

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN("fmi2GetStatus", STATUS_PHASES);
    if (!value) return settle(I, fmi2Error);
    if (s == fmi2DoStepStatus) {
        *value = I->last_step;
        return fmi2OK;
    }
    logf_(I, fmi2Discard, "fmi2GetStatus: status kind %d is not available (no pending step)", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN("fmi2GetRealStatus", STATUS_PHASES);
    if (!value) return settle(I, fmi2Error);
    if (s == fmi2LastSuccessfulTime) {
        *value = I->last_ok;
        return fmi2OK;
    }
    logf_(I, fmi2Discard, "fmi2GetRealStatus: status kind %d is not a Real status", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    BEGIN("fmi2GetIntegerStatus", STATUS_PHASES);
    (void)value;
    logf_(I, fmi2Discard, "fmi2GetIntegerStatus: status kind %d is not an Integer status", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN("fmi2GetBooleanStatus", STATUS_PHASES);
    if (!value) return settle(I, fmi2Error);
    if (s == fmi2Terminated) {
        *value = (I->terminated || I->gave_up) ? fmi2True : fmi2False;
        return fmi2OK;
    }
    logf_(I, fmi2Discard, "fmi2GetBooleanStatus: status kind %d is not a Boolean status", (int)s);
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    BEGIN("fmi2GetStringStatus", STATUS_PHASES);
    if (value) *value = "";
    logf_(I, fmi2Discard, "fmi2GetStringStatus: status kind %d is not available (no pending "
                          "step)", (int)s);
    return fmi2Discard;
}
