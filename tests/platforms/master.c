/* A minimal FMI co-simulation master for the platform tests (tests/fmpy/test_platforms.py): it
 * loads one binary of quadrotor.fmu by hand (LoadLibrary on Windows, dlopen elsewhere), flies it
 * through FMI 3.0 or 2.0 for a fixed run of piecewise-constant rotor commands (integer arithmetic:
 * the same inputs bit for bit on every platform), prints the outputs every 100 steps with 17
 * significant digits, and checks on the way that the binary's own FMU state restores and that a
 * state it never made is refused. Built with the host's gcc, with mingw-w64 (run under wine) and
 * with aarch64-linux-gnu-gcc (run under qemu-user); every build prints the same lines when the
 * binaries compute the same numbers.
 *
 *   master 3|2 LIBRARY TOKEN COMMAND_VRS OUTPUT_VRS
 *
 * COMMAND_VRS: the four rotor_speed_command value references, comma separated; OUTPUT_VRS: the
 * Float64 outputs to print. Exit 0 after a line "ok"; anything else is a failure it names. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
static void *load(const char *path) { return (void *)LoadLibraryA(path); }
static void *symbol(void *lib, const char *name) { return (void *)GetProcAddress((HMODULE)lib, name); }
#else
#include <dlfcn.h>
static void *load(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *symbol(void *lib, const char *name) { return dlsym(lib, name); }
#endif

#include "fmi3FunctionTypes.h"

/* FMI 2.0's few types this master uses (the standard's fmi2TypesPlatform.h and
 * fmi2FunctionTypes.h, restated). */
typedef void *fmi2Component;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Status;
typedef int fmi2Boolean;
typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

/* SAVE_AT: the step whose state is saved and restored at the end (a printed one). */
enum { STEPS = 4500, PRINT_EVERY = 100, SAVE_AT = 2000, MAX_VRS = 64 };
static const double STEP = 0.01;

static void *lib;
static int refusals_logged;

static void *need(const char *name) {
    void *f = symbol(lib, name);
    if (!f) {
        fprintf(stderr, "master: the library does not export %s\n", name);
        exit(2);
    }
    return f;
}

static int parse_vrs(const char *text, unsigned int *out) {
    int n = 0;
    const char *p = text;
    while (n < MAX_VRS) {
        char *end;
        unsigned long vr = strtoul(p, &end, 10);
        if (end == p) return -1;
        out[n++] = (unsigned int)vr;
        if (*end != ',') return *end ? -1 : n;
        p = end + 1;
    }
    return -1;
}

/* The commands of step k: about hover (100 rad/s for the default mass), a climb for the first
 * 10 s, a yaw that turns one way and back (rotors 1 and 3 against 2 and 4, every 3 s), and a
 * short roll pulse at 20 s, so every state moves. */
static void commands(int k, double *w) {
    double climb = k < 1000 ? 0.5 : 0.0, yaw = (k / 300) % 2 ? 0.2 : -0.2, roll = k >= 2000 && k < 2010 ? 0.01 : 0.0;
    w[0] = 100.0 + climb + yaw;
    w[1] = 100.0 + climb - yaw + roll;
    w[2] = 100.0 + climb + yaw;
    w[3] = 100.0 + climb - yaw - roll;
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    (void)category;
    if (status == fmi3Error && strstr(message, "was not made by this FMU")) refusals_logged++;
}

static void logger2(void *env, const char *name, fmi2Status status, const char *category, const char *message, ...) {
    (void)env;
    (void)name;
    (void)category;
    if (status == 3 && strstr(message, "was not made by this FMU")) refusals_logged++;
}

static void fail(const char *what) {
    fprintf(stderr, "master: %s\n", what);
    exit(1);
}

static void print_row(double t, const double *y, int n) {
    printf("%.17g", t);
    for (int i = 0; i < n; i++) printf(",%.17g", y[i]);
    printf("\n");
}

static void fly3(const char *token, unsigned int *cmd, unsigned int *out, int n_out) {
    fmi3InstantiateCoSimulationTYPE *instantiate = need("fmi3InstantiateCoSimulation");
    fmi3EnterInitializationModeTYPE *enter = need("fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE *leave = need("fmi3ExitInitializationMode");
    fmi3SetFloat64TYPE *set = need("fmi3SetFloat64");
    fmi3GetFloat64TYPE *get = need("fmi3GetFloat64");
    fmi3DoStepTYPE *step = need("fmi3DoStep");
    fmi3GetFMUStateTYPE *get_state = need("fmi3GetFMUState");
    fmi3SetFMUStateTYPE *set_state = need("fmi3SetFMUState");
    fmi3FreeFMUStateTYPE *free_state = need("fmi3FreeFMUState");
    fmi3TerminateTYPE *terminate = need("fmi3Terminate");
    fmi3FreeInstanceTYPE *free_instance = need("fmi3FreeInstance");
    fmi3Instance inst = instantiate("platform", token, NULL, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger3, NULL);
    if (!inst) fail("fmi3InstantiateCoSimulation returned NULL");
    if (enter(inst, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK || leave(inst) != fmi3OK) fail("initialization failed");
    double w[4], y[MAX_VRS], again[MAX_VRS];
    fmi3FMUState saved = NULL;
    for (int k = 0; k <= STEPS; k++) {
        double t = k * STEP;
        if (get(inst, out, (size_t)n_out, y, (size_t)n_out) != fmi3OK) fail("fmi3GetFloat64 failed");
        if (k % PRINT_EVERY == 0) print_row(t, y, n_out);
        if (k == STEPS) break;
        if (k == SAVE_AT && get_state(inst, &saved) != fmi3OK) fail("fmi3GetFMUState failed");
        commands(k, w);
        fmi3Boolean event, stop, early;
        fmi3Float64 last;
        if (set(inst, cmd, 4, w, 4) != fmi3OK) fail("fmi3SetFloat64 failed");
        if (step(inst, t, STEP, fmi3True, &event, &stop, &early, &last) != fmi3OK) fail("fmi3DoStep failed");
    }
    /* A state it never made (4 KiB of zeros) is refused; its own state restores the midpoint. */
    void *junk = calloc(1, 4096);
    if (set_state(inst, junk) != fmi3Error || refusals_logged != 1) fail("a foreign FMU state was not refused");
    free(junk);
    if (set_state(inst, saved) != fmi3OK || free_state(inst, &saved) != fmi3OK) fail("the FMU's own state did not restore");
    if (get(inst, out, (size_t)n_out, again, (size_t)n_out) != fmi3OK) fail("fmi3GetFloat64 after restore failed");
    print_row(SAVE_AT * STEP, again, n_out);
    terminate(inst);
    free_instance(inst);
}

typedef fmi2Component fmi2InstantiateTYPE(const char *, int, const char *, const char *, const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status fmi2SetupExperimentTYPE(fmi2Component, fmi2Boolean, double, double, fmi2Boolean, double);
typedef fmi2Status fmi2ComponentTYPE(fmi2Component);
typedef fmi2Status fmi2RealTYPE(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef fmi2Status fmi2DoStepTYPE(fmi2Component, double, double, fmi2Boolean);
typedef fmi2Status fmi2StateTYPE(fmi2Component, fmi2FMUstate *);
typedef fmi2Status fmi2SetStateTYPE(fmi2Component, fmi2FMUstate);
typedef void fmi2FreeInstanceTYPE(fmi2Component);

static void fly2(const char *guid, unsigned int *cmd, unsigned int *out, int n_out) {
    fmi2InstantiateTYPE *instantiate = need("fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = need("fmi2SetupExperiment");
    fmi2ComponentTYPE *enter = need("fmi2EnterInitializationMode");
    fmi2ComponentTYPE *leave = need("fmi2ExitInitializationMode");
    fmi2RealTYPE *set = need("fmi2SetReal");
    fmi2RealTYPE *get = need("fmi2GetReal");
    fmi2DoStepTYPE *step = need("fmi2DoStep");
    fmi2StateTYPE *get_state = need("fmi2GetFMUstate");
    fmi2SetStateTYPE *set_state = need("fmi2SetFMUstate");
    fmi2StateTYPE *free_state = need("fmi2FreeFMUstate");
    fmi2ComponentTYPE *terminate = need("fmi2Terminate");
    fmi2FreeInstanceTYPE *free_instance = need("fmi2FreeInstance");
    fmi2CallbackFunctions callbacks = {logger2, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("platform", 1, guid, NULL, &callbacks, 0, 0);
    if (!c) fail("fmi2Instantiate returned NULL");
    if (setup(c, 0, 0.0, 0.0, 0, 0.0) != 0 || enter(c) != 0 || leave(c) != 0) fail("initialization failed");
    double w[4], y[MAX_VRS], again[MAX_VRS];
    fmi2FMUstate saved = NULL;
    for (int k = 0; k <= STEPS; k++) {
        double t = k * STEP;
        if (get(c, out, (size_t)n_out, y) != 0) fail("fmi2GetReal failed");
        if (k % PRINT_EVERY == 0) print_row(t, y, n_out);
        if (k == STEPS) break;
        if (k == SAVE_AT && get_state(c, &saved) != 0) fail("fmi2GetFMUstate failed");
        commands(k, w);
        if (set(c, cmd, 4, w) != 0) fail("fmi2SetReal failed");
        if (step(c, t, STEP, 1) != 0) fail("fmi2DoStep failed");
    }
    void *junk = calloc(1, 4096);
    if (set_state(c, junk) != 3 || refusals_logged != 1) fail("a foreign FMU state was not refused");
    free(junk);
    if (set_state(c, saved) != 0 || free_state(c, &saved) != 0) fail("the FMU's own state did not restore");
    if (get(c, out, (size_t)n_out, again) != 0) fail("fmi2GetReal after restore failed");
    print_row(SAVE_AT * STEP, again, n_out);
    terminate(c);
    free_instance(c);
}

int main(int argc, char **argv) {
    if (argc != 6) {
        fprintf(stderr, "usage: master 3|2 LIBRARY TOKEN COMMAND_VRS OUTPUT_VRS\n");
        return 2;
    }
    lib = load(argv[2]);
    if (!lib) {
        fprintf(stderr, "master: cannot load %s\n", argv[2]);
        return 2;
    }
    unsigned int cmd[MAX_VRS], out[MAX_VRS];
    if (parse_vrs(argv[4], cmd) != 4) fail("COMMAND_VRS needs four value references");
    int n_out = parse_vrs(argv[5], out);
    if (n_out < 1) fail("OUTPUT_VRS is empty");
    if (strcmp(argv[1], "3") == 0)
        fly3(argv[3], cmd, out, n_out);
    else if (strcmp(argv[1], "2") == 0)
        fly2(argv[3], cmd, out, n_out);
    else
        fail("the FMI version is 3 or 2");
    printf("ok\n");
    return 0;
}
