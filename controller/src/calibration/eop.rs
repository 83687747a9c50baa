//! `[tcu.eop]`: the electric oil pump, which the TCU runs when the mechanical pump's flow falls
//! short of the demand: on when `Q_mop < k_on Q_req`, off when `Q_mop > k_off Q_req`, and then
//! at the speed that delivers `m (Q_req - Q_mop)`, `n = Q / V_d` within the pump's speed range.
//! The pump's displacement and speed range follow from the plant's hydraulics and come from the
//! derived file that `hil map` writes; the thresholds and the margin are calibration choices.

use hil_common::validate::{check_order, check_positive, check_range, ValidationError};
use serde::Deserialize;

/// `[tcu.eop]`: electric oil pump.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EopCal {
    /// Displacement, cm^3 per revolution.
    /// From `derived.toml` (refused in `controller.toml`).
    #[serde(skip_deserializing)]
    pub displacement_cc_per_rev: f64,
    /// Lowest running speed, rpm.
    /// From `derived.toml` (refused in `controller.toml`).
    #[serde(skip_deserializing)]
    pub min_speed_rpm: f64,
    /// Highest speed, rpm.
    /// From `derived.toml` (refused in `controller.toml`).
    #[serde(skip_deserializing)]
    pub max_speed_rpm: f64,
    /// EOP on when MOP flow < this x demand.
    pub on_flow_ratio: f64,
    /// EOP off when MOP flow > this x demand.
    pub off_flow_ratio: f64,
    /// EOP delivers this x the flow deficit.
    pub flow_margin: f64,
}

impl EopCal {
    /// Checks the pump and the thresholds; `f` names the file in errors.
    pub fn validate(&self, f: &str) -> Result<(), ValidationError> {
        validate_pump(
            self.displacement_cc_per_rev,
            self.min_speed_rpm,
            self.max_speed_rpm,
            f,
        )?;
        check_range(
            f,
            "tcu.eop.on_flow_ratio",
            self.on_flow_ratio,
            1.0,
            10.0,
            "",
        )?;
        check_order(
            f,
            "tcu.eop.on_flow_ratio",
            self.on_flow_ratio,
            "tcu.eop.off_flow_ratio",
            self.off_flow_ratio,
        )?;
        check_range(f, "tcu.eop.flow_margin", self.flow_margin, 1.0, 10.0, "")
    }
}

/// The pump itself: displacement in (0, 100] cm^3/rev, 0 < min speed < max speed.
pub(crate) fn validate_pump(
    displacement_cc_per_rev: f64,
    min_speed_rpm: f64,
    max_speed_rpm: f64,
    f: &str,
) -> Result<(), ValidationError> {
    check_positive(
        f,
        "tcu.eop.displacement_cc_per_rev",
        displacement_cc_per_rev,
        100.0,
        "cm^3/rev",
    )?;
    check_positive(f, "tcu.eop.min_speed_rpm", min_speed_rpm, 10000.0, "rpm")?;
    check_order(
        f,
        "tcu.eop.min_speed_rpm",
        min_speed_rpm,
        "tcu.eop.max_speed_rpm",
        max_speed_rpm,
    )
}
