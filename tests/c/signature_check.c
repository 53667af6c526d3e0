/*
 * Compile-time signature check (never run): the standard fmi2Functions.h
 * (from the pinned fmpy package's c-code folder) and the FMU's generated
 * header are included in one translation unit, and every export is assigned
 * to a pointer of the standard's function type. A drift of any signature
 * (argument types, constness, return type) is a "conflicting types" or an
 * "incompatible pointer type" error; run_c_tests.sh compiles with -Werror.
 * Compiled twice by run_c_tests.sh:
 *   -DFMU_HEADER='"h.h"'                     with the standard fmi2Functions.h:
 *                                            conflicting declarations fail;
 *   -DFMU_HEADER='"h.h"' -DONLY_FMU_HEADER   with only the standard's types:
 *                                            an export the header does not
 *                                            declare fails as undeclared.
 */
#ifdef ONLY_FMU_HEADER
#include "fmi2FunctionTypes.h"
#else
#include "fmi2Functions.h"
#endif

#ifndef FMU_HEADER
#error "define FMU_HEADER as the quoted name of the generated FMU header"
#endif
#include FMU_HEADER

#define CHECK_EXPORT(name) fmi2##name##TYPE *const check_##name = fmi2##name;

CHECK_EXPORT(GetTypesPlatform)
CHECK_EXPORT(GetVersion)
CHECK_EXPORT(SetDebugLogging)
CHECK_EXPORT(Instantiate)
CHECK_EXPORT(FreeInstance)
CHECK_EXPORT(SetupExperiment)
CHECK_EXPORT(EnterInitializationMode)
CHECK_EXPORT(ExitInitializationMode)
CHECK_EXPORT(Terminate)
CHECK_EXPORT(Reset)
CHECK_EXPORT(GetReal)
CHECK_EXPORT(GetInteger)
CHECK_EXPORT(GetBoolean)
CHECK_EXPORT(GetString)
CHECK_EXPORT(SetReal)
CHECK_EXPORT(SetInteger)
CHECK_EXPORT(SetBoolean)
CHECK_EXPORT(SetString)
CHECK_EXPORT(GetFMUstate)
CHECK_EXPORT(SetFMUstate)
CHECK_EXPORT(FreeFMUstate)
CHECK_EXPORT(SerializedFMUstateSize)
CHECK_EXPORT(SerializeFMUstate)
CHECK_EXPORT(DeSerializeFMUstate)
CHECK_EXPORT(GetDirectionalDerivative)
CHECK_EXPORT(SetRealInputDerivatives)
CHECK_EXPORT(GetRealOutputDerivatives)
CHECK_EXPORT(DoStep)
CHECK_EXPORT(CancelStep)
CHECK_EXPORT(GetStatus)
CHECK_EXPORT(GetRealStatus)
CHECK_EXPORT(GetIntegerStatus)
CHECK_EXPORT(GetBooleanStatus)
CHECK_EXPORT(GetStringStatus)
