//! `docs/hil.md` names every file of the crate that has an `unsafe` block, function or impl.

use std::fs;
use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Whether a line of code (comments stripped) uses `unsafe`.
fn uses_unsafe(line: &str) -> bool {
    let code = line.split("//").next().unwrap_or("");
    ["unsafe {", "unsafe fn", "unsafe impl", "unsafe extern"]
        .iter()
        .any(|k| code.contains(k))
}

#[test]
fn the_docs_name_every_file_with_unsafe() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let docs = fs::read_to_string(root.join("../docs/hil.md")).unwrap();
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    let mut missing = Vec::new();
    let mut seen = 0;
    for f in files {
        let text = fs::read_to_string(&f).unwrap();
        if !text.lines().any(uses_unsafe) {
            continue;
        }
        seen += 1;
        let rel = f
            .strip_prefix(root.join("src"))
            .unwrap()
            .to_string_lossy()
            .to_string();
        // A file of a module folder may be named by its folder (`fmu_host`).
        let folder = rel.split('/').next().unwrap().to_string();
        let named = docs.contains(&format!("`{rel}`"))
            || (rel.contains('/') && docs.contains(&format!("`{folder}`")));
        if !named {
            missing.push(rel);
        }
    }
    assert!(
        seen >= 5,
        "only {seen} files with unsafe found: the scan is broken"
    );
    assert!(missing.is_empty(), "docs/hil.md does not name {missing:?}");
}
