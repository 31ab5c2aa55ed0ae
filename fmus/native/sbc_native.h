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
    PyObject *(*PyBytes_FromStringAndSize)(const char *, Py_ssize_t);
    int (*PyBytes_AsStringAndSize)(PyObject *, char **, Py_ssize_t *);
    PyObject *(*PyMemoryView_FromMemory)(char *, Py_ssize_t, int);
    PyObject *(*Py_CompileString)(const char *, const char *, int);
    PyObject *(*PyEval_EvalCode)(PyObject *, PyObject *, PyObject *);
    int (*Py_IsFinalizing)(void);                        /* optional (3.13: public name) */
    void (*Py_SetPythonHome)(const wchar_t *);          /* optional */
    wchar_t *(*Py_DecodeLocale)(const char *, size_t *); /* optional */
    PyObject *None, *True, *False;
};
extern SBC_HIDDEN struct sbc_python py;

/* the Python helpers (process lifetime): describe2/describe3(resources),
 * load(resources, module, class_pattern), format_exception(t, v, tb) */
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

static inline void sbc_put32(char *p, uint32_t v) { __builtin_memcpy(p, &v, 4); }
static inline void sbc_put64(char *p, uint64_t v) { __builtin_memcpy(p, &v, 8); }
static inline void sbc_putd(char *p, double v) { __builtin_memcpy(p, &v, 8); }
static inline uint32_t sbc_get32(const char *p) { uint32_t v; __builtin_memcpy(&v, p, 4); return v; }
static inline uint64_t sbc_get64(const char *p) { uint64_t v; __builtin_memcpy(&v, p, 8); return v; }
static inline double sbc_getd(const char *p) { double v; __builtin_memcpy(&v, p, 8); return v; }

/* FMU-state bytes: 0 magic[8]  8 u32 version  12 u32 header size  16 u64 FNV-1a(GUID)
 * 24 .. hdr-16 binary-specific fields  hdr-16 u64 payload size  hdr-8 u64 FNV-1a(payload)
 * then the payload.  sbc_state_header writes the common fields and the payload. */
SBC_HIDDEN void sbc_state_header(char *p, const char magic[8], uint32_t version, uint32_t hdr,
                                 uint64_t guid_hash, const char *payload, size_t n);
/* NULL if the common fields of `size` bytes are valid for this FMU, else why not */
SBC_HIDDEN const char *sbc_state_check(const char *p, size_t size, const char magic[8],
                                       uint32_t version, uint32_t hdr, uint64_t guid_hash);

/* --------------------------------------------------------- the Python slave */
#define SBC_MAX_CATEGORIES 32

typedef struct SbcSlave SbcSlave;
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
    PyObject *cls, *obj, *queue, *str_hold;
    PyObject *name_getq;         /* interned "_get_log_queue" */
};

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
/* install obj (reference stolen) as the slave, release the previous one; GIL held */
SBC_HIDDEN void sbc_adopt(SbcSlave *s, PyObject *obj);
/* describe + identity + class + first slave object.  describe: the helper to call,
 * take: the binary's reading of describe()'s result.  0 or -1 (logged); GIL held */
typedef int (*sbc_take_fn)(void *inst, PyObject *desc, const char *token, char *err, size_t n);
SBC_HIDDEN int sbc_open(SbcSlave *s, const char *fn, PyObject *describe, const char *pattern,
                        const char *module, const char *token, sbc_take_fn take, void *inst);
SBC_HIDDEN void sbc_release(SbcSlave *s);  /* drop the Python objects (if Python is alive) */
SBC_HIDDEN void sbc_free_memory(SbcSlave *s);

/* the fast array protocol: obj.<name>([vrs view,] values view); views released
 * afterwards (a view the slave kept is an error); GIL held */
SBC_HIDDEN int sbc_fast_call(const SbcSlave *s, const char *fn, PyObject *name, const void *vrs,
                             size_t vr_bytes, void *values, size_t value_bytes, int writable);
SBC_HIDDEN PyObject *sbc_uint_list(const uint32_t *v, size_t n); /* list of ints; GIL held */
/* a result sequence of exactly n floats -> out; status (logged); consumes res; GIL held */
SBC_HIDDEN int sbc_read_doubles(const SbcSlave *s, const char *fn, PyObject *res, double *out,
                                size_t n);

#endif
