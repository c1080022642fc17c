//! Shared parts of the fuzz targets: valid fixture files written once per process, and the one
//! mutation scheme every target uses.
//!
//! Each target reads a real, valid source file and lets the fuzzer edit it: the input's first
//! byte picks which file of the fixture is edited, the next two bytes a position in it, the
//! fourth how many bytes to cut there, and the rest is inserted. Every input is therefore a
//! near-valid file of the real schema, which reaches the checks after parsing (key paths, value
//! ranges, cross-file consistency) as well as the parser. The whole reader then runs on the
//! fixture; it must return `Ok` or `Err`, never panic.

#![allow(missing_docs)]

#[path = "../../crates/datasets/tests/support/assemblyhands.rs"]
pub mod assemblyhands;

use std::path::{Path, PathBuf};

/// An edit of a base file decoded from fuzz input: (selector, edited bytes).
pub fn edit(data: &[u8], bases: &[Vec<u8>]) -> Option<(usize, Vec<u8>)> {
    if data.len() < 4 || bases.is_empty() {
        return None;
    }
    let which = data[0] as usize % bases.len();
    let base = &bases[which];
    let pos = (u16::from_be_bytes([data[1], data[2]]) as usize) % (base.len() + 1);
    let cut = (data[3] as usize).min(base.len() - pos);
    let mut out = Vec::with_capacity(base.len() + data.len());
    out.extend_from_slice(&base[..pos]);
    out.extend_from_slice(&data[4..]);
    out.extend_from_slice(&base[pos + cut..]);
    Some((which, out))
}

/// A fresh directory under the system temp dir, unique per process.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("exo2egopose-fuzz-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// Copies a directory tree.
pub fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("dir");
    for e in std::fs::read_dir(from).expect("read dir").flatten() {
        let p = e.path();
        let q = to.join(e.file_name());
        if p.is_dir() {
            copy_tree(&p, &q);
        } else {
            std::fs::copy(&p, &q).expect("copy");
        }
    }
}

/// Rewrites every `.json` file below `dir` without whitespace (the fuzzed reader spends its time
/// in the parser, and whitespace is most of a pretty-printed fixture).
pub fn compact_json(dir: &Path) {
    for e in std::fs::read_dir(dir).expect("read dir").flatten() {
        let p = e.path();
        if p.is_dir() {
            compact_json(&p);
        } else if p.extension().is_some_and(|x| x == "json") {
            let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).expect("read")).expect("json");
            std::fs::write(&p, serde_json::to_vec(&v).expect("json")).expect("write");
        }
    }
}
