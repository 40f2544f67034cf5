//! The YAML both ways: numbers written so that every reader takes them as
//! the same `f64` (OpenCV's FileStorage, PyYAML's YAML 1.1 resolver,
//! yaml-rust2), and typed access to parsed documents with errors that name
//! the file and the key.

use std::path::Path;

use yaml_rust2::{Yaml, YamlLoader};

use crate::ExportError;

/// A float as YAML text that reads back as exactly `v`.
///
/// Shortest round-trip digits (Rust's float formatting), always with a
/// decimal point and, in exponent form, a signed two-digit exponent
/// (`5.3e+02`): PyYAML (YAML 1.1) takes `1e5` or `1e+05` for strings, and
/// ROS and Kalibr read with PyYAML. Plain notation between 1e-5 and 1e15,
/// for people. Non-finite values are `.nan`, `.inf`, `-.inf`.
pub fn float(v: f64) -> String {
    if v.is_nan() {
        return ".nan".into();
    }
    if v.is_infinite() {
        return if v > 0.0 { ".inf" } else { "-.inf" }.into();
    }
    if v == 0.0 || (1e-5..1e15).contains(&v.abs()) {
        let s = format!("{v}");
        return if s.contains('.') { s } else { s + ".0" };
    }
    let s = format!("{v:e}");
    let (mantissa, exp) = s.split_once('e').expect("`{:e}` has an exponent");
    let exp: i32 = exp.parse().expect("`{:e}` has an integer exponent");
    let mantissa = if mantissa.contains('.') {
        mantissa.to_string()
    } else {
        format!("{mantissa}.0")
    };
    format!(
        "{mantissa}e{}{:02}",
        if exp < 0 { '-' } else { '+' },
        exp.abs()
    )
}

/// `[a, b, c]` of [`float`]s.
pub fn float_list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| float(*v)).collect();
    format!("[{}]", items.join(", "))
}

/// A double-quoted YAML string (escapes `\` and `"`; control characters
/// become `\uXXXX`).
pub fn quoted(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// Parses `text` (from `path`) into its first document.
pub fn parse(path: &Path, text: &str) -> Result<Yaml, ExportError> {
    let docs = YamlLoader::load_from_str(text)
        .map_err(|e| ExportError::format(path, format!("not valid YAML: {e}")))?;
    docs.into_iter()
        .next()
        .ok_or_else(|| ExportError::format(path, "the file holds no YAML document"))
}

/// Typed lookups in a parsed document, naming the file and key on error.
pub struct Doc<'a> {
    /// The file, for errors.
    pub path: &'a Path,
}

impl Doc<'_> {
    /// `map[key]`, required.
    pub fn get<'y>(&self, map: &'y Yaml, key: &str) -> Result<&'y Yaml, ExportError> {
        match &map[key] {
            Yaml::BadValue => Err(ExportError::format(
                self.path,
                format!("`{key}` is missing"),
            )),
            v => Ok(v),
        }
    }

    /// A number (integer or float) at `key`.
    pub fn number(&self, map: &Yaml, key: &str) -> Result<f64, ExportError> {
        number(self.get(map, key)?)
            .ok_or_else(|| ExportError::format(self.path, format!("`{key}` is not a number")))
    }

    /// A non-negative integer at `key` that fits `u32`.
    pub fn uint(&self, map: &Yaml, key: &str) -> Result<u32, ExportError> {
        match self.get(map, key)? {
            Yaml::Integer(i) if (0..=u32::MAX as i64).contains(i) => Ok(*i as u32),
            _ => Err(ExportError::format(
                self.path,
                format!("`{key}` is not a non-negative integer"),
            )),
        }
    }

    /// A string at `key`.
    pub fn string<'y>(&self, map: &'y Yaml, key: &str) -> Result<&'y str, ExportError> {
        self.get(map, key)?
            .as_str()
            .ok_or_else(|| ExportError::format(self.path, format!("`{key}` is not a string")))
    }

    /// A list of numbers at `key`.
    pub fn numbers(&self, map: &Yaml, key: &str) -> Result<Vec<f64>, ExportError> {
        self.number_list(self.get(map, key)?, key)
    }

    /// `value` as a list of numbers (`what` names it in errors).
    pub fn number_list(&self, value: &Yaml, what: &str) -> Result<Vec<f64>, ExportError> {
        let items = value
            .as_vec()
            .ok_or_else(|| ExportError::format(self.path, format!("`{what}` is not a list")))?;
        items
            .iter()
            .enumerate()
            .map(|(i, v)| {
                number(v).ok_or_else(|| {
                    ExportError::format(self.path, format!("`{what}`[{i}] is not a number"))
                })
            })
            .collect()
    }

    /// A matrix `{rows, cols, data}` at `key` (ROS and OpenCV both), as
    /// `rows x cols` row-major values; with `shape`, it must be that
    /// `(rows, cols)`.
    pub fn matrix(
        &self,
        map: &Yaml,
        key: &str,
        shape: Option<(usize, usize)>,
    ) -> Result<(usize, usize, Vec<f64>), ExportError> {
        let m = self.get(map, key)?;
        let dim = |k: &str| -> Result<usize, ExportError> {
            match &m[k] {
                Yaml::Integer(i) if *i >= 0 && *i <= 1_000 => Ok(*i as usize),
                _ => Err(ExportError::format(
                    self.path,
                    format!("`{key}.{k}` is missing or not a small non-negative integer"),
                )),
            }
        };
        let (rows, cols) = (dim("rows")?, dim("cols")?);
        let data = self.number_list(&m["data"], &format!("{key}.data"))?;
        if data.len() != rows * cols {
            return Err(ExportError::format(
                self.path,
                format!("`{key}` is {rows}x{cols} but has {} values", data.len()),
            ));
        }
        if let Some((r, c)) = shape {
            if (rows, cols) != (r, c) {
                return Err(ExportError::format(
                    self.path,
                    format!("`{key}` is {rows}x{cols}, expected {r}x{c}"),
                ));
            }
        }
        Ok((rows, cols, data))
    }
}

/// A YAML number as `f64` (integers too; `.nan`, `.inf` as floats).
pub fn number(v: &Yaml) -> Option<f64> {
    match v {
        Yaml::Integer(i) => Some(*i as f64),
        Yaml::Real(_) => v.as_f64(),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_read_back_exactly_and_look_like_floats_to_pyyaml() {
        for v in [
            0.0,
            -0.0,
            1.0,
            640.0,
            532.801_234_567_89,
            -0.2813,
            1e-5,
            9.99e-6,
            1.234e-17,
            -3.1e20,
            1e15,
            0.1 + 0.2,
            f64::MIN_POSITIVE,
            f64::MAX,
        ] {
            let s = float(v);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), v.to_bits(), "{v}: {s}");
            assert!(s.contains('.'), "{s}");
            if let Some((_, e)) = s.split_once('e') {
                assert!(e.starts_with('+') || e.starts_with('-'), "{s}");
            }
            let doc = YamlLoader::load_from_str(&format!("x: {s}")).unwrap();
            assert_eq!(number(&doc[0]["x"]).unwrap().to_bits(), v.to_bits(), "{s}");
        }
        assert_eq!(float(f64::NAN), ".nan");
        assert_eq!(float(f64::NEG_INFINITY), "-.inf");
        assert_eq!(float(1e-20), "1.0e-20");
    }
}
