//! NumPy's `.npy` format (format versions 1.0–3.0) and `.npz` archives of them, as `np.save`,
//! `np.savez` and `np.savez_compressed` write them: a magic string, a version, a header that is
//! a Python dict literal (`{'descr': '<f4', 'fortran_order': False, 'shape': (200, 200, 3), }`),
//! then the raw little-endian data in C order. Object arrays (`|O`, a pickle) are refused with a
//! message naming the conversion step, since only Python can unpickle them.

use crate::{DatasetError, Result};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

/// The element type of an array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// `|b1`
    Bool,
    /// `|u1`
    U8,
    /// `<i4`
    I32,
    /// `<i8`
    I64,
    /// `<f4`
    F32,
    /// `<f8`
    F64,
}

impl Dtype {
    fn from_descr(d: &str) -> std::result::Result<Dtype, String> {
        // `=` is native order, little-endian on every machine this runs on; `|` is "not
        // applicable" (one byte).
        Ok(match d {
            "|b1" | "<b1" | "=b1" => Dtype::Bool,
            "|u1" | "<u1" | "=u1" => Dtype::U8,
            "<i4" | "=i4" => Dtype::I32,
            "<i8" | "=i8" => Dtype::I64,
            "<f4" | "=f4" => Dtype::F32,
            "<f8" | "=f8" => Dtype::F64,
            "|O" | "<O" | "=O" => {
                return Err("an object array (a pickle); convert it first with scripts/calvin_to_json.py, \
                     which writes the same content without pickles"
                    .into());
            }
            d if d.starts_with('>') => return Err(format!("big-endian dtype `{d}` is not supported")),
            d => {
                return Err(format!(
                    "dtype `{d}` is not supported (bool, uint8, int32, int64, float32, float64 are)"
                ));
            }
        })
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Dtype::Bool | Dtype::U8 => 1,
            Dtype::I32 | Dtype::F32 => 4,
            Dtype::I64 | Dtype::F64 => 8,
        }
    }
}

/// One array: its shape, element type and raw little-endian bytes in C order.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    /// The shape (empty for a scalar).
    pub shape: Vec<usize>,
    /// The element type.
    pub dtype: Dtype,
    /// `shape.product() · dtype.size()` bytes.
    pub data: Vec<u8>,
}

impl Array {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// Whether the array has no element.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The elements as `f32` (float32 only: a float64 array read as f32 would lose precision
    /// silently).
    pub fn to_f32(&self) -> std::result::Result<Vec<f32>, String> {
        match self.dtype {
            Dtype::F32 => {
                Ok(self.data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
            }
            d => Err(format!("dtype {d:?}, expected float32")),
        }
    }

    /// The elements as `u8` (uint8 only).
    pub fn to_u8(&self) -> std::result::Result<Vec<u8>, String> {
        match self.dtype {
            Dtype::U8 => Ok(self.data.clone()),
            d => Err(format!("dtype {d:?}, expected uint8")),
        }
    }

    /// The elements as `i64` (any integer type).
    pub fn to_i64(&self) -> std::result::Result<Vec<i64>, String> {
        match self.dtype {
            Dtype::I64 => Ok(self
                .data
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect()),
            Dtype::I32 => Ok(self
                .data
                .chunks_exact(4)
                .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64)
                .collect()),
            Dtype::U8 => Ok(self.data.iter().map(|&b| b as i64).collect()),
            d => Err(format!("dtype {d:?}, expected an integer type")),
        }
    }
}

/// Parses the bytes of one `.npy` file.
pub fn parse(bytes: &[u8]) -> std::result::Result<Array, String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not a .npy file (no \\x93NUMPY magic)".into());
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err("truncated header".into());
            }
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        }
        v => return Err(format!("format version {v}.{} is not supported", bytes[7])),
    };
    let end = start + header_len;
    let header = bytes.get(start..end).ok_or("truncated header")?;
    let header = std::str::from_utf8(header).map_err(|_| "header is not text")?;
    let descr = quoted_value(header, "descr").ok_or("header has no 'descr'")?;
    let dtype = Dtype::from_descr(descr)?;
    match dict_value(header, "fortran_order").map(str::trim) {
        Some(v) if v.starts_with("False") => {}
        Some(v) if v.starts_with("True") => return Err("Fortran-ordered arrays are not supported".into()),
        _ => return Err("header has no 'fortran_order'".into()),
    }
    let shape_text = dict_value(header, "shape").ok_or("header has no 'shape'")?;
    let open = shape_text.find('(').ok_or("'shape' is not a tuple")?;
    let close = shape_text.find(')').ok_or("'shape' is not a tuple")?;
    let shape: Vec<usize> = shape_text[open + 1..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.trim_end_matches('L').parse::<usize>().map_err(|_| format!("'shape' entry `{s}` is not a size"))
        })
        .collect::<std::result::Result<_, _>>()?;
    let want = shape.iter().product::<usize>() * dtype.size();
    let data = &bytes[end..];
    if data.len() != want {
        return Err(format!("{} data bytes, shape {shape:?} of {dtype:?} needs {want}", data.len()));
    }
    Ok(Array { shape, dtype, data: data.to_vec() })
}

/// The text after `'key':` up to the next top-level comma or the dict's end.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let at = header.find(&format!("'{key}'"))? + key.len() + 2;
    let rest = header[at..].trim_start().strip_prefix(':')?;
    Some(rest)
}

/// The quoted string value of `'key'`.
fn quoted_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let rest = dict_value(header, key)?.trim_start();
    let q = rest.chars().next()?;
    if q != '\'' && q != '"' {
        return None;
    }
    let body = &rest[1..];
    Some(&body[..body.find(q)?])
}

/// Reads one `.npy` file.
pub fn read_npy(path: &Path) -> Result<Array> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    parse(&bytes).map_err(|m| DatasetError::new(path, m))
}

/// Reads every array of an `.npz` archive (stored or deflated members), by name without the
/// `.npy` suffix.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, Array>> {
    let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let mut zip = zip::ZipArchive::new(std::io::BufReader::new(file))
        .map_err(|e| DatasetError::new(path, format!("not an .npz archive: {e}")))?;
    let mut out = BTreeMap::new();
    for i in 0..zip.len() {
        let mut member =
            zip.by_index(i).map_err(|e| DatasetError::new(path, format!("archive member {i}: {e}")))?;
        let name = member
            .name()
            .map_err(|e| DatasetError::new(path, format!("archive member {i}: {e}")))?
            .to_string();
        let mut bytes = Vec::with_capacity(member.size() as usize);
        member.read_to_end(&mut bytes).map_err(|e| {
            DatasetError::new(path, format!("archive member `{name}`: {e}")).field(name.clone())
        })?;
        let key = name.strip_suffix(".npy").unwrap_or(&name).to_string();
        let array = parse(&bytes).map_err(|m| DatasetError::new(path, m).field(key.clone()))?;
        out.insert(key, array);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(descr: &str, shape: &str, data: &[u8], version: u8) -> Vec<u8> {
        let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        let pre = if version == 1 { 10 } else { 12 };
        while (pre + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        let mut out = b"\x93NUMPY".to_vec();
        out.extend([version, 0]);
        if version == 1 {
            out.extend((header.len() as u16).to_le_bytes());
        } else {
            out.extend((header.len() as u32).to_le_bytes());
        }
        out.extend(header.as_bytes());
        out.extend(data);
        out
    }

    #[test]
    fn parses_versions_dtypes_and_shapes() {
        let f: Vec<u8> = [1.5f32, -2.0].iter().flat_map(|x| x.to_le_bytes()).collect();
        let a = parse(&npy("<f4", "(2,)", &f, 1)).expect("v1");
        assert_eq!((a.shape.clone(), a.to_f32().expect("f32")), (vec![2], vec![1.5, -2.0]));
        let i: Vec<u8> = [3i64, 4, 5, 6].iter().flat_map(|x| x.to_le_bytes()).collect();
        let a = parse(&npy("<i8", "(2, 2)", &i, 2)).expect("v2");
        assert_eq!((a.shape.clone(), a.to_i64().expect("i64")), (vec![2, 2], vec![3, 4, 5, 6]));
        let a = parse(&npy("|u1", "()", &[7], 3)).expect("scalar");
        assert_eq!((a.shape.len(), a.len(), a.to_u8().expect("u8")), (0, 1, vec![7]));
        assert!(a.to_f32().is_err(), "a uint8 array is not read as float32");
    }

    #[test]
    fn refuses_what_it_cannot_read_with_the_reason() {
        let e = parse(&npy("|O", "()", &[], 1)).expect_err("pickle");
        assert!(e.contains("calvin_to_json.py"), "{e}");
        assert!(parse(&npy(">f4", "(1,)", &[0; 4], 1)).expect_err("big endian").contains("big-endian"));
        assert!(parse(&npy("<f4", "(2,)", &[0; 4], 1)).expect_err("short").contains("needs 8"));
        assert!(parse(b"PK\x03\x04 not numpy").expect_err("magic").contains("magic"));
    }
}
