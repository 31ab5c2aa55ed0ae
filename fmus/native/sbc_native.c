/*
 * Shared part of the sbcontrol native FMI binaries (see sbc_native.h).
 */
#define _GNU_SOURCE
#include "sbc_native.h"

#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <wchar.h>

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

#define PY_FILE_INPUT 257
#define PYBUF_READ 0x100
#define PYBUF_WRITE 0x200

SBC_HIDDEN struct sbc_python py;
SBC_HIDDEN PyObject *sbc_h_describe2, *sbc_h_describe3, *sbc_h_load, *sbc_h_format;
static PyObject *h_add_site, *n_release, *n_getq;

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_ready; /* Python usable and helpers loaded */
static int g_owned; /* we initialized the interpreter (never finalized anyway) */

/* describe2/describe3 rows: (valueReference, type, causality, variability, initial,
 * number of elements, name).  FMI 2 types: Real 0, Integer/Enumeration 1, Boolean 2,
 * String 3; FMI 3 types: the order of fmi3.c's T_* codes. */
static const char HELPER_SOURCE[] =
    "import os, re, sys, traceback\n"
    "_ADDED = []\n"
    "_CAUS = {'parameter': 0, 'calculatedParameter': 1, 'input': 2, 'output': 3, 'local': 4,\n"
    "         'independent': 5, 'structuralParameter': 6}\n"
    "_VARI = {'constant': 0, 'fixed': 1, 'tunable': 2, 'discrete': 3, 'continuous': 4}\n"
    "_INIT = {None: 0, 'exact': 1, 'approx': 2, 'calculated': 3}\n"
    "_T2 = {'Real': 0, 'Integer': 1, 'Enumeration': 1, 'Boolean': 2, 'String': 3}\n"
    "_T3 = {'Float32': 0, 'Float64': 1, 'Int8': 2, 'UInt8': 3, 'Int16': 4, 'UInt16': 5,\n"
    "       'Int32': 6, 'UInt32': 7, 'Int64': 8, 'Enumeration': 8, 'UInt64': 9,\n"
    "       'Boolean': 10, 'String': 11, 'Binary': 12, 'Clock': 13}\n"
    "def _root(resources):\n"
    "    import xml.etree.ElementTree as ET\n"
    "    path = os.path.join(resources, 'sbcontrol_native', 'modelDescription.xml')\n"
    "    if not os.path.isfile(path):\n"
    "        path = os.path.join(os.path.dirname(resources), 'modelDescription.xml')\n"
    "    return path, ET.parse(path).getroot()\n"
    "def _cats(root):\n"
    "    return [str(c.get('name')) for c in root.iter('Category')]\n"
    "def describe2(resources):\n"
    "    path, root = _root(resources)\n"
    "    rows = []\n"
    "    for sv in root.iter('ScalarVariable'):\n"
    "        kind = [_T2[c.tag] for c in sv if c.tag in _T2]\n"
    "        if not kind:\n"
    "            raise ValueError(f\"{path}: variable {sv.get('name')!r} has no type\")\n"
    "        rows.append((int(sv.get('valueReference')), kind[0],\n"
    "                     _CAUS[sv.get('causality', 'local')],\n"
    "                     _VARI[sv.get('variability', 'continuous')], _INIT[sv.get('initial')],\n"
    "                     1, str(sv.get('name'))))\n"
    "    return (str(root.get('guid') or ''), rows, _cats(root),\n"
    "            root.find('CoSimulation') is not None)\n"
    "def describe3(resources):\n"
    "    path, root = _root(resources)\n"
    "    mv = root.find('ModelVariables')\n"
    "    elems = [e for e in (mv if mv is not None else ()) if e.tag in _T3]\n"
    "    start = {int(e.get('valueReference')): e.get('start') for e in elems}\n"
    "    rows = []\n"
    "    for e in elems:\n"
    "        size = 1\n"
    "        for d in e.findall('Dimension'):\n"
    "            if d.get('start') is not None:\n"
    "                size *= int(d.get('start'))\n"
    "            else:\n"
    "                size *= int(str(start[int(d.get('valueReference'))]).split()[0])\n"
    "        real = e.tag in ('Float32', 'Float64')\n"
    "        rows.append((int(e.get('valueReference')), _T3[e.tag],\n"
    "                     _CAUS[e.get('causality', 'local')],\n"
    "                     _VARI[e.get('variability', 'continuous' if real else 'discrete')],\n"
    "                     _INIT[e.get('initial')], size, str(e.get('name'))))\n"
    "    size = {r[0]: r[5] for r in rows}\n"
    "    ms = root.find('ModelStructure')\n"
    "    def count(tag):\n"
    "        return 0 if ms is None else sum(size[int(u.get('valueReference'))]\n"
    "                                        for u in ms.iter(tag))\n"
    "    cs, me = root.find('CoSimulation'), root.find('ModelExchange')\n"
    "    event_mode = cs is not None and cs.get('hasEventMode') == 'true'\n"
    "    return (str(root.get('instantiationToken') or ''), rows, _cats(root), cs is not None,\n"
    "            me is not None, count('ContinuousStateDerivative'), count('EventIndicator'),\n"
    "            event_mode)\n"
    "def load(resources, module, pattern):\n"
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
    "    m = re.search(pattern, text, re.M)\n"
    "    if m is None:\n"
    "        raise LookupError(f'{path} defines no slave class (pattern {pattern!r})')\n"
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

/* ---------------------------------------------------------------- utilities */
uint64_t sbc_fnv1a(const void *data, size_t n) {
    const unsigned char *p = data;
    uint64_t h = 1469598103934665603ull;
    size_t i;
    for (i = 0; i < n; i++) {
        h ^= p[i];
        h *= 1099511628211ull;
    }
    return h;
}

char *sbc_dupstr(const char *s) {
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

/* printf-safe copy: "%%" -> '%', then every '%' -> "%%" */
char *sbc_escape_percent(const char *msg) {
    size_t n = 0;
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
    return out;
}

char *sbc_vformat(const char *fmt, va_list ap) {
    va_list ap2;
    char *buf;
    int n;
    va_copy(ap2, ap);
    n = vsnprintf(NULL, 0, fmt, ap2);
    va_end(ap2);
    if (n < 0 || !(buf = malloc((size_t)n + 1))) return NULL;
    vsnprintf(buf, (size_t)n + 1, fmt, ap);
    return buf;
}

static int hexval(int ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

char *sbc_uri_to_path(const char *uri, const char **why) {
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

char *sbc_native_path(const char *path, const char **why) {
    char *out, *q;
    if (!path || !path[0]) {
        *why = "resourcePath is NULL or empty (this FMU needs its resources folder)";
        return NULL;
    }
    if (strncasecmp(path, "file:", 5) == 0) { /* some importers pass a URI anyway */
        out = sbc_uri_to_path(path, why);
        if (!out) *why = "resourcePath is a file: URI that cannot be decoded";
        return out;
    }
    if (path[0] != '/') {
        *why = "resourcePath is not an absolute path";
        return NULL;
    }
    if (!(out = sbc_dupstr(path))) {
        *why = "out of memory";
        return NULL;
    }
    q = out + strlen(out);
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
    return sbc_dupstr(buf);
}

char *sbc_slave_module(const char *resources, const char *fn, char *err, size_t n) {
    struct stat sb;
    char *modfile, *module;
    if (stat(resources, &sb) != 0 || !S_ISDIR(sb.st_mode)) {
        snprintf(err, n, "%s: the resources folder '%s' does not exist", fn, resources);
        return NULL;
    }
    if (!(modfile = malloc(strlen(resources) + 32))) {
        snprintf(err, n, "%s: out of memory", fn);
        return NULL;
    }
    sprintf(modfile, "%s/slavemodule.txt", resources);
    module = read_first_line(modfile);
    if (!module || !module[0]) {
        snprintf(err, n, "%s: cannot read the slave module name from '%s'", fn, modfile);
        free(module);
        module = NULL;
    }
    free(modfile);
    return module;
}

char *sbc_utf8_copy(PyObject *o) {
    Py_ssize_t n = 0;
    const char *s;
    PyObject *str;
    char *out;
    if (!o) return sbc_dupstr("");
    str = py.PyObject_Str(o);
    if (!str) {
        py.PyErr_Clear();
        return sbc_dupstr("(unprintable)");
    }
    s = py.PyUnicode_AsUTF8AndSize(str, &n);
    if (!s) {
        py.PyErr_Clear();
        py.Py_DecRef(str);
        return sbc_dupstr("(undecodable)");
    }
    out = malloc((size_t)n + 1);
    if (out) {
        memcpy(out, s, (size_t)n);
        out[n] = '\0';
    }
    py.Py_DecRef(str);
    return out;
}

/* ------------------------------------------------------------ Python loading */
static void *resolve(void *h, const char *name, char *err, size_t n) {
    void *p = dlsym(h, name);
    if (!p && err[0] == '\0') snprintf(err, n, "libpython has no symbol %s", name);
    return p;
}

static PyObject *helper(PyObject *dict, const char *name, int *missing) {
    PyObject *f = py.PyDict_GetItemString(dict, name);
    if (f) py.Py_IncRef(f);
    else *missing = 1;
    return f;
}

static int load_helpers(char *err, size_t n) {
    PyObject *mod, *dict, *code, *res, *builtins;
    char modname[64];
    int missing = 0;
    /* one module per helper text: binaries built from other sources keep theirs */
    snprintf(modname, sizeof modname, "_sbcontrol_native_%016llx",
             (unsigned long long)sbc_fnv1a(HELPER_SOURCE, sizeof HELPER_SOURCE - 1));
    mod = py.PyImport_AddModule(modname); /* borrowed; shared by reloads */
    if (!mod) goto fail;
    dict = py.PyModule_GetDict(mod);
    if (!py.PyDict_GetItemString(dict, "load")) {
        builtins = py.PyImport_ImportModule("builtins");
        if (!builtins || py.PyDict_SetItemString(dict, "__builtins__", builtins) != 0) goto fail;
        py.Py_DecRef(builtins);
        code = py.Py_CompileString(HELPER_SOURCE, "<sbcontrol native FMI helpers>", PY_FILE_INPUT);
        if (!code) goto fail;
        res = py.PyEval_EvalCode(code, dict, dict);
        py.Py_DecRef(code);
        if (!res) goto fail;
        py.Py_DecRef(res);
    }
    sbc_h_describe2 = helper(dict, "describe2", &missing);
    sbc_h_describe3 = helper(dict, "describe3", &missing);
    sbc_h_load = helper(dict, "load", &missing);
    sbc_h_format = helper(dict, "format_exception", &missing);
    h_add_site = helper(dict, "add_site_dirs", &missing);
    n_release = py.PyUnicode_InternFromString("release");
    n_getq = py.PyUnicode_InternFromString("_get_log_queue");
    if (missing || !n_release || !n_getq) goto fail;
    return 0;
fail:
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    snprintf(err, n, "cannot set up the Python helpers of the native FMU binary");
    return -1;
}

static int load_python(char *err, size_t n) {
    void *h = NULL;
    int i;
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
            return -1;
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
    SYM(PyLong_FromLong); SYM(PyLong_FromUnsignedLong); SYM(PyLong_FromLongLong);
    SYM(PyLong_FromUnsignedLongLong); SYM(PyLong_AsLong); SYM(PyLong_AsLongLong);
    SYM(PyLong_AsUnsignedLongLong); SYM(PyNumber_Index);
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
    if (err[0]) return -1;
    if (!py.None || !py.True || !py.False) {
        snprintf(err, n, "libpython has no _Py_NoneStruct/_Py_TrueStruct/_Py_FalseStruct");
        return -1;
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
            return -1;
        }
        g_owned = 1;
        (void)py.PyEval_SaveThread(); /* release the GIL; calls take it with PyGILState_Ensure */
    }
    return 0;
}

int sbc_ensure_python(const char *const *method_names, int count, PyObject **names, char *err,
                      size_t n) {
    int rc = -1, i;
    PyGILState_STATE g;
    pthread_mutex_lock(&g_lock);
    err[0] = '\0';
    if (!g_ready && load_python(err, n) != 0) goto out;
    g = py.PyGILState_Ensure();
    rc = g_ready ? 0 : load_helpers(err, n);
    if (rc == 0 && !g_ready && g_owned && SBC_SITE_DIRS[0]) {
        PyObject *dirs = py.PyUnicode_FromString(SBC_SITE_DIRS), *r = NULL;
        if (dirs) r = py.PyObject_CallFunctionObjArgs(h_add_site, dirs, NULL);
        if (!r) py.PyErr_Clear();
        if (r) py.Py_DecRef(r);
        if (dirs) py.Py_DecRef(dirs);
    }
    if (rc == 0) g_ready = 1;
    for (i = 0; rc == 0 && i < count; i++)
        if (!names[i] && !(names[i] = py.PyUnicode_InternFromString(method_names[i]))) rc = -1;
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    py.PyGILState_Release(g);
    if (rc != 0 && !err[0]) snprintf(err, n, "cannot intern the slave's method names");
out:
    pthread_mutex_unlock(&g_lock);
    return rc;
}

int sbc_python_alive(void) {
    return py.Py_IsInitialized() && !(py.Py_IsFinalizing && py.Py_IsFinalizing());
}

/* ------------------------------------------------------------ state machine */
int sbc_settle(int *phase, int status) {
    if (status == SBC_FATAL) *phase = SBC_PH_FATAL;
    else if (status == SBC_ERROR && *phase != SBC_PH_FATAL) *phase = SBC_PH_ERROR;
    return status;
}

const char *sbc_phase_name(const char *const *names, int n, int phase) {
    int i;
    if (phase == SBC_PH_ERROR) return "the error state";
    if (phase == SBC_PH_FATAL) return "the fatal state";
    for (i = 0; i < n; i++)
        if (phase == 1 << i) return names[i];
    return "an unknown state";
}

void *sbc_instance(void *handle, uint32_t magic) {
    return (handle && *(const uint32_t *)handle == magic) ? handle : NULL;
}

int sbc_allowed(const SbcSlave *s, int *phase, const char *fn, int mask,
                const char *const *names, int n, const char *machine) {
    if (*phase & mask) return SBC_OK;
    if (*phase == SBC_PH_FATAL) {
        sbc_log(s, SBC_FATAL, "%s: the instance is in the fatal state; only fmi%dFreeInstance is "
                "allowed", fn, s->fmi);
        return SBC_FATAL;
    }
    if (*phase == SBC_PH_ERROR)
        sbc_log(s, SBC_ERROR, "%s: not allowed in the error state (call fmi%dReset or restore an "
                "FMU state with fmi%dSetFMU%ctate)", fn, s->fmi, s->fmi, s->fmi == 2 ? 's' : 'S');
    else
        sbc_log(s, SBC_ERROR, "%s: not allowed in %s (FMI %d.0 %s state machine)", fn,
                sbc_phase_name(names, n, *phase), s->fmi, machine);
    return sbc_settle(phase, SBC_ERROR);
}

int sbc_do_step(const SbcSlave *s, SbcClock *k, const char *fn, PyObject *method, double t,
                double h, const char *flag, int *terminate) {
    PyGILState_STATE g;
    PyObject *a, *b, *res = NULL, *v;
    int st;
    *terminate = 0;
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0)) {
        sbc_log(s, SBC_ERROR, "%s: currentCommunicationPoint %.17g and communicationStepSize "
                "%.17g must be finite with a step > 0", fn, t, h);
        return SBC_ERROR;
    }
    if (fabs(t - k->time) > 1e-9 * fmax(1.0, fabs(k->time))) {
        sbc_log(s, SBC_ERROR, "%s: currentCommunicationPoint %.17g differs from the FMU's time "
                "%.17g (start time plus the accepted steps)", fn, t, k->time);
        return SBC_ERROR;
    }
    g = py.PyGILState_Ensure();
    a = py.PyFloat_FromDouble(t);
    b = py.PyFloat_FromDouble(h);
    if (a && b) res = py.PyObject_CallMethodObjArgs(s->obj, method, a, b, NULL);
    if (res && py.PyObject_HasAttrString(res, "status")) { /* pythonfmu3's Fmi3StepResult */
        PyObject *status = py.PyObject_GetAttrString(res, "status");
        if (py.PyObject_HasAttrString(res, "terminateSimulation")) {
            v = py.PyObject_GetAttrString(res, "terminateSimulation");
            *terminate = v ? py.PyObject_IsTrue(v) : -1;
            if (v) py.Py_DecRef(v);
            if (*terminate < 0 && status) {
                py.Py_DecRef(status);
                status = NULL;
            }
        }
        py.Py_DecRef(res);
        res = status;
    }
    st = sbc_finish(s, fn, res, SBC_R_DOSTEP);
    if (a) py.Py_DecRef(a);
    if (b) py.Py_DecRef(b);
    py.PyGILState_Release(g);
    if (st <= SBC_WARNING) {
        k->time = k->last_ok = t + h;
        k->gave_up = 0;
    } else if (st == SBC_DISCARD) {
        if (k->last_step == SBC_DISCARD && t == k->discard_t && h == k->discard_h && !k->gave_up) {
            k->gave_up = 1;
            sbc_log(s, SBC_WARNING, "%s: the step from t = %.17g with h = %.17g was discarded "
                    "twice; %s is true until a step succeeds (set other inputs, change the step, "
                    "restore an FMU state or reset)", fn, t, h, flag);
        }
        k->discard_t = t;
        k->discard_h = h;
        k->last_ok = k->time;
    }
    k->last_step = st;
    return st;
}

/* ------------------------------------------------------------------ logging */
const char *sbc_status_category(int s) {
    switch (s) {
    case SBC_OK: return "logAll";
    case SBC_WARNING: return "logStatusWarning";
    case SBC_DISCARD: return "logStatusDiscard";
    case SBC_ERROR: return "logStatusError";
    default: return "logStatusFatal";
    }
}

int sbc_category_enabled(const SbcSlave *s, const char *category) {
    int i, all = -1;
    if (!s->logging_on) return 0;
    if (s->ncats == 0) return 1;
    for (i = 0; i < s->ncats; i++) {
        if (category && strcmp(s->cats[i], category) == 0) return s->cat_on[i];
        if (strcmp(s->cats[i], "logAll") == 0) all = s->cat_on[i];
    }
    return all != 0;
}

void sbc_vlog(const SbcSlave *s, int status, const char *category, const char *fmt, va_list ap) {
    char *buf;
    if (!s->logger) return;
    if (status == SBC_OK && !sbc_category_enabled(s, category)) return;
    buf = sbc_vformat(fmt, ap);
    s->emit(s, status, category ? category : sbc_status_category(status),
            buf ? buf : "(no memory for the message)");
    free(buf);
}

void sbc_log(const SbcSlave *s, int status, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    sbc_vlog(s, status, NULL, fmt, ap);
    va_end(ap);
}

int sbc_set_debug_logging(SbcSlave *s, const char *fn, int on, size_t n,
                          const char *const categories[]) {
    size_t k;
    int i, found, st = SBC_OK;
    s->logging_on = on;
    if (n == 0) {
        for (i = 0; i < s->ncats; i++) s->cat_on[i] = on;
        return SBC_OK;
    }
    if (!categories) {
        sbc_log(s, SBC_ERROR, "%s: categories is NULL", fn);
        return SBC_ERROR;
    }
    for (k = 0; k < n; k++) {
        found = 0;
        for (i = 0; i < s->ncats; i++)
            if (categories[k] && strcmp(categories[k], s->cats[i]) == 0) {
                s->cat_on[i] = on;
                found = 1;
            }
        if (!found) {
            sbc_log(s, SBC_WARNING, "%s: unknown log category '%s' ignored", fn,
                    categories[k] ? categories[k] : "(null)");
            st = SBC_WARNING;
        }
    }
    if (on) s->logging_on = 1;
    return st;
}

void sbc_drain_log(const SbcSlave *s) {
    Py_ssize_t n, i;
    if (!s->queue) return;
    n = py.PySequence_Size(s->queue);
    if (n <= 0) {
        if (n < 0) py.PyErr_Clear();
        return;
    }
    for (i = 0; i < n; i++) {
        PyObject *item = py.PySequence_GetItem(s->queue, i), *st, *cat, *msg, *idx;
        long status = SBC_OK;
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
        else if (cat != py.None) ctext = sbc_utf8_copy(cat);
        msg = py.PyObject_GetAttrString(item, "msg");
        if (!msg) py.PyErr_Clear();
        mtext = sbc_utf8_copy(msg);
        if (status < SBC_OK || status > SBC_FATAL) status = SBC_ERROR;
        if (s->logger && (status != SBC_OK || sbc_category_enabled(s, ctext)))
            s->emit(s, (int)status, ctext ? ctext : sbc_status_category((int)status),
                    mtext ? mtext : "");
        free(ctext);
        free(mtext);
        if (st) py.Py_DecRef(st);
        if (idx) py.Py_DecRef(idx);
        if (cat) py.Py_DecRef(cat);
        if (msg) py.Py_DecRef(msg);
        py.Py_DecRef(item);
    }
    if (py.PySequence_DelSlice(s->queue, 0, n) != 0) py.PyErr_Clear();
}

void sbc_log_exception(const SbcSlave *s, const char *fn, PyObject *t, PyObject *v, PyObject *tb) {
    char *text = NULL;
    if (t) {
        PyObject *str;
        py.PyErr_NormalizeException(&t, &v, &tb);
        str = py.PyObject_CallFunctionObjArgs(sbc_h_format, t, v ? v : py.None, tb ? tb : py.None,
                                              NULL);
        if (str) {
            text = sbc_utf8_copy(str);
            py.Py_DecRef(str);
        } else {
            py.PyErr_Clear();
            text = sbc_utf8_copy(v);
        }
    }
    sbc_log(s, SBC_ERROR, "%s: Python exception (fmi%dError):\n%s", fn, s->fmi,
            text ? text : "unknown");
    free(text);
    if (t) py.Py_DecRef(t);
    if (v) py.Py_DecRef(v);
    if (tb) py.Py_DecRef(tb);
}

void sbc_log_pending(const SbcSlave *s, const char *fn) {
    PyObject *t = NULL, *v = NULL, *tb = NULL;
    py.PyErr_Fetch(&t, &v, &tb);
    sbc_log_exception(s, fn, t, v, tb);
}

int sbc_finish(const SbcSlave *s, const char *fn, PyObject *res, int kind) {
    int st = SBC_OK;
    PyObject *t = NULL, *v = NULL, *tb = NULL;
    if (!res) py.PyErr_Fetch(&t, &v, &tb);
    sbc_drain_log(s);
    if (!res) {
        sbc_log_exception(s, fn, t, v, tb);
        return SBC_ERROR;
    }
    if (kind == SBC_R_VALUE || res == py.None || res == py.True) {
        st = SBC_OK;
    } else if (res == py.False) {
        st = kind == SBC_R_DOSTEP ? SBC_DISCARD : SBC_OK;
    } else {
        PyObject *idx = py.PyNumber_Index(res);
        if (idx) {
            long code = py.PyLong_AsLong(idx);
            py.Py_DecRef(idx);
            if (py.PyErr_Occurred()) py.PyErr_Clear();
            if (code >= SBC_OK && code <= SBC_FATAL) {
                st = (int)code;
            } else {
                sbc_log(s, SBC_ERROR, "%s: the slave returned %ld, not an fmi%dStatus 0..4", fn, code,
                        s->fmi);
                st = SBC_ERROR;
            }
        } else {
            py.PyErr_Clear();
            if (kind == SBC_R_DOSTEP) {
                int truth = py.PyObject_IsTrue(res);
                if (truth < 0) {
                    py.PyErr_Clear();
                    sbc_log(s, SBC_ERROR, "%s: result has no truth value", fn);
                    st = SBC_ERROR;
                } else {
                    st = truth ? SBC_OK : SBC_DISCARD;
                }
            }
        }
    }
    py.Py_DecRef(res);
    return st;
}

int sbc_call0(const SbcSlave *s, const char *fn, PyObject *name) {
    PyGILState_STATE g = py.PyGILState_Ensure();
    PyObject *res = py.PyObject_CallMethodObjArgs(s->obj, name, NULL);
    int st = sbc_finish(s, fn, res, SBC_R_PLAIN);
    py.PyGILState_Release(g);
    return st;
}

/* ------------------------------------------------------- modelDescription */
void sbc_free_rows(SbcRow *rows, long n) {
    long i;
    for (i = 0; rows && i < n; i++) free(rows[i].name);
    free(rows);
}

long sbc_rows(PyObject *rows, SbcRow **out) {
    Py_ssize_t n = py.PySequence_Size(rows), i;
    SbcRow *r;
    *out = NULL;
    if (n < 0 || !(r = calloc((size_t)n + 1, sizeof *r))) return -1;
    for (i = 0; i < n; i++) {
        PyObject *row = py.PySequence_GetItem(rows, i), *f[7];
        long v[6];
        int k;
        if (!row) break;
        for (k = 0; k < 7; k++) f[k] = py.PySequence_GetItem(row, k);
        for (k = 0; k < 6; k++) v[k] = f[k] ? py.PyLong_AsLong(f[k]) : -1;
        r[i].vr = v[0];
        r[i].type = v[1];
        r[i].causality = v[2];
        r[i].variability = v[3];
        r[i].initial = v[4];
        r[i].size = v[5];
        r[i].name = sbc_utf8_copy(f[6]);
        for (k = 0; k < 7; k++)
            if (f[k]) py.Py_DecRef(f[k]);
        py.Py_DecRef(row);
        if (py.PyErr_Occurred() || r[i].vr < 0 || r[i].vr > (1L << 22) || r[i].size < 0 ||
            r[i].size > (1L << 26) || !r[i].name)
            break;
    }
    if (i < n) {
        if (py.PyErr_Occurred()) py.PyErr_Clear();
        sbc_free_rows(r, n);
        return -1;
    }
    *out = r;
    return (long)n;
}

int sbc_take_identity(SbcSlave *s, PyObject *token, PyObject *cats, const char *given,
                      const char *what, char *err, size_t n) {
    char *md = token ? sbc_utf8_copy(token) : NULL;
    Py_ssize_t ncat, i;
    int rc = -1;
    if (!md || !given || strcmp(md, given) != 0) {
        snprintf(err, n, "%s '%s' does not match the modelDescription's '%s'", what,
                 given ? given : "(null)", md ? md : "?");
        goto done;
    }
    s->guid_hash = sbc_fnv1a(given, strlen(given));
    ncat = cats ? py.PySequence_Size(cats) : -1;
    for (i = 0; i < ncat && s->ncats < SBC_MAX_CATEGORIES; i++) {
        PyObject *cname = py.PySequence_GetItem(cats, i);
        if (!cname) break;
        s->cats[s->ncats] = sbc_utf8_copy(cname);
        s->cat_on[s->ncats] = 1;
        if (s->cats[s->ncats]) s->ncats++;
        py.Py_DecRef(cname);
    }
    rc = 0;
done:
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    free(md);
    return rc;
}

/* ------------------------------------------------------------ the slave */
PyObject *sbc_make_slave(const SbcSlave *s, const char *fn) {
    PyObject *args = py.PyTuple_New(0), *kw = py.PyDict_New(), *a, *b, *res = NULL;
    a = py.PyUnicode_FromString(s->name);
    b = py.PyUnicode_FromString(s->resources);
    if (args && kw && a && b && py.PyDict_SetItemString(kw, "instance_name", a) == 0 &&
        py.PyDict_SetItemString(kw, "resources", b) == 0 &&
        py.PyDict_SetItemString(kw, "visible", s->visible ? py.True : py.False) == 0)
        res = py.PyObject_Call(s->cls, args, kw);
    if (a) py.Py_DecRef(a);
    if (b) py.Py_DecRef(b);
    if (args) py.Py_DecRef(args);
    if (kw) py.Py_DecRef(kw);
    if (!res) sbc_log_pending(s, fn);
    return res;
}

void sbc_adopt(SbcSlave *s, PyObject *obj) {
    PyObject *old = s->obj, *oldq = s->queue, *q;
    s->obj = obj;
    q = py.PyObject_CallMethodObjArgs(obj, n_getq, NULL);
    if (!q) py.PyErr_Clear();
    s->queue = q;
    if (oldq) py.Py_DecRef(oldq);
    if (old) py.Py_DecRef(old);
}

int sbc_open(SbcSlave *s, const char *fn, PyObject *describe, const char *pattern,
             const char *module, const char *token, sbc_take_fn take, void *inst) {
    PyObject *a = py.PyUnicode_FromString(s->resources), *b = py.PyUnicode_FromString(module);
    PyObject *p = py.PyUnicode_FromString(pattern), *desc = NULL, *cls = NULL, *obj;
    char err[1024], what[256];
    int rc = -1;
    err[0] = '\0';
    if (a) desc = py.PyObject_CallFunctionObjArgs(describe, a, NULL);
    if (!desc) {
        snprintf(what, sizeof what, "%s (reading the modelDescription.xml)", fn);
        sbc_log_pending(s, what);
    } else if (take(inst, desc, token, err, sizeof err) != 0) {
        sbc_log(s, SBC_ERROR, "%s: %s", fn, err[0] ? err : "cannot read the modelDescription");
    } else if (!(b && p && (cls = py.PyObject_CallFunctionObjArgs(sbc_h_load, a, b, p, NULL)))) {
        snprintf(what, sizeof what, "%s (importing the slave module)", fn);
        sbc_log_pending(s, what);
    } else {
        s->cls = cls;
        snprintf(what, sizeof what, "%s (constructing the slave)", fn);
        if ((obj = sbc_make_slave(s, what)) != NULL) {
            sbc_adopt(s, obj);
            rc = 0;
        }
    }
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    if (s->obj) sbc_drain_log(s);
    if (desc) py.Py_DecRef(desc);
    if (a) py.Py_DecRef(a);
    if (b) py.Py_DecRef(b);
    if (p) py.Py_DecRef(p);
    if (rc != 0 && s->cls) {
        py.Py_DecRef(s->cls);
        s->cls = NULL;
    }
    return rc;
}

int sbc_start(SbcSlave *s, void *inst, const SbcStart *spec, const char *name, void *logger,
              void *env, sbc_emit_fn emit, int fmi, int logging_on, int visible) {
    const char *why = NULL;
    char err[1024], *module = NULL;
    PyGILState_STATE g;
    int rc;
    s->name = sbc_dupstr(name ? name : "");
    s->logger = logger;
    s->env = env;
    s->emit = emit;
    s->fmi = fmi;
    s->logging_on = logging_on;
    s->visible = visible;
    err[0] = '\0';
    if (!s->name) return -1;
    if (!name || !name[0])
        snprintf(err, sizeof err, "%s: instanceName must be a non-empty string", spec->fn);
    else if (spec->refuse)
        snprintf(err, sizeof err, "%s: %s", spec->fn, spec->refuse);
    else if (!(s->resources = spec->decode(spec->location, &why)))
        snprintf(err, sizeof err, "%s: %s: '%s'", spec->fn, why,
                 spec->location ? spec->location : "(null)");
    else if ((module = sbc_slave_module(s->resources, spec->fn, err, sizeof err)) != NULL)
        sbc_ensure_python(spec->method_names, spec->n_methods, spec->names, err, sizeof err);
    if (err[0]) {
        sbc_log(s, SBC_ERROR, "%s", err);
        free(module);
        return -1;
    }
    g = py.PyGILState_Ensure();
    rc = sbc_open(s, spec->fn, *spec->describe, spec->pattern, module, spec->token, spec->take,
                  inst);
    if (rc == 0) spec->adopted(inst);
    py.PyGILState_Release(g);
    free(module);
    return rc;
}

int sbc_reset(SbcSlave *s, const char *fn, void (*adopted)(void *inst), void *inst) {
    PyGILState_STATE g = py.PyGILState_Ensure();
    char what[256];
    PyObject *obj;
    sbc_drain_log(s);
    snprintf(what, sizeof what, "%s (constructing a new slave)", fn);
    if ((obj = sbc_make_slave(s, what)) != NULL) {
        sbc_adopt(s, obj);
        adopted(inst);
    }
    sbc_drain_log(s);
    py.PyGILState_Release(g);
    return obj ? SBC_OK : SBC_ERROR;
}

void sbc_release(SbcSlave *s) {
    PyGILState_STATE g;
    if (!sbc_python_alive()) return; /* host's interpreter is gone or going: leave it alone */
    g = py.PyGILState_Ensure();
    sbc_drain_log(s);
    if (s->str_hold) py.Py_DecRef(s->str_hold);
    if (s->queue) py.Py_DecRef(s->queue);
    if (s->obj) py.Py_DecRef(s->obj);
    if (s->cls) py.Py_DecRef(s->cls);
    s->str_hold = s->queue = s->obj = s->cls = NULL;
    if (py.PyErr_Occurred()) py.PyErr_Clear();
    py.PyGILState_Release(g);
}

void sbc_free_memory(SbcSlave *s) {
    int i;
    for (i = 0; i < s->ncats; i++) free(s->cats[i]);
    s->ncats = 0;
    free(s->name);
    free(s->resources);
    s->name = s->resources = NULL;
}

/* ------------------------------------------------------- fast array protocol */
/* drop a memoryview handed to the slave; -1 if the slave still exports it.  A view
 * only we reference dies with our reference (ob_refcnt is the first field of every
 * object in the non-free-threaded CPython ABI); one the slave kept is released. */
static int release_view(const SbcSlave *s, const char *fn, PyObject *mv) {
    PyObject *r;
    if (*(const Py_ssize_t *)mv == 1) {
        py.Py_DecRef(mv);
        return 0;
    }
    r = py.PyObject_CallMethodObjArgs(mv, n_release, NULL);
    py.Py_DecRef(mv);
    if (r) {
        py.Py_DecRef(r);
        return 0;
    }
    py.PyErr_Clear();
    sbc_log(s, SBC_ERROR, "%s: the slave kept a view of the host's buffer after the call "
                          "(fast array protocol violated)", fn);
    return -1;
}

int sbc_fast_call_orders(const SbcSlave *s, const char *fn, PyObject *name, const void *vrs,
                         size_t vr_bytes, const void *orders, size_t order_bytes, void *values,
                         size_t value_bytes, int writable) {
    PyObject *view[3] = {NULL, NULL, NULL}, *res = NULL;
    int st, k, n = 0;
    if (vrs) view[n++] = py.PyMemoryView_FromMemory((char *)vrs, (Py_ssize_t)vr_bytes, PYBUF_READ);
    if (orders)
        view[n++] = py.PyMemoryView_FromMemory((char *)orders, (Py_ssize_t)order_bytes,
                                               PYBUF_READ);
    view[n++] = py.PyMemoryView_FromMemory((char *)values, (Py_ssize_t)value_bytes,
                                           writable ? PYBUF_WRITE : PYBUF_READ);
    if (view[n - 1] && (n < 2 || view[0]) && (n < 3 || view[1]))
        res = py.PyObject_CallMethodObjArgs(s->obj, name, view[0], view[1], view[2], NULL);
    st = sbc_finish(s, fn, res, SBC_R_PLAIN);
    for (k = 0; k < n; k++)
        if (view[k] && release_view(s, fn, view[k]) != 0) st = SBC_ERROR;
    return st;
}

int sbc_fast_call(const SbcSlave *s, const char *fn, PyObject *name, const void *vrs,
                  size_t vr_bytes, void *values, size_t value_bytes, int writable) {
    return sbc_fast_call_orders(s, fn, name, vrs, vr_bytes, NULL, 0, values, value_bytes,
                                writable);
}

void sbc_has_methods(PyObject *obj, const char *const *names, int n, int *has) {
    int i;
    for (i = 0; i < n; i++) has[i] = py.PyObject_HasAttrString(obj, names[i]);
}

PyObject *sbc_uint_list(const uint32_t *v, size_t n) {
    PyObject *l = py.PyList_New((Py_ssize_t)n);
    size_t i;
    if (!l) return NULL;
    for (i = 0; i < n; i++) {
        PyObject *x = py.PyLong_FromUnsignedLong(v[i]);
        if (!x || py.PyList_SetItem(l, (Py_ssize_t)i, x) != 0) {
            py.Py_DecRef(l);
            return NULL;
        }
    }
    return l;
}

int sbc_read_doubles(const SbcSlave *s, const char *fn, PyObject *res, double *out, size_t n) {
    Py_ssize_t m;
    size_t i;
    if (!res) return sbc_finish(s, fn, NULL, SBC_R_VALUE);
    m = py.PySequence_Size(res);
    if (m != (Py_ssize_t)n) {
        if (m < 0) py.PyErr_Clear();
        py.Py_DecRef(res);
        sbc_drain_log(s);
        sbc_log(s, SBC_ERROR, "%s: the slave returned %zd values, %zu expected", fn, (ssize_t)m, n);
        return SBC_ERROR;
    }
    for (i = 0; i < n; i++) {
        PyObject *x = py.PySequence_GetItem(res, (Py_ssize_t)i);
        if (!x) break;
        out[i] = py.PyFloat_AsDouble(x);
        py.Py_DecRef(x);
        if (py.PyErr_Occurred()) break;
    }
    if (py.PyErr_Occurred()) {
        py.Py_DecRef(res);
        res = NULL; /* -> exception path */
    }
    return sbc_finish(s, fn, res, SBC_R_VALUE);
}

/* ------------------------------------------------------------- FMU states */
#define STATE_MAGIC 0x53424353u /* "SBCS" */
#define STATE_VERSION 1u

SbcState *sbc_state_of(const SbcSlave *s, const char *fn, void *st) {
    SbcState *S = st;
    if (!S || S->magic != STATE_MAGIC) {
        sbc_log(s, SBC_ERROR, "%s: not an FMU state of this binary (NULL or freed)", fn);
        return NULL;
    }
    if (S->guid_hash != s->guid_hash) {
        sbc_log(s, SBC_ERROR, "%s: the FMU state belongs to another FMU (GUID / "
                "instantiationToken differs)", fn);
        return NULL;
    }
    return S;
}

int sbc_state_get(const SbcSlave *s, const char *fn, PyObject *method, void **FMUstate,
                  double time, double last_ok, const uint32_t f[3]) {
    PyGILState_STATE g;
    PyObject *res;
    SbcState *S;
    int st;
    if (!FMUstate) {
        sbc_log(s, SBC_ERROR, "%s: the FMU state pointer is NULL", fn);
        return SBC_ERROR;
    }
    if (*FMUstate && ((SbcState *)*FMUstate)->magic != STATE_MAGIC) {
        sbc_log(s, SBC_ERROR, "%s: *FMUstate is neither NULL nor a state of this FMU", fn);
        return SBC_ERROR;
    }
    g = py.PyGILState_Ensure();
    res = py.PyObject_CallMethodObjArgs(s->obj, method, NULL);
    if (res) py.Py_IncRef(res); /* sbc_finish drops one reference */
    st = sbc_finish(s, fn, res, SBC_R_VALUE);
    if (st > SBC_WARNING || !(S = *FMUstate ? (SbcState *)*FMUstate : calloc(1, sizeof *S))) {
        if (res) py.Py_DecRef(res);
        py.PyGILState_Release(g);
        if (st <= SBC_WARNING) sbc_log(s, SBC_ERROR, "%s: out of memory", fn);
        return st > SBC_WARNING ? st : SBC_ERROR;
    }
    if (S->py) py.Py_DecRef(S->py); /* reuse: replace the previous content */
    if (S->bytes) py.Py_DecRef(S->bytes);
    py.PyGILState_Release(g);
    S->magic = STATE_MAGIC;
    S->guid_hash = s->guid_hash;
    S->py = res;
    S->bytes = NULL;
    S->time = time;
    S->last_ok = last_ok;
    memcpy(S->f, f, sizeof S->f);
    *FMUstate = S;
    return st;
}

int sbc_state_restore(const SbcSlave *s, const char *fn, PyObject *method, const SbcState *S) {
    PyGILState_STATE g = py.PyGILState_Ensure();
    PyObject *res = py.PyObject_CallMethodObjArgs(s->obj, method, S->py, NULL);
    int st = sbc_finish(s, fn, res, SBC_R_PLAIN);
    py.PyGILState_Release(g);
    return st == SBC_DISCARD ? SBC_ERROR : st; /* a rejected state: the call failed */
}

int sbc_state_free(const SbcSlave *s, const char *fn, void **FMUstate) {
    SbcState *S;
    PyGILState_STATE g;
    if (!FMUstate || !*FMUstate) return SBC_OK;
    S = *FMUstate;
    if (S->magic != STATE_MAGIC) {
        sbc_log(s, SBC_ERROR, "%s: not an FMU state of this binary (already freed?)", fn);
        return SBC_ERROR;
    }
    if (sbc_python_alive()) {
        g = py.PyGILState_Ensure();
        if (S->py) py.Py_DecRef(S->py);
        if (S->bytes) py.Py_DecRef(S->bytes);
        py.PyGILState_Release(g);
    }
    S->magic = 0;
    free(S);
    *FMUstate = NULL;
    return SBC_OK;
}

/* the state's payload bytes (cached); GIL held */
static int state_bytes(const SbcSlave *s, const char *fn, PyObject *tobytes, SbcState *S,
                       char **data, Py_ssize_t *n) {
    if (!S->bytes) {
        PyObject *res = py.PyObject_CallMethodObjArgs(s->obj, tobytes, S->py, NULL);
        int st;
        if (res) py.Py_IncRef(res);
        st = sbc_finish(s, fn, res, SBC_R_VALUE);
        if (st > SBC_WARNING) {
            if (res) py.Py_DecRef(res);
            return st;
        }
        S->bytes = res;
    }
    if (py.PyBytes_AsStringAndSize(S->bytes, data, n) != 0) {
        py.PyErr_Clear();
        py.Py_DecRef(S->bytes);
        S->bytes = NULL;
        sbc_log(s, SBC_ERROR, "%s: _fmu_state_to_bytes did not return bytes", fn);
        return SBC_ERROR;
    }
    return SBC_OK;
}

/* the state's payload bytes: a state of this FMU and its cached bytes */
static int payload_of(const SbcSlave *s, const char *fn, PyObject *tobytes, void *st,
                      SbcState **out, char **data, Py_ssize_t *n) {
    SbcState *S = sbc_state_of(s, fn, st);
    PyGILState_STATE g;
    int rc;
    if (!S) return SBC_ERROR;
    g = py.PyGILState_Ensure();
    rc = state_bytes(s, fn, tobytes, S, data, n); /* kept alive by S->bytes */
    py.PyGILState_Release(g);
    *out = S;
    return rc;
}

int sbc_state_size(const SbcSlave *s, const char *fn, PyObject *tobytes, void *st, size_t *size) {
    SbcState *S;
    char *data;
    Py_ssize_t n = 0;
    int rc;
    if (!size) {
        sbc_log(s, SBC_ERROR, "%s: size is NULL", fn);
        return SBC_ERROR;
    }
    if ((rc = payload_of(s, fn, tobytes, st, &S, &data, &n)) == SBC_OK)
        *size = SBC_STATE_HDR + (size_t)n;
    return rc;
}

int sbc_state_serialize(const SbcSlave *s, const char *fn, PyObject *tobytes, void *st, char *p,
                        size_t size, const char magic[8]) {
    SbcState *S;
    char *data;
    Py_ssize_t n = 0;
    int rc, k;
    if (!p) {
        sbc_log(s, SBC_ERROR, "%s: serializedState is NULL", fn);
        return SBC_ERROR;
    }
    if ((rc = payload_of(s, fn, tobytes, st, &S, &data, &n)) != SBC_OK) return rc;
    if (size < SBC_STATE_HDR + (size_t)n) {
        sbc_log(s, SBC_ERROR, "%s: size %zu is smaller than the serialized state (%zu bytes, "
                "see the SerializedFMUstateSize function)", fn, size, SBC_STATE_HDR + (size_t)n);
        return SBC_ERROR;
    }
    memset(p, 0, SBC_STATE_HDR);
    memcpy(p, magic, 8);
    sbc_put32(p + 8, STATE_VERSION);
    sbc_put32(p + 12, SBC_STATE_HDR);
    sbc_put64(p + 16, S->guid_hash);
    sbc_putd(p + 24, S->time);
    sbc_putd(p + 32, S->last_ok);
    for (k = 0; k < 3; k++) sbc_put32(p + 40 + 4 * k, S->f[k]);
    sbc_put64(p + 56, (uint64_t)n);
    sbc_put64(p + 64, sbc_fnv1a(data, (size_t)n));
    memcpy(p + SBC_STATE_HDR, data, (size_t)n);
    return SBC_OK;
}

static const char *header_problem(const char *p, size_t size, const char magic[8],
                                  uint64_t guid_hash) {
    const size_t hdr = SBC_STATE_HDR;
    if (!p && size) return "NULL argument";
    if (size < hdr) return "shorter than the header (truncated)";
    if (memcmp(p, magic, 8) != 0) return "not an sbcontrol state of this FMI version (magic)";
    if (sbc_get32(p + 8) != STATE_VERSION || sbc_get32(p + 12) != hdr)
        return "unsupported format version";
    if (sbc_get64(p + 16) != guid_hash) return "state of another FMU (GUID differs)";
    if (sbc_get64(p + 56) != (uint64_t)(size - hdr))
        return "payload size does not match (truncated or padded)";
    if (sbc_get64(p + 64) != sbc_fnv1a(p + hdr, size - hdr)) return "checksum mismatch (corrupted)";
    if (!isfinite(sbc_getd(p + 24)) || !isfinite(sbc_getd(p + 32))) return "invalid header fields";
    return NULL;
}

int sbc_state_deserialize(const SbcSlave *s, const char *fn, PyObject *frombytes, const char *p,
                          size_t size, const char magic[8], sbc_fields_fn check, const void *inst,
                          void **FMUstate) {
    PyGILState_STATE g;
    PyObject *b, *res = NULL;
    SbcState *S;
    const char *why = FMUstate ? header_problem(p, size, magic, s->guid_hash) : "NULL argument";
    uint32_t f[3] = {0, 0, 0};
    int st, k;
    if (!why) {
        for (k = 0; k < 3; k++) f[k] = sbc_get32(p + 40 + 4 * k);
        why = check(inst, f);
    }
    if (why) {
        sbc_log(s, SBC_ERROR, "%s: rejected %zu bytes: %s", fn, size, why);
        return SBC_ERROR;
    }
    g = py.PyGILState_Ensure();
    b = py.PyBytes_FromStringAndSize(p + SBC_STATE_HDR, (Py_ssize_t)(size - SBC_STATE_HDR));
    if (b) res = py.PyObject_CallMethodObjArgs(s->obj, frombytes, b, NULL);
    if (res) py.Py_IncRef(res);
    st = sbc_finish(s, fn, res, SBC_R_VALUE);
    if (st > SBC_WARNING || !(S = calloc(1, sizeof *S))) {
        if (res) py.Py_DecRef(res);
        if (b) py.Py_DecRef(b);
        py.PyGILState_Release(g);
        return st > SBC_WARNING ? st : SBC_ERROR;
    }
    S->magic = STATE_MAGIC;
    S->guid_hash = s->guid_hash;
    S->py = res;
    S->bytes = b; /* the payload it was made from */
    S->time = sbc_getd(p + 24);
    S->last_ok = sbc_getd(p + 32);
    memcpy(S->f, f, sizeof S->f);
    py.PyGILState_Release(g);
    *FMUstate = S;
    return st;
}
