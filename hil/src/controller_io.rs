//! The controller FMU in the loop: its variables resolved from the configuration by name, its
//! initialization from the first reading, one step a cycle, its log lines through a ring.

use std::sync::Arc;

use crate::config::{Config, ParamValue};
use crate::cycle::{Command, Fault, Reading, MAX_EXTRA};
use crate::fmu_host::log_ring::Drain;
use crate::fmu_host::{Causality, Fmu, Instance, RingSink, ValueReference, VariableType};

/// The controller FMU with its variables resolved from the configuration.
pub struct ControllerIo {
    instance: Instance,
    n: usize,
    q_meas: Vec<ValueReference>,
    inputs_vr: Vec<ValueReference>,
    inputs: Vec<f64>,
    outputs_vr: Vec<ValueReference>,
    outputs: Vec<f64>,
    has_qd: bool,
    extra_real: Vec<(usize, ValueReference)>,
    extra_int: Vec<(usize, ValueReference)>,
    extra_names: Vec<String>,
    ints: Vec<i32>,
    int_vr: Vec<ValueReference>,
    log_drain: Option<Drain>,
}

fn lookup(
    fmu: &Fmu,
    what: &str,
    name: &str,
    causality: &[Causality],
) -> Result<(ValueReference, VariableType), Fault> {
    let v = fmu
        .variable(name)
        .map_err(|e| Fault::new(what, e.to_string()))?;
    if !causality.contains(&v.causality) {
        return Err(Fault::new(
            what,
            format!(
                "{}: variable '{name}' is {:?}, expected {:?}",
                fmu.path().display(),
                v.causality,
                causality
            ),
        ));
    }
    Ok((v.value_reference, v.var_type))
}

fn real_vr(fmu: &Fmu, what: &str, name: &str, c: Causality) -> Result<ValueReference, Fault> {
    let (vr, t) = lookup(fmu, what, name, &[c])?;
    if t != VariableType::Real {
        return Err(Fault::new(
            what,
            format!(
                "{}: variable '{name}' is {t:?}, expected Real",
                fmu.path().display()
            ),
        ));
    }
    Ok(vr)
}

/// Sets a parameter (or start value) by name with the variable's own type.
pub fn set_parameter(
    fmu: &Fmu,
    inst: &mut Instance,
    what: &str,
    name: &str,
    value: ParamValue,
) -> Result<(), Fault> {
    let (vr, t) = lookup(fmu, what, name, &[Causality::Parameter, Causality::Input])?;
    let bad = |why: &str| {
        Fault::new(
            what,
            format!("parameter '{name}' = {value:?}: {why} ({t:?})"),
        )
    };
    let r = match (t, value) {
        (VariableType::Real, v) => {
            inst.set_real(&[vr], &[v.as_real().ok_or_else(|| bad("not a number"))?])
        }
        (VariableType::Integer | VariableType::Enumeration, ParamValue::Int(i)) => {
            let i = i32::try_from(i).map_err(|_| bad("out of range"))?;
            inst.set_integer(&[vr], &[i])
        }
        (VariableType::Boolean, ParamValue::Bool(b)) => inst.set_boolean(&[vr], &[b]),
        _ => return Err(bad("the wrong type")),
    };
    r.map_err(|e| Fault::new(what, e.to_string()))
}

impl ControllerIo {
    /// Instantiates the controller FMU and resolves every configured variable (a missing one
    /// is an error naming it).
    pub fn new(fmu: &Fmu, config: &Config) -> Result<ControllerIo, Fault> {
        const W: &str = "controller";
        let s = &config.signals;
        let n = config.n_joints();
        let q_meas = s
            .q_meas
            .iter()
            .map(|name| real_vr(fmu, W, name, Causality::Input))
            .collect::<Result<Vec<_>, _>>()?;
        let mut inputs_vr = q_meas.clone();
        for name in [&s.pitch, &s.pitch_rate].into_iter().flatten() {
            inputs_vr.push(real_vr(fmu, W, name, Causality::Input)?);
        }
        let mut outputs_vr = Vec::new();
        for name in s.q_cmd.iter().chain(&s.qd_cmd) {
            outputs_vr.push(real_vr(fmu, W, name, Causality::Output)?);
        }
        let mut extra_real = Vec::new();
        let mut extra_int = Vec::new();
        for (i, name) in s.log.iter().enumerate() {
            let (vr, t) = lookup(fmu, W, name, &[Causality::Output, Causality::Local])?;
            match t {
                VariableType::Real => extra_real.push((i, vr)),
                VariableType::Integer | VariableType::Enumeration => extra_int.push((i, vr)),
                other => {
                    return Err(Fault::new(
                        W,
                        format!(
                            "signals.log: '{name}' is {other:?}; only Real and Integer are logged"
                        ),
                    ))
                }
            }
        }
        for (_, vr) in &extra_real {
            outputs_vr.push(*vr);
        }
        let int_vr: Vec<_> = extra_int.iter().map(|&(_, vr)| vr).collect();
        // its log lines through a ring, printed by a thread of its own: an FMU that logs in its
        // step costs the loop no allocation, lock or terminal write
        let sink = RingSink::new();
        let instance = fmu
            .instantiate_with_sink(&config.controller.instance, false, Arc::new(sink.clone()))
            .map_err(|e| Fault::new(W, e.to_string()))?;
        let log_drain = Some(sink.spawn_drain());
        Ok(ControllerIo {
            instance,
            n,
            inputs: vec![0.0; inputs_vr.len()],
            outputs: vec![0.0; outputs_vr.len()],
            q_meas,
            inputs_vr,
            outputs_vr,
            has_qd: !s.qd_cmd.is_empty(),
            extra_names: s.log.clone(),
            ints: vec![0; int_vr.len()],
            int_vr,
            extra_real,
            extra_int,
            log_drain,
        })
    }

    /// The FMU's log lines so far and those dropped because the ring was full, once the run is
    /// over (the rest printed).
    pub fn finish_log(&mut self) -> (u64, u64) {
        self.log_drain.take().map_or((0, 0), |d| d.finish())
    }

    /// The names of the extra logged outputs.
    pub fn extra_names(&self) -> &[String] {
        &self.extra_names
    }

    /// Initialization: the parameters, then the first reading on the inputs, then
    /// fmi2ExitInitializationMode; returns the first command.
    pub fn initialize(
        &mut self,
        fmu: &Fmu,
        config: &Config,
        t0: f64,
        first: &Reading,
    ) -> Result<Command, Fault> {
        const W: &str = "controller";
        let e = |e: crate::fmu_host::Error| Fault::new(W, e.to_string());
        self.instance.setup_experiment(None, t0, None).map_err(e)?;
        self.instance.enter_initialization_mode().map_err(e)?;
        for (name, v) in &config.controller.parameters {
            set_parameter(fmu, &mut self.instance, W, name, *v)?;
        }
        self.set_inputs(first)?;
        self.instance.exit_initialization_mode().map_err(e)?;
        let mut cmd = Command::default();
        let mut extra = [0.0; MAX_EXTRA];
        self.outputs(&mut cmd, &mut extra)?;
        debug_assert_eq!(self.q_meas.len(), self.n);
        Ok(cmd)
    }

    fn set_inputs(&mut self, r: &Reading) -> Result<(), Fault> {
        let n = self.n;
        self.inputs[..n].copy_from_slice(&r.q[..n]);
        let mut k = n;
        for v in [r.pitch, r.pitch_rate] {
            if k < self.inputs.len() {
                self.inputs[k] = v;
                k += 1;
            }
        }
        self.instance
            .set_real(&self.inputs_vr, &self.inputs)
            .map_err(|e| Fault::new("controller", e.to_string()))
    }

    fn outputs(&mut self, cmd: &mut Command, extra: &mut [f64]) -> Result<(), Fault> {
        let e = |e: crate::fmu_host::Error| Fault::new("controller", e.to_string());
        self.instance
            .get_real(&self.outputs_vr, &mut self.outputs)
            .map_err(e)?;
        let n = self.n;
        cmd.q[..n].copy_from_slice(&self.outputs[..n]);
        let mut k = n;
        if self.has_qd {
            cmd.qd[..n].copy_from_slice(&self.outputs[n..2 * n]);
            k = 2 * n;
        }
        for (j, &(i, _)) in self.extra_real.iter().enumerate() {
            extra[i] = self.outputs[k + j];
        }
        if !self.int_vr.is_empty() {
            self.instance
                .get_integer(&self.int_vr, &mut self.ints)
                .map_err(e)?;
            for (j, &(i, _)) in self.extra_int.iter().enumerate() {
                extra[i] = f64::from(self.ints[j]);
            }
        }
        Ok(())
    }

    /// One step: the reading in, fmi2DoStep(t, h), the command and the extra outputs out.
    pub fn step(
        &mut self,
        t: f64,
        h: f64,
        r: &Reading,
        cmd: &mut Command,
        extra: &mut [f64],
    ) -> Result<(), Fault> {
        self.set_inputs(r)?;
        match self.instance.do_step(t, h, true) {
            Ok(crate::fmu_host::StepOutcome::Completed) => {}
            Ok(other) => {
                return Err(Fault::new(
                    "controller",
                    format!("fmi2DoStep at t = {t} s: {other:?}"),
                ))
            }
            Err(e) => return Err(Fault::new("controller", e.to_string())),
        }
        self.outputs(cmd, extra)
    }

    /// fmi2Terminate (after the loop).
    pub fn terminate(&mut self) {
        let _ = self.instance.terminate();
    }
}
