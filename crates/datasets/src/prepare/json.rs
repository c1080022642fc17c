//! Reading the real datasets' JSON files into typed records, with errors that name the key path.
//!
//! Every reader deserialises through [`read_json`] / [`parse_json`]: a value of the wrong type, a
//! missing key or an array of the wrong length is reported with the file and the path of the
//! offending key (`annotations.<seq>.000554.world_coord[3]`), never only a line and column.
//! Ego-Exo4D's processed files contain bare `NaN` tokens (`json.dump` of a float NaN), which are
//! not JSON; [`NanFilter`] turns bare `NaN`, `Infinity` and `-Infinity` outside strings into
//! `null` while streaming, so the readers see an absent value (an invalid joint).
//!
//! Files are streamed, not slurped: a multi-gigabyte annotation file is parsed straight into the
//! compact typed records.

use crate::error::{DatasetError, Result};
use serde::Deserialize;
use serde::de::{self, DeserializeOwned, Deserializer};
use std::io::{BufReader, Read};
use std::path::Path;

/// Parses `path` into `T`, mapping non-finite tokens to `null`.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    from_reader(path, NanFilter::new(file))
}

/// Parses JSON text into `T` (as [`read_json`] does a file); `path` names the source in errors.
pub fn parse_json<T: DeserializeOwned>(path: &Path, text: &[u8]) -> Result<T> {
    from_reader(path, NanFilter::new(text))
}

fn from_reader<T: DeserializeOwned, R: Read>(path: &Path, r: NanFilter<R>) -> Result<T> {
    // serde_json reads byte by byte: a buffer in front keeps that cheap.
    let mut de = serde_json::Deserializer::from_reader(BufReader::with_capacity(1 << 16, r));
    let value = serde_path_to_error::deserialize(&mut de).map_err(|e| located(path, e))?;
    de.end().map_err(|e| DatasetError::new(path, format!("invalid JSON: {e}")))?;
    Ok(value)
}

/// One member of a file's top-level object that [`stream_json`] hands over piece by piece: an
/// array element by element ([`Elements`]) or an object entry by entry ([`Entries`]), so that only
/// one piece is in memory at a time.
pub trait Stream {
    /// The member's key.
    fn name(&self) -> &'static str;
    /// Reads the member's value from `map`, whose key was just read.
    fn read<'de, A: de::MapAccess<'de>>(&mut self, map: &mut A) -> std::result::Result<(), A::Error>;
    /// The error the consumer returned, which stopped the parse.
    fn failure(&mut self) -> Option<DatasetError>;
}

/// The elements of a top-level array member, each handed to `each` with its index.
pub struct Elements<V, F> {
    name: &'static str,
    each: F,
    failed: Option<DatasetError>,
    _v: std::marker::PhantomData<fn() -> V>,
}

impl<V: DeserializeOwned, F: FnMut(usize, V) -> Result<()>> Elements<V, F> {
    /// Streams member `name`'s elements into `each`.
    pub fn new(name: &'static str, each: F) -> Self {
        Elements { name, each, failed: None, _v: std::marker::PhantomData }
    }
}

/// The entries of a top-level object member, each handed to `each` with its key.
pub struct Entries<V, F> {
    name: &'static str,
    each: F,
    failed: Option<DatasetError>,
    _v: std::marker::PhantomData<fn() -> V>,
}

impl<V: DeserializeOwned, F: FnMut(String, V) -> Result<()>> Entries<V, F> {
    /// Streams member `name`'s entries into `each`.
    pub fn new(name: &'static str, each: F) -> Self {
        Entries { name, each, failed: None, _v: std::marker::PhantomData }
    }
}

/// What a stream's consumer error turns into inside serde (replaced by the consumer's own error).
const STOPPED: &str = "stopped by the reader";

impl<V: DeserializeOwned, F: FnMut(usize, V) -> Result<()>> Stream for Elements<V, F> {
    fn name(&self) -> &'static str {
        self.name
    }
    fn read<'de, A: de::MapAccess<'de>>(&mut self, map: &mut A) -> std::result::Result<(), A::Error> {
        struct Seed<'s, V, F>(&'s mut Elements<V, F>);
        impl<'de, V: DeserializeOwned, F: FnMut(usize, V) -> Result<()>> de::DeserializeSeed<'de> for Seed<'_, V, F> {
            type Value = ();
            fn deserialize<D: Deserializer<'de>>(self, d: D) -> std::result::Result<(), D::Error> {
                d.deserialize_seq(self)
            }
        }
        impl<'de, V: DeserializeOwned, F: FnMut(usize, V) -> Result<()>> de::Visitor<'de> for Seed<'_, V, F> {
            type Value = ();
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "an array")
            }
            fn visit_seq<S: de::SeqAccess<'de>>(self, mut seq: S) -> std::result::Result<(), S::Error> {
                let mut i = 0;
                while let Some(v) = seq.next_element::<V>()? {
                    if let Err(e) = (self.0.each)(i, v) {
                        self.0.failed = Some(e);
                        return Err(de::Error::custom(STOPPED));
                    }
                    i += 1;
                }
                Ok(())
            }
        }
        map.next_value_seed(Seed(self))
    }
    fn failure(&mut self) -> Option<DatasetError> {
        self.failed.take()
    }
}

impl<V: DeserializeOwned, F: FnMut(String, V) -> Result<()>> Stream for Entries<V, F> {
    fn name(&self) -> &'static str {
        self.name
    }
    fn read<'de, A: de::MapAccess<'de>>(&mut self, map: &mut A) -> std::result::Result<(), A::Error> {
        struct Seed<'s, V, F>(&'s mut Entries<V, F>);
        impl<'de, V: DeserializeOwned, F: FnMut(String, V) -> Result<()>> de::DeserializeSeed<'de>
            for Seed<'_, V, F>
        {
            type Value = ();
            fn deserialize<D: Deserializer<'de>>(self, d: D) -> std::result::Result<(), D::Error> {
                d.deserialize_map(self)
            }
        }
        impl<'de, V: DeserializeOwned, F: FnMut(String, V) -> Result<()>> de::Visitor<'de> for Seed<'_, V, F> {
            type Value = ();
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "an object")
            }
            fn visit_map<M: de::MapAccess<'de>>(self, mut map: M) -> std::result::Result<(), M::Error> {
                while let Some(k) = map.next_key::<String>()? {
                    let v = map.next_value::<V>()?;
                    if let Err(e) = (self.0.each)(k, v) {
                        self.0.failed = Some(e);
                        return Err(de::Error::custom(STOPPED));
                    }
                }
                Ok(())
            }
        }
        map.next_value_seed(Seed(self))
    }
    fn failure(&mut self) -> Option<DatasetError> {
        self.failed.take()
    }
}

/// No second member ([`stream_json`] with one stream).
pub struct NoStream;

impl Stream for NoStream {
    fn name(&self) -> &'static str {
        ""
    }
    fn read<'de, A: de::MapAccess<'de>>(&mut self, map: &mut A) -> std::result::Result<(), A::Error> {
        map.next_value::<de::IgnoredAny>().map(|_| ())
    }
    fn failure(&mut self) -> Option<DatasetError> {
        None
    }
}

/// Reads the top-level object of `path` in one pass, handing members `a` and `b` (each required)
/// to their streams in the order the file has them and skipping every other member. Errors name
/// the key path as [`read_json`]'s do; an error a stream's consumer returns stops the parse and is
/// returned as it is.
pub fn stream_json<A: Stream, B: Stream>(path: &Path, a: &mut A, b: &mut B) -> Result<()> {
    struct Top<'s, A, B>(&'s mut A, &'s mut B);
    impl<'de, A: Stream, B: Stream> de::Visitor<'de> for Top<'_, A, B> {
        type Value = ();
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            write!(f, "an object")
        }
        fn visit_map<M: de::MapAccess<'de>>(self, mut map: M) -> std::result::Result<(), M::Error> {
            let (mut seen_a, mut seen_b) = (false, self.1.name().is_empty());
            while let Some(k) = map.next_key::<String>()? {
                if k == self.0.name() && !seen_a {
                    self.0.read(&mut map)?;
                    seen_a = true;
                } else if k == self.1.name() && !seen_b {
                    self.1.read(&mut map)?;
                    seen_b = true;
                } else {
                    map.next_value::<de::IgnoredAny>()?;
                }
            }
            if !seen_a {
                return Err(de::Error::missing_field(self.0.name()));
            }
            if !seen_b {
                return Err(de::Error::missing_field(self.1.name()));
            }
            Ok(())
        }
    }
    let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let mut de =
        serde_json::Deserializer::from_reader(BufReader::with_capacity(1 << 16, NanFilter::new(file)));
    let mut track = serde_path_to_error::Track::new();
    let parsed =
        Deserializer::deserialize_map(serde_path_to_error::Deserializer::new(&mut de, &mut track), Top(a, b));
    if let Some(e) = a.failure().or_else(|| b.failure()) {
        return Err(e);
    }
    parsed.map_err(|e| located(path, serde_path_to_error::Error::new(track.path(), e)))?;
    de.end().map_err(|e| DatasetError::new(path, format!("invalid JSON: {e}")))?;
    Ok(())
}

/// The error of a failed deserialisation, with its key path as the field. A missing or unknown
/// key is named in full: the path of its object plus the key (`ego.intrinsics.fx`).
fn located(path: &Path, e: serde_path_to_error::Error<serde_json::Error>) -> DatasetError {
    let mut key = e.path().to_string();
    if key == "." {
        key.clear();
    }
    let inner = e.into_inner();
    let text = inner.to_string();
    for prefix in ["missing field `", "unknown field `"] {
        if let Some(rest) = text.strip_prefix(prefix)
            && let Some(name) = rest.split('`').next()
            && !key.ends_with(name)
        {
            key = if key.is_empty() { name.to_string() } else { format!("{key}.{name}") };
        }
    }
    let what =
        if inner.is_syntax() || inner.is_eof() || inner.is_io() { "invalid JSON" } else { "invalid value" };
    let err = DatasetError::new(path, format!("{what}: {inner}"));
    if key.is_empty() { err } else { err.field(key) }
}

/// Adds a hint to an error where a `null` stood for a number: in these files that is usually a
/// bare `NaN` or `Infinity` token ([`NanFilter`]).
pub fn nan_hint(mut e: DatasetError) -> DatasetError {
    if e.message.contains("invalid type: null") {
        e.message.push_str(" (a `NaN` or `Infinity` token reads as null; a number is needed here)");
    }
    e
}

/// A [`Read`] adapter that replaces the bare tokens `NaN`, `Infinity` and `-Infinity` outside
/// strings by `null`. Anything else passes through unchanged, so invalid JSON stays invalid.
pub struct NanFilter<R> {
    inner: R,
    raw: Vec<u8>,
    rpos: usize,
    eof: bool,
    out: Vec<u8>,
    opos: usize,
    in_string: bool,
    escaped: bool,
    replaced: usize,
    chunk: usize,
}

impl<R: Read> NanFilter<R> {
    /// Wraps a reader.
    pub fn new(inner: R) -> Self {
        Self::with_chunk(inner, 1 << 16)
    }

    fn with_chunk(inner: R, chunk: usize) -> Self {
        NanFilter {
            inner,
            raw: Vec::new(),
            rpos: 0,
            eof: false,
            out: Vec::new(),
            opos: 0,
            in_string: false,
            escaped: false,
            replaced: 0,
            chunk: chunk.max(1),
        }
    }

    /// How many tokens were replaced so far.
    pub fn replaced(&self) -> usize {
        self.replaced
    }

    /// Makes at least `need` unread raw bytes available, unless the input ends first.
    fn fill_raw(&mut self, need: usize) -> std::io::Result<()> {
        while !self.eof && self.raw.len() - self.rpos < need {
            if self.rpos > 0 {
                self.raw.drain(..self.rpos);
                self.rpos = 0;
            }
            let old = self.raw.len();
            self.raw.resize(old + self.chunk, 0);
            let n = loop {
                match self.inner.read(&mut self.raw[old..]) {
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    r => break r,
                }
            };
            let n = match n {
                Ok(n) => n,
                Err(e) => {
                    self.raw.truncate(old);
                    return Err(e);
                }
            };
            self.raw.truncate(old + n);
            self.eof = n == 0;
        }
        Ok(())
    }

    /// Fills `out` with the next processed chunk; returns false at the end of the input.
    fn refill(&mut self) -> std::io::Result<bool> {
        self.out.clear();
        self.opos = 0;
        while self.out.len() < self.chunk {
            self.fill_raw(1)?;
            if self.rpos >= self.raw.len() {
                break;
            }
            let b = self.raw[self.rpos];
            if self.in_string {
                if self.escaped {
                    self.escaped = false;
                } else if b == b'\\' {
                    self.escaped = true;
                } else if b == b'"' {
                    self.in_string = false;
                }
            } else if b == b'"' {
                self.in_string = true;
            } else {
                let token: &[u8] = match b {
                    b'N' => b"NaN",
                    b'I' => b"Infinity",
                    b'-' => b"-Infinity",
                    _ => b"",
                };
                if !token.is_empty() {
                    self.fill_raw(token.len())?;
                    if self.raw[self.rpos..].starts_with(token) {
                        self.out.extend_from_slice(b"null");
                        self.rpos += token.len();
                        self.replaced += 1;
                        continue;
                    }
                }
            }
            self.out.push(b);
            self.rpos += 1;
        }
        Ok(!self.out.is_empty())
    }
}

impl<R: Read> Read for NanFilter<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.opos >= self.out.len() && !self.refill()? {
            return Ok(0);
        }
        let n = buf.len().min(self.out.len() - self.opos);
        buf[..n].copy_from_slice(&self.out[self.opos..self.opos + n]);
        self.opos += n;
        Ok(n)
    }
}

/// A boolean that the real files spell as `true`/`false`, `0`/`1` or `"0"`/`"1"`/`"true"`/
/// `"false"` (Ego-Exo4D's atomic descriptions mix them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LooseBool(pub bool);

impl<'de> Deserialize<'de> for LooseBool {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl de::Visitor<'_> for V {
            type Value = LooseBool;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a boolean, 0/1, or one of the strings \"0\", \"1\", \"true\", \"false\"")
            }
            fn visit_bool<E: de::Error>(self, v: bool) -> std::result::Result<LooseBool, E> {
                Ok(LooseBool(v))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> std::result::Result<LooseBool, E> {
                match v {
                    0 => Ok(LooseBool(false)),
                    1 => Ok(LooseBool(true)),
                    _ => Err(E::invalid_value(de::Unexpected::Unsigned(v), &self)),
                }
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> std::result::Result<LooseBool, E> {
                match v {
                    0 => Ok(LooseBool(false)),
                    1 => Ok(LooseBool(true)),
                    _ => Err(E::invalid_value(de::Unexpected::Signed(v), &self)),
                }
            }
            fn visit_str<E: de::Error>(self, v: &str) -> std::result::Result<LooseBool, E> {
                match v.trim().to_ascii_lowercase().as_str() {
                    "1" | "true" => Ok(LooseBool(true)),
                    "0" | "false" => Ok(LooseBool(false)),
                    _ => Err(E::invalid_value(de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// A list of numbers that may also be written as a list of one-element lists (`[1, 0, …]` or
/// `[[1], [0], …]`; AssemblyHands' `joint_valid` is reshaped by its loader, so both occur).
#[derive(Debug, Clone, PartialEq)]
pub struct FlatNumbers(pub Vec<f64>);

impl<'de> Deserialize<'de> for FlatNumbers {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Item {
            One(f64),
            Nested(Vec<f64>),
        }
        let items: Vec<Item> = Vec::deserialize(d)?;
        let mut out = Vec::with_capacity(items.len());
        for (i, it) in items.into_iter().enumerate() {
            match it {
                Item::One(v) => out.push(v),
                Item::Nested(v) if v.len() == 1 => out.push(v[0]),
                Item::Nested(v) => {
                    return Err(de::Error::custom(format!(
                        "entry {i} is a list of {} numbers; expected a number or a one-element list",
                        v.len()
                    )));
                }
            }
        }
        Ok(FlatNumbers(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn filtered(s: &str, cap: usize) -> String {
        // A tiny BufReader capacity exercises tokens that straddle chunk boundaries.
        struct Slow<'a>(&'a [u8], usize);
        impl Read for Slow<'_> {
            fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
                let n = buf.len().min(self.1).min(self.0.len());
                buf[..n].copy_from_slice(&self.0[..n]);
                self.0 = &self.0[n..];
                Ok(n)
            }
        }
        let mut f = NanFilter::with_chunk(Slow(s.as_bytes(), cap), cap);
        let mut out = String::new();
        f.read_to_string(&mut out).expect("utf-8");
        out
    }

    #[test]
    fn bare_non_finite_tokens_become_null_outside_strings_only() {
        let src = r#"{"a": [NaN, -Infinity, Infinity, -1.5], "s": "NaN \"Infinity\" -Infinity", "b": NaN}"#;
        let want = r#"{"a": [null, null, null, -1.5], "s": "NaN \"Infinity\" -Infinity", "b": null}"#;
        for cap in [1, 2, 3, 5, 8, 1024] {
            assert_eq!(filtered(src, cap), want, "chunk size {cap}");
        }
    }

    #[test]
    fn errors_name_the_key_path() {
        #[derive(Deserialize, Debug)]
        #[allow(dead_code)]
        struct Frame {
            world_coord: Vec<[f64; 3]>,
        }
        #[derive(Deserialize, Debug)]
        #[allow(dead_code)]
        struct Top {
            annotations: BTreeMap<String, BTreeMap<String, Frame>>,
        }
        let text = br#"{"annotations": {"seq": {"000554": {"world_coord": [[1,2,3],[1,2]]}}}}"#;
        let e = parse_json::<Top>(Path::new("j.json"), text).expect_err("short coordinate");
        assert_eq!(e.field.as_deref(), Some("annotations.seq.000554.world_coord[1]"), "{e}");
        let text = br#"{"annotations": {"seq": {"000554": {"world_coord": "x"}}}}"#;
        let e = parse_json::<Top>(Path::new("j.json"), text).expect_err("wrong type");
        assert_eq!(e.field.as_deref(), Some("annotations.seq.000554.world_coord"), "{e}");
        let e = parse_json::<Top>(Path::new("j.json"), br#"{"annotations": {"seq": {"1": {}}}}"#)
            .expect_err("missing key");
        assert!(e.message.contains("missing field `world_coord`"), "{e}");
        assert_eq!(e.field.as_deref(), Some("annotations.seq.1.world_coord"), "{e}");
        let e = parse_json::<Top>(Path::new("j.json"), br#"{"annotations": }"#).expect_err("syntax");
        assert!(e.message.starts_with("invalid JSON"), "{e}");
    }

    #[test]
    fn loose_bools_and_flat_numbers() {
        let v: Vec<LooseBool> =
            parse_json(Path::new("x"), br#"[true, "0", "1", 0, 1, "False"]"#).expect("parses");
        assert_eq!(v.iter().map(|b| b.0).collect::<Vec<_>>(), [true, false, true, false, true, false]);
        assert!(parse_json::<Vec<LooseBool>>(Path::new("x"), br#"["maybe"]"#).is_err());
        let f: FlatNumbers = parse_json(Path::new("x"), b"[1, [0], 1.0]").expect("parses");
        assert_eq!(f.0, [1.0, 0.0, 1.0]);
        assert!(parse_json::<FlatNumbers>(Path::new("x"), b"[[1, 2]]").is_err());
    }

    fn temp_json(name: &str, text: &str) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("exo2egopose-json-{}-{name}.json", std::process::id()));
        std::fs::write(&p, text).expect("write");
        p
    }

    #[test]
    fn streams_members_in_either_order_and_skips_the_rest() {
        for text in [
            r#"{"b": {"x": [1], "y": [2, NaN]}, "skip": [1, 2], "a": [10, 20, 30]}"#,
            r#"{"a": [10, 20, 30], "b": {"x": [1], "y": [2, NaN]}}"#,
        ] {
            let p = temp_json("order", text);
            let (mut got_a, mut got_b) = (Vec::new(), Vec::new());
            let mut a = Elements::new("a", |i, v: u32| {
                got_a.push((i, v));
                Ok(())
            });
            let mut b = Entries::new("b", |k, v: Vec<Option<f64>>| {
                got_b.push((k, v.len()));
                Ok(())
            });
            stream_json(&p, &mut a, &mut b).expect("streams");
            assert_eq!(got_a, [(0, 10), (1, 20), (2, 30)]);
            assert_eq!(got_b, [("x".to_string(), 1), ("y".to_string(), 2)]);
            std::fs::remove_file(&p).ok();
        }
    }

    #[test]
    fn a_streamed_member_names_its_errors_and_stops_at_the_consumers() {
        let p = temp_json("errors", r#"{"annotations": {"s1": {"f": [1, 2]}, "s2": {"f": [1, "x"]}}}"#);
        #[derive(Deserialize)]
        struct Rec {
            #[allow(dead_code)]
            f: Vec<f64>,
        }
        let mut seen = Vec::new();
        let mut s = Entries::new("annotations", |k, _: Rec| {
            seen.push(k);
            Ok(())
        });
        let e = stream_json(&p, &mut s, &mut NoStream).expect_err("bad value");
        assert_eq!(e.field.as_deref(), Some("annotations.s2.f[1]"), "{e}");
        assert_eq!(seen, ["s1"], "the first entry was handed over before the second failed");
        let mut s = Entries::new("annotations", |k: String, _: Rec| {
            Err(DatasetError::new("consumer", format!("no {k}")))
        });
        let e = stream_json(&p, &mut s, &mut NoStream).expect_err("consumer error");
        assert_eq!(e.message, "no s1", "the consumer's own error: {e}");
        let mut s = Elements::new("images", |_, _: u8| Ok(()));
        let e = stream_json(&p, &mut s, &mut NoStream).expect_err("missing member");
        assert!(e.to_string().contains("missing field `images`"), "{e}");
        std::fs::remove_file(&p).ok();
    }
}
