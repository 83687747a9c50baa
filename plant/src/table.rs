//! Interpolation tables for maps read from data files.
//!
//! 1-D: piecewise-linear y(x) through breakpoints (x_j, y_j) with x strictly increasing,
//! y = y_j + (x - x_j) (y_{j+1} - y_j) / (x_{j+1} - x_j), held constant outside [x_0, x_n].
//! 2-D: bilinear z(x, y) over a rectangular grid with both axes strictly increasing, clamped at
//! the edges. Axes are validated once at construction; a lookup allocates nothing and costs a
//! binary search per axis.

/// Why a table cannot be built. The caller adds the file and key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TableError {
    /// An axis has fewer than two breakpoints.
    #[error("axis `{axis}` has {len} breakpoints; at least 2 are needed")]
    TooShort {
        /// Axis name.
        axis: String,
        /// Breakpoints found.
        len: usize,
    },
    /// An axis is not strictly increasing.
    #[error(
        "axis `{axis}` is not strictly increasing: breakpoint {index} = {value} follows {previous}; \
         allowed: strictly increasing values"
    )]
    NotMonotone {
        /// Axis name.
        axis: String,
        /// Index of the offending breakpoint (0-based).
        index: usize,
        /// Its value.
        value: f64,
        /// The value before it.
        previous: f64,
    },
    /// A breakpoint or table value is NaN or infinite.
    #[error("`{what}` index {index} is {value}; allowed: finite numbers")]
    NonFinite {
        /// Axis or value name.
        what: String,
        /// Index (0-based, row-major for grids).
        index: usize,
        /// The value found.
        value: f64,
    },
    /// The value count does not match the axes.
    #[error("`{what}` has {found} values; the axes need {expected}")]
    Shape {
        /// Value name.
        what: String,
        /// Values found.
        found: usize,
        /// Values expected.
        expected: usize,
    },
}

fn check_axis(axis: &str, xs: &[f64]) -> Result<(), TableError> {
    if xs.len() < 2 {
        return Err(TableError::TooShort {
            axis: axis.to_string(),
            len: xs.len(),
        });
    }
    for (i, &x) in xs.iter().enumerate() {
        if !x.is_finite() {
            return Err(TableError::NonFinite {
                what: axis.to_string(),
                index: i,
                value: x,
            });
        }
        if i > 0 && x <= xs[i - 1] {
            return Err(TableError::NotMonotone {
                axis: axis.to_string(),
                index: i,
                value: x,
                previous: xs[i - 1],
            });
        }
    }
    Ok(())
}

fn check_values(what: &str, vs: &[f64], expected: usize) -> Result<(), TableError> {
    if vs.len() != expected {
        return Err(TableError::Shape {
            what: what.to_string(),
            found: vs.len(),
            expected,
        });
    }
    if let Some((i, &v)) = vs.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(TableError::NonFinite {
            what: what.to_string(),
            index: i,
            value: v,
        });
    }
    Ok(())
}

/// Segment index j with xs[j] <= x < xs[j+1] and the fraction within it, clamped to the ends.
#[inline]
fn locate(xs: &[f64], x: f64) -> (usize, f64) {
    let n = xs.len();
    if x <= xs[0] || x.is_nan() {
        return (0, 0.0);
    }
    if x >= xs[n - 1] {
        return (n - 2, 1.0);
    }
    // First index with xs[i] > x, minus one: xs[j] <= x < xs[j+1].
    let j = xs.partition_point(|&v| v <= x) - 1;
    let f = (x - xs[j]) / (xs[j + 1] - xs[j]);
    (j, f)
}

/// A piecewise-linear function of one variable, clamped outside its breakpoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Table1 {
    x: Vec<f64>,
    y: Vec<f64>,
}

impl Table1 {
    /// Builds the table; `axis` and `what` name the axis and the values in errors.
    pub fn new(axis: &str, x: Vec<f64>, what: &str, y: Vec<f64>) -> Result<Self, TableError> {
        check_axis(axis, &x)?;
        check_values(what, &y, x.len())?;
        Ok(Self { x, y })
    }

    /// y(x), linear between breakpoints, held at the end values outside.
    #[inline]
    pub fn eval(&self, x: f64) -> f64 {
        let (j, f) = locate(&self.x, x);
        self.y[j] + f * (self.y[j + 1] - self.y[j])
    }

    /// Breakpoints.
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// Values at the breakpoints.
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// A copy with the axis scaled by `sx` and the values by `sy` (both > 0).
    pub fn scaled(&self, sx: f64, sy: f64) -> Self {
        Self {
            x: self.x.iter().map(|v| v * sx).collect(),
            y: self.y.iter().map(|v| v * sy).collect(),
        }
    }
}

/// A bilinear function of two variables over a rectangular grid, clamped at the edges.
/// Values are row-major: `z[i * y.len() + j]` belongs to `(x[i], y[j])`.
#[derive(Debug, Clone, PartialEq)]
pub struct Table2 {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
}

impl Table2 {
    /// Builds the grid; the names label axes and values in errors.
    pub fn new(
        x_axis: &str,
        x: Vec<f64>,
        y_axis: &str,
        y: Vec<f64>,
        what: &str,
        z: Vec<f64>,
    ) -> Result<Self, TableError> {
        check_axis(x_axis, &x)?;
        check_axis(y_axis, &y)?;
        check_values(what, &z, x.len() * y.len())?;
        Ok(Self { x, y, z })
    }

    /// z(x, y), bilinear inside the grid, clamped to the edge values outside.
    #[inline]
    pub fn eval(&self, x: f64, y: f64) -> f64 {
        let (i, fx) = locate(&self.x, x);
        let (j, fy) = locate(&self.y, y);
        let ny = self.y.len();
        let z00 = self.z[i * ny + j];
        let z01 = self.z[i * ny + j + 1];
        let z10 = self.z[(i + 1) * ny + j];
        let z11 = self.z[(i + 1) * ny + j + 1];
        let a = z00 + fy * (z01 - z00);
        let b = z10 + fy * (z11 - z10);
        a + fx * (b - a)
    }

    /// First-axis breakpoints.
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// Second-axis breakpoints.
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// Grid values, row-major.
    pub fn z(&self) -> &[f64] {
        &self.z
    }

    /// Value at grid node (i, j).
    pub fn at(&self, i: usize, j: usize) -> f64 {
        self.z[i * self.y.len() + j]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table1_interpolates_linearly_and_clamps() {
        let t = Table1::new("x", vec![0.0, 1.0, 3.0], "y", vec![0.0, 10.0, 30.0]).unwrap();
        assert_eq!(t.eval(0.5), 5.0);
        assert_eq!(t.eval(2.0), 20.0);
        assert_eq!(t.eval(-1.0), 0.0);
        assert_eq!(t.eval(9.0), 30.0);
        assert_eq!(t.eval(1.0), 10.0);
    }

    #[test]
    fn table2_is_exact_at_nodes_and_bilinear_between() {
        let t = Table2::new(
            "x",
            vec![0.0, 1.0],
            "y",
            vec![0.0, 2.0],
            "z",
            vec![0.0, 2.0, 10.0, 12.0],
        )
        .unwrap();
        assert_eq!(t.eval(1.0, 2.0), 12.0);
        assert_eq!(t.eval(0.5, 1.0), 6.0);
        assert_eq!(t.eval(5.0, -5.0), 10.0);
    }

    #[test]
    fn non_monotone_axis_is_refused_naming_the_breakpoint() {
        let e = Table1::new("speed_rpm", vec![0.0, 2.0, 1.0], "y", vec![0.0; 3]).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("speed_rpm") && msg.contains("index") || msg.contains("breakpoint 2"));
        assert!(matches!(e, TableError::NotMonotone { index: 2, .. }));
    }

    #[test]
    fn wrong_value_count_and_nan_are_refused() {
        assert!(matches!(
            Table1::new("x", vec![0.0, 1.0], "y", vec![0.0]),
            Err(TableError::Shape { .. })
        ));
        assert!(matches!(
            Table1::new("x", vec![0.0, f64::NAN], "y", vec![0.0, 1.0]),
            Err(TableError::NonFinite { .. })
        ));
    }
}
