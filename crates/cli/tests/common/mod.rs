//! Helpers every end-to-end test of the binary shares.

#![allow(dead_code)]

use std::process::{Command, Output};

/// The `exo2egopose` binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_exo2egopose"))
}

/// Asserts that a command succeeded; returns its stdout and stderr.
pub fn ok(out: Output, what: &str) -> String {
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{what} failed:\n{text}");
    text
}

/// Asserts that a command failed; returns its stderr.
pub fn err(out: Output, what: &str) -> String {
    let text = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{what} should fail");
    text
}
