//! modelDescription.xml from the variable table, and the GUID derived from it.
//!
//! The GUID is a 128-bit FNV-1a hash of the XML rendered with an empty `guid` attribute, written
//! in the usual `{8-4-4-4-12}` form. It changes whenever anything the importer can see changes,
//! and the runtime computes the same value from the same table at fmi2Instantiate, so an FMU whose
//! XML and binary disagree is refused.

use std::fmt::Write as _;

use crate::logging::Category;
use crate::model::*;

/// The name written into `generationTool`.
pub const GENERATION_TOOL: &str = concat!("fmi2_export ", env!("CARGO_PKG_VERSION"));

/// Renders the complete modelDescription.xml.
pub fn model_description_xml(desc: &ModelDescription) -> String {
    render(desc, &guid(desc))
}

/// The GUID of a description.
pub fn guid(desc: &ModelDescription) -> String {
    let h = fnv1a128(render(desc, "").as_bytes());
    let hex = format!("{h:032x}");
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &hex[0..8],
        &hex[8..12],
        &hex[12..16],
        &hex[16..20],
        &hex[20..32]
    )
}

/// FNV-1a, 128 bit.
pub fn fnv1a128(data: &[u8]) -> u128 {
    let mut h: u128 = 0x6c62_272e_07bb_0142_62b8_2175_6295_c58d;
    for &b in data {
        h ^= b as u128;
        h = h.wrapping_mul(0x0000_0000_0100_0000_0000_0000_0000_013b);
    }
    h
}

/// Checks the table for what the XML cannot express or importers reject: duplicate names or
/// value references, undeclared units, inputs without start values, dangling dependencies.
pub fn validate(desc: &ModelDescription) -> Result<(), String> {
    let mut names = std::collections::HashSet::new();
    let mut refs = std::collections::HashSet::new();
    for v in &desc.variables {
        if !names.insert(v.name) {
            return Err(format!("duplicate variable name '{}'", v.name));
        }
        if !refs.insert((v.ty.base() as u8, v.value_reference)) {
            return Err(format!(
                "duplicate value reference {} ({:?}) at '{}'",
                v.value_reference,
                v.ty.base(),
                v.name
            ));
        }
        if v.value_reference >= crate::instance::MAX_VALUE_REFERENCE {
            return Err(format!(
                "value reference of '{}' is too large for the routing table",
                v.value_reference
            ));
        }
        if v.description.is_empty() {
            return Err(format!("variable '{}' has no description", v.name));
        }
        if let VarType::Real { unit: Some(u), .. } = &v.ty {
            if !desc.units.iter().any(|d| d.name == *u) {
                return Err(format!(
                    "variable '{}' uses the undeclared unit '{u}'",
                    v.name
                ));
            }
        }
        let has_start = match &v.ty {
            VarType::Real { start, .. } => start.is_some(),
            VarType::Integer { start, .. } => start.is_some(),
            VarType::Boolean { start } => start.is_some(),
            VarType::String { start } => start.is_some(),
        };
        let needs_start = matches!(v.causality, Causality::Input | Causality::Parameter)
            || matches!(v.initial, Some(Initial::Exact | Initial::Approx));
        if needs_start != has_start {
            return Err(format!(
                "variable '{}': start value {} (causality {:?}, initial {:?})",
                v.name,
                if has_start { "not allowed" } else { "required" },
                v.causality,
                v.initial
            ));
        }
        if let Dependencies::On(deps) = &v.dependencies {
            for d in deps {
                if !desc.variables.iter().any(|w| w.name == *d) {
                    return Err(format!(
                        "variable '{}' depends on the unknown variable '{d}'",
                        v.name
                    ));
                }
            }
        }
    }
    Ok(())
}

fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// Shortest text that reads back to the same f64 (Rust's `Display` guarantees the round trip).
fn real(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v.is_infinite() {
        if v > 0.0 {
            "INF".into()
        } else {
            "-INF".into()
        }
    } else {
        format!("{v}")
    }
}

fn causality(c: Causality) -> &'static str {
    match c {
        Causality::Parameter => "parameter",
        Causality::CalculatedParameter => "calculatedParameter",
        Causality::Input => "input",
        Causality::Output => "output",
        Causality::Local => "local",
        Causality::Independent => "independent",
    }
}

fn variability(v: Variability) -> &'static str {
    match v {
        Variability::Constant => "constant",
        Variability::Fixed => "fixed",
        Variability::Tunable => "tunable",
        Variability::Discrete => "discrete",
        Variability::Continuous => "continuous",
    }
}

fn initial(i: Initial) -> &'static str {
    match i {
        Initial::Exact => "exact",
        Initial::Approx => "approx",
        Initial::Calculated => "calculated",
    }
}

/// 1-based index of a variable in `<ModelVariables>`.
fn index_of(desc: &ModelDescription, name: &str) -> usize {
    desc.variables
        .iter()
        .position(|v| v.name == name)
        .map_or(0, |i| i + 1)
}

fn dependency_list(desc: &ModelDescription, deps: &Dependencies) -> Option<String> {
    let indices: Vec<usize> = match deps {
        Dependencies::Unknown => return None,
        Dependencies::AllInputs => desc
            .variables
            .iter()
            .enumerate()
            .filter(|(_, v)| v.causality == Causality::Input)
            .map(|(i, _)| i + 1)
            .collect(),
        Dependencies::On(names) => {
            let mut v: Vec<usize> = names.iter().map(|n| index_of(desc, n)).collect();
            v.sort_unstable();
            v
        }
    };
    Some(
        indices
            .iter()
            .map(|i| i.to_string())
            .collect::<Vec<_>>()
            .join(" "),
    )
}

fn render(desc: &ModelDescription, guid: &str) -> String {
    let mut x = String::with_capacity(16 * 1024);
    let w = &mut x;
    // `write!` into a String cannot fail.
    macro_rules! out { ($($t:tt)*) => {{ let _ = writeln!(w, $($t)*); }} }
    out!(r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    out!("<!-- Generated by {GENERATION_TOOL} from the model's variable table. Do not edit. -->");
    out!("<fmiModelDescription");
    out!(r#"  fmiVersion="2.0""#);
    out!(r#"  modelName="{}""#, esc(desc.model_name));
    out!(r#"  guid="{}""#, esc(guid));
    out!(r#"  description="{}""#, esc(desc.description));
    out!(r#"  author="{}""#, esc(desc.author));
    out!(r#"  version="{}""#, esc(desc.version));
    out!(r#"  copyright="{}""#, esc(desc.copyright));
    out!(r#"  license="{}""#, esc(desc.license));
    out!(r#"  generationTool="{}""#, esc(GENERATION_TOOL));
    out!(r#"  variableNamingConvention="flat""#);
    out!(r#"  numberOfEventIndicators="0">"#);
    out!("  <CoSimulation");
    out!(r#"    modelIdentifier="{}""#, esc(desc.model_identifier));
    out!(r#"    needsExecutionTool="false""#);
    out!(r#"    canHandleVariableCommunicationStepSize="true""#);
    out!(r#"    canInterpolateInputs="false""#);
    out!(r#"    maxOutputDerivativeOrder="0""#);
    out!(r#"    canRunAsynchronuously="false""#);
    out!(r#"    canBeInstantiatedOnlyOncePerProcess="false""#);
    out!(r#"    canNotUseMemoryManagementFunctions="true""#);
    out!(r#"    canGetAndSetFMUstate="true""#);
    out!(r#"    canSerializeFMUstate="true""#);
    out!(r#"    providesDirectionalDerivative="false"/>"#);
    if !desc.units.is_empty() {
        out!("  <UnitDefinitions>");
        for u in &desc.units {
            let b = &u.base;
            let mut attrs = String::new();
            for (name, e) in [
                ("kg", b.kg),
                ("m", b.m),
                ("s", b.s),
                ("A", b.A),
                ("K", b.K),
                ("mol", b.mol),
                ("cd", b.cd),
                ("rad", b.rad),
            ] {
                if e != 0 {
                    let _ = write!(attrs, r#" {name}="{e}""#);
                }
            }
            if b.factor != 1.0 && b.factor != 0.0 {
                let _ = write!(attrs, r#" factor="{}""#, real(b.factor));
            }
            if b.offset != 0.0 {
                let _ = write!(attrs, r#" offset="{}""#, real(b.offset));
            }
            if attrs.is_empty() {
                // Dimensionless: no BaseUnit element at all.
                out!(r#"    <Unit name="{}"/>"#, esc(u.name));
            } else {
                out!(r#"    <Unit name="{}">"#, esc(u.name));
                out!("      <BaseUnit{attrs}/>");
                out!("    </Unit>");
            }
        }
        out!("  </UnitDefinitions>");
    }
    out!("  <LogCategories>");
    for c in Category::ALL {
        out!(
            r#"    <Category name="{}" description="{}"/>"#,
            c.name().to_str().unwrap_or_default(),
            esc(c.description())
        );
    }
    out!("  </LogCategories>");
    if let Some(e) = &desc.default_experiment {
        let tol = e
            .tolerance
            .map(|t| format!(r#" tolerance="{}""#, real(t)))
            .unwrap_or_default();
        out!(
            r#"  <DefaultExperiment startTime="{}" stopTime="{}" stepSize="{}"{tol}/>"#,
            real(e.start_time),
            real(e.stop_time),
            real(e.step_size)
        );
    }
    out!("  <ModelVariables>");
    for (i, v) in desc.variables.iter().enumerate() {
        out!("    <!-- index {} -->", i + 1);
        let init = v
            .initial
            .map(|i| format!(r#" initial="{}""#, initial(i)))
            .unwrap_or_default();
        out!(
            r#"    <ScalarVariable name="{}" valueReference="{}" description="{}" causality="{}" variability="{}"{init}>"#,
            esc(v.name),
            v.value_reference,
            esc(v.description),
            causality(v.causality),
            variability(v.variability)
        );
        let elem = match &v.ty {
            VarType::Real {
                unit,
                start,
                min,
                max,
            } => {
                let mut a = String::new();
                if let Some(u) = unit {
                    let _ = write!(a, r#" unit="{}""#, esc(u));
                }
                if let Some(m) = min {
                    let _ = write!(a, r#" min="{}""#, real(*m));
                }
                if let Some(m) = max {
                    let _ = write!(a, r#" max="{}""#, real(*m));
                }
                if let Some(s) = start {
                    let _ = write!(a, r#" start="{}""#, real(*s));
                }
                format!("<Real{a}/>")
            }
            VarType::Integer { start, min, max } => {
                let mut a = String::new();
                if let Some(m) = min {
                    let _ = write!(a, r#" min="{m}""#);
                }
                if let Some(m) = max {
                    let _ = write!(a, r#" max="{m}""#);
                }
                if let Some(s) = start {
                    let _ = write!(a, r#" start="{s}""#);
                }
                format!("<Integer{a}/>")
            }
            VarType::Boolean { start } => match start {
                Some(s) => format!(r#"<Boolean start="{s}"/>"#),
                None => "<Boolean/>".to_string(),
            },
            VarType::String { start } => match start {
                Some(s) => format!(r#"<String start="{}"/>"#, esc(s)),
                None => "<String/>".to_string(),
            },
        };
        out!("      {elem}");
        out!("    </ScalarVariable>");
    }
    out!("  </ModelVariables>");
    out!("  <ModelStructure>");
    let outputs: Vec<(usize, &Variable)> = desc
        .variables
        .iter()
        .enumerate()
        .filter(|(_, v)| v.causality == Causality::Output)
        .collect();
    if !outputs.is_empty() {
        out!("    <Outputs>");
        for (i, v) in &outputs {
            match dependency_list(desc, &v.dependencies) {
                Some(d) => out!(r#"      <Unknown index="{}" dependencies="{d}"/>"#, i + 1),
                None => out!(r#"      <Unknown index="{}"/>"#, i + 1),
            }
        }
        out!("    </Outputs>");
    }
    // FMI 2.0 section 2.2.8: outputs with initial approx/calculated and calculated parameters.
    // Their dependencies during initialization include parameters, so none are claimed.
    let initial_unknowns: Vec<usize> = desc
        .variables
        .iter()
        .enumerate()
        .filter(|(_, v)| {
            (v.causality == Causality::Output
                && matches!(v.initial, Some(Initial::Approx | Initial::Calculated)))
                || v.causality == Causality::CalculatedParameter
        })
        .map(|(i, _)| i + 1)
        .collect();
    if !initial_unknowns.is_empty() {
        out!("    <InitialUnknowns>");
        for i in initial_unknowns {
            out!(r#"      <Unknown index="{i}"/>"#);
        }
        out!("    </InitialUnknowns>");
    }
    out!("  </ModelStructure>");
    out!("</fmiModelDescription>");
    x
}
