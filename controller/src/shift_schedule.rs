//! Shift schedule: up and down lines over vehicle speed v (km/h) against accelerator pedal
//! position a (0..1).
//!
//! In gear g the TCU asks for g+1 when v > V_up,g(a) and for g-1 when v < V_down,g-1(a), where
//! V_up,g is the g -> g+1 line and V_down,g-1 the g -> g-1 line. Each down line lies at least
//! `min_hysteresis_kmh` below the up line of the same gear pair, so a speed between the two
//! keeps the gear (hysteresis). Lines are calibration (`[tcu.shift_schedule]`), interpolated
//! linearly in pedal and clamped at the ends. One gear step per decision.

use crate::calibration::{CalibrationError, Lookup1, ShiftScheduleCal};

/// Precomputed shift lines. Evaluation never allocates.
#[derive(Debug, Clone)]
pub struct ShiftSchedule {
    /// up[i]: speed (km/h) of the shift (i+1) -> (i+2) against pedal.
    up: Vec<Lookup1>,
    /// down[i]: speed (km/h) of the shift (i+2) -> (i+1) against pedal.
    down: Vec<Lookup1>,
    gears: i32,
}

impl ShiftSchedule {
    /// Builds the lines (the calibration was validated at load).
    pub fn new(cal: &ShiftScheduleCal, file: &str) -> Result<Self, CalibrationError> {
        let mk = |key: &str, rows: &[Vec<f64>]| -> Result<Vec<Lookup1>, CalibrationError> {
            rows.iter()
                .enumerate()
                .map(|(i, r)| {
                    Lookup1::new(
                        file,
                        "tcu.shift_schedule.pedal",
                        &cal.pedal,
                        &format!("{key}[{i}]"),
                        r,
                    )
                })
                .collect()
        };
        let up = mk("tcu.shift_schedule.upshift_kmh", &cal.upshift_kmh)?;
        let down = mk("tcu.shift_schedule.downshift_kmh", &cal.downshift_kmh)?;
        let gears = up.len() as i32 + 1;
        Ok(Self { up, down, gears })
    }

    /// Number of forward gears.
    pub fn gears(&self) -> i32 {
        self.gears
    }

    /// Gear the schedule asks for, from `gear` (1..=gears; anything else is treated as 1st),
    /// at vehicle speed `speed_kmh` and pedal `pedal`.
    pub fn desired(&self, gear: i32, speed_kmh: f64, pedal: f64) -> i32 {
        let g = if (1..=self.gears).contains(&gear) {
            gear
        } else {
            1
        };
        let i = (g - 1) as usize;
        if g < self.gears && speed_kmh > self.up[i].eval(pedal) {
            return g + 1;
        }
        if g > 1 && speed_kmh < self.down[i - 1].eval(pedal) {
            return g - 1;
        }
        g
    }

    /// Speed of the g -> g+1 upshift at this pedal, km/h (None in top gear).
    pub fn upshift_kmh(&self, gear: i32, pedal: f64) -> Option<f64> {
        (gear >= 1 && gear < self.gears).then(|| self.up[(gear - 1) as usize].eval(pedal))
    }

    /// Speed of the g -> g-1 downshift at this pedal, km/h (None in 1st).
    pub fn downshift_kmh(&self, gear: i32, pedal: f64) -> Option<f64> {
        (gear > 1 && gear <= self.gears).then(|| self.down[(gear - 2) as usize].eval(pedal))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::ControllerCalibration;

    fn sched() -> ShiftSchedule {
        let c = ControllerCalibration::builtin().unwrap();
        ShiftSchedule::new(&c.tcu.shift_schedule, "test").unwrap()
    }

    #[test]
    fn upshifts_above_the_up_line_and_holds_between_the_lines() {
        let s = sched();
        let up = s.upshift_kmh(1, 0.2).unwrap();
        let down = s.downshift_kmh(2, 0.2).unwrap();
        assert!(down < up);
        assert_eq!(s.desired(1, up + 0.1, 0.2), 2);
        assert_eq!(s.desired(1, up - 0.1, 0.2), 1);
        let mid = 0.5 * (up + down);
        assert_eq!(s.desired(2, mid, 0.2), 2, "hysteresis band keeps the gear");
        assert_eq!(s.desired(2, down - 0.1, 0.2), 1);
    }

    #[test]
    fn more_pedal_moves_the_upshift_to_higher_speed() {
        let s = sched();
        for g in 1..s.gears() {
            assert!(s.upshift_kmh(g, 0.8).unwrap() > s.upshift_kmh(g, 0.1).unwrap());
        }
    }

    #[test]
    fn top_and_bottom_gears_do_not_shift_past_the_ends() {
        let s = sched();
        assert_eq!(s.desired(s.gears(), 300.0, 0.0), s.gears());
        assert_eq!(s.desired(1, 0.0, 1.0), 1);
        assert_eq!(s.desired(0, 0.0, 0.0), 1);
    }
}
