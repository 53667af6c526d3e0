//! Finding the unpacked FMU's `resources/` directory from `fmuResourceLocation`.
//!
//! Importers send every form of file URI there is: `file:///abs/dir` (RFC 8089, with spaces as
//! `%20`), `file:/abs/dir` (fmpy on some versions), `file:////abs/dir` (a Windows-ism that reaches
//! Linux too), `file://localhost/abs/dir`, occasionally a bare path, and NULL. All are accepted.
//! For NULL (or an empty string) the layer looks next to the shared library itself:
//! `<fmu>/binaries/linux64/X.so` -> `<fmu>/resources`.

use std::ffi::{c_void, CStr, OsStr};
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

/// Turns a resource location into a directory path. `Err` explains why it was refused.
pub fn parse_resource_location(location: &str) -> Result<PathBuf, String> {
    let raw = location.trim();
    let rest = if let Some(r) = strip_prefix_ignore_case(raw, "file:") {
        r
    } else if raw.starts_with('/') {
        // A bare absolute path: not a URI, but unambiguous.
        return Ok(PathBuf::from(raw));
    } else {
        return Err(format!(
            "resource location '{location}' is neither a file: URI nor an absolute path"
        ));
    };
    let path_part = if let Some(after) = rest.strip_prefix("//") {
        if after.starts_with('/') {
            // file:///abs or file:////abs: no authority, the path starts at the slashes.
            after
        } else {
            // file://host/abs: only an empty or local host can be reached.
            let (host, path) = after.split_at(after.find('/').unwrap_or(after.len()));
            if !host.eq_ignore_ascii_case("localhost") {
                return Err(format!(
                    "resource location '{location}' names the remote host '{host}'"
                ));
            }
            path
        }
    } else {
        rest
    };
    if !path_part.starts_with('/') {
        return Err(format!(
            "resource location '{location}' is not an absolute path"
        ));
    }
    // Drop any query or fragment, then collapse the leading slashes of the file:////abs form.
    let path_part = path_part.split(['?', '#']).next().unwrap_or(path_part);
    let trimmed = format!("/{}", path_part.trim_start_matches('/'));
    let decoded = percent_decode(&trimmed);
    let decoded = PathBuf::from(OsStr::from_bytes(&decoded));
    // An importer that did not encode a literal '%' sends "100%25" as "100%" or, worse, as a
    // directory that really contains "%41". Prefer the decoded form, unless only the raw form exists.
    let raw_path = PathBuf::from(&trimmed);
    if !decoded.exists() && raw_path.exists() {
        return Ok(raw_path);
    }
    Ok(decoded)
}

fn strip_prefix_ignore_case<'a>(s: &'a str, prefix: &str) -> Option<&'a str> {
    if s.len() >= prefix.len()
        && s.as_bytes()[..prefix.len()].eq_ignore_ascii_case(prefix.as_bytes())
    {
        Some(&s[prefix.len()..])
    } else {
        None
    }
}

/// Decodes `%XX` escapes; a '%' not followed by two hex digits is kept literally (lenient,
/// because some importers do not encode '%').
pub fn percent_decode(s: &str) -> Vec<u8> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push(h << 4 | l);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    out
}

fn hex(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// The directory holding the shared object this code was linked into (via `dladdr`).
pub fn library_dir() -> Option<PathBuf> {
    let mut info = std::mem::MaybeUninit::<libc::Dl_info>::zeroed();
    let here = library_dir as *const c_void;
    // SAFETY: dladdr only reads the address and fills `info`; `here` is the address of a
    // function of this object, and `info` is a valid, writable Dl_info.
    let found = unsafe { libc::dladdr(here, info.as_mut_ptr()) };
    if found == 0 {
        return None;
    }
    // SAFETY: dladdr returned non-zero, so it initialised `info`.
    let info = unsafe { info.assume_init() };
    if info.dli_fname.is_null() {
        return None;
    }
    // SAFETY: dli_fname is a NUL-terminated path owned by the dynamic loader, valid while the
    // object stays loaded (it is: we are running its code); it is copied right away.
    let file = unsafe { CStr::from_ptr(info.dli_fname) };
    let file = PathBuf::from(OsStr::from_bytes(file.to_bytes()));
    let file = std::fs::canonicalize(&file).unwrap_or(file);
    file.parent().map(Path::to_path_buf)
}

/// `<fmu>/resources` for a library in `<fmu>/binaries/<platform>/`.
pub fn fallback_resource_dir() -> Option<PathBuf> {
    let dir = library_dir()?.join("../../resources");
    let dir = std::fs::canonicalize(&dir).unwrap_or(dir);
    dir.is_dir().then_some(dir)
}

/// Resolves the importer's location (or its absence) to an existing directory, if there is one.
/// `Err` only for a location that is malformed; a well-formed location to a missing directory
/// gives `Ok(None)`, since a model may not need resources at all.
pub fn resolve(location: Option<&str>) -> Result<Option<PathBuf>, String> {
    match location {
        None => Ok(fallback_resource_dir()),
        Some(s) if s.trim().is_empty() => Ok(fallback_resource_dir()),
        Some(s) => {
            let dir = parse_resource_location(s)?;
            Ok(if dir.is_dir() {
                Some(dir)
            } else {
                fallback_resource_dir()
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> PathBuf {
        parse_resource_location(s).unwrap()
    }

    #[test]
    fn every_uri_form_importers_send() {
        assert_eq!(
            p("file:///tmp/fmu/resources"),
            PathBuf::from("/tmp/fmu/resources")
        );
        assert_eq!(
            p("file:///tmp/fmu/resources/"),
            PathBuf::from("/tmp/fmu/resources/")
        );
        assert_eq!(
            p("file:/tmp/fmu/resources"),
            PathBuf::from("/tmp/fmu/resources")
        );
        assert_eq!(
            p("file:////tmp/fmu/resources"),
            PathBuf::from("/tmp/fmu/resources")
        );
        assert_eq!(p("file://localhost/tmp/x"), PathBuf::from("/tmp/x"));
        assert_eq!(p("FILE:///tmp/x"), PathBuf::from("/tmp/x"));
        assert_eq!(p("/tmp/x"), PathBuf::from("/tmp/x"));
    }

    #[test]
    fn percent_encoding_spaces_and_percent() {
        assert_eq!(
            p("file:///tmp/my%20fmu/resources"),
            PathBuf::from("/tmp/my fmu/resources")
        );
        assert_eq!(
            p("file:///tmp/100%25%20sure"),
            PathBuf::from("/tmp/100% sure")
        );
        // Unencoded (sloppy importers): spaces and a lone '%' pass through.
        assert_eq!(
            p("file:///tmp/my fmu/100%"),
            PathBuf::from("/tmp/my fmu/100%")
        );
        assert_eq!(p("file:///tmp/a%zz"), PathBuf::from("/tmp/a%zz"));
        assert_eq!(percent_decode("%C3%A9"), "é".as_bytes());
    }

    #[test]
    fn raw_form_is_used_when_only_it_exists() {
        let base = std::env::temp_dir().join(format!("fmi2-res-{}", std::process::id()));
        let literal = base.join("dir%41");
        std::fs::create_dir_all(&literal).unwrap();
        let uri = format!("file://{}", literal.display());
        assert_eq!(p(&uri), literal);
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn refused_forms() {
        assert!(parse_resource_location("http://example.org/x").is_err());
        assert!(parse_resource_location("file://otherhost/x").is_err());
        assert!(parse_resource_location("file:relative/x").is_err());
        assert!(parse_resource_location("relative/x").is_err());
    }

    #[test]
    fn library_dir_is_found() {
        // In a test binary the "library" is the executable itself.
        let dir = library_dir().expect("dladdr found nothing");
        assert!(dir.is_dir());
    }
}
