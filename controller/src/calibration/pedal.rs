//! `[pedal]`: the driver's pedals to a wheel-torque demand,
//!
//! `T_wheel = a T_full(v) - b T_brake`
//!
//! with a, b the accelerator and brake pedal positions (0..1), T_full(v) the wheel torque at full
//! accelerator over vehicle speed v (N m, piecewise linear) and T_brake the wheel braking torque
//! at full brake (N m).

use hil_common::validate::{check_positive, ValidationError};
use serde::Deserialize;

use super::{CalibrationError, Lookup1};

/// `[pedal]`: pedal positions to wheel-torque demand.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PedalCal {
    /// Speed breakpoints, km/h.
    pub speed_kmh: Vec<f64>,
    /// Wheel torque demanded at full accelerator, N m, per speed breakpoint.
    pub full_accel_wheel_torque_nm: Vec<f64>,
    /// Wheel braking torque demanded at full brake pedal, N m.
    pub full_brake_wheel_torque_nm: f64,
}

impl PedalCal {
    /// Checks the map and the torques; `f` names the file in errors.
    pub fn validate(&self, f: &str) -> Result<(), CalibrationError> {
        Lookup1::new(
            f,
            "pedal.speed_kmh",
            &self.speed_kmh,
            "pedal.full_accel_wheel_torque_nm",
            &self.full_accel_wheel_torque_nm,
        )?;
        self.validate_torques(f)?;
        Ok(())
    }

    fn validate_torques(&self, f: &str) -> Result<(), ValidationError> {
        for (i, &t) in self.full_accel_wheel_torque_nm.iter().enumerate() {
            check_positive(
                f,
                &format!("pedal.full_accel_wheel_torque_nm[{i}]"),
                t,
                20000.0,
                "N m",
            )?;
        }
        check_positive(
            f,
            "pedal.full_brake_wheel_torque_nm",
            self.full_brake_wheel_torque_nm,
            30000.0,
            "N m",
        )
    }
}
