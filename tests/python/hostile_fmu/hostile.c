/*
 * A hostile controller FMU (FMI 2.0 Co-Simulation) for the HIL runner's safety tests
 * (tests/python/test_hil_safety.py): the variable names of UvmsZmpController.fmu, and a
 * behaviour chosen by the Integer parameter `mode` that acts from time `t_event` [s] on:
 *
 *   0 follow      the first command is the measured position; joint 1 then moves by
 *                 `amplitude` * (1 - cos(pi t)) / 2 [rad] from rest (a slow, legal motion)
 *   1 ignore      every command is `amplitude` [rad], whatever was measured
 *   2 jump        as follow, then joint 1 jumps by `amplitude` [rad]
 *   3 nan         as follow, then q_cmd_1 is NaN
 *   4 error       as follow, then fmi2DoStep returns fmi2Error
 *   5 block       as follow, then fmi2DoStep never returns
 *   6 segfault    as follow, then fmi2DoStep writes through a NULL pointer
 *
 * Value references: inputs q_meas_1..3 0-2, pitch_meas 3, pitch_rate_meas 4; outputs q_cmd_1..3
 * 10-12, qd_cmd_1..3 13-15; parameters mode 100 (Integer), t_event 101, amplitude 102.
 */
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define EXPORT __attribute__((visibility("default")))

typedef void *fmi2Component;
typedef int fmi2Status;
typedef struct {
    void (*logger)(void *env, const char *instance, fmi2Status status, const char *category,
                   const char *message, ...);
    void *(*allocateMemory)(size_t n, size_t size);
    void (*freeMemory)(void *p);
    void (*stepFinished)(void *env, fmi2Status status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

typedef struct {
    const fmi2CallbackFunctions *cb;
    double q_meas[3], pitch, pitch_rate;
    double q0[3], q_cmd[3], qd_cmd[3];
    int mode, initialised;
    double t_event, amplitude, time;
} Inst;

EXPORT const char *fmi2GetVersion(void) { return "2.0"; }
EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }

EXPORT fmi2Component fmi2Instantiate(const char *name, int type, const char *guid,
                                     const char *resources, const fmi2CallbackFunctions *cb,
                                     int visible, int loggingOn) {
    Inst *x;
    (void)name; (void)type; (void)guid; (void)resources; (void)visible; (void)loggingOn;
    if (cb == NULL || cb->allocateMemory == NULL) return NULL;
    x = cb->allocateMemory(1, sizeof *x);
    if (x == NULL) return NULL;
    memset(x, 0, sizeof *x);
    x->cb = cb;
    x->t_event = 1.0;
    x->amplitude = 0.1;
    return x;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Inst *x = c;
    if (x != NULL) x->cb->freeMemory(x);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, int on, size_t n, const char *const k[]) {
    (void)c; (void)on; (void)n; (void)k;
    return 0;
}
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, int a, double b, double start, int d,
                                      double e) {
    Inst *x = c;
    (void)a; (void)b; (void)d; (void)e;
    x->time = start;
    return 0;
}
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return 0; }

static void command(Inst *x, double t) {
    int i;
    for (i = 0; i < 3; i++) {
        x->q_cmd[i] = x->mode == 1 ? x->amplitude : x->q0[i];
        x->qd_cmd[i] = 0;
    }
    if (x->mode != 1) {
        x->q_cmd[0] += x->amplitude * (1.0 - cos(M_PI * t)) / 2.0;
        x->qd_cmd[0] = x->amplitude * M_PI * sin(M_PI * t) / 2.0;
    }
    if (t >= x->t_event) {
        if (x->mode == 2) x->q_cmd[0] += x->amplitude;
        if (x->mode == 3) x->q_cmd[0] = NAN;
    }
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *x = c;
    memcpy(x->q0, x->q_meas, sizeof x->q0);
    x->initialised = 1;
    command(x, x->time);
    return 0;
}
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return 0; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { Inst *x = c; x->time = 0; return 0; }

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const unsigned vr[], size_t n, double v[]) {
    Inst *x = c;
    size_t i;
    for (i = 0; i < n; i++) {
        unsigned r = vr[i];
        if (r <= 2) v[i] = x->q_meas[r];
        else if (r == 3) v[i] = x->pitch;
        else if (r == 4) v[i] = x->pitch_rate;
        else if (r >= 10 && r <= 12) v[i] = x->q_cmd[r - 10];
        else if (r >= 13 && r <= 15) v[i] = x->qd_cmd[r - 13];
        else if (r == 101) v[i] = x->t_event;
        else if (r == 102) v[i] = x->amplitude;
        else return 3;
    }
    return 0;
}
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const unsigned vr[], size_t n, const double v[]) {
    Inst *x = c;
    size_t i;
    for (i = 0; i < n; i++) {
        unsigned r = vr[i];
        if (r <= 2) x->q_meas[r] = v[i];
        else if (r == 3) x->pitch = v[i];
        else if (r == 4) x->pitch_rate = v[i];
        else if (r == 101) x->t_event = v[i];
        else if (r == 102) x->amplitude = v[i];
        else return 3;
    }
    return 0;
}
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const unsigned vr[], size_t n, int v[]) {
    Inst *x = c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] != 100) return 3;
        v[i] = x->mode;
    }
    return 0;
}
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const unsigned vr[], size_t n, const int v[]) {
    Inst *x = c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] != 100) return 3;
        x->mode = v[i];
    }
    return 0;
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const unsigned vr[], size_t n, int v[]) {
    (void)c; (void)vr; (void)n; (void)v;
    return 3;
}
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const unsigned vr[], size_t n, const int v[]) {
    (void)c; (void)vr; (void)n; (void)v;
    return 3;
}
EXPORT fmi2Status fmi2GetString(fmi2Component c, const unsigned vr[], size_t n, const char *v[]) {
    (void)c; (void)vr; (void)n; (void)v;
    return 3;
}
EXPORT fmi2Status fmi2SetString(fmi2Component c, const unsigned vr[], size_t n,
                                const char *const v[]) {
    (void)c; (void)vr; (void)n; (void)v;
    return 3;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, double t, double h, int noSetPrior) {
    Inst *x = c;
    (void)noSetPrior;
    if (t >= x->t_event) {
        if (x->mode == 4) return 3;
        if (x->mode == 5)
            for (;;) pause();
        if (x->mode == 6) {
            volatile int *nowhere = NULL;
            *nowhere = 1;
        }
    }
    x->time = t + h;
    command(x, x->time);
    return 0;
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return 3; }
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, int k, fmi2Status *v) { (void)c; (void)k; (void)v; return 3; }
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, int k, double *v) { (void)c; (void)k; (void)v; return 3; }
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, int k, int *v) { (void)c; (void)k; (void)v; return 3; }
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, int k, int *v) { (void)c; (void)k; (void)v; return 3; }
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, int k, const char **v) { (void)c; (void)k; (void)v; return 3; }
