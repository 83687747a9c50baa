//! 1-D and 2-D lookup tables: piecewise-linear and bilinear interpolation over strictly
//! increasing breakpoints, clamped outside the grid.
//!
//! 1-D, between breakpoints x_j < x_{j+1}:
//!
//! `y(x) = y_j + f (y_{j+1} - y_j)`, `f = (x - x_j) / (x_{j+1} - x_j)` (fraction form), or
//! `y(x) = y_j + (y_{j+1} - y_j) (x - x_j) / (x_{j+1} - x_j)` (slope form),
//!
//! and outside `[x_0, x_n]` the end value is held (clamping): `y(x) = y_0` for `x < x_0`,
//! `y(x) = y_n` for `x > x_n`. 2-D: bilinear over a rectangular grid, first along the second
//! axis, then along the first, each axis clamped the same way.
//!
//! In exact arithmetic all the methods agree. In floating point the two forms round differently,
//! and so does the choice of segment for an x that lies exactly on an interior breakpoint (the
//! segment to its right gives `y_j + 0`, the one to its left `y_{j-1} + 1 (y_j - y_{j-1})`).
//! The plant, the controller and the tools have always used particular conventions, and their
//! results are pinned bit for bit by golden runs, so [`Table1`] offers each convention as a
//! named, documented method rather than one that would change numbers:
//!
//! | method | form | segment of an interior breakpoint | ends | NaN |
//! | --- | --- | --- | --- | --- |
//! | [`Table1::eval`], [`Table1::eval_from`] | fraction | right | `f = 0` on the first segment, `f = 1` on the last | as below `x_0` |
//! | [`Table1::eval_slope`] | slope | right | exact `y_0`, `y_n` | NaN |
//! | [`Table1::eval_slope_left`] | slope | left | exact `y_0`, `y_n` | NaN |
//! | [`Table1::eval_left_closed`] | fraction | left, `x_n` too | exact `y_0` at or below `x_0`, exact `y_n` above `x_n` | `y_n` |
//! | [`Table1::eval_slope_left_closed`] | slope | left, `x_n` too | as above | `y_n` |
//!
//! The same functions exist over plain slices ([`eval_left_closed`] and friends) for data that
//! is checked elsewhere or kept in public vectors. Tables are validated once at construction
//! (finite, strictly increasing axes; one finite value per breakpoint or grid node) with a
//! [`TableError`] that names the axis or the values and what is wrong. A lookup allocates
//! nothing and costs a binary search per axis (or O(1) with a hint, [`Table1::eval_from`]).

/// Why a table cannot be built. The caller adds the file (and section) in front.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TableError {
    /// An axis has fewer breakpoints than the table needs.
    #[error("axis `{axis}` has {len} breakpoints; at least {min} are needed")]
    TooShort {
        /// Axis name (key).
        axis: String,
        /// Breakpoints found.
        len: usize,
        /// Breakpoints needed.
        min: usize,
    },
    /// An axis is not strictly increasing.
    #[error(
        "axis `{axis}` is not strictly increasing: breakpoint {index} = {value} follows {previous}; \
         allowed: strictly increasing values"
    )]
    NotMonotone {
        /// Axis name (key).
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
        /// Axis or value name (key).
        what: String,
        /// Index (0-based, row-major for grids).
        index: usize,
        /// The value found.
        value: f64,
    },
    /// The value count does not match the axes.
    #[error("`{what}` has {found} values; the axes need {expected}")]
    Shape {
        /// Value name (key).
        what: String,
        /// Values found.
        found: usize,
        /// Values expected.
        expected: usize,
    },
}

/// Checks that `xs` has at least `min` breakpoints, each finite and above the one before.
pub fn check_axis(axis: &str, xs: &[f64], min: usize) -> Result<(), TableError> {
    if xs.len() < min {
        return Err(TableError::TooShort {
            axis: axis.to_string(),
            len: xs.len(),
            min,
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

/// Checks that `vs` has `expected` values, all finite.
pub fn check_values(what: &str, vs: &[f64], expected: usize) -> Result<(), TableError> {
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

/// Segment j with `xs[j] <= x < xs[j+1]` and the fraction `f` within it; below `xs[0]` (and for
/// NaN) `(0, 0.0)`, at or above the last breakpoint `(n - 2, 1.0)`. Needs `xs.len() >= 2`.
#[inline]
pub fn locate(xs: &[f64], x: f64) -> (usize, f64) {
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

/// [`locate`] searching from `hint` (the segment of the previous call, updated), so that a
/// caller whose x moves a little per call pays O(1). Same result as [`locate`].
#[inline]
pub fn locate_from(xs: &[f64], hint: &mut usize, x: f64) -> (usize, f64) {
    let n = xs.len();
    if x <= xs[0] || x.is_nan() {
        *hint = 0;
        return (0, 0.0);
    }
    if x >= xs[n - 1] {
        *hint = n - 2;
        return (n - 2, 1.0);
    }
    let mut j = (*hint).min(n - 2);
    while xs[j + 1] <= x {
        j += 1;
    }
    while xs[j] > x {
        j -= 1;
    }
    *hint = j;
    (j, (x - xs[j]) / (xs[j + 1] - xs[j]))
}

/// Fraction form on segment j (from [`locate`] or [`locate_from`]):
/// `ys[j] + f * (ys[j+1] - ys[j])`. Several value columns over one axis locate once and call
/// this per column.
#[inline]
pub fn fraction(ys: &[f64], j: usize, f: f64) -> f64 {
    ys[j] + f * (ys[j + 1] - ys[j])
}

/// Slope form on the segment ending at breakpoint i: `y0 + (y1 - y0) * (x - x0) / (x1 - x0)`.
#[inline]
fn slope(xs: &[f64], ys: &[f64], i: usize, x: f64) -> f64 {
    let (x0, x1, y0, y1) = (xs[i - 1], xs[i], ys[i - 1], ys[i]);
    y0 + (y1 - y0) * (x - x0) / (x1 - x0)
}

/// Fraction form, segment to the right of a breakpoint, ends by `f = 0` / `f = 1`
/// ([`locate`]). Needs `xs.len() >= 2` and `ys.len() == xs.len()`.
#[inline]
pub fn eval_fraction(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let (j, f) = locate(xs, x);
    fraction(ys, j, f)
}

/// Slope form, segment to the right of a breakpoint (`xs[i-1] <= x < xs[i]`), exact end values
/// at and outside the ends, NaN for NaN. Needs non-empty `xs`, `ys.len() == xs.len()`.
#[inline]
pub fn eval_slope(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    slope_clamped(xs, ys, x, false)
}

/// Slope form, segment to the left of a breakpoint (`xs[i-1] < x <= xs[i]`), exact end values
/// at and outside the ends, NaN for NaN. Needs non-empty `xs`, `ys.len() == xs.len()`.
#[inline]
pub fn eval_slope_left(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    slope_clamped(xs, ys, x, true)
}

/// The slope form with exact end values; `left` picks the segment that owns an interior
/// breakpoint. NaN takes the first segment's formula, which gives NaN.
#[inline]
fn slope_clamped(xs: &[f64], ys: &[f64], x: f64, left: bool) -> f64 {
    let n = xs.len();
    if n == 1 || x <= xs[0] {
        return ys[0];
    }
    if x >= xs[n - 1] {
        return ys[n - 1];
    }
    // Here 1 <= i <= n-1: the first index with xs[i] >= x (left) or xs[i] > x (right).
    let i = if x.is_nan() {
        1
    } else if left {
        xs.partition_point(|&b| b < x)
    } else {
        xs.partition_point(|&b| b <= x)
    };
    slope(xs, ys, i, x)
}

/// First index i >= 1 with `x <= xs[i]` for `xs[0] < x <= xs[n-1]`; None above the last
/// breakpoint or for NaN.
#[inline]
fn left_closed_segment(xs: &[f64], x: f64) -> Option<usize> {
    if x <= xs[xs.len() - 1] {
        Some(xs.partition_point(|&b| b < x))
    } else {
        None
    }
}

/// Fraction form, segment to the left of a breakpoint, the last breakpoint included
/// (`xs[i-1] < x <= xs[i]`): `y0` at or below `xs[0]`, `y_n` above the last breakpoint and for
/// NaN. Needs non-empty `xs`, `ys.len() == xs.len()`.
#[inline]
pub fn eval_left_closed(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    if x <= xs[0] {
        return ys[0];
    }
    match left_closed_segment(xs, x) {
        Some(i) => {
            let f = (x - xs[i - 1]) / (xs[i] - xs[i - 1]);
            ys[i - 1] + f * (ys[i] - ys[i - 1])
        }
        None => ys[ys.len() - 1],
    }
}

/// Slope form with the segments and ends of [`eval_left_closed`]. Needs non-empty `xs`,
/// `ys.len() == xs.len()`.
#[inline]
pub fn eval_slope_left_closed(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    if x <= xs[0] {
        return ys[0];
    }
    match left_closed_segment(xs, x) {
        Some(i) => slope(xs, ys, i, x),
        None => ys[ys.len() - 1],
    }
}

/// A piecewise-linear function of one variable, clamped outside its breakpoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Table1 {
    x: Vec<f64>,
    y: Vec<f64>,
}

impl Table1 {
    /// Builds a table of at least two breakpoints; `axis` and `what` name the axis and the
    /// values in errors.
    pub fn new(axis: &str, x: Vec<f64>, what: &str, y: Vec<f64>) -> Result<Self, TableError> {
        Self::with_min_len(2, axis, x, what, y)
    }

    /// Builds a table of at least `min` breakpoints (`min >= 1`; a table of one breakpoint is
    /// the constant `y_0` under every method).
    pub fn with_min_len(
        min: usize,
        axis: &str,
        x: Vec<f64>,
        what: &str,
        y: Vec<f64>,
    ) -> Result<Self, TableError> {
        check_axis(axis, &x, min.max(1))?;
        check_values(what, &y, x.len())?;
        Ok(Self { x, y })
    }

    /// y(x) in fraction form on the segment `x_j <= x < x_{j+1}`; below `x_0` (and for NaN)
    /// `f = 0` on the first segment, at or above `x_n` `f = 1` on the last.
    #[inline]
    pub fn eval(&self, x: f64) -> f64 {
        if self.x.len() == 1 {
            return self.y[0];
        }
        eval_fraction(&self.x, &self.y, x)
    }

    /// [`Table1::eval`] searching from `hint` (the segment of the previous call, updated):
    /// O(1) for a forward-running caller. Same result as [`Table1::eval`].
    #[inline]
    pub fn eval_from(&self, hint: &mut usize, x: f64) -> f64 {
        if self.x.len() == 1 {
            return self.y[0];
        }
        let (j, f) = locate_from(&self.x, hint, x);
        fraction(&self.y, j, f)
    }

    /// y(x) in slope form on the segment `x_{i-1} <= x < x_i`, exact end values outside, NaN
    /// for NaN ([`eval_slope`]).
    #[inline]
    pub fn eval_slope(&self, x: f64) -> f64 {
        eval_slope(&self.x, &self.y, x)
    }

    /// y(x) in slope form on the segment `x_{i-1} < x <= x_i`, exact end values outside, NaN
    /// for NaN ([`eval_slope_left`]).
    #[inline]
    pub fn eval_slope_left(&self, x: f64) -> f64 {
        eval_slope_left(&self.x, &self.y, x)
    }

    /// y(x) in fraction form on the segment `x_{i-1} < x <= x_i`, the last breakpoint included
    /// ([`eval_left_closed`]).
    #[inline]
    pub fn eval_left_closed(&self, x: f64) -> f64 {
        eval_left_closed(&self.x, &self.y, x)
    }

    /// y(x) in slope form on the segment `x_{i-1} < x <= x_i`, the last breakpoint included
    /// ([`eval_slope_left_closed`]).
    #[inline]
    pub fn eval_slope_left_closed(&self, x: f64) -> f64 {
        eval_slope_left_closed(&self.x, &self.y, x)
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
    /// Builds the grid (at least two breakpoints per axis); the names label axes and values in
    /// errors.
    pub fn new(
        x_axis: &str,
        x: Vec<f64>,
        y_axis: &str,
        y: Vec<f64>,
        what: &str,
        z: Vec<f64>,
    ) -> Result<Self, TableError> {
        check_axis(x_axis, &x, 2)?;
        check_axis(y_axis, &y, 2)?;
        check_values(what, &z, x.len() * y.len())?;
        Ok(Self { x, y, z })
    }

    /// z(x, y): with `(i, fx)` and `(j, fy)` from [`locate`] on each axis,
    /// `a = z_ij + fy (z_i,j+1 - z_ij)`, `b = z_i+1,j + fy (z_i+1,j+1 - z_i+1,j)`,
    /// `z = a + fx (b - a)`; clamped to the edge values outside.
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

    fn t() -> Table1 {
        Table1::new("x", vec![0.0, 1.0, 3.0], "y", vec![0.0, 10.0, 30.0]).unwrap()
    }

    #[test]
    fn every_method_is_exact_at_breakpoints_clamps_and_interpolates() {
        let t = t();
        type Eval = fn(&Table1, f64) -> f64;
        let methods: [(&str, Eval); 5] = [
            ("eval", Table1::eval),
            ("eval_slope", Table1::eval_slope),
            ("eval_slope_left", Table1::eval_slope_left),
            ("eval_left_closed", Table1::eval_left_closed),
            ("eval_slope_left_closed", Table1::eval_slope_left_closed),
        ];
        for (name, m) in methods {
            assert_eq!(m(&t, 0.0), 0.0, "{name} at x0");
            assert_eq!(m(&t, 1.0), 10.0, "{name} at an interior breakpoint");
            assert_eq!(m(&t, 3.0), 30.0, "{name} at xn");
            assert_eq!(m(&t, 0.5), 5.0, "{name} between");
            assert_eq!(m(&t, 2.0), 20.0, "{name} between");
            assert_eq!(m(&t, -1.0), 0.0, "{name} below");
            assert_eq!(m(&t, 9.0), 30.0, "{name} above");
        }
    }

    #[test]
    fn hinted_lookup_equals_the_binary_search() {
        let t = Table1::new(
            "x",
            vec![0.0, 1.0, 2.5, 4.0],
            "y",
            vec![1.0, -2.0, 7.0, 3.0],
        )
        .unwrap();
        let mut hint = 0;
        let xs: Vec<f64> = (-10..60).map(|k| k as f64 * 0.1).collect();
        for &x in xs.iter().chain(xs.iter().rev()) {
            assert_eq!(
                t.eval_from(&mut hint, x).to_bits(),
                t.eval(x).to_bits(),
                "x = {x}"
            );
        }
    }

    #[test]
    fn nan_follows_each_methods_rule() {
        let t = t();
        assert_eq!(t.eval(f64::NAN), 0.0);
        assert!(t.eval_slope(f64::NAN).is_nan());
        assert!(t.eval_slope_left(f64::NAN).is_nan());
        assert_eq!(t.eval_left_closed(f64::NAN), 30.0);
        assert_eq!(t.eval_slope_left_closed(f64::NAN), 30.0);
    }

    #[test]
    fn the_forms_are_the_documented_expressions() {
        // Values where the forms round differently: each method must be its own expression.
        let xs = [0.0, 0.3, 1.7];
        let ys = [0.1, 0.7, 0.2];
        let x = 0.9;
        let (x0, x1, y0, y1) = (0.3, 1.7, 0.7, 0.2);
        let f = (x - x0) / (x1 - x0);
        assert_eq!(
            eval_fraction(&xs, &ys, x).to_bits(),
            (y0 + f * (y1 - y0)).to_bits()
        );
        let s = y0 + (y1 - y0) * (x - x0) / (x1 - x0);
        assert_eq!(eval_slope(&xs, &ys, x).to_bits(), s.to_bits());
        assert_eq!(eval_slope_left(&xs, &ys, x).to_bits(), s.to_bits());
        // At the last breakpoint the closed-left forms use the last segment.
        let at_end = ys[1] + 1.0 * (ys[2] - ys[1]);
        assert_eq!(eval_left_closed(&xs, &ys, 1.7).to_bits(), at_end.to_bits());
        assert_eq!(eval_slope(&xs, &ys, 1.7), 0.2);
    }

    #[test]
    fn a_single_breakpoint_is_a_constant_where_allowed() {
        let t = Table1::with_min_len(1, "x", vec![2.0], "y", vec![5.0]).unwrap();
        for x in [-1.0, 2.0, 9.0] {
            assert_eq!(t.eval(x), 5.0);
            assert_eq!(t.eval_slope_left(x), 5.0);
            assert_eq!(t.eval_left_closed(x), 5.0);
        }
        let e = Table1::new("speed_rpm", vec![2.0], "y", vec![5.0]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "axis `speed_rpm` has 1 breakpoints; at least 2 are needed"
        );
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
        assert_eq!(t.eval(0.0, 0.0), 0.0);
        assert_eq!(t.eval(0.5, 1.0), 6.0);
        assert_eq!(t.eval(5.0, -5.0), 10.0);
        assert_eq!(t.at(1, 0), 10.0);
    }

    #[test]
    fn bad_axes_are_refused_naming_the_key_and_breakpoint() {
        let e = Table1::new("speed_rpm", vec![0.0, 2.0, 1.0], "y", vec![0.0; 3]).unwrap_err();
        assert!(matches!(e, TableError::NotMonotone { index: 2, .. }));
        assert_eq!(
            e.to_string(),
            "axis `speed_rpm` is not strictly increasing: breakpoint 2 = 1 follows 2; \
             allowed: strictly increasing values"
        );
        let e = Table2::new(
            "t",
            vec![0.0, 1.0],
            "w",
            vec![0.0, f64::INFINITY],
            "z",
            vec![0.0; 4],
        )
        .unwrap_err();
        assert_eq!(e.to_string(), "`w` index 1 is inf; allowed: finite numbers");
        let e = Table1::new("x", vec![0.0, 1.0], "ocv_v", vec![0.0]).unwrap_err();
        assert_eq!(e.to_string(), "`ocv_v` has 1 values; the axes need 2");
        let e = Table1::new("x", vec![0.0, 1.0], "ocv_v", vec![0.0, f64::NAN]).unwrap_err();
        assert!(matches!(e, TableError::NonFinite { index: 1, .. }), "{e}");
        assert!(e.to_string().contains("ocv_v"));
        let e =
            Table2::new("t", vec![0.0, 1.0], "w", vec![0.0, 1.0], "z", vec![0.0; 3]).unwrap_err();
        assert!(matches!(e, TableError::Shape { expected: 4, .. }), "{e}");
    }
}
