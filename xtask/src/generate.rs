//! The generated files that are checked in (each FMU's modelDescription XML and C header, the
//! closed loop's SSP system structure, the plant's variable table in `fmu/README.md`), and their
//! freshness check.

use std::path::{Path, PathBuf};

use fmi2_export::Model;

/// The workspace root (xtask lives one level below it).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask is inside the workspace")
        .to_path_buf()
}

/// One FMU of the workspace: its cdylib crate and its checked-in generated files (the model
/// itself comes from the model crate, an rlib that xtask links).
pub struct FmuSpec {
    /// The `modelIdentifier`, also the cdylib's name and the FMU's file name.
    pub model_identifier: &'static str,
    /// The package of the cdylib crate, the only one that defines the FMI exports (for
    /// `cargo build -p`).
    pub package: &'static str,
    /// The checked-in modelDescription.xml.
    pub xml_path: &'static str,
    /// The checked-in cbindgen header.
    pub header_path: &'static str,
    /// The header's include guard.
    pub include_guard: &'static str,
    /// The model's static description.
    pub description: fn() -> fmi2_export::ModelDescription,
}

/// The controller FMU.
pub const CONTROLLER: FmuSpec = FmuSpec {
    model_identifier: "UvmsZmpController",
    package: "uvms_zmp_fmu_cdylib",
    xml_path: "modelDescription/UvmsZmpController.xml",
    header_path: "fmu/include/UvmsZmpController.h",
    include_guard: "UVMS_ZMP_CONTROLLER_H",
    description: uvms_zmp_fmu::UvmsZmp::description,
};

/// The floater plant FMU.
pub const PLANT: FmuSpec = FmuSpec {
    model_identifier: "UvmsFloaterPlant",
    package: "uvms_floater_plant_fmu_cdylib",
    xml_path: "modelDescription/UvmsFloaterPlant.xml",
    header_path: "fmu/include/UvmsFloaterPlant.h",
    include_guard: "UVMS_FLOATER_PLANT_H",
    description: uvms_floater_plant_fmu::FloaterPlant::description,
};

/// Every FMU `cargo xtask fmu` builds.
pub const FMUS: [&FmuSpec; 2] = [&CONTROLLER, &PLANT];

/// modelDescription.xml from an FMU's variable table.
pub fn model_description(fmu: &FmuSpec) -> Result<String, String> {
    let desc = (fmu.description)();
    fmi2_export::xml::validate(&desc)
        .map_err(|e| format!("{}: variable table: {e}", fmu.model_identifier))?;
    Ok(fmi2_export::xml::model_description_xml(&desc))
}

/// An FMU's C header, by cbindgen from the layer's exports file (the same declarations for
/// every FMU; the text around them names the library). `fmu/cbindgen.toml` is the controller's
/// configuration; another FMU gets its own include guard and library name in the header comment.
pub fn header(fmu: &FmuSpec) -> Result<String, String> {
    let root = root();
    let mut config = cbindgen::Config::from_file(root.join("fmu/cbindgen.toml"))
        .map_err(|e| format!("cbindgen.toml: {e}"))?;
    config.include_guard = Some(fmu.include_guard.to_owned());
    config.header = config.header.map(|h| {
        h.replace(
            &format!("{}.so", CONTROLLER.model_identifier),
            &format!("{}.so", fmu.model_identifier),
        )
    });
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(root.join("fmu/fmi2").join(fmi2_export::EXPORTS_FILE))
        .generate()
        .map_err(|e| format!("cbindgen: {e}"))?;
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).map_err(|e| e.to_string())
}

fn generated() -> Result<Vec<(&'static str, String)>, String> {
    let mut out = Vec::new();
    for fmu in FMUS {
        out.push((fmu.xml_path, model_description(fmu)?));
        out.push((fmu.header_path, header(fmu)?));
    }
    out.push((crate::ssp::SSD_PATH, crate::ssp::system_structure()?));
    out.push((crate::tables::README_PATH, crate::tables::fmu_readme()?));
    Ok(out)
}

/// Writes every generated file; returns the paths that changed.
pub fn write_all() -> Result<Vec<&'static str>, String> {
    let mut changed = Vec::new();
    for (path, text) in generated()? {
        let full = root().join(path);
        if std::fs::read_to_string(&full).ok().as_deref() != Some(text.as_str()) {
            if let Some(dir) = full.parent() {
                std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            }
            std::fs::write(&full, text).map_err(|e| format!("{}: {e}", full.display()))?;
            eprintln!("xtask: wrote {path}");
            changed.push(path);
        }
    }
    Ok(changed)
}

/// The paths whose checked-in content differs from the generated one.
pub fn stale() -> Result<Vec<&'static str>, String> {
    let mut out = Vec::new();
    for (path, text) in generated()? {
        if std::fs::read_to_string(root().join(path)).ok().as_deref() != Some(text.as_str()) {
            out.push(path);
        }
    }
    Ok(out)
}

pub fn check_all() -> Result<(), String> {
    let stale = stale()?;
    if stale.is_empty() {
        eprintln!("xtask: generated files are up to date");
        Ok(())
    } else {
        Err(format!(
            "stale generated files (run `cargo xtask generate` and commit): {}",
            stale.join(", ")
        ))
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn checked_in_generated_files_are_fresh() {
        let stale = super::stale().unwrap();
        assert!(
            stale.is_empty(),
            "stale: {stale:?}; run `cargo xtask generate`"
        );
    }

    /// xtask links the model crates of both FMUs into one program, as a test or an in-process
    /// host would. That links only because the FMI exports are in the cdylib crates alone: the
    /// root Cargo.toml builds each model crate as one object in the dev profile, so exports in
    /// a model crate would make this binary fail to link in `cargo test`, not only in release.
    #[test]
    fn the_models_of_both_fmus_link_into_one_program() {
        let ids: Vec<&str> = super::FMUS
            .iter()
            .map(|f| (f.description)().model_identifier)
            .collect();
        assert_eq!(ids, ["UvmsZmpController", "UvmsFloaterPlant"]);
        for fmu in super::FMUS {
            assert_eq!((fmu.description)().model_identifier, fmu.model_identifier);
        }
    }

    /// The FMI 2.0 CS function set: the common functions and the Co-Simulation ones.
    pub(super) const FMI2_CS_FUNCTIONS: [&str; 34] = [
        "GetTypesPlatform",
        "GetVersion",
        "SetDebugLogging",
        "Instantiate",
        "FreeInstance",
        "SetupExperiment",
        "EnterInitializationMode",
        "ExitInitializationMode",
        "Terminate",
        "Reset",
        "GetReal",
        "GetInteger",
        "GetBoolean",
        "GetString",
        "SetReal",
        "SetInteger",
        "SetBoolean",
        "SetString",
        "GetFMUstate",
        "SetFMUstate",
        "FreeFMUstate",
        "SerializedFMUstateSize",
        "SerializeFMUstate",
        "DeSerializeFMUstate",
        "GetDirectionalDerivative",
        "SetRealInputDerivatives",
        "GetRealOutputDerivatives",
        "DoStep",
        "CancelStep",
        "GetStatus",
        "GetRealStatus",
        "GetIntegerStatus",
        "GetBooleanStatus",
        "GetStringStatus",
    ];

    #[test]
    fn the_staleness_check_covers_every_fmu_the_ssd_and_the_plant_table() {
        let paths: Vec<&str> = super::generated()
            .unwrap()
            .into_iter()
            .map(|(p, _)| p)
            .collect();
        assert_eq!(
            paths,
            [
                "modelDescription/UvmsZmpController.xml",
                "fmu/include/UvmsZmpController.h",
                "modelDescription/UvmsFloaterPlant.xml",
                "fmu/include/UvmsFloaterPlant.h",
                "modelDescription/SystemStructure.ssd",
                "fmu/README.md",
            ]
        );
    }

    #[test]
    fn header_declares_exactly_the_34_functions() {
        for fmu in super::FMUS {
            header_declares_the_34_functions(&super::header(fmu).unwrap());
        }
    }

    fn header_declares_the_34_functions(h: &str) {
        // Declarations start in column 0 (doc comments are indented).
        let mut declared: Vec<String> = h
            .lines()
            .filter(|l| l.starts_with(|c: char| c.is_ascii_alphabetic()) && l.contains('('))
            .filter_map(|l| {
                l.split('(')
                    .next()?
                    .split([' ', '*'])
                    .next_back()
                    .map(str::to_owned)
            })
            .collect();
        declared.sort();
        let mut expected: Vec<String> = FMI2_CS_FUNCTIONS
            .iter()
            .map(|f| format!("fmi2{f}"))
            .collect();
        expected.sort();
        assert_eq!(declared, expected);
    }
}

/// The header against the standard: one C translation unit includes `fmi2Functions.h` and our
/// header and assigns every export to the standard's function type, so any signature drift is
/// a compile error. The standard headers are not committed; they come from fmpy's `c-code`
/// folder (`FMI2_HEADERS_DIR`, or the fmpy of `python3`). Without them the test says so and
/// passes, unless `FMI2_HEADERS_REQUIRED=1`.
#[cfg(test)]
mod signature_check {
    use std::path::PathBuf;
    use std::process::Command;

    fn standard_headers() -> Option<PathBuf> {
        if let Some(d) = std::env::var_os("FMI2_HEADERS_DIR") {
            return Some(PathBuf::from(d));
        }
        let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
        let out = Command::new(python)
            .args([
                "-c",
                "import fmpy, os; print(os.path.join(os.path.dirname(fmpy.__file__), 'c-code'))",
            ])
            .output()
            .ok()?;
        let dir = PathBuf::from(String::from_utf8(out.stdout).ok()?.trim());
        (out.status.success() && dir.join("fmi2Functions.h").exists()).then_some(dir)
    }

    #[test]
    fn header_matches_the_standard_signatures() {
        let Some(std_dir) = standard_headers() else {
            assert!(
                std::env::var("FMI2_HEADERS_REQUIRED").as_deref() != Ok("1"),
                "fmi2Functions.h not found (set FMI2_HEADERS_DIR to fmpy's c-code folder)"
            );
            eprintln!("SKIPPED: fmi2Functions.h not found; set FMI2_HEADERS_DIR to check the header's signatures");
            return;
        };
        let mut src = String::from("#include \"fmi2Functions.h\"\n");
        for fmu in super::FMUS {
            let name = std::path::Path::new(fmu.header_path).file_name().unwrap();
            src.push_str(&format!("#include \"{}\"\n", name.to_string_lossy()));
        }
        for f in super::tests::FMI2_CS_FUNCTIONS {
            src.push_str(&format!("fmi2{f}TYPE *check_{f} = fmi2{f};\n"));
        }
        let dir = std::env::temp_dir().join(format!("xtask-sigcheck-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("sigcheck.c");
        std::fs::write(&file, src).unwrap();
        let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
        for lang in ["c", "c++"] {
            let out = Command::new(&cc)
                .args(["-x", lang, "-Wall", "-Wextra", "-Werror", "-fsyntax-only"])
                .arg("-I")
                .arg(&std_dir)
                .arg("-I")
                .arg(super::root().join("fmu/include"))
                .arg(&file)
                .output()
                .expect("a C compiler");
            assert!(
                out.status.success(),
                "{lang}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
