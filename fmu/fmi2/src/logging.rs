//! Logging through the importer's `fmi2CallbackLogger`.
//!
//! Messages are formatted in Rust and handed to the variadic callback as the single argument of a
//! constant `"%s"` format, so a '%' in a message (a path, a percentage) can never be read as a
//! conversion by the importer's printf. Categories are a bit mask: declared in the XML
//! (`<LogCategories>`), switched by fmi2SetDebugLogging, and checked *before* formatting so a
//! disabled category costs one AND.

use std::ffi::{CStr, CString};
use std::fmt;

use crate::ffi::*;

/// A log category of the layer; the discriminant is the bit index in the mask.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Category {
    /// Model events worth telling the user (e.g. a limit became active).
    Events = 0,
    /// Everything logged with fmi2Warning.
    StatusWarning = 1,
    /// Everything logged with fmi2Discard.
    StatusDiscard = 2,
    /// Everything logged with fmi2Error (refused calls, refused inputs, model errors).
    StatusError = 3,
    /// Everything logged with fmi2Fatal.
    StatusFatal = 4,
    /// A trace of every FMI call with its arguments (very verbose; for debugging importers).
    FmiCalls = 5,
}

impl Category {
    pub const ALL: [Category; 6] = [
        Category::Events,
        Category::StatusWarning,
        Category::StatusDiscard,
        Category::StatusError,
        Category::StatusFatal,
        Category::FmiCalls,
    ];

    /// The name used in `<LogCategories>` and fmi2SetDebugLogging (FMI's recommended names).
    pub const fn name(self) -> &'static CStr {
        match self {
            Category::Events => c"logEvents",
            Category::StatusWarning => c"logStatusWarning",
            Category::StatusDiscard => c"logStatusDiscard",
            Category::StatusError => c"logStatusError",
            Category::StatusFatal => c"logStatusFatal",
            Category::FmiCalls => c"logFmiCalls",
        }
    }

    pub const fn description(self) -> &'static str {
        match self {
            Category::Events => "Model events (limits, damping, saturation becoming active)",
            Category::StatusWarning => "Messages of calls that return fmi2Warning",
            Category::StatusDiscard => "Messages of calls that return fmi2Discard",
            Category::StatusError => {
                "Messages of calls that return fmi2Error (refused calls and inputs)"
            }
            Category::StatusFatal => "Messages of calls that return fmi2Fatal",
            Category::FmiCalls => "A trace of every FMI function call",
        }
    }

    pub fn from_name(name: &[u8]) -> Option<Category> {
        Category::ALL
            .into_iter()
            .find(|c| c.name().to_bytes() == name)
    }

    const fn bit(self) -> u32 {
        1 << self as u32
    }

    /// The category a message of `status` belongs to.
    pub const fn for_status(status: fmi2Status) -> Category {
        if status == fmi2Warning {
            Category::StatusWarning
        } else if status == fmi2Discard {
            Category::StatusDiscard
        } else if status == fmi2Error {
            Category::StatusError
        } else if status == fmi2Fatal {
            Category::StatusFatal
        } else {
            Category::Events
        }
    }
}

/// Mask of every category.
pub const ALL_CATEGORIES: u32 = (1 << Category::ALL.len()) - 1;
/// With `loggingOn = false` the importer still hears about errors: a refused call without a
/// message is a support request waiting to happen. The importer can still switch them off.
pub const ERRORS_ONLY: u32 = Category::StatusError.bit() | Category::StatusFatal.bit();

/// The importer's callback plus what every message carries: the (copied) instance name and the
/// echoed `componentEnvironment`.
pub struct Logger {
    callback: fmi2CallbackLogger,
    environment: fmi2ComponentEnvironment,
    instance_name: CString,
    mask: u32,
}

impl fmt::Debug for Logger {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Logger")
            .field("instance_name", &self.instance_name)
            .field("mask", &self.mask)
            .finish()
    }
}

impl Logger {
    pub fn new(
        callback: fmi2CallbackLogger,
        environment: fmi2ComponentEnvironment,
        instance_name: &CStr,
        logging_on: bool,
    ) -> Self {
        Logger {
            callback,
            environment,
            instance_name: instance_name.to_owned(),
            mask: if logging_on {
                ALL_CATEGORIES
            } else {
                ERRORS_ONLY
            },
        }
    }

    /// A logger that drops everything (used by unit tests of models).
    pub fn silent() -> Self {
        Logger {
            callback: None,
            environment: std::ptr::null_mut(),
            instance_name: CString::default(),
            mask: 0,
        }
    }

    pub fn instance_name(&self) -> &CStr {
        &self.instance_name
    }

    pub fn enabled(&self, category: Category) -> bool {
        self.callback.is_some() && self.mask & category.bit() != 0
    }

    pub fn set_enabled(&mut self, category: Category, on: bool) {
        if on {
            self.mask |= category.bit();
        } else {
            self.mask &= !category.bit();
        }
    }

    pub fn set_all(&mut self, on: bool) {
        self.mask = if on { ALL_CATEGORIES } else { 0 };
    }

    /// Logs `args` with `status` in `category`, if that category is enabled.
    pub fn log(&self, status: fmi2Status, category: Category, args: fmt::Arguments<'_>) {
        if !self.enabled(category) {
            return;
        }
        let Some(callback) = self.callback else {
            return;
        };
        let text = fmt::format(args);
        // An interior NUL would truncate the C string; replace it rather than drop the message.
        let message = CString::new(text.replace('\0', "\u{FFFD}")).unwrap_or_default();
        // SAFETY: the callback was supplied by the importer for exactly this use; every string
        // argument is a valid NUL-terminated C string that outlives the call, and the variadic
        // argument matches the "%s" conversion (a `const char*`).
        unsafe {
            callback(
                self.environment,
                self.instance_name.as_ptr(),
                status,
                category.name().as_ptr(),
                c"%s".as_ptr(),
                message.as_ptr(),
            );
        }
    }

    /// An informational model event (category logEvents).
    pub fn event(&self, args: fmt::Arguments<'_>) {
        self.log(fmi2OK, Category::Events, args);
    }

    /// A warning (category logStatusWarning).
    pub fn warning(&self, args: fmt::Arguments<'_>) {
        self.log(fmi2Warning, Category::StatusWarning, args);
    }

    /// An error (category logStatusError).
    pub fn error(&self, args: fmt::Arguments<'_>) {
        self.log(fmi2Error, Category::StatusError, args);
    }
}
