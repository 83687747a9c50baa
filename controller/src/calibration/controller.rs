//! The whole of `controller.toml`: the driveline, the pedal map and the settings of the HPCU,
//! the mode-change sequence, the EMS and the TCU, each section validating itself, completed by
//! the values of `derived.toml` that follow from the plant's gear train and hydraulics.

use serde::Deserialize;

use super::derived::hint_for_derived_key;
use super::{
    CalibrationError, DerivedCalibration, EmsCal, HpcuCal, ModeChangeCal, PedalCal, TcuCal,
    VehicleCal,
};

/// Built-in controller calibration, so that binaries run from any directory.
pub(crate) const BUILTIN_CONTROLLER: &str = include_str!("../../calibration/controller.toml");

/// The whole of `controller.toml`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControllerCalibration {
    /// Driveline.
    pub vehicle: VehicleCal,
    /// Pedal map.
    pub pedal: PedalCal,
    /// Hybrid control unit.
    pub hpcu: HpcuCal,
    /// Mode-change sequence.
    pub mode_change: ModeChangeCal,
    /// Engine management.
    pub ems: EmsCal,
    /// Transmission control.
    pub tcu: TcuCal,
}

impl ControllerCalibration {
    /// Parses and validates `controller.toml` text, completed by the built-in `derived.toml`;
    /// `origin` names the file in errors.
    pub fn from_toml_str(s: &str, origin: &str) -> Result<Self, CalibrationError> {
        Self::from_toml_str_with(s, origin, &DerivedCalibration::builtin()?)
    }

    /// Parses `controller.toml` text, puts in the values of `derived` and validates the whole;
    /// `origin` names the file in errors.
    pub fn from_toml_str_with(
        s: &str,
        origin: &str,
        derived: &DerivedCalibration,
    ) -> Result<Self, CalibrationError> {
        let mut cal: Self = toml::from_str(s).map_err(|e| {
            let message = e.to_string();
            CalibrationError::Parse {
                file: origin.into(),
                message: hint_for_derived_key(&message).unwrap_or(message),
            }
        })?;
        derived.apply_to(&mut cal);
        cal.validate(origin)?;
        Ok(cal)
    }

    /// The calibration embedded in the binary (`controller.toml` and `derived.toml`).
    pub fn builtin() -> Result<Self, CalibrationError> {
        Self::from_toml_str(
            BUILTIN_CONTROLLER,
            "controller/calibration/controller.toml (built in)",
        )
    }

    /// Number of forward gears.
    pub fn gear_count(&self) -> usize {
        self.vehicle.gear_ratios.len()
    }

    /// Checks every section; `f` names the file in errors. The gear count the shift schedule
    /// must match is the vehicle's, so the vehicle goes first.
    pub fn validate(&self, f: &str) -> Result<(), CalibrationError> {
        self.vehicle.validate(f)?;
        self.pedal.validate(f)?;
        self.hpcu.validate(f)?;
        self.mode_change.validate(f)?;
        self.ems.validate(f, &self.hpcu)?;
        self.tcu.validate(f, self.gear_count())?;
        Ok(())
    }
}
