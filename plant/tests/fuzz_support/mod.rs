//! Mutations of a valid input file for the loader fuzz tests: truncation at a byte offset, byte
//! flips, a value replaced by a hostile literal (wrong type, +-1e308, NaN, inf, ...), a key line
//! duplicated, a line deleted, the empty file. Shared by the plant, controller and tools tests.

#![allow(dead_code)]

use proptest::prelude::*;

/// TOML literals put in place of a value.
pub const TOML_LITERALS: &[&str] = &[
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "0",
    "-0.0",
    "-1",
    "1e-320",
    "18446744073709551616",
    "-9223372036854775809",
    "\"text\"",
    "true",
    "[]",
    "[nan]",
    "[1e308, -1e308]",
    "{}",
    "",
    "1e309",
    "0x7fffffffffffffff",
];

/// CSV fields put in place of a field.
pub const CSV_LITERALS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "",
    "abc",
    "-1",
    "1,2",
    "0",
    "1e-320",
    "\u{feff}1",
];

/// One mutation of a file.
#[derive(Debug, Clone)]
pub enum Mutation {
    /// Keep the first n bytes (n taken modulo the length + 1).
    Truncate(usize),
    /// XOR bytes at positions (modulo the length).
    Flip(Vec<(usize, u8)>),
    /// Replace the value of the i-th assignment (TOML) or a field of the i-th data row (CSV).
    Value(usize, usize, usize),
    /// Repeat the i-th assignment line (TOML) or data row (CSV) right after itself.
    Duplicate(usize),
    /// Delete the i-th line.
    DeleteLine(usize),
    /// The empty file.
    Empty,
}

/// Any mutation.
pub fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        3 => any::<usize>().prop_map(Mutation::Truncate),
        3 => prop::collection::vec((any::<usize>(), 1u8..=255), 1..6).prop_map(Mutation::Flip),
        4 => (any::<usize>(), any::<usize>(), any::<usize>())
            .prop_map(|(i, f, l)| Mutation::Value(i, f, l)),
        1 => any::<usize>().prop_map(Mutation::Duplicate),
        1 => any::<usize>().prop_map(Mutation::DeleteLine),
        1 => Just(Mutation::Empty),
    ]
}

fn is_assignment(l: &str) -> bool {
    let t = l.trim_start();
    !t.starts_with('#') && !t.starts_with('[') && t.contains('=')
}

/// Indices of the TOML lines that assign a value.
pub fn assignment_lines(text: &str) -> Vec<usize> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| is_assignment(l))
        .map(|(i, _)| i)
        .collect()
}

fn data_rows(text: &str) -> Vec<usize> {
    let rows: Vec<usize> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(i, _)| i)
        .collect();
    rows.into_iter().skip(1).collect()
}

/// The TOML line `i` with its value replaced by `lit` (comments dropped).
pub fn replace_value(line: &str, lit: &str) -> String {
    match line.split_once('=') {
        Some((k, _)) => format!("{k}= {lit}"),
        None => line.to_string(),
    }
}

fn with_line(text: &str, idx: usize, f: impl Fn(&str) -> Vec<String>) -> String {
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        if i == idx {
            out.extend(f(l));
        } else {
            out.push(l.to_string());
        }
    }
    out.join("\n") + "\n"
}

/// Applies `m` to a TOML (`csv` false) or CSV (`csv` true) text.
pub fn apply(text: &str, m: &Mutation, csv: bool) -> String {
    let bytes = text.as_bytes();
    let targets = if csv {
        data_rows(text)
    } else {
        assignment_lines(text)
    };
    let pick = |i: usize| targets.get(i % targets.len().max(1)).copied();
    match m {
        Mutation::Truncate(n) => {
            String::from_utf8_lossy(&bytes[..n % (bytes.len() + 1)]).into_owned()
        }
        Mutation::Flip(flips) => {
            let mut b = bytes.to_vec();
            if !b.is_empty() {
                let len = b.len();
                for &(p, x) in flips {
                    b[p % len] ^= x;
                }
            }
            String::from_utf8_lossy(&b).into_owned()
        }
        Mutation::Value(i, f, l) => match pick(*i) {
            Some(idx) if csv => with_line(text, idx, |line| {
                let mut fields: Vec<&str> = line.split(',').collect();
                let n = fields.len();
                fields[f % n] = CSV_LITERALS[l % CSV_LITERALS.len()];
                vec![fields.join(",")]
            }),
            Some(idx) => with_line(text, idx, |line| {
                vec![replace_value(line, TOML_LITERALS[l % TOML_LITERALS.len()])]
            }),
            None => text.to_string(),
        },
        Mutation::Duplicate(i) => match pick(*i) {
            Some(idx) => with_line(text, idx, |line| vec![line.to_string(), line.to_string()]),
            None => text.to_string(),
        },
        Mutation::DeleteLine(i) => {
            let n = text.lines().count().max(1);
            with_line(text, i % n, |_| Vec::new())
        }
        Mutation::Empty => String::new(),
    }
}

/// The rejections every loader must make whatever the file: the empty file, and (TOML) a
/// duplicated key; (CSV, time-ordered) a duplicated data row.
pub fn must_reject(m: &Mutation, text: &str, csv: bool) -> bool {
    match m {
        Mutation::Empty => true,
        Mutation::Duplicate(_) => {
            if csv {
                !data_rows(text).is_empty()
            } else {
                !assignment_lines(text).is_empty()
            }
        }
        _ => false,
    }
}

/// Checks one loader's answer: a rejection names `origin`; a mutation that cannot be valid is
/// rejected.
pub fn check_answer<T, E: std::fmt::Display>(
    r: &Result<T, E>,
    origin: &str,
    m: &Mutation,
    base: &str,
    csv: bool,
) -> Result<(), TestCaseError> {
    match r {
        Err(e) => {
            let msg = e.to_string();
            prop_assert!(
                msg.contains(origin),
                "message does not name {origin}: {msg} (mutation {m:?})"
            );
        }
        Ok(_) => prop_assert!(!must_reject(m, base, csv), "{origin}: accepted after {m:?}"),
    }
    Ok(())
}

/// The numeric (float) assignment lines of a TOML text, with a literal in place of each value,
/// one file per line: (line text, mutated file).
pub fn each_float_replaced(text: &str, lit: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for idx in assignment_lines(text) {
        let line = text.lines().nth(idx).unwrap_or_default();
        let value = line
            .split_once('=')
            .map(|(_, v)| v.split('#').next().unwrap_or("").trim())
            .unwrap_or("");
        let is_float = value.parse::<f64>().is_ok() && value.contains(['.', 'e', 'E']);
        if is_float {
            out.push((
                line.to_string(),
                with_line(text, idx, |l| vec![replace_value(l, lit)]),
            ));
        }
    }
    out
}

/// Proptest settings for `n` cases, without regression files (the inputs are generated).
pub fn cases(n: u32) -> ProptestConfig {
    ProptestConfig {
        cases: n,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Replaces every float value of `base`, one key at a time, by NaN, inf and -inf: `load` must
/// reject each, naming `origin` and the key.
pub fn every_float_key_rejects_nonfinite<T, E: std::fmt::Display>(
    base: &str,
    origin: &str,
    load: impl Fn(&str, &str) -> Result<T, E>,
) {
    let mut accepted = Vec::new();
    let mut checked = 0;
    for lit in ["nan", "inf", "-inf"] {
        for (line, text) in each_float_replaced(base, lit) {
            checked += 1;
            let key = line.split('=').next().unwrap().trim().to_string();
            match load(&text, origin) {
                Ok(_) => accepted.push(format!("{key} = {lit}")),
                Err(e) => {
                    let msg = format!("{e:#}");
                    assert!(msg.contains(origin), "{key} = {lit}: {msg}");
                    assert!(
                        msg.contains(&key),
                        "{key} = {lit}: message lacks the key: {msg}"
                    );
                }
            }
        }
    }
    assert!(checked > 0, "{origin}: no float keys found");
    assert!(
        accepted.is_empty(),
        "{origin} accepted non-finite values: {accepted:?}"
    );
}
