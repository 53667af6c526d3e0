//! The bodies of the 34 FMI functions, generic over the model. `exports.rs` (compiled into each
//! model's cdylib) forwards every `#[no_mangle]` symbol to one function here.
//!
//! Every function follows the same shape, borrowed from rustls-ffi's boundary:
//! 1. turn the `fmi2Component` into `&mut Instance<M>`, after reading its magic through a raw
//!    pointer (NULL, a foreign or a freed pointer: fmi2Error, and a line on stderr for the
//!    latter two, as there is no instance to log through);
//! 2. inside `catch_unwind`: check poisoning and the state-machine table, then check every
//!    pointer argument with `try_slice!`/`try_mut!` (NULL: fmi2Error and a log line naming
//!    the argument), then call the safe code in `instance.rs`;
//! 3. a panic poisons the instance and becomes fmi2Error with a log line.

use std::ffi::{c_char, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::ffi::*;
use crate::instance::{Instance, Snapshot, DEAD_MAGIC, INSTANCE_MAGIC, SNAPSHOT_MAGIC};
use crate::logging::{Category, Logger};
use crate::model::{BaseType, Model};
use crate::state_machine::Function;
use crate::{resources, xml};

/// Evaluates `$body` with unwinding caught; a panic yields `$on_panic` instead of unwinding into
/// C (which would abort the importer's process).
#[macro_export]
macro_rules! ffi_panic_boundary {
    ($on_panic:expr, $body:block) => {
        match ::std::panic::catch_unwind(::std::panic::AssertUnwindSafe(|| $body)) {
            Ok(v) => v,
            Err(_) => $on_panic,
        }
    };
}

/// `(ptr, len)` from C as a slice; returns fmi2Error from the enclosing function (after logging
/// the argument's name) for NULL with `len > 0`. NULL with `len == 0` is an empty slice, which
/// importers legitimately send.
macro_rules! try_slice {
    ($inst:expr, $f:expr, $ptr:ident, $len:expr) => {
        // SAFETY: the FMI contract makes the importer pass `$len` valid elements at a non-NULL
        // `$ptr`, alive for the duration of the call; NULL is checked by `slice_or_null`.
        match unsafe { slice_or_null($ptr, $len) } {
            Some(s) => s,
            None => {
                return $inst.refuse($f, format_args!("argument '{}' is NULL", stringify!($ptr)))
            }
        }
    };
}

/// Mutable counterpart of [`try_slice!`] for output arrays.
macro_rules! try_mut_slice {
    ($inst:expr, $f:expr, $ptr:ident, $len:expr) => {
        // SAFETY: as for `try_slice!`; the importer owns the array and lends it to us for writing
        // for the duration of the call.
        match unsafe { mut_slice_or_null($ptr, $len) } {
            Some(s) => s,
            None => {
                return $inst.refuse($f, format_args!("argument '{}' is NULL", stringify!($ptr)))
            }
        }
    };
}

/// A single out-pointer as `&mut T`, or fmi2Error for NULL.
macro_rules! try_mut {
    ($inst:expr, $f:expr, $ptr:ident) => {
        if $ptr.is_null() {
            return $inst.refuse($f, format_args!("argument '{}' is NULL", stringify!($ptr)));
        } else {
            // SAFETY: non-NULL, and the FMI contract makes it point to a writable object of the
            // argument's type for the duration of the call.
            unsafe { &mut *$ptr }
        }
    };
}

/// # Safety
/// `ptr` is NULL or points to `len` initialised `T` valid for `'a`.
unsafe fn slice_or_null<'a, T>(ptr: *const T, len: usize) -> Option<&'a [T]> {
    if len == 0 {
        Some(&[])
    } else if ptr.is_null() {
        None
    } else {
        // SAFETY: guaranteed by the caller.
        Some(unsafe { std::slice::from_raw_parts(ptr, len) })
    }
}

/// # Safety
/// `ptr` is NULL or points to `len` writable `T` valid for `'a`, not aliased elsewhere.
unsafe fn mut_slice_or_null<'a, T>(ptr: *mut T, len: usize) -> Option<&'a mut [T]> {
    if len == 0 {
        Some(&mut [])
    } else if ptr.is_null() {
        None
    } else {
        // SAFETY: guaranteed by the caller.
        Some(unsafe { std::slice::from_raw_parts_mut(ptr, len) })
    }
}

/// The instance behind `c`, if `c` is one of ours and alive; otherwise `None`, and for a
/// non-NULL `c` one line on the process's stderr naming `f` (there is no instance, so no
/// importer callback to log through).
///
/// The magic is read through a raw pointer before any reference is made, so a foreign object or
/// a freed instance (whose magic `free_instance` overwrites) is refused without ever being
/// treated as an `Instance<M>`.
///
/// # Safety
/// `c` is NULL, a live pointer returned by [`instantiate`] for the same model type, or a pointer
/// to at least 8 readable bytes that do not hold the instance magic (a foreign object, or a
/// freed instance whose memory still reads as freed). What the check cannot tell apart is the
/// importer's bug: a pointer into unmapped memory, and a live instance of another model built
/// with this layer in the same process (it carries the same magic).
unsafe fn instance_mut<'a, M: Model>(c: fmi2Component, f: Function) -> Option<&'a mut Instance<M>> {
    if c.is_null() {
        return None;
    }
    let inst = c.cast::<Instance<M>>();
    if !inst.is_aligned() {
        not_an_instance::<M>(f, c, "is misaligned, so not an instance of this FMU");
        return None;
    }
    // `Instance` is `repr(C)` with the magic first, at offset 0 for every `M` (asserted in
    // `Instance::LAYOUT`): the first 8 bytes behind `c` are the magic of an instance.
    // SAFETY: `c` is aligned for `Instance<M>` (so for `u64`) and, by the contract above, points
    // to at least 8 readable bytes; the read copies them and makes no reference.
    let magic = unsafe { std::ptr::read(c.cast::<u64>()) };
    if magic != INSTANCE_MAGIC {
        let what = if magic == DEAD_MAGIC {
            "is a freed instance"
        } else {
            "is not an instance of this FMU"
        };
        not_an_instance::<M>(f, c, what);
        return None;
    }
    // SAFETY: by the contract above, a pointer that reads as the magic is the live, aligned
    // `Instance<M>` that `instantiate::<M>` boxed (`free_instance` overwrites the magic before
    // the box is freed), and the importer calls one function of an instance at a time (FMI
    // 2.0), so the reference is unique for the call.
    Some(unsafe { &mut *inst })
}

/// The line for a component that fails the pointer check, on stderr: the only place left to
/// report to without an instance.
#[cold]
#[inline(never)]
fn not_an_instance<M: Model>(f: Function, c: fmi2Component, what: &str) {
    use std::io::Write as _;
    let model = catch_unwind(|| M::description().model_identifier).unwrap_or("?");
    // Best effort: a failed write to stderr must not turn into a panic at the C boundary.
    let _ = writeln!(
        std::io::stderr(),
        "{model}: {}: refused: fmi2Component {c:p} {what}",
        f.c_name()
    );
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> &str {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s
    } else {
        "(non-string panic payload)"
    }
}

/// Step 1 of the module doc: the instance behind `c`, or `return fmi2Error` (with a line on
/// stderr for a non-NULL `c`: without an instance there is no importer logger).
macro_rules! instance_or_error {
    ($c:expr, $f:expr) => {
        // SAFETY: by the FMI contract `c` is NULL or a live instance created by this FMU's
        // fmi2Instantiate, i.e. by `instantiate::<M>`; anything else that is readable is
        // refused by the magic check before a reference is made.
        match unsafe { instance_mut::<M>($c, $f) } {
            Some(inst) => inst,
            None => return fmi2Error,
        }
    };
}

/// Steps 2 and 3 of the module doc, for every function that takes an instance.
fn guarded<M: Model>(
    inst: &mut Instance<M>,
    f: Function,
    body: impl FnOnce(&mut Instance<M>) -> fmi2Status,
) -> fmi2Status {
    let result = catch_unwind(AssertUnwindSafe(|| {
        if let Err(s) = inst.check_call(f) {
            return s;
        }
        body(&mut *inst)
    }));
    match result {
        Ok(s) => s,
        Err(payload) => {
            inst.poisoned = true;
            inst.refuse(
                f,
                format_args!(
                    "internal panic: {}; the instance is now unusable",
                    panic_message(&*payload)
                ),
            )
        }
    }
}

fn boolean(b: fmi2Boolean) -> bool {
    b != fmi2False
}

// ---- functions without an instance --------------------------------------------------------

pub fn get_types_platform() -> *const c_char {
    TYPES_PLATFORM.as_ptr()
}

pub fn get_version() -> *const c_char {
    VERSION.as_ptr()
}

/// fmi2Instantiate.
///
/// # Safety
/// String arguments are NULL or NUL-terminated; `functions` is NULL or points to a valid
/// `fmi2CallbackFunctions` (copied, so it need not outlive the call).
pub unsafe fn instantiate<M: Model>(
    instance_name: fmi2String,
    fmu_type: fmi2Type,
    guid: fmi2String,
    resource_location: fmi2String,
    functions: *const fmi2CallbackFunctions,
    _visible: fmi2Boolean,
    logging_on: fmi2Boolean,
) -> fmi2Component {
    ffi_panic_boundary!(std::ptr::null_mut(), {
        if functions.is_null() {
            return std::ptr::null_mut();
        }
        // SAFETY: non-NULL and valid by the FMI contract; copied at once.
        let callbacks = unsafe { *functions };
        // SAFETY (all three): NULL or NUL-terminated strings by contract; only read here.
        let name = unsafe { opt_cstr(instance_name) };
        let guid = unsafe { opt_cstr(guid) };
        let location = unsafe { opt_cstr(resource_location) };
        let logger = Logger::new(
            callbacks.logger,
            callbacks.componentEnvironment,
            name.unwrap_or(c""),
            boolean(logging_on),
        );
        let fail = |args: std::fmt::Arguments<'_>| {
            logger.log(
                fmi2Error,
                Category::StatusError,
                format_args!("fmi2Instantiate: {args}"),
            );
            std::ptr::null_mut()
        };
        if name.is_none() {
            return fail(format_args!("argument 'instanceName' is NULL"));
        }
        if fmu_type != fmi2CoSimulation {
            return fail(format_args!(
                "fmuType {fmu_type} requested, but this FMU supports only fmi2CoSimulation (1)"
            ));
        }
        let Some(guid) = guid else {
            return fail(format_args!("argument 'fmuGUID' is NULL"));
        };
        let desc = M::description();
        let expected = xml::guid(&desc);
        if guid.to_bytes() != expected.as_bytes() {
            return fail(format_args!(
                "GUID '{}' does not match this binary's GUID '{expected}' (modelDescription.xml from another build?)",
                guid.to_string_lossy()
            ));
        }
        let location = location.map(|l| l.to_string_lossy());
        let resource_dir = match resources::resolve(location.as_deref()) {
            Ok(d) => d,
            Err(e) => return fail(format_args!("{e}")),
        };
        match Instance::<M>::new(logger, expected, resource_dir) {
            Ok(inst) => Box::into_raw(Box::new(inst)).cast(),
            Err((logger, e)) => {
                logger.log(
                    fmi2Error,
                    Category::StatusError,
                    format_args!("fmi2Instantiate: {e}"),
                );
                std::ptr::null_mut()
            }
        }
    })
}

/// # Safety
/// `p` is NULL or a NUL-terminated string valid for `'a`.
unsafe fn opt_cstr<'a>(p: *const c_char) -> Option<&'a CStr> {
    // SAFETY: guaranteed by the caller.
    (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) })
}

/// fmi2FreeInstance: works in every state, also without fmi2Terminate and after a panic.
///
/// # Safety
/// `c` is NULL or a live pointer from [`instantiate`]; it is dangling afterwards.
pub unsafe fn free_instance<M: Model>(c: fmi2Component) {
    // SAFETY: forwarded contract.
    let Some(inst) = (unsafe { instance_mut::<M>(c, Function::FreeInstance) }) else {
        return;
    };
    inst.trace(Function::FreeInstance, format_args!(""));
    inst.magic = DEAD_MAGIC;
    // SAFETY: `c` came from Box::into_raw in `instantiate` and is freed exactly once (the magic
    // is cleared above, so a second call is refused while the memory still reads as freed).
    let boxed = unsafe { Box::from_raw(c.cast::<Instance<M>>()) };
    // A panicking Drop of the model must not unwind into C; the memory is then leaked.
    let _ = catch_unwind(AssertUnwindSafe(move || drop(boxed)));
}

// ---- functions with an instance ----------------------------------------------------------------

/// # Safety
/// FMI contract for fmi2SetDebugLogging.
pub unsafe fn set_debug_logging<M: Model>(
    c: fmi2Component,
    logging_on: fmi2Boolean,
    n_categories: usize,
    categories: *const fmi2String,
) -> fmi2Status {
    let f = Function::SetDebugLogging;
    guarded(instance_or_error!(c, f), f, |inst| {
        let names = try_slice!(inst, f, categories, n_categories);
        let mut cats = Vec::with_capacity(names.len());
        for &p in names {
            // SAFETY: each entry is NULL or a NUL-terminated string (contract).
            match unsafe { opt_cstr(p) } {
                Some(s) => cats.push(s),
                None => return inst.refuse(f, format_args!("an entry of 'categories' is NULL")),
            }
        }
        inst.set_debug_logging(boolean(logging_on), &cats)
    })
}

/// # Safety
/// FMI contract for fmi2SetupExperiment.
pub unsafe fn setup_experiment<M: Model>(
    c: fmi2Component,
    tolerance_defined: fmi2Boolean,
    tolerance: fmi2Real,
    start_time: fmi2Real,
    stop_time_defined: fmi2Boolean,
    stop_time: fmi2Real,
) -> fmi2Status {
    let f = Function::SetupExperiment;
    guarded(instance_or_error!(c, f), f, |inst| {
        inst.trace(
            f,
            format_args!("tolerance={tolerance}, start={start_time}, stop={stop_time}"),
        );
        inst.setup_experiment(
            boolean(tolerance_defined).then_some(tolerance),
            start_time,
            boolean(stop_time_defined).then_some(stop_time),
        )
    })
}

macro_rules! simple_call {
    ($(#[$doc:meta])* $name:ident, $function:ident, $method:ident) => {
        $(#[$doc])*
        /// # Safety
        /// `c` is NULL or a live instance of this model.
        pub unsafe fn $name<M: Model>(c: fmi2Component) -> fmi2Status {
            let f = Function::$function;
            guarded(instance_or_error!(c, f), f, |inst| {
                inst.trace(f, format_args!(""));
                inst.$method()
            })
        }
    };
}

simple_call!(
    /// fmi2EnterInitializationMode.
    enter_initialization_mode, EnterInitializationMode, enter_initialization_mode);
simple_call!(
    /// fmi2ExitInitializationMode: the model applies (and validates) its parameters here.
    exit_initialization_mode, ExitInitializationMode, exit_initialization_mode);
simple_call!(
    /// fmi2Terminate: does not free; values can still be read.
    terminate, Terminate, terminate);
simple_call!(
    /// fmi2Reset: back to Instantiated with every variable at its start value.
    reset, Reset, reset);

/// # Safety
/// FMI contract for fmi2GetReal.
pub unsafe fn get_real<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Real,
) -> fmi2Status {
    let f = Function::GetReal;
    guarded(instance_or_error!(c, f), f, |inst| {
        let vr = try_slice!(inst, f, vr, nvr);
        let value = try_mut_slice!(inst, f, value, nvr);
        inst.get_values(f, BaseType::Real, vr, value, |m, r| m.get_real(r))
    })
}

/// # Safety
/// FMI contract for fmi2GetInteger.
pub unsafe fn get_integer<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Integer,
) -> fmi2Status {
    let f = Function::GetInteger;
    guarded(instance_or_error!(c, f), f, |inst| {
        let vr = try_slice!(inst, f, vr, nvr);
        let value = try_mut_slice!(inst, f, value, nvr);
        inst.get_values(f, BaseType::Integer, vr, value, |m, r| m.get_integer(r))
    })
}

/// # Safety
/// FMI contract for fmi2GetBoolean.
pub unsafe fn get_boolean<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    let f = Function::GetBoolean;
    guarded(instance_or_error!(c, f), f, |inst| {
        let vr = try_slice!(inst, f, vr, nvr);
        let value = try_mut_slice!(inst, f, value, nvr);
        inst.get_values(f, BaseType::Boolean, vr, value, |m, r| {
            m.get_boolean(r) as fmi2Boolean
        })
    })
}

/// # Safety
/// FMI contract for fmi2GetString; the returned strings live until the instance changes.
pub unsafe fn get_string<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2String,
) -> fmi2Status {
    let f = Function::GetString;
    guarded(instance_or_error!(c, f), f, |inst| {
        let vr = try_slice!(inst, f, vr, nvr);
        let value = try_mut_slice!(inst, f, value, nvr);
        inst.get_values(f, BaseType::String, vr, value, |m, r| {
            m.get_string(r).as_ptr()
        })
    })
}

/// # Safety
/// FMI contract for fmi2SetReal.
pub unsafe fn set_real<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Real,
) -> fmi2Status {
    let f = Function::SetReal;
    guarded(instance_or_error!(c, f), f, |inst| {
        let vr = try_slice!(inst, f, vr, nvr);
        let value = try_slice!(inst, f, value, nvr);
        inst.set_values(f, BaseType::Real, vr, value, |m, r, v| m.set_real(r, v))
    })
}

/// # Safety
/// FMI contract for fmi2SetInteger.
pub unsafe fn set_integer<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Integer,
) -> fmi2Status {
    let f = Function::SetInteger;
    guarded(instance_or_error!(c, f), f, |inst| {
        let vr = try_slice!(inst, f, vr, nvr);
        let value = try_slice!(inst, f, value, nvr);
        inst.set_values(f, BaseType::Integer, vr, value, |m, r, v| {
            m.set_integer(r, v)
        })
    })
}

/// # Safety
/// FMI contract for fmi2SetBoolean.
pub unsafe fn set_boolean<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Boolean,
) -> fmi2Status {
    let f = Function::SetBoolean;
    guarded(instance_or_error!(c, f), f, |inst| {
        let vr = try_slice!(inst, f, vr, nvr);
        let value = try_slice!(inst, f, value, nvr);
        inst.set_values(f, BaseType::Boolean, vr, value, |m, r, v| {
            m.set_boolean(r, boolean(v))
        })
    })
}

/// # Safety
/// FMI contract for fmi2SetString.
pub unsafe fn set_string<M: Model>(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2String,
) -> fmi2Status {
    let f = Function::SetString;
    guarded(instance_or_error!(c, f), f, |inst| {
        let vr = try_slice!(inst, f, vr, nvr);
        let value = try_slice!(inst, f, value, nvr);
        if value.iter().any(|p| p.is_null()) {
            return inst.refuse(f, format_args!("an entry of 'value' is NULL"));
        }
        inst.set_values(f, BaseType::String, vr, value, |m, r, v| {
            // SAFETY: checked non-NULL above; NUL-terminated by contract.
            m.set_string(r, unsafe { CStr::from_ptr(v) })
        })
    })
}

// ---- FMU states ------------------------------------------------------------------------------

/// The snapshot behind an `fmi2FMUstate`, if it is one of ours and of this model.
///
/// # Safety
/// `s` is a pointer from fmi2GetFMUstate/fmi2DeSerializeFMUstate of an FMU built with this
/// layer, not yet freed.
unsafe fn snapshot_mut<'a, M: Model>(
    inst: &Instance<M>,
    s: fmi2FMUstate,
) -> Option<&'a mut Snapshot<M>> {
    if s.is_null() {
        return None;
    }
    let p = s.cast::<Snapshot<M>>();
    if !p.is_aligned() {
        return None;
    }
    // SAFETY: `repr(C)` puts `magic` and `guid_hash` first in every `Snapshot<_>` (asserted in
    // `Instance::LAYOUT`), so these two reads are valid for a snapshot of any model built with
    // this layer; they copy the two fields and make no reference.
    let (magic, guid_hash) = unsafe { ((*p).magic, (*p).guid_hash) };
    if magic != SNAPSHOT_MAGIC || guid_hash != inst.guid_hash {
        return None;
    }
    // SAFETY: same model (GUID hash), so the whole object is a `Snapshot<M>`.
    Some(unsafe { &mut *p })
}

/// # Safety
/// FMI contract for fmi2GetFMUstate.
pub unsafe fn get_fmu_state<M: Model>(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    let f = Function::GetFMUstate;
    guarded(instance_or_error!(c, f), f, |inst| {
        let state = try_mut!(inst, f, state);
        if state.is_null() {
            *state = Box::into_raw(Box::new(inst.snapshot())).cast();
            return fmi2OK;
        }
        // SAFETY: a non-NULL *state must be a previous state of ours (contract).
        match unsafe { snapshot_mut::<M>(inst, *state) } {
            Some(s) => {
                inst.update_snapshot(s);
                fmi2OK
            }
            None => inst.refuse(
                f,
                format_args!("'*FMUstate' is not an FMU state of this model"),
            ),
        }
    })
}

/// # Safety
/// FMI contract for fmi2SetFMUstate.
pub unsafe fn set_fmu_state<M: Model>(c: fmi2Component, state: fmi2FMUstate) -> fmi2Status {
    let f = Function::SetFMUstate;
    guarded(instance_or_error!(c, f), f, |inst| {
        if state.is_null() {
            return inst.refuse(f, format_args!("argument 'FMUstate' is NULL"));
        }
        // SAFETY: contract.
        match unsafe { snapshot_mut::<M>(inst, state) } {
            Some(s) => {
                inst.restore(s);
                fmi2OK
            }
            None => inst.refuse(
                f,
                format_args!("'FMUstate' is not an FMU state of this model"),
            ),
        }
    })
}

/// # Safety
/// FMI contract for fmi2FreeFMUstate.
pub unsafe fn free_fmu_state<M: Model>(c: fmi2Component, state: *mut fmi2FMUstate) -> fmi2Status {
    let f = Function::FreeFMUstate;
    guarded(instance_or_error!(c, f), f, |inst| {
        let state = try_mut!(inst, f, state);
        if state.is_null() {
            return fmi2OK;
        }
        // SAFETY: contract.
        match unsafe { snapshot_mut::<M>(inst, *state) } {
            Some(s) => {
                s.magic = DEAD_MAGIC;
                // SAFETY: the snapshot came from Box::into_raw in this module and is freed
                // once (magic cleared, the importer's pointer set to NULL).
                drop(unsafe { Box::from_raw(s as *mut Snapshot<M>) });
                *state = std::ptr::null_mut();
                fmi2OK
            }
            None => inst.refuse(
                f,
                format_args!("'*FMUstate' is not an FMU state of this model"),
            ),
        }
    })
}

/// # Safety
/// FMI contract for fmi2SerializedFMUstateSize.
pub unsafe fn serialized_fmu_state_size<M: Model>(
    c: fmi2Component,
    state: fmi2FMUstate,
    size: *mut usize,
) -> fmi2Status {
    let f = Function::SerializedFMUstateSize;
    guarded(instance_or_error!(c, f), f, |inst| {
        let size = try_mut!(inst, f, size);
        // SAFETY: contract.
        match unsafe { snapshot_mut::<M>(inst, state) } {
            Some(s) => {
                *size = inst.serialize(s).len();
                fmi2OK
            }
            None => inst.refuse(
                f,
                format_args!("'FMUstate' is NULL or not an FMU state of this model"),
            ),
        }
    })
}

/// # Safety
/// FMI contract for fmi2SerializeFMUstate.
pub unsafe fn serialize_fmu_state<M: Model>(
    c: fmi2Component,
    state: fmi2FMUstate,
    bytes: *mut fmi2Byte,
    size: usize,
) -> fmi2Status {
    let f = Function::SerializeFMUstate;
    guarded(instance_or_error!(c, f), f, |inst| {
        // SAFETY: contract.
        let Some(s) = (unsafe { snapshot_mut::<M>(inst, state) }) else {
            return inst.refuse(
                f,
                format_args!("'FMUstate' is NULL or not an FMU state of this model"),
            );
        };
        let blob = inst.serialize(s);
        if size < blob.len() {
            return inst.refuse(
                f,
                format_args!("buffer of {size} bytes is too small, {} needed", blob.len()),
            );
        }
        let out = try_mut_slice!(inst, f, bytes, blob.len());
        for (o, b) in out.iter_mut().zip(&blob) {
            *o = *b as fmi2Byte;
        }
        fmi2OK
    })
}

/// # Safety
/// FMI contract for fmi2DeSerializeFMUstate.
pub unsafe fn deserialize_fmu_state<M: Model>(
    c: fmi2Component,
    bytes: *const fmi2Byte,
    size: usize,
    state: *mut fmi2FMUstate,
) -> fmi2Status {
    let f = Function::DeSerializeFMUstate;
    guarded(instance_or_error!(c, f), f, |inst| {
        let bytes = try_slice!(inst, f, bytes, size);
        let state = try_mut!(inst, f, state);
        // fmi2Byte is `char`, signed on this platform: reinterpret as bytes.
        let blob: Vec<u8> = bytes.iter().map(|&b| b as u8).collect();
        let snap = match inst.deserialize(&blob) {
            Ok(s) => s,
            Err(e) => return inst.refuse(f, format_args!("{e}")),
        };
        if state.is_null() {
            *state = Box::into_raw(Box::new(snap)).cast();
            return fmi2OK;
        }
        // SAFETY: contract (a non-NULL *state is a previous state of ours).
        match unsafe { snapshot_mut::<M>(inst, *state) } {
            Some(old) => {
                *old = snap;
                fmi2OK
            }
            None => inst.refuse(
                f,
                format_args!("'*FMUstate' is not an FMU state of this model"),
            ),
        }
    })
}

// ---- unsupported features ------------------------------------------------------------------------

macro_rules! unsupported_call {
    ($(#[$doc:meta])* $name:ident, $function:ident, $what:literal, ($($arg:ident : $ty:ty),*)) => {
        $(#[$doc])*
        /// # Safety
        /// `c` is NULL or a live instance of this model; the other arguments are not read.
        pub unsafe fn $name<M: Model>(c: fmi2Component, $($arg: $ty),*) -> fmi2Status {
            $(let _ = $arg;)*
            let f = Function::$function;
            guarded(instance_or_error!(c, f), f, |inst| inst.unsupported(f, $what))
        }
    };
}

unsupported_call!(
    /// fmi2GetDirectionalDerivative (providesDirectionalDerivative = false).
    get_directional_derivative, GetDirectionalDerivative, "directional derivatives",
    (a: *const fmi2ValueReference, b: usize, d: *const fmi2ValueReference, e: usize, g: *const fmi2Real, h: *mut fmi2Real));
unsupported_call!(
    /// fmi2SetRealInputDerivatives (canInterpolateInputs = false).
    set_real_input_derivatives, SetRealInputDerivatives, "input derivatives",
    (a: *const fmi2ValueReference, b: usize, d: *const fmi2Integer, e: *const fmi2Real));
unsupported_call!(
    /// fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder = 0).
    get_real_output_derivatives, GetRealOutputDerivatives, "output derivatives",
    (a: *const fmi2ValueReference, b: usize, d: *const fmi2Integer, e: *mut fmi2Real));
unsupported_call!(
    /// fmi2CancelStep (canRunAsynchronuously = false: there is never a step to cancel).
    cancel_step, CancelStep, "asynchronous steps", ());

// ---- stepping and status -------------------------------------------------------------------------

/// # Safety
/// FMI contract for fmi2DoStep.
pub unsafe fn do_step<M: Model>(
    c: fmi2Component,
    t: fmi2Real,
    h: fmi2Real,
    _no_set_prior: fmi2Boolean,
) -> fmi2Status {
    let f = Function::DoStep;
    guarded(instance_or_error!(c, f), f, |inst| {
        inst.trace(f, format_args!("t={t}, h={h}"));
        inst.do_step(t, h)
    })
}

/// The shared body of the five fmi2GetXXXStatus functions: check the instance and the output
/// pointer, then store what `answer` says for `kind`.
///
/// # Safety
/// `value` is NULL or valid for one write of `T`.
unsafe fn status_query<M: Model, T>(
    c: fmi2Component,
    f: Function,
    kind: fmi2StatusKind,
    value: *mut T,
    answer: impl FnOnce(&mut Instance<M>, fmi2StatusKind) -> Result<T, fmi2Status>,
) -> fmi2Status {
    guarded(instance_or_error!(c, f), f, |inst| {
        let value = try_mut!(inst, f, value);
        match answer(inst, kind) {
            Ok(v) => {
                *value = v;
                fmi2OK
            }
            Err(s) => s,
        }
    })
}

/// # Safety
/// FMI contract for fmi2GetStatus.
pub unsafe fn get_status<M: Model>(
    c: fmi2Component,
    kind: fmi2StatusKind,
    value: *mut fmi2Status,
) -> fmi2Status {
    let f = Function::GetStatus;
    // SAFETY: forwarded from the caller's contract.
    unsafe { status_query::<M, _>(c, f, kind, value, |i, k| Err(i.discard_status(f, k))) }
}

/// # Safety
/// FMI contract for fmi2GetRealStatus.
pub unsafe fn get_real_status<M: Model>(
    c: fmi2Component,
    kind: fmi2StatusKind,
    value: *mut fmi2Real,
) -> fmi2Status {
    let f = Function::GetRealStatus;
    // SAFETY: forwarded from the caller's contract.
    unsafe { status_query::<M, _>(c, f, kind, value, |i, k| i.real_status(k)) }
}

/// # Safety
/// FMI contract for fmi2GetIntegerStatus.
pub unsafe fn get_integer_status<M: Model>(
    c: fmi2Component,
    kind: fmi2StatusKind,
    value: *mut fmi2Integer,
) -> fmi2Status {
    let f = Function::GetIntegerStatus;
    // SAFETY: forwarded from the caller's contract.
    unsafe { status_query::<M, _>(c, f, kind, value, |i, k| Err(i.discard_status(f, k))) }
}

/// # Safety
/// FMI contract for fmi2GetBooleanStatus.
pub unsafe fn get_boolean_status<M: Model>(
    c: fmi2Component,
    kind: fmi2StatusKind,
    value: *mut fmi2Boolean,
) -> fmi2Status {
    let f = Function::GetBooleanStatus;
    // SAFETY: forwarded from the caller's contract.
    unsafe {
        status_query::<M, _>(c, f, kind, value, |i, k| {
            i.boolean_status(k).map(|b| b as fmi2Boolean)
        })
    }
}

/// # Safety
/// FMI contract for fmi2GetStringStatus.
pub unsafe fn get_string_status<M: Model>(
    c: fmi2Component,
    kind: fmi2StatusKind,
    value: *mut fmi2String,
) -> fmi2Status {
    let f = Function::GetStringStatus;
    // SAFETY: forwarded from the caller's contract.
    unsafe { status_query::<M, _>(c, f, kind, value, |i, k| Err(i.discard_status(f, k))) }
}
