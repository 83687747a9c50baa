//! `[vehicle]`: what the controller knows of the driveline to turn wheel torque into input
//! torque and output speed into vehicle speed:
//!
//! `T_in = T_wheel / (r_g r_fd)`, `v = w_out R_t / r_fd`
//!
//! with r_g the ratio of the engaged gear (w_in / w_out), r_fd the final drive ratio and R_t
//! the tyre rolling radius (m). The gear ratios follow from the gear train and come from the
//! derived file that `hil map` writes.

use hil_common::validate::{check_positive, check_range, out_of_range, ValidationError};
use serde::Deserialize;

/// `[vehicle]`: the driveline as the controller sees it.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VehicleCal {
    /// Forward gear ratios w_in / w_out, 1st first.
    /// From `derived.toml` (refused in `controller.toml`).
    #[serde(skip_deserializing)]
    pub gear_ratios: Vec<f64>,
    /// Final drive ratio.
    pub final_drive_ratio: f64,
    /// Tyre rolling radius, m.
    pub tyre_radius_m: f64,
    /// Speed below which the vehicle counts as stopped, km/h.
    pub standstill_speed_kmh: f64,
}

/// Most forward gears a calibration may have.
pub const MAX_GEARS: usize = shm_schema::MAX_ELEMENTS + 4;

impl VehicleCal {
    /// Checks every value; `f` names the file in errors.
    pub fn validate(&self, f: &str) -> Result<(), ValidationError> {
        validate_gear_ratios(&self.gear_ratios, f)?;
        check_positive(
            f,
            "vehicle.final_drive_ratio",
            self.final_drive_ratio,
            10.0,
            "",
        )?;
        check_range(
            f,
            "vehicle.tyre_radius_m",
            self.tyre_radius_m,
            0.15,
            0.6,
            "m",
        )?;
        check_positive(
            f,
            "vehicle.standstill_speed_kmh",
            self.standstill_speed_kmh,
            5.0,
            "km/h",
        )?;
        Ok(())
    }
}

/// The gear ratios: between 1 and [`MAX_GEARS`], each in (0, 10], falling from 1st to top.
pub(crate) fn validate_gear_ratios(r: &[f64], f: &str) -> Result<(), ValidationError> {
    if r.is_empty() || r.len() > MAX_GEARS {
        return Err(ValidationError::Count {
            file: f.into(),
            key: "vehicle.gear_ratios".into(),
            found: r.len(),
            expected: r.len().clamp(1, 12),
            why: "between 1 and 12 forward gears".into(),
        });
    }
    for (i, &x) in r.iter().enumerate() {
        check_positive(f, &format!("vehicle.gear_ratios[{i}]"), x, 10.0, "")?;
    }
    for i in 1..r.len() {
        if r[i] >= r[i - 1] {
            return Err(out_of_range(
                f,
                &format!("vehicle.gear_ratios[{i}]"),
                r[i],
                format!("below the ratio of the gear before it ({})", r[i - 1]),
            ));
        }
    }
    Ok(())
}
