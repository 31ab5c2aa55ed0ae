/*
 * What the sbcontrol native FMI binaries (fmi2_cs.c: FMI 2.0 co-simulation,
 * fmi3.c: FMI 3.0 co-simulation and model exchange) share; sbc_native.c is
 * compiled into each of them (every symbol here has hidden visibility, so two
 * binaries in one process never see each other's copy).
 *
 *   - the Python C API, resolved with dlsym (no Python.h): sbc_ensure_python loads
 *     the libpython the FMU was built with (or uses the host's), initializes it if
 *     nobody did, never finalizes it;
 *   - the Python helpers (modelDescription reading for FMI 2 and 3, slave class
 *     loading, traceback formatting) in one module per helper text;
 *   - the part of an instance that drives the Python slave (SbcSlave): logging with
 *     categories, draining the slave's LogMsg queue, Python exception -> logged
 *     traceback, method result -> status, construction / reconstruction of the
 *     slave, the fast array protocol (memoryviews over host buffers);
 *   - utilities: FNV-1a, RFC 8089 file URIs, native resource paths, the FMU-state
 *     byte header (magic, version, GUID hash, payload size and checksum).
 *
 * Statuses are ints 0..4 (OK, Warning, Discard, Error, Fatal): identical in FMI 2
 * and FMI 3.
 */
#ifndef SBC_NATIVE_H
#define SBC_NATIVE_H

#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

#define SBC_EXPORT __attribute__((visibility("default")))
#define SBC_HIDDEN __attribute__((visibility("hidden")))

enum { SBC_OK, SBC_WARNING, SBC_DISCARD, SBC_ERROR, SBC_FATAL };

/* --------------------------------------------------- Python C API via dlsym */
typedef struct _object PyObject;
typedef ssize_t Py_ssize_t;
typedef int PyGILState_STATE;

struct sbc_python {
    int (*Py_IsInitialized)(void);
    void (*Py_InitializeEx)(int);
    void *(*PyEval_SaveThread)(void);
    PyGILState_STATE (*PyGILState_Ensure)(void);
    void (*PyGILState_Release)(PyGILState_STATE);
    void (*Py_IncRef)(PyObject *);
    void (*Py_DecRef)(PyObject *);
    PyObject *(*PyErr_Occurred)(void);
    void (*PyErr_SetString)(PyObject *, const char *);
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
    PyObject *(*PyLong_FromLongLong)(long long);
    PyObject *(*PyLong_FromUnsignedLongLong)(unsigned long long);
    long (*PyLong_AsLong)(PyObject *);
    long long (*PyLong_AsLongLong)(PyObject *);
    unsigned long long (*PyLong_AsUnsignedLongLong)(PyObject *);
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
    PyObject *(*PyDict_SetDefault)(PyObject *, PyObject *, PyObject *);
    PyObject *(*PyBytes_FromStringAndSize)(const char *, Py_ssize_t);
    int (*PyBytes_AsStringAndSize)(PyObject *, char **, Py_ssize_t *);
    PyObject *(*PyMemoryView_FromMemory)(char *, Py_ssize_t, int);
    PyObject *(*Py_CompileString)(const char *, const char *, int);
    PyObject *(*PyEval_EvalCode)(PyObject *, PyObject *, PyObject *);
    int (*Py_IsFinalizing)(void);                        /* optional (3.13: public name) */
    void (*Py_SetPythonHome)(const wchar_t *);          /* optional */
    wchar_t *(*Py_DecodeLocale)(const char *, size_t *); /* optional */
    PyObject *None, *True, *False, *OverflowError;
};
extern SBC_HIDDEN struct sbc_python py;

/* the Python helpers (fmus/native/helpers.py, process lifetime):
 * describe2/describe3(resources, type_tags), load(resources, module, class_pattern),
 * format_exception(t, v, tb) */
extern SBC_HIDDEN PyObject *sbc_h_describe2, *sbc_h_describe3, *sbc_h_load, *sbc_h_format;

/* make the Python C API usable and intern the binary's method names (names[i] for
 * method_names[i]); 0, or -1 with err */
SBC_HIDDEN int sbc_ensure_python(const char *const *method_names, int count, PyObject **names,
                                 char *err, size_t n);
/* the interpreter can still run code (a Python host may be shutting down) */
SBC_HIDDEN int sbc_python_alive(void);

/* ----------------------------------------------------------------- utilities */
SBC_HIDDEN uint64_t sbc_fnv1a(const void *data, size_t n);
SBC_HIDDEN char *sbc_dupstr(const char *s);
SBC_HIDDEN char *sbc_escape_percent(const char *msg);     /* printf-safe copy */
SBC_HIDDEN char *sbc_vformat(const char *fmt, va_list ap); /* malloc'ed, NULL if no memory */
/* RFC 8089 file URI -> absolute path (malloc'ed, no trailing '/'); NULL + why */
SBC_HIDDEN char *sbc_uri_to_path(const char *uri, const char **why);
/* absolute native path (trailing separators dropped; a file: URI is decoded as above) */
SBC_HIDDEN char *sbc_native_path(const char *path, const char **why);
/* resources folder -> slave module name (malloc'ed) or NULL with err */
SBC_HIDDEN char *sbc_slave_module(const char *resources, const char *fn, char *err, size_t n);
SBC_HIDDEN char *sbc_utf8_copy(PyObject *o);              /* str(o) as UTF-8, GIL held */
/* the int ix (an index object) as a value in [lo, hi]: 0, or -1 with a Python
 * OverflowError naming `what` (checked narrowing); GIL held */
SBC_HIDDEN int sbc_int_in(PyObject *ix, long long lo, long long hi, const char *what,
                          long long *out);

static inline void sbc_put32(char *p, uint32_t v) { __builtin_memcpy(p, &v, 4); }
static inline void sbc_put64(char *p, uint64_t v) { __builtin_memcpy(p, &v, 8); }
static inline void sbc_putd(char *p, double v) { __builtin_memcpy(p, &v, 8); }
static inline uint32_t sbc_get32(const char *p) { uint32_t v; __builtin_memcpy(&v, p, 4); return v; }
static inline uint64_t sbc_get64(const char *p) { uint64_t v; __builtin_memcpy(&v, p, 8); return v; }
static inline double sbc_getd(const char *p) { double v; __builtin_memcpy(&v, p, 8); return v; }

/* --------------------------------------------------------- the Python slave */
#define SBC_MAX_CATEGORIES 32

typedef struct SbcSlave SbcSlave;

/* The slave's own value buffers, shared with the binary (FMI 2 only: value reference =
 * index into values).  A slave offering _sbc_shared_buffers() returns
 *     (keep, values address, n values, flags address, clock address, derivatives
 *      address, first value reference of the derivative group, its size, highest order)
 * at every (re)construction: float64 values[n], int64 flags[SBC_SH_COUNT], float64
 * clock[2] (the slave's time, the step size it last checked), float64
 * derivatives[order][size] (address 0: none), the memory of the objects in keep (held
 * until the slave is released), never reallocated.  The binary then reads and writes
 * them directly on the per-step paths whose outcome the slave would give without running
 * code (Real get with nothing to evaluate, Real set of finite inputs, input / output
 * derivatives in range, the doStep of a sampled role with nothing to evaluate), and
 * calls the slave everywhere else (its messages, its statuses).  flags: DIRTY (inputs
 * changed since the last evaluation: the binary sets it on a set, the slave clears
 * it), HOOK (a read of outputs while DIRTY needs
 * _sbc_refresh() first: a sampled role), DEGREE (of the input polynomial of the next
 * step: the highest order with a non-zero input derivative, 0: held inputs; whoever
 * changes the derivatives updates it), STEP_READY (a sampled role whose doStep with the
 * step size clock[1] would only advance its time while not DIRTY: evaluated outputs,
 * finite, no error), RESAMPLE (after such a step the outputs are due again: DIRTY). */
enum { SBC_SH_DIRTY, SBC_SH_HOOK, SBC_SH_DEGREE, SBC_SH_STEP_READY, SBC_SH_RESAMPLE,
       SBC_SH_COUNT };
typedef struct {
    PyObject *keep;              /* NULL: no shared buffers (every call goes to Python) */
    double *values, *deriv, *clock;
    int64_t *flags;
    size_t n, dstart, dn;
    int dorder;
} SbcShared;
/* hand one message to the host's logger (already filtered) */
typedef void (*sbc_emit_fn)(const SbcSlave *s, int status, const char *category, const char *msg);

struct SbcSlave {
    char *name, *resources;
    uint64_t guid_hash;
    sbc_emit_fn emit;
    void *env;                   /* host's environment pointer, for emit */
    void *logger;                /* host's logger callback, for emit */
    int fmi;                     /* 2 or 3: names statuses in messages (fmi2Error, ...) */
    int logging_on, ncats, cat_on[SBC_MAX_CATEGORIES], visible;
    char *cats[SBC_MAX_CATEGORIES];
    PyObject *cls, *obj, *queue;
    SbcShared sh;                /* the slave's shared buffers (sbc_adopt), if it has them */
    char **strs;                 /* the last string getter's values (owned copies) */
    size_t nstrs;
    PyObject *name_getq;         /* interned "_get_log_queue" */
};

/* n empty slots for the strings a string getter returns (owned by s, valid until its
 * next string getter call or the instance's end; the previous ones freed); NULL: no memory */
SBC_HIDDEN char **sbc_string_slots(SbcSlave *s, size_t n);

/* ------------------------------------------------------ state machine */
/* the error and fatal states of both binaries (their other states are lower bits) */
#define SBC_PH_ERROR (1 << 12)
#define SBC_PH_FATAL (1 << 13)
/* Error -> error state, Fatal -> fatal state; returns status */
SBC_HIDDEN int sbc_settle(int *phase, int status);
/* name of a state: names[i] for the bit 1 << i, the error and fatal states */
SBC_HIDDEN const char *sbc_phase_name(const char *const *names, int n, int phase);
/* OK if *phase is in mask, else the status to return (logged, state settled) */
SBC_HIDDEN int sbc_allowed(const SbcSlave *s, int *phase, const char *fn, int mask,
                           const char *const *names, int n, const char *machine);
/* Live handles: every instance and FMU state this binary hands out is registered until
 * it is freed; a freed, foreign or garbage handle is found out without reading it. */
enum { SBC_LIVE_INSTANCE = 1, SBC_LIVE_STATE = 2 };
SBC_HIDDEN int sbc_live_add(const void *p, int kind);    /* 0, or -1: out of memory */
SBC_HIDDEN int sbc_live_remove(const void *p, int kind); /* 1 if p was live (now not) */
SBC_HIDDEN int sbc_live(const void *p, int kind);        /* 1 if p is live */
SBC_HIDDEN void sbc_clear_magic(uint32_t *magic);        /* a store the compiler keeps */
/* the live instance behind a handle whose first field is `magic`, or NULL */
SBC_HIDDEN void *sbc_instance(void *handle, uint32_t magic);
/* the co-simulation clock: time = start + accepted steps; a discarded step commits
 * nothing; gave_up: the same step (t, h) was discarded twice in a row */
typedef struct {
    double time, last_ok, discard_t, discard_h;
    int gave_up, last_step;
} SbcClock;
/* slave.do_step(t, h) after checking t == clock time and h > 0 (Error, logged);
 * result: bool / status int / object with .status and .terminateSimulation (sets
 * *terminate); OK/Warning advance the clock, Discard keeps it (gave_up logged, with
 * `flag` naming what the master sees).  GIL taken inside. */
SBC_HIDDEN int sbc_do_step(const SbcSlave *s, SbcClock *k, const char *fn, PyObject *method,
                           double t, double h, const char *flag, int *terminate);

SBC_HIDDEN const char *sbc_status_category(int status);
SBC_HIDDEN int sbc_category_enabled(const SbcSlave *s, const char *category);
SBC_HIDDEN void sbc_vlog(const SbcSlave *s, int status, const char *category, const char *fmt,
                         va_list ap);
__attribute__((format(printf, 3, 4)))
SBC_HIDDEN void sbc_log(const SbcSlave *s, int status, const char *fmt, ...);
/* fmiXSetDebugLogging: the status to return (Warning for unknown categories) */
SBC_HIDDEN int sbc_set_debug_logging(SbcSlave *s, const char *fn, int on, size_t n,
                                     const char *const categories[]);

SBC_HIDDEN void sbc_drain_log(const SbcSlave *s);     /* GIL held */
/* log the fetched exception (t, v, tb: references stolen) with its traceback; GIL held */
SBC_HIDDEN void sbc_log_exception(const SbcSlave *s, const char *fn, PyObject *t, PyObject *v,
                                  PyObject *tb);
SBC_HIDDEN void sbc_log_pending(const SbcSlave *s, const char *fn); /* fetch + log; GIL held */

enum { SBC_R_PLAIN, SBC_R_DOSTEP, SBC_R_VALUE }; /* R_VALUE: the result is data */
/* map a method result (new reference, consumed; NULL: the pending exception) to a
 * status and drain the log; GIL held */
SBC_HIDDEN int sbc_finish(const SbcSlave *s, const char *fn, PyObject *res, int kind);
/* obj.<name>() -> status (takes the GIL) */
SBC_HIDDEN int sbc_call0(const SbcSlave *s, const char *fn, PyObject *name);

/* modelDescription row as the helpers return it */
typedef struct {
    long vr, type, causality, variability, initial, size;
    char *name;
} SbcRow;
/* rows of describe*()'s result (a sequence of 7-tuples); GIL held; count or -1 */
SBC_HIDDEN long sbc_rows(PyObject *rows, SbcRow **out);
SBC_HIDDEN void sbc_free_rows(SbcRow *rows, long n);
/* GUID / instantiation token and log categories; GIL held; 0 or -1 with err */
SBC_HIDDEN int sbc_take_identity(SbcSlave *s, PyObject *token, PyObject *cats, const char *given,
                                 const char *what, char *err, size_t n);

/* a new slave object cls(instance_name=, resources=, visible=); GIL held; NULL logged */
SBC_HIDDEN PyObject *sbc_make_slave(const SbcSlave *s, const char *fn);
/* install obj (reference stolen) as the slave, release the previous one, take its
 * shared buffers (s->sh); GIL held */
SBC_HIDDEN void sbc_adopt(SbcSlave *s, PyObject *obj);
/* obj._sbc_refresh(): evaluate the outputs of changed inputs (a sampled role) before a
 * direct read.  OK, Discard (the evaluation failed: logged, the outputs are NaN) or Error
 * (an exception, logged).  Takes the GIL. */
SBC_HIDDEN int sbc_refresh(const SbcSlave *s, const char *fn);
/* describe + identity + class + first slave object.  describe: the helper to call
 * (with the binary's type tags),
 * take: the binary's reading of describe()'s result.  0 or -1 (logged); GIL held */
typedef int (*sbc_take_fn)(void *inst, PyObject *desc, const char *token, char *err, size_t n);
SBC_HIDDEN int sbc_open(SbcSlave *s, const char *fn, PyObject *describe,
                        const char *const *type_tags, int n_types, const char *pattern,
                        const char *module, const char *token, sbc_take_fn take, void *inst);
/* fmiXInstantiate's common part */
typedef struct {
    const char *fn;            /* the instantiate function's name */
    const char *refuse;        /* why the binary refuses these arguments, or NULL */
    const char *location;      /* the resource location as given */
    char *(*decode)(const char *location, const char **why); /* -> resources path */
    const char *token;         /* the GUID / instantiation token given */
    PyObject **describe;       /* &sbc_h_describe2 or &sbc_h_describe3 */
    const char *const *type_tags; /* XML type elements in the order of the binary's T_* codes */
    int n_types;
    const char *pattern;       /* regex of the slave's class statement */
    const char *const *method_names;
    int n_methods;
    PyObject **names;          /* the binary's interned method names */
    sbc_take_fn take;          /* reads describe()'s result into the instance */
    void (*adopted)(void *inst); /* the slave object is (re)installed; GIL held */
} SbcStart;
/* s (inside the zeroed instance inst) gets name, logger and flags; then the checks,
 * Python, the modelDescription and the first slave object.  0, or -1 (logged) */
SBC_HIDDEN int sbc_start(SbcSlave *s, void *inst, const SbcStart *spec, const char *name,
                         void *logger, void *env, sbc_emit_fn emit, int fmi, int logging_on,
                         int visible);
/* fmiXReset: a new slave object (the old one is released only once it exists) */
SBC_HIDDEN int sbc_reset(SbcSlave *s, const char *fn, void (*adopted)(void *inst), void *inst);
SBC_HIDDEN void sbc_release(SbcSlave *s);  /* drop the Python objects (if Python is alive) */
SBC_HIDDEN void sbc_free_memory(SbcSlave *s);

/* the fast array protocol: obj.<name>([vrs view,] values view); views released
 * afterwards (a view the slave kept is an error); GIL held */
SBC_HIDDEN int sbc_fast_call(const SbcSlave *s, const char *fn, PyObject *name, const void *vrs,
                             size_t vr_bytes, void *values, size_t value_bytes, int writable);
/* the same with a read-only orders view between vrs and values (input / output
 * derivatives): obj.<name>(vrs, orders, values) */
SBC_HIDDEN int sbc_fast_call_orders(const SbcSlave *s, const char *fn, PyObject *name,
                                    const void *vrs, size_t vr_bytes, const void *orders,
                                    size_t order_bytes, void *values, size_t value_bytes,
                                    int writable);
/* has[i] = the slave has the method names[i] (i < n); GIL held */
SBC_HIDDEN void sbc_has_methods(PyObject *obj, const char *const *names, int n, int *has);
SBC_HIDDEN PyObject *sbc_uint_list(const uint32_t *v, size_t n); /* list of ints; GIL held */
/* a result sequence of exactly n floats -> out; status (logged); consumes res; GIL held */
SBC_HIDDEN int sbc_read_doubles(const SbcSlave *s, const char *fn, PyObject *res, double *out,
                                size_t n);


/* ------------------------------------------------------------- FMU states
 * C objects of both binaries: owning FMU's GUID hash, clock, three binary-specific
 * fields (state-machine state, flags, last doStep status), the Python state and its
 * bytes.  Serialized (native byte order), 72-byte header:
 *   0 magic[8]  8 u32 version=2  12 u32 header size=72  16 u64 FNV-1a(GUID/token)
 *   24 f64 time  32 f64 last successful time  40, 44, 48 u32 fields  52 u32 0 (checked)
 *   56 u64 payload size  64 u64 FNV-1a(bytes 0..63, payload)  72 payload = _fmu_state_to_bytes(state)
 * Functions return statuses and log; GIL taken inside. */
#define SBC_STATE_HDR 72u
typedef struct {
    uint32_t magic;
    uint64_t guid_hash;
    PyObject *py, *bytes;
    double time, last_ok;
    uint32_t f[3];
} SbcState;
/* fmiXGetFMUstate: the slave's _get_fmu_state() into a new or the reused *FMUstate */
SBC_HIDDEN int sbc_state_get(const SbcSlave *s, const char *fn, PyObject *method, void **FMUstate,
                             double time, double last_ok, const uint32_t f[3]);
/* a state of this FMU or NULL (logged) */
SBC_HIDDEN SbcState *sbc_state_of(const SbcSlave *s, const char *fn, void *st);
/* slave._set_fmu_state(S.py) -> status */
SBC_HIDDEN int sbc_state_restore(const SbcSlave *s, const char *fn, PyObject *method,
                                 const SbcState *S);
SBC_HIDDEN int sbc_state_free(const SbcSlave *s, const char *fn, void **FMUstate);
SBC_HIDDEN int sbc_state_size(const SbcSlave *s, const char *fn, PyObject *tobytes, void *st,
                              size_t *size);
SBC_HIDDEN int sbc_state_serialize(const SbcSlave *s, const char *fn, PyObject *tobytes, void *st,
                                   char *buf, size_t size, const char magic[8]);
/* NULL if the binary's fields are valid for the instance, else why not */
typedef const char *(*sbc_fields_fn)(const void *inst, const uint32_t f[3]);
/* bytes -> a new state; truncated/foreign/corrupted bytes or bad fields are rejected
 * before Python sees the payload */
SBC_HIDDEN int sbc_state_deserialize(const SbcSlave *s, const char *fn, PyObject *frombytes,
                                     const char *p, size_t size, const char magic[8],
                                     sbc_fields_fn check, const void *inst, void **FMUstate);

/* ------------------------------------------------- a binary's descriptor
 * What the shared layer needs to know of a binary's instances and FMU states, stated
 * once per binary (a const object) instead of names the includer must define.  Every
 * instance struct starts with its uint32_t magic and holds an SbcSlave, its state-machine
 * state (int) and an SbcClock at the given offsets. */
typedef struct SbcBinary {
    uint32_t magic;                    /* the instance's first field */
    size_t slave_at, phase_at, clock_at; /* offsetof(Instance, s / phase / k) */
    const char *const *phase_names;    /* names of the state bits 1 << i */
    int n_phases;
    const char *(*machine)(const void *inst); /* "co-simulation", "model-exchange" */
    /* FMU states */
    PyObject **names;                  /* the binary's interned method names */
    int get_state, set_state, to_bytes, from_bytes; /* indices into names */
    int any_phase;                     /* the states where the FMU-state functions run */
    const char *state_tag;             /* 8 bytes with the NUL: "SBCFMU2", "SBCFMU3" */
    void (*state_fields)(const void *inst, uint32_t f[3]);    /* what a state saves */
    void (*restore_fields)(void *inst, const SbcState *S);    /* after a restore */
    sbc_fields_fn fields_problem;      /* NULL if a state's fields are valid */
} SbcBinary;

static inline SbcSlave *sbc_slave(const SbcBinary *b, void *inst) {
    return (SbcSlave *)(void *)((char *)inst + b->slave_at);
}
static inline int *sbc_phase(const SbcBinary *b, void *inst) {
    return (int *)(void *)((char *)inst + b->phase_at);
}
static inline SbcClock *sbc_clock(const SbcBinary *b, void *inst) {
    return (SbcClock *)(void *)((char *)inst + b->clock_at);
}
/* The start of every instance function: the live instance behind the handle c if fn
 * may run in its state (mask), else NULL with *status the status to return (logged;
 * a foreign or freed handle: Error, nothing read). */
SBC_HIDDEN void *sbc_begin(const SbcBinary *b, void *c, const char *fn, int mask, int *status);
/* Error -> the error state, Fatal -> the fatal state; returns status */
SBC_HIDDEN int sbc_settle_in(const SbcBinary *b, void *inst, int status);

/* The six FMU-state functions (fmiXGetFMUstate ... fmiXDeSerializeFMUstate) of a binary,
 * whose exported functions forward to them with their own name fn. */
SBC_HIDDEN int sbc_get_fmu_state(const SbcBinary *b, void *c, const char *fn, void **FMUstate);
SBC_HIDDEN int sbc_set_fmu_state(const SbcBinary *b, void *c, const char *fn, void *FMUstate);
SBC_HIDDEN int sbc_free_fmu_state(const SbcBinary *b, void *c, const char *fn, void **FMUstate);
SBC_HIDDEN int sbc_fmu_state_size(const SbcBinary *b, void *c, const char *fn, void *FMUstate,
                                  size_t *size);
SBC_HIDDEN int sbc_serialize_fmu_state(const SbcBinary *b, void *c, const char *fn,
                                       void *FMUstate, void *buf, size_t size);
SBC_HIDDEN int sbc_deserialize_fmu_state(const SbcBinary *b, void *c, const char *fn,
                                         const void *buf, size_t size, void **FMUstate);

/* The six exported FMU-state functions of a binary, every name given: the status,
 * instance, state and byte types, the descriptor B and the six function names. */
#define SBC_FMU_STATE_EXPORTS(Status, Handle, State, Byte, B, GetN, SetN, FreeN, SizeN, SerN,  \
                              DeserN)                                                        \
    SBC_EXPORT Status GetN(Handle c, State *st) {                                           \
        return (Status)sbc_get_fmu_state(B, c, #GetN, st);                                  \
    }                                                                                       \
    SBC_EXPORT Status SetN(Handle c, State st) {                                            \
        return (Status)sbc_set_fmu_state(B, c, #SetN, st);                                  \
    }                                                                                       \
    SBC_EXPORT Status FreeN(Handle c, State *st) {                                          \
        return (Status)sbc_free_fmu_state(B, c, #FreeN, st);                                \
    }                                                                                       \
    SBC_EXPORT Status SizeN(Handle c, State st, size_t *size) {                             \
        return (Status)sbc_fmu_state_size(B, c, #SizeN, st, size);                          \
    }                                                                                       \
    SBC_EXPORT Status SerN(Handle c, State st, Byte serialized[], size_t size) {            \
        return (Status)sbc_serialize_fmu_state(B, c, #SerN, st, serialized, size);          \
    }                                                                                       \
    SBC_EXPORT Status DeserN(Handle c, const Byte serialized[], size_t size, State *st) {   \
        return (Status)sbc_deserialize_fmu_state(B, c, #DeserN, serialized, size, st);      \
    }

/* ------------------------------------------------------ Python references
 * Every reference this layer and the binaries give up goes through these. */
SBC_HIDDEN void sbc_drop(PyObject *o);           /* release o (NULL: nothing) */
SBC_HIDDEN void sbc_clear(PyObject **o);         /* release *o and set it NULL */
SBC_HIDDEN void sbc_drop_all(PyObject **o, size_t n); /* release o[0..n) (NULLs skipped) */
SBC_HIDDEN PyObject *sbc_keep(PyObject *o);      /* a new reference to o (NULL: NULL) */

#endif
