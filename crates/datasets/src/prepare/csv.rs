//! A small CSV reader (RFC 4180: comma-separated, optional double quotes with `""` escapes, `\n` or
//! `\r\n` line ends, an optional UTF-8 byte-order mark) for Assembly101's annotation files. Each
//! record keeps its line number, so every error names the file, the line and the column.

use crate::error::{DatasetError, Result};
use std::path::Path;

/// One CSV record.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// 1-based line number where the record starts.
    pub line: usize,
    /// The fields, unquoted.
    pub fields: Vec<String>,
}

/// Parses CSV text; `path` names the file in errors. Blank lines are skipped.
pub fn parse_csv(path: &Path, text: &str) -> Result<Vec<Record>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut records = Vec::new();
    let mut fields = Vec::new();
    let mut field = String::new();
    let mut line = 1;
    let mut start_line = 1;
    let mut quoted = false;
    let mut at_field_start = true;
    let mut after_quote = false;
    let mut chars = text.chars().peekable();
    let end_record = |fields: &mut Vec<String>, field: &mut String, records: &mut Vec<Record>, at: usize| {
        fields.push(std::mem::take(field));
        let rec = std::mem::take(fields);
        if !(rec.len() == 1 && rec[0].is_empty()) {
            records.push(Record { line: at, fields: rec });
        }
    };
    while let Some(c) = chars.next() {
        if quoted {
            match c {
                '"' if chars.peek() == Some(&'"') => {
                    chars.next();
                    field.push('"');
                }
                '"' => {
                    quoted = false;
                    after_quote = true;
                }
                '\n' => {
                    line += 1;
                    field.push('\n');
                }
                _ => field.push(c),
            }
            continue;
        }
        match c {
            '"' if at_field_start => {
                quoted = true;
                at_field_start = false;
            }
            '"' => {
                return Err(DatasetError::new(
                    path,
                    format!("line {line}: a quote inside an unquoted field"),
                ));
            }
            ',' => {
                fields.push(std::mem::take(&mut field));
                at_field_start = true;
                after_quote = false;
            }
            '\r' if chars.peek() == Some(&'\n') => {}
            '\n' => {
                end_record(&mut fields, &mut field, &mut records, start_line);
                line += 1;
                start_line = line;
                at_field_start = true;
                after_quote = false;
            }
            _ if after_quote => {
                return Err(DatasetError::new(path, format!("line {line}: text after a closing quote")));
            }
            _ => {
                field.push(c);
                at_field_start = false;
            }
        }
    }
    if quoted {
        return Err(DatasetError::new(path, format!("line {start_line}: a quoted field is not closed")));
    }
    end_record(&mut fields, &mut field, &mut records, start_line);
    Ok(records)
}

/// Reads and parses a CSV file.
pub fn read_csv(path: &Path) -> Result<Vec<Record>> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        DatasetError::new(path, format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()))
    })?;
    parse_csv(path, &text)
}

impl Record {
    /// The field at `col`, or an error naming the line and the column's name.
    pub fn get(&self, path: &Path, col: usize, name: &str) -> Result<&str> {
        self.fields.get(col).map(String::as_str).ok_or_else(|| {
            DatasetError::new(
                path,
                format!("line {}: has {} fields, no column {col}", self.line, self.fields.len()),
            )
            .field(name)
        })
    }

    /// The field at `col` as a non-negative integer (leading zeros allowed, as in the zero-padded
    /// variant of Assembly101's files).
    pub fn int(&self, path: &Path, col: usize, name: &str) -> Result<usize> {
        let s = self.get(path, col, name)?.trim();
        s.parse::<usize>().map_err(|_| {
            DatasetError::new(path, format!("line {}: `{s}` is not a non-negative integer", self.line))
                .field(name)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quotes_crlf_bom_and_blank_lines() {
        let text = "\u{feff}id,text\r\n0,\"a, \"\"quoted\"\" text\"\r\n\r\n1,plain\n";
        let r = parse_csv(Path::new("x.csv"), text).expect("parses");
        assert_eq!(r.len(), 3);
        assert_eq!(r[0].fields, ["id", "text"]);
        assert_eq!(r[1].fields, ["0", "a, \"quoted\" text"]);
        assert_eq!((r[2].line, r[2].fields.clone()), (4, vec!["1".to_string(), "plain".to_string()]));
    }

    #[test]
    fn malformed_quotes_are_errors_with_the_line() {
        for (text, want) in [("a,\"b\nc", "line 1"), ("a,b\"c\n", "line 1"), ("x\na,\"b\"c\n", "line 2")] {
            let e = parse_csv(Path::new("x.csv"), text).expect_err(text);
            assert!(e.message.contains(want), "{text:?}: {e}");
        }
        let r = parse_csv(Path::new("x.csv"), "a,0007\n").expect("parses");
        assert_eq!(r[0].int(Path::new("x.csv"), 1, "n").expect("int"), 7);
        let e = r[0].int(Path::new("x.csv"), 0, "n").expect_err("not an int");
        assert_eq!(e.field.as_deref(), Some("n"));
        assert!(r[0].get(Path::new("x.csv"), 5, "far").is_err());
    }
}
