//! The SIL mode's devices: a plant FMU in this process stands for the servos and the IMU.
//!
//! Timing, chosen so that a SIL run equals the co-simulation masters' (the fmpy master of
//! `cosim/uvms_cosim`, libcosim from the SSP) at the same step: in cycle `k` the reading is the
//! plant's outputs at `t_k`; the command written in cycle `k` reaches the plant's inputs one
//! cycle later, so the plant's step over `[t_k, t_{k+1}]` runs on the command of cycle `k - 1`.
//! That is the Jacobi order of those masters (every FMU steps on the others' outputs of the
//! communication point before), and the one-period delay of a servo bus whose goal positions
//! are written at the end of a cycle.

use std::collections::BTreeMap;

use crate::config::{ParamValue, PlantSignals};
use crate::cycle::{set_parameter, Command, Devices, Fault, Reading, StopPlan, MAX_JOINTS};
use crate::fmu_host::log_ring::Drain;
use crate::fmu_host::{Causality, Fmu, Instance, RingSink, ValueReference, VariableType};

const W: &str = "sil plant";

/// The plant FMU as the loop's devices.
pub struct SilPlant {
    fmu: Fmu,
    instance: Instance,
    n: usize,
    parameters: BTreeMap<String, ParamValue>,
    cmd_vr: Vec<ValueReference>,
    cmd: Vec<f64>,
    has_qd: bool,
    read_vr: Vec<ValueReference>,
    read: Vec<f64>,
    has_pitch: bool,
    has_rate: bool,
    extra_names: Vec<String>,
    extra_vr: Vec<ValueReference>,
    pending: Command,
    /// The plant FMU's log lines, through a ring as the controller's.
    _log: Drain,
}

fn output_vr(fmu: &Fmu, name: &str, causality: Causality) -> Result<ValueReference, Fault> {
    let v = fmu
        .variable(name)
        .map_err(|e| Fault::new(W, e.to_string()))?;
    if v.causality != causality || v.var_type != VariableType::Real {
        return Err(Fault::new(
            W,
            format!(
                "{}: '{name}' is a {:?} {:?}, expected a Real {causality:?}",
                fmu.path().display(),
                v.causality,
                v.var_type
            ),
        ));
    }
    Ok(v.value_reference)
}

impl SilPlant {
    /// Instantiates the plant and resolves its variables.
    pub fn new(
        fmu: Fmu,
        n: usize,
        parameters: &BTreeMap<String, ParamValue>,
        s: &PlantSignals,
    ) -> Result<SilPlant, Fault> {
        let mut cmd_vr = Vec::new();
        for name in s.q_cmd.iter().chain(&s.qd_cmd) {
            cmd_vr.push(output_vr(&fmu, name, Causality::Input)?);
        }
        let mut read_vr = Vec::new();
        for name in &s.q {
            read_vr.push(output_vr(&fmu, name, Causality::Output)?);
        }
        for name in [&s.pitch, &s.pitch_rate].into_iter().flatten() {
            read_vr.push(output_vr(&fmu, name, Causality::Output)?);
        }
        let extra_vr = s
            .log
            .iter()
            .map(|name| output_vr(&fmu, name, Causality::Output))
            .collect::<Result<Vec<_>, _>>()?;
        let sink = RingSink::new();
        let instance = fmu
            .instantiate_with_sink("plant", false, std::sync::Arc::new(sink.clone()))
            .map_err(|e| Fault::new(W, e.to_string()))?;
        Ok(SilPlant {
            n,
            parameters: parameters.clone(),
            cmd: vec![0.0; cmd_vr.len()],
            cmd_vr,
            has_qd: !s.qd_cmd.is_empty(),
            read: vec![0.0; read_vr.len()],
            read_vr,
            has_pitch: s.pitch.is_some(),
            has_rate: s.pitch_rate.is_some(),
            extra_names: s.log.iter().map(|n| format!("plant.{n}")).collect(),
            extra_vr,
            pending: Command::default(),
            instance,
            fmu,
            _log: sink.spawn_drain(),
        })
    }

    fn get_reading(&mut self, out: &mut Reading) -> Result<(), Fault> {
        self.instance
            .get_real(&self.read_vr, &mut self.read)
            .map_err(|e| Fault::new(W, e.to_string()))?;
        let n = self.n;
        out.q[..n].copy_from_slice(&self.read[..n]);
        let mut k = n;
        if self.has_pitch {
            out.pitch = self.read[k];
            k += 1;
        }
        if self.has_rate {
            out.pitch_rate = self.read[k];
        }
        Ok(())
    }
}

impl Devices for SilPlant {
    fn start(&mut self) -> Result<Reading, Fault> {
        let e = |e: crate::fmu_host::Error| Fault::new(W, e.to_string());
        self.instance.setup_experiment(None, 0.0, None).map_err(e)?;
        self.instance.enter_initialization_mode().map_err(e)?;
        let params = std::mem::take(&mut self.parameters);
        for (name, v) in &params {
            set_parameter(&self.fmu, &mut self.instance, W, name, *v)?;
        }
        self.instance.exit_initialization_mode().map_err(e)?;
        let mut r = Reading::default();
        self.get_reading(&mut r)?;
        Ok(r)
    }

    fn enable(&mut self, first: &Command) -> Result<(), Fault> {
        self.pending = *first;
        Ok(())
    }

    fn read(&mut self, _t: f64, out: &mut Reading) -> Result<(), Fault> {
        self.get_reading(out)
    }

    fn write(&mut self, t: f64, h: f64, cmd: &Command) -> Result<(), Fault> {
        // the plant steps on the command of the cycle before (module doc)
        let n = self.n;
        self.cmd[..n].copy_from_slice(&self.pending.q[..n]);
        if self.has_qd {
            self.cmd[n..2 * n].copy_from_slice(&self.pending.qd[..n]);
        }
        self.instance
            .set_real(&self.cmd_vr, &self.cmd)
            .map_err(|e| Fault::new(W, e.to_string()))?;
        match self.instance.do_step(t, h, true) {
            Ok(crate::fmu_host::StepOutcome::Completed) => {}
            Ok(other) => return Err(Fault::new(W, format!("fmi2DoStep at t = {t} s: {other:?}"))),
            Err(e) => return Err(Fault::new(W, e.to_string())),
        }
        self.pending = *cmd;
        Ok(())
    }

    fn stop_words(&self, _plan: &StopPlan) -> String {
        "the plant FMU terminated (SIL: no servos)".to_string()
    }

    fn stop(&mut self, _plan: StopPlan) -> Result<(), Fault> {
        let _ = self.instance.terminate();
        Ok(())
    }

    fn extra_names(&self) -> Vec<String> {
        self.extra_names.clone()
    }

    fn extra(&mut self, out: &mut [f64]) -> Result<(), Fault> {
        if self.extra_vr.is_empty() {
            return Ok(());
        }
        self.instance
            .get_real(&self.extra_vr, out)
            .map_err(|e| Fault::new(W, e.to_string()))
    }
}

const _: () = assert!(MAX_JOINTS >= 3);
