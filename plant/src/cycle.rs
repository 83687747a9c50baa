//! Drive cycles: target speed (and optional road grade) against time.
//!
//! A cycle is a CSV file with the header `time_s,speed_kmh` and an optional `grade_pct` column
//! (rise over run x 100). Between rows the target is linear in time:
//! v*(t) = v_j + (t - t_j) (v_{j+1} - v_j) / (t_{j+1} - t_j), held at the last row after the end.
//! Time must rise strictly; speeds must be finite and >= 0. The built-in cycle is the EPA FTP-72
//! (UDDS) schedule, 1 Hz, 1370 rows (plant/data/ftp72.csv, US EPA, public domain).

use std::path::Path;

const FTP72_CSV: &str = include_str!("../data/ftp72.csv");

/// Name that selects the built-in FTP-72 cycle in [`Cycle::resolve`].
pub const FTP72_NAME: &str = "ftp72";

/// Longest cycle accepted, s of simulated time (24 h). A row whose time lies further than this
/// from the first row is refused while loading, before anything is sized by the cycle's length
/// (a run reserves one digest per simulated second and counts steps in `u64`).
pub const MAX_CYCLE_S: f64 = 86_400.0;

/// Shortest cycle accepted, s: one 1 ms step (a shorter one would "complete" with no step).
pub const MIN_CYCLE_S: f64 = shm_schema::STEP_S;

use hil_common::csv::{CsvError, CsvText};
use hil_common::table;
use hil_common::units::KMH_PER_MPS;

/// Why a cycle file cannot be used. Every variant names the file, and where it applies the row
/// (1-based line number in the file) and the column.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CycleError {
    /// The file cannot be read.
    #[error("{file}: cannot read the cycle file: {message}")]
    Io {
        /// File name.
        file: String,
        /// OS message.
        message: String,
    },
    /// The header lacks a required column.
    #[error("{file}: row 1 (header) has no column `{column}`; required columns: time_s, speed_kmh (optional: grade_pct); found: {found}")]
    MissingColumn {
        /// File name.
        file: String,
        /// Missing column.
        column: String,
        /// Header as found.
        found: String,
    },
    /// Time does not rise strictly.
    #[error("{file}: row {row}, column `time_s`: {value} does not exceed the previous time {previous}; allowed: strictly increasing time")]
    NonIncreasingTime {
        /// File name.
        file: String,
        /// 1-based line number.
        row: usize,
        /// Time found.
        value: f64,
        /// Time of the previous row.
        previous: f64,
    },
    /// A value is out of range.
    #[error("{file}: row {row}, column `{column}`: {value}; allowed: {allowed}")]
    OutOfRange {
        /// File name.
        file: String,
        /// 1-based line number.
        row: usize,
        /// Column name.
        column: String,
        /// Value found.
        value: f64,
        /// What is allowed.
        allowed: String,
    },
    /// The CSV text is unusable: a row with fewer fields than the header, a field that is not
    /// a number (both name the row, and the latter the column and the text found).
    #[error(transparent)]
    Csv(CsvError),
    /// The cycle is longer than [`MAX_CYCLE_S`].
    #[error("{file}: row {row}, column `time_s`: {value} s from the first row exceeds the longest cycle accepted, {limit} s (24 h)")]
    TooLong {
        /// File name.
        file: String,
        /// 1-based line number of the first row past the limit.
        row: usize,
        /// Time of that row from the first row, s.
        value: f64,
        /// The limit, s.
        limit: f64,
    },
    /// The cycle lasts less than one step.
    #[error(
        "{file}: the cycle lasts {duration} s, less than one step ({min} s); nothing would run"
    )]
    ShorterThanAStep {
        /// File name.
        file: String,
        /// Duration found, s.
        duration: f64,
        /// One step, s.
        min: f64,
    },
    /// Fewer than two data rows.
    #[error("{file}: {rows} data rows; a cycle needs at least 2")]
    TooShort {
        /// File name.
        file: String,
        /// Data rows found.
        rows: usize,
    },
}

/// A drive cycle: target speed and grade against time, starting at t = 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Cycle {
    name: String,
    time_s: Vec<f64>,
    speed_mps: Vec<f64>,
    grade: Vec<f64>,
    has_grade: bool,
    /// 1-based line of each breakpoint in its file (0 where a slice interpolated it).
    lines: Vec<usize>,
}

impl Cycle {
    /// The built-in EPA FTP-72 cycle.
    pub fn builtin_ftp72() -> Self {
        // Invariant: the embedded file is checked by the test
        // `builtin_ftp72_has_the_epa_distance_and_peak`; parsing it cannot fail at run time.
        Self::from_csv_str(FTP72_CSV, "ftp72 (built-in plant/data/ftp72.csv)")
            .expect("embedded FTP-72 cycle parses")
    }

    /// Reads a cycle CSV file.
    pub fn from_csv_path(path: &Path) -> Result<Self, CycleError> {
        let csv = CsvText::read(path).map_err(|e| match e {
            CsvError::Io { file, message } => CycleError::Io { file, message },
            CsvError::NoHeader { file } => CycleError::TooShort { file, rows: 0 },
            e => CycleError::Csv(e),
        })?;
        Self::from_csv(&csv)
    }

    /// `"ftp72"` names the built-in cycle; anything else is a path to a CSV file.
    pub fn resolve(name_or_path: &str) -> Result<Self, CycleError> {
        if name_or_path == FTP72_NAME {
            Ok(Self::builtin_ftp72())
        } else {
            Self::from_csv_path(Path::new(name_or_path))
        }
    }

    /// Parses cycle CSV text; `file` names the source in errors. Lines starting with `#` and
    /// blank lines are skipped.
    pub fn from_csv_str(text: &str, file: &str) -> Result<Self, CycleError> {
        let csv = CsvText::parse(text, file).map_err(|e| match e {
            CsvError::NoHeader { file } => CycleError::TooShort { file, rows: 0 },
            e => CycleError::Csv(e),
        })?;
        Self::from_csv(&csv)
    }

    /// The cycle in a parsed CSV text: columns `time_s`, `speed_kmh` and optionally `grade_pct`.
    fn from_csv(csv: &CsvText) -> Result<Self, CycleError> {
        let file = csv.file();
        let header = csv.header();
        let find = |name: &str| header.fields().iter().position(|c| c == name);
        let missing = |name: &str| CycleError::MissingColumn {
            file: file.to_string(),
            column: name.to_string(),
            found: header.joined(),
        };
        let it = find("time_s").ok_or_else(|| missing("time_s"))?;
        let iv = find("speed_kmh").ok_or_else(|| missing("speed_kmh"))?;
        let ig = find("grade_pct");

        let mut time_s = Vec::new();
        let mut speed_mps = Vec::new();
        let mut grade = Vec::new();
        let mut lines = Vec::new();
        for r in csv.rows() {
            let row = r.line();
            csv.no_extra_field(r).map_err(CycleError::Csv)?;
            if r.len() < header.len() {
                return Err(CycleError::Csv(CsvError::FieldCount {
                    file: file.to_string(),
                    row,
                    found: r.len(),
                    expected: header.len(),
                }));
            }
            let num = |idx: usize| csv.number(r, idx).map_err(CycleError::Csv);
            let t = num(it)?;
            let v = num(iv)?;
            if !t.is_finite() {
                return Err(CycleError::OutOfRange {
                    file: file.to_string(),
                    row,
                    column: "time_s".into(),
                    value: t,
                    allowed: "finite seconds".into(),
                });
            }
            if let Some(&prev) = time_s.last() {
                if t <= prev {
                    return Err(CycleError::NonIncreasingTime {
                        file: file.to_string(),
                        row,
                        value: t,
                        previous: prev,
                    });
                }
            }
            if let Some(&first) = time_s.first() {
                let from_first: f64 = t - first;
                if from_first > MAX_CYCLE_S {
                    return Err(CycleError::TooLong {
                        file: file.to_string(),
                        row,
                        value: from_first,
                        limit: MAX_CYCLE_S,
                    });
                }
            }
            if !v.is_finite() || v < 0.0 {
                return Err(CycleError::OutOfRange {
                    file: file.to_string(),
                    row,
                    column: "speed_kmh".into(),
                    value: v,
                    allowed: "finite and >= 0 km/h".into(),
                });
            }
            let g = match ig {
                Some(idx) => {
                    let g = num(idx)?;
                    if !g.is_finite() || g.abs() > 100.0 {
                        return Err(CycleError::OutOfRange {
                            file: file.to_string(),
                            row,
                            column: "grade_pct".into(),
                            value: g,
                            allowed: "finite, -100..=100 %".into(),
                        });
                    }
                    g / 100.0
                }
                None => 0.0,
            };
            time_s.push(t);
            speed_mps.push(v / KMH_PER_MPS);
            grade.push(g);
            lines.push(row);
        }
        if time_s.len() < 2 {
            return Err(CycleError::TooShort {
                file: file.to_string(),
                rows: time_s.len(),
            });
        }
        let duration = time_s[time_s.len() - 1] - time_s[0];
        if duration < MIN_CYCLE_S {
            return Err(CycleError::ShorterThanAStep {
                file: file.to_string(),
                duration,
                min: MIN_CYCLE_S,
            });
        }
        // Time is relative to the first row.
        let t0 = time_s[0];
        let given = time_s.clone();
        for t in &mut time_s {
            *t -= t0;
        }
        // Times whose differences vanish once made relative (-1 s, then 1e-300 s and 2e-300 s,
        // both 1 s after the first) no longer rise: refuse them with the row rather than
        // integrate a zero-length step.
        for i in 1..time_s.len() {
            if time_s[i] <= time_s[i - 1] {
                return Err(CycleError::NonIncreasingTime {
                    file: file.to_string(),
                    row: lines[i],
                    value: given[i],
                    previous: given[i - 1],
                });
            }
        }
        let has_grade = grade.iter().any(|&g| g != 0.0);
        Ok(Self {
            name: file.to_string(),
            time_s,
            speed_mps,
            grade,
            has_grade,
            lines,
        })
    }

    /// Where the cycle came from.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Time of the last row, s.
    pub fn duration_s(&self) -> f64 {
        self.time_s[self.time_s.len() - 1]
    }

    /// Breakpoint times, s.
    pub fn time_s(&self) -> &[f64] {
        &self.time_s
    }

    /// Breakpoint speeds, m/s.
    pub fn speed_mps(&self) -> &[f64] {
        &self.speed_mps
    }

    /// Breakpoint grades, rise over run.
    pub fn grade(&self) -> &[f64] {
        &self.grade
    }

    /// The first breakpoint whose |grade| exceeds `max_grade` (rise over run): its 1-based line
    /// in the cycle file (0 for a point a slice interpolated) and its grade.
    pub fn first_grade_beyond(&self, max_grade: f64) -> Option<(usize, f64)> {
        self.grade
            .iter()
            .position(|g| g.abs() > max_grade)
            .map(|i| (self.lines.get(i).copied().unwrap_or(0), self.grade[i]))
    }

    /// Lowest and highest target speed over [a, b] (clamped to the cycle, the target held
    /// beyond its ends), m/s. The target is linear between breakpoints, so the extremes lie at
    /// the ends of the window or at a breakpoint inside it. `hint` is a segment at or before
    /// `a` (kept by a forward-running caller, which then pays O(breakpoints in the window)).
    /// No allocation.
    #[inline]
    pub fn speed_range_mps_from(&self, hint: &mut usize, a: f64, b: f64) -> (f64, f64) {
        let va = self.speed_at_mps_from(hint, a);
        // b lies after a: searching forward from a's segment walks only the window.
        let mut hint_b = *hint;
        let vb = self.speed_at_mps_from(&mut hint_b, b);
        let (mut lo, mut hi) = (va.min(vb), va.max(vb));
        let mut j = *hint;
        while j < self.time_s.len() && self.time_s[j] < b {
            if self.time_s[j] > a {
                lo = lo.min(self.speed_mps[j]);
                hi = hi.max(self.speed_mps[j]);
            }
            j += 1;
        }
        (lo, hi)
    }

    #[inline]
    fn locate(&self, t: f64) -> (usize, f64) {
        table::locate(&self.time_s, t)
    }

    /// Target speed at time t, m/s.
    #[inline]
    pub fn speed_at_mps(&self, t_s: f64) -> f64 {
        let (j, f) = self.locate(t_s);
        table::fraction(&self.speed_mps, j, f)
    }

    /// Segment and fraction for time t, searching from `hint` (the segment of the previous
    /// call), so that a forward-running caller pays O(1) per call.
    #[inline]
    fn locate_from(&self, hint: &mut usize, t: f64) -> (usize, f64) {
        table::locate_from(&self.time_s, hint, t)
    }

    /// Target speed at time t, m/s, with a search hint (see [`Cycle::speed_at_mps`]).
    #[inline]
    pub fn speed_at_mps_from(&self, hint: &mut usize, t_s: f64) -> f64 {
        let (j, f) = self.locate_from(hint, t_s);
        table::fraction(&self.speed_mps, j, f)
    }

    /// Road grade at time t, rise over run (0.01 = 1 %).
    #[inline]
    pub fn grade_at(&self, t_s: f64) -> f64 {
        if !self.has_grade {
            return 0.0;
        }
        let (j, f) = self.locate(t_s);
        table::fraction(&self.grade, j, f)
    }

    /// Distance of the target trace, m (trapezoidal over the rows).
    pub fn distance_m(&self) -> f64 {
        self.time_s
            .windows(2)
            .zip(self.speed_mps.windows(2))
            .map(|(t, v)| (t[1] - t[0]) * 0.5 * (v[0] + v[1]))
            .sum()
    }

    /// The part of the cycle between t0 and t1 (clamped to the cycle), re-timed to start at 0.
    /// The end points are interpolated, so the slice reproduces the trace exactly.
    pub fn slice(&self, t0_s: f64, t1_s: f64) -> Cycle {
        let end = self.duration_s();
        let a = t0_s.clamp(0.0, end);
        let mut b = t1_s.clamp(0.0, end);
        if b <= a {
            b = (a + 1.0).min(end);
        }
        let a = a.min(b - f64::EPSILON * end.max(1.0));
        let mut time_s = vec![0.0];
        let mut speed_mps = vec![self.speed_at_mps(a)];
        let mut grade = vec![self.grade_at(a)];
        let mut lines = vec![0];
        for i in 0..self.time_s.len() {
            let t = self.time_s[i];
            if t > a && t < b {
                time_s.push(t - a);
                speed_mps.push(self.speed_mps[i]);
                grade.push(self.grade[i]);
                lines.push(self.lines.get(i).copied().unwrap_or(0));
            }
        }
        time_s.push(b - a);
        speed_mps.push(self.speed_at_mps(b));
        grade.push(self.grade_at(b));
        lines.push(0);
        let has_grade = grade.iter().any(|&g| g != 0.0);
        Cycle {
            name: format!("{} [{a} s..{b} s]", self.name),
            time_s,
            speed_mps,
            grade,
            has_grade,
            lines,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_ftp72_has_the_epa_distance_and_peak() {
        let c = Cycle::builtin_ftp72();
        assert_eq!(c.time_s().len(), 1370);
        assert_eq!(c.duration_s(), 1369.0);
        assert!(
            (c.distance_m() / 1000.0 - 11.99).abs() < 0.01,
            "{}",
            c.distance_m()
        );
        let vmax = c.speed_mps().iter().cloned().fold(0.0, f64::max) * 3.6;
        assert!((vmax - 91.25).abs() < 0.01);
        assert!((c.speed_at_mps(240.0) * 3.6 - 91.25).abs() < 0.01);
    }

    #[test]
    fn missing_speed_column_names_the_file_and_column() {
        let e = Cycle::from_csv_str("time_s,v\n0,0\n1,1\n", "my.csv").unwrap_err();
        let m = e.to_string();
        assert!(m.contains("my.csv") && m.contains("speed_kmh"), "{m}");
    }

    #[test]
    fn times_whose_differences_vanish_relative_to_the_first_are_refused() {
        // Relative to -1 s, 1e-300 s and 2e-300 s both round to 1 s.
        let e = Cycle::from_csv_str("time_s,speed_kmh\n-1,0\n1e-300,5\n2e-300,6\n", "c.csv")
            .unwrap_err();
        assert!(
            matches!(e, CycleError::NonIncreasingTime { row: 4, .. }),
            "{e}"
        );
    }

    #[test]
    fn non_increasing_time_names_the_row() {
        let e = Cycle::from_csv_str("time_s,speed_kmh\n0,0\n1,5\n1,6\n", "c.csv").unwrap_err();
        assert!(
            matches!(e, CycleError::NonIncreasingTime { row: 4, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("row 4"));
    }

    #[test]
    fn negative_and_non_finite_speed_are_refused_with_the_row() {
        let e = Cycle::from_csv_str("time_s,speed_kmh\n0,0\n1,-2\n", "c.csv").unwrap_err();
        assert!(e.to_string().contains("row 3") && e.to_string().contains("speed_kmh"));
        let e = Cycle::from_csv_str("time_s,speed_kmh\n0,0\n1,NaN\n", "c.csv").unwrap_err();
        assert!(matches!(e, CycleError::OutOfRange { row: 3, .. }), "{e}");
        let e = Cycle::from_csv_str("time_s,speed_kmh\n0,0\n1,inf\n", "c.csv").unwrap_err();
        assert!(matches!(e, CycleError::OutOfRange { row: 3, .. }), "{e}");
    }

    #[test]
    fn hinted_lookup_equals_the_binary_search_forwards_and_backwards() {
        let c = Cycle::builtin_ftp72();
        let mut hint = 0;
        for k in (0..14_000).chain((0..14_000).rev()) {
            let t = k as f64 * 0.1 - 1.0;
            assert_eq!(c.speed_at_mps_from(&mut hint, t), c.speed_at_mps(t));
        }
    }

    #[test]
    fn optional_grade_column_is_read_in_percent() {
        let c =
            Cycle::from_csv_str("time_s,speed_kmh,grade_pct\n0,0,2\n10,36,4\n", "g.csv").unwrap();
        assert!((c.grade_at(5.0) - 0.03).abs() < 1e-12);
        assert!((c.speed_at_mps(5.0) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn a_cycle_past_24_h_is_refused_at_its_row_with_the_limit() {
        let e =
            Cycle::from_csv_str("time_s,speed_kmh\n0,0\n10,5\n1e13,0\n", "long.csv").unwrap_err();
        assert!(matches!(e, CycleError::TooLong { row: 4, .. }), "{e}");
        let m = e.to_string();
        assert!(m.contains("long.csv") && m.contains("86400"), "{m}");
        // Relative to the first row: a cycle starting late is judged by its length.
        assert!(Cycle::from_csv_str("time_s,speed_kmh\n1e6,0\n1.00001e6,5\n", "c.csv").is_ok());
        assert!(Cycle::from_csv_str("time_s,speed_kmh\n0,0\n86400,0\n", "c.csv").is_ok());
    }

    #[test]
    fn a_cycle_shorter_than_one_step_is_refused() {
        let e = Cycle::from_csv_str("time_s,speed_kmh\n0,0\n0.0004,0\n", "short.csv").unwrap_err();
        assert!(matches!(e, CycleError::ShorterThanAStep { .. }), "{e}");
        assert!(e.to_string().contains("0.001"), "{e}");
    }

    #[test]
    fn an_extra_field_in_a_cycle_row_is_refused() {
        let e = Cycle::from_csv_str("time_s,speed_kmh\n0,0\n1,5,9\n", "x.csv").unwrap_err();
        assert!(
            e.to_string().contains("row 3, column 3: extra field `9`"),
            "{e}"
        );
    }

    #[test]
    fn the_grade_check_names_the_line_and_the_speed_range_spans_the_window() {
        let c = Cycle::from_csv_str(
            "time_s,speed_kmh,grade_pct\n# c\n0,0,0\n10,36,40\n20,0,0\n",
            "g.csv",
        )
        .unwrap();
        assert_eq!(c.first_grade_beyond(0.30), Some((4, 0.40)));
        assert_eq!(c.first_grade_beyond(0.50), None);
        let mut hint = 0;
        let (lo, hi) = c.speed_range_mps_from(&mut hint, 9.0, 11.0);
        assert!(
            (lo - 9.0).abs() < 1e-12 && (hi - 10.0).abs() < 1e-12,
            "{lo} {hi}"
        );
        let (lo, hi) = c.speed_range_mps_from(&mut hint, 19.0, 21.0);
        assert!(lo.abs() < 1e-12 && (hi - 1.0).abs() < 1e-12, "{lo} {hi}");
    }

    #[test]
    fn slice_restarts_at_zero_and_keeps_the_trace() {
        let c = Cycle::builtin_ftp72();
        let s = c.slice(340.0, 400.0);
        assert_eq!(s.duration_s(), 60.0);
        for k in 0..600 {
            let t = k as f64 * 0.1;
            assert!((s.speed_at_mps(t) - c.speed_at_mps(340.0 + t)).abs() < 1e-12);
        }
    }
}
