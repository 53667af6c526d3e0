/*
 * TrivialReference: a hand-written, stateless FMI 2.0 Co-Simulation FMU (y = u).
 *
 * Why it exists: it lets the importer test harness (tests/c, tests/python) be
 * developed and proven before the controller FMU exists, and it is the speed
 * baseline of tests/bench. It therefore implements the parts of the standard
 * the harness probes (state-machine masks, NULL checks, GUID check, resource
 * URI forms, non-finite input refusal, FMU state and its serialization) while
 * keeping the model itself trivial.
 *
 * Built at test time by tests/reference_fmu/build.sh against the standard
 * fmi2Functions.h shipped in fmpy's c-code folder (not committed here).
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define GUID "{5d3c1b7e-2f4a-4c1e-9a77-0b1e2c3d4e5f}"
#define VR_U 1u
#define VR_Y 2u
#define VR_POSITIVE 3u
#define VR_MODE 4u

enum {
    S_INSTANTIATED = 1 << 0,
    S_INIT_MODE = 1 << 1,
    S_STEP_COMPLETE = 1 << 2,
    S_STEP_FAILED = 1 << 3,
    S_TERMINATED = 1 << 4,
    S_ERROR = 1 << 5,
};

#define M_ANY_LIVE (S_INSTANTIATED | S_INIT_MODE | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define M_GET (S_INIT_MODE | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define M_SET (S_INSTANTIATED | S_INIT_MODE | S_STEP_COMPLETE)
#define M_STATUS (S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)

typedef struct {
    double time;
    double u;
    int mode;
} Data;

#define BLOB_MAGIC "TRIVREF1"
#define BLOB_SIZE (8 + sizeof(GUID) + sizeof(double) * 2 + sizeof(int32_t))

typedef struct {
    int state;
    int logging;
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    Data d;
} Inst;

static const char *state_name(int s) {
    switch (s) {
    case S_INSTANTIATED: return "instantiated";
    case S_INIT_MODE: return "initializationMode";
    case S_STEP_COMPLETE: return "stepComplete";
    case S_STEP_FAILED: return "stepFailed";
    case S_TERMINATED: return "terminated";
    case S_ERROR: return "error";
    default: return "?";
    }
}

static void logf_(Inst *x, fmi2Status st, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (!x || !x->logger) return;
    if (st == fmi2OK && !x->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    /* pre-formatted: pass as an argument so a '%' in it cannot be misread */
    x->logger(x->env, x->name, st, st == fmi2OK ? "logCalls" : "logStatusError", "%s", buf);
}

static const char *vr_name(fmi2ValueReference vr) {
    switch (vr) {
    case VR_U: return "u";
    case VR_Y: return "y";
    case VR_POSITIVE: return "positive";
    case VR_MODE: return "mode";
    default: return "(unknown)";
    }
}

static int allowed(Inst *x, int mask, const char *fn) {
    if (!x) return 0;
    if (!(x->state & mask)) {
        logf_(x, fmi2Error, "%s: illegal call in state %s", fn, state_name(x->state));
        return 0;
    }
    return 1;
}

#define ENTER(fn, mask) \
    Inst *x = (Inst *)c; \
    if (!allowed(x, (mask), fn)) return fmi2Error

#define NONNULL(fn, p) \
    if ((p) == NULL) { logf_(x, fmi2Error, "%s: argument %s is NULL", fn, #p); return fmi2Error; }

static fmi2Status fail(Inst *x, fmi2Status st) {
    if (st >= fmi2Error) x->state = S_ERROR;
    return st;
}

/* ---- instance life cycle ---- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Inst tmp;
    (void)visible;
    (void)fmuResourceLocation; /* no resources are needed: any form is accepted */
    if (!functions || !instanceName || !fmuGUID) return NULL;
    memset(&tmp, 0, sizeof tmp);
    tmp.logger = functions->logger;
    tmp.env = functions->componentEnvironment;
    tmp.name = (char *)instanceName;
    if (fmuType != fmi2CoSimulation) {
        logf_(&tmp, fmi2Error, "fmi2Instantiate: only Co-Simulation is supported");
        return NULL;
    }
    if (strcmp(fmuGUID, GUID) != 0) {
        logf_(&tmp, fmi2Error, "fmi2Instantiate: GUID mismatch: got %s, expected %s", fmuGUID, GUID);
        return NULL;
    }
    Inst *x = calloc(1, sizeof *x);
    if (!x) return NULL;
    *x = tmp;
    x->name = strdup(instanceName);
    x->logging = loggingOn;
    x->state = S_INSTANTIATED;
    return x;
}

void fmi2FreeInstance(fmi2Component c) {
    Inst *x = (Inst *)c;
    if (!x) return;
    free(x->name);
    free(x);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    ENTER("fmi2SetDebugLogging", M_ANY_LIVE);
    if (n > 0) NONNULL("fmi2SetDebugLogging", cats);
    x->logging = loggingOn;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) {
    ENTER("fmi2SetupExperiment", S_INSTANTIATED);
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    x->d.time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER("fmi2EnterInitializationMode", S_INSTANTIATED);
    x->state = S_INIT_MODE;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER("fmi2ExitInitializationMode", S_INIT_MODE);
    x->state = S_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER("fmi2Terminate", S_STEP_COMPLETE | S_STEP_FAILED);
    x->state = S_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER("fmi2Reset", M_ANY_LIVE);
    memset(&x->d, 0, sizeof x->d);
    x->state = S_INSTANTIATED;
    return fmi2OK;
}

/* ---- variables ---- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    ENTER("fmi2GetReal", M_GET);
    if (nvr == 0) return fmi2OK;
    NONNULL("fmi2GetReal", vr);
    NONNULL("fmi2GetReal", value);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_U || vr[i] == VR_Y) value[i] = x->d.u;
        else { logf_(x, fmi2Error, "fmi2GetReal: unknown value reference %u", vr[i]); return fail(x, fmi2Error); }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    ENTER("fmi2GetInteger", M_GET);
    if (nvr == 0) return fmi2OK;
    NONNULL("fmi2GetInteger", vr);
    NONNULL("fmi2GetInteger", value);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] == VR_POSITIVE) value[i] = x->d.u > 0.0;
        else if (vr[i] == VR_MODE) value[i] = x->d.mode;
        else { logf_(x, fmi2Error, "fmi2GetInteger: unknown value reference %u", vr[i]); return fail(x, fmi2Error); }
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    ENTER("fmi2GetBoolean", M_GET);
    if (nvr == 0) return fmi2OK;
    NONNULL("fmi2GetBoolean", vr);
    NONNULL("fmi2GetBoolean", value);
    logf_(x, fmi2Error, "fmi2GetBoolean: unknown value reference %u", vr[0]);
    return fail(x, fmi2Error);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    ENTER("fmi2GetString", M_GET);
    if (nvr == 0) return fmi2OK;
    NONNULL("fmi2GetString", vr);
    NONNULL("fmi2GetString", value);
    logf_(x, fmi2Error, "fmi2GetString: unknown value reference %u", vr[0]);
    return fail(x, fmi2Error);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    ENTER("fmi2SetReal", M_SET);
    if (nvr == 0) return fmi2OK;
    NONNULL("fmi2SetReal", vr);
    NONNULL("fmi2SetReal", value);
    /* validate everything first so a refused call changes nothing */
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != VR_U) {
            logf_(x, fmi2Error, "fmi2SetReal: %s (value reference %u) is not a settable Real", vr_name(vr[i]), vr[i]);
            return fail(x, fmi2Error);
        }
        if (!isfinite(value[i])) {
            logf_(x, fmi2Error, "fmi2SetReal: non-finite value %g for input u refused", value[i]);
            return fail(x, fmi2Error);
        }
    }
    for (size_t i = 0; i < nvr; i++) x->d.u = value[i];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    ENTER("fmi2SetInteger", M_SET);
    if (nvr == 0) return fmi2OK;
    NONNULL("fmi2SetInteger", vr);
    NONNULL("fmi2SetInteger", value);
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] != VR_MODE) {
            logf_(x, fmi2Error, "fmi2SetInteger: %s (value reference %u) is not a settable Integer", vr_name(vr[i]), vr[i]);
            return fail(x, fmi2Error);
        }
        if (!(x->state & (S_INSTANTIATED | S_INIT_MODE))) {
            logf_(x, fmi2Error, "fmi2SetInteger: fixed parameter mode cannot be set in state %s", state_name(x->state));
            return fail(x, fmi2Error);
        }
    }
    for (size_t i = 0; i < nvr; i++) x->d.mode = value[i];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    ENTER("fmi2SetBoolean", M_SET);
    if (nvr == 0) return fmi2OK;
    NONNULL("fmi2SetBoolean", vr);
    NONNULL("fmi2SetBoolean", value);
    logf_(x, fmi2Error, "fmi2SetBoolean: value reference %u is not settable", vr[0]);
    return fail(x, fmi2Error);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    ENTER("fmi2SetString", M_SET);
    if (nvr == 0) return fmi2OK;
    NONNULL("fmi2SetString", vr);
    NONNULL("fmi2SetString", value);
    logf_(x, fmi2Error, "fmi2SetString: value reference %u is not settable", vr[0]);
    return fail(x, fmi2Error);
}

/* ---- FMU state ---- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    ENTER("fmi2GetFMUstate", M_ANY_LIVE);
    NONNULL("fmi2GetFMUstate", s);
    Data *d = *s ? (Data *)*s : malloc(sizeof *d);
    if (!d) return fail(x, fmi2Error);
    *d = x->d;
    *s = d;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    ENTER("fmi2SetFMUstate", M_ANY_LIVE);
    NONNULL("fmi2SetFMUstate", s);
    x->d = *(Data *)s;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    ENTER("fmi2FreeFMUstate", M_ANY_LIVE);
    if (s == NULL || *s == NULL) return fmi2OK;
    free(*s);
    *s = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    ENTER("fmi2SerializedFMUstateSize", M_ANY_LIVE);
    NONNULL("fmi2SerializedFMUstateSize", s);
    NONNULL("fmi2SerializedFMUstateSize", size);
    *size = BLOB_SIZE;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte out[], size_t size) {
    ENTER("fmi2SerializeFMUstate", M_ANY_LIVE);
    NONNULL("fmi2SerializeFMUstate", s);
    NONNULL("fmi2SerializeFMUstate", out);
    if (size < BLOB_SIZE) {
        logf_(x, fmi2Error, "fmi2SerializeFMUstate: buffer of %zu bytes is too small", size);
        return fail(x, fmi2Error);
    }
    const Data *d = (const Data *)s;
    int32_t mode = d->mode;
    char *p = out;
    memcpy(p, BLOB_MAGIC, 8); p += 8;
    memcpy(p, GUID, sizeof(GUID)); p += sizeof(GUID);
    memcpy(p, &d->time, sizeof(double)); p += sizeof(double);
    memcpy(p, &d->u, sizeof(double)); p += sizeof(double);
    memcpy(p, &mode, sizeof mode);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size, fmi2FMUstate *s) {
    ENTER("fmi2DeSerializeFMUstate", M_ANY_LIVE);
    NONNULL("fmi2DeSerializeFMUstate", in);
    NONNULL("fmi2DeSerializeFMUstate", s);
    if (size != BLOB_SIZE || memcmp(in, BLOB_MAGIC, 8) != 0 || memcmp(in + 8, GUID, sizeof(GUID)) != 0) {
        logf_(x, fmi2Error, "fmi2DeSerializeFMUstate: not a state of this FMU (%zu bytes)", size);
        return fail(x, fmi2Error);
    }
    Data d;
    int32_t mode;
    const char *p = in + 8 + sizeof(GUID);
    memcpy(&d.time, p, sizeof(double)); p += sizeof(double);
    memcpy(&d.u, p, sizeof(double)); p += sizeof(double);
    memcpy(&mode, p, sizeof mode);
    d.mode = mode;
    Data *dst = *s ? (Data *)*s : malloc(sizeof *dst);
    if (!dst) return fail(x, fmi2Error);
    *dst = d;
    *s = dst;
    return fmi2OK;
}

/* ---- unsupported ---- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na,
                                        const fmi2ValueReference b[], size_t nb, const fmi2Real dk[],
                                        fmi2Real du[]) {
    (void)a; (void)na; (void)b; (void)nb; (void)dk; (void)du;
    ENTER("fmi2GetDirectionalDerivative", M_GET);
    logf_(x, fmi2Error, "fmi2GetDirectionalDerivative: not supported");
    return fail(x, fmi2Error);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER("fmi2SetRealInputDerivatives", M_SET);
    logf_(x, fmi2Error, "fmi2SetRealInputDerivatives: not supported");
    return fail(x, fmi2Error);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER("fmi2GetRealOutputDerivatives", S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR);
    logf_(x, fmi2Error, "fmi2GetRealOutputDerivatives: not supported");
    return fail(x, fmi2Error);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER("fmi2CancelStep", 0);
    return fmi2Error;
}

/* ---- stepping ---- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    (void)noSetPrior;
    ENTER("fmi2DoStep", S_STEP_COMPLETE);
    if (!(h > 0.0)) {
        logf_(x, fmi2Error, "fmi2DoStep: step size %g must be > 0", h);
        return fail(x, fmi2Error);
    }
    if (fabs(t - x->d.time) > 1e-9 * (1.0 + fabs(t))) {
        logf_(x, fmi2Error, "fmi2DoStep: communication point %.17g, expected %.17g", t, x->d.time);
        return fail(x, fmi2Error);
    }
    x->d.time = t + h;
    return fmi2OK;
}

/* ---- status ---- */

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)k; (void)v;
    ENTER("fmi2GetStatus", M_STATUS);
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    ENTER("fmi2GetRealStatus", M_STATUS);
    NONNULL("fmi2GetRealStatus", v);
    if (k != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = x->d.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)k; (void)v;
    ENTER("fmi2GetIntegerStatus", M_STATUS);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    ENTER("fmi2GetBooleanStatus", M_STATUS);
    NONNULL("fmi2GetBooleanStatus", v);
    if (k != fmi2Terminated) return fmi2Discard;
    *v = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)k; (void)v;
    ENTER("fmi2GetStringStatus", M_STATUS);
    return fmi2Discard;
}
