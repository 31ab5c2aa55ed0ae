/*
 * Minimal native FMI 2.0 co-simulation master, as Simulink/Dymola-style hosts
 * load an FMU: dlopen the FMU's binary, resolve the fmi2 functions, run the
 * sampled closed loop plant <-> controller with a fixed communication step
 * (Gauss-Seidel: plant outputs -> controller inputs -> u -> plant, doStep both).
 *
 * pythonfmu binaries do not link libpython (they expect the host process to
 * provide the Python C API), so a native host must load libpython first with
 * RTLD_GLOBAL (here: dlopen of the path given in the config; equivalently
 * LD_PRELOAD=libpython3.X.so) and the embedded interpreter must find its
 * standard library and site-packages (PYTHONHOME / PYTHONPATH).
 *
 * FMUs carrying the sbcontrol native binary (fmus/native/fmi2_cs.c) load and
 * initialize libpython themselves: run with --native (no preload, no
 * environment needed).  main returns normally unless a stock pythonfmu binary was
 * loaded (then _exit, see the end of main).  --thread runs the whole
 * simulation in a second host thread (the FMU must take the GIL itself).
 *
 * Build:  cc -O2 -o fmu_host fmu_host.c -ldl -lpthread
 * Usage:  fmu_host [--native] [--thread] CONFIG   (config format: see main below)
 * Output: one line per sample instant: "t u[0..m) y[0..n)" (%.17g)
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef struct {
    void (*logger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*Instantiate_t)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                       const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*Setup_t)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
typedef fmi2Status (*Comp_t)(fmi2Component);
typedef void (*Free_t)(fmi2Component);
typedef fmi2Status (*RealIO_t)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
typedef fmi2Status (*DoStep_t)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);

typedef struct {
    void *lib;
    fmi2Component c;
    Instantiate_t instantiate;
    Setup_t setup;
    Comp_t enter_init, exit_init, terminate;
    Free_t free_instance;
    RealIO_t get_real, set_real;
    DoStep_t do_step;
} Fmu;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    fprintf(stderr, "[%s] %s (%d): ", name, category ? category : "", (int)status);
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "missing symbol %s: %s\n", name, dlerror());
        exit(3);
    }
    return p;
}

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

/* a loaded FMU binary is not the sbcontrol native one (which exports this symbol) */
static int stock_loaded;

static void load(Fmu *f, const char *dir, const char *id, const char *guid, const char *inst) {
    char path[4096], uri[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        exit(3);
    }
    if (!dlsym(f->lib, "sbcontrol_fmi2_native_version")) stock_loaded = 1;
    f->instantiate = (Instantiate_t)sym(f->lib, "fmi2Instantiate");
    f->setup = (Setup_t)sym(f->lib, "fmi2SetupExperiment");
    f->enter_init = (Comp_t)sym(f->lib, "fmi2EnterInitializationMode");
    f->exit_init = (Comp_t)sym(f->lib, "fmi2ExitInitializationMode");
    f->terminate = (Comp_t)sym(f->lib, "fmi2Terminate");
    f->free_instance = (Free_t)sym(f->lib, "fmi2FreeInstance");
    f->get_real = (RealIO_t)sym(f->lib, "fmi2GetReal");
    f->set_real = (RealIO_t)sym(f->lib, "fmi2SetReal");
    f->do_step = (DoStep_t)sym(f->lib, "fmi2DoStep");
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    f->c = f->instantiate(inst, fmi2CoSimulation, guid, uri, &callbacks, 0, 1);
    if (!f->c) {
        fprintf(stderr, "fmi2Instantiate failed for %s\n", id);
        exit(4);
    }
}

#define CHECK(call)                                                        \
    do {                                                                   \
        fmi2Status s_ = (call);                                            \
        if (s_ > fmi2Warning) {                                            \
            fprintf(stderr, "%s failed with status %d\n", #call, (int)s_); \
            return 5;                                                      \
        }                                                                  \
    } while (0)

static unsigned *read_vrs(FILE *in, size_t *n) {
    size_t i;
    unsigned *v;
    if (fscanf(in, "%zu", n) != 1) exit(2);
    v = calloc(*n ? *n : 1, sizeof *v);
    for (i = 0; i < *n; i++)
        if (fscanf(in, "%u", &v[i]) != 1) exit(2);
    return v;
}

/* Config (whitespace separated):
 *   LIBPYTHON_PATH
 *   PLANT_DIR PLANT_ID PLANT_GUID
 *   CTRL_DIR CTRL_ID CTRL_GUID
 *   DT STEPS
 *   n_y  vr...   plant outputs to print and pass on (first n_c go to the controller)
 *   n_c  vr...   controller inputs (same order as the first n_c plant outputs)
 *   m    vr...   controller outputs u
 *   m    vr...   plant inputs u
 */
static int native_mode;

static int simulate(const char *cfg_path) {
    char libpy[4096], pdir[4096], pid[256], pguid[256], cdir[4096], cid[256], cguid[256];
    double dt;
    long steps, k;
    size_t ny, nc, m, m2, i;
    unsigned *vy, *vc, *vu_c, *vu_p;
    double *y, *u;
    Fmu plant, ctrl;
    FILE *in;
    if (!(in = fopen(cfg_path, "r"))) return 2;
    if (fscanf(in, "%4095s %4095s %255s %255s %4095s %255s %255s %lf %ld", libpy, pdir, pid,
               pguid, cdir, cid, cguid, &dt, &steps) != 9)
        return 2;
    vy = read_vrs(in, &ny);
    vc = read_vrs(in, &nc);
    vu_c = read_vrs(in, &m);
    vu_p = read_vrs(in, &m2);
    fclose(in);
    if (m != m2 || nc > ny) return 2;
    if (!native_mode && !dlopen(libpy, RTLD_NOW | RTLD_GLOBAL)) {
        fprintf(stderr, "dlopen %s: %s\n", libpy, dlerror());
        return 3;
    }
    load(&plant, pdir, pid, pguid, "plant");
    load(&ctrl, cdir, cid, cguid, "controller");
    CHECK(plant.setup(plant.c, 0, 0.0, 0.0, 0, 0.0));
    CHECK(ctrl.setup(ctrl.c, 0, 0.0, 0.0, 0, 0.0));
    CHECK(plant.enter_init(plant.c));
    CHECK(plant.exit_init(plant.c));
    CHECK(ctrl.enter_init(ctrl.c));
    CHECK(ctrl.exit_init(ctrl.c));
    y = calloc(ny, sizeof *y);
    u = calloc(m, sizeof *u);
    for (k = 0; k <= steps; k++) {
        double t = k * dt;
        CHECK(plant.get_real(plant.c, vy, ny, y));
        CHECK(ctrl.set_real(ctrl.c, vc, nc, y));
        CHECK(ctrl.get_real(ctrl.c, vu_c, m, u));
        printf("%.17g", t);
        for (i = 0; i < m; i++) printf(" %.17g", u[i]);
        for (i = 0; i < ny; i++) printf(" %.17g", y[i]);
        printf("\n");
        if (k < steps) {
            CHECK(plant.set_real(plant.c, vu_p, m, u));
            CHECK(plant.do_step(plant.c, t, dt, 1));
            CHECK(ctrl.do_step(ctrl.c, t, dt, 1));
        }
    }
    CHECK(plant.terminate(plant.c));
    CHECK(ctrl.terminate(ctrl.c));
    plant.free_instance(plant.c);
    ctrl.free_instance(ctrl.c);
    free(y);
    free(u);
    free(vy);
    free(vc);
    free(vu_c);
    free(vu_p);
    return 0;
}

typedef struct {
    const char *cfg;
    int rc;
} Job;

static void *run_job(void *arg) {
    Job *job = arg;
    job->rc = simulate(job->cfg);
    return NULL;
}

/* Config (whitespace separated):
 *   LIBPYTHON_PATH               (not used with --native)
 *   PLANT_DIR PLANT_ID PLANT_GUID
 *   CTRL_DIR CTRL_ID CTRL_GUID
 *   DT STEPS
 *   n_y  vr...   plant outputs to print and pass on (first n_c go to the controller)
 *   n_c  vr...   controller inputs (same order as the first n_c plant outputs)
 *   m    vr...   controller outputs u
 *   m    vr...   plant inputs u
 */
int main(int argc, char **argv) {
    int a, threaded = 0, rc;
    const char *cfg = NULL;
    for (a = 1; a < argc; a++) {
        if (strcmp(argv[a], "--native") == 0) native_mode = 1;
        else if (strcmp(argv[a], "--thread") == 0) threaded = 1;
        else cfg = argv[a];
    }
    if (!cfg) {
        fprintf(stderr, "usage: %s [--native] [--thread] CONFIG\n", argv[0]);
        return 2;
    }
    if (threaded) {
        Job job = {cfg, 1};
        pthread_t th;
        if (pthread_create(&th, NULL, run_job, &job) != 0) return 6;
        pthread_join(th, NULL);
        rc = job.rc;
    } else {
        rc = simulate(cfg);
    }
    fflush(stdout);
    fflush(stderr);
    if (!stock_loaded) return rc; /* native binaries: main returns, destructors run */
    /* A stock pythonfmu 0.7.0 binary is loaded (SBCONTROL_STOCK_BINARY=1 FMUs): each
     * finalizes "its" interpreter in its library destructor, so with two of them the
     * second touches a finalized interpreter and the process crashes at exit, after the
     * simulation's result is complete (docs/fmus.md, known limits; returning from main
     * instead: SIGSEGV in 3 of 5 runs of the stock csl2024 plant and controller, measured
     * 2026-12-18).  That teardown is pythonfmu's, not under test here: end without
     * library destructors, saying so. */
    fprintf(stderr, "fmu_host: a stock pythonfmu binary is loaded: exiting by _exit(%d) "
                    "(its destructor would finalize Python twice)\n", rc);
    _exit(rc);
}
