/*
 * A minimal FMI 2.0 Co-Simulation host for tests and benchmarks: loads an
 * unzipped FMU's shared library with dlopen and resolves the 34 standard
 * functions by their standard names into function pointers of the standard
 * types (from fmpy's fmi2Functions.h), so nothing here knows the FMU's
 * implementation language.
 */
#pragma once
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define FMI2_API_FUNCTIONS(X) \
    X(GetTypesPlatform) X(GetVersion) X(SetDebugLogging) X(Instantiate) X(FreeInstance) \
    X(SetupExperiment) X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate) X(Reset) \
    X(GetReal) X(GetInteger) X(GetBoolean) X(GetString) \
    X(SetReal) X(SetInteger) X(SetBoolean) X(SetString) \
    X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate) \
    X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate) \
    X(GetDirectionalDerivative) \
    X(SetRealInputDerivatives) X(GetRealOutputDerivatives) X(DoStep) X(CancelStep) \
    X(GetStatus) X(GetRealStatus) X(GetIntegerStatus) X(GetBooleanStatus) X(GetStringStatus)

typedef struct {
    void *handle;
#define X(name) fmi2##name##TYPE *name;
    FMI2_API_FUNCTIONS(X)
#undef X
} FmiApi;

/* Loads DIR/binaries/linux64/ID.so. Returns 0 on success; on failure prints
 * why (missing symbols are all listed) and returns -1. */
static inline int fmi_api_load(FmiApi *api, const char *dir, const char *model_identifier) {
    char path[4096];
    int missing = 0;
    memset(api, 0, sizeof *api);
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model_identifier);
    api->handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!api->handle) {
        fprintf(stderr, "dlopen(%s): %s\n", path, dlerror());
        return -1;
    }
#define X(name)                                                                   \
    *(void **)(&api->name) = dlsym(api->handle, "fmi2" #name);                    \
    if (!api->name) {                                                             \
        fprintf(stderr, "%s: missing export fmi2%s\n", path, #name);              \
        missing++;                                                                \
    }
    FMI2_API_FUNCTIONS(X)
#undef X
    return missing ? -1 : 0;
}
