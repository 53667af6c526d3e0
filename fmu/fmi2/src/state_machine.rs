//! The FMI 2.0 Co-Simulation state machine (standard section 4.2.4) as one table: for each
//! function, the set of states in which it may be called. An illegal call is refused with
//! fmi2Error and a log line naming the function and the state; it does not change the state.
//!
//! States of the standard that this layer never enters are left out: `stepInProgress` and
//! `stepCanceled` (no asynchronous steps), `error`/`fatal` (an fmi2Error leaves the instance
//! where it was, so an importer may restore an FMU state or simply go on; a panic poisons the
//! instance instead, which is stronger than `fatal`).

use std::fmt;

/// Where an instance is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum State {
    /// After fmi2Instantiate or fmi2Reset: experiment setup, parameters and start values.
    Instantiated = 0,
    /// Between fmi2EnterInitializationMode and fmi2ExitInitializationMode.
    InitializationMode = 1,
    /// Ready for the next fmi2DoStep.
    StepComplete = 2,
    /// The last fmi2DoStep returned fmi2Discard.
    StepFailed = 3,
    /// After fmi2Terminate (or a step that asked for termination): values can still be read.
    Terminated = 4,
}

impl State {
    const fn bit(self) -> u8 {
        1 << self as u8
    }

    pub fn from_u8(v: u8) -> Option<State> {
        Some(match v {
            0 => State::Instantiated,
            1 => State::InitializationMode,
            2 => State::StepComplete,
            3 => State::StepFailed,
            4 => State::Terminated,
            _ => return None,
        })
    }
}

impl fmt::Display for State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            State::Instantiated => "Instantiated",
            State::InitializationMode => "InitializationMode",
            State::StepComplete => "StepComplete",
            State::StepFailed => "StepFailed",
            State::Terminated => "Terminated",
        })
    }
}

/// Every FMI 2.0 CS function that takes an instance (fmi2GetTypesPlatform, fmi2GetVersion and
/// fmi2Instantiate do not).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Function {
    SetDebugLogging,
    FreeInstance,
    SetupExperiment,
    EnterInitializationMode,
    ExitInitializationMode,
    Terminate,
    Reset,
    GetReal,
    GetInteger,
    GetBoolean,
    GetString,
    SetReal,
    SetInteger,
    SetBoolean,
    SetString,
    GetFMUstate,
    SetFMUstate,
    FreeFMUstate,
    SerializedFMUstateSize,
    SerializeFMUstate,
    DeSerializeFMUstate,
    GetDirectionalDerivative,
    SetRealInputDerivatives,
    GetRealOutputDerivatives,
    DoStep,
    CancelStep,
    GetStatus,
    GetRealStatus,
    GetIntegerStatus,
    GetBooleanStatus,
    GetStringStatus,
}

const I: u8 = State::Instantiated.bit();
const IM: u8 = State::InitializationMode.bit();
const SC: u8 = State::StepComplete.bit();
const SF: u8 = State::StepFailed.bit();
const T: u8 = State::Terminated.bit();
const ANY: u8 = I | IM | SC | SF | T;

impl Function {
    pub const ALL: [Function; 31] = [
        Function::SetDebugLogging,
        Function::FreeInstance,
        Function::SetupExperiment,
        Function::EnterInitializationMode,
        Function::ExitInitializationMode,
        Function::Terminate,
        Function::Reset,
        Function::GetReal,
        Function::GetInteger,
        Function::GetBoolean,
        Function::GetString,
        Function::SetReal,
        Function::SetInteger,
        Function::SetBoolean,
        Function::SetString,
        Function::GetFMUstate,
        Function::SetFMUstate,
        Function::FreeFMUstate,
        Function::SerializedFMUstateSize,
        Function::SerializeFMUstate,
        Function::DeSerializeFMUstate,
        Function::GetDirectionalDerivative,
        Function::SetRealInputDerivatives,
        Function::GetRealOutputDerivatives,
        Function::DoStep,
        Function::CancelStep,
        Function::GetStatus,
        Function::GetRealStatus,
        Function::GetIntegerStatus,
        Function::GetBooleanStatus,
        Function::GetStringStatus,
    ];

    /// The table: states in which the function may be called (FMI 2.0, table of section 4.2.4,
    /// restricted to the states above). Unsupported functions keep the standard's states so that
    /// a legal call gets "not supported" rather than "illegal in this state".
    pub const fn allowed_states(self) -> u8 {
        match self {
            Function::SetDebugLogging | Function::FreeInstance | Function::Reset => ANY,
            Function::SetupExperiment | Function::EnterInitializationMode => I,
            Function::ExitInitializationMode => IM,
            Function::Terminate => SC | SF,
            Function::GetReal
            | Function::GetInteger
            | Function::GetBoolean
            | Function::GetString => IM | SC | SF | T,
            // Which variables may be set in which of these states is checked per variable.
            Function::SetReal
            | Function::SetInteger
            | Function::SetBoolean
            | Function::SetString => I | IM | SC,
            Function::GetFMUstate
            | Function::SetFMUstate
            | Function::FreeFMUstate
            | Function::SerializedFMUstateSize
            | Function::SerializeFMUstate
            | Function::DeSerializeFMUstate => ANY,
            Function::GetDirectionalDerivative => IM | SC | SF | T,
            Function::SetRealInputDerivatives => I | IM | SC,
            Function::GetRealOutputDerivatives => SC | SF | T,
            Function::DoStep => SC,
            // Only legal in stepInProgress, which this layer never enters; allowed everywhere here
            // so that the refusal names the real reason (no asynchronous steps).
            Function::CancelStep => ANY,
            Function::GetStatus
            | Function::GetRealStatus
            | Function::GetIntegerStatus
            | Function::GetBooleanStatus
            | Function::GetStringStatus => SC | SF | T,
        }
    }

    pub const fn allowed_in(self, state: State) -> bool {
        self.allowed_states() & state.bit() != 0
    }

    /// The standard's name of the function, for log lines.
    pub const fn c_name(self) -> &'static str {
        match self {
            Function::SetDebugLogging => "fmi2SetDebugLogging",
            Function::FreeInstance => "fmi2FreeInstance",
            Function::SetupExperiment => "fmi2SetupExperiment",
            Function::EnterInitializationMode => "fmi2EnterInitializationMode",
            Function::ExitInitializationMode => "fmi2ExitInitializationMode",
            Function::Terminate => "fmi2Terminate",
            Function::Reset => "fmi2Reset",
            Function::GetReal => "fmi2GetReal",
            Function::GetInteger => "fmi2GetInteger",
            Function::GetBoolean => "fmi2GetBoolean",
            Function::GetString => "fmi2GetString",
            Function::SetReal => "fmi2SetReal",
            Function::SetInteger => "fmi2SetInteger",
            Function::SetBoolean => "fmi2SetBoolean",
            Function::SetString => "fmi2SetString",
            Function::GetFMUstate => "fmi2GetFMUstate",
            Function::SetFMUstate => "fmi2SetFMUstate",
            Function::FreeFMUstate => "fmi2FreeFMUstate",
            Function::SerializedFMUstateSize => "fmi2SerializedFMUstateSize",
            Function::SerializeFMUstate => "fmi2SerializeFMUstate",
            Function::DeSerializeFMUstate => "fmi2DeSerializeFMUstate",
            Function::GetDirectionalDerivative => "fmi2GetDirectionalDerivative",
            Function::SetRealInputDerivatives => "fmi2SetRealInputDerivatives",
            Function::GetRealOutputDerivatives => "fmi2GetRealOutputDerivatives",
            Function::DoStep => "fmi2DoStep",
            Function::CancelStep => "fmi2CancelStep",
            Function::GetStatus => "fmi2GetStatus",
            Function::GetRealStatus => "fmi2GetRealStatus",
            Function::GetIntegerStatus => "fmi2GetIntegerStatus",
            Function::GetBooleanStatus => "fmi2GetBooleanStatus",
            Function::GetStringStatus => "fmi2GetStringStatus",
        }
    }
}

/// The state after a function succeeded, for the functions that move the machine.
pub const fn next_state(function: Function, current: State) -> State {
    match function {
        Function::EnterInitializationMode => State::InitializationMode,
        Function::ExitInitializationMode => State::StepComplete,
        Function::Terminate => State::Terminated,
        Function::Reset => State::Instantiated,
        _ => current,
    }
}
