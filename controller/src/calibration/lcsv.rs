//! `[tcu.lcsv]`: the TCU's copy of the line-pressure control solenoid valve (a normal-high VFS)
//! and the regulator gain, for the inverse map line-pressure target -> solenoid current:
//!
//! `P_line = g(p_sig)` (regulator, rising), `p_sig = f(I)` (VFS, falling: zero current gives
//! the highest signal, so a lost controller leaves Pmax), hence `I = f^-1(g^-1(P_line))`.
//!
//! Both characteristics follow from the plant's hydraulics and come from the derived file that
//! `hil map` writes; the lag the target leads a rising torque by is a calibration choice.

use hil_common::validate::{check_at_least, check_increasing, check_positive, check_range};
use serde::Deserialize;

use super::{CalibrationError, Lookup1};

/// `[tcu.lcsv]`: the TCU's copy of the normal-high VFS and the regulator gain.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LcsvCal {
    /// Solenoid current breakpoints, mA.
    /// From `derived.toml` (refused in `controller.toml`).
    #[serde(skip_deserializing)]
    pub vfs_current_ma: Vec<f64>,
    /// Signal pressure at each current, kPa (falling: normal-high).
    /// From `derived.toml` (refused in `controller.toml`).
    #[serde(skip_deserializing)]
    pub vfs_signal_kpa: Vec<f64>,
    /// Signal pressure breakpoints of the regulator gain, kPa.
    /// From `derived.toml` (refused in `controller.toml`).
    #[serde(skip_deserializing)]
    pub regulator_signal_kpa: Vec<f64>,
    /// Line pressure at each signal pressure, bar.
    /// From `derived.toml` (refused in `controller.toml`).
    #[serde(skip_deserializing)]
    pub regulator_line_bar: Vec<f64>,
    /// Lag of element pressure behind the line-pressure target (sum of the first-order time
    /// constants of regulator and element apply), s; the target leads a rising torque by it.
    pub pressure_lag_s: f64,
}

impl LcsvCal {
    /// Checks both characteristics and the lag; `f` names the file in errors.
    pub fn validate(&self, f: &str) -> Result<(), CalibrationError> {
        validate_characteristics(
            &self.vfs_current_ma,
            &self.vfs_signal_kpa,
            &self.regulator_signal_kpa,
            &self.regulator_line_bar,
            f,
        )?;
        check_range(
            f,
            "tcu.lcsv.pressure_lag_s",
            self.pressure_lag_s,
            0.0,
            2.0,
            "s",
        )?;
        Ok(())
    }
}

/// The VFS (falling, at least two points, from a current in 0..2000 mA) and the regulator gain
/// (rising, onto line pressures in (0, 100] bar).
pub(crate) fn validate_characteristics(
    vfs_current_ma: &[f64],
    vfs_signal_kpa: &[f64],
    regulator_signal_kpa: &[f64],
    regulator_line_bar: &[f64],
    f: &str,
) -> Result<(), CalibrationError> {
    Lookup1::new(
        f,
        "tcu.lcsv.vfs_current_ma",
        vfs_current_ma,
        "tcu.lcsv.vfs_signal_kpa",
        vfs_signal_kpa,
    )?;
    check_at_least(
        f,
        "tcu.lcsv.vfs_current_ma",
        vfs_current_ma.len(),
        2,
        "at least two points to invert",
    )?;
    check_range(
        f,
        "tcu.lcsv.vfs_current_ma[0]",
        vfs_current_ma[0],
        0.0,
        2000.0,
        "mA",
    )?;
    // Normal-high: signal falls strictly as current rises, or the inverse is not unique.
    let neg: Vec<f64> = vfs_signal_kpa.iter().map(|x| -x).collect();
    check_increasing(f, "tcu.lcsv.vfs_signal_kpa (must fall: normal-high)", &neg)?;
    Lookup1::new(
        f,
        "tcu.lcsv.regulator_signal_kpa",
        regulator_signal_kpa,
        "tcu.lcsv.regulator_line_bar",
        regulator_line_bar,
    )?;
    check_increasing(f, "tcu.lcsv.regulator_line_bar", regulator_line_bar)?;
    for (i, &p) in regulator_line_bar.iter().enumerate() {
        check_positive(
            f,
            &format!("tcu.lcsv.regulator_line_bar[{i}]"),
            p,
            100.0,
            "bar",
        )?;
    }
    Ok(())
}
