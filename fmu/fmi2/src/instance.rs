//! One FMU instance: the model plus what the layer keeps about it (state, time, logger,
//! value-reference routing). Everything here is safe Rust; `api` turns C pointers into the
//! references and slices used here.

use std::ffi::CStr;
use std::fmt;
use std::path::PathBuf;

use crate::ffi::*;
use crate::logging::{Category, Logger};
use crate::model::*;
use crate::state_blob::{self, StateError, StateReader, StateWriter};
use crate::state_machine::{next_state, Function, State};

/// Value references must stay below this bound: routing uses dense tables indexed by them, so a
/// lookup in the fmi2Get/SetXXX hot path is one bounds check and one load.
pub const MAX_VALUE_REFERENCE: u32 = 1 << 16;
const NO_VARIABLE: u32 = u32::MAX;

/// Marks live instances and snapshots, so a stale or foreign pointer is caught (when the memory
/// still reads as something) instead of being used.
pub(crate) const INSTANCE_MAGIC: u64 = 0x464d_4932_494e_5354; // "FMI2INST"
pub(crate) const SNAPSHOT_MAGIC: u64 = 0x464d_4932_534e_4150; // "FMI2SNAP"
pub(crate) const DEAD_MAGIC: u64 = 0xdead_dead_dead_dead;

/// Per base type, value reference -> index into the variable table, and in which phases the
/// variable may be set (a bit per [`SetPhase`]), so the fmi2SetXXX loop reads one small entry.
#[derive(Debug, Clone, Default)]
struct Routing {
    tables: [Vec<Route>; 4],
}

#[derive(Debug, Clone, Copy)]
struct Route {
    index: u32,
    settable: u8,
}

const NO_ROUTE: Route = Route {
    index: NO_VARIABLE,
    settable: 0,
};

const PHASES: [SetPhase; 3] = [
    SetPhase::BeforeInitialization,
    SetPhase::Initialization,
    SetPhase::Stepping,
];

fn phase_bit(phase: SetPhase) -> u8 {
    1 << phase as u8
}

impl Routing {
    fn new(vars: &[Variable]) -> Self {
        let mut r = Routing::default();
        for (i, v) in vars.iter().enumerate() {
            let t = &mut r.tables[v.ty.base() as usize];
            let vr = v.value_reference as usize;
            if t.len() <= vr {
                t.resize(vr + 1, NO_ROUTE);
            }
            let settable = PHASES
                .iter()
                .filter(|&&p| v.settable_in(p))
                .fold(0, |m, &p| m | phase_bit(p));
            t[vr] = Route {
                index: i as u32,
                settable,
            };
        }
        r
    }

    #[inline]
    fn lookup(&self, base: BaseType, vr: u32) -> Option<Route> {
        match self.tables[base as usize].get(vr as usize) {
            Some(&r) if r.index != NO_VARIABLE => Some(r),
            _ => None,
        }
    }
}

/// Time and experiment: the layer's part of an FMU state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Clock {
    pub time: f64,
    pub start_time: f64,
    pub stop_time: Option<f64>,
    pub tolerance: Option<f64>,
    pub last_successful_time: f64,
    pub terminate_requested: bool,
}

impl Default for Clock {
    fn default() -> Self {
        Clock {
            time: 0.0,
            start_time: 0.0,
            stop_time: None,
            tolerance: None,
            last_successful_time: 0.0,
            terminate_requested: false,
        }
    }
}

impl Clock {
    fn save(&self, state: State, w: &mut StateWriter) {
        w.put_u8(state as u8);
        w.put_f64(self.time);
        w.put_f64(self.start_time);
        w.put_bool(self.stop_time.is_some());
        w.put_f64(self.stop_time.unwrap_or(0.0));
        w.put_bool(self.tolerance.is_some());
        w.put_f64(self.tolerance.unwrap_or(0.0));
        w.put_f64(self.last_successful_time);
        w.put_bool(self.terminate_requested);
    }

    fn load(r: &mut StateReader<'_>) -> Result<(State, Clock), StateError> {
        let s = r.get_u8()?;
        let state = State::from_u8(s)
            .ok_or_else(|| StateError::Invalid(format!("state machine state {s}")))?;
        let time = r.get_f64()?;
        let start_time = r.get_f64()?;
        let has_stop = r.get_bool()?;
        let stop = r.get_f64()?;
        let has_tol = r.get_bool()?;
        let tol = r.get_f64()?;
        let last_successful_time = r.get_f64()?;
        let terminate_requested = r.get_bool()?;
        if !time.is_finite() || !start_time.is_finite() {
            return Err(StateError::Invalid("non-finite time".into()));
        }
        Ok((
            state,
            Clock {
                time,
                start_time,
                stop_time: has_stop.then_some(stop),
                tolerance: has_tol.then_some(tol),
                last_successful_time,
                terminate_requested,
            },
        ))
    }
}

/// An in-memory FMU state (fmi2GetFMUstate). `repr(C)` keeps the magic and the GUID hash at
/// fixed offsets whatever the model type, so a snapshot of another FMU is recognised before its
/// model part is touched.
#[repr(C)]
pub(crate) struct Snapshot<M> {
    pub magic: u64,
    pub guid_hash: u64,
    pub state: State,
    pub clock: Clock,
    pub model: M,
}

/// The object behind an `fmi2Component`. `repr(C)` with the magic as the first field: the
/// pointer check in `api` reads the first 8 bytes behind a component as a `u64` before it makes
/// any reference, for every model type (checked at compile time).
#[repr(C)]
pub struct Instance<M: Model> {
    /// `INSTANCE_MAGIC` while the instance lives, `DEAD_MAGIC` once it is freed.
    pub(crate) magic: u64,
    pub(crate) logger: Logger,
    pub(crate) state: State,
    /// Set when a call panicked: the model may be half-updated, so nothing may touch it again.
    pub(crate) poisoned: bool,
    pub(crate) guid: String,
    pub(crate) guid_hash: u64,
    resource_dir: Option<PathBuf>,
    variables: Vec<Variable>,
    routing: Routing,
    pub(crate) clock: Clock,
    pub(crate) model: M,
}

impl<M: Model> fmt::Debug for Instance<M> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Instance")
            .field("logger", &self.logger)
            .field("state", &self.state)
            .finish_non_exhaustive()
    }
}

/// Relative tolerance on the communication point: importers compute `t` as `t0 + n*h` or by
/// summing, which differ from `t_prev + h` by a few ulps, never by 1e-9.
const TIME_TOLERANCE: f64 = 1e-9;

fn time_tolerance(t: f64) -> f64 {
    TIME_TOLERANCE * t.abs().max(1.0)
}

impl<M: Model> Instance<M> {
    /// The layout the pointer checks in `api` read before they make a reference: the instance's
    /// magic at offset 0, a snapshot's magic at 0 and its GUID hash at 8. Evaluated when `new`
    /// is compiled for a model type, so a layout that breaks them fails the build.
    const LAYOUT: () = {
        assert!(std::mem::offset_of!(Instance<M>, magic) == 0);
        assert!(std::mem::offset_of!(Snapshot<M>, magic) == 0);
        assert!(std::mem::offset_of!(Snapshot<M>, guid_hash) == 8);
    };

    pub(crate) fn new(
        logger: Logger,
        guid: String,
        resource_dir: Option<PathBuf>,
    ) -> Result<Self, (Logger, String)> {
        let () = Self::LAYOUT;
        let desc = M::description();
        let ctx = InstantiateContext {
            instance_name: logger.instance_name().to_str().unwrap_or_default(),
            resource_dir: resource_dir.as_deref(),
        };
        let model = match M::instantiate(&ctx) {
            Ok(m) => m,
            Err(e) => return Err((logger, e)),
        };
        let routing = Routing::new(&desc.variables);
        let guid_hash = state_blob::fnv1a64(guid.as_bytes());
        Ok(Instance {
            magic: INSTANCE_MAGIC,
            logger,
            state: State::Instantiated,
            poisoned: false,
            guid,
            guid_hash,
            resource_dir,
            variables: desc.variables,
            routing,
            clock: Clock::default(),
            model,
        })
    }

    /// Logs a refused call with the function's name and returns fmi2Error.
    pub(crate) fn refuse(&self, f: Function, args: fmt::Arguments<'_>) -> fmi2Status {
        self.logger.log(
            fmi2Error,
            Category::StatusError,
            format_args!("{}: {}", f.c_name(), args),
        );
        fmi2Error
    }

    pub(crate) fn trace(&self, f: Function, args: fmt::Arguments<'_>) {
        if self.logger.enabled(Category::FmiCalls) {
            self.logger.log(
                fmi2OK,
                Category::FmiCalls,
                format_args!("{}({})", f.c_name(), args),
            );
        }
    }

    /// The state-machine check every call starts with.
    pub(crate) fn check_call(&self, f: Function) -> Result<(), fmi2Status> {
        if self.poisoned {
            return Err(self.refuse(
                f,
                format_args!("the instance is unusable after an internal panic in an earlier call; only fmi2FreeInstance is possible"),
            ));
        }
        if !f.allowed_in(self.state) {
            return Err(self.refuse(f, format_args!("not allowed in state {}", self.state)));
        }
        Ok(())
    }

    pub(crate) fn set_debug_logging(&mut self, on: bool, categories: &[&CStr]) -> fmi2Status {
        if categories.is_empty() {
            self.logger.set_all(on);
            return fmi2OK;
        }
        let mut status = fmi2OK;
        for name in categories {
            match Category::from_name(name.to_bytes()) {
                Some(c) => self.logger.set_enabled(c, on),
                None => {
                    status = self.refuse(
                        Function::SetDebugLogging,
                        format_args!("unknown log category '{}'", name.to_string_lossy()),
                    )
                }
            }
        }
        status
    }

    pub(crate) fn setup_experiment(
        &mut self,
        tolerance: Option<f64>,
        start: f64,
        stop: Option<f64>,
    ) -> fmi2Status {
        let f = Function::SetupExperiment;
        if !start.is_finite() {
            return self.refuse(f, format_args!("startTime {start} is not finite"));
        }
        if let Some(stop) = stop {
            if stop.is_nan() || stop < start {
                return self.refuse(
                    f,
                    format_args!("stopTime {stop} is before startTime {start}"),
                );
            }
        }
        self.clock.start_time = start;
        self.clock.time = start;
        self.clock.last_successful_time = start;
        self.clock.stop_time = stop;
        self.clock.tolerance = tolerance;
        fmi2OK
    }

    pub(crate) fn enter_initialization_mode(&mut self) -> fmi2Status {
        self.state = next_state(Function::EnterInitializationMode, self.state);
        fmi2OK
    }

    pub(crate) fn exit_initialization_mode(&mut self) -> fmi2Status {
        let f = Function::ExitInitializationMode;
        match self
            .model
            .exit_initialization_mode(self.clock.start_time, &self.logger)
        {
            Ok(()) => {
                self.clock.time = self.clock.start_time;
                self.clock.last_successful_time = self.clock.start_time;
                self.state = next_state(f, self.state);
                fmi2OK
            }
            Err(e) => self.refuse(f, format_args!("{e}")),
        }
    }

    pub(crate) fn terminate(&mut self) -> fmi2Status {
        self.state = next_state(Function::Terminate, self.state);
        fmi2OK
    }

    pub(crate) fn reset(&mut self) -> fmi2Status {
        let f = Function::Reset;
        let ctx = InstantiateContext {
            instance_name: self.logger.instance_name().to_str().unwrap_or_default(),
            resource_dir: self.resource_dir.as_deref(),
        };
        match M::instantiate(&ctx) {
            Ok(m) => {
                self.model = m;
                self.clock = Clock::default();
                self.state = next_state(f, self.state);
                fmi2OK
            }
            Err(e) => self.refuse(f, format_args!("{e}")),
        }
    }

    fn set_phase(&self) -> SetPhase {
        match self.state {
            State::Instantiated => SetPhase::BeforeInitialization,
            State::InitializationMode => SetPhase::Initialization,
            _ => SetPhase::Stepping,
        }
    }

    /// Routes a value reference of `base` to its variable, or logs why not.
    #[inline]
    fn route(&self, f: Function, base: BaseType, vr: u32) -> Result<Route, fmi2Status> {
        match self.routing.lookup(base, vr) {
            Some(r) => Ok(r),
            None => Err(self.unknown_value_reference(f, base, vr)),
        }
    }

    /// A variable refused by fmi2SetXXX in this phase: the cold path of [`Instance::set_values`].
    #[cold]
    #[inline(never)]
    fn not_settable(&self, f: Function, index: u32) -> fmi2Status {
        let v = &self.variables[index as usize];
        self.refuse(
            f,
            format_args!(
                "variable '{}' ({:?}, {:?}) cannot be set in state {}",
                v.name, v.causality, v.variability, self.state
            ),
        )
    }

    /// The cold path of [`Instance::route`], kept out of the fmi2Get/SetXXX loops.
    #[cold]
    #[inline(never)]
    fn unknown_value_reference(&self, f: Function, base: BaseType, vr: u32) -> fmi2Status {
        self.refuse(
            f,
            format_args!("no {base:?} variable has value reference {vr}"),
        )
    }

    /// The shared loop of every fmi2SetXXX: route, check settability, call the model. A refused
    /// value is logged with the variable's name; the others of the same call are still applied.
    pub(crate) fn set_values<T: Copy + fmt::Debug>(
        &mut self,
        f: Function,
        base: BaseType,
        vrs: &[u32],
        values: &[T],
        mut set: impl FnMut(&mut M, u32, T) -> ModelResult,
    ) -> fmi2Status {
        let phase = phase_bit(self.set_phase());
        let mut status = fmi2OK;
        for (&vr, &value) in vrs.iter().zip(values) {
            let route = match self.route(f, base, vr) {
                Ok(r) => r,
                Err(s) => {
                    status = s;
                    continue;
                }
            };
            if route.settable & phase == 0 {
                status = self.not_settable(f, route.index);
                continue;
            }
            if let Err(e) = set(&mut self.model, vr, value) {
                status = self.value_refused(f, route.index, &value, &e);
            }
        }
        status
    }

    /// A value the model refused: the cold path of [`Instance::set_values`].
    #[cold]
    #[inline(never)]
    fn value_refused(
        &self,
        f: Function,
        index: u32,
        value: &dyn fmt::Debug,
        e: &str,
    ) -> fmi2Status {
        let name = self.variables[index as usize].name;
        self.refuse(f, format_args!("'{name}' = {value:?} refused: {e}"))
    }

    /// The shared loop of every fmi2GetXXX.
    pub(crate) fn get_values<T>(
        &self,
        f: Function,
        base: BaseType,
        vrs: &[u32],
        values: &mut [T],
        get: impl Fn(&M, u32) -> T,
    ) -> fmi2Status {
        let mut status = fmi2OK;
        for (&vr, out) in vrs.iter().zip(values) {
            match self.route(f, base, vr) {
                Ok(_) => *out = get(&self.model, vr),
                Err(s) => status = s,
            }
        }
        status
    }

    pub(crate) fn do_step(&mut self, t: f64, h: f64) -> fmi2Status {
        let f = Function::DoStep;
        if !(h > 0.0 && h.is_finite()) {
            return self.refuse(
                f,
                format_args!("communicationStepSize {h} must be finite and > 0"),
            );
        }
        if !t.is_finite() || (t - self.clock.time).abs() > time_tolerance(self.clock.time) {
            return self.refuse(
                f,
                format_args!(
                    "currentCommunicationPoint {t} is not the FMU's current time {}",
                    self.clock.time
                ),
            );
        }
        // Continue from the FMU's own time, so that rounding differences do not accumulate.
        let t = self.clock.time;
        if let Some(stop) = self.clock.stop_time {
            if t + h > stop + time_tolerance(stop) {
                return self.refuse(
                    f,
                    format_args!("step to {} goes beyond the stopTime {stop}", t + h),
                );
            }
        }
        match self.model.do_step(t, h, &self.logger) {
            Ok(end) => {
                self.clock.time = t + h;
                self.clock.last_successful_time = self.clock.time;
                if end == StepEnd::Terminate {
                    self.clock.terminate_requested = true;
                    self.state = State::StepFailed;
                    self.logger.log(
                        fmi2Discard,
                        Category::StatusDiscard,
                        format_args!(
                            "fmi2DoStep: the model requests the end of the simulation at t = {}",
                            self.clock.time
                        ),
                    );
                    return fmi2Discard;
                }
                if end == StepEnd::Warning {
                    return fmi2Warning;
                }
                fmi2OK
            }
            Err(e) => self.refuse(
                f,
                format_args!("step from t = {t} with h = {h} failed: {e}"),
            ),
        }
    }

    pub(crate) fn real_status(&self, kind: fmi2StatusKind) -> Result<f64, fmi2Status> {
        match kind {
            k if k == fmi2LastSuccessfulTime => Ok(self.clock.last_successful_time),
            _ => Err(self.discard_status(Function::GetRealStatus, kind)),
        }
    }

    pub(crate) fn boolean_status(&self, kind: fmi2StatusKind) -> Result<bool, fmi2Status> {
        match kind {
            k if k == fmi2Terminated => Ok(self.clock.terminate_requested),
            _ => Err(self.discard_status(Function::GetBooleanStatus, kind)),
        }
    }

    pub(crate) fn discard_status(&self, f: Function, kind: fmi2StatusKind) -> fmi2Status {
        self.logger.log(
            fmi2Discard,
            Category::StatusDiscard,
            format_args!(
                "{}: status kind {kind} is not available (steps are synchronous)",
                f.c_name()
            ),
        );
        fmi2Discard
    }

    pub(crate) fn unsupported(&self, f: Function, what: &str) -> fmi2Status {
        self.refuse(
            f,
            format_args!(
                "not supported: {what} (see the capability flags in modelDescription.xml)"
            ),
        )
    }

    // ---- FMU states ----------------------------------------------------------------------

    pub(crate) fn snapshot(&self) -> Snapshot<M> {
        Snapshot {
            magic: SNAPSHOT_MAGIC,
            guid_hash: self.guid_hash,
            state: self.state,
            clock: self.clock,
            model: self.model.clone(),
        }
    }

    pub(crate) fn update_snapshot(&self, s: &mut Snapshot<M>) {
        s.state = self.state;
        s.clock = self.clock;
        s.model.clone_from(&self.model);
    }

    pub(crate) fn restore(&mut self, s: &Snapshot<M>) {
        self.state = s.state;
        self.clock = s.clock;
        self.model.clone_from(&s.model);
    }

    pub(crate) fn serialize(&self, s: &Snapshot<M>) -> Vec<u8> {
        let mut layer = StateWriter::new();
        s.clock.save(s.state, &mut layer);
        let mut model = StateWriter::new();
        s.model.save_state(&mut model);
        state_blob::encode(
            &self.guid,
            M::STATE_VERSION,
            &layer.into_bytes(),
            &model.into_bytes(),
        )
    }

    /// Decodes a blob into a new snapshot; nothing of the instance changes on failure.
    pub(crate) fn deserialize(&self, blob: &[u8]) -> Result<Snapshot<M>, StateError> {
        let parts = state_blob::decode(blob, &self.guid, M::STATE_VERSION)?;
        let mut r = StateReader::new(parts.layer);
        let (state, clock) = Clock::load(&mut r)?;
        r.finish()?;
        let mut model = self.model.clone();
        let mut r = StateReader::new(parts.model);
        model.load_state(&mut r)?;
        r.finish()?;
        Ok(Snapshot {
            magic: SNAPSHOT_MAGIC,
            guid_hash: self.guid_hash,
            state,
            clock,
            model,
        })
    }
}
