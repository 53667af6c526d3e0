//! The FMI 2.0 C API as seen from the host: the types, the callback struct, the table of function
//! pointers resolved with dlsym, and the dlopen'ed library.

use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};
use std::os::unix::ffi::OsStrExt;
use std::path::Path;

use super::logger::Fmi2Logger;

pub type Fmi2Component = *mut c_void;
pub type Fmi2ComponentEnvironment = *mut c_void;
pub type Fmi2FmuState = *mut c_void;
pub type Fmi2ValueReference = c_uint;
pub type Fmi2Real = f64;
pub type Fmi2Integer = c_int;
pub type Fmi2Boolean = c_int;
pub type Fmi2String = *const c_char;
pub type Fmi2Byte = c_char;
pub type Fmi2Status = c_int;
pub type Fmi2Type = c_int;
pub type Fmi2StatusKind = c_int;

pub const FMI2_OK: Fmi2Status = 0;
pub const FMI2_CO_SIMULATION: Fmi2Type = 1;
pub const FMI2_TRUE: Fmi2Boolean = 1;
pub const FMI2_FALSE: Fmi2Boolean = 0;

pub const FMI2_DO_STEP_STATUS: Fmi2StatusKind = 0;
pub const FMI2_PENDING_STATUS: Fmi2StatusKind = 1;
pub const FMI2_LAST_SUCCESSFUL_TIME: Fmi2StatusKind = 2;
pub const FMI2_TERMINATED: Fmi2StatusKind = 3;

/// fmi2CallbackFunctions. FMI 2.0 lets the FMU keep the pointer to this struct until
/// fmi2FreeInstance, so the host keeps it boxed with the instance.
#[repr(C)]
pub struct Fmi2CallbackFunctions {
    pub logger: Option<Fmi2Logger>,
    pub allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    pub free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    pub step_finished: Option<unsafe extern "C" fn(Fmi2ComponentEnvironment, Fmi2Status)>,
    pub component_environment: Fmi2ComponentEnvironment,
}

// The prototypes of fmi2FunctionTypes.h (FMI 2.0). Public for the one place that calls those
// taking an fmi2Component (instance.rs, `Ready::call`); values of these types come from
// `Api::resolve` only.
type GetStringFn = unsafe extern "C" fn() -> *const c_char;
type InstantiateFn = unsafe extern "C" fn(
    Fmi2String,
    Fmi2Type,
    Fmi2String,
    Fmi2String,
    *const Fmi2CallbackFunctions,
    Fmi2Boolean,
    Fmi2Boolean,
) -> Fmi2Component;
type FreeInstanceFn = unsafe extern "C" fn(Fmi2Component);
pub type SetDebugLoggingFn =
    unsafe extern "C" fn(Fmi2Component, Fmi2Boolean, usize, *const Fmi2String) -> Fmi2Status;
pub type SetupExperimentFn = unsafe extern "C" fn(
    Fmi2Component,
    Fmi2Boolean,
    Fmi2Real,
    Fmi2Real,
    Fmi2Boolean,
    Fmi2Real,
) -> Fmi2Status;
pub type ComponentFn = unsafe extern "C" fn(Fmi2Component) -> Fmi2Status;
pub type GetFn<T> =
    unsafe extern "C" fn(Fmi2Component, *const Fmi2ValueReference, usize, *mut T) -> Fmi2Status;
pub type SetFn<T> =
    unsafe extern "C" fn(Fmi2Component, *const Fmi2ValueReference, usize, *const T) -> Fmi2Status;
pub type DoStepFn =
    unsafe extern "C" fn(Fmi2Component, Fmi2Real, Fmi2Real, Fmi2Boolean) -> Fmi2Status;
pub type StatusFn<T> = unsafe extern "C" fn(Fmi2Component, Fmi2StatusKind, *mut T) -> Fmi2Status;
pub type GetFmuStateFn = unsafe extern "C" fn(Fmi2Component, *mut Fmi2FmuState) -> Fmi2Status;
pub type SetFmuStateFn = unsafe extern "C" fn(Fmi2Component, Fmi2FmuState) -> Fmi2Status;
pub type SerializedSizeFn =
    unsafe extern "C" fn(Fmi2Component, Fmi2FmuState, *mut usize) -> Fmi2Status;
pub type SerializeFn =
    unsafe extern "C" fn(Fmi2Component, Fmi2FmuState, *mut Fmi2Byte, usize) -> Fmi2Status;
pub type DeSerializeFn =
    unsafe extern "C" fn(Fmi2Component, *const Fmi2Byte, usize, *mut Fmi2FmuState) -> Fmi2Status;
pub type DirectionalDerivativeFn = unsafe extern "C" fn(
    Fmi2Component,
    *const Fmi2ValueReference,
    usize,
    *const Fmi2ValueReference,
    usize,
    *const Fmi2Real,
    *mut Fmi2Real,
) -> Fmi2Status;
pub type SetRealInputDerivativesFn = unsafe extern "C" fn(
    Fmi2Component,
    *const Fmi2ValueReference,
    usize,
    *const Fmi2Integer,
    *const Fmi2Real,
) -> Fmi2Status;
pub type GetRealOutputDerivativesFn = unsafe extern "C" fn(
    Fmi2Component,
    *const Fmi2ValueReference,
    usize,
    *const Fmi2Integer,
    *mut Fmi2Real,
) -> Fmi2Status;

/// The FMU-state functions (present when canGetAndSetFMUstate).
pub struct StateApi {
    pub get: GetFmuStateFn,
    pub set: SetFmuStateFn,
    pub free: GetFmuStateFn,
}

/// The serialization functions (present when canSerializeFMUstate).
pub struct SerializeApi {
    pub size: SerializedSizeFn,
    pub serialize: SerializeFn,
    pub deserialize: DeSerializeFn,
}

/// Every function a Co-Simulation master calls.
pub struct Api {
    pub get_types_platform: GetStringFn,
    pub get_version: GetStringFn,
    pub instantiate: InstantiateFn,
    pub free_instance: FreeInstanceFn,
    pub set_debug_logging: SetDebugLoggingFn,
    pub setup_experiment: SetupExperimentFn,
    pub enter_initialization_mode: ComponentFn,
    pub exit_initialization_mode: ComponentFn,
    pub terminate: ComponentFn,
    pub reset: ComponentFn,
    pub get_real: GetFn<Fmi2Real>,
    pub get_integer: GetFn<Fmi2Integer>,
    pub get_boolean: GetFn<Fmi2Boolean>,
    pub get_string: GetFn<Fmi2String>,
    pub set_real: SetFn<Fmi2Real>,
    pub set_integer: SetFn<Fmi2Integer>,
    pub set_boolean: SetFn<Fmi2Boolean>,
    pub set_string: SetFn<Fmi2String>,
    pub do_step: DoStepFn,
    pub cancel_step: ComponentFn,
    pub get_status: StatusFn<Fmi2Status>,
    pub get_real_status: StatusFn<Fmi2Real>,
    pub get_integer_status: StatusFn<Fmi2Integer>,
    pub get_boolean_status: StatusFn<Fmi2Boolean>,
    pub get_string_status: StatusFn<Fmi2String>,
    pub state: Option<StateApi>,
    pub serialize: Option<SerializeApi>,
    pub directional_derivative: Option<DirectionalDerivativeFn>,
    pub set_real_input_derivatives: Option<SetRealInputDerivativesFn>,
    pub get_real_output_derivatives: Option<GetRealOutputDerivativesFn>,
}

/// Which optional groups of functions must be there (from the `<CoSimulation>` flags).
pub struct Needs {
    pub state: bool,
    pub serialize: bool,
    pub directional_derivative: bool,
}

/// A symbol that could not be resolved, and why it was needed.
pub struct Missing {
    pub symbol: &'static str,
    pub why: &'static str,
}

macro_rules! resolve {
    ($lib:expr, $name:literal, $ty:ty, $why:expr) => {{
        let address = $lib.symbol(concat!($name, "\0")).ok_or(Missing {
            symbol: $name,
            why: $why,
        })?;
        // SAFETY: the address is the FMU's exported function of this name, whose C prototype in
        // the FMI 2.0 standard (fmi2FunctionTypes.h) is the function pointer type it is
        // transmuted to; a data pointer and a function pointer have the same size on the
        // platforms dlsym exists on (POSIX requires the conversion to work).
        unsafe { std::mem::transmute::<*mut c_void, $ty>(address) }
    }};
}

macro_rules! optional {
    ($lib:expr, $name:literal, $ty:ty) => {{
        $lib.symbol(concat!($name, "\0")).map(|address| {
            // SAFETY: as in resolve!: the FMI 2.0 prototype of the exported function.
            unsafe { std::mem::transmute::<*mut c_void, $ty>(address) }
        })
    }};
}

impl Api {
    pub fn resolve(lib: &Library, needs: &Needs) -> Result<Api, Missing> {
        const CORE: &str = "";
        const STATE: &str = " (modelDescription.xml declares canGetAndSetFMUstate=\"true\")";
        const SERIALIZE: &str = " (modelDescription.xml declares canSerializeFMUstate=\"true\")";
        const DERIVATIVE: &str =
            " (modelDescription.xml declares providesDirectionalDerivative=\"true\")";
        let state = if needs.state {
            Some(StateApi {
                get: resolve!(lib, "fmi2GetFMUstate", GetFmuStateFn, STATE),
                set: resolve!(lib, "fmi2SetFMUstate", SetFmuStateFn, STATE),
                free: resolve!(lib, "fmi2FreeFMUstate", GetFmuStateFn, STATE),
            })
        } else {
            None
        };
        let serialize = if needs.serialize {
            Some(SerializeApi {
                size: resolve!(
                    lib,
                    "fmi2SerializedFMUstateSize",
                    SerializedSizeFn,
                    SERIALIZE
                ),
                serialize: resolve!(lib, "fmi2SerializeFMUstate", SerializeFn, SERIALIZE),
                deserialize: resolve!(lib, "fmi2DeSerializeFMUstate", DeSerializeFn, SERIALIZE),
            })
        } else {
            None
        };
        let directional_derivative = if needs.directional_derivative {
            Some(resolve!(
                lib,
                "fmi2GetDirectionalDerivative",
                DirectionalDerivativeFn,
                DERIVATIVE
            ))
        } else {
            None
        };
        Ok(Api {
            get_types_platform: resolve!(lib, "fmi2GetTypesPlatform", GetStringFn, CORE),
            get_version: resolve!(lib, "fmi2GetVersion", GetStringFn, CORE),
            instantiate: resolve!(lib, "fmi2Instantiate", InstantiateFn, CORE),
            free_instance: resolve!(lib, "fmi2FreeInstance", FreeInstanceFn, CORE),
            set_debug_logging: resolve!(lib, "fmi2SetDebugLogging", SetDebugLoggingFn, CORE),
            setup_experiment: resolve!(lib, "fmi2SetupExperiment", SetupExperimentFn, CORE),
            enter_initialization_mode: resolve!(
                lib,
                "fmi2EnterInitializationMode",
                ComponentFn,
                CORE
            ),
            exit_initialization_mode: resolve!(
                lib,
                "fmi2ExitInitializationMode",
                ComponentFn,
                CORE
            ),
            terminate: resolve!(lib, "fmi2Terminate", ComponentFn, CORE),
            reset: resolve!(lib, "fmi2Reset", ComponentFn, CORE),
            get_real: resolve!(lib, "fmi2GetReal", GetFn<Fmi2Real>, CORE),
            get_integer: resolve!(lib, "fmi2GetInteger", GetFn<Fmi2Integer>, CORE),
            get_boolean: resolve!(lib, "fmi2GetBoolean", GetFn<Fmi2Boolean>, CORE),
            get_string: resolve!(lib, "fmi2GetString", GetFn<Fmi2String>, CORE),
            set_real: resolve!(lib, "fmi2SetReal", SetFn<Fmi2Real>, CORE),
            set_integer: resolve!(lib, "fmi2SetInteger", SetFn<Fmi2Integer>, CORE),
            set_boolean: resolve!(lib, "fmi2SetBoolean", SetFn<Fmi2Boolean>, CORE),
            set_string: resolve!(lib, "fmi2SetString", SetFn<Fmi2String>, CORE),
            do_step: resolve!(lib, "fmi2DoStep", DoStepFn, CORE),
            cancel_step: resolve!(lib, "fmi2CancelStep", ComponentFn, CORE),
            get_status: resolve!(lib, "fmi2GetStatus", StatusFn<Fmi2Status>, CORE),
            get_real_status: resolve!(lib, "fmi2GetRealStatus", StatusFn<Fmi2Real>, CORE),
            get_integer_status: resolve!(lib, "fmi2GetIntegerStatus", StatusFn<Fmi2Integer>, CORE),
            get_boolean_status: resolve!(lib, "fmi2GetBooleanStatus", StatusFn<Fmi2Boolean>, CORE),
            get_string_status: resolve!(lib, "fmi2GetStringStatus", StatusFn<Fmi2String>, CORE),
            state,
            serialize,
            directional_derivative,
            set_real_input_derivatives: optional!(
                lib,
                "fmi2SetRealInputDerivatives",
                SetRealInputDerivativesFn
            ),
            get_real_output_derivatives: optional!(
                lib,
                "fmi2GetRealOutputDerivatives",
                GetRealOutputDerivativesFn
            ),
        })
    }
}

/// A shared library opened with dlopen(RTLD_NOW | RTLD_LOCAL), closed on drop.
pub struct Library {
    handle: *mut c_void,
}

// SAFETY: a dlopen handle is a process-wide token; dlsym and dlclose are thread-safe (POSIX), and
// the handle is only closed in Drop, when no other reference exists.
unsafe impl Send for Library {}
// SAFETY: as above; `symbol` only reads the handle.
unsafe impl Sync for Library {}

/// The text of the last dl* error of this thread.
fn dl_error() -> String {
    // SAFETY: dlerror returns NULL or a NUL-terminated string owned by libc, valid until the next
    // dl* call of this thread; it is copied at once.
    let text = unsafe { libc::dlerror() };
    if text.is_null() {
        "unknown dlopen error".to_owned()
    } else {
        // SAFETY: non-NULL, NUL-terminated (see above).
        unsafe { CStr::from_ptr(text) }
            .to_string_lossy()
            .into_owned()
    }
}

impl Library {
    /// Opens `path` with RTLD_NOW (every undefined symbol resolved now, so a missing dependency
    /// fails here and not in the middle of a run) and RTLD_LOCAL (the FMU's symbols do not leak
    /// into the process, so two FMUs exporting the same fmi2 names stay apart).
    pub fn open(path: &Path) -> Result<Library, String> {
        let c_path = CString::new(path.as_os_str().as_bytes())
            .map_err(|_| "the path contains a NUL byte".to_owned())?;
        // SAFETY: c_path is a valid NUL-terminated path. dlopen runs the library's initialisers,
        // which is what loading an FMU means; there is no other way to host it.
        let handle = unsafe { libc::dlopen(c_path.as_ptr(), libc::RTLD_NOW | libc::RTLD_LOCAL) };
        if handle.is_null() {
            return Err(dl_error());
        }
        Ok(Library { handle })
    }

    /// The address of `name` (NUL-terminated), or None if the library does not export it.
    pub fn symbol(&self, name: &str) -> Option<*mut c_void> {
        let name = CStr::from_bytes_with_nul(name.as_bytes()).ok()?;
        // SAFETY: the handle is open (closed only in Drop) and the name is NUL-terminated.
        let address = unsafe { libc::dlsym(self.handle, name.as_ptr()) };
        (!address.is_null()).then_some(address)
    }
}

impl Drop for Library {
    fn drop(&mut self) {
        // SAFETY: the handle came from dlopen and is closed once; the host drops the library only
        // after every instance was freed (instances hold an Arc to it).
        unsafe {
            libc::dlclose(self.handle);
        }
    }
}

/// The C string a `fmi2GetVersion`/`fmi2GetTypesPlatform` returned, copied.
pub fn call_string_fn(f: GetStringFn) -> Option<String> {
    // SAFETY: the function takes no argument and returns a pointer to a static string (FMI 2.0);
    // NULL is checked before it is read.
    let p = unsafe { f() };
    if p.is_null() {
        return None;
    }
    // SAFETY: non-NULL, and the standard makes it a static NUL-terminated string.
    Some(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
}
