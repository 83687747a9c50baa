//! Validation helpers of the configuration and calibration loaders.
//!
//! Every check answers with a [`ValidationError`] that names the file (or origin), the dotted key
//! (with an index where the key is an array), the offending value and what is allowed, so that a
//! user can fix the file without reading the code:
//!
//! ```text
//! cal/controller.toml: key `hpcu.soc_target` = 1.6: allowed 0 to 1
//! ```
//!
//! The checks run once, at load; nothing here is meant for a real-time path.

use std::fmt::Display;

/// Why a value, a table or a pair of keys in a configuration file is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValidationError {
    /// A value lies outside its allowed range.
    #[error("{file}: key `{key}` = {value}: allowed {allowed}")]
    OutOfRange {
        /// File path or origin.
        file: String,
        /// Dotted key path, with an index where the key is an array.
        key: String,
        /// The offending value, as written by `Display`.
        value: String,
        /// The allowed values, in words.
        allowed: String,
    },
    /// Breakpoints that must rise strictly do not.
    #[error(
        "{file}: key `{key}`: breakpoints must be strictly increasing, but [{index}] = {value} \
         does not exceed [{prev_index}] = {prev}"
    )]
    NotMonotone {
        /// File path or origin.
        file: String,
        /// Dotted key path.
        key: String,
        /// Index of the offending element.
        index: usize,
        /// Its value.
        value: f64,
        /// Index of the element before it.
        prev_index: usize,
        /// That element's value.
        prev: f64,
    },
    /// A table's length disagrees with what fixes it (the gear count, its axis).
    #[error("{file}: key `{key}` has {found} entries; allowed: exactly {expected} ({why})")]
    Count {
        /// File path or origin.
        file: String,
        /// Dotted key path.
        key: String,
        /// Entries found.
        found: usize,
        /// Entries required.
        expected: usize,
        /// What fixes the count.
        why: String,
    },
    /// A table is shorter than its use needs.
    #[error("{file}: key `{key}` has {found} entries; allowed: at least {least} ({why})")]
    TooFew {
        /// File path or origin.
        file: String,
        /// Dotted key path.
        key: String,
        /// Entries found.
        found: usize,
        /// Fewest entries allowed.
        least: usize,
        /// Why that many are needed.
        why: String,
    },
    /// Two keys that must be ordered are not.
    #[error(
        "{file}: keys `{key_low}` = {low} and `{key_high}` = {high}: allowed only finite values \
         with {key_low} < {key_high}"
    )]
    Order {
        /// File path or origin.
        file: String,
        /// Key that must be the lower one.
        key_low: String,
        /// Its value.
        low: f64,
        /// Key that must be the higher one.
        key_high: String,
        /// Its value.
        high: f64,
    },
}

/// A value outside what is allowed; `allowed` says what is, in words.
pub fn out_of_range(
    file: &str,
    key: &str,
    value: impl Display,
    allowed: impl Into<String>,
) -> ValidationError {
    ValidationError::OutOfRange {
        file: file.into(),
        key: key.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// Fails unless every element is finite; the error names the first that is not, by index.
pub fn check_finite(file: &str, key: &str, v: &[f64]) -> Result<(), ValidationError> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(out_of_range(
            file,
            &format!("{key}[{i}]"),
            v[i],
            "a finite number",
        )),
    }
}

/// Fails unless the elements rise strictly (a NaN never rises).
pub fn check_increasing(file: &str, key: &str, v: &[f64]) -> Result<(), ValidationError> {
    match (1..v.len()).find(|&i| !v[i].gt(&v[i - 1])) {
        None => Ok(()),
        Some(i) => Err(ValidationError::NotMonotone {
            file: file.into(),
            key: key.into(),
            index: i,
            value: v[i],
            prev_index: i - 1,
            prev: v[i - 1],
        }),
    }
}

/// Fails unless `lo <= value <= hi` and finite. `unit` ends the allowed range in the message
/// (`0.15 to 0.6 m`); it may be empty.
pub fn check_range(
    file: &str,
    key: &str,
    value: f64,
    lo: f64,
    hi: f64,
    unit: &str,
) -> Result<(), ValidationError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(out_of_range(
            file,
            key,
            value,
            format!("{lo} to {hi} {unit}").trim_end(),
        ))
    }
}

/// Fails unless `0 < value <= hi` and finite.
pub fn check_positive(
    file: &str,
    key: &str,
    value: f64,
    hi: f64,
    unit: &str,
) -> Result<(), ValidationError> {
    if value.is_finite() && value > 0.0 && value <= hi {
        Ok(())
    } else {
        Err(out_of_range(
            file,
            key,
            value,
            format!("above 0 and at most {hi} {unit}").trim_end(),
        ))
    }
}

/// Fails unless both values are finite and `low < high`.
pub fn check_order(
    file: &str,
    key_low: &str,
    low: f64,
    key_high: &str,
    high: f64,
) -> Result<(), ValidationError> {
    if low.is_finite() && high.is_finite() && low < high {
        Ok(())
    } else {
        Err(ValidationError::Order {
            file: file.into(),
            key_low: key_low.into(),
            low,
            key_high: key_high.into(),
            high,
        })
    }
}

/// Fails unless `v` has exactly `expected` entries; `why` says what fixes the count.
pub fn check_count(
    file: &str,
    key: &str,
    v_len: usize,
    expected: usize,
    why: impl Into<String>,
) -> Result<(), ValidationError> {
    if v_len == expected {
        Ok(())
    } else {
        Err(ValidationError::Count {
            file: file.into(),
            key: key.into(),
            found: v_len,
            expected,
            why: why.into(),
        })
    }
}

/// Fails unless `v` has at least `least` entries; `why` says what needs them.
pub fn check_at_least(
    file: &str,
    key: &str,
    v_len: usize,
    least: usize,
    why: impl Into<String>,
) -> Result<(), ValidationError> {
    if v_len >= least {
        Ok(())
    } else {
        Err(ValidationError::TooFew {
            file: file.into(),
            key: key.into(),
            found: v_len,
            least,
            why: why.into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_error_names_file_key_value_and_the_allowed_range_with_its_unit() {
        let e = check_range("cal/c.toml", "vehicle.tyre_radius_m", -0.3, 0.15, 0.6, "m")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "cal/c.toml: key `vehicle.tyre_radius_m` = -0.3: allowed 0.15 to 0.6 m"
        );
        let e = check_range("f", "k", 1.6, 0.0, 1.0, "")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "f: key `k` = 1.6: allowed 0 to 1");
        assert!(check_range("f", "k", f64::NAN, 0.0, 1.0, "").is_err());
        assert!(check_range("f", "k", 1.0, 0.0, 1.0, "").is_ok());
    }

    #[test]
    fn positive_excludes_zero_and_non_finite_values() {
        assert!(check_positive("f", "k", 0.0, 1.0, "s").is_err());
        assert!(check_positive("f", "k", f64::INFINITY, f64::INFINITY, "s").is_err());
        let e = check_positive("f", "k", 2.0, 1.0, "s")
            .unwrap_err()
            .to_string();
        assert!(e.ends_with("allowed above 0 and at most 1 s"), "{e}");
    }

    #[test]
    fn non_finite_elements_are_named_by_index() {
        let e = check_finite("f", "x", &[0.0, f64::NAN]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "f: key `x[1]` = NaN: allowed a finite number"
        );
    }

    #[test]
    fn breakpoints_must_rise_strictly() {
        assert!(check_increasing("f", "x", &[0.0, 1.0, 2.0]).is_ok());
        let e = check_increasing("f", "x", &[0.0, 1.0, 1.0]).unwrap_err();
        assert!(matches!(e, ValidationError::NotMonotone { index: 2, .. }));
        assert!(
            e.to_string().contains("[2] = 1 does not exceed [1] = 1"),
            "{e}"
        );
        assert!(check_increasing("f", "x", &[0.0, f64::NAN]).is_err());
    }

    #[test]
    fn order_refuses_equal_and_non_finite_bounds_naming_both_keys() {
        assert!(check_order("f", "a", 1.0, "b", 2.0).is_ok());
        assert!(check_order("f", "a", 1.0, "b", 1.0).is_err());
        let e = check_order("f", "a", 1.0, "b", f64::INFINITY)
            .unwrap_err()
            .to_string();
        assert!(e.contains("allowed only finite values with a < b"), "{e}");
    }

    #[test]
    fn counts_say_how_many_are_allowed_and_why() {
        let e = check_count("f", "k", 5, 6, "6 gears")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "f: key `k` has 5 entries; allowed: exactly 6 (6 gears)");
        let e = check_at_least("f", "k", 1, 2, "to interpolate")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "f: key `k` has 1 entries; allowed: at least 2 (to interpolate)"
        );
        assert!(check_at_least("f", "k", 3, 2, "").is_ok());
    }
}
