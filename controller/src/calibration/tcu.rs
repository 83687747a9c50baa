//! `[tcu]`: transmission control: shift execution (Pmax held from the start of every shift,
//! on-coming element ramp), the line-pressure reserve over the estimated input torque, and the
//! sub-tables for the shift lines, the solenoid and the electric oil pump.

use hil_common::validate::{check_positive, check_range};
use serde::Deserialize;

use super::{CalibrationError, EopCal, ExistingLawCal, LcsvCal, ShiftScheduleCal};

/// `[tcu]`: transmission control.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TcuCal {
    /// Pmax hold from the start of every shift, s.
    pub pmax_hold_s: f64,
    /// Least time between two shift starts, s.
    pub min_shift_interval_s: f64,
    /// Factor on the estimated input torque the line pressure is set for.
    pub torque_reserve_factor: f64,
    /// On-coming element pressure ramp during a shift, bar/s.
    pub oncoming_ramp_bar_per_s: f64,
    /// Shift lines.
    pub shift_schedule: ShiftScheduleCal,
    /// Solenoid characteristic.
    pub lcsv: LcsvCal,
    /// Electric oil pump.
    pub eop: EopCal,
    /// The existing law's family and parameter (absent: `pinit_slope` with the derived slope).
    #[serde(default)]
    pub existing_law: ExistingLawCal,
}

impl TcuCal {
    /// Checks the settings and every sub-table for `gears` forward gears; `f` names the file.
    pub fn validate(&self, f: &str, gears: usize) -> Result<(), CalibrationError> {
        check_positive(f, "tcu.pmax_hold_s", self.pmax_hold_s, 10.0, "s")?;
        check_range(
            f,
            "tcu.min_shift_interval_s",
            self.min_shift_interval_s,
            0.0,
            60.0,
            "s",
        )?;
        check_range(
            f,
            "tcu.torque_reserve_factor",
            self.torque_reserve_factor,
            1.0,
            2.0,
            "",
        )?;
        check_positive(
            f,
            "tcu.oncoming_ramp_bar_per_s",
            self.oncoming_ramp_bar_per_s,
            10000.0,
            "bar/s",
        )?;
        self.shift_schedule.validate(f, gears)?;
        self.lcsv.validate(f)?;
        self.eop.validate(f)?;
        self.existing_law.validate(f)?;
        Ok(())
    }
}
