//! What a model gives the layer: a static description (variables, units, experiment) and the
//! behaviour behind the [`Model`] trait. Everything FMI-specific (pointers, states, logging,
//! blobs, XML) stays in the layer, so a model is plain safe Rust.

use std::ffi::CStr;
use std::path::Path;

use crate::logging::Logger;
use crate::state_blob::{StateError, StateReader, StateWriter};

/// A variable's causality (FMI 2.0 section 2.2.7).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Causality {
    Parameter,
    CalculatedParameter,
    Input,
    Output,
    Local,
    Independent,
}

/// A variable's variability.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variability {
    Constant,
    Fixed,
    Tunable,
    Discrete,
    Continuous,
}

/// A variable's `initial` attribute; `None` in [`Variable::initial`] leaves it to the default.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Initial {
    Exact,
    Approx,
    Calculated,
}

/// Type and start value of a variable.
#[derive(Clone, Debug, PartialEq)]
pub enum VarType {
    Real {
        unit: Option<&'static str>,
        start: Option<f64>,
        min: Option<f64>,
        max: Option<f64>,
    },
    Integer {
        start: Option<i32>,
        min: Option<i32>,
        max: Option<i32>,
    },
    Boolean {
        start: Option<bool>,
    },
    String {
        start: Option<&'static str>,
    },
}

/// The four FMI base types, used to route value references.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BaseType {
    Real,
    Integer,
    Boolean,
    String,
}

impl VarType {
    pub fn base(&self) -> BaseType {
        match self {
            VarType::Real { .. } => BaseType::Real,
            VarType::Integer { .. } => BaseType::Integer,
            VarType::Boolean { .. } => BaseType::Boolean,
            VarType::String { .. } => BaseType::String,
        }
    }
}

/// Which variables an output (or initial unknown) depends on, for `<ModelStructure>`.
#[derive(Clone, Debug, PartialEq)]
pub enum Dependencies {
    /// Attribute omitted: the importer must assume a dependency on every known.
    Unknown,
    /// Depends on all inputs of the model.
    AllInputs,
    /// Depends on exactly these variables (by name); an empty slice means "on none".
    On(Vec<&'static str>),
}

/// One row of the variable table: everything modelDescription.xml says about a variable.
#[derive(Clone, Debug, PartialEq)]
pub struct Variable {
    pub name: &'static str,
    pub value_reference: u32,
    pub description: &'static str,
    pub causality: Causality,
    pub variability: Variability,
    pub initial: Option<Initial>,
    pub ty: VarType,
    pub dependencies: Dependencies,
}

impl Variable {
    /// A continuous Real input with a start value (inputs need one in FMI 2.0).
    pub fn real_input(
        name: &'static str,
        vr: u32,
        unit: &'static str,
        start: f64,
        description: &'static str,
    ) -> Self {
        Variable {
            name,
            value_reference: vr,
            description,
            causality: Causality::Input,
            variability: Variability::Continuous,
            initial: None,
            ty: VarType::Real {
                unit: Some(unit),
                start: Some(start),
                min: None,
                max: None,
            },
            dependencies: Dependencies::Unknown,
        }
    }

    /// A continuous Real output computed by the model (initial = calculated, no start value).
    pub fn real_output(
        name: &'static str,
        vr: u32,
        unit: &'static str,
        description: &'static str,
    ) -> Self {
        Variable {
            name,
            value_reference: vr,
            description,
            causality: Causality::Output,
            variability: Variability::Continuous,
            initial: Some(Initial::Calculated),
            ty: VarType::Real {
                unit: Some(unit),
                start: None,
                min: None,
                max: None,
            },
            dependencies: Dependencies::AllInputs,
        }
    }

    /// A fixed Real parameter (settable before initialization ends).
    pub fn real_parameter(
        name: &'static str,
        vr: u32,
        unit: &'static str,
        start: f64,
        description: &'static str,
    ) -> Self {
        Variable {
            name,
            value_reference: vr,
            description,
            causality: Causality::Parameter,
            variability: Variability::Fixed,
            initial: Some(Initial::Exact),
            ty: VarType::Real {
                unit: Some(unit),
                start: Some(start),
                min: None,
                max: None,
            },
            dependencies: Dependencies::Unknown,
        }
    }

    /// A fixed Integer parameter with an inclusive range.
    pub fn integer_parameter(
        name: &'static str,
        vr: u32,
        start: i32,
        min: i32,
        max: i32,
        description: &'static str,
    ) -> Self {
        Variable {
            name,
            value_reference: vr,
            description,
            causality: Causality::Parameter,
            variability: Variability::Fixed,
            initial: Some(Initial::Exact),
            ty: VarType::Integer {
                start: Some(start),
                min: Some(min),
                max: Some(max),
            },
            dependencies: Dependencies::Unknown,
        }
    }

    /// A fixed Boolean parameter.
    pub fn boolean_parameter(
        name: &'static str,
        vr: u32,
        start: bool,
        description: &'static str,
    ) -> Self {
        Variable {
            name,
            value_reference: vr,
            description,
            causality: Causality::Parameter,
            variability: Variability::Fixed,
            initial: Some(Initial::Exact),
            ty: VarType::Boolean { start: Some(start) },
            dependencies: Dependencies::Unknown,
        }
    }

    /// A discrete Integer output (e.g. status flags).
    pub fn integer_output(name: &'static str, vr: u32, description: &'static str) -> Self {
        Variable {
            name,
            value_reference: vr,
            description,
            causality: Causality::Output,
            variability: Variability::Discrete,
            initial: Some(Initial::Calculated),
            ty: VarType::Integer {
                start: None,
                min: None,
                max: None,
            },
            dependencies: Dependencies::AllInputs,
        }
    }

    /// Sets the range of a Real or Integer variable (builder style).
    pub fn with_range(mut self, lo: f64, hi: f64) -> Self {
        match &mut self.ty {
            VarType::Real { min, max, .. } => {
                *min = Some(lo);
                *max = Some(hi);
            }
            VarType::Integer { min, max, .. } => {
                *min = Some(lo as i32);
                *max = Some(hi as i32);
            }
            _ => {}
        }
        self
    }

    /// Replaces the dependency list (builder style).
    pub fn with_dependencies(mut self, deps: Dependencies) -> Self {
        self.dependencies = deps;
        self
    }

    /// May this variable be written with fmi2SetXXX in `phase`? FMI 2.0 section 3.2.3/4.2.4:
    /// parameters before initialization ends, inputs always, tunable parameters also while
    /// stepping, everything else never.
    pub fn settable_in(&self, phase: SetPhase) -> bool {
        match (self.causality, self.variability, phase) {
            (Causality::Input, _, _) => true,
            (
                Causality::Parameter,
                Variability::Fixed | Variability::Tunable,
                SetPhase::BeforeInitialization,
            )
            | (
                Causality::Parameter,
                Variability::Fixed | Variability::Tunable,
                SetPhase::Initialization,
            ) => true,
            (Causality::Parameter, Variability::Tunable, SetPhase::Stepping) => true,
            (Causality::Local | Causality::Output, _, SetPhase::BeforeInitialization) => {
                // Variables with an exact or approx start value may be set before initialization.
                matches!(self.initial, Some(Initial::Exact | Initial::Approx))
            }
            _ => false,
        }
    }
}

/// Where in the life of an instance a fmi2SetXXX call happens.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SetPhase {
    BeforeInitialization,
    Initialization,
    Stepping,
}

/// The exponents of the SI base units of a unit (`<BaseUnit>`), plus factor and offset.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[allow(non_snake_case)] // the standard's attribute names
pub struct BaseUnit {
    pub kg: i8,
    pub m: i8,
    pub s: i8,
    pub A: i8,
    pub K: i8,
    pub mol: i8,
    pub cd: i8,
    pub rad: i8,
    pub factor: f64,
    pub offset: f64,
}

/// A `<Unit>` of the `<UnitDefinitions>`.
#[derive(Clone, Debug, PartialEq)]
pub struct Unit {
    pub name: &'static str,
    pub base: BaseUnit,
}

impl Unit {
    /// A unit given by exponents of (kg, m, s, rad), factor 1 and offset 0: enough for mechanics.
    pub const fn mechanical(name: &'static str, kg: i8, m: i8, s: i8, rad: i8) -> Self {
        Unit {
            name,
            base: BaseUnit {
                kg,
                m,
                s,
                A: 0,
                K: 0,
                mol: 0,
                cd: 0,
                rad,
                factor: 1.0,
                offset: 0.0,
            },
        }
    }
}

/// `<DefaultExperiment>`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DefaultExperiment {
    pub start_time: f64,
    pub stop_time: f64,
    pub step_size: f64,
    pub tolerance: Option<f64>,
}

/// Everything static about a model: the one source of truth for modelDescription.xml, the GUID
/// and the layer's value-reference routing.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelDescription {
    pub model_name: &'static str,
    /// `modelIdentifier`: the shared library's file name without extension.
    pub model_identifier: &'static str,
    pub description: &'static str,
    pub author: &'static str,
    pub version: &'static str,
    pub copyright: &'static str,
    pub license: &'static str,
    pub units: Vec<Unit>,
    pub variables: Vec<Variable>,
    pub default_experiment: Option<DefaultExperiment>,
}

/// What an instance learns when it is created.
#[derive(Debug)]
pub struct InstantiateContext<'a> {
    pub instance_name: &'a str,
    /// The unpacked FMU's `resources/` directory, if one could be found.
    pub resource_dir: Option<&'a Path>,
}

/// How a step ended when it did not fail.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepEnd {
    /// The step completed; the simulation can go on.
    Continue,
    /// The step completed and the model asks the importer to stop (fmi2Terminated = true).
    Terminate,
    /// The step completed, but not quite right: the model has logged a warning during it
    /// ([`Logger::warning`]), and fmi2DoStep returns fmi2Warning, as FMI 2.0 pairs a warning
    /// message with that status. The simulation can go on.
    Warning,
}

/// A model error: the message is logged by the layer together with the FMI function's name.
pub type ModelResult<T = ()> = Result<T, String>;

/// The behaviour of a model. The layer guarantees that every value reference passed to a
/// getter/setter exists in [`ModelDescription::variables`] with that base type, and that setters
/// are only called for variables settable in the current phase; a model therefore only needs to
/// match on the references it declared.
///
/// `Clone` is used for in-memory FMU states (fmi2GetFMUstate/fmi2SetFMUstate), so it should not
/// allocate if the model wants those to be allocation-free.
pub trait Model: Clone + Sized + 'static {
    /// The static description. Called at instantiation and by the XML generator; must be
    /// deterministic (the GUID is a hash of it).
    fn description() -> ModelDescription;

    /// Creates a fresh instance with every variable at its start value.
    fn instantiate(ctx: &InstantiateContext<'_>) -> ModelResult<Self>;

    /// Called by fmi2ExitInitializationMode: apply parameters, compute initial outputs.
    fn exit_initialization_mode(&mut self, start_time: f64, log: &Logger) -> ModelResult;

    /// Advances from `t` to `t + h` (`h > 0`, `t` equal to the end of the previous step).
    fn do_step(&mut self, t: f64, h: f64, log: &Logger) -> ModelResult<StepEnd>;

    fn get_real(&self, vr: u32) -> f64;
    fn set_real(&mut self, vr: u32, value: f64) -> ModelResult;

    fn get_integer(&self, _vr: u32) -> i32 {
        0
    }
    fn set_integer(&mut self, _vr: u32, _value: i32) -> ModelResult {
        Err("the model has no Integer variables".into())
    }
    fn get_boolean(&self, _vr: u32) -> bool {
        false
    }
    fn set_boolean(&mut self, _vr: u32, _value: bool) -> ModelResult {
        Err("the model has no Boolean variables".into())
    }
    /// The returned string must stay valid until the instance is changed (FMI's rule for
    /// fmi2GetString), which borrowing from `self` guarantees.
    fn get_string(&self, _vr: u32) -> &CStr {
        c""
    }
    fn set_string(&mut self, _vr: u32, _value: &CStr) -> ModelResult {
        Err("the model has no String variables".into())
    }

    /// Version of the model's part of a serialized FMU state; bump it when `save_state` changes.
    const STATE_VERSION: u32;
    /// Writes every value needed to continue exactly from this point.
    fn save_state(&self, w: &mut StateWriter);
    /// Reads what [`Model::save_state`] wrote (with the same `STATE_VERSION`) into `self`.
    fn load_state(&mut self, r: &mut StateReader<'_>) -> Result<(), StateError>;
}
