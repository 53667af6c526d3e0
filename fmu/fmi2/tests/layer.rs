//! The layer through its real C ABI, with a small test model: the exports are `include!`d here
//! exactly as a model's cdylib does, and called as an importer would.

mod support {
    pub mod logger;
}

use std::ffi::{c_char, CStr, CString};
use std::ptr::{null, null_mut};

use fmi2_export::ffi::*;
use fmi2_export::*;
use support::logger::Env;

/// y' = k * u, plus knobs to provoke the layer's error paths.
#[derive(Clone, Debug, Default)]
pub struct Integrator {
    u: f64,
    k: f64,
    y: f64,
    /// Integer parameter: 1 = panic in the next step, 2 = request termination, 3 = complete the
    /// step with a warning.
    trap: i32,
    enabled: bool,
    label: CString,
}

const VR_U: u32 = 0;
const VR_K: u32 = 1;
const VR_Y: u32 = 2;
const VR_TRAP: u32 = 0;
const VR_ENABLED: u32 = 0;
const VR_LABEL: u32 = 0;

impl Model for Integrator {
    fn description() -> ModelDescription {
        ModelDescription {
            model_name: "Integrator",
            model_identifier: "Integrator",
            description: "Test model of the FMI layer: y' = k u",
            author: "test",
            version: "1",
            copyright: "none",
            license: "MIT",
            units: vec![
                Unit::mechanical("m", 0, 1, 0, 0),
                Unit::mechanical("1/s", 0, 0, -1, 0),
                Unit::mechanical("m/s", 0, 1, -1, 0),
            ],
            variables: vec![
                Variable::real_input("u", VR_U, "m", 0.0, "input 100% of the time"),
                Variable::real_parameter("k", VR_K, "1/s", 2.0, "gain"),
                Variable::real_output("y", VR_Y, "m", "integral of k u"),
                Variable::integer_parameter(
                    "trap",
                    VR_TRAP,
                    0,
                    0,
                    3,
                    "1: panic in the next step, 2: ask to terminate, 3: step with a warning",
                ),
                Variable::boolean_parameter("enabled", VR_ENABLED, true, "integrate at all"),
                Variable {
                    name: "label",
                    value_reference: VR_LABEL,
                    description: "a string parameter",
                    causality: Causality::Parameter,
                    variability: Variability::Fixed,
                    initial: Some(Initial::Exact),
                    ty: VarType::String {
                        start: Some("none"),
                    },
                    dependencies: Dependencies::Unknown,
                },
            ],
            default_experiment: Some(DefaultExperiment {
                start_time: 0.0,
                stop_time: 1.0,
                step_size: 0.01,
                tolerance: None,
            }),
        }
    }

    fn instantiate(_ctx: &InstantiateContext<'_>) -> ModelResult<Self> {
        Ok(Integrator {
            k: 2.0,
            enabled: true,
            label: c"none".into(),
            ..Default::default()
        })
    }

    fn exit_initialization_mode(&mut self, _t: f64, _log: &Logger) -> ModelResult {
        if self.k > 100.0 {
            return Err(format!("parameter 'k' = {} is above 100", self.k));
        }
        Ok(())
    }

    fn do_step(&mut self, t: f64, h: f64, log: &Logger) -> ModelResult<StepEnd> {
        match self.trap {
            1 => panic!("trap 100% sprung"),
            2 => return Ok(StepEnd::Terminate),
            _ => {}
        }
        if self.enabled {
            self.y += self.k * self.u * h;
        }
        if self.trap == 3 {
            log.warning(format_args!("t = {t}: y = {} is 100% odd", self.y));
            return Ok(StepEnd::Warning);
        }
        Ok(StepEnd::Continue)
    }

    fn get_real(&self, vr: u32) -> f64 {
        match vr {
            VR_U => self.u,
            VR_K => self.k,
            _ => self.y,
        }
    }

    fn set_real(&mut self, vr: u32, value: f64) -> ModelResult {
        if !value.is_finite() {
            return Err("not finite".into());
        }
        match vr {
            VR_U => self.u = value,
            _ => self.k = value,
        }
        Ok(())
    }

    fn get_integer(&self, _vr: u32) -> i32 {
        self.trap
    }
    fn set_integer(&mut self, _vr: u32, value: i32) -> ModelResult {
        self.trap = value;
        Ok(())
    }
    fn get_boolean(&self, _vr: u32) -> bool {
        self.enabled
    }
    fn set_boolean(&mut self, _vr: u32, value: bool) -> ModelResult {
        self.enabled = value;
        Ok(())
    }
    fn get_string(&self, _vr: u32) -> &CStr {
        &self.label
    }
    fn set_string(&mut self, _vr: u32, value: &CStr) -> ModelResult {
        self.label = value.to_owned();
        Ok(())
    }

    const STATE_VERSION: u32 = 1;
    fn save_state(&self, w: &mut StateWriter) {
        w.put_f64s(&[self.u, self.k, self.y]);
        w.put_i32(self.trap);
        w.put_bool(self.enabled);
        w.put_bytes(self.label.as_bytes());
    }
    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), StateError> {
        let mut v = [0.0; 3];
        r.get_f64s(&mut v)?;
        [self.u, self.k, self.y] = v;
        self.trap = r.get_i32()?;
        self.enabled = r.get_bool()?;
        self.label =
            CString::new(r.get_bytes()?).map_err(|e| StateError::Invalid(e.to_string()))?;
        Ok(())
    }
}

#[allow(non_snake_case, dead_code)]
mod exports {
    type Model = super::Integrator;
    include!("../src/exports.rs");
}
use exports::*;

fn guid() -> CString {
    CString::new(xml::guid(&Integrator::description())).unwrap()
}

/// An instance with its logger environment; freed on drop.
struct Fmu {
    c: fmi2Component,
    env: Box<Env>,
}

impl Fmu {
    fn new(name: &str) -> Fmu {
        let mut env = Env::new();
        let cb = env.callbacks();
        let name = CString::new(name).unwrap();
        // SAFETY: valid strings and callbacks (test importer).
        let c = unsafe {
            fmi2Instantiate(
                name.as_ptr(),
                fmi2CoSimulation,
                guid().as_ptr(),
                null(),
                &cb,
                0,
                0,
            )
        };
        assert!(!c.is_null(), "instantiate failed: {}", env.dump());
        Fmu { c, env }
    }

    fn initialized(name: &str) -> Fmu {
        let f = Fmu::new(name);
        // SAFETY: live instance.
        unsafe {
            assert_eq!(fmi2SetupExperiment(f.c, 0, 0.0, 0.0, 0, 0.0), fmi2OK);
            assert_eq!(fmi2EnterInitializationMode(f.c), fmi2OK);
            assert_eq!(fmi2ExitInitializationMode(f.c), fmi2OK);
        }
        f
    }

    fn set_real(&self, vr: u32, v: f64) -> fmi2Status {
        // SAFETY: live instance, one-element arrays.
        unsafe { fmi2SetReal(self.c, &vr, 1, &v) }
    }

    fn get_real(&self, vr: u32) -> (fmi2Status, f64) {
        let mut v = f64::NAN;
        // SAFETY: live instance, one-element arrays.
        let s = unsafe { fmi2GetReal(self.c, &vr, 1, &mut v) };
        (s, v)
    }

    fn step(&self, t: f64, h: f64) -> fmi2Status {
        // SAFETY: live instance.
        unsafe { fmi2DoStep(self.c, t, h, 1) }
    }
}

impl Drop for Fmu {
    fn drop(&mut self) {
        // SAFETY: live instance, freed once.
        unsafe { fmi2FreeInstance(self.c) }
    }
}

#[test]
fn version_and_platform() {
    // SAFETY: static strings.
    unsafe {
        assert_eq!(CStr::from_ptr(fmi2GetVersion()), c"2.0");
        assert_eq!(CStr::from_ptr(fmi2GetTypesPlatform()), c"default");
    }
}

#[test]
fn a_simulation_runs_and_integrates() {
    let f = Fmu::initialized("a");
    assert_eq!(f.set_real(VR_U, 1.0), fmi2OK);
    let mut t = 0.0;
    for h in [0.1, 0.05, 0.25, 0.1] {
        assert_eq!(f.step(t, h), fmi2OK);
        t += h;
    }
    let (s, y) = f.get_real(VR_Y);
    assert_eq!(s, fmi2OK);
    assert!((y - 2.0 * 0.5).abs() < 1e-12, "y = {y}");
    let mut last = 0.0;
    // SAFETY: live instance.
    unsafe {
        assert_eq!(
            fmi2GetRealStatus(f.c, fmi2LastSuccessfulTime, &mut last),
            fmi2OK
        );
        let mut term = 1;
        assert_eq!(fmi2GetBooleanStatus(f.c, fmi2Terminated, &mut term), fmi2OK);
        assert_eq!(term, 0);
        let mut st = 0;
        assert_eq!(fmi2GetStatus(f.c, fmi2DoStepStatus, &mut st), fmi2Discard);
        let mut i = 0;
        assert_eq!(
            fmi2GetIntegerStatus(f.c, fmi2DoStepStatus, &mut i),
            fmi2Discard
        );
        assert_eq!(
            fmi2GetRealStatus(f.c, fmi2DoStepStatus, &mut last),
            fmi2Discard
        );
        assert_eq!(fmi2Terminate(f.c), fmi2OK);
    }
    assert!((last - 0.5).abs() < 1e-12);
    // Terminate does not free: values are still readable.
    assert_eq!(f.get_real(VR_Y).0, fmi2OK);
}

#[test]
fn communication_point_and_step_size_are_checked() {
    let f = Fmu::initialized("t");
    assert_eq!(f.step(0.0, 0.1), fmi2OK);
    // Within tolerance of 0.1 (as importers compute n*h).
    assert_eq!(f.step(0.1 + 1e-14, 0.1), fmi2OK);
    assert_eq!(f.step(0.5, 0.1), fmi2Error);
    assert!(
        f.env.contains("currentCommunicationPoint 0.5"),
        "{}",
        f.env.dump()
    );
    assert_eq!(f.step(0.2, 0.0), fmi2Error);
    assert_eq!(f.step(0.2, -1.0), fmi2Error);
    assert_eq!(f.step(0.2, f64::NAN), fmi2Error);
    assert_eq!(f.step(0.2, 1e-7), fmi2OK, "any h > 0");
}

#[test]
fn stop_time_is_enforced() {
    let f = Fmu::new("s");
    // SAFETY: live instance.
    unsafe {
        assert_eq!(fmi2SetupExperiment(f.c, 0, 0.0, 0.0, 1, 0.3), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(f.c), fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(f.c), fmi2OK);
    }
    assert_eq!(f.step(0.0, 0.1), fmi2OK);
    assert_eq!(f.step(0.1, 0.1), fmi2OK);
    assert_eq!(
        f.step(0.2, 0.1),
        fmi2OK,
        "reaching the stop time up to rounding is fine"
    );
    assert_eq!(f.step(0.30000000000000004, 0.1), fmi2Error);
}

/// Every instance function, called in every reachable state; the table decides.
#[test]
fn state_machine_table_is_enforced() {
    use fmi2_export::state_machine::{Function, State};
    // States reachable through the API, with a recipe.
    let states = [
        State::Instantiated,
        State::InitializationMode,
        State::StepComplete,
        State::StepFailed,
        State::Terminated,
    ];
    for state in states {
        for f in Function::ALL {
            if f == Function::FreeInstance {
                continue;
            }
            let mut fmu = Fmu::new("sm");
            // SAFETY: live instance throughout.
            unsafe {
                match state {
                    State::Instantiated => {}
                    State::InitializationMode => {
                        assert_eq!(fmi2EnterInitializationMode(fmu.c), fmi2OK)
                    }
                    _ => {
                        assert_eq!(fmi2EnterInitializationMode(fmu.c), fmi2OK);
                        assert_eq!(fmi2ExitInitializationMode(fmu.c), fmi2OK);
                        match state {
                            State::StepFailed => {
                                let vr = VR_TRAP;
                                assert_eq!(
                                    fmi2SetInteger(fmu.c, &vr, 1, &2),
                                    fmi2Error,
                                    "parameter not settable now"
                                );
                                // Reach StepFailed via a state snapshot taken in a terminating step.
                                let other = Fmu::new("helper");
                                assert_eq!(fmi2SetInteger(other.c, &vr, 1, &2), fmi2OK);
                                assert_eq!(fmi2EnterInitializationMode(other.c), fmi2OK);
                                assert_eq!(fmi2ExitInitializationMode(other.c), fmi2OK);
                                assert_eq!(other.step(0.0, 0.1), fmi2Discard);
                                let mut s: fmi2FMUstate = null_mut();
                                assert_eq!(fmi2GetFMUstate(other.c, &mut s), fmi2OK);
                                assert_eq!(fmi2SetFMUstate(fmu.c, s), fmi2OK);
                                assert_eq!(fmi2FreeFMUstate(other.c, &mut s), fmi2OK);
                            }
                            State::Terminated => assert_eq!(fmi2Terminate(fmu.c), fmi2OK),
                            _ => {}
                        }
                    }
                }
                fmu.env.take();
                let status = call(&fmu, f);
                let allowed = f.allowed_in(state);
                let refused_for_state = fmu
                    .env
                    .contains(&format!("{}: not allowed in state {state}", f.c_name()));
                assert_eq!(
                    refused_for_state,
                    !allowed,
                    "{} in {state}: status {status}, log:\n{}",
                    f.c_name(),
                    fmu.env.dump()
                );
                if !allowed {
                    assert_eq!(status, fmi2Error, "{} in {state}", f.c_name());
                }
            }
        }
    }
}

/// Calls `f` with harmless, valid arguments.
unsafe fn call(fmu: &Fmu, f: fmi2_export::state_machine::Function) -> fmi2Status {
    // SAFETY: forwarded; `fmu.c` is a live instance.
    unsafe { call_with(fmu.c, f) }
}

/// Calls `f` on the component `c` with harmless, valid arguments.
unsafe fn call_with(c: fmi2Component, f: fmi2_export::state_machine::Function) -> fmi2Status {
    use fmi2_export::state_machine::Function as F;
    let vr = [VR_U];
    let mut r = [0.0];
    let mut i = [0];
    let mut b = [0];
    let mut s: [fmi2String; 1] = [null()];
    let mut st: fmi2FMUstate = null_mut();
    let mut size = 0usize;
    let label: [fmi2String; 1] = [c"x".as_ptr()];
    // SAFETY: valid arguments for every function.
    unsafe {
        match f {
            F::SetDebugLogging => fmi2SetDebugLogging(c, 1, 0, null()),
            F::FreeInstance => unreachable!(),
            F::SetupExperiment => fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0),
            F::EnterInitializationMode => fmi2EnterInitializationMode(c),
            F::ExitInitializationMode => fmi2ExitInitializationMode(c),
            F::Terminate => fmi2Terminate(c),
            F::Reset => fmi2Reset(c),
            F::GetReal => fmi2GetReal(c, vr.as_ptr(), 1, r.as_mut_ptr()),
            F::GetInteger => fmi2GetInteger(c, vr.as_ptr(), 1, i.as_mut_ptr()),
            F::GetBoolean => fmi2GetBoolean(c, vr.as_ptr(), 1, b.as_mut_ptr()),
            F::GetString => fmi2GetString(c, vr.as_ptr(), 1, s.as_mut_ptr()),
            F::SetReal => fmi2SetReal(c, vr.as_ptr(), 1, r.as_ptr()),
            F::SetInteger => fmi2SetInteger(c, vr.as_ptr(), 1, i.as_ptr()),
            F::SetBoolean => fmi2SetBoolean(c, vr.as_ptr(), 1, b.as_ptr()),
            F::SetString => fmi2SetString(c, vr.as_ptr(), 1, label.as_ptr()),
            F::GetFMUstate => {
                let s1 = fmi2GetFMUstate(c, &mut st);
                fmi2FreeFMUstate(c, &mut st);
                s1
            }
            F::SetFMUstate => fmi2SetFMUstate(c, null_mut()),
            F::FreeFMUstate => fmi2FreeFMUstate(c, &mut st),
            F::SerializedFMUstateSize => fmi2SerializedFMUstateSize(c, null_mut(), &mut size),
            F::SerializeFMUstate => fmi2SerializeFMUstate(c, null_mut(), null_mut(), 0),
            F::DeSerializeFMUstate => fmi2DeSerializeFMUstate(c, null(), 0, &mut st),
            F::GetDirectionalDerivative => {
                fmi2GetDirectionalDerivative(c, null(), 0, null(), 0, null(), null_mut())
            }
            F::SetRealInputDerivatives => fmi2SetRealInputDerivatives(c, null(), 0, null(), null()),
            F::GetRealOutputDerivatives => {
                fmi2GetRealOutputDerivatives(c, null(), 0, null(), null_mut())
            }
            F::DoStep => fmi2DoStep(c, 0.0, 0.1, 0),
            F::CancelStep => fmi2CancelStep(c),
            F::GetStatus => fmi2GetStatus(c, fmi2DoStepStatus, &mut i[0]),
            F::GetRealStatus => fmi2GetRealStatus(c, fmi2LastSuccessfulTime, &mut r[0]),
            F::GetIntegerStatus => fmi2GetIntegerStatus(c, fmi2DoStepStatus, &mut i[0]),
            F::GetBooleanStatus => fmi2GetBooleanStatus(c, fmi2Terminated, &mut b[0]),
            F::GetStringStatus => fmi2GetStringStatus(c, fmi2PendingStatus, &mut s[0]),
        }
    }
}

#[test]
fn reset_returns_to_instantiated_with_start_values() {
    let f = Fmu::initialized("r");
    f.set_real(VR_U, 1.0);
    f.step(0.0, 1.0);
    // SAFETY: live instance.
    unsafe {
        assert_eq!(fmi2Reset(f.c), fmi2OK);
        assert_eq!(
            fmi2DoStep(f.c, 0.0, 0.1, 0),
            fmi2Error,
            "Instantiated again"
        );
        assert_eq!(fmi2EnterInitializationMode(f.c), fmi2OK);
    }
    assert_eq!(f.get_real(VR_Y).1, 0.0);
    assert_eq!(f.get_real(VR_K).1, 2.0);
}

#[test]
fn free_instance_without_terminate_and_null() {
    let f = Fmu::initialized("f");
    f.step(0.0, 0.1);
    drop(f); // frees in StepComplete
    let f = Fmu::new("g");
    drop(f); // frees in Instantiated
             // SAFETY: NULL is accepted and ignored.
    unsafe { fmi2FreeInstance(null_mut()) };
}

/// The first 8 bytes `fmi2FreeInstance` leaves in a freed instance.
const FREED_MAGIC: u64 = 0xdead_dead_dead_dead;
/// What the foreign buffers below hold.
const OTHER_BYTES: u64 = 0x5a5a_5a5a_5a5a_5a5a;

/// Calls every function that takes an instance with `c`, which is none: each returns fmi2Error,
/// and fmi2FreeInstance does nothing.
///
/// # Safety
/// `c` points to at least 8 readable bytes that are not an instance.
unsafe fn every_call_refuses(c: fmi2Component, what: &str) {
    use fmi2_export::state_machine::Function;
    for f in Function::ALL {
        if f != Function::FreeInstance {
            // SAFETY: forwarded; the layer must refuse `c` before it makes a reference.
            let status = unsafe { call_with(c, f) };
            assert_eq!(status, fmi2Error, "{} with {what}", f.c_name());
        }
    }
    // SAFETY: as above; a refused pointer is not freed.
    unsafe { fmi2FreeInstance(c) };
}

/// A heap buffer holding other bytes, a misaligned pointer into it, and the buffer reading as a
/// freed instance: every function refuses them before it makes a reference and writes nothing,
/// and each refusal is one line on stderr naming the function (there is no instance, so no
/// importer logger to report through; NULL is refused silently). Outside Miri the calls run in
/// a child process (this same test with `FMI2_LAYER_CHILD` set) whose stderr is checked; under
/// Miri they run here, free of undefined behaviour:
/// `cargo +nightly miri test -p fmi2_export --test layer foreign_misaligned`.
#[test]
fn foreign_misaligned_and_freed_pointers_are_refused() {
    const NAME: &str = "foreign_misaligned_and_freed_pointers_are_refused";
    const CASES: [(&str, &str); 3] = [
        ("a foreign buffer", "is not an instance of this FMU"),
        (
            "a misaligned pointer",
            "is misaligned, so not an instance of this FMU",
        ),
        ("a freed instance", "is a freed instance"),
    ];
    if cfg!(miri) || std::env::var_os("FMI2_LAYER_CHILD").is_some() {
        // Far smaller than an instance: a reference to one here would be out of bounds.
        let mut buf: Box<[u64; 2]> = Box::new([OTHER_BYTES; 2]);
        let c: fmi2Component = buf.as_mut_ptr().cast();
        // SAFETY (all three): `c` and `c + 1` point into the live 16-byte buffer.
        unsafe { every_call_refuses(c, CASES[0].0) };
        unsafe { every_call_refuses(c.wrapping_byte_add(1), CASES[1].0) };
        unsafe {
            c.cast::<u64>().write(FREED_MAGIC);
            every_call_refuses(c, CASES[2].0);
            assert_eq!(fmi2DoStep(null_mut(), 0.0, 0.1, 0), fmi2Error);
        }
        assert_eq!(buf[0], FREED_MAGIC);
        assert!(
            buf[1..].iter().all(|&w| w == OTHER_BYTES),
            "nothing written"
        );
        return;
    }
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args([NAME, "--exact", "--nocapture", "--test-threads=1"])
        .env("FMI2_LAYER_CHILD", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("Integrator: "))
        .collect();
    let mut all: Vec<&str> = fmi2_export::state_machine::Function::ALL
        .iter()
        .map(|f| f.c_name())
        .collect();
    all.sort();
    for (case, what) in CASES {
        let mut named: Vec<&str> = lines
            .iter()
            .filter(|l| l.ends_with(what))
            .map(|l| {
                let rest = l.strip_prefix("Integrator: ").unwrap();
                let (f, rest) = rest.split_once(": ").unwrap();
                assert!(rest.starts_with("refused: fmi2Component 0x"), "{l}");
                f
            })
            .collect();
        named.sort();
        named.dedup();
        assert_eq!(named, all, "{case}: a line from every function:\n{stderr}");
    }
    let reported = |l: &&str| CASES.iter().any(|(_, what)| l.ends_with(what));
    assert!(lines.iter().all(reported), "no other lines:\n{stderr}");
}

#[test]
fn parameters_and_causality_rules() {
    let f = Fmu::new("p");
    assert_eq!(f.set_real(VR_K, 3.0), fmi2OK, "parameter before init");
    assert_eq!(f.set_real(VR_Y, 3.0), fmi2Error, "outputs are never set");
    assert!(f.env.contains("variable 'y'"), "{}", f.env.dump());
    assert_eq!(f.set_real(77, 3.0), fmi2Error);
    assert!(f.env.contains("no Real variable has value reference 77"));
    // SAFETY: live instance.
    unsafe {
        assert_eq!(fmi2EnterInitializationMode(f.c), fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(f.c), fmi2OK);
    }
    assert_eq!(
        f.set_real(VR_K, 4.0),
        fmi2Error,
        "fixed parameter after init"
    );
    assert_eq!(f.set_real(VR_U, 4.0), fmi2OK, "inputs always");
    assert_eq!(f.get_real(VR_K).1, 3.0);
}

#[test]
fn invalid_parameter_fails_exit_initialization_and_names_it() {
    let f = Fmu::new("p");
    f.set_real(VR_K, 1000.0);
    // SAFETY: live instance.
    unsafe {
        assert_eq!(fmi2EnterInitializationMode(f.c), fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(f.c), fmi2Error);
    }
    assert!(
        f.env
            .contains("fmi2ExitInitializationMode: parameter 'k' = 1000"),
        "{}",
        f.env.dump()
    );
    // Still in initialization mode: the value can be fixed and initialization finished.
    f.set_real(VR_K, 1.0);
    // SAFETY: live instance.
    assert_eq!(unsafe { fmi2ExitInitializationMode(f.c) }, fmi2OK);
}

#[test]
fn non_finite_input_is_refused_by_name_and_the_old_value_kept() {
    let f = Fmu::initialized("n");
    f.set_real(VR_U, 1.5);
    assert_eq!(f.set_real(VR_U, f64::NAN), fmi2Error);
    assert!(f.env.contains("'u' = NaN refused"), "{}", f.env.dump());
    assert_eq!(f.get_real(VR_U).1, 1.5);
    assert_eq!(f.step(0.0, 0.1), fmi2OK, "the instance goes on");
}

#[test]
fn integer_boolean_string_round_trip() {
    let f = Fmu::new("ibs");
    // SAFETY: live instance; arrays of one.
    unsafe {
        let vr = 0u32;
        assert_eq!(fmi2SetBoolean(f.c, &vr, 1, &0), fmi2OK);
        let s = c"hello 100%";
        let p = s.as_ptr();
        assert_eq!(fmi2SetString(f.c, &vr, 1, &p), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(f.c), fmi2OK);
        let mut b = 1;
        assert_eq!(fmi2GetBoolean(f.c, &vr, 1, &mut b), fmi2OK);
        assert_eq!(b, 0);
        let mut out: fmi2String = null();
        assert_eq!(fmi2GetString(f.c, &vr, 1, &mut out), fmi2OK);
        assert_eq!(CStr::from_ptr(out), s);
        let mut i = -1;
        assert_eq!(fmi2GetInteger(f.c, &vr, 1, &mut i), fmi2OK);
        assert_eq!(i, 0);
    }
}

#[test]
fn null_pointers_are_refused_with_the_argument_name() {
    let f = Fmu::initialized("null");
    let vr = VR_U;
    let mut v = 0.0;
    // SAFETY: NULLs are what is being tested; everything else is valid.
    unsafe {
        assert_eq!(fmi2GetReal(f.c, null(), 1, &mut v), fmi2Error);
        assert!(
            f.env.contains("fmi2GetReal: argument 'vr' is NULL"),
            "{}",
            f.env.dump()
        );
        assert_eq!(fmi2GetReal(f.c, &vr, 1, null_mut()), fmi2Error);
        assert!(f.env.contains("argument 'value' is NULL"));
        assert_eq!(fmi2SetReal(f.c, null(), 1, &v), fmi2Error);
        assert_eq!(fmi2GetInteger(f.c, null(), 1, null_mut()), fmi2Error);
        assert_eq!(fmi2SetString(f.c, &vr, 1, null()), fmi2Error);
        let nulls: [fmi2String; 1] = [null()];
        assert_eq!(fmi2SetString(f.c, &vr, 1, nulls.as_ptr()), fmi2Error);
        assert_eq!(fmi2SetDebugLogging(f.c, 1, 1, null()), fmi2Error);
        assert_eq!(fmi2SetDebugLogging(f.c, 1, 1, nulls.as_ptr()), fmi2Error);
        assert_eq!(fmi2GetFMUstate(f.c, null_mut()), fmi2Error);
        assert_eq!(fmi2SetFMUstate(f.c, null_mut()), fmi2Error);
        assert_eq!(fmi2FreeFMUstate(f.c, null_mut()), fmi2Error);
        assert_eq!(
            fmi2SerializedFMUstateSize(f.c, null_mut(), null_mut()),
            fmi2Error
        );
        assert_eq!(
            fmi2DeSerializeFMUstate(f.c, null(), 10, null_mut()),
            fmi2Error
        );
        assert_eq!(
            fmi2GetRealStatus(f.c, fmi2LastSuccessfulTime, null_mut()),
            fmi2Error
        );
        assert_eq!(
            fmi2GetBooleanStatus(f.c, fmi2Terminated, null_mut()),
            fmi2Error
        );
        assert_eq!(fmi2GetStatus(f.c, fmi2DoStepStatus, null_mut()), fmi2Error);
        assert_eq!(
            fmi2GetStringStatus(f.c, fmi2PendingStatus, null_mut()),
            fmi2Error
        );
        // Zero-length arrays may be NULL.
        assert_eq!(fmi2GetReal(f.c, null(), 0, null_mut()), fmi2OK);
        // A NULL instance.
        assert_eq!(fmi2DoStep(null_mut(), 0.0, 0.1, 0), fmi2Error);
        assert_eq!(fmi2GetReal(null_mut(), &vr, 1, &mut v), fmi2Error);
        assert_eq!(fmi2SetDebugLogging(null_mut(), 1, 0, null()), fmi2Error);
        // A pointer that is not an instance at all.
        let mut junk = [0u64; 64];
        assert_eq!(fmi2DoStep(junk.as_mut_ptr().cast(), 0.0, 0.1, 0), fmi2Error);
    }
    assert_eq!(f.step(0.0, 0.1), fmi2OK, "still usable");
}

#[test]
fn instantiate_checks_its_arguments() {
    let mut env = Env::new();
    let cb = env.callbacks();
    let g = guid();
    // SAFETY: valid or NULL arguments, as tested.
    unsafe {
        let c = fmi2Instantiate(
            c"x".as_ptr(),
            fmi2ModelExchange,
            g.as_ptr(),
            null(),
            &cb,
            0,
            0,
        );
        assert!(c.is_null());
        assert!(env.contains("fmi2CoSimulation"), "{}", env.dump());
        let c = fmi2Instantiate(
            c"x".as_ptr(),
            fmi2CoSimulation,
            c"{wrong}".as_ptr(),
            null(),
            &cb,
            0,
            0,
        );
        assert!(c.is_null());
        assert!(
            env.contains("GUID '{wrong}' does not match"),
            "{}",
            env.dump()
        );
        assert!(
            fmi2Instantiate(c"x".as_ptr(), fmi2CoSimulation, null(), null(), &cb, 0, 0).is_null()
        );
        assert!(fmi2Instantiate(null(), fmi2CoSimulation, g.as_ptr(), null(), &cb, 0, 0).is_null());
        assert!(env.contains("'instanceName' is NULL"));
        assert!(fmi2Instantiate(
            c"x".as_ptr(),
            fmi2CoSimulation,
            g.as_ptr(),
            null(),
            null(),
            0,
            0
        )
        .is_null());
        let c = fmi2Instantiate(
            c"x".as_ptr(),
            fmi2CoSimulation,
            g.as_ptr(),
            c"http://example.org/r".as_ptr(),
            &cb,
            0,
            0,
        );
        assert!(c.is_null());
        // A resource location with spaces and '%' (encoded) is accepted.
        let dir = std::env::temp_dir().join(format!("fmi2 layer 100% {}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let uri = format!("file://{}", dir.display())
            .replace('%', "%25")
            .replace(' ', "%20");
        let uri = CString::new(uri).unwrap();
        let c = fmi2Instantiate(
            c"x".as_ptr(),
            fmi2CoSimulation,
            g.as_ptr(),
            uri.as_ptr(),
            &cb,
            0,
            0,
        );
        assert!(!c.is_null(), "{}", env.dump());
        fmi2FreeInstance(c);
        std::fs::remove_dir_all(&dir).unwrap();
        // A NULL logger is tolerated (nothing can be logged, nothing breaks).
        let quiet = fmi2CallbackFunctions { logger: None, ..cb };
        let c = fmi2Instantiate(
            c"x".as_ptr(),
            fmi2CoSimulation,
            g.as_ptr(),
            null(),
            &quiet,
            0,
            1,
        );
        assert!(!c.is_null());
        assert_eq!(fmi2DoStep(c, 0.0, 1.0, 0), fmi2Error);
        fmi2FreeInstance(c);
    }
}

#[test]
fn logger_gets_name_environment_category_and_literal_percent() {
    let mut f = Fmu::initialized("inst 100%s");
    assert_eq!(f.set_real(VR_U, f64::INFINITY), fmi2Error);
    let lines = f.env.take();
    let l = lines.last().expect("a log line");
    assert_eq!(l.instance, "inst 100%s", "instance name copied");
    assert_eq!(l.status, fmi2Error);
    assert_eq!(l.category, "logStatusError");
    assert!(l.message.contains("'u' = inf refused"), "{l:?}");
    // A message that contains printf conversions ('%n' would even write memory if misread) is
    // shown literally: it reaches the importer's printf only as the argument of "%s".
    // SAFETY: live instance.
    unsafe {
        let cats = [c"%s%n%d 100%".as_ptr()];
        assert_eq!(fmi2SetDebugLogging(f.c, 1, 1, cats.as_ptr()), fmi2Error);
    }
    let lines = f.env.take();
    assert!(
        lines
            .iter()
            .any(|l| l.message == "fmi2SetDebugLogging: unknown log category '%s%n%d 100%'"),
        "{lines:?}"
    );
}

#[test]
fn debug_logging_categories_are_honoured() {
    let mut f = Fmu::initialized("log");
    // SAFETY: live instance, valid arrays.
    unsafe {
        let off = [c"logStatusError".as_ptr()];
        assert_eq!(fmi2SetDebugLogging(f.c, 0, 1, off.as_ptr()), fmi2OK);
        assert_eq!(f.set_real(VR_Y, 1.0), fmi2Error);
        assert!(f.env.take().is_empty(), "logStatusError switched off");
        assert_eq!(fmi2SetDebugLogging(f.c, 1, 0, null()), fmi2OK);
        assert_eq!(f.step(0.0, 0.1), fmi2OK);
        assert!(
            f.env.contains("fmi2DoStep(t=0, h=0.1)"),
            "all on traces calls: {}",
            f.env.dump()
        );
        assert_eq!(fmi2SetDebugLogging(f.c, 0, 0, null()), fmi2OK);
        f.env.take();
        assert_eq!(f.step(0.5, 0.1), fmi2Error);
        assert!(f.env.take().is_empty(), "all off");
        assert_eq!(fmi2SetDebugLogging(f.c, 1, 0, null()), fmi2OK);
        let bad = [c"logNoSuchThing".as_ptr()];
        assert_eq!(fmi2SetDebugLogging(f.c, 1, 1, bad.as_ptr()), fmi2Error);
        assert!(f.env.contains("unknown log category 'logNoSuchThing'"));
    }
    // The XML declares the categories.
    let xml = xml::model_description_xml(&Integrator::description());
    for c in Category::ALL {
        assert!(xml.contains(&format!(
            r#"<Category name="{}""#,
            c.name().to_str().unwrap()
        )));
    }
}

#[test]
fn a_panic_poisons_the_instance() {
    let f = Fmu::initialized("panic");
    // Make the next step panic: set the trap through a restored state (parameters are fixed now).
    let other = Fmu::new("o");
    // SAFETY: live instances.
    unsafe {
        let vr = VR_TRAP;
        assert_eq!(fmi2SetInteger(other.c, &vr, 1, &1), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(other.c), fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(other.c), fmi2OK);
        let mut s: fmi2FMUstate = null_mut();
        assert_eq!(fmi2GetFMUstate(other.c, &mut s), fmi2OK);
        assert_eq!(fmi2SetFMUstate(f.c, s), fmi2OK);
        assert_eq!(fmi2FreeFMUstate(other.c, &mut s), fmi2OK);
        assert!(s.is_null());
    }
    assert_eq!(f.step(0.0, 0.1), fmi2Error);
    assert!(
        f.env
            .contains("fmi2DoStep: internal panic: trap 100% sprung"),
        "{}",
        f.env.dump()
    );
    assert_eq!(f.get_real(VR_Y).0, fmi2Error);
    // SAFETY: live (poisoned) instance.
    unsafe {
        assert_eq!(fmi2Reset(f.c), fmi2Error);
        assert_eq!(fmi2Terminate(f.c), fmi2Error);
    }
    assert!(f
        .env
        .contains("fmi2Reset: the instance is unusable after an internal panic"));
    // Other instances are unaffected, and FreeInstance (in Drop) still works.
    assert_eq!(
        other.step(0.0, 0.1),
        fmi2Error,
        "the other trap is armed too"
    );
    let clean = Fmu::initialized("clean");
    assert_eq!(clean.step(0.0, 0.1), fmi2OK);
}

#[test]
fn fmu_state_get_set_and_serialize_round_trip() {
    let f = Fmu::initialized("s");
    f.set_real(VR_U, 1.0);
    f.step(0.0, 0.1);
    // SAFETY: live instances, buffers of the announced size.
    unsafe {
        let mut s: fmi2FMUstate = null_mut();
        assert_eq!(fmi2GetFMUstate(f.c, &mut s), fmi2OK);
        let y0 = f.get_real(VR_Y).1;
        f.step(0.1, 0.1);
        let y1 = f.get_real(VR_Y).1;
        assert_ne!(y0, y1);
        // Restore and repeat: identical.
        assert_eq!(fmi2SetFMUstate(f.c, s), fmi2OK);
        assert_eq!(f.get_real(VR_Y).1, y0);
        assert_eq!(f.step(0.1, 0.1), fmi2OK, "time restored too");
        assert_eq!(f.get_real(VR_Y).1, y1);
        // Update an existing state in place.
        assert_eq!(fmi2GetFMUstate(f.c, &mut s), fmi2OK);
        // Serialize into a fresh instance.
        let mut size = 0;
        assert_eq!(fmi2SerializedFMUstateSize(f.c, s, &mut size), fmi2OK);
        let mut blob = vec![0 as c_char; size];
        assert_eq!(
            fmi2SerializeFMUstate(f.c, s, blob.as_mut_ptr(), size - 1),
            fmi2Error,
            "too small"
        );
        assert_eq!(
            fmi2SerializeFMUstate(f.c, s, blob.as_mut_ptr(), size),
            fmi2OK
        );
        assert_eq!(
            &blob[..8].iter().map(|&b| b as u8).collect::<Vec<_>>(),
            b"FMI2RSST"
        );
        let g = Fmu::new("fresh");
        let mut s2: fmi2FMUstate = null_mut();
        assert_eq!(
            fmi2DeSerializeFMUstate(g.c, blob.as_ptr(), size, &mut s2),
            fmi2OK
        );
        assert_eq!(fmi2SetFMUstate(g.c, s2), fmi2OK);
        assert_eq!(g.get_real(VR_Y).1, y1);
        assert_eq!(
            g.step(0.2, 0.1),
            fmi2OK,
            "restored into StepComplete at t = 0.2"
        );
        assert_eq!(f.step(0.2, 0.1), fmi2OK);
        assert_eq!(g.get_real(VR_Y).1, f.get_real(VR_Y).1);
        // Deserialize over an existing state.
        assert_eq!(
            fmi2DeSerializeFMUstate(g.c, blob.as_ptr(), size, &mut s2),
            fmi2OK
        );
        assert_eq!(fmi2FreeFMUstate(g.c, &mut s2), fmi2OK);
        assert_eq!(fmi2FreeFMUstate(f.c, &mut s), fmi2OK);
        assert_eq!(
            fmi2FreeFMUstate(f.c, &mut s),
            fmi2OK,
            "NULL *state: nothing to free"
        );
    }
}

#[test]
fn truncated_corrupted_and_foreign_blobs_are_refused() {
    let f = Fmu::initialized("b");
    // SAFETY: live instance; blobs passed with their real length.
    unsafe {
        let mut s: fmi2FMUstate = null_mut();
        assert_eq!(fmi2GetFMUstate(f.c, &mut s), fmi2OK);
        let mut size = 0;
        fmi2SerializedFMUstateSize(f.c, s, &mut size);
        let mut blob = vec![0 as c_char; size];
        fmi2SerializeFMUstate(f.c, s, blob.as_mut_ptr(), size);
        fmi2FreeFMUstate(f.c, &mut s);
        let mut out: fmi2FMUstate = null_mut();
        for n in [0, 1, 8, 20, size / 2, size - 1] {
            assert_eq!(
                fmi2DeSerializeFMUstate(f.c, blob.as_ptr(), n, &mut out),
                fmi2Error,
                "truncated to {n}"
            );
            assert!(out.is_null());
        }
        assert!(f.env.contains("truncated"), "{}", f.env.dump());
        let mut corrupt = blob.clone();
        corrupt[size - 12] ^= 0x55;
        assert_eq!(
            fmi2DeSerializeFMUstate(f.c, corrupt.as_ptr(), size, &mut out),
            fmi2Error
        );
        assert!(f.env.contains("checksum"));
        // Another model's blob: same layout, another GUID.
        let foreign = fmi2_export::state_blob::encode("{other}", 1, &[], &[]);
        let foreign: Vec<c_char> = foreign.iter().map(|&b| b as c_char).collect();
        assert_eq!(
            fmi2DeSerializeFMUstate(f.c, foreign.as_ptr(), foreign.len(), &mut out),
            fmi2Error
        );
        assert!(f.env.contains("belongs to the model with GUID {other}"));
        let garbage = [7 as c_char; 100];
        assert_eq!(
            fmi2DeSerializeFMUstate(f.c, garbage.as_ptr(), 100, &mut out),
            fmi2Error
        );
        // A pointer that is not a state.
        let mut junk = [0u64; 16];
        assert_eq!(fmi2SetFMUstate(f.c, junk.as_mut_ptr().cast()), fmi2Error);
    }
    assert_eq!(f.step(0.0, 0.1), fmi2OK, "nothing changed");
}

#[test]
fn unsupported_functions_say_so() {
    let f = Fmu::initialized("u");
    // SAFETY: live instance.
    unsafe {
        assert_eq!(
            fmi2GetDirectionalDerivative(f.c, null(), 0, null(), 0, null(), null_mut()),
            fmi2Error
        );
        assert_eq!(
            fmi2SetRealInputDerivatives(f.c, null(), 0, null(), null()),
            fmi2Error
        );
        assert_eq!(
            fmi2GetRealOutputDerivatives(f.c, null(), 0, null(), null_mut()),
            fmi2Error
        );
        assert_eq!(fmi2CancelStep(f.c), fmi2Error);
    }
    for what in [
        "directional derivatives",
        "input derivatives",
        "output derivatives",
        "asynchronous steps",
    ] {
        assert!(
            f.env.contains(&format!("not supported: {what}")),
            "{}",
            f.env.dump()
        );
    }
    let xml = xml::model_description_xml(&Integrator::description());
    for flag in [
        r#"providesDirectionalDerivative="false""#,
        r#"canInterpolateInputs="false""#,
        r#"maxOutputDerivativeOrder="0""#,
        r#"canRunAsynchronuously="false""#,
        r#"canGetAndSetFMUstate="true""#,
        r#"canSerializeFMUstate="true""#,
        r#"canHandleVariableCommunicationStepSize="true""#,
        r#"canBeInstantiatedOnlyOncePerProcess="false""#,
    ] {
        assert!(xml.contains(flag), "{flag}");
    }
}

#[test]
fn two_instances_are_independent() {
    let a = Fmu::initialized("a");
    let b = Fmu::initialized("b");
    a.set_real(VR_U, 1.0);
    b.set_real(VR_U, -1.0);
    for k in 0..10 {
        a.step(k as f64 * 0.1, 0.1);
        b.step(k as f64 * 0.1, 0.1);
    }
    assert!((a.get_real(VR_Y).1 - 2.0).abs() < 1e-12);
    assert!((b.get_real(VR_Y).1 + 2.0).abs() < 1e-12);
}

#[test]
fn termination_request_is_reported() {
    let f = Fmu::new("term");
    // SAFETY: live instance.
    unsafe {
        let vr = VR_TRAP;
        assert_eq!(fmi2SetInteger(f.c, &vr, 1, &2), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(f.c), fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(f.c), fmi2OK);
        assert_eq!(f.step(0.0, 0.1), fmi2Discard);
        let mut b = 0;
        assert_eq!(fmi2GetBooleanStatus(f.c, fmi2Terminated, &mut b), fmi2OK);
        assert_eq!(b, 1);
        assert_eq!(f.step(0.1, 0.1), fmi2Error, "StepFailed: no more steps");
        assert_eq!(fmi2Terminate(f.c), fmi2OK);
    }
}

#[test]
fn a_step_with_a_warning_completes_and_returns_fmi2_warning() {
    let mut f = Fmu::new("warn");
    // SAFETY: live instance.
    unsafe {
        // Instantiated with loggingOn = false: only errors would be reported.
        assert_eq!(fmi2SetDebugLogging(f.c, 1, 0, null()), fmi2OK);
        let vr = VR_TRAP;
        assert_eq!(fmi2SetInteger(f.c, &vr, 1, &3), fmi2OK);
        assert_eq!(fmi2EnterInitializationMode(f.c), fmi2OK);
        assert_eq!(fmi2ExitInitializationMode(f.c), fmi2OK);
    }
    assert_eq!(f.set_real(VR_U, 1.0), fmi2OK);
    f.env.take();
    assert_eq!(f.step(0.0, 0.1), fmi2Warning);
    let lines = f.env.take();
    assert!(
        lines.iter().any(|l| l.status == fmi2Warning
            && l.category == "logStatusWarning"
            && l.message == "t = 0: y = 0.2 is 100% odd"),
        "{lines:?}"
    );
    // The step completed: time moved on, the instance steps further.
    assert!((f.get_real(VR_Y).1 - 0.2).abs() < 1e-12);
    let mut last = 0.0;
    // SAFETY: live instance.
    unsafe {
        assert_eq!(
            fmi2GetRealStatus(f.c, fmi2LastSuccessfulTime, &mut last),
            fmi2OK
        );
        let mut b = 1;
        assert_eq!(fmi2GetBooleanStatus(f.c, fmi2Terminated, &mut b), fmi2OK);
        assert_eq!(b, 0);
    }
    assert_eq!(last, 0.1);
    assert_eq!(f.step(0.1, 0.1), fmi2Warning);
    assert!((f.get_real(VR_Y).1 - 0.4).abs() < 1e-12);
}

#[test]
fn xml_is_valid_for_the_test_model() {
    let desc = Integrator::description();
    xml::validate(&desc).unwrap();
    let x = xml::model_description_xml(&desc);
    assert!(x.contains(&format!(r#"guid="{}""#, xml::guid(&desc))));
    assert!(x.contains(r#"<Unit name="m/s">"#));
    assert!(x.contains(r#"<BaseUnit m="1" s="-1"/>"#));
    assert!(
        x.contains(r#"<Unknown index="3" dependencies="1"/>"#),
        "{x}"
    );
    assert!(x.contains("input 100% of the time"));
    // The GUID follows the description.
    let mut changed = desc.clone();
    changed.variables[1].description = "another gain";
    assert_ne!(xml::guid(&changed), xml::guid(&desc));
}
