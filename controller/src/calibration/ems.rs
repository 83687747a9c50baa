//! `[ems]`: engine management: fuel on above the firing speed during a start, fuel cut above the
//! highest speed. Both bound the HPCU's coupling speeds, so the section is checked against them.

use hil_common::validate::{check_order, check_positive, ValidationError};
use serde::Deserialize;

use super::HpcuCal;

/// `[ems]`: engine management.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EmsCal {
    /// Fuel on above this speed during a start, rpm.
    pub engine_firing_speed_rpm: f64,
    /// Highest engine speed, rpm (fuel cut above).
    pub engine_max_speed_rpm: f64,
}

impl EmsCal {
    /// Checks the speeds, and that firing < HPCU engine-off speed and HPCU engine-on speed <
    /// the highest speed; `f` names the file in errors.
    pub fn validate(&self, f: &str, h: &HpcuCal) -> Result<(), ValidationError> {
        check_positive(
            f,
            "ems.engine_firing_speed_rpm",
            self.engine_firing_speed_rpm,
            3000.0,
            "rpm",
        )?;
        check_order(
            f,
            "ems.engine_firing_speed_rpm",
            self.engine_firing_speed_rpm,
            "hpcu.engine_off_input_speed_rpm",
            h.engine_off_input_speed_rpm,
        )?;
        check_order(
            f,
            "hpcu.engine_on_min_input_speed_rpm",
            h.engine_on_min_input_speed_rpm,
            "ems.engine_max_speed_rpm",
            self.engine_max_speed_rpm,
        )?;
        check_positive(
            f,
            "ems.engine_max_speed_rpm",
            self.engine_max_speed_rpm,
            12000.0,
            "rpm",
        )
    }
}
