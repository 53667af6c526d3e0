// The 34 functions of FMI 2.0 Co-Simulation (the common functions plus the CS ones), each
// written once, here.
//
// This file is not a module of `fmi2_export`: a model's cdylib crate `include!`s it inside a
// module that first declares `type Model = TheModel;`. That way the `#[no_mangle]` symbols are
// defined in the cdylib itself (a dependency's symbols would not be exported reliably), every
// model gets the same exports from one source, and cbindgen reads this very file (with
// `cbindgen::Builder::with_src`) to generate the C header: no macro hides the functions from it.
// Only a cdylib-only crate may include it (or a test binary): in an rlib the symbols of two
// models would clash in any program that links both.
//
// Each function only forwards to the generic body in `fmi2_export::api`, which holds the panic
// boundary, the NULL checks and the state machine.

use std::ffi::c_char;

use fmi2_export::api;
use fmi2_export::ffi::{
    fmi2Boolean, fmi2Byte, fmi2CallbackFunctions, fmi2Component, fmi2FMUstate, fmi2Integer,
    fmi2Real, fmi2Status, fmi2StatusKind, fmi2String, fmi2Type, fmi2ValueReference,
};

/// Returns "default": the standard's platform types.
#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    api::get_types_platform()
}

/// Returns "2.0".
#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    api::get_version()
}

/// Switches log categories; no categories means all of them.
///
/// # Safety
/// FMI 2.0 calling contract: `c` from fmi2Instantiate, `categories` holds `nCategories` strings.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: fmi2Component,
    loggingOn: fmi2Boolean,
    nCategories: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::set_debug_logging::<Model>(c, loggingOn, nCategories, categories) }
}

/// Creates an instance (Co-Simulation only); NULL on any error, logged through `functions`.
///
/// # Safety
/// FMI 2.0 calling contract: strings NUL-terminated or NULL, `functions` valid or NULL.
#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instanceName: fmi2String,
    fmuType: fmi2Type,
    fmuGUID: fmi2String,
    fmuResourceLocation: fmi2String,
    functions: *const fmi2CallbackFunctions,
    visible: fmi2Boolean,
    loggingOn: fmi2Boolean,
) -> fmi2Component {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe {
        api::instantiate::<Model>(
            instanceName,
            fmuType,
            fmuGUID,
            fmuResourceLocation,
            functions,
            visible,
            loggingOn,
        )
    }
}

/// Frees an instance in any state (fmi2Terminate is not required).
///
/// # Safety
/// `c` from fmi2Instantiate (or NULL); it must not be used afterwards.
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::free_instance::<Model>(c) }
}

/// Sets start and (optional) stop time; the tolerance is recorded but not used.
///
/// # Safety
/// `c` from fmi2Instantiate.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: fmi2Component,
    toleranceDefined: fmi2Boolean,
    tolerance: fmi2Real,
    startTime: fmi2Real,
    stopTimeDefined: fmi2Boolean,
    stopTime: fmi2Real,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe {
        api::setup_experiment::<Model>(
            c,
            toleranceDefined,
            tolerance,
            startTime,
            stopTimeDefined,
            stopTime,
        )
    }
}

/// Enters initialization mode.
///
/// # Safety
/// `c` from fmi2Instantiate.
#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::enter_initialization_mode::<Model>(c) }
}

/// Leaves initialization mode: parameters are validated and applied here.
///
/// # Safety
/// `c` from fmi2Instantiate.
#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::exit_initialization_mode::<Model>(c) }
}

/// Ends the simulation; the instance stays readable until fmi2FreeInstance.
///
/// # Safety
/// `c` from fmi2Instantiate.
#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: fmi2Component) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::terminate::<Model>(c) }
}

/// Returns to the state right after fmi2Instantiate.
///
/// # Safety
/// `c` from fmi2Instantiate.
#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::reset::<Model>(c) }
}

/// Reads Real variables.
///
/// # Safety
/// `c` from fmi2Instantiate; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Real,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_real::<Model>(c, vr, nvr, value) }
}

/// Reads Integer variables.
///
/// # Safety
/// `c` from fmi2Instantiate; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Integer,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_integer::<Model>(c, vr, nvr, value) }
}

/// Reads Boolean variables.
///
/// # Safety
/// `c` from fmi2Instantiate; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBoolean(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_boolean::<Model>(c, vr, nvr, value) }
}

/// Reads String variables; the strings stay valid until the instance changes.
///
/// # Safety
/// `c` from fmi2Instantiate; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2String,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_string::<Model>(c, vr, nvr, value) }
}

/// Writes Real variables; a non-finite or otherwise refused value is logged by name.
///
/// # Safety
/// `c` from fmi2Instantiate; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Real,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::set_real::<Model>(c, vr, nvr, value) }
}

/// Writes Integer variables.
///
/// # Safety
/// `c` from fmi2Instantiate; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Integer,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::set_integer::<Model>(c, vr, nvr, value) }
}

/// Writes Boolean variables.
///
/// # Safety
/// `c` from fmi2Instantiate; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Boolean,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::set_boolean::<Model>(c, vr, nvr, value) }
}

/// Writes String variables.
///
/// # Safety
/// `c` from fmi2Instantiate; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2String,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::set_string::<Model>(c, vr, nvr, value) }
}

/// Copies the instance's state into `*FMUstate` (a new one when `*FMUstate` is NULL).
///
/// # Safety
/// `c` from fmi2Instantiate; `FMUstate` points to NULL or to a state of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(
    c: fmi2Component,
    FMUstate: *mut fmi2FMUstate,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_fmu_state::<Model>(c, FMUstate) }
}

/// Restores a state from fmi2GetFMUstate or fmi2DeSerializeFMUstate.
///
/// # Safety
/// `c` from fmi2Instantiate; `FMUstate` a state of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: fmi2Component, FMUstate: fmi2FMUstate) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::set_fmu_state::<Model>(c, FMUstate) }
}

/// Frees a state and sets `*FMUstate` to NULL.
///
/// # Safety
/// `c` from fmi2Instantiate; `FMUstate` points to NULL or to a state of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(
    c: fmi2Component,
    FMUstate: *mut fmi2FMUstate,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::free_fmu_state::<Model>(c, FMUstate) }
}

/// The size in bytes of the serialized form of a state.
///
/// # Safety
/// `c` from fmi2Instantiate; `FMUstate` a state of this FMU; `size` writable.
#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: fmi2Component,
    FMUstate: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::serialized_fmu_state_size::<Model>(c, FMUstate, size) }
}

/// Writes the versioned little-endian blob of a state into `serializedState`.
///
/// # Safety
/// `c` from fmi2Instantiate; `FMUstate` a state of this FMU; `serializedState` holds `size` bytes.
#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: fmi2Component,
    FMUstate: fmi2FMUstate,
    serializedState: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::serialize_fmu_state::<Model>(c, FMUstate, serializedState, size) }
}

/// Reads a blob back into a state; a truncated, corrupted or foreign blob is refused.
///
/// # Safety
/// `c` from fmi2Instantiate; `serializedState` holds `size` bytes; `FMUstate` points to NULL or
/// to a state of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: fmi2Component,
    serializedState: *const fmi2Byte,
    size: usize,
    FMUstate: *mut fmi2FMUstate,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::deserialize_fmu_state::<Model>(c, serializedState, size, FMUstate) }
}

/// Not supported (providesDirectionalDerivative = false): fmi2Error.
///
/// # Safety
/// `c` from fmi2Instantiate.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: fmi2Component,
    vUnknown_ref: *const fmi2ValueReference,
    nUnknown: usize,
    vKnown_ref: *const fmi2ValueReference,
    nKnown: usize,
    dvKnown: *const fmi2Real,
    dvUnknown: *mut fmi2Real,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe {
        api::get_directional_derivative::<Model>(
            c,
            vUnknown_ref,
            nUnknown,
            vKnown_ref,
            nKnown,
            dvKnown,
            dvUnknown,
        )
    }
}

/// Not supported (canInterpolateInputs = false): fmi2Error.
///
/// # Safety
/// `c` from fmi2Instantiate.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    order: *const fmi2Integer,
    value: *const fmi2Real,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::set_real_input_derivatives::<Model>(c, vr, nvr, order, value) }
}

/// Not supported (maxOutputDerivativeOrder = 0): fmi2Error.
///
/// # Safety
/// `c` from fmi2Instantiate.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    order: *const fmi2Integer,
    value: *mut fmi2Real,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_real_output_derivatives::<Model>(c, vr, nvr, order, value) }
}

/// Advances from `currentCommunicationPoint` by `communicationStepSize` (any h > 0).
///
/// # Safety
/// `c` from fmi2Instantiate.
#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: fmi2Component,
    currentCommunicationPoint: fmi2Real,
    communicationStepSize: fmi2Real,
    noSetFMUStatePriorToCurrentPoint: fmi2Boolean,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe {
        api::do_step::<Model>(
            c,
            currentCommunicationPoint,
            communicationStepSize,
            noSetFMUStatePriorToCurrentPoint,
        )
    }
}

/// Not supported (canRunAsynchronuously = false): fmi2Error.
///
/// # Safety
/// `c` from fmi2Instantiate.
#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: fmi2Component) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::cancel_step::<Model>(c) }
}

/// fmi2Discard: steps are synchronous, so there is no step status to report.
///
/// # Safety
/// `c` from fmi2Instantiate; `value` writable.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Status,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_status::<Model>(c, s, value) }
}

/// Answers fmi2LastSuccessfulTime; fmi2Discard for other kinds.
///
/// # Safety
/// `c` from fmi2Instantiate; `value` writable.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Real,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_real_status::<Model>(c, s, value) }
}

/// fmi2Discard: no Integer status is defined.
///
/// # Safety
/// `c` from fmi2Instantiate; `value` writable.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Integer,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_integer_status::<Model>(c, s, value) }
}

/// Answers fmi2Terminated; fmi2Discard for other kinds.
///
/// # Safety
/// `c` from fmi2Instantiate; `value` writable.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_boolean_status::<Model>(c, s, value) }
}

/// fmi2Discard: fmi2PendingStatus needs asynchronous steps.
///
/// # Safety
/// `c` from fmi2Instantiate; `value` writable.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: fmi2Component,
    s: fmi2StatusKind,
    value: *mut fmi2String,
) -> fmi2Status {
    // SAFETY: the importer's arguments are forwarded unchanged under the same contract.
    unsafe { api::get_string_status::<Model>(c, s, value) }
}
