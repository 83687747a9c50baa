//! The engine's optimal operating line (paper section 4.2.2): at each engine speed w_e the
//! brake torque of least brake-specific fuel consumption,
//!
//! `T_OOL(w_e) = argmin_T bsfc(w_e, T)` for T within the full-load curve,
//!
//! derived offline by `hil ool` from the BSFC map and written to `engine_ool.toml`. The HPCU
//! runs the engine on it in HEV.

use hil_common::validate::{check_positive, check_range};
use serde::Deserialize;

use super::{CalibrationError, Lookup1};

/// Built-in engine optimal operating line.
pub(crate) const BUILTIN_OOL: &str = include_str!("../../calibration/engine_ool.toml");

/// The engine's optimal operating line: at each engine speed, the brake torque of least BSFC,
/// T_OOL(w_e) = argmin_T bsfc(w_e, T) for T within the full-load curve. Written by `hil ool`.
#[derive(Debug, Clone, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OolCalibration {
    /// Where the line came from (the BSFC file and the scale), for review.
    pub source: String,
    /// Torque scale applied to the source map's torque axis.
    pub torque_scale: f64,
    /// Engine speed breakpoints, rpm.
    pub speed_rpm: Vec<f64>,
    /// Optimal brake torque at each speed, N m.
    pub torque_nm: Vec<f64>,
    /// BSFC on the line at each speed, g/kWh.
    pub bsfc_g_per_kwh: Vec<f64>,
}

impl OolCalibration {
    /// Parses and validates `engine_ool.toml` text.
    pub fn from_toml_str(s: &str, origin: &str) -> Result<Self, CalibrationError> {
        let c: Self = toml::from_str(s).map_err(|e| CalibrationError::Parse {
            file: origin.into(),
            message: e.to_string(),
        })?;
        c.validate(origin)?;
        Ok(c)
    }

    /// The line embedded in the binary.
    pub fn builtin() -> Result<Self, CalibrationError> {
        Self::from_toml_str(
            BUILTIN_OOL,
            "controller/calibration/engine_ool.toml (built in)",
        )
    }

    /// Checks both tables over the speed axis and their values; `f` names the file in errors.
    pub fn validate(&self, f: &str) -> Result<(), CalibrationError> {
        Lookup1::new(
            f,
            "speed_rpm",
            &self.speed_rpm,
            "torque_nm",
            &self.torque_nm,
        )?;
        Lookup1::new(
            f,
            "speed_rpm",
            &self.speed_rpm,
            "bsfc_g_per_kwh",
            &self.bsfc_g_per_kwh,
        )?;
        check_positive(f, "torque_scale", self.torque_scale, 10.0, "")?;
        for (i, &t) in self.torque_nm.iter().enumerate() {
            check_positive(f, &format!("torque_nm[{i}]"), t, 2000.0, "N m")?;
        }
        for (i, &b) in self.bsfc_g_per_kwh.iter().enumerate() {
            check_range(
                f,
                &format!("bsfc_g_per_kwh[{i}]"),
                b,
                150.0,
                2000.0,
                "g/kWh",
            )?;
        }
        Ok(())
    }
}
