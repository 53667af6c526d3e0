/*
 * C host test of an FMI 2.0 Co-Simulation FMU, run under AddressSanitizer +
 * UndefinedBehaviorSanitizer and under valgrind by tests/c/run_c_tests.sh.
 *
 * Usage: host_test FMU_DIR ODD_DIR
 *   FMU_DIR  the unzipped FMU
 *   ODD_DIR  a second unzipped copy whose path contains a space and a '%'
 *
 * Everything goes through the standard C API, resolved with dlopen/dlsym; the
 * variables come from profile.h, generated from the FMU's modelDescription.xml
 * by gen_profile.py. Each test prints "ok"/"not ok"; the exit code is the
 * number of failed tests (0 = all passed).
 */
#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "fmi_host.h"

typedef struct {
    const char *name;
    fmi2ValueReference vr;
    double start;
} ProfileVar;

#include "profile.h"

#define H 0.001
#define MAX_IN 64
#define MAX_OUT 128

static FmiApi api;
static const char *fmu_dir;
static const char *odd_dir;
static char fmu_uri[8192];
static char odd_uri[8192];

/* ------------------------------------------------------------------------ */
/* Logger: variadic as the standard declares it; records every message.     */

#define MAX_LOG 4096
typedef struct {
    fmi2ComponentEnvironment env;
    char instance[128];
    fmi2Status status;
    char category[64];
    char message[1024];
} LogRecord;

static LogRecord log_records[MAX_LOG];
static int log_count; /* total ever recorded; record i lives in log_records[i % MAX_LOG] */
#define LOG_AT(i) (&log_records[(i) % MAX_LOG])
static int log_first(int mark) { return mark > log_count - MAX_LOG ? mark : log_count - MAX_LOG; }

static void test_logger(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    LogRecord *r = LOG_AT(log_count);
    log_count++;
    va_list ap;
    r->env = env;
    snprintf(r->instance, sizeof r->instance, "%s", instanceName ? instanceName : "(null)");
    r->status = status;
    snprintf(r->category, sizeof r->category, "%s", category ? category : "(null)");
    if (message) {
        va_start(ap, message);
        vsnprintf(r->message, sizeof r->message, message, ap);
        va_end(ap);
    } else {
        snprintf(r->message, sizeof r->message, "(null message)");
    }
    if (getenv("HOST_TEST_VERBOSE"))
        fprintf(stderr, "  [log %s %d %s] %s\n", r->instance, (int)status, r->category, r->message);
}

static int ci_contains(const char *hay, const char *needle) {
    size_t n = strlen(needle);
    for (; *hay; hay++) {
        size_t i = 0;
        while (i < n && hay[i] && tolower((unsigned char)hay[i]) == tolower((unsigned char)needle[i])) i++;
        if (i == n) return 1;
    }
    return n == 0;
}

/* Index of the first record since `mark` with status >= min_status whose
 * message contains `needle` (case-insensitive), or -1. */
static int log_find(int mark, fmi2Status min_status, const char *needle) {
    for (int i = log_first(mark); i < log_count; i++)
        if (LOG_AT(i)->status >= min_status && ci_contains(LOG_AT(i)->message, needle)) return i;
    return -1;
}

static void log_dump(int mark) {
    int first = log_first(mark);
    if (log_count - first > 40) first = log_count - 40; /* the last 40 are enough to diagnose */
    for (int i = first; i < log_count; i++)
        fprintf(stderr, "    log[%d] inst=%s status=%d cat=%s: %s\n", i, LOG_AT(i)->instance,
                (int)LOG_AT(i)->status, LOG_AT(i)->category, LOG_AT(i)->message);
    if (mark == log_count) fprintf(stderr, "    (no log messages)\n");
}

/* ------------------------------------------------------------------------ */
/* Tiny test framework                                                      */

static int cur_failed;
static int n_passed, n_failed;

#define CHECK(cond, ...)                                                          \
    do {                                                                          \
        if (!(cond)) {                                                            \
            cur_failed++;                                                         \
            fprintf(stderr, "    FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);   \
            fprintf(stderr, __VA_ARGS__);                                         \
            fprintf(stderr, "\n");                                                \
        }                                                                         \
    } while (0)

/* Each test runs in a forked child, so a crash (or a sanitizer abort) fails
 * that test only and the others still report; the child's exit also runs the
 * leak checkers (LeakSanitizer, valgrind) for what that test did. */
static void run_test(const char *name, void (*fn)(void)) {
    fprintf(stderr, "-- %s\n", name);
    fflush(stdout);
    fflush(stderr);
    pid_t pid = fork();
    if (pid < 0) {
        perror("fork");
        exit(100);
    }
    if (pid == 0) {
        cur_failed = 0;
        fn();
        fflush(stdout);
        fflush(stderr);
        exit(cur_failed ? 1 : 0);
    }
    int status = 0;
    while (waitpid(pid, &status, 0) < 0) {}
    if (WIFEXITED(status) && WEXITSTATUS(status) == 0) {
        n_passed++;
        printf("ok - %s\n", name);
    } else {
        n_failed++;
        if (WIFSIGNALED(status))
            printf("not ok - %s (crashed: signal %d)\n", name, WTERMSIG(status));
        else
            printf("not ok - %s (exit %d: failed checks, or a sanitizer/valgrind report above)\n", name,
                   WEXITSTATUS(status));
    }
    fflush(stdout);
}

static const char *st_name(fmi2Status s) {
    switch (s) {
    case fmi2OK: return "fmi2OK";
    case fmi2Warning: return "fmi2Warning";
    case fmi2Discard: return "fmi2Discard";
    case fmi2Error: return "fmi2Error";
    case fmi2Fatal: return "fmi2Fatal";
    case fmi2Pending: return "fmi2Pending";
    default: return "(invalid status)";
    }
}

/* ------------------------------------------------------------------------ */
/* Helpers over the profile                                                 */

static const ProfileVar *find_var(const ProfileVar *vars, int n, const char *name) {
    for (int i = 0; i < n; i++)
        if (strcmp(vars[i].name, name) == 0) return &vars[i];
    return NULL;
}

/* the fixed Integer parameter named "mode", if the FMU has one */
static const ProfileVar *mode_param(void) { return find_var(PROFILE_INT_FIXED, PROFILE_N_INT_FIXED, "mode"); }

/* the input the non-finite test poisons: q_meas_1 if present, else the first */
static const ProfileVar *nan_target(void) {
    const ProfileVar *v = find_var(PROFILE_REAL_IN, PROFILE_N_REAL_IN, "q_meas_1");
    return v ? v : &PROFILE_REAL_IN[0];
}

static fmi2ValueReference in_vr[MAX_IN], out_vr[MAX_OUT], iout_vr[MAX_OUT];

static void init_vr_arrays(void) {
    for (int i = 0; i < PROFILE_N_REAL_IN; i++) in_vr[i] = PROFILE_REAL_IN[i].vr;
    for (int i = 0; i < PROFILE_N_REAL_OUT; i++) out_vr[i] = PROFILE_REAL_OUT[i].vr;
    for (int i = 0; i < PROFILE_N_INT_OUT; i++) iout_vr[i] = PROFILE_INT_OUT[i].vr;
}

/* Deterministic input pattern: small excursions around the start values. */
static void inputs_at(int k, int pattern, double *u) {
    for (int i = 0; i < PROFILE_N_REAL_IN; i++)
        u[i] = PROFILE_REAL_IN[i].start + 0.01 * sin(0.003 * (k + 1) * (i + 1) + 0.7 * pattern);
}

static const fmi2CallbackFunctions callbacks_for_env_storage_dummy = {0};

static fmi2CallbackFunctions make_callbacks(void *env) {
    fmi2CallbackFunctions cb = callbacks_for_env_storage_dummy;
    cb.logger = test_logger;
    cb.allocateMemory = calloc;
    cb.freeMemory = free;
    cb.stepFinished = NULL;
    cb.componentEnvironment = env;
    return cb;
}

/* fmi2Instantiate keeps the pointer to the callbacks struct (FMI 2.0 says the
 * struct must outlive the instance), so each instance gets a static slot. */
#define MAX_CB 512
static fmi2CallbackFunctions cb_slots[MAX_CB];
static int cb_used;

static fmi2Component instantiate_full(const char *name, void *env, const char *guid, const char *uri,
                                      fmi2Type type) {
    if (cb_used >= MAX_CB) {
        fprintf(stderr, "too many instances in host_test\n");
        exit(100);
    }
    fmi2CallbackFunctions *cb = &cb_slots[cb_used++];
    *cb = make_callbacks(env);
    return api.Instantiate(name, type, guid, uri, cb, fmi2False, fmi2True);
}

static fmi2Component instantiate(const char *name, void *env) {
    return instantiate_full(name, env, PROFILE_GUID, fmu_uri, fmi2CoSimulation);
}

/* SetupExperiment, mode, Enter/ExitInitializationMode. Returns the worst status. */
static fmi2Status initialize(fmi2Component c, int mode) {
    fmi2Status worst = fmi2OK, s;
    const ProfileVar *m = mode_param();
    s = api.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    if (s > worst) worst = s;
    if (m) {
        fmi2Integer v = mode;
        s = api.SetInteger(c, &m->vr, 1, &v);
        if (s > worst) worst = s;
    }
    s = api.EnterInitializationMode(c);
    if (s > worst) worst = s;
    s = api.ExitInitializationMode(c);
    if (s > worst) worst = s;
    return worst;
}

static fmi2Component new_initialized(const char *name, void *env, int mode) {
    fmi2Component c = instantiate(name, env);
    if (!c) return NULL;
    fmi2Status s = initialize(c, mode);
    if (s != fmi2OK) {
        fprintf(stderr, "    initialization of %s returned %s\n", name, st_name(s));
        log_dump(0);
        api.FreeInstance(c);
        return NULL;
    }
    return c;
}

typedef struct {
    double r[MAX_OUT];
    fmi2Integer i[MAX_OUT];
} Outputs;

static fmi2Status get_outputs(fmi2Component c, Outputs *o) {
    memset(o, 0, sizeof *o);
    fmi2Status s1 = api.GetReal(c, out_vr, PROFILE_N_REAL_OUT, o->r);
    fmi2Status s2 = PROFILE_N_INT_OUT ? api.GetInteger(c, iout_vr, PROFILE_N_INT_OUT, o->i) : fmi2OK;
    return s1 > s2 ? s1 : s2;
}

static int outputs_equal(const Outputs *a, const Outputs *b, int with_int) {
    if (memcmp(a->r, b->r, sizeof(double) * PROFILE_N_REAL_OUT) != 0) return 0;
    if (with_int && memcmp(a->i, b->i, sizeof(fmi2Integer) * PROFILE_N_INT_OUT) != 0) return 0;
    return 1;
}

static void print_output_diff(const Outputs *a, const Outputs *b) {
    for (int i = 0; i < PROFILE_N_REAL_OUT; i++)
        if (memcmp(&a->r[i], &b->r[i], sizeof(double)) != 0)
            fprintf(stderr, "    %s: %.17g vs %.17g\n", PROFILE_REAL_OUT[i].name, a->r[i], b->r[i]);
    for (int i = 0; i < PROFILE_N_INT_OUT; i++)
        if (a->i[i] != b->i[i])
            fprintf(stderr, "    %s: %d vs %d\n", PROFILE_INT_OUT[i].name, a->i[i], b->i[i]);
}

/* One cycle: set inputs (pattern, step k), DoStep at t = t0 + k*H, get outputs. */
static fmi2Status cycle(fmi2Component c, double t0, int k, int pattern, Outputs *o) {
    double u[MAX_IN];
    inputs_at(k, pattern, u);
    fmi2Status s = api.SetReal(c, in_vr, PROFILE_N_REAL_IN, u);
    if (s != fmi2OK) return s;
    s = api.DoStep(c, t0 + k * H, H, fmi2True);
    if (s != fmi2OK) return s;
    return get_outputs(c, o);
}

/* Runs steps [k0, k1) and stores each step's outputs into trace[k - k0]. */
static int run_trace(fmi2Component c, int k0, int k1, int pattern, Outputs *trace) {
    for (int k = k0; k < k1; k++) {
        fmi2Status s = cycle(c, 0.0, k, pattern, &trace[k - k0]);
        if (s != fmi2OK) {
            fprintf(stderr, "    step %d returned %s\n", k, st_name(s));
            return -1;
        }
    }
    return 0;
}

static int traces_equal(const Outputs *a, const Outputs *b, int n, const char *what) {
    for (int k = 0; k < n; k++)
        if (!outputs_equal(&a[k], &b[k], 1)) {
            fprintf(stderr, "    %s: traces differ first at step %d:\n", what, k);
            print_output_diff(&a[k], &b[k]);
            return 0;
        }
    return 1;
}

/* ------------------------------------------------------------------------ */
/* Tests                                                                    */

static void t_version_and_platform(void) {
    const char *v = api.GetVersion();
    const char *p = api.GetTypesPlatform();
    CHECK(v && strcmp(v, "2.0") == 0, "fmi2GetVersion = %s", v ? v : "NULL");
    CHECK(p && strcmp(p, "default") == 0, "fmi2GetTypesPlatform = %s", p ? p : "NULL");
}

#define TRACE_N 400
static Outputs trace_a[TRACE_N], trace_b[TRACE_N], trace_c[TRACE_N], trace_d[TRACE_N];

static void t_two_instances_independent(void) {
    /* A and B step interleaved, with different modes (if the FMU has them) and
     * inputs; each must reproduce bit for bit what it does alone. Instance
     * names contain printf conversions: the FMU must never use them as format. */
    int env_a = 1, env_b = 2;
    const char *name_a = "A %s%n%s", *name_b = "B %d%n";
    int mode_a = 0, mode_b = mode_param() ? 1 : 0;
    int mark = log_count;
    fmi2Component a = new_initialized(name_a, &env_a, mode_a);
    fmi2Component b = new_initialized(name_b, &env_b, mode_b);
    CHECK(a && b, "instantiate + initialize two instances");
    if (!a || !b) goto out;
    CHECK(a != b, "distinct instance handles");
    for (int k = 0; k < TRACE_N; k++) {
        fmi2Status sa = cycle(a, 0.0, k, 0, &trace_a[k]);
        fmi2Status sb = cycle(b, 0.0, k, 1, &trace_b[k]);
        if (sa != fmi2OK || sb != fmi2OK) {
            CHECK(0, "interleaved step %d: A %s, B %s", k, st_name(sa), st_name(sb));
            log_dump(mark);
            goto out;
        }
    }
    api.FreeInstance(a);
    a = NULL;
    /* B keeps working after A is freed */
    Outputs ob;
    CHECK(get_outputs(b, &ob) == fmi2OK && outputs_equal(&ob, &trace_b[TRACE_N - 1], 1),
          "B unaffected by freeing A");
    api.FreeInstance(b);
    b = NULL;

    fmi2Component c = new_initialized("A alone", &env_a, mode_a);
    fmi2Component d = NULL;
    CHECK(c != NULL, "solo A");
    if (c) {
        CHECK(run_trace(c, 0, TRACE_N, 0, trace_c) == 0, "solo A run");
        CHECK(traces_equal(trace_a, trace_c, TRACE_N, "A interleaved vs alone"), "A independent of B");
        api.FreeInstance(c);
    }
    d = new_initialized("B alone", &env_b, mode_b);
    CHECK(d != NULL, "solo B");
    if (d) {
        CHECK(run_trace(d, 0, TRACE_N, 1, trace_d) == 0, "solo B run");
        CHECK(traces_equal(trace_b, trace_d, TRACE_N, "B interleaved vs alone"), "B independent of A");
        api.FreeInstance(d);
    }
    CHECK(!outputs_equal(&trace_a[TRACE_N - 1], &trace_b[TRACE_N - 1], 0),
          "A and B got different inputs but produced identical outputs");
    /* componentEnvironment echoed, instance name copied */
    for (int i = log_first(mark); i < log_count; i++) {
        LogRecord *r = LOG_AT(i);
        if (strcmp(r->instance, name_a) == 0) CHECK(r->env == &env_a, "A's log env echoed (log %d)", i);
        if (strcmp(r->instance, name_b) == 0) CHECK(r->env == &env_b, "B's log env echoed (log %d)", i);
    }
    return;
out:
    if (a) api.FreeInstance(a);
    if (b) api.FreeInstance(b);
}

static void t_fmu_state_roundtrip(void) {
    int mode = mode_param() ? 1 : 0;
    fmi2Component c = new_initialized("state", NULL, mode);
    CHECK(c != NULL, "instantiate");
    if (!c) return;
    int mark = log_count;
    Outputs saved, now;
    fmi2FMUstate s = NULL;
    CHECK(run_trace(c, 0, 200, 0, trace_a) == 0, "first 200 steps");
    CHECK(api.GetFMUstate(c, &s) == fmi2OK && s != NULL, "fmi2GetFMUstate");
    get_outputs(c, &saved);
    CHECK(run_trace(c, 200, 400, 0, trace_a) == 0, "steps 200..400");
    if (s) {
        CHECK(api.SetFMUstate(c, s) == fmi2OK, "fmi2SetFMUstate");
        CHECK(get_outputs(c, &now) == fmi2OK, "get after set");
        CHECK(outputs_equal(&saved, &now, 1), "outputs right after SetFMUstate equal the saved ones");
        if (!outputs_equal(&saved, &now, 1)) print_output_diff(&saved, &now);
        CHECK(run_trace(c, 200, 400, 0, trace_b) == 0, "steps 200..400 again");
        CHECK(traces_equal(trace_a, trace_b, 200, "replay after SetFMUstate"), "replay identical");
        /* GetFMUstate into an existing state overwrites it in place */
        fmi2FMUstate s2 = s;
        CHECK(api.GetFMUstate(c, &s2) == fmi2OK && s2 != NULL, "GetFMUstate reusing a state");
        s = s2;
        CHECK(api.FreeFMUstate(c, &s) == fmi2OK, "fmi2FreeFMUstate");
        CHECK(s == NULL, "FreeFMUstate sets the pointer to NULL");
    }
    if (cur_failed) log_dump(mark);
    api.FreeInstance(c);
}

static void t_serialized_state_fresh_instance(void) {
    int mode = mode_param() ? 1 : 0;
    fmi2Component a = new_initialized("ser A", NULL, mode);
    CHECK(a != NULL, "instantiate A");
    if (!a) return;
    int mark = log_count;
    fmi2FMUstate s = NULL;
    size_t size = 0;
    Outputs saved, now;
    CHECK(run_trace(a, 0, 300, 0, trace_a) == 0, "A steps 0..300");
    get_outputs(a, &saved);
    CHECK(api.GetFMUstate(a, &s) == fmi2OK && s, "GetFMUstate");
    CHECK(api.SerializedFMUstateSize(a, s, &size) == fmi2OK && size > 0, "SerializedFMUstateSize");
    fmi2Byte *blob = calloc(size ? size : 1, 1), *blob2 = calloc(size ? size : 1, 1);
    CHECK(api.SerializeFMUstate(a, s, blob, size) == fmi2OK, "SerializeFMUstate");
    CHECK(api.SerializeFMUstate(a, s, blob2, size) == fmi2OK && memcmp(blob, blob2, size) == 0,
          "serializing twice gives the same bytes");
    api.FreeFMUstate(a, &s);
    CHECK(run_trace(a, 300, 400, 0, trace_a) == 0, "A steps 300..400");
    api.FreeInstance(a);

    /* the blob is pointer-free: restore it into a brand-new instance */
    fmi2Component b = new_initialized("ser B", NULL, mode);
    CHECK(b != NULL, "instantiate B");
    if (b) {
        fmi2FMUstate sb = NULL;
        CHECK(api.DeSerializeFMUstate(b, blob, size, &sb) == fmi2OK && sb, "DeSerializeFMUstate");
        if (sb) {
            CHECK(api.SetFMUstate(b, sb) == fmi2OK, "SetFMUstate from blob");
            CHECK(get_outputs(b, &now) == fmi2OK && outputs_equal(&saved, &now, 1),
                  "restored outputs equal the saved ones");
            CHECK(run_trace(b, 300, 400, 0, trace_b) == 0, "B steps 300..400 from the restored time");
            CHECK(traces_equal(trace_a, trace_b, 100, "restored fresh instance vs original"), "identical");
            CHECK(api.FreeFMUstate(b, &sb) == fmi2OK, "free");
        }
        api.FreeInstance(b);
    }
    if (cur_failed) log_dump(mark);

    /* corrupted blobs are refused with fmi2Error and change nothing */
    struct { const char *what; size_t len; int corrupt; } bad[] = {
        {"truncated by one byte", size ? size - 1 : 0, 0},
        {"half", size / 2, 0},
        {"empty", 0, 0},
        {"all bytes 0xA5", size, 1},
        {"first byte flipped", size, 2},
        {"GUID region altered", size, 3},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        fmi2Component c = new_initialized("bad blob", NULL, mode);
        if (!c) { CHECK(0, "instantiate"); continue; }
        Outputs before, after;
        run_trace(c, 0, 10, 1, trace_c);
        get_outputs(c, &before);
        fmi2Byte *copy = malloc(size ? size : 1);
        memcpy(copy, blob, size);
        if (bad[i].corrupt == 1) memset(copy, 0xA5, size);
        if (bad[i].corrupt == 2) copy[0] ^= 0xFF;
        if (bad[i].corrupt == 3) {
            /* alter the first '{'-delimited GUID-looking byte run, else byte 12 */
            const char *g = PROFILE_GUID;
            size_t gl = strlen(g), pos = size;
            for (size_t j = 0; j + gl <= size; j++)
                if (memcmp(copy + j, g, gl) == 0) { pos = j + gl / 2; break; }
            if (pos >= size) pos = size > 12 ? 12 : 0;
            copy[pos] ^= 0x01;
        }
        /* an exact-size heap copy so ASan/valgrind catch any over-read */
        fmi2Byte *exact = malloc(bad[i].len ? bad[i].len : 1);
        memcpy(exact, copy, bad[i].len);
        fmi2FMUstate st = NULL;
        int m = log_count;
        fmi2Status r = api.DeSerializeFMUstate(c, exact, bad[i].len, &st);
        CHECK(r == fmi2Error, "DeSerializeFMUstate(%s) returned %s, expected fmi2Error", bad[i].what,
              st_name(r));
        CHECK(log_find(m, fmi2Error, "") >= 0, "DeSerializeFMUstate(%s) logged an error", bad[i].what);
        if (r == fmi2OK && st) api.FreeFMUstate(c, &st);
        CHECK(get_outputs(c, &after) == fmi2OK && outputs_equal(&before, &after, 1),
              "outputs unchanged after refused blob (%s)", bad[i].what);
        free(exact);
        free(copy);
        api.FreeInstance(c);
    }
    free(blob);
    free(blob2);
}

/* ---- the state-machine table ---- */

enum { ST_INSTANTIATED, ST_INIT_MODE, ST_STEP_COMPLETE, ST_TERMINATED, ST_COUNT };
#define B_INST (1 << ST_INSTANTIATED)
#define B_INIT (1 << ST_INIT_MODE)
#define B_STEP (1 << ST_STEP_COMPLETE)
#define B_TERM (1 << ST_TERMINATED)
static const char *state_names[ST_COUNT] = {"instantiated", "initializationMode", "stepComplete", "terminated"};

/* the time of the next step for an instance driven by drive_to */
static double cur_time_of_state = 0.0;

static fmi2Component drive_to(int state, const char *name) {
    fmi2Component c = instantiate(name, NULL);
    const ProfileVar *m = mode_param();
    cur_time_of_state = 0.0;
    if (!c) return NULL;
    if (state == ST_INSTANTIATED) return c;
    if (api.SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0) != fmi2OK) goto bad;
    if (m) {
        fmi2Integer v = 1;
        if (api.SetInteger(c, &m->vr, 1, &v) != fmi2OK) goto bad;
    }
    if (api.EnterInitializationMode(c) != fmi2OK) goto bad;
    if (state == ST_INIT_MODE) return c;
    if (api.ExitInitializationMode(c) != fmi2OK) goto bad;
    Outputs o;
    for (int k = 0; k < 3; k++)
        if (cycle(c, 0.0, k, 0, &o) != fmi2OK) goto bad;
    cur_time_of_state = 3 * H;
    if (state == ST_STEP_COMPLETE) return c;
    if (api.Terminate(c) != fmi2OK) goto bad;
    return c;
bad:
    fprintf(stderr, "    could not drive an instance to state %s\n", state_names[state]);
    api.FreeInstance(c);
    return NULL;
}

typedef fmi2Status (*Call)(fmi2Component c);

static fmi2ValueReference dummy_vr[1];
static fmi2Real dummy_real[1];
static fmi2Integer dummy_int[1];
static fmi2Boolean dummy_bool[1];
static fmi2String dummy_str[1] = {""};

static fmi2Status c_set_debug_logging(fmi2Component c) { return api.SetDebugLogging(c, fmi2True, 0, NULL); }
static fmi2Status c_setup(fmi2Component c) { return api.SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0); }
static fmi2Status c_enter(fmi2Component c) { return api.EnterInitializationMode(c); }
static fmi2Status c_exit(fmi2Component c) { return api.ExitInitializationMode(c); }
static fmi2Status c_terminate(fmi2Component c) { return api.Terminate(c); }
static fmi2Status c_reset(fmi2Component c) { return api.Reset(c); }
static fmi2Status c_get_real(fmi2Component c) { return api.GetReal(c, &out_vr[0], 1, dummy_real); }
static fmi2Status c_get_integer(fmi2Component c) {
    fmi2ValueReference vr = PROFILE_N_INT_OUT ? iout_vr[0] : out_vr[0];
    return PROFILE_N_INT_OUT ? api.GetInteger(c, &vr, 1, dummy_int) : api.GetInteger(c, dummy_vr, 0, dummy_int);
}
static fmi2Status c_get_boolean(fmi2Component c) { return api.GetBoolean(c, dummy_vr, 0, dummy_bool); }
static fmi2Status c_get_string(fmi2Component c) { return api.GetString(c, dummy_vr, 0, dummy_str); }
static fmi2Status c_set_real(fmi2Component c) {
    double v = PROFILE_REAL_IN[0].start;
    return api.SetReal(c, &in_vr[0], 1, &v);
}
static fmi2Status c_set_integer(fmi2Component c) {
    const ProfileVar *m = mode_param();
    fmi2Integer v = 1;
    return m ? api.SetInteger(c, &m->vr, 1, &v) : api.SetInteger(c, dummy_vr, 0, &v);
}
static fmi2Status c_set_boolean(fmi2Component c) { return api.SetBoolean(c, dummy_vr, 0, dummy_bool); }
static fmi2Status c_set_string(fmi2Component c) { return api.SetString(c, dummy_vr, 0, dummy_str); }
static fmi2Status c_dir_der(fmi2Component c) {
    double dk = 1.0, du = 0.0;
    return api.GetDirectionalDerivative(c, &out_vr[0], 1, &in_vr[0], 1, &dk, &du);
}
static fmi2Status c_set_in_der(fmi2Component c) {
    fmi2Integer order = 1;
    double v = 0.0;
    return api.SetRealInputDerivatives(c, &in_vr[0], 1, &order, &v);
}
static fmi2Status c_get_out_der(fmi2Component c) {
    fmi2Integer order = 1;
    double v = 0.0;
    return api.GetRealOutputDerivatives(c, &out_vr[0], 1, &order, &v);
}
static fmi2Status c_do_step(fmi2Component c) { return api.DoStep(c, cur_time_of_state, H, fmi2True); }
static fmi2Status c_cancel_step(fmi2Component c) { return api.CancelStep(c); }
static fmi2Status c_get_status(fmi2Component c) {
    fmi2Status v;
    return api.GetStatus(c, fmi2DoStepStatus, &v);
}
static fmi2Status c_get_real_status(fmi2Component c) {
    fmi2Real v;
    return api.GetRealStatus(c, fmi2LastSuccessfulTime, &v);
}
static fmi2Status c_get_integer_status(fmi2Component c) {
    fmi2Integer v;
    return api.GetIntegerStatus(c, fmi2LastSuccessfulTime, &v);
}
static fmi2Status c_get_boolean_status(fmi2Component c) {
    fmi2Boolean v;
    return api.GetBooleanStatus(c, fmi2Terminated, &v);
}
static fmi2Status c_get_string_status(fmi2Component c) {
    fmi2String v;
    return api.GetStringStatus(c, fmi2PendingStatus, &v);
}
static fmi2Status c_get_fmu_state(fmi2Component c) {
    fmi2FMUstate s = NULL;
    fmi2Status r = api.GetFMUstate(c, &s);
    if (r == fmi2OK) {
        fmi2Status r2 = api.SetFMUstate(c, s);
        fmi2Status r3 = api.FreeFMUstate(c, &s);
        if (r2 > r) r = r2;
        if (r3 > r) r = r3;
    }
    return r;
}

/* Allowed states per function, from the FMI 2.0 Co-Simulation state machine
 * (only the four states a host reaches on normal paths are probed here). */
static const struct {
    const char *fn;
    Call call;
    int allowed;
} table[] = {
    {"SetDebugLogging", c_set_debug_logging, B_INST | B_INIT | B_STEP | B_TERM},
    {"SetupExperiment", c_setup, B_INST},
    {"EnterInitializationMode", c_enter, B_INST},
    {"ExitInitializationMode", c_exit, B_INIT},
    {"Terminate", c_terminate, B_STEP},
    {"Reset", c_reset, B_INST | B_INIT | B_STEP | B_TERM},
    {"GetReal", c_get_real, B_INIT | B_STEP | B_TERM},
    {"GetInteger", c_get_integer, B_INIT | B_STEP | B_TERM},
    {"GetBoolean", c_get_boolean, B_INIT | B_STEP | B_TERM},
    {"GetString", c_get_string, B_INIT | B_STEP | B_TERM},
    {"SetReal", c_set_real, B_INST | B_INIT | B_STEP},
    {"SetInteger", c_set_integer, B_INST | B_INIT}, /* mode is a fixed parameter */
    {"SetBoolean", c_set_boolean, B_INST | B_INIT | B_STEP},
    {"SetString", c_set_string, B_INST | B_INIT | B_STEP},
    {"GetFMUstate", c_get_fmu_state, B_INST | B_INIT | B_STEP | B_TERM},
    {"GetDirectionalDerivative", c_dir_der, B_INIT | B_STEP | B_TERM},
    {"SetRealInputDerivatives", c_set_in_der, B_INST | B_INIT | B_STEP},
    {"GetRealOutputDerivatives", c_get_out_der, B_STEP | B_TERM},
    {"DoStep", c_do_step, B_STEP},
    {"CancelStep", c_cancel_step, 0},
    {"GetStatus", c_get_status, B_STEP | B_TERM},
    {"GetRealStatus", c_get_real_status, B_STEP | B_TERM},
    {"GetIntegerStatus", c_get_integer_status, B_STEP | B_TERM},
    {"GetBooleanStatus", c_get_boolean_status, B_STEP | B_TERM},
    {"GetStringStatus", c_get_string_status, B_STEP | B_TERM},
};
#define TABLE_N ((int)(sizeof table / sizeof table[0]))

static void t_illegal_calls(void) {
    /* Every (state, function) pair the table forbids: fmi2Error and a log line
     * naming the function. A fresh instance per call. */
    int probed = 0;
    for (int st = 0; st < ST_COUNT; st++) {
        for (int f = 0; f < TABLE_N; f++) {
            if (table[f].allowed & (1 << st)) continue;
            if (!mode_param() && table[f].call == c_set_integer) continue;
            fmi2Component c = drive_to(st, "illegal");
            if (!c) { CHECK(0, "drive to %s", state_names[st]); continue; }
            int mark = log_count;
            fmi2Status r = table[f].call(c);
            probed++;
            CHECK(r == fmi2Error, "fmi2%s in state %s returned %s, expected fmi2Error", table[f].fn,
                  state_names[st], st_name(r));
            CHECK(log_find(mark, fmi2Error, table[f].fn) >= 0,
                  "fmi2%s in state %s: no error log message naming the function", table[f].fn,
                  state_names[st]);
            if (r != fmi2Error || log_find(mark, fmi2Error, table[f].fn) < 0) log_dump(mark);
            api.FreeInstance(c);
        }
    }
    fprintf(stderr, "    probed %d illegal (state, function) pairs\n", probed);
}

static void t_legal_calls(void) {
    /* The calls the table allows in each state are not refused (for the
     * functions the FMU declares as supported). */
    static const Call unsupported[] = {c_dir_der, c_set_in_der, c_get_out_der, c_cancel_step};
    for (int st = 0; st < ST_COUNT; st++) {
        for (int f = 0; f < TABLE_N; f++) {
            int skip = 0;
            for (size_t u = 0; u < sizeof unsupported / sizeof unsupported[0]; u++)
                if (table[f].call == unsupported[u]) skip = 1;
            /* status kinds other than LastSuccessfulTime/Terminated may be Discard */
            if (table[f].call == c_get_status || table[f].call == c_get_integer_status ||
                table[f].call == c_get_string_status)
                skip = 1;
            if (skip || !(table[f].allowed & (1 << st))) continue;
            fmi2Component c = drive_to(st, "legal");
            if (!c) { CHECK(0, "drive to %s", state_names[st]); continue; }
            int mark = log_count;
            fmi2Status r = table[f].call(c);
            CHECK(r == fmi2OK, "fmi2%s in state %s returned %s, expected fmi2OK", table[f].fn, state_names[st],
                  st_name(r));
            if (r != fmi2OK) log_dump(mark);
            api.FreeInstance(c);
        }
    }
}

static void t_variable_rules(void) {
    /* Setting what may not be set is refused and changes nothing. */
    for (int st = ST_INSTANTIATED; st <= ST_STEP_COMPLETE; st++) {
        fmi2Component c = drive_to(st, "rules");
        if (!c) { CHECK(0, "drive"); continue; }
        int mark = log_count;
        double v = 0.123;
        fmi2Status r = api.SetReal(c, &out_vr[0], 1, &v);
        CHECK(r == fmi2Error, "SetReal of output %s in %s returned %s", PROFILE_REAL_OUT[0].name,
              state_names[st], st_name(r));
        CHECK(log_find(mark, fmi2Error, PROFILE_REAL_OUT[0].name) >= 0, "log names output %s",
              PROFILE_REAL_OUT[0].name);
        api.FreeInstance(c);

        c = drive_to(st, "rules");
        fmi2ValueReference bogus = 0x7FFFFFF0u;
        r = api.SetReal(c, &bogus, 1, &v);
        CHECK(r == fmi2Error, "SetReal of unknown value reference in %s returned %s", state_names[st], st_name(r));
        api.FreeInstance(c);
        c = drive_to(st, "rules");
        if (st != ST_INSTANTIATED) {
            r = api.GetReal(c, &bogus, 1, &v);
            CHECK(r == fmi2Error, "GetReal of unknown value reference in %s returned %s", state_names[st],
                  st_name(r));
        }
        api.FreeInstance(c);

        if (PROFILE_N_INT_OUT) {
            c = drive_to(st, "rules");
            fmi2Integer iv = 3;
            r = api.SetInteger(c, &iout_vr[0], 1, &iv);
            CHECK(r == fmi2Error, "SetInteger of output %s in %s returned %s", PROFILE_INT_OUT[0].name,
                  state_names[st], st_name(r));
            api.FreeInstance(c);
        }
    }
    /* fixed parameters after initialization */
    for (int i = 0; i < PROFILE_N_INT_FIXED; i++) {
        fmi2Component c = drive_to(ST_STEP_COMPLETE, "fixed");
        if (!c) { CHECK(0, "drive"); continue; }
        fmi2Integer before = -12345, after = -12345, v = PROFILE_INT_FIXED[i].start == 0 ? 2 : 0;
        api.GetInteger(c, &PROFILE_INT_FIXED[i].vr, 1, &before);
        int mark = log_count;
        fmi2Status r = api.SetInteger(c, &PROFILE_INT_FIXED[i].vr, 1, &v);
        CHECK(r == fmi2Error, "SetInteger of fixed parameter %s after init returned %s", PROFILE_INT_FIXED[i].name,
              st_name(r));
        CHECK(log_find(mark, fmi2Error, PROFILE_INT_FIXED[i].name) >= 0, "log names %s",
              PROFILE_INT_FIXED[i].name);
        api.GetInteger(c, &PROFILE_INT_FIXED[i].vr, 1, &after);
        CHECK(before == after, "%s changed from %d to %d", PROFILE_INT_FIXED[i].name, before, after);
        api.FreeInstance(c);
    }
    for (int i = 0; i < PROFILE_N_REAL_FIXED; i++) {
        fmi2Component c = drive_to(ST_STEP_COMPLETE, "fixed");
        if (!c) { CHECK(0, "drive"); continue; }
        double before = NAN, after = NAN, v = PROFILE_REAL_FIXED[i].start + 1.0;
        api.GetReal(c, &PROFILE_REAL_FIXED[i].vr, 1, &before);
        int mark = log_count;
        fmi2Status r = api.SetReal(c, &PROFILE_REAL_FIXED[i].vr, 1, &v);
        CHECK(r == fmi2Error, "SetReal of fixed parameter %s after init returned %s", PROFILE_REAL_FIXED[i].name,
              st_name(r));
        CHECK(log_find(mark, fmi2Error, PROFILE_REAL_FIXED[i].name) >= 0, "log names %s",
              PROFILE_REAL_FIXED[i].name);
        api.GetReal(c, &PROFILE_REAL_FIXED[i].vr, 1, &after);
        CHECK(memcmp(&before, &after, sizeof before) == 0, "%s changed", PROFILE_REAL_FIXED[i].name);
        api.FreeInstance(c);
    }
}

/* ---- NULL arguments ---- */

static void t_null_instance(void) {
    /* every function taking a component, called with NULL: an error, no crash */
    fmi2Status r;
    double v = 0;
    fmi2Integer iv = 0;
    fmi2FMUstate s = NULL;
    size_t sz = 0;
    fmi2Byte byte = 0;
    fmi2Status sv;
    fmi2Boolean bv;
    fmi2String strv;
    fmi2Integer order = 1;
#define NULLC(call)                                                                           \
    r = (call);                                                                               \
    CHECK(r == fmi2Error || r == fmi2Fatal, "%s with NULL component returned %s", #call, st_name(r));
    NULLC(api.SetDebugLogging(NULL, fmi2True, 0, NULL));
    NULLC(api.SetupExperiment(NULL, fmi2False, 0, 0, fmi2False, 0));
    NULLC(api.EnterInitializationMode(NULL));
    NULLC(api.ExitInitializationMode(NULL));
    NULLC(api.Terminate(NULL));
    NULLC(api.Reset(NULL));
    NULLC(api.GetReal(NULL, &out_vr[0], 1, &v));
    NULLC(api.GetInteger(NULL, &out_vr[0], 1, &iv));
    NULLC(api.GetBoolean(NULL, &out_vr[0], 1, &bv));
    NULLC(api.GetString(NULL, &out_vr[0], 1, &strv));
    NULLC(api.SetReal(NULL, &in_vr[0], 1, &v));
    NULLC(api.SetInteger(NULL, &in_vr[0], 1, &iv));
    NULLC(api.SetBoolean(NULL, &in_vr[0], 1, &bv));
    NULLC(api.SetString(NULL, &in_vr[0], 1, dummy_str));
    NULLC(api.GetFMUstate(NULL, &s));
    NULLC(api.SetFMUstate(NULL, &byte));
    NULLC(api.FreeFMUstate(NULL, &s));
    NULLC(api.SerializedFMUstateSize(NULL, &byte, &sz));
    NULLC(api.SerializeFMUstate(NULL, &byte, &byte, 1));
    NULLC(api.DeSerializeFMUstate(NULL, &byte, 1, &s));
    NULLC(api.GetDirectionalDerivative(NULL, &out_vr[0], 1, &in_vr[0], 1, &v, &v));
    NULLC(api.SetRealInputDerivatives(NULL, &in_vr[0], 1, &order, &v));
    NULLC(api.GetRealOutputDerivatives(NULL, &out_vr[0], 1, &order, &v));
    NULLC(api.DoStep(NULL, 0.0, H, fmi2True));
    NULLC(api.CancelStep(NULL));
    NULLC(api.GetStatus(NULL, fmi2DoStepStatus, &sv));
    NULLC(api.GetRealStatus(NULL, fmi2LastSuccessfulTime, &v));
    NULLC(api.GetIntegerStatus(NULL, fmi2LastSuccessfulTime, &iv));
    NULLC(api.GetBooleanStatus(NULL, fmi2Terminated, &bv));
    NULLC(api.GetStringStatus(NULL, fmi2PendingStatus, &strv));
#undef NULLC
    api.FreeInstance(NULL); /* must be a no-op */
    CHECK(s == NULL, "GetFMUstate(NULL, &s) wrote a state");
}

static void t_null_arguments(void) {
    /* NULL for each pointer argument of a live instance: fmi2Error, logged. */
    fmi2FMUstate st = NULL;
    double v[4] = {0};
    fmi2Integer iv[4] = {0};
    fmi2Boolean bv[4] = {0};
    fmi2String sv[4] = {0};
    size_t sz = 0;
    fmi2Byte buf[16] = {0};
    fmi2Status r;
    int mark;
    fmi2Component c;
#define NULLARG(label, call)                                                                   \
    c = drive_to(ST_STEP_COMPLETE, "nullarg");                                                 \
    if (c) {                                                                                   \
        mark = log_count;                                                                      \
        r = (call);                                                                            \
        CHECK(r == fmi2Error, "%s returned %s, expected fmi2Error", label, st_name(r));        \
        CHECK(log_find(mark, fmi2Error, "") >= 0, "%s: no error logged", label);               \
        api.FreeInstance(c);                                                                   \
    } else                                                                                     \
        CHECK(0, "drive");
    NULLARG("GetReal(vr=NULL)", api.GetReal(c, NULL, 1, v));
    NULLARG("GetReal(value=NULL)", api.GetReal(c, &out_vr[0], 1, NULL));
    NULLARG("GetInteger(vr=NULL)", api.GetInteger(c, NULL, 1, iv));
    NULLARG("GetInteger(value=NULL)", api.GetInteger(c, &iout_vr[0], 1, NULL));
    NULLARG("GetBoolean(vr=NULL)", api.GetBoolean(c, NULL, 1, bv));
    NULLARG("GetBoolean(value=NULL)", api.GetBoolean(c, &out_vr[0], 1, NULL));
    NULLARG("GetString(vr=NULL)", api.GetString(c, NULL, 1, sv));
    NULLARG("GetString(value=NULL)", api.GetString(c, &out_vr[0], 1, NULL));
    NULLARG("SetReal(vr=NULL)", api.SetReal(c, NULL, 1, v));
    NULLARG("SetReal(value=NULL)", api.SetReal(c, &in_vr[0], 1, NULL));
    NULLARG("SetInteger(vr=NULL)", api.SetInteger(c, NULL, 1, iv));
    NULLARG("SetInteger(value=NULL)", api.SetInteger(c, &in_vr[0], 1, NULL));
    NULLARG("SetBoolean(vr=NULL)", api.SetBoolean(c, NULL, 1, bv));
    NULLARG("SetBoolean(value=NULL)", api.SetBoolean(c, &in_vr[0], 1, NULL));
    NULLARG("SetString(vr=NULL)", api.SetString(c, NULL, 1, dummy_str));
    NULLARG("SetString(value=NULL)", api.SetString(c, &in_vr[0], 1, NULL));
    NULLARG("SetDebugLogging(categories=NULL, n=1)", api.SetDebugLogging(c, fmi2True, 1, NULL));
    NULLARG("GetFMUstate(FMUstate=NULL)", api.GetFMUstate(c, NULL));
    NULLARG("SetFMUstate(FMUstate=NULL)", api.SetFMUstate(c, NULL));
    NULLARG("SerializedFMUstateSize(FMUstate=NULL)", api.SerializedFMUstateSize(c, NULL, &sz));
    NULLARG("SerializeFMUstate(FMUstate=NULL)", api.SerializeFMUstate(c, NULL, buf, sizeof buf));
    NULLARG("DeSerializeFMUstate(serializedState=NULL)", api.DeSerializeFMUstate(c, NULL, 16, &st));
    NULLARG("DeSerializeFMUstate(FMUstate=NULL)", api.DeSerializeFMUstate(c, buf, sizeof buf, NULL));
    NULLARG("GetRealStatus(value=NULL)", api.GetRealStatus(c, fmi2LastSuccessfulTime, NULL));
    NULLARG("GetBooleanStatus(value=NULL)", api.GetBooleanStatus(c, fmi2Terminated, NULL));
#undef NULLARG
    /* the ones that need a valid state first */
    c = drive_to(ST_STEP_COMPLETE, "nullarg");
    if (c) {
        fmi2FMUstate s = NULL;
        CHECK(api.GetFMUstate(c, &s) == fmi2OK && s, "GetFMUstate");
        fmi2Component c2 = drive_to(ST_STEP_COMPLETE, "nullarg2");
        fmi2Component c3 = drive_to(ST_STEP_COMPLETE, "nullarg3");
        mark = log_count;
        r = api.SerializedFMUstateSize(c2, s, NULL);
        CHECK(r == fmi2Error, "SerializedFMUstateSize(size=NULL) returned %s", st_name(r));
        size_t need = 0;
        CHECK(api.SerializedFMUstateSize(c, s, &need) == fmi2OK && need > 0, "SerializedFMUstateSize");
        r = api.SerializeFMUstate(c3, s, NULL, need); /* the right size: only the NULL is wrong */
        CHECK(r == fmi2Error, "SerializeFMUstate(serializedState=NULL) returned %s", st_name(r));
        api.FreeInstance(c2);
        api.FreeInstance(c3);
        /* FreeFMUstate with a NULL state is ignored (FMI 2.0: "the call is ignored") */
        fmi2FMUstate none = NULL;
        r = api.FreeFMUstate(c, &none);
        CHECK(r == fmi2OK, "FreeFMUstate(&NULL) returned %s", st_name(r));
        CHECK(api.FreeFMUstate(c, &s) == fmi2OK && s == NULL, "FreeFMUstate");
        api.FreeInstance(c);
    }
    /* fmi2Instantiate: NULL instance name, GUID or callbacks -> NULL */
    fmi2CallbackFunctions *cb = &cb_slots[cb_used++];
    *cb = make_callbacks(NULL);
    mark = log_count;
    c = api.Instantiate(NULL, fmi2CoSimulation, PROFILE_GUID, fmu_uri, cb, fmi2False, fmi2False);
    CHECK(c == NULL, "Instantiate(instanceName=NULL) returned an instance");
    if (c) api.FreeInstance(c);
    c = api.Instantiate("nullguid", fmi2CoSimulation, NULL, fmu_uri, cb, fmi2False, fmi2False);
    CHECK(c == NULL, "Instantiate(fmuGUID=NULL) returned an instance");
    if (c) api.FreeInstance(c);
    c = api.Instantiate("nullcb", fmi2CoSimulation, PROFILE_GUID, fmu_uri, NULL, fmi2False, fmi2False);
    CHECK(c == NULL, "Instantiate(functions=NULL) returned an instance");
    if (c) api.FreeInstance(c);
    /* a NULL logger must not crash the FMU (it simply cannot log) */
    fmi2CallbackFunctions *cb2 = &cb_slots[cb_used++];
    *cb2 = make_callbacks(NULL);
    cb2->logger = NULL;
    c = api.Instantiate("nolog", fmi2CoSimulation, PROFILE_GUID, fmu_uri, cb2, fmi2False, fmi2True);
    if (c) {
        fmi2Status s1 = api.DoStep(c, 0.0, H, fmi2True); /* illegal: would log */
        CHECK(s1 == fmi2Error, "illegal DoStep without logger returned %s", st_name(s1));
        api.FreeInstance(c);
    }
}

static void t_wrong_guid_and_type(void) {
    char guid[256];
    snprintf(guid, sizeof guid, "%s", PROFILE_GUID);
    size_t n = strlen(guid);
    guid[n > 2 ? n - 2 : 0] = guid[n > 2 ? n - 2 : 0] == '0' ? '1' : '0';
    int mark = log_count;
    fmi2Component c = instantiate_full("wrong guid", NULL, guid, fmu_uri, fmi2CoSimulation);
    CHECK(c == NULL, "Instantiate with GUID %s (expected %s) returned an instance", guid, PROFILE_GUID);
    if (c) api.FreeInstance(c);
    CHECK(log_find(mark, fmi2Error, "GUID") >= 0, "no error log message mentioning the GUID");
    if (cur_failed) log_dump(mark);
    c = instantiate_full("empty guid", NULL, "", fmu_uri, fmi2CoSimulation);
    CHECK(c == NULL, "Instantiate with an empty GUID returned an instance");
    if (c) api.FreeInstance(c);
    mark = log_count;
    c = instantiate_full("model exchange", NULL, PROFILE_GUID, fmu_uri, fmi2ModelExchange);
    CHECK(c == NULL, "Instantiate as Model Exchange returned an instance");
    if (c) api.FreeInstance(c);
    CHECK(log_find(mark, fmi2Error, "") >= 0, "no error logged for fmuType = fmi2ModelExchange");
}

/* percent-encodes an absolute path into a file URI body (RFC 3986 unreserved + '/') */
static void uri_encode(const char *path, char *out, size_t cap) {
    static const char hex[] = "0123456789ABCDEF";
    size_t o = 0;
    for (const unsigned char *p = (const unsigned char *)path; *p && o + 4 < cap; p++) {
        if (isalnum(*p) || *p == '-' || *p == '.' || *p == '_' || *p == '~' || *p == '/') {
            out[o++] = (char)*p;
        } else {
            out[o++] = '%';
            out[o++] = hex[*p >> 4];
            out[o++] = hex[*p & 15];
        }
    }
    out[o] = 0;
}

static void t_resource_locations(void) {
    /* The odd copy lives under a path with a space and a '%'; every URI form
     * importers send must instantiate, and the results equal the plain copy's. */
    char enc[4096], uri[8300];
    char res[4096];
    snprintf(res, sizeof res, "%s/resources", odd_dir);
    uri_encode(res, enc, sizeof enc);
    CHECK(strchr(odd_dir, ' ') && strchr(odd_dir, '%'), "odd dir '%s' has a space and a '%%'", odd_dir);
    FmiApi plain = api;
    FmiApi odd;
    CHECK(fmi_api_load(&odd, odd_dir, PROFILE_MODEL_IDENTIFIER) == 0, "load the library from %s", odd_dir);
    if (!odd.Instantiate) return;

    int mode = mode_param() ? 1 : 0;
    fmi2Component ref = new_initialized("plain", NULL, mode);
    CHECK(ref != NULL, "plain instance");
    if (!ref) return;
    CHECK(run_trace(ref, 0, 50, 0, trace_a) == 0, "plain run");
    api.FreeInstance(ref);

    const char *forms[] = {"file:///%s", "file:/%s", "file:////%s", "file://localhost/%s", NULL};
    for (int f = 0; f <= 4; f++) {
        char label[64];
        const char *u = NULL;
        if (forms[f]) {
            /* enc starts with '/', so skip it for the printf forms */
            snprintf(uri, sizeof uri, forms[f], enc + 1);
            u = uri;
            snprintf(label, sizeof label, "%s", forms[f]);
        } else {
            snprintf(label, sizeof label, "NULL");
        }
        api = odd;
        int mark = log_count;
        fmi2Component c = instantiate_full("odd", NULL, PROFILE_GUID, u, fmi2CoSimulation);
        CHECK(c != NULL, "Instantiate with resource location %s (%s) failed", label, u ? u : "NULL");
        if (c) {
            fmi2Status s = initialize(c, mode);
            CHECK(s == fmi2OK, "initialize with resource location %s returned %s", label, st_name(s));
            if (s == fmi2OK) {
                CHECK(run_trace(c, 0, 50, 0, trace_b) == 0, "odd run");
                CHECK(traces_equal(trace_a, trace_b, 50, label), "outputs from the odd path equal the plain ones");
            }
            api.FreeInstance(c);
        }
        if (cur_failed) log_dump(mark);
        api = plain;
    }
    /* the odd copy's library stays loaded: unloading a library during a
     * sanitizer run only loses its symbols for reports */
}

static void t_non_finite_inputs(void) {
    const ProfileVar *target = nan_target();
    const double bad[] = {NAN, INFINITY, -INFINITY};
    const char *bad_names[] = {"NaN", "+inf", "-inf"};
    int mode = mode_param() ? 1 : 0;
    for (int b = 0; b < 3; b++) {
        for (int whole = 0; whole < 2; whole++) {
            fmi2Component c = new_initialized("nonfinite", NULL, mode);
            CHECK(c != NULL, "instantiate");
            if (!c) continue;
            Outputs before, after;
            CHECK(run_trace(c, 0, 50, 0, trace_a) == 0, "50 valid steps");
            CHECK(get_outputs(c, &before) == fmi2OK, "get");
            int mark = log_count;
            fmi2Status s_set, s_step = fmi2OK;
            if (whole) {
                /* all inputs in one call, only the target poisoned */
                double u[MAX_IN];
                inputs_at(50, 0, u);
                for (int i = 0; i < PROFILE_N_REAL_IN; i++)
                    if (in_vr[i] == target->vr) u[i] = bad[b];
                s_set = api.SetReal(c, in_vr, PROFILE_N_REAL_IN, u);
            } else {
                s_set = api.SetReal(c, &target->vr, 1, &bad[b]);
            }
            if (s_set == fmi2OK) {
                s_step = api.DoStep(c, 50 * H, H, fmi2True);
                CHECK(s_step == fmi2Error || s_step == fmi2Discard,
                      "%s in %s accepted by SetReal, then DoStep returned %s", bad_names[b], target->name,
                      st_name(s_step));
            } else {
                CHECK(s_set == fmi2Error || s_set == fmi2Discard, "SetReal(%s = %s) returned %s", target->name,
                      bad_names[b], st_name(s_set));
            }
            CHECK(log_find(mark, fmi2Warning, target->name) >= 0,
                  "no log message naming %s after %s (SetReal %s, DoStep %s)", target->name, bad_names[b],
                  st_name(s_set), st_name(s_step));
            fmi2Status g = api.GetReal(c, out_vr, PROFILE_N_REAL_OUT, after.r);
            CHECK(g == fmi2OK, "GetReal after the refusal returned %s", st_name(g));
            CHECK(memcmp(before.r, after.r, sizeof(double) * PROFILE_N_REAL_OUT) == 0,
                  "outputs changed after refusing %s in %s%s", bad_names[b], target->name,
                  whole ? " (all inputs in one call)" : "");
            if (memcmp(before.r, after.r, sizeof(double) * PROFILE_N_REAL_OUT) != 0) print_output_diff(&before, &after);
            for (int i = 0; i < PROFILE_N_REAL_OUT; i++)
                CHECK(isfinite(after.r[i]), "output %s is not finite", PROFILE_REAL_OUT[i].name);
            if (cur_failed) log_dump(mark);
            api.FreeInstance(c);
        }
    }
}

static void t_lifecycle(void) {
    int mode = mode_param() ? 1 : 0;
    /* FreeInstance without Terminate, in every reachable state (leaks show up
     * in the sanitizer / valgrind run) */
    for (int st = 0; st < ST_COUNT; st++) {
        fmi2Component c = drive_to(st, "free");
        CHECK(c != NULL, "drive to %s", state_names[st]);
        if (c) api.FreeInstance(c);
    }
    /* Terminate keeps the values readable */
    fmi2Component c = new_initialized("term", NULL, mode);
    CHECK(c != NULL, "instantiate");
    if (!c) return;
    Outputs before, after;
    CHECK(run_trace(c, 0, 20, 0, trace_a) == 0, "run");
    get_outputs(c, &before);
    CHECK(api.Terminate(c) == fmi2OK, "Terminate");
    CHECK(get_outputs(c, &after) == fmi2OK && outputs_equal(&before, &after, 1), "Get after Terminate");
    fmi2Boolean term = fmi2False;
    fmi2Status s = api.GetBooleanStatus(c, fmi2Terminated, &term);
    CHECK(s == fmi2OK, "GetBooleanStatus(fmi2Terminated) after Terminate returned %s", st_name(s));
    /* Reset returns to instantiated: a second run equals a fresh instance's */
    CHECK(api.Reset(c) == fmi2OK, "Reset");
    CHECK(initialize(c, mode) == fmi2OK, "initialize after Reset");
    CHECK(run_trace(c, 0, 100, 0, trace_b) == 0, "run after Reset");
    api.FreeInstance(c);
    c = new_initialized("fresh", NULL, mode);
    CHECK(c != NULL, "fresh");
    if (!c) return;
    CHECK(run_trace(c, 0, 100, 0, trace_c) == 0, "fresh run");
    CHECK(traces_equal(trace_b, trace_c, 100, "after Reset vs fresh"), "Reset restores the start");
    api.FreeInstance(c);
}

static void t_status_and_step_sizes(void) {
    int mode = mode_param() ? 1 : 0;
    fmi2Component c = new_initialized("status", NULL, mode);
    CHECK(c != NULL, "instantiate");
    if (!c) return;
    const double hs[] = {0.001, 0.005, 0.0002, 0.01, 0.001, 0.0035};
    double t = 0.0, u[MAX_IN];
    for (size_t i = 0; i < sizeof hs / sizeof hs[0]; i++) {
        inputs_at((int)i, 0, u);
        api.SetReal(c, in_vr, PROFILE_N_REAL_IN, u);
        fmi2Status s = api.DoStep(c, t, hs[i], fmi2True);
        CHECK(s == fmi2OK, "DoStep(t=%g, h=%g) returned %s", t, hs[i], st_name(s));
        t += hs[i];
    }
    double last = -1.0;
    fmi2Status s = api.GetRealStatus(c, fmi2LastSuccessfulTime, &last);
    CHECK(s == fmi2OK && fabs(last - t) < 1e-9, "GetRealStatus(fmi2LastSuccessfulTime) = %.17g (%s), expected %.17g",
          last, st_name(s), t);
    fmi2Boolean term = fmi2True;
    s = api.GetBooleanStatus(c, fmi2Terminated, &term);
    CHECK(s == fmi2OK && term == fmi2False, "GetBooleanStatus(fmi2Terminated) = %d (%s)", term, st_name(s));
    Outputs o;
    CHECK(get_outputs(c, &o) == fmi2OK, "get");
    for (int i = 0; i < PROFILE_N_REAL_OUT; i++) CHECK(isfinite(o.r[i]), "%s finite", PROFILE_REAL_OUT[i].name);
    /* a step size of zero or below is refused */
    fmi2Component d = new_initialized("h0", NULL, mode);
    if (d) {
        s = api.DoStep(d, 0.0, 0.0, fmi2True);
        CHECK(s == fmi2Error, "DoStep(h = 0) returned %s", st_name(s));
        api.FreeInstance(d);
    }
    d = new_initialized("hneg", NULL, mode);
    if (d) {
        s = api.DoStep(d, 0.0, -H, fmi2True);
        CHECK(s == fmi2Error, "DoStep(h < 0) returned %s", st_name(s));
        api.FreeInstance(d);
    }
    api.FreeInstance(c);
}

/* ---- behaviour of the controller FMU beyond the generic checks (skipped for other FMUs) ---- */

static int real_in_index(const char *name) {
    for (int i = 0; i < PROFILE_N_REAL_IN; i++)
        if (strcmp(PROFILE_REAL_IN[i].name, name) == 0) return i;
    return -1;
}

static int int_out_index(const char *name) {
    for (int i = 0; i < PROFILE_N_INT_OUT; i++)
        if (strcmp(PROFILE_INT_OUT[i].name, name) == 0) return i;
    return -1;
}

static void t_too_long_step_refused(void) {
    /* The controller takes at most a fixed number of internal steps per fmi2DoStep: a step of
     * 1e4 s is refused at once with fmi2Error, logged naming h, and changes nothing. */
    if (!find_var(PROFILE_REAL_FIXED, PROFILE_N_REAL_FIXED, "internal_step")) {
        fprintf(stderr, "    skipped: no internal_step parameter\n");
        return;
    }
    int mode = mode_param() ? 1 : 0;
    fmi2Component a = new_initialized("too long", NULL, mode);
    fmi2Component b = new_initialized("never refused", NULL, mode);
    CHECK(a && b, "instantiate");
    if (!a || !b) goto out;
    CHECK(run_trace(a, 0, 50, 0, trace_a) == 0 && run_trace(b, 0, 50, 0, trace_b) == 0, "50 steps");
    Outputs before, after;
    get_outputs(a, &before);
    int mark = log_count;
    fmi2Status s = api.DoStep(a, 50 * H, 1e4, fmi2True);
    CHECK(s == fmi2Error, "DoStep(h = 1e4) returned %s", st_name(s));
    CHECK(log_find(mark, fmi2Error, "step size `h` = 10000 s needs 10000000 internal steps") >= 0,
          "no error naming h");
    CHECK(get_outputs(a, &after) == fmi2OK && outputs_equal(&before, &after, 1), "outputs unchanged");
    double last = -1;
    CHECK(api.GetRealStatus(a, fmi2LastSuccessfulTime, &last) == fmi2OK && fabs(last - 50 * H) < 1e-12,
          "last successful time %.17g", last);
    CHECK(run_trace(a, 50, 100, 0, trace_c) == 0 && run_trace(b, 50, 100, 0, trace_d) == 0, "50 more");
    CHECK(traces_equal(trace_c, trace_d, 50, "after the refusal vs never refused"), "state unchanged");
    if (cur_failed) log_dump(mark);
out:
    if (a) api.FreeInstance(a);
    if (b) api.FreeInstance(b);
}

static void t_out_of_reach_warning(void) {
    /* An external EE reference out of the arm's reach: status value 32 while it lasts, one
     * warning (and DoStep = fmi2Warning) when it starts, one event line when it ends. */
    const ProfileVar *src = find_var(PROFILE_INT_FIXED, PROFILE_N_INT_FIXED, "trajectory_source");
    int ix = real_in_index("ee_x_ref"), is = int_out_index("controller_status");
    if (!src || ix < 0 || is < 0) {
        fprintf(stderr, "    skipped: no trajectory_source, ee_x_ref or controller_status\n");
        return;
    }
    fmi2Component c = instantiate("reach", NULL);
    CHECK(c != NULL, "instantiate");
    if (!c) return;
    fmi2Integer one = 1;
    CHECK(api.SetInteger(c, &src->vr, 1, &one) == fmi2OK, "trajectory_source = 1");
    CHECK(initialize(c, 1) == fmi2OK, "initialize");
    int mark = log_count, warned_at = -1, n_warned = 0, bits_ok = 1;
    for (int k = 0; k < 300 && !cur_failed; k++) {
        int far = k >= 100 && k < 150;
        double u[MAX_IN];
        inputs_at(k, 0, u);
        u[ix] = far ? 1.0 : 0.0;
        CHECK(api.SetReal(c, in_vr, PROFILE_N_REAL_IN, u) == fmi2OK, "SetReal");
        fmi2Status s = api.DoStep(c, k * H, H, fmi2True);
        CHECK(s == fmi2OK || s == fmi2Warning, "step %d returned %s", k, st_name(s));
        if (s == fmi2Warning) {
            n_warned++;
            warned_at = k;
        }
        Outputs o;
        get_outputs(c, &o);
        if (((o.i[is] & 32) != 0) != far) bits_ok = 0;
    }
    CHECK(n_warned == 1 && warned_at == 100, "fmi2Warning %d times, last at step %d", n_warned, warned_at);
    CHECK(bits_ok, "controller_status value 32 set exactly while out of reach");
    int warnings = 0;
    for (int i = log_first(mark); i < log_count; i++)
        if (LOG_AT(i)->status == fmi2Warning) warnings++;
    CHECK(warnings == 1, "%d warning lines", warnings);
    CHECK(log_find(mark, fmi2Warning, "ee_x_ref = 1, ee_z_ref = ") >= 0, "the warning names the reference");
    CHECK(log_find(mark, fmi2Warning, "the arm reaches 0.68 m from joint 1") >= 0, "the warning gives the reach");
    CHECK(log_find(mark, fmi2OK, "within the arm's reach again") >= 0, "no event line on recovery");
    if (cur_failed) log_dump(mark);
    api.FreeInstance(c);
}

static void t_serialized_state_carries_parameters(void) {
    /* A blob of an instance with a non-default Integer parameter, restored into a fresh instance
     * with the defaults: the parameter comes back, and the runs continue identically. */
    const ProfileVar *src = find_var(PROFILE_INT_FIXED, PROFILE_N_INT_FIXED, "trajectory_source");
    if (!src) {
        fprintf(stderr, "    skipped: no trajectory_source\n");
        return;
    }
    fmi2Component a = instantiate("params A", NULL), b = NULL;
    fmi2Byte *blob = NULL;
    CHECK(a != NULL, "instantiate");
    if (!a) return;
    fmi2Integer one = 1, got = -1;
    CHECK(api.SetInteger(a, &src->vr, 1, &one) == fmi2OK && initialize(a, 1) == fmi2OK, "A with source 1");
    CHECK(run_trace(a, 0, 100, 0, trace_a) == 0, "A 100 steps");
    fmi2FMUstate s = NULL, sb = NULL;
    size_t size = 0;
    CHECK(api.GetFMUstate(a, &s) == fmi2OK && api.SerializedFMUstateSize(a, s, &size) == fmi2OK, "size");
    blob = malloc(size ? size : 1);
    CHECK(api.SerializeFMUstate(a, s, blob, size) == fmi2OK, "serialize");
    api.FreeFMUstate(a, &s);
    CHECK(run_trace(a, 100, 200, 0, trace_b) == 0, "A 100..200");
    b = new_initialized("params B", NULL, 1);
    CHECK(b != NULL, "B with the defaults");
    if (!b) goto out;
    CHECK(api.GetInteger(b, &src->vr, 1, &got) == fmi2OK && got == src->start, "B's default");
    CHECK(api.DeSerializeFMUstate(b, blob, size, &sb) == fmi2OK && sb && api.SetFMUstate(b, sb) == fmi2OK,
          "restore into B");
    if (sb) api.FreeFMUstate(b, &sb);
    CHECK(api.GetInteger(b, &src->vr, 1, &got) == fmi2OK && got == 1, "trajectory_source restored: %d", got);
    CHECK(run_trace(b, 100, 200, 0, trace_c) == 0, "B 100..200");
    CHECK(traces_equal(trace_b, trace_c, 100, "restored with its parameters"), "identical");
out:
    free(blob);
    api.FreeInstance(a);
    if (b) api.FreeInstance(b);
}

static void t_serialized_state_carries_real_parameters_and_noise(void) {
    /* The floater plant (skipped for other FMUs): a blob of an instance with non-default Real
     * parameters and IMU noise on, restored into a fresh instance with the defaults: the
     * parameters come back, and the runs (noise included) continue identically. */
    const ProfileVar *noise = find_var(PROFILE_REAL_FIXED, PROFILE_N_REAL_FIXED, "imu_pitch_noise_std");
    const ProfileVar *trim = find_var(PROFILE_REAL_FIXED, PROFILE_N_REAL_FIXED, "buoyancy_x");
    if (!noise || !trim) {
        fprintf(stderr, "    skipped: no imu_pitch_noise_std or buoyancy_x\n");
        return;
    }
    fmi2Component a = instantiate("noisy A", NULL), b = NULL;
    fmi2Byte *blob = NULL;
    CHECK(a != NULL, "instantiate");
    if (!a) return;
    const double values[] = {0.01, 0.0};
    const fmi2ValueReference vrs[] = {noise->vr, trim->vr};
    CHECK(api.SetReal(a, vrs, 2, values) == fmi2OK && initialize(a, 0) == fmi2OK, "A with noise");
    CHECK(run_trace(a, 0, 100, 0, trace_a) == 0, "A 100 steps");
    fmi2FMUstate s = NULL, sb = NULL;
    size_t size = 0;
    CHECK(api.GetFMUstate(a, &s) == fmi2OK && api.SerializedFMUstateSize(a, s, &size) == fmi2OK, "size");
    blob = malloc(size ? size : 1);
    CHECK(api.SerializeFMUstate(a, s, blob, size) == fmi2OK, "serialize");
    api.FreeFMUstate(a, &s);
    CHECK(run_trace(a, 100, 200, 0, trace_b) == 0, "A 100..200");
    b = new_initialized("noisy B", NULL, 0);
    CHECK(b != NULL, "B with the defaults");
    if (!b) goto out;
    CHECK(api.DeSerializeFMUstate(b, blob, size, &sb) == fmi2OK && sb && api.SetFMUstate(b, sb) == fmi2OK,
          "restore into B");
    if (sb) api.FreeFMUstate(b, &sb);
    double got[2] = {-1, -1};
    CHECK(api.GetReal(b, vrs, 2, got) == fmi2OK && got[0] == values[0] && got[1] == values[1],
          "parameters restored: %g %g", got[0], got[1]);
    CHECK(run_trace(b, 100, 200, 0, trace_c) == 0, "B 100..200");
    CHECK(traces_equal(trace_b, trace_c, 100, "restored with its parameters and noise"), "identical");
    /* the noise is on: the run differs from a noise-free one of the same trim */
    fmi2Component d = instantiate("quiet", NULL);
    if (d && api.SetReal(d, &trim->vr, 1, &values[1]) == fmi2OK && initialize(d, 0) == fmi2OK) {
        CHECK(run_trace(d, 0, 100, 0, trace_d) == 0, "quiet run");
        CHECK(!traces_equal(trace_a, trace_d, 100, "(expected to differ) noisy vs quiet"), "the noise shows");
    }
    if (d) api.FreeInstance(d);
out:
    free(blob);
    api.FreeInstance(a);
    if (b) api.FreeInstance(b);
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s FMU_DIR ODD_DIR\n", argv[0]);
        return 100;
    }
    fmu_dir = argv[1];
    odd_dir = argv[2];
    char enc[4096];
    char res[4096];
    snprintf(res, sizeof res, "%s/resources", fmu_dir);
    uri_encode(res, enc, sizeof enc);
    snprintf(fmu_uri, sizeof fmu_uri, "file://%s", enc);
    snprintf(res, sizeof res, "%s/resources", odd_dir);
    uri_encode(res, enc, sizeof enc);
    snprintf(odd_uri, sizeof odd_uri, "file://%s", enc);
    if (PROFILE_N_REAL_IN < 1 || PROFILE_N_REAL_OUT < 1 || PROFILE_N_REAL_IN > MAX_IN || PROFILE_N_REAL_OUT > MAX_OUT) {
        fprintf(stderr, "host_test needs 1..%d real inputs and 1..%d real outputs\n", MAX_IN, MAX_OUT);
        return 100;
    }
    init_vr_arrays();
    printf("# host_test: %s (%s), %d real inputs, %d real outputs\n", PROFILE_MODEL_IDENTIFIER, fmu_dir,
           PROFILE_N_REAL_IN, PROFILE_N_REAL_OUT);
    if (fmi_api_load(&api, fmu_dir, PROFILE_MODEL_IDENTIFIER) != 0) {
        printf("not ok - all 34 FMI 2.0 functions exported\n");
        return 1;
    }
    n_passed++;
    printf("ok - all 34 FMI 2.0 functions exported\n");
    run_test("version and types platform", t_version_and_platform);
    run_test("two instances step independently in one process", t_two_instances_independent);
    run_test("FMU state get/set round trip gives identical outputs", t_fmu_state_roundtrip);
    run_test("serialized state restored into a fresh instance; bad blobs refused", t_serialized_state_fresh_instance);
    run_test("every illegal call of the state-machine table is refused and logged", t_illegal_calls);
    run_test("legal calls of the state-machine table are accepted", t_legal_calls);
    run_test("outputs, unknown references and fixed parameters cannot be set", t_variable_rules);
    run_test("NULL component to every function", t_null_instance);
    run_test("NULL pointer arguments", t_null_arguments);
    run_test("wrong GUID and wrong fmuType refused", t_wrong_guid_and_type);
    run_test("resource locations with a space and '%' in every URI form", t_resource_locations);
    run_test("non-finite inputs refused, named, outputs kept", t_non_finite_inputs);
    run_test("Terminate keeps values, FreeInstance without Terminate, Reset", t_lifecycle);
    run_test("status queries and variable step sizes", t_status_and_step_sizes);
    run_test("a step needing too many internal steps is refused and changes nothing", t_too_long_step_refused);
    run_test("an EE reference out of reach: one warning, status value 32 while it lasts", t_out_of_reach_warning);
    run_test("a serialized state carries the Integer parameters", t_serialized_state_carries_parameters);
    run_test("a serialized state carries Real parameters and the IMU noise's state",
             t_serialized_state_carries_real_parameters_and_noise);
    printf("# host_test %s: %d passed, %d failed\n", PROFILE_MODEL_IDENTIFIER, n_passed, n_failed);
    /* the library is not dlclose'd: sanitizer reports keep its symbols */
    return n_failed > 99 ? 99 : n_failed;
}
