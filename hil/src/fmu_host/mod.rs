//! FMI 2.0 Co-Simulation FMU host: loads any FMI 2.0 CS FMU, not only this project's.
//!
//! [`Fmu::load`] unpacks the `.fmu` (a zip) into a private temporary folder (removed when the last
//! user is dropped), reads `modelDescription.xml` ([`ModelDescription`]), checks the GUID, dlopens
//! `binaries/linux64/<modelIdentifier>.so` with `RTLD_NOW | RTLD_LOCAL` and resolves the fmi2
//! functions a Co-Simulation master calls. [`Fmu::instantiate`] makes an [`Instance`]
//! (fmi2Instantiate with fmi2CoSimulation, the `file:///…/resources/` URI, and callbacks whose
//! logger is the C shim of `hil/csrc`, `allocateMemory = calloc`, `freeMemory = free`), whose
//! methods are the FMI calls with statuses mapped to [`Result`] and the FMU's log lines attached
//! to each error.
//!
//! ```no_run
//! use uvms_hil::fmu_host::{Fmu, StepOutcome};
//! # fn main() -> Result<(), uvms_hil::fmu_host::Error> {
//! let fmu = Fmu::load("target/fmu/UvmsFloaterPlant.fmu")?;
//! let q_cmd = fmu.variable("q_cmd_1")?.value_reference;
//! let pitch = fmu.variable("pitch")?.value_reference;
//! let mut plant = fmu.instantiate("plant", false)?;
//! plant.setup_experiment(None, 0.0, None)?;
//! plant.enter_initialization_mode()?;
//! plant.exit_initialization_mode()?;
//! let mut out = [0.0];
//! for k in 0..100 {
//!     plant.set_real(&[q_cmd], &[0.2])?;
//!     assert_eq!(plant.do_step(k as f64 * 1e-3, 1e-3, true)?, StepOutcome::Completed);
//!     plant.get_real(&[pitch], &mut out)?;
//! }
//! # Ok(()) }
//! ```
//!
//! Log lines: every instance has its own [`LogSink`] (the `componentEnvironment` points at the
//! instance's own environment; there is no global state), [`StderrSink`] unless another is given.
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

mod error;
mod ffi;
mod instance;
pub mod log_ring;
mod logger;
mod model_description;

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicUsize;
use std::sync::Arc;

pub use error::{Error, LogLines, Result, Status};
pub use instance::{FmuState, Instance, InstanceState, StepOutcome};
pub use log_ring::{LogRing, RingSink};
pub use logger::{LogRecord, LogSink, MemorySink, StderrSink};
pub use model_description::{
    Causality, CoSimulation, DefaultExperiment, Initial, ModelDescription, ScalarVariable,
    StartValue, ValueReference, Variability, VariableRef, VariableType, XmlError,
};

/// The FMI 2.0 platform folder of the binaries this host can load.
#[cfg(target_pointer_width = "64")]
pub const PLATFORM: &str = "linux64";
/// The FMI 2.0 platform folder of the binaries this host can load.
#[cfg(target_pointer_width = "32")]
pub const PLATFORM: &str = "linux32";

/// How to load an FMU.
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// Refuse the FMU unless its GUID is this one.
    pub expected_guid: Option<String>,
    /// Where the private unpack folder is created (default: the system's temporary folder,
    /// `$TMPDIR` or /tmp; it must allow mapping executable code, i.e. not be mounted noexec).
    pub unpack_parent: Option<PathBuf>,
}

/// What the instances of one load share: the unpacked folder, the library and its functions.
/// Field order is drop order: the library is closed before the folder is removed.
pub(crate) struct Shared {
    pub(crate) api: ffi::Api,
    _library: ffi::Library,
    pub(crate) path: PathBuf,
    pub(crate) model_description: ModelDescription,
    pub(crate) resource_uri: String,
    binary: PathBuf,
    version: String,
    types_platform: String,
    pub(crate) live_instances: AtomicUsize,
    dir: tempfile::TempDir,
}

/// A loaded FMU. Cheap to clone (the load is shared); the unpacked folder is removed and the
/// library closed when the last clone and the last instance are gone.
#[derive(Clone)]
pub struct Fmu {
    shared: Arc<Shared>,
    sink: Arc<dyn LogSink>,
}

impl std::fmt::Debug for Fmu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fmu")
            .field("path", &self.shared.path)
            .field("model_name", &self.shared.model_description.model_name)
            .field("unpacked", &self.shared.dir.path())
            .finish()
    }
}

/// Percent-encodes an absolute path as a `file://` URI (RFC 8089: `file:///abs/path`).
fn file_uri(path: &Path) -> String {
    use std::os::unix::ffi::OsStrExt;
    let mut uri = String::from("file://");
    for &b in path.as_os_str().as_bytes() {
        if b.is_ascii_alphanumeric() || b"/-._~".contains(&b) {
            uri.push(char::from(b));
        } else {
            uri.push_str(&format!("%{b:02X}"));
        }
    }
    uri
}

/// A model identifier becomes a file name and the prefix of C function names: refuse anything
/// else than a C identifier (in particular '/' and "..").
fn valid_model_identifier(id: &str) -> bool {
    let mut chars = id.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

impl Fmu {
    /// Loads the FMU at `path` (see the module documentation).
    pub fn load(path: impl AsRef<Path>) -> Result<Fmu> {
        Fmu::load_with(path, &LoadOptions::default())
    }

    /// Loads the FMU at `path` and refuses it unless its GUID is `expected_guid`.
    pub fn load_expecting_guid(path: impl AsRef<Path>, expected_guid: &str) -> Result<Fmu> {
        Fmu::load_with(
            path,
            &LoadOptions {
                expected_guid: Some(expected_guid.to_owned()),
                ..LoadOptions::default()
            },
        )
    }

    /// Loads the FMU at `path` with `options`.
    pub fn load_with(path: impl AsRef<Path>, options: &LoadOptions) -> Result<Fmu> {
        let path = path.as_ref().to_path_buf();
        let not_an_fmu = |reason: String| Error::NotAnFmu {
            path: path.clone(),
            reason,
        };
        let meta = std::fs::metadata(&path).map_err(|source| Error::Open {
            path: path.clone(),
            source,
        })?;
        if meta.is_dir() {
            return Err(not_an_fmu(
                "it is a directory; an .fmu file (a zip archive) is expected".into(),
            ));
        }
        let file = File::open(&path).map_err(|source| Error::Open {
            path: path.clone(),
            source,
        })?;
        let mut archive = zip::ZipArchive::new(file)
            .map_err(|e| not_an_fmu(format!("not a zip archive ({e})")))?;
        if archive.index_for_name("modelDescription.xml").is_none() {
            let nested = archive
                .file_names()
                .filter_map(|n| n.ok().map(|n| n.into_owned()))
                .find(|n| n.ends_with("/modelDescription.xml"));
            return Err(not_an_fmu(match nested {
                Some(n) => format!(
                    "the archive has no modelDescription.xml at its root (it has {n}: zipped with its folder?)"
                ),
                None => "the archive has no modelDescription.xml".into(),
            }));
        }

        let mut builder = tempfile::Builder::new();
        builder.prefix("uvms-hil-fmu-");
        let parent = options
            .unpack_parent
            .clone()
            .unwrap_or_else(std::env::temp_dir);
        // tempdir: created with mode 0700, a private folder.
        let dir = builder.tempdir_in(&parent).map_err(|e| Error::Unpack {
            path: path.clone(),
            into: parent.clone(),
            reason: format!("cannot create a temporary folder: {e}"),
        })?;
        archive.extract(dir.path()).map_err(|e| Error::Unpack {
            path: path.clone(),
            into: dir.path().to_path_buf(),
            reason: e.to_string(),
        })?;

        let md_path = dir.path().join("modelDescription.xml");
        let md_error = |detail: XmlError| Error::ModelDescription {
            path: path.clone(),
            detail,
        };
        let mut bytes = Vec::new();
        File::open(&md_path)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .map_err(|e| {
                md_error(XmlError {
                    line: None,
                    message: format!("cannot read it after unpacking: {e}"),
                })
            })?;
        let text = String::from_utf8(bytes).map_err(|e| {
            md_error(XmlError {
                line: None,
                message: format!(
                    "not UTF-8 (invalid byte at offset {})",
                    e.utf8_error().valid_up_to()
                ),
            })
        })?;
        let model_description = ModelDescription::parse(&text).map_err(md_error)?;

        if let Some(expected) = &options.expected_guid {
            if expected.trim() != model_description.guid.trim() {
                return Err(Error::GuidMismatch {
                    path,
                    expected: expected.clone(),
                    found: model_description.guid.clone(),
                });
            }
        }

        let id = &model_description.co_simulation.model_identifier;
        if !valid_model_identifier(id) {
            return Err(md_error(XmlError {
                line: None,
                message: format!(
                    "modelIdentifier \"{id}\" is not a valid C identifier (it names the binary and its functions)"
                ),
            }));
        }
        let relative = format!("binaries/{PLATFORM}/{id}.so");
        let binary = dir.path().join(&relative);
        if !binary.is_file() {
            let mut platforms: Vec<String> = std::fs::read_dir(dir.path().join("binaries"))
                .map(|entries| {
                    entries
                        .filter_map(|e| e.ok())
                        .map(|e| e.file_name().to_string_lossy().into_owned())
                        .collect()
                })
                .unwrap_or_default();
            platforms.sort();
            let available = if platforms.is_empty() {
                "the FMU has no binaries at all".to_owned()
            } else {
                format!("the FMU has binaries for: {}", platforms.join(", "))
            };
            return Err(Error::MissingBinary {
                path,
                expected: relative,
                available,
            });
        }
        let library = ffi::Library::open(&binary).map_err(|message| Error::Load {
            path: path.clone(),
            binary: relative.clone(),
            message,
        })?;
        let cs = &model_description.co_simulation;
        let needs = ffi::Needs {
            state: cs.can_get_and_set_fmu_state,
            serialize: cs.can_serialize_fmu_state,
            directional_derivative: cs.provides_directional_derivative,
        };
        let api = ffi::Api::resolve(&library, &needs).map_err(|m| Error::MissingSymbol {
            path: path.clone(),
            binary: relative.clone(),
            symbol: m.symbol,
            why: m.why,
        })?;
        let load_error = |message: String| Error::Load {
            path: path.clone(),
            binary: relative.clone(),
            message,
        };
        let version = ffi::call_string_fn(api.get_version)
            .ok_or_else(|| load_error("fmi2GetVersion returned NULL".into()))?;
        if version != "2.0" {
            return Err(load_error(format!(
                "fmi2GetVersion returned \"{version}\", not \"2.0\""
            )));
        }
        let types_platform = ffi::call_string_fn(api.get_types_platform)
            .ok_or_else(|| load_error("fmi2GetTypesPlatform returned NULL".into()))?;
        if types_platform != "default" {
            return Err(load_error(format!(
                "fmi2GetTypesPlatform returned \"{types_platform}\", not \"default\""
            )));
        }

        // FMI 2.0 has no rule on the trailing slash; fmpy and most importers send one, and FMUs
        // that concatenate file names to the location rely on it.
        let resources = dir.path().join("resources");
        if !resources.is_dir() {
            std::fs::create_dir_all(&resources).map_err(|e| Error::Unpack {
                path: path.clone(),
                into: dir.path().to_path_buf(),
                reason: format!("cannot create resources/: {e}"),
            })?;
        }
        let resource_uri = format!("{}/", file_uri(&resources));

        Ok(Fmu {
            shared: Arc::new(Shared {
                api,
                _library: library,
                path,
                model_description,
                resource_uri,
                binary,
                version,
                types_platform,
                live_instances: AtomicUsize::new(0),
                dir,
            }),
            sink: Arc::new(StderrSink),
        })
    }

    /// The `.fmu` file as given to [`Fmu::load`].
    pub fn path(&self) -> &Path {
        &self.shared.path
    }

    /// The private folder the FMU was unpacked into (removed on drop).
    pub fn unpacked_dir(&self) -> &Path {
        self.shared.dir.path()
    }

    /// The shared library that was loaded.
    pub fn binary_path(&self) -> &Path {
        &self.shared.binary
    }

    /// The `fmuResourceLocation` passed to fmi2Instantiate.
    pub fn resource_uri(&self) -> &str {
        &self.shared.resource_uri
    }

    /// fmi2GetVersion (always "2.0": anything else is refused at load).
    pub fn version(&self) -> &str {
        &self.shared.version
    }

    /// fmi2GetTypesPlatform (always "default").
    pub fn types_platform(&self) -> &str {
        &self.shared.types_platform
    }

    pub fn model_description(&self) -> &ModelDescription {
        &self.shared.model_description
    }

    /// The value reference, type and causality of the variable called `name`.
    pub fn variable(&self, name: &str) -> Result<VariableRef> {
        self.shared
            .model_description
            .lookup(name)
            .ok_or_else(|| Error::UnknownVariable {
                path: self.shared.path.clone(),
                name: name.to_owned(),
            })
    }

    /// The sink of the instances made by [`Fmu::instantiate`] from now on.
    pub fn set_log_sink(&mut self, sink: Arc<dyn LogSink>) {
        self.sink = sink;
    }

    /// fmi2Instantiate (Co-Simulation) with this FMU's log sink.
    pub fn instantiate(&self, name: &str, logging_on: bool) -> Result<Instance> {
        Instance::new(self.shared.clone(), name, logging_on, self.sink.clone())
    }

    /// fmi2Instantiate (Co-Simulation) with its own log sink.
    pub fn instantiate_with_sink(
        &self,
        name: &str,
        logging_on: bool,
        sink: Arc<dyn LogSink>,
    ) -> Result<Instance> {
        Instance::new(self.shared.clone(), name, logging_on, sink)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_uris_are_percent_encoded() {
        assert_eq!(
            file_uri(Path::new("/tmp/a b/100%/résumé")),
            "file:///tmp/a%20b/100%25/r%C3%A9sum%C3%A9"
        );
        assert_eq!(file_uri(Path::new("/x/y_z-1.~")), "file:///x/y_z-1.~");
    }

    #[test]
    fn handles_cross_threads() {
        fn send_sync<T: Send + Sync>() {}
        fn send<T: Send>() {}
        send_sync::<Fmu>();
        send::<Instance>();
        send::<FmuState>();
        send_sync::<MemorySink>();
    }

    #[test]
    fn model_identifiers_must_be_c_identifiers() {
        assert!(valid_model_identifier("UvmsFloaterPlant"));
        assert!(valid_model_identifier("_a1"));
        assert!(!valid_model_identifier(""));
        assert!(!valid_model_identifier("../evil"));
        assert!(!valid_model_identifier("a/b"));
        assert!(!valid_model_identifier("1a"));
    }
}
