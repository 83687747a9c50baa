//! One-dimensional piecewise-linear tables, the form of every curve in the calibration.
//!
//! `y(x) = y_{i-1} + (y_i - y_{i-1}) (x - x_{i-1}) / (x_i - x_{i-1})` for `x_{i-1} < x <= x_i`,
//! clamped to the end values outside the breakpoints.

use hil_common::validate::{check_at_least, check_count, check_finite, check_increasing};

use super::CalibrationError;

/// One-dimensional piecewise-linear table, clamped at both ends. Evaluation never allocates.
#[derive(Debug, Clone, PartialEq)]
pub struct Lookup1 {
    x: Vec<f64>,
    y: Vec<f64>,
}

impl Lookup1 {
    /// Builds a table after checking that `x` rises strictly and both have the same, non-zero,
    /// length and are finite.
    pub fn new(
        file: &str,
        key_x: &str,
        x: &[f64],
        key_y: &str,
        y: &[f64],
    ) -> Result<Self, CalibrationError> {
        check_at_least(
            file,
            key_x,
            x.len(),
            1,
            "a table needs at least one breakpoint",
        )?;
        check_count(
            file,
            key_y,
            y.len(),
            x.len(),
            format!("one value per breakpoint of `{key_x}`"),
        )?;
        check_finite(file, key_x, x)?;
        check_finite(file, key_y, y)?;
        check_increasing(file, key_x, x)?;
        Ok(Self {
            x: x.to_vec(),
            y: y.to_vec(),
        })
    }

    /// Linear interpolation, clamped to the end values outside the breakpoints: the slope form
    /// on the segment to the left of a breakpoint ([`hil_common::table::eval_slope_left`]).
    #[inline]
    pub fn eval(&self, x: f64) -> f64 {
        hil_common::table::eval_slope_left(&self.x, &self.y, x)
    }

    /// The breakpoints.
    pub fn xs(&self) -> &[f64] {
        &self.x
    }

    /// The values.
    pub fn ys(&self) -> &[f64] {
        &self.y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookup_interpolates_and_clamps() {
        let t = Lookup1::new("f", "x", &[0.0, 1.0, 3.0], "y", &[0.0, 10.0, 30.0]).unwrap();
        assert_eq!(t.eval(-1.0), 0.0);
        assert_eq!(t.eval(0.5), 5.0);
        assert_eq!(t.eval(2.0), 20.0);
        assert_eq!(t.eval(9.0), 30.0);
        assert!(Lookup1::new("f", "x", &[0.0, 0.0], "y", &[1.0, 2.0]).is_err());
        assert!(Lookup1::new("f", "x", &[0.0, 1.0], "y", &[1.0]).is_err());
        assert!(Lookup1::new("f", "x", &[], "y", &[]).is_err());
    }
}
