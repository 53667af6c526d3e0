/*
 * Native cycle benchmark of an FMI 2.0 CS FMU through the C ABI (dlopen):
 *   fmi2SetReal(all real inputs) ; fmi2DoStep(h = 1 ms) ; fmi2GetReal(all real
 *   outputs) ; fmi2GetInteger(all integer outputs)
 * with ideal servos (q_meas_i <- q_cmd_i; a lone input is fed its first output).
 * The FMU runs in mode 1 (RR) when it has a `mode` parameter. Each repetition
 * is a batch of BATCH cycles timed as a whole (clock overhead stays out of the
 * figure); runs of 6 s of simulated time (6000 cycles) are restarted with
 * fmi2Reset so the measurement covers the moving and the holding phase.
 * Prints: median/min/p90 ns per cycle over the batches.
 * Usage: native_bench FMU_DIR [RUNS [N_IN N_OUT N_INT_OUT]]
 * The optional shape pads the arrays by repeating value references, so a
 * trivial FMU can be driven with exactly the calls of a bigger one.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi_host.h"

typedef struct {
    const char *name;
    fmi2ValueReference vr;
    double start;
} ProfileVar;

#include "profile.h"

#define H 0.001
#define BATCH 1000
#define CYCLES_PER_RUN 6000

static void logger(fmi2ComponentEnvironment env, fmi2String inst, fmi2Status st, fmi2String cat, fmi2String msg, ...) {
    (void)env; (void)cat;
    if (st >= fmi2Warning) fprintf(stderr, "[%s] status %d: %s\n", inst, (int)st, msg);
}

static uint64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static FmiApi api;

static int initialize(fmi2Component c) {
    for (int i = 0; i < PROFILE_N_INT_FIXED; i++)
        if (strcmp(PROFILE_INT_FIXED[i].name, "mode") == 0) {
            fmi2Integer one = 1;
            if (api.SetInteger(c, &PROFILE_INT_FIXED[i].vr, 1, &one) != fmi2OK) return -1;
        }
    if (api.SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0) != fmi2OK) return -1;
    if (api.EnterInitializationMode(c) != fmi2OK) return -1;
    if (api.ExitInitializationMode(c) != fmi2OK) return -1;
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s FMU_DIR [RUNS]\n", argv[0]);
        return 2;
    }
    int runs = argc > 2 ? atoi(argv[2]) : 20;
    if (fmi_api_load(&api, argv[1], PROFILE_MODEL_IDENTIFIER) != 0) return 1;
    char uri[4200];
    snprintf(uri, sizeof uri, "file://%s/resources", argv[1]);
    static fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = api.Instantiate("bench", fmi2CoSimulation, PROFILE_GUID, uri, &cb, fmi2False, fmi2False);
    if (!c || initialize(c) != 0) {
        fprintf(stderr, "instantiate/initialize failed\n");
        return 1;
    }
    int NI = PROFILE_N_REAL_IN, NO = PROFILE_N_REAL_OUT, NIO = PROFILE_N_INT_OUT;
    if (argc > 5) {
        NI = atoi(argv[3]);
        NO = atoi(argv[4]);
        NIO = atoi(argv[5]);
    }
    if (NI < 1 || NI > 64 || NO < 1 || NO > 64 || NIO < 0 || NIO > 64) return 2;
    fmi2ValueReference in_vr[64], out_vr[64], iout_vr[64];
    double u[64], y[64];
    fmi2Integer iy[64];
    int feedback_from[64]; /* output index fed into input i, or -1 */
    for (int i = 0; i < NI; i++) {
        const ProfileVar *v = &PROFILE_REAL_IN[i % PROFILE_N_REAL_IN];
        in_vr[i] = v->vr;
        u[i] = v->start;
        feedback_from[i] = -1;
        if (strncmp(v->name, "q_meas_", 7) == 0) {
            char want[64];
            snprintf(want, sizeof want, "q_cmd_%s", v->name + 7);
            for (int o = 0; o < PROFILE_N_REAL_OUT && o < NO; o++)
                if (strcmp(PROFILE_REAL_OUT[o].name, want) == 0) feedback_from[i] = o;
        }
    }
    if (PROFILE_N_REAL_IN == 1)
        for (int i = 0; i < NI; i++) feedback_from[i] = 0;
    for (int o = 0; o < NO; o++) out_vr[o] = PROFILE_REAL_OUT[o % PROFILE_N_REAL_OUT].vr;
    for (int o = 0; o < NIO; o++) iout_vr[o] = PROFILE_INT_OUT[o % (PROFILE_N_INT_OUT ? PROFILE_N_INT_OUT : 1)].vr;
    if (NIO > 0 && PROFILE_N_INT_OUT == 0) return 2;
    if (api.GetReal(c, out_vr, NO, y) != fmi2OK) return 1;
    for (int i = 0; i < NI; i++)
        if (feedback_from[i] >= 0) u[i] = y[feedback_from[i]];

    int batches_per_run = CYCLES_PER_RUN / BATCH;
    int nb = runs * batches_per_run;
    double *per_cycle = malloc(sizeof(double) * (size_t)nb);
    double checksum = 0.0;
    int b = 0;
    for (int r = 0; r < runs + 1; r++) { /* run 0 is a warm-up */
        long k = 0;
        for (int bb = 0; bb < batches_per_run; bb++) {
            uint64_t t0 = now_ns();
            for (int j = 0; j < BATCH; j++, k++) {
                fmi2Status s = api.SetReal(c, in_vr, NI, u);
                s |= api.DoStep(c, k * H, H, fmi2True);
                s |= api.GetReal(c, out_vr, NO, y);
                if (NIO) s |= api.GetInteger(c, iout_vr, NIO, iy);
                if (s != fmi2OK) {
                    fprintf(stderr, "cycle %ld failed\n", k);
                    return 1;
                }
                for (int i = 0; i < NI; i++)
                    if (feedback_from[i] >= 0) u[i] = y[feedback_from[i]];
            }
            uint64_t t1 = now_ns();
            if (r > 0) per_cycle[b++] = (double)(t1 - t0) / BATCH;
        }
        checksum += y[0];
        if (api.Reset(c) != fmi2OK || initialize(c) != 0) {
            fprintf(stderr, "reset failed\n");
            return 1;
        }
        if (api.GetReal(c, out_vr, NO, y) != fmi2OK) return 1;
        for (int i = 0; i < NI; i++)
            u[i] = feedback_from[i] >= 0 ? y[feedback_from[i]] : PROFILE_REAL_IN[i % PROFILE_N_REAL_IN].start;
    }
    qsort(per_cycle, (size_t)nb, sizeof(double), cmp_double);
    printf("%s%s native median_ns=%.1f min_ns=%.1f p90_ns=%.1f batches=%d cycles_per_batch=%d inputs=%d outputs=%d+%d checksum=%g\n",
           PROFILE_MODEL_IDENTIFIER, argc > 5 ? "(shaped)" : "", per_cycle[nb / 2], per_cycle[0], per_cycle[(nb * 9) / 10], nb, BATCH, NI, NO, NIO,
           checksum);
    api.FreeInstance(c);
    free(per_cycle);
    return 0;
}
