//! A real variadic C logger for tests (stable Rust cannot define a variadic function).
//!
//! The C side formats with `vsnprintf(format, args)` exactly as an importer would, then hands
//! the finished line to a Rust sink through `componentEnvironment`. So a test sees what a user
//! would see, including what a misread '%' would do.
#![allow(dead_code)]

use std::ffi::{c_char, c_int, c_void, CStr};
use std::path::PathBuf;
use std::sync::OnceLock;

use fmi2_export::ffi::{fmi2CallbackFunctions, fmi2CallbackLogger};

const C_SOURCE: &str = r#"
#include <stdarg.h>
#include <stdio.h>
typedef void (*sink_t)(void *ctx, const char *name, int status, const char *category, const char *line);
typedef struct { sink_t sink; void *ctx; } env_t;
void test_logger(void *env, const char *name, int status, const char *category, const char *format, ...) {
    char line[8192];
    va_list ap;
    va_start(ap, format);
    vsnprintf(line, sizeof line, format, ap);
    va_end(ap);
    env_t *e = (env_t *)env;
    e->sink(e->ctx, name, status, category, line);
}
"#;

/// One logged message.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    pub instance: String,
    pub status: i32,
    pub category: String,
    pub message: String,
}

/// What `componentEnvironment` points to: the C struct `env_t` followed by the Rust log.
#[repr(C)]
pub struct Env {
    sink: extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char),
    ctx: *mut c_void,
    pub lines: Vec<Line>,
}

extern "C" fn sink(
    ctx: *mut c_void,
    name: *const c_char,
    status: c_int,
    category: *const c_char,
    line: *const c_char,
) {
    // SAFETY: ctx is the Env that owns this sink (set in `Env::new`); the strings are valid C
    // strings for the duration of the call (the logger's arguments and its local buffer).
    unsafe {
        let env = &mut *(ctx as *mut Env);
        let s = |p: *const c_char| CStr::from_ptr(p).to_string_lossy().into_owned();
        env.lines.push(Line {
            instance: s(name),
            status,
            category: s(category),
            message: s(line),
        });
    }
}

fn library() -> &'static PathBuf {
    static LIB: OnceLock<PathBuf> = OnceLock::new();
    LIB.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("fmi2-test-logger-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let src = dir.join("logger.c");
        let lib = dir.join("liblogger.so");
        std::fs::write(&src, C_SOURCE).unwrap();
        let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
        let ok = std::process::Command::new(cc)
            .args(["-shared", "-fPIC", "-O1", "-o"])
            .arg(&lib)
            .arg(&src)
            .status()
            .expect("a C compiler (cc) is needed for the logger tests");
        assert!(ok.success(), "compiling the test logger failed");
        lib
    })
}

/// The variadic C logger function.
pub fn c_logger() -> fmi2CallbackLogger {
    static PTR: OnceLock<usize> = OnceLock::new();
    let addr = *PTR.get_or_init(|| {
        let path = std::ffi::CString::new(library().to_str().unwrap()).unwrap();
        // SAFETY: dlopen/dlsym with valid C strings; the library is never closed.
        unsafe {
            let h = libc::dlopen(path.as_ptr(), libc::RTLD_NOW);
            assert!(!h.is_null(), "dlopen of the test logger failed");
            let f = libc::dlsym(h, c"test_logger".as_ptr());
            assert!(!f.is_null());
            f as usize
        }
    });
    // SAFETY: `addr` is the address of `test_logger`, whose C signature is exactly
    // fmi2CallbackLogger's (variadic included).
    Some(unsafe {
        std::mem::transmute::<
            usize,
            unsafe extern "C" fn(
                *mut c_void,
                *const c_char,
                c_int,
                *const c_char,
                *const c_char,
                ...
            ),
        >(addr)
    })
}

impl Env {
    /// A boxed environment (its address must not move while an instance uses it).
    pub fn new() -> Box<Env> {
        let mut e = Box::new(Env {
            sink,
            ctx: std::ptr::null_mut(),
            lines: Vec::new(),
        });
        e.ctx = &mut *e as *mut Env as *mut c_void;
        e
    }

    /// Callbacks that log into this environment.
    pub fn callbacks(&mut self) -> fmi2CallbackFunctions {
        fmi2CallbackFunctions {
            logger: c_logger(),
            allocateMemory: None,
            freeMemory: None,
            stepFinished: None,
            componentEnvironment: self as *mut Env as *mut c_void,
        }
    }

    pub fn contains(&self, needle: &str) -> bool {
        self.lines.iter().any(|l| l.message.contains(needle))
    }

    pub fn take(&mut self) -> Vec<Line> {
        std::mem::take(&mut self.lines)
    }

    pub fn dump(&self) -> String {
        self.lines
            .iter()
            .map(|l| {
                format!(
                    "[{}] {} {}: {}\n",
                    l.status, l.instance, l.category, l.message
                )
            })
            .collect()
    }
}
