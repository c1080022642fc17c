//! File-system helpers of the whole workspace: atomic file and directory writes (docs/design.md
//! §9: nothing a user has written is ever left half-written) and SHA-256 digests of files.
//!
//! A file is written to a temporary sibling (`.NAME.tmp-PID-N`), flushed and synced, then renamed
//! over the target; a reader sees either the old or the new content, never a mix. A directory is
//! built under a temporary sibling and swapped in with two renames (see [`replace_dir`]). That
//! sibling name is the project's one temporary-name pattern; [`is_temp_name`] recognises it.

use sha2::{Digest, Sha256};
use std::fs::{self, File};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A fresh temporary sibling path of `target` (same directory, so `rename` stays on one file
/// system). The name starts with a dot and contains `.tmp-`, so it is never mistaken for a result.
pub fn temp_sibling(target: &Path) -> PathBuf {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = target.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp_name = format!(".{name}.tmp-{}-{n}", std::process::id());
    match target.parent() {
        Some(p) => p.join(tmp_name),
        None => PathBuf::from(tmp_name),
    }
}

/// Whether `name` (a file name, not a path) is one of the temporary names [`temp_sibling`] makes:
/// `.NAME.tmp-PID-N`, with PID and N in decimal as written. This is the project's one
/// temporary-name pattern, so anything it matches is a leftover of an unfinished write (for
/// example of a killed run) and never a result.
pub fn is_temp_name(name: &str) -> bool {
    fn canonical<T: std::str::FromStr + ToString>(digits: &str) -> bool {
        digits.parse::<T>().is_ok_and(|v| v.to_string() == digits)
    }
    let Some(rest) = name.strip_prefix('.') else { return false };
    let Some(at) = rest.rfind(".tmp-") else { return false };
    let Some((pid, n)) = rest[at + ".tmp-".len()..].split_once('-') else { return false };
    canonical::<u32>(pid) && canonical::<u64>(n)
}

/// Writes `bytes` to `path` atomically: temporary sibling, `fsync`, rename.
///
/// The parent directory must exist. On error the temporary file is removed and the target is
/// untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// Like [`write_atomic`], with a closure that writes the content into the temporary file.
pub fn write_atomic_with(path: &Path, fill: impl FnOnce(&mut File) -> io::Result<()>) -> io::Result<()> {
    let tmp = temp_sibling(path);
    let result = (|| {
        let mut f = File::create(&tmp)?;
        fill(&mut f)?;
        f.flush()?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Replaces the directory `target` by the fully written directory `staged` (a sibling of
/// `target`, e.g. from [`temp_sibling`]).
///
/// Sequence: `target` → `target.old` (if it exists), `staged` → `target`, remove `target.old`.
/// A crash between the two renames leaves `target.old` complete; [`recover_dir`] puts it back.
pub fn replace_dir(staged: &Path, target: &Path) -> io::Result<()> {
    let old = old_path(target);
    if old.exists() {
        fs::remove_dir_all(&old)?;
    }
    if target.exists() {
        fs::rename(target, &old)?;
    }
    fs::rename(staged, target)?;
    if old.exists() {
        fs::remove_dir_all(&old)?;
    }
    Ok(())
}

/// If `target` is missing but its `target.old` backup from an interrupted [`replace_dir`] exists,
/// renames the backup back. Returns whether it did.
pub fn recover_dir(target: &Path) -> io::Result<bool> {
    let old = old_path(target);
    if !target.exists() && old.is_dir() {
        fs::rename(&old, target)?;
        return Ok(true);
    }
    Ok(false)
}

fn old_path(target: &Path) -> PathBuf {
    let mut s = target.as_os_str().to_os_string();
    s.push(".old");
    PathBuf::from(s)
}

/// SHA-256 of a file's content, lower-case hex.
pub fn sha256_file(path: &Path) -> io::Result<String> {
    let mut f = File::open(path)?;
    let mut h = Sha256::new();
    io::copy(&mut f, &mut h)?;
    Ok(hex(&h.finalize()))
}

/// SHA-256 of bytes, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Removes every entry below `root` (files and whole directories, at any depth) whose name is
/// one of the project's temporary names ([`is_temp_name`]): the leftovers of writes a killed
/// process did not finish. Nothing else is touched, nothing outside `root` is visited and links
/// are not followed. Returns the removed paths, sorted; a missing `root` removes nothing.
pub fn remove_temp_entries(root: &Path) -> io::Result<Vec<PathBuf>> {
    let mut removed = Vec::new();
    if !root.is_dir() {
        return Ok(removed);
    }
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in fs::read_dir(&dir)? {
            let entry = entry?;
            let path = entry.path();
            let kind = entry.file_type()?;
            if entry.file_name().to_str().is_some_and(is_temp_name) {
                if kind.is_dir() {
                    fs::remove_dir_all(&path)?;
                } else {
                    fs::remove_file(&path)?;
                }
                removed.push(path);
            } else if kind.is_dir() {
                stack.push(path);
            }
        }
    }
    removed.sort();
    Ok(removed)
}

/// The bytes of a safetensors file with its JSON header canonical: every object's keys sorted
/// (the tensor entries and the `__metadata__` map, whose order otherwise follows a hash map's and
/// changes from one write to the next), padded with spaces to a multiple of 8 bytes as the format
/// asks. The data section is unchanged (its offsets are relative to its start), so the same
/// tensors and metadata always give the same bytes.
pub fn canonical_safetensors(bytes: &[u8]) -> Result<Vec<u8>, String> {
    let n = bytes.get(..8).ok_or("shorter than 8 bytes")?;
    let n = u64::from_le_bytes(n.try_into().map_err(|_| "header length")?) as usize;
    let header = bytes.get(8..8usize.saturating_add(n)).ok_or("header past the end")?;
    // serde_json's map is ordered by key (no `preserve_order`), so this sorts every object.
    let value: serde_json::Value = serde_json::from_slice(header).map_err(|e| e.to_string())?;
    let mut text = serde_json::to_vec(&value).map_err(|e| e.to_string())?;
    while !text.len().is_multiple_of(8) {
        text.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh empty directory under the system's temporary directory, removed when dropped.
    struct Scratch(PathBuf);

    impl Scratch {
        fn new() -> Self {
            let n = COUNTER.fetch_add(1, Ordering::Relaxed);
            let dir = std::env::temp_dir().join(format!("exo2egopose-fsio-{}-{n}", std::process::id()));
            let _ = fs::remove_dir_all(&dir);
            fs::create_dir_all(&dir).expect("scratch dir");
            Scratch(dir)
        }
        fn path(&self) -> &Path {
            &self.0
        }
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn write_atomic_replaces_content_and_leaves_no_temp_file() {
        let dir = Scratch::new();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"first").expect("write");
        write_atomic(&p, b"second").expect("write");
        assert_eq!(fs::read(&p).expect("read"), b"second");
        let names: Vec<_> = fs::read_dir(dir.path()).expect("ls").filter_map(|e| e.ok()).collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn failed_fill_keeps_the_old_file() {
        let dir = Scratch::new();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"keep").expect("write");
        let e = write_atomic_with(&p, |f| {
            f.write_all(b"half")?;
            Err(io::Error::other("boom"))
        });
        assert!(e.is_err());
        assert_eq!(fs::read(&p).expect("read"), b"keep");
        assert_eq!(fs::read_dir(dir.path()).expect("ls").count(), 1);
    }

    #[test]
    fn replace_dir_swaps_and_recover_restores_an_interrupted_swap() {
        let dir = Scratch::new();
        let target = dir.path().join("last");
        for content in ["one", "two"] {
            let staged = temp_sibling(&target);
            fs::create_dir(&staged).expect("mkdir");
            fs::write(staged.join("f"), content).expect("write");
            replace_dir(&staged, &target).expect("replace");
            assert_eq!(fs::read_to_string(target.join("f")).expect("read"), content);
        }
        assert!(!old_path(&target).exists());
        // Simulate a crash after the first rename.
        fs::rename(&target, old_path(&target)).expect("rename");
        assert!(recover_dir(&target).expect("recover"));
        assert_eq!(fs::read_to_string(target.join("f")).expect("read"), "two");
        assert!(!recover_dir(&target).expect("recover"));
    }

    #[test]
    fn temp_names_are_exactly_those_of_temp_sibling() {
        for target in ["a.txt", "last", ".hidden", "x.tmp-1-2", "", "dir/ep0.safetensors"] {
            let tmp = temp_sibling(Path::new(target));
            let name = tmp.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            assert!(is_temp_name(&name), "{name}");
        }
        for name in [
            "a.txt",
            ".a.txt",
            "a.txt.tmp-1-2",
            ".tmp-1-2",
            ".a.tmp-1",
            ".a.tmp--2",
            ".a.tmp-1-",
            ".a.tmp-01-2",
            ".a.tmp-1-02",
            ".a.tmp-+1-2",
            ".a.tmp-1-2x",
            ".a.tmp-1-2-3",
            ".a.tmp-99999999999-2",
            ".a.partial",
            "last.old",
        ] {
            assert!(!is_temp_name(name), "{name}");
        }
    }

    #[test]
    fn remove_temp_entries_takes_only_the_temporary_names() {
        let dir = Scratch::new();
        let root = dir.path().join("run");
        let staged = root.join("checkpoints").join(".last.tmp-12-3");
        fs::create_dir_all(&staged).expect("mkdir");
        fs::write(staged.join("model.safetensors"), b"x").expect("write");
        fs::write(root.join(".metrics.jsonl.tmp-7-0"), b"x").expect("write");
        fs::write(root.join("metrics.jsonl"), b"kept").expect("write");
        fs::write(root.join("checkpoints").join("last.old"), b"kept").expect("write");
        fs::write(dir.path().join(".outside.tmp-1-1"), b"outside").expect("write");
        let removed = remove_temp_entries(&root).expect("clean");
        assert_eq!(removed, vec![root.join(".metrics.jsonl.tmp-7-0"), staged.clone()]);
        assert!(!staged.exists());
        assert!(root.join("metrics.jsonl").is_file() && root.join("checkpoints/last.old").is_file());
        assert!(dir.path().join(".outside.tmp-1-1").is_file(), "nothing outside the root");
        assert!(remove_temp_entries(&root).expect("again").is_empty());
        assert!(remove_temp_entries(&dir.path().join("missing")).expect("missing").is_empty());
    }

    #[test]
    fn sha256_of_bytes_and_files() {
        let empty = "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855";
        assert_eq!(sha256_hex(b""), empty);
        assert_eq!(sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        let dir = Scratch::new();
        let p = dir.path().join("f");
        write_atomic(&p, b"abc").expect("write");
        assert_eq!(sha256_file(&p).expect("hash"), sha256_hex(b"abc"));
        assert!(sha256_file(&dir.path().join("missing")).is_err());
    }
}
