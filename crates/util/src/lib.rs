//! The helpers every crate of the workspace shares, with no tensor library and no dependency on
//! another crate of the workspace (the lowest crate of the graph, docs/design.md §7):
//!
//! - [`rng`]: the one deterministic random number generator and string hash;
//! - [`fsio`]: atomic file writes, temporary siblings, SHA-256 digests, canonical safetensors
//!   headers;
//! - [`error_chain`]: an error with its causes on one line.

pub mod fsio;
pub mod rng;

/// An error followed by each of its causes (the [`std::error::Error::source`] chain), joined by
/// `": "`. The workspace's error messages leave their cause to `source()` rather than repeating
/// it, so this shows every cause exactly once, e.g. `run/config.toml: Permission denied (os error
/// 13)`.
pub fn error_chain(err: &dyn std::error::Error) -> String {
    let mut out = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        out.push_str(": ");
        out.push_str(&c.to_string());
        cause = c.source();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    enum Middle {
        #[error(transparent)]
        Io(#[from] std::io::Error),
    }

    #[derive(Debug, thiserror::Error)]
    enum Outer {
        #[error("reading {0}")]
        Read(String, #[source] Middle),
    }

    #[test]
    fn error_chain_shows_each_cause_once() {
        let io = std::io::Error::other("disk on fire");
        let e = Outer::Read("a.txt".into(), Middle::Io(io));
        assert_eq!(e.to_string(), "reading a.txt");
        assert_eq!(error_chain(&e), "reading a.txt: disk on fire");
    }
}
