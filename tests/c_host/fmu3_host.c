/*
 * Tiny native FMI 3.0 host: dlopen an unzipped FMU's binary, run it with a constant
 * Float64 input and print one output after every step, then free it and return from
 * main (no _exit).  Co-simulation: fmi3DoStep with step h; model exchange: explicit
 * Euler on the continuous states with step h (fmi3UpdateDiscreteStates first, its
 * flags started at true as fmusim does).  Nothing is preloaded: an FMU carrying the
 * sbcontrol native binary (fmus/native/fmi3.c) loads libpython itself.
 *
 * Build:  cc -O2 -o fmu3_host fmu3_host.c -ldl
 * Usage:  fmu3_host cs|me BINARY RESOURCES TOKEN VR_IN VALUE VR_OUT N_OUT STEPS H
 * Output: per step "t y[0..N_OUT)" (%.17g); exit status 0, or 2 + the failing call.
 */
#include <dlfcn.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *Inst;
typedef void (*LogFn)(void *, int, const char *, const char *);

static void logger(void *env, int status, const char *category, const char *message) {
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", status, category ? category : "", message ? message : "");
}

static void *lib;
static void *sym(const char *name) {
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "missing %s\n", name);
        exit(2);
    }
    return p;
}

#define CALL(expr, code)                                      \
    do {                                                      \
        int st_ = (expr);                                     \
        if (st_ > 1) {                                        \
            fprintf(stderr, "%s returned %d\n", #expr, st_);  \
            return 2 + (code);                                \
        }                                                     \
    } while (0)

int main(int argc, char **argv) {
    int me, steps, k;
    uint32_t vr_in, vr_out;
    size_t n_out, nx = 0, i;
    double u, h, t = 0.0, *y, *x = NULL, *dx = NULL;
    Inst c;
    if (argc != 11) {
        fprintf(stderr, "usage: fmu3_host cs|me BINARY RESOURCES TOKEN VR_IN VALUE VR_OUT "
                        "N_OUT STEPS H\n");
        return 1;
    }
    me = strcmp(argv[1], "me") == 0;
    vr_in = (uint32_t)strtoul(argv[5], NULL, 10);
    u = strtod(argv[6], NULL);
    vr_out = (uint32_t)strtoul(argv[7], NULL, 10);
    n_out = strtoul(argv[8], NULL, 10);
    steps = atoi(argv[9]);
    h = strtod(argv[10], NULL);
    if (!(lib = dlopen(argv[2], RTLD_NOW | RTLD_LOCAL))) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 2;
    }
    if (me)
        c = ((Inst(*)(const char *, const char *, const char *, bool, bool, void *, LogFn))
                 sym("fmi3InstantiateModelExchange"))("host", argv[4], argv[3], false, false,
                                                      NULL, logger);
    else
        c = ((Inst(*)(const char *, const char *, const char *, bool, bool, bool, bool,
                      const uint32_t *, size_t, void *, LogFn, void *))
                 sym("fmi3InstantiateCoSimulation"))("host", argv[4], argv[3], false, false,
                                                     false, false, NULL, 0, NULL, logger, NULL);
    if (!c) return 3;
    y = calloc(n_out, sizeof *y);
    CALL(((int (*)(Inst, bool, double, double, bool, double))sym("fmi3EnterInitializationMode"))(
             c, false, 0.0, 0.0, false, 0.0), 2);
    CALL(((int (*)(Inst, const uint32_t *, size_t, const double *, size_t))sym("fmi3SetFloat64"))(
             c, &vr_in, 1, &u, 1), 3);
    CALL(((int (*)(Inst))sym("fmi3ExitInitializationMode"))(c), 4);
    if (me) {
        bool f[5] = {true, true, true, true, true};
        double next = 1.0;
        CALL(((int (*)(Inst, bool *, bool *, bool *, bool *, bool *, double *))sym(
                 "fmi3UpdateDiscreteStates"))(c, f, f + 1, f + 2, f + 3, f + 4, &next), 5);
        if (f[0] || f[1]) return 20; /* the flags must have been written */
        CALL(((int (*)(Inst))sym("fmi3EnterContinuousTimeMode"))(c), 6);
        CALL(((int (*)(Inst, size_t *))sym("fmi3GetNumberOfContinuousStates"))(c, &nx), 7);
        x = calloc(nx, sizeof *x);
        dx = calloc(nx, sizeof *dx);
    }
    for (k = 1; k <= steps; k++) {
        if (me) {
            CALL(((int (*)(Inst, double *, size_t))sym("fmi3GetContinuousStates"))(c, x, nx), 8);
            CALL(((int (*)(Inst, double *, size_t))sym("fmi3GetContinuousStateDerivatives"))(
                     c, dx, nx), 9);
            for (i = 0; i < nx; i++) x[i] += h * dx[i];
            t = k * h;
            CALL(((int (*)(Inst, double))sym("fmi3SetTime"))(c, t), 10);
            CALL(((int (*)(Inst, const double *, size_t))sym("fmi3SetContinuousStates"))(c, x, nx),
                 11);
        } else {
            bool ev, term, early;
            double last;
            CALL(((int (*)(Inst, double, double, bool, bool *, bool *, bool *, double *))sym(
                     "fmi3DoStep"))(c, t, h, true, &ev, &term, &early, &last), 12);
            t = last;
        }
        CALL(((int (*)(Inst, const uint32_t *, size_t, double *, size_t))sym("fmi3GetFloat64"))(
                 c, &vr_out, 1, y, n_out), 13);
        printf("%.17g", t);
        for (i = 0; i < n_out; i++) printf(" %.17g", y[i]);
        printf("\n");
    }
    CALL(((int (*)(Inst))sym("fmi3Terminate"))(c), 14);
    ((void (*)(Inst))sym("fmi3FreeInstance"))(c);
    free(y);
    free(x);
    free(dx);
    dlclose(lib);
    return 0;
}
