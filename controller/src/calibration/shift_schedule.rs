//! `[tcu.shift_schedule]`: the TCU's shift lines over vehicle speed against accelerator pedal.
//!
//! Row i of `upshift_kmh` is the shift (i+1) -> (i+2), row i of `downshift_kmh` the shift
//! (i+2) -> (i+1); each row is a speed per pedal breakpoint, interpolated linearly. Lines rise
//! with the gear, and every down line stays at least `min_hysteresis_kmh` below its up line so
//! that a speed between them never hunts between two gears.

use hil_common::validate::{
    check_at_least, check_count, check_finite, check_increasing, check_range, out_of_range,
    ValidationError,
};
use serde::Deserialize;

/// `[tcu.shift_schedule]`: up and down lines over speed against pedal.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ShiftScheduleCal {
    /// Pedal breakpoints, 0..1.
    pub pedal: Vec<f64>,
    /// Row i: speed of the shift (i+1) -> (i+2), km/h, per pedal breakpoint.
    pub upshift_kmh: Vec<Vec<f64>>,
    /// Row i: speed of the shift (i+2) -> (i+1), km/h, per pedal breakpoint.
    pub downshift_kmh: Vec<Vec<f64>>,
    /// Least gap between an up line and the down line below it, km/h.
    pub min_hysteresis_kmh: f64,
}

impl ShiftScheduleCal {
    /// Checks the lines for a gearbox of `n` forward gears (n >= 1); `f` names the file.
    pub fn validate(&self, f: &str, n: usize) -> Result<(), ValidationError> {
        let s = self;
        check_finite(f, "tcu.shift_schedule.pedal", &s.pedal)?;
        check_increasing(f, "tcu.shift_schedule.pedal", &s.pedal)?;
        check_at_least(
            f,
            "tcu.shift_schedule.pedal",
            s.pedal.len(),
            1,
            "at least one pedal breakpoint",
        )?;
        for (i, &p) in s.pedal.iter().enumerate() {
            check_range(
                f,
                &format!("tcu.shift_schedule.pedal[{i}]"),
                p,
                0.0,
                1.0,
                "",
            )?;
        }
        check_range(
            f,
            "tcu.shift_schedule.min_hysteresis_kmh",
            s.min_hysteresis_kmh,
            0.0,
            50.0,
            "km/h",
        )?;
        for (key, rows) in [
            ("tcu.shift_schedule.upshift_kmh", &s.upshift_kmh),
            ("tcu.shift_schedule.downshift_kmh", &s.downshift_kmh),
        ] {
            check_count(
                f,
                key,
                rows.len(),
                n - 1,
                format!(
                    "one shift line per pair of adjacent gears; vehicle.gear_ratios has {n} gears"
                ),
            )?;
            for (i, row) in rows.iter().enumerate() {
                let k = format!("{key}[{i}]");
                check_count(
                    f,
                    &k,
                    row.len(),
                    s.pedal.len(),
                    "one speed per breakpoint of tcu.shift_schedule.pedal",
                )?;
                for (j, &v) in row.iter().enumerate() {
                    check_range(f, &format!("{k}[{j}]"), v, 0.0, 300.0, "km/h")?;
                }
            }
        }
        for i in 0..n - 1 {
            for j in 0..s.pedal.len() {
                let up = s.upshift_kmh[i][j];
                let down = s.downshift_kmh[i][j];
                if up - down < s.min_hysteresis_kmh {
                    return Err(out_of_range(
                        f,
                        &format!("tcu.shift_schedule.downshift_kmh[{i}][{j}]"),
                        down,
                        format!(
                            "at most upshift_kmh[{i}][{j}] - min_hysteresis_kmh = {} km/h (shift {}-{} hysteresis)",
                            up - s.min_hysteresis_kmh,
                            i + 1,
                            i + 2
                        ),
                    ));
                }
                for (what, lines) in [
                    ("upshift_kmh", &s.upshift_kmh),
                    ("downshift_kmh", &s.downshift_kmh),
                ] {
                    if i > 0 && lines[i][j] <= lines[i - 1][j] {
                        return Err(ValidationError::NotMonotone {
                            file: f.into(),
                            key: format!("tcu.shift_schedule.{what}[..][{j}] (over gears)"),
                            index: i,
                            value: lines[i][j],
                            prev_index: i - 1,
                            prev: lines[i - 1][j],
                        });
                    }
                }
            }
        }
        Ok(())
    }
}
