//! One instance of a loaded FMU: the safe wrapper of an `fmi2Component`.
//!
//! The host tracks the FMI 2.0 Co-Simulation state machine and refuses a call the standard does
//! not allow in the current state ([`Error::IllegalCall`]) instead of passing it on: an FMU is not
//! required to survive an illegal call, and this host runs FMUs it did not write.

use std::ffi::{c_int, c_void, CStr, CString};
use std::fmt;
use std::marker::PhantomData;
use std::mem::ManuallyDrop;
use std::ptr::NonNull;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use super::error::{Error, LogLines, Result, Status};
use super::ffi::{self, Fmi2CallbackFunctions, Fmi2FmuState, Fmi2Status};
use super::logger::{self, LogEnv, LogSink};
use super::model_description::{ModelDescription, ValueReference};
use super::Shared;

/// The state of an instance in the FMI 2.0 Co-Simulation state machine (as the host sees it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum InstanceState {
    Instantiated,
    InitializationMode,
    StepComplete,
    StepInProgress,
    StepFailed,
    StepCanceled,
    Terminated,
    Error,
    Fatal,
}

impl InstanceState {
    pub fn as_str(self) -> &'static str {
        match self {
            InstanceState::Instantiated => "instantiated",
            InstanceState::InitializationMode => "initializationMode",
            InstanceState::StepComplete => "stepComplete",
            InstanceState::StepInProgress => "stepInProgress",
            InstanceState::StepFailed => "stepFailed",
            InstanceState::StepCanceled => "stepCanceled",
            InstanceState::Terminated => "terminated",
            InstanceState::Error => "error",
            InstanceState::Fatal => "fatal",
        }
    }

    fn bit(self) -> u16 {
        1 << self as u16
    }
}

impl fmt::Display for InstanceState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Sets of states (bit masks) in which a function may be called.
mod allowed {
    use super::InstanceState::*;

    const fn m(states: &[super::InstanceState]) -> u16 {
        let mut mask = 0;
        let mut i = 0;
        while i < states.len() {
            mask |= 1 << states[i] as u16;
            i += 1;
        }
        mask
    }

    pub const SETUP: u16 = m(&[Instantiated]);
    pub const ENTER_INIT: u16 = m(&[Instantiated]);
    pub const EXIT_INIT: u16 = m(&[InitializationMode]);
    pub const SET: u16 = m(&[Instantiated, InitializationMode, StepComplete]);
    pub const GET: u16 = m(&[
        InitializationMode,
        StepComplete,
        StepFailed,
        StepCanceled,
        Terminated,
        Error,
    ]);
    pub const DO_STEP: u16 = m(&[StepComplete]);
    pub const CANCEL_STEP: u16 = m(&[StepInProgress]);
    pub const STATUS: u16 = m(&[
        StepComplete,
        StepInProgress,
        StepFailed,
        StepCanceled,
        Terminated,
    ]);
    pub const TERMINATE: u16 = m(&[StepComplete, StepFailed]);
    pub const FMU_STATE: u16 = m(&[
        Instantiated,
        InitializationMode,
        StepComplete,
        StepFailed,
        StepCanceled,
        Terminated,
        Error,
    ]);
    pub const RESET: u16 = FMU_STATE;
    pub const ANY_BUT_FATAL: u16 = !m(&[Fatal]);
    pub const DERIVATIVES_SET: u16 = m(&[InitializationMode, StepComplete]);
    pub const DERIVATIVES_GET: u16 =
        m(&[StepComplete, StepFailed, StepCanceled, Terminated, Error]);
}

/// What fmi2DoStep did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepOutcome {
    /// fmi2OK or fmi2Warning: the step is done.
    Completed,
    /// fmi2Discard: the FMU computed only part of the step (see
    /// [`Instance::last_successful_time`]); the instance can only be terminated or reset.
    Discarded,
    /// fmi2Pending: an asynchronous FMU is still computing.
    Pending,
}

/// A saved FMU state (fmi2GetFMUstate), freed by [`Instance::free_fmu_state`] or, at the latest,
/// when its instance is dropped.
#[derive(Debug)]
pub struct FmuState {
    ptr: NonNull<c_void>,
    owner: usize,
}

// SAFETY: the handle is an opaque pointer only ever passed back to the instance that made it
// (checked by `owner`), and an Instance is Send; the state itself is never touched by the host.
unsafe impl Send for FmuState {}

/// FMI 2.0 lets the FMU keep the pointer to the callback struct until fmi2FreeInstance; the
/// strings are kept for FMUs that keep the instance name (or GUID, URI) pointer instead of a copy;
/// the log environment is the componentEnvironment.
struct Pinned {
    _callbacks: Box<Fmi2CallbackFunctions>,
    _strings: [CString; 3],
    env: Box<LogEnv>,
}

/// Booleans cross the C API as fmi2Boolean (int); this many are converted on the stack at once.
const BOOL_CHUNK: usize = 64;

/// An instance of a loaded FMU. Dropping it calls fmi2FreeInstance (after freeing its remaining
/// FMU states). The instance keeps the library and the unpacked folder alive, so it may outlive
/// the [`super::Fmu`] it came from.
pub struct Instance {
    component: NonNull<c_void>,
    state: InstanceState,
    name: String,
    /// The FMU states handed out and not freed yet.
    fmu_states: Vec<NonNull<c_void>>,
    /// What the FMU may point into, kept until after fmi2FreeInstance (never dropped after
    /// fmi2Fatal, when fmi2FreeInstance may not be called).
    pinned: ManuallyDrop<Box<Pinned>>,
    /// Last: dropped after everything the FMU might still point into.
    shared: Arc<Shared>,
}

// SAFETY: an FMI 2.0 instance may be driven from any one thread at a time (the standard asks no
// thread affinity; FMU functions of one instance are just not reentrant). Every FMU call takes
// `&mut self`, so a moved instance is still used by one thread at a time. The log environment is
// Sync (a Mutex and a Send + Sync sink), since the FMU may log from threads of its own.
unsafe impl Send for Instance {}

impl fmt::Debug for Instance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Instance")
            .field("name", &self.name)
            .field("fmu", &self.shared.path)
            .field("state", &self.state)
            .finish()
    }
}

impl Instance {
    /// fmi2Instantiate (Co-Simulation, not visible).
    pub(crate) fn new(
        shared: Arc<Shared>,
        name: &str,
        logging_on: bool,
        sink: Arc<dyn LogSink>,
    ) -> Result<Instance> {
        let invalid = |message: String| Error::Invalid {
            path: shared.path.clone(),
            message,
        };
        let c_name = CString::new(name)
            .map_err(|_| invalid(format!("instance name {name:?} contains a NUL byte")))?;
        let cs = &shared.model_description.co_simulation;
        if cs.can_be_instantiated_only_once_per_process {
            // One live instance per loaded copy of the library (each Fmu::load unpacks and loads
            // its own copy, which is a separate library to the dynamic loader).
            if shared
                .live_instances
                .compare_exchange(0, 1, Ordering::AcqRel, Ordering::Acquire)
                .is_err()
            {
                return Err(invalid(format!(
                    "cannot instantiate '{name}': the FMU declares canBeInstantiatedOnlyOncePerProcess and an instance of this load is alive"
                )));
            }
        } else {
            shared.live_instances.fetch_add(1, Ordering::AcqRel);
        }
        let release = |shared: &Shared| {
            shared.live_instances.fetch_sub(1, Ordering::AcqRel);
        };
        let guid = CString::new(shared.model_description.guid.as_str());
        let uri = CString::new(shared.resource_uri.as_str());
        let (Ok(guid), Ok(uri)) = (guid, uri) else {
            release(&shared);
            return Err(invalid(
                "the GUID or the resource URI contains a NUL byte".into(),
            ));
        };
        let env = LogEnv::new(name, sink);
        let callbacks = Box::new(Fmi2CallbackFunctions {
            logger: Some(logger::fmi2_logger()),
            allocate_memory: Some(libc::calloc),
            free_memory: Some(libc::free),
            step_finished: None,
            component_environment: env.as_environment(),
        });
        env.begin_call();
        // SAFETY: every pointer is valid and outlives the instance: the strings and the callback
        // struct are owned by the Instance built below (or dropped only after a NULL return); the
        // componentEnvironment is the boxed LogEnv, also owned by the Instance; the logger is the
        // C shim, calloc/free are libc's. fmi2Instantiate has this FMI 2.0 prototype.
        let component = unsafe {
            (shared.api.instantiate)(
                c_name.as_ptr(),
                ffi::FMI2_CO_SIMULATION,
                guid.as_ptr(),
                uri.as_ptr(),
                &*callbacks,
                ffi::FMI2_FALSE,
                if logging_on {
                    ffi::FMI2_TRUE
                } else {
                    ffi::FMI2_FALSE
                },
            )
        };
        let Some(component) = NonNull::new(component) else {
            release(&shared);
            return Err(Error::Instantiate {
                path: shared.path.clone(),
                instance: name.to_owned(),
                log: LogLines(env.take_recent()),
            });
        };
        Ok(Instance {
            component,
            state: InstanceState::Instantiated,
            name: name.to_owned(),
            fmu_states: Vec::new(),
            pinned: ManuallyDrop::new(Box::new(Pinned {
                _callbacks: callbacks,
                _strings: [c_name, guid, uri],
                env,
            })),
            shared,
        })
    }

    /// The host's name of the instance (passed to fmi2Instantiate).
    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn model_description(&self) -> &ModelDescription {
        &self.shared.model_description
    }

    /// The state-machine state as the host tracks it.
    pub fn state(&self) -> InstanceState {
        self.state
    }

    fn check_state(&self, function: &'static str, mask: u16) -> Result<()> {
        if self.state.bit() & mask != 0 {
            Ok(())
        } else {
            Err(Error::IllegalCall {
                path: self.shared.path.clone(),
                instance: self.name.clone(),
                function,
                state: self.state.as_str(),
            })
        }
    }

    fn invalid(&self, function: &'static str, message: String) -> Error {
        Error::Invalid {
            path: self.shared.path.clone(),
            message: format!("instance '{}': {function}: {message}", self.name),
        }
    }

    /// Before an FMU call: the state check, and a fresh list of recent log lines. What it
    /// returns makes the call ([`Ready::call`]), or the calls of one operation (a boolean array
    /// in chunks: their log lines all go with its error).
    fn begin(&self, function: &'static str, mask: u16) -> Result<Ready<'_>> {
        self.check_state(function, mask)?;
        self.pinned.env.begin_call();
        Ok(Ready {
            instance: self,
            function,
        })
    }

    /// After an FMU call: fmi2OK and fmi2Warning are success; anything else is an error with the
    /// log lines of the call attached, and moves the instance to the error (or fatal) state.
    fn finish(&mut self, function: &'static str, raw: Fmi2Status) -> Result<Status> {
        let status = Status::from_raw(raw);
        if status.is_success() {
            return Ok(status);
        }
        match status {
            Status::Fatal => self.state = InstanceState::Fatal,
            Status::Error | Status::Unknown(_) => self.state = InstanceState::Error,
            // Discard outside fmi2DoStep (and Pending where it is not expected): the call had no
            // effect, the state stays.
            _ => {}
        }
        Err(self.call_error(function, status))
    }

    fn call_error(&self, function: &'static str, status: Status) -> Error {
        Error::Call {
            path: self.shared.path.clone(),
            instance: self.name.clone(),
            function,
            status,
            log: LogLines(self.pinned.env.take_recent()),
        }
    }

    fn component(&self) -> ffi::Fmi2Component {
        self.component.as_ptr()
    }

    fn same_length(&self, function: &'static str, vrs: usize, values: usize) -> Result<()> {
        if vrs == values {
            Ok(())
        } else {
            Err(self.invalid(
                function,
                format!("{vrs} value references but {values} values"),
            ))
        }
    }

    /// fmi2SetDebugLogging; `categories` empty means all of them.
    pub fn set_debug_logging(&mut self, logging_on: bool, categories: &[&str]) -> Result<()> {
        const F: &str = "fmi2SetDebugLogging";
        let owned = categories
            .iter()
            .map(|c| CString::new(*c))
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|_| self.invalid(F, "a category name contains a NUL byte".into()))?;
        let pointers = CStrs::new(&owned);
        let raw = self
            .begin(F, allowed::ANY_BUT_FATAL)?
            .call(Call::SetDebugLogging(
                self.shared.api.set_debug_logging,
                fmi2_boolean(logging_on),
                &pointers,
            ))?;
        self.finish(F, raw).map(drop)
    }

    /// fmi2SetupExperiment.
    pub fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start_time: f64,
        stop_time: Option<f64>,
    ) -> Result<()> {
        const F: &str = "fmi2SetupExperiment";
        let raw = self.begin(F, allowed::SETUP)?.call(Call::SetupExperiment(
            self.shared.api.setup_experiment,
            fmi2_boolean(tolerance.is_some()),
            tolerance.unwrap_or(0.0),
            start_time,
            fmi2_boolean(stop_time.is_some()),
            stop_time.unwrap_or(0.0),
        ))?;
        self.finish(F, raw).map(drop)
    }

    fn simple_call(
        &mut self,
        function: &'static str,
        mask: u16,
        f: ffi::ComponentFn,
        next: InstanceState,
    ) -> Result<()> {
        let raw = self.begin(function, mask)?.call(Call::Component(f))?;
        self.finish(function, raw)?;
        self.state = next;
        Ok(())
    }

    /// fmi2EnterInitializationMode.
    pub fn enter_initialization_mode(&mut self) -> Result<()> {
        let f = self.shared.api.enter_initialization_mode;
        self.simple_call(
            "fmi2EnterInitializationMode",
            allowed::ENTER_INIT,
            f,
            InstanceState::InitializationMode,
        )
    }

    /// fmi2ExitInitializationMode.
    pub fn exit_initialization_mode(&mut self) -> Result<()> {
        let f = self.shared.api.exit_initialization_mode;
        self.simple_call(
            "fmi2ExitInitializationMode",
            allowed::EXIT_INIT,
            f,
            InstanceState::StepComplete,
        )
    }

    /// fmi2Terminate.
    pub fn terminate(&mut self) -> Result<()> {
        let f = self.shared.api.terminate;
        self.simple_call(
            "fmi2Terminate",
            allowed::TERMINATE,
            f,
            InstanceState::Terminated,
        )
    }

    /// fmi2Reset: back to the instantiated state.
    pub fn reset(&mut self) -> Result<()> {
        let f = self.shared.api.reset;
        self.simple_call("fmi2Reset", allowed::RESET, f, InstanceState::Instantiated)
    }

    /// fmi2CancelStep (an asynchronous step in progress).
    pub fn cancel_step(&mut self) -> Result<()> {
        let f = self.shared.api.cancel_step;
        self.simple_call(
            "fmi2CancelStep",
            allowed::CANCEL_STEP,
            f,
            InstanceState::StepCanceled,
        )
    }

    /// fmi2DoStep from `current_time` over `step_size`.
    pub fn do_step(
        &mut self,
        current_time: f64,
        step_size: f64,
        no_set_fmu_state_prior: bool,
    ) -> Result<StepOutcome> {
        const F: &str = "fmi2DoStep";
        let raw = self.begin(F, allowed::DO_STEP)?.call(Call::DoStep(
            self.shared.api.do_step,
            current_time,
            step_size,
            fmi2_boolean(no_set_fmu_state_prior),
        ))?;
        match Status::from_raw(raw) {
            Status::Discard => {
                self.state = InstanceState::StepFailed;
                Ok(StepOutcome::Discarded)
            }
            Status::Pending => {
                self.state = InstanceState::StepInProgress;
                Ok(StepOutcome::Pending)
            }
            _ => {
                self.finish(F, raw)?;
                self.state = InstanceState::StepComplete;
                Ok(StepOutcome::Completed)
            }
        }
    }

    /// fmi2SetReal of `values[i]` to `vrs[i]`; no allocation.
    pub fn set_real(&mut self, vrs: &[ValueReference], values: &[f64]) -> Result<()> {
        const F: &str = "fmi2SetReal";
        self.same_length(F, vrs.len(), values.len())?;
        let raw = self.begin(F, allowed::SET)?.call(Call::SetReal(
            self.shared.api.set_real,
            vrs,
            values,
        ))?;
        self.finish(F, raw).map(drop)
    }

    /// fmi2GetReal of `vrs` into `out` (same length); no allocation.
    pub fn get_real(&mut self, vrs: &[ValueReference], out: &mut [f64]) -> Result<()> {
        const F: &str = "fmi2GetReal";
        self.same_length(F, vrs.len(), out.len())?;
        let raw =
            self.begin(F, allowed::GET)?
                .call(Call::GetReal(self.shared.api.get_real, vrs, out))?;
        self.finish(F, raw).map(drop)
    }

    /// fmi2SetInteger (also for Enumeration variables); no allocation.
    pub fn set_integer(&mut self, vrs: &[ValueReference], values: &[i32]) -> Result<()> {
        const F: &str = "fmi2SetInteger";
        self.same_length(F, vrs.len(), values.len())?;
        let raw = self.begin(F, allowed::SET)?.call(Call::SetInt(
            self.shared.api.set_integer,
            vrs,
            values,
        ))?;
        self.finish(F, raw).map(drop)
    }

    /// fmi2GetInteger (also for Enumeration variables); no allocation.
    pub fn get_integer(&mut self, vrs: &[ValueReference], out: &mut [i32]) -> Result<()> {
        const F: &str = "fmi2GetInteger";
        self.same_length(F, vrs.len(), out.len())?;
        let raw = self.begin(F, allowed::GET)?.call(Call::GetInt(
            self.shared.api.get_integer,
            vrs,
            out,
        ))?;
        self.finish(F, raw).map(drop)
    }

    /// fmi2SetBoolean; converted to fmi2Boolean on the stack, no allocation.
    pub fn set_boolean(&mut self, vrs: &[ValueReference], values: &[bool]) -> Result<()> {
        const F: &str = "fmi2SetBoolean";
        self.same_length(F, vrs.len(), values.len())?;
        let ready = self.begin(F, allowed::SET)?;
        let f = self.shared.api.set_boolean;
        let mut buffer = [ffi::FMI2_FALSE; BOOL_CHUNK];
        // One call per chunk, up to the first that fails; its status is the answer.
        let mut raw = ffi::FMI2_OK;
        for (vr, chunk) in vrs.chunks(BOOL_CHUNK).zip(values.chunks(BOOL_CHUNK)) {
            for (b, &v) in buffer.iter_mut().zip(chunk) {
                *b = c_int::from(v);
            }
            raw = ready.call(Call::SetInt(f, vr, &buffer[..vr.len()]))?;
            if !Status::from_raw(raw).is_success() {
                break;
            }
        }
        self.finish(F, raw).map(drop)
    }

    /// fmi2GetBoolean; converted from fmi2Boolean on the stack, no allocation.
    pub fn get_boolean(&mut self, vrs: &[ValueReference], out: &mut [bool]) -> Result<()> {
        const F: &str = "fmi2GetBoolean";
        self.same_length(F, vrs.len(), out.len())?;
        let ready = self.begin(F, allowed::GET)?;
        let f = self.shared.api.get_boolean;
        let mut buffer = [ffi::FMI2_FALSE; BOOL_CHUNK];
        // One call per chunk, up to the first that fails; its status is the answer.
        let mut raw = ffi::FMI2_OK;
        for (vr, chunk) in vrs.chunks(BOOL_CHUNK).zip(out.chunks_mut(BOOL_CHUNK)) {
            raw = ready.call(Call::GetInt(f, vr, &mut buffer[..vr.len()]))?;
            if !Status::from_raw(raw).is_success() {
                break;
            }
            for (o, &b) in chunk.iter_mut().zip(&buffer) {
                *o = b != ffi::FMI2_FALSE;
            }
        }
        self.finish(F, raw).map(drop)
    }

    /// fmi2SetString (the strings are copied to C strings: this allocates).
    pub fn set_string(&mut self, vrs: &[ValueReference], values: &[&str]) -> Result<()> {
        const F: &str = "fmi2SetString";
        self.same_length(F, vrs.len(), values.len())?;
        let owned = values
            .iter()
            .map(|s| CString::new(*s))
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|_| self.invalid(F, "a value contains a NUL byte".into()))?;
        let pointers = CStrs::new(&owned);
        let raw = self.begin(F, allowed::SET)?.call(Call::SetString(
            self.shared.api.set_string,
            vrs,
            &pointers,
        ))?;
        self.finish(F, raw).map(drop)
    }

    /// fmi2GetString, copied out (the FMU's pointers are only valid until its next call).
    pub fn get_string(&mut self, vrs: &[ValueReference]) -> Result<Vec<String>> {
        const F: &str = "fmi2GetString";
        let ready = self.begin(F, allowed::GET)?;
        let mut pointers: Vec<ffi::Fmi2String> = vec![std::ptr::null(); vrs.len()];
        let raw = ready.call(Call::GetString(
            self.shared.api.get_string,
            vrs,
            &mut pointers,
        ))?;
        self.finish(F, raw)?;
        let mut values = Vec::with_capacity(pointers.len());
        for (i, &p) in pointers.iter().enumerate() {
            if p.is_null() {
                return Err(self.invalid(
                    F,
                    format!(
                        "the FMU returned a NULL string for value reference {}",
                        vrs[i]
                    ),
                ));
            }
            // SAFETY: non-NULL; the FMU returned a NUL-terminated string valid until its next
            // call on this instance, and it is copied at once.
            values.push(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned());
        }
        Ok(values)
    }

    /// fmi2GetDirectionalDerivative (when providesDirectionalDerivative).
    pub fn get_directional_derivative(
        &mut self,
        unknowns: &[ValueReference],
        knowns: &[ValueReference],
        seed: &[f64],
        out: &mut [f64],
    ) -> Result<()> {
        const F: &str = "fmi2GetDirectionalDerivative";
        self.same_length(F, knowns.len(), seed.len())?;
        self.same_length(F, unknowns.len(), out.len())?;
        let f = self.shared.api.directional_derivative.ok_or_else(|| {
            self.invalid(
                F,
                "the FMU does not declare providesDirectionalDerivative".into(),
            )
        })?;
        let raw = self
            .begin(F, allowed::GET)?
            .call(Call::DirectionalDerivative(f, unknowns, knowns, seed, out))?;
        self.finish(F, raw).map(drop)
    }

    /// fmi2SetRealInputDerivatives (when the FMU exports it).
    pub fn set_real_input_derivatives(
        &mut self,
        vrs: &[ValueReference],
        orders: &[i32],
        values: &[f64],
    ) -> Result<()> {
        const F: &str = "fmi2SetRealInputDerivatives";
        self.same_length(F, vrs.len(), orders.len())?;
        self.same_length(F, vrs.len(), values.len())?;
        let f = self
            .shared
            .api
            .set_real_input_derivatives
            .ok_or_else(|| self.invalid(F, "the FMU does not export it".into()))?;
        let raw = self
            .begin(F, allowed::DERIVATIVES_SET)?
            .call(Call::SetRealInputDerivatives(f, vrs, orders, values))?;
        self.finish(F, raw).map(drop)
    }

    /// fmi2GetRealOutputDerivatives (when the FMU exports it).
    pub fn get_real_output_derivatives(
        &mut self,
        vrs: &[ValueReference],
        orders: &[i32],
        out: &mut [f64],
    ) -> Result<()> {
        const F: &str = "fmi2GetRealOutputDerivatives";
        self.same_length(F, vrs.len(), orders.len())?;
        self.same_length(F, vrs.len(), out.len())?;
        let f = self
            .shared
            .api
            .get_real_output_derivatives
            .ok_or_else(|| self.invalid(F, "the FMU does not export it".into()))?;
        let raw = self
            .begin(F, allowed::DERIVATIVES_GET)?
            .call(Call::GetRealOutputDerivatives(f, vrs, orders, out))?;
        self.finish(F, raw).map(drop)
    }

    /// A status query: `Ok(None)` when the FMU answers fmi2Discard (information not available).
    /// `call` makes the query with the out-value, which starts as `init`.
    fn status_query<T: Copy>(
        &mut self,
        function: &'static str,
        init: T,
        call: impl FnOnce(&mut T) -> Call<'_>,
    ) -> Result<Option<T>> {
        let ready = self.begin(function, allowed::STATUS)?;
        let mut value = init;
        let raw = ready.call(call(&mut value))?;
        if Status::from_raw(raw) == Status::Discard {
            return Ok(None);
        }
        self.finish(function, raw)?;
        Ok(Some(value))
    }

    /// fmi2GetRealStatus(fmi2LastSuccessfulTime), after a discarded step.
    pub fn last_successful_time(&mut self) -> Result<Option<f64>> {
        let f = self.shared.api.get_real_status;
        self.status_query("fmi2GetRealStatus", f64::NAN, |v| {
            Call::RealStatus(f, ffi::FMI2_LAST_SUCCESSFUL_TIME, v)
        })
    }

    /// fmi2GetBooleanStatus(fmi2Terminated): whether the FMU wants the simulation to end.
    pub fn terminated(&mut self) -> Result<Option<bool>> {
        let f = self.shared.api.get_boolean_status;
        self.status_query("fmi2GetBooleanStatus", ffi::FMI2_FALSE, |v| {
            Call::IntStatus(f, ffi::FMI2_TERMINATED, v)
        })
        .map(|o| o.map(|b| b != ffi::FMI2_FALSE))
    }

    /// fmi2GetStatus(fmi2DoStepStatus), for an asynchronous step.
    pub fn do_step_status(&mut self) -> Result<Option<Status>> {
        let f = self.shared.api.get_status;
        self.status_query("fmi2GetStatus", 0, |v| {
            Call::IntStatus(f, ffi::FMI2_DO_STEP_STATUS, v)
        })
        .map(|o| o.map(Status::from_raw))
    }

    /// fmi2GetStringStatus(fmi2PendingStatus), copied out.
    pub fn pending_status(&mut self) -> Result<Option<String>> {
        let f = self.shared.api.get_string_status;
        let p = self.status_query("fmi2GetStringStatus", std::ptr::null(), |v| {
            Call::StringStatus(f, ffi::FMI2_PENDING_STATUS, v)
        })?;
        Ok(p.filter(|p| !p.is_null()).map(|p| {
            // SAFETY: non-NULL; a NUL-terminated string of the FMU valid until its next call.
            unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
        }))
    }

    /// fmi2GetIntegerStatus of `kind` (no kind is defined for it by FMI 2.0; for vendor use).
    pub fn integer_status(&mut self, kind: i32) -> Result<Option<i32>> {
        let f = self.shared.api.get_integer_status;
        self.status_query("fmi2GetIntegerStatus", 0, |v| Call::IntStatus(f, kind, v))
    }

    fn state_api(&self, function: &'static str) -> Result<&ffi::StateApi> {
        self.shared.api.state.as_ref().ok_or_else(|| {
            self.invalid(
                function,
                "the FMU does not declare canGetAndSetFMUstate".into(),
            )
        })
    }

    fn owner_id(&self) -> usize {
        self.component.as_ptr() as usize
    }

    fn check_owner(&self, function: &'static str, state: &FmuState) -> Result<()> {
        if state.owner == self.owner_id() && self.fmu_states.contains(&state.ptr) {
            Ok(())
        } else {
            Err(self.invalid(function, "the FMU state belongs to another instance".into()))
        }
    }

    /// fmi2GetFMUstate: a new saved state.
    pub fn get_fmu_state(&mut self) -> Result<FmuState> {
        const F: &str = "fmi2GetFMUstate";
        let get = self.state_api(F)?.get;
        let ready = self.begin(F, allowed::FMU_STATE)?;
        // NULL: asking the FMU for a new state.
        let mut state: Fmi2FmuState = std::ptr::null_mut();
        let raw = ready.call(Call::GetFmuState(get, &mut state))?;
        self.finish(F, raw)?;
        let ptr = NonNull::new(state)
            .ok_or_else(|| self.invalid(F, "the FMU returned fmi2OK and a NULL state".into()))?;
        self.fmu_states.push(ptr);
        Ok(FmuState {
            ptr,
            owner: self.owner_id(),
        })
    }

    /// fmi2GetFMUstate into an existing state (overwritten, no new allocation by the host).
    pub fn update_fmu_state(&mut self, state: &mut FmuState) -> Result<()> {
        const F: &str = "fmi2GetFMUstate";
        let get = self.state_api(F)?.get;
        self.check_owner(F, state)?;
        let ready = self.begin(F, allowed::FMU_STATE)?;
        let mut p = state.ptr.as_ptr();
        let raw = ready.call(Call::GetFmuState(get, &mut p))?;
        self.finish(F, raw)?;
        if p != state.ptr.as_ptr() {
            // The FMU replaced the state: track the new pointer.
            let Some(new) = NonNull::new(p) else {
                return Err(self.invalid(F, "the FMU returned a NULL state".into()));
            };
            if let Some(slot) = self.fmu_states.iter_mut().find(|s| **s == state.ptr) {
                *slot = new;
            }
            state.ptr = new;
        }
        Ok(())
    }

    /// fmi2SetFMUstate: back to a saved state.
    pub fn set_fmu_state(&mut self, state: &FmuState) -> Result<()> {
        const F: &str = "fmi2SetFMUstate";
        let set = self.state_api(F)?.set;
        self.check_owner(F, state)?;
        let raw = self
            .begin(F, allowed::FMU_STATE)?
            .call(Call::SetFmuState(set, state.ptr.as_ptr()))?;
        self.finish(F, raw).map(drop)
    }

    /// fmi2FreeFMUstate.
    pub fn free_fmu_state(&mut self, state: FmuState) -> Result<()> {
        const F: &str = "fmi2FreeFMUstate";
        let free = self.state_api(F)?.free;
        self.check_owner(F, &state)?;
        // Off the live list first: `state` is consumed, so it is freed at most once.
        self.fmu_states.retain(|s| *s != state.ptr);
        let ready = self.begin(F, allowed::FMU_STATE)?;
        let mut p = state.ptr.as_ptr();
        let raw = ready.call(Call::GetFmuState(free, &mut p))?;
        self.finish(F, raw).map(drop)
    }

    fn serialize_api(&self, function: &'static str) -> Result<&ffi::SerializeApi> {
        self.shared.api.serialize.as_ref().ok_or_else(|| {
            self.invalid(
                function,
                "the FMU does not declare canSerializeFMUstate".into(),
            )
        })
    }

    /// fmi2SerializedFMUstateSize + fmi2SerializeFMUstate.
    pub fn serialize_fmu_state(&mut self, state: &FmuState) -> Result<Vec<u8>> {
        const F: &str = "fmi2SerializeFMUstate";
        const SIZE: &str = "fmi2SerializedFMUstateSize";
        let api = self.serialize_api(F)?;
        let (size_fn, serialize) = (api.size, api.serialize);
        self.check_owner(F, state)?;
        let ready = self.begin(SIZE, allowed::FMU_STATE)?;
        let mut size = 0usize;
        let raw = ready.call(Call::SerializedSize(size_fn, state.ptr.as_ptr(), &mut size))?;
        self.finish(SIZE, raw)?;
        let mut bytes = vec![0u8; size];
        let raw = self.begin(F, allowed::FMU_STATE)?.call(Call::Serialize(
            serialize,
            state.ptr.as_ptr(),
            &mut bytes,
        ))?;
        self.finish(F, raw)?;
        Ok(bytes)
    }

    /// fmi2DeSerializeFMUstate: a new state from bytes of [`Instance::serialize_fmu_state`].
    pub fn deserialize_fmu_state(&mut self, bytes: &[u8]) -> Result<FmuState> {
        const F: &str = "fmi2DeSerializeFMUstate";
        let deserialize = self.serialize_api(F)?.deserialize;
        let ready = self.begin(F, allowed::FMU_STATE)?;
        // NULL: a new state.
        let mut state: Fmi2FmuState = std::ptr::null_mut();
        let raw = ready.call(Call::DeSerialize(deserialize, bytes, &mut state))?;
        self.finish(F, raw)?;
        let ptr = NonNull::new(state)
            .ok_or_else(|| self.invalid(F, "the FMU returned fmi2OK and a NULL state".into()))?;
        self.fmu_states.push(ptr);
        Ok(FmuState {
            ptr,
            owner: self.owner_id(),
        })
    }
}

/// fmi2True or fmi2False.
fn fmi2_boolean(b: bool) -> ffi::Fmi2Boolean {
    if b {
        ffi::FMI2_TRUE
    } else {
        ffi::FMI2_FALSE
    }
}

/// Pointers to C strings borrowed for `'a`: each is valid and NUL-terminated while this lives.
struct CStrs<'a> {
    pointers: Vec<ffi::Fmi2String>,
    _strings: PhantomData<&'a [CString]>,
}

impl<'a> CStrs<'a> {
    fn new(strings: &'a [CString]) -> CStrs<'a> {
        CStrs {
            pointers: strings.iter().map(|c| c.as_ptr()).collect(),
            _strings: PhantomData,
        }
    }
}

/// One FMI 2.0 call on an instance's component: the function (a field of the table resolved at
/// load, `Shared::api`, typed by its FMI 2.0 prototype) and its other arguments in safe form:
/// an array is a slice (its pointer and its length go together), an out-value a `&mut`, an
/// array of C strings a [`CStrs`]. [`Ready::call`] makes the C call.
enum Call<'a> {
    /// fmi2EnterInitializationMode, fmi2ExitInitializationMode, fmi2Terminate, fmi2Reset,
    /// fmi2CancelStep.
    Component(ffi::ComponentFn),
    /// fmi2SetDebugLogging(loggingOn, categories); no category is passed as (0, NULL).
    SetDebugLogging(ffi::SetDebugLoggingFn, ffi::Fmi2Boolean, &'a CStrs<'a>),
    /// fmi2SetupExperiment(toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime).
    SetupExperiment(
        ffi::SetupExperimentFn,
        ffi::Fmi2Boolean,
        f64,
        f64,
        ffi::Fmi2Boolean,
        f64,
    ),
    /// fmi2DoStep(currentCommunicationPoint, communicationStepSize,
    /// noSetFMUStatePriorToCurrentPoint).
    DoStep(ffi::DoStepFn, f64, f64, ffi::Fmi2Boolean),
    /// fmi2SetReal(vr, value).
    SetReal(ffi::SetFn<f64>, &'a [ValueReference], &'a [f64]),
    /// fmi2GetReal(vr, value).
    GetReal(ffi::GetFn<f64>, &'a [ValueReference], &'a mut [f64]),
    /// fmi2SetInteger or fmi2SetBoolean (fmi2Boolean is an int too) (vr, value).
    SetInt(ffi::SetFn<c_int>, &'a [ValueReference], &'a [c_int]),
    /// fmi2GetInteger or fmi2GetBoolean (vr, value).
    GetInt(ffi::GetFn<c_int>, &'a [ValueReference], &'a mut [c_int]),
    /// fmi2SetString(vr, value).
    SetString(
        ffi::SetFn<ffi::Fmi2String>,
        &'a [ValueReference],
        &'a CStrs<'a>,
    ),
    /// fmi2GetString(vr, value): the FMU writes its own pointers.
    GetString(
        ffi::GetFn<ffi::Fmi2String>,
        &'a [ValueReference],
        &'a mut [ffi::Fmi2String],
    ),
    /// fmi2GetDirectionalDerivative(vUnknown_ref, vKnown_ref, dvKnown, dvUnknown).
    DirectionalDerivative(
        ffi::DirectionalDerivativeFn,
        &'a [ValueReference],
        &'a [ValueReference],
        &'a [f64],
        &'a mut [f64],
    ),
    /// fmi2SetRealInputDerivatives(vr, order, value).
    SetRealInputDerivatives(
        ffi::SetRealInputDerivativesFn,
        &'a [ValueReference],
        &'a [c_int],
        &'a [f64],
    ),
    /// fmi2GetRealOutputDerivatives(vr, order, value).
    GetRealOutputDerivatives(
        ffi::GetRealOutputDerivativesFn,
        &'a [ValueReference],
        &'a [c_int],
        &'a mut [f64],
    ),
    /// fmi2GetRealStatus(kind, value).
    RealStatus(ffi::StatusFn<f64>, ffi::Fmi2StatusKind, &'a mut f64),
    /// fmi2GetStatus (fmi2Status is an int), fmi2GetIntegerStatus or fmi2GetBooleanStatus
    /// (kind, value).
    IntStatus(ffi::StatusFn<c_int>, ffi::Fmi2StatusKind, &'a mut c_int),
    /// fmi2GetStringStatus(kind, value): the FMU writes its own pointer.
    StringStatus(
        ffi::StatusFn<ffi::Fmi2String>,
        ffi::Fmi2StatusKind,
        &'a mut ffi::Fmi2String,
    ),
    /// fmi2GetFMUstate or fmi2FreeFMUstate (FMUstate*): NULL or a state of this instance.
    GetFmuState(ffi::GetFmuStateFn, &'a mut Fmi2FmuState),
    /// fmi2SetFMUstate(FMUstate): a state of this instance.
    SetFmuState(ffi::SetFmuStateFn, Fmi2FmuState),
    /// fmi2SerializedFMUstateSize(FMUstate, size): a state of this instance.
    SerializedSize(ffi::SerializedSizeFn, Fmi2FmuState, &'a mut usize),
    /// fmi2SerializeFMUstate(FMUstate, serializedState, size): a state of this instance.
    Serialize(ffi::SerializeFn, Fmi2FmuState, &'a mut [u8]),
    /// fmi2DeSerializeFMUstate(serializedState, size, FMUstate*): NULL (a new state).
    DeSerialize(ffi::DeSerializeFn, &'a [u8], &'a mut Fmi2FmuState),
}

impl Call<'_> {
    /// Where one count goes with several arrays: the first (count, array length) that differ.
    fn mismatch(&self) -> Option<(usize, usize)> {
        let differ = |count: usize, len: usize| (count != len).then_some((count, len));
        match self {
            Call::SetReal(_, vrs, values) => differ(vrs.len(), values.len()),
            Call::GetReal(_, vrs, values) => differ(vrs.len(), values.len()),
            Call::SetInt(_, vrs, values) => differ(vrs.len(), values.len()),
            Call::GetInt(_, vrs, values) => differ(vrs.len(), values.len()),
            Call::SetString(_, vrs, values) => differ(vrs.len(), values.pointers.len()),
            Call::GetString(_, vrs, values) => differ(vrs.len(), values.len()),
            Call::DirectionalDerivative(_, unknowns, knowns, seed, out) => {
                differ(knowns.len(), seed.len()).or_else(|| differ(unknowns.len(), out.len()))
            }
            Call::SetRealInputDerivatives(_, vrs, orders, values) => {
                differ(vrs.len(), orders.len()).or_else(|| differ(vrs.len(), values.len()))
            }
            Call::GetRealOutputDerivatives(_, vrs, orders, values) => {
                differ(vrs.len(), orders.len()).or_else(|| differ(vrs.len(), values.len()))
            }
            Call::Component(..)
            | Call::SetDebugLogging(..)
            | Call::SetupExperiment(..)
            | Call::DoStep(..)
            | Call::RealStatus(..)
            | Call::IntStatus(..)
            | Call::StringStatus(..)
            | Call::GetFmuState(..)
            | Call::SetFmuState(..)
            | Call::SerializedSize(..)
            | Call::Serialize(..)
            | Call::DeSerialize(..) => None,
        }
    }
}

/// A call the FMI 2.0 state machine allows now. Only [`Instance::begin`] makes one, after the
/// state check; it borrows the instance, so neither the state (changed only through `&mut`)
/// nor the component (freed only in Drop) can change while it lives.
struct Ready<'a> {
    instance: &'a Instance,
    function: &'static str,
}

impl Ready<'_> {
    /// The FFI call of every FMU function taking the instance's component: `call` on it, and
    /// the raw fmi2Status back (mapped by the caller: `Instance::finish` or its own rule).
    /// Refuses, as `Instance::same_length` does, a count that does not fit every array it goes
    /// with (the wrappers refuse those first, in their own order, so this never fires there).
    fn call(&self, call: Call<'_>) -> Result<Fmi2Status> {
        if let Some((count, len)) = call.mismatch() {
            self.instance.same_length(self.function, count, len)?;
        }
        let c = self.instance.component();
        // SAFETY: the one FFI call on a component. Every arm is sound because:
        // - state: `self` exists, so `Instance::begin` found `self.function` allowed in the
        //   instance's state, and `self` borrows the instance, so the state is unchanged since;
        // - function: each `Call` holds a field of `Shared::api`, the FMU's export of that name
        //   resolved at load (`Api::resolve`), typed by its FMI 2.0 prototype, and its arm passes
        //   exactly that prototype's arguments;
        // - component: `c` is the non-NULL pointer fmi2Instantiate returned for this instance,
        //   freed only in Drop (ruled out by the borrow); calls on it never overlap (Instance is
        //   not Sync, and every wrapper takes `&mut self`);
        // - callbacks: the callback struct, the strings and the LogEnv the FMU may use are pinned
        //   in `Instance::pinned` until after fmi2FreeInstance;
        // - arrays: each pointer comes from a slice (or `CStrs`, pointers into CStrings) borrowed
        //   for the call, shared where the FMU reads and `&mut` where it writes, with that
        //   slice's own length as its count; a count that goes with several arrays fits each of
        //   them (`mismatch` above); fmi2Byte (char) has the size and alignment of u8;
        // - FMU states: NULL (asking for a new one) or a state of this instance not freed yet, as
        //   the wrappers check (`Instance::check_owner`; free_fmu_state consumes its handle).
        let raw = unsafe {
            match call {
                Call::Component(f) => f(c),
                Call::SetDebugLogging(f, logging_on, categories) => {
                    let p = &categories.pointers;
                    let array = if p.is_empty() {
                        std::ptr::null()
                    } else {
                        p.as_ptr()
                    };
                    f(c, logging_on, p.len(), array)
                }
                Call::SetupExperiment(
                    f,
                    tolerance_defined,
                    tolerance,
                    start,
                    stop_defined,
                    stop,
                ) => f(c, tolerance_defined, tolerance, start, stop_defined, stop),
                Call::DoStep(f, t, h, no_prior) => f(c, t, h, no_prior),
                Call::SetReal(f, vrs, values) => f(c, vrs.as_ptr(), vrs.len(), values.as_ptr()),
                Call::GetReal(f, vrs, values) => f(c, vrs.as_ptr(), vrs.len(), values.as_mut_ptr()),
                Call::SetInt(f, vrs, values) => f(c, vrs.as_ptr(), vrs.len(), values.as_ptr()),
                Call::GetInt(f, vrs, values) => f(c, vrs.as_ptr(), vrs.len(), values.as_mut_ptr()),
                Call::SetString(f, vrs, values) => {
                    f(c, vrs.as_ptr(), vrs.len(), values.pointers.as_ptr())
                }
                Call::GetString(f, vrs, values) => {
                    f(c, vrs.as_ptr(), vrs.len(), values.as_mut_ptr())
                }
                Call::DirectionalDerivative(f, unknowns, knowns, seed, out) => f(
                    c,
                    unknowns.as_ptr(),
                    unknowns.len(),
                    knowns.as_ptr(),
                    knowns.len(),
                    seed.as_ptr(),
                    out.as_mut_ptr(),
                ),
                Call::SetRealInputDerivatives(f, vrs, orders, values) => {
                    f(c, vrs.as_ptr(), vrs.len(), orders.as_ptr(), values.as_ptr())
                }
                Call::GetRealOutputDerivatives(f, vrs, orders, values) => f(
                    c,
                    vrs.as_ptr(),
                    vrs.len(),
                    orders.as_ptr(),
                    values.as_mut_ptr(),
                ),
                Call::RealStatus(f, kind, value) => f(c, kind, value),
                Call::IntStatus(f, kind, value) => f(c, kind, value),
                Call::StringStatus(f, kind, value) => f(c, kind, value),
                Call::GetFmuState(f, state) => f(c, state),
                Call::SetFmuState(f, state) => f(c, state),
                Call::SerializedSize(f, state, size) => f(c, state, size),
                Call::Serialize(f, state, bytes) => {
                    f(c, state, bytes.as_mut_ptr().cast(), bytes.len())
                }
                Call::DeSerialize(f, bytes, state) => {
                    f(c, bytes.as_ptr().cast(), bytes.len(), state)
                }
            }
        };
        Ok(raw)
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        if self.state == InstanceState::Fatal {
            // After fmi2Fatal the standard allows no further call, not even fmi2FreeInstance: the
            // instance is leaked, with what it may still point to (the pinned data, and the
            // library, which is never unloaded: one reference to it is leaked too).
            std::mem::forget(Arc::clone(&self.shared));
            self.shared.live_instances.fetch_sub(1, Ordering::AcqRel);
            return;
        }
        if let Some(state_api) = &self.shared.api.state {
            for s in self.fmu_states.drain(..) {
                let mut p = s.as_ptr();
                // SAFETY: the component is live, the state is one of its own not yet freed.
                unsafe {
                    (state_api.free)(self.component.as_ptr(), &mut p);
                }
            }
        }
        // SAFETY: the component is live and freed exactly once, here; what it may point into
        // (the pinned data) is dropped only after this call.
        unsafe {
            (self.shared.api.free_instance)(self.component.as_ptr());
        }
        // SAFETY: dropped exactly once, here, after fmi2FreeInstance: the FMU no longer uses it.
        unsafe {
            ManuallyDrop::drop(&mut self.pinned);
        }
        self.shared.live_instances.fetch_sub(1, Ordering::AcqRel);
    }
}
