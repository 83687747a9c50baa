//! `[tcu.existing_law]`: which member of which family the existing (torque-proportional) law is.
//!
//! The paper says of its baseline only that the line pressure is proportional to the input
//! torque whatever the gear (section 5.4). Its figures depend on how steep and how high that
//! line sits, so the law is a named calibration choice, one of three families, each the same in
//! every gear and mode and clamped to [Pinit, Pmax] (T the transmission input torque, N m; P in
//! bar):
//!
//! - `pinit_slope`: `P = Pinit + k |T|`. `k` (bar/N m) defaults to the smallest slope that is
//!   sufficient in every forward gear and mode, `line_pressure.toml [existing]` (derived by
//!   `hil map`); a larger `k` assumes a calibrator who sized the line for more than the lean
//!   minimum (for reverse, or for wear).
//! - `first_gear_offset`: `P = P_1,EV(|T|) + dP`, the optimal map's 1st-gear requirement (the
//!   highest forward requirement at every torque in this gear train) raised by a fixed offset
//!   `dP` (bar): a calibrator who knew the worst gear's requirement and kept a pressure reserve.
//! - `worst_gear_safety_factor`: `P = max_j,mode P_j,mode(S |T|)`, every forward gear's
//!   requirement for `S` times the input torque, the worst of them: a production-style torque
//!   capacity safety factor `S` on the worst gear (clutch packs are commonly sized for 1.2-1.5
//!   times the torque they carry).
//!
//! The default is `pinit_slope` with the derived `k`: the law every recorded golden ran.

use hil_common::validate::check_range;
use serde::{Deserialize, Serialize};

use super::CalibrationError;
use crate::line_pressure::LinePressureCalibration;
use hil_common::units::PA_PER_BAR;

/// Range of `pinit_slope.slope_bar_per_nm`, bar/(N m): up to Pmax at 10 N m.
pub const SLOPE_RANGE_BAR_PER_NM: (f64, f64) = (1.0e-4, 1.6);
/// Range of `first_gear_offset.offset_bar`, bar.
pub const OFFSET_RANGE_BAR: (f64, f64) = (0.0, 12.0);
/// Range of `worst_gear_safety_factor.factor`.
pub const FACTOR_RANGE: (f64, f64) = (1.0, 4.0);

/// The existing law's family and its parameter.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(tag = "family", rename_all = "snake_case", deny_unknown_fields)]
pub enum ExistingLawCal {
    /// `P = Pinit + k |T|`.
    PinitSlope {
        /// k, bar/(N m); None: the smallest sufficient slope of `line_pressure.toml`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        slope_bar_per_nm: Option<f64>,
    },
    /// `P = P_1,EV(|T|) + dP`.
    FirstGearOffset {
        /// dP, bar.
        offset_bar: f64,
    },
    /// `P = max_j,mode P_j,mode(S |T|)`.
    WorstGearSafetyFactor {
        /// S, dimensionless.
        factor: f64,
    },
}

impl Default for ExistingLawCal {
    fn default() -> Self {
        Self::PinitSlope {
            slope_bar_per_nm: None,
        }
    }
}

impl ExistingLawCal {
    /// The family's name as in the file.
    pub fn family(&self) -> &'static str {
        match self {
            Self::PinitSlope { .. } => "pinit_slope",
            Self::FirstGearOffset { .. } => "first_gear_offset",
            Self::WorstGearSafetyFactor { .. } => "worst_gear_safety_factor",
        }
    }

    /// The law's pressure at input torque `input_torque_nm` (sign ignored) with the maps and
    /// regulator limits of `lp`, Pa, within [Pinit, Pmax]; a non-finite torque gives Pmax. The
    /// default member answers exactly `lp.existing_pa`. No allocation.
    #[inline]
    pub fn pressure_pa(&self, lp: &LinePressureCalibration, input_torque_nm: f64) -> f64 {
        if !input_torque_nm.is_finite() {
            return lp.p_max_pa();
        }
        let t = input_torque_nm.abs();
        let p = match *self {
            Self::PinitSlope {
                slope_bar_per_nm: None,
            } => return lp.existing_pa(t),
            Self::PinitSlope {
                slope_bar_per_nm: Some(k),
            } => (lp.p_init_bar + k * t) * PA_PER_BAR,
            Self::FirstGearOffset { offset_bar } => {
                lp.optimal_pa(1, false, t) + offset_bar * PA_PER_BAR
            }
            Self::WorstGearSafetyFactor { factor } => {
                let mut worst = lp.p_init_pa();
                for gear in 1..=lp.forward_gear_count() as i32 {
                    for hev in [false, true] {
                        worst = worst.max(lp.optimal_pa(gear, hev, factor * t));
                    }
                }
                worst
            }
        };
        p.clamp(lp.p_init_pa(), lp.p_max_pa())
    }

    /// The same family with its parameter set to `value` (for `pinit_slope` the slope,
    /// bar/(N m); `first_gear_offset` the offset, bar; `worst_gear_safety_factor` the factor).
    pub fn with_parameter(&self, value: f64) -> Self {
        match self {
            Self::PinitSlope { .. } => Self::PinitSlope {
                slope_bar_per_nm: Some(value),
            },
            Self::FirstGearOffset { .. } => Self::FirstGearOffset { offset_bar: value },
            Self::WorstGearSafetyFactor { .. } => Self::WorstGearSafetyFactor { factor: value },
        }
    }

    /// The member's parameter, with the derived slope of `lp` for the default member.
    pub fn parameter(&self, lp: &LinePressureCalibration) -> f64 {
        match *self {
            Self::PinitSlope { slope_bar_per_nm } => {
                slope_bar_per_nm.unwrap_or(lp.existing.slope_bar_per_nm)
            }
            Self::FirstGearOffset { offset_bar } => offset_bar,
            Self::WorstGearSafetyFactor { factor } => factor,
        }
    }

    /// Checks the parameter; `f` names the file.
    pub fn validate(&self, f: &str) -> Result<(), CalibrationError> {
        match *self {
            Self::PinitSlope {
                slope_bar_per_nm: Some(k),
            } => check_range(
                f,
                "tcu.existing_law.slope_bar_per_nm",
                k,
                SLOPE_RANGE_BAR_PER_NM.0,
                SLOPE_RANGE_BAR_PER_NM.1,
                "bar/(N m)",
            )?,
            Self::PinitSlope {
                slope_bar_per_nm: None,
            } => {}
            Self::FirstGearOffset { offset_bar } => check_range(
                f,
                "tcu.existing_law.offset_bar",
                offset_bar,
                OFFSET_RANGE_BAR.0,
                OFFSET_RANGE_BAR.1,
                "bar",
            )?,
            Self::WorstGearSafetyFactor { factor } => check_range(
                f,
                "tcu.existing_law.factor",
                factor,
                FACTOR_RANGE.0,
                FACTOR_RANGE.1,
                "",
            )?,
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::ControllerCalibration;

    fn lp() -> LinePressureCalibration {
        LinePressureCalibration::builtin()
    }

    #[test]
    fn the_default_member_is_the_derived_law_bit_for_bit() {
        let lp = lp();
        let law = ExistingLawCal::default();
        for t in [0.0, 12.5, 80.0, -150.0, 300.0, 1e6, f64::NAN] {
            assert_eq!(
                law.pressure_pa(&lp, t).to_bits(),
                lp.existing_pa(t).to_bits()
            );
        }
        let explicit = law.with_parameter(lp.existing.slope_bar_per_nm);
        for t in [0.0, 50.0, 200.0, 425.0] {
            assert_eq!(explicit.pressure_pa(&lp, t), lp.existing_pa(t));
        }
        assert_eq!(
            ControllerCalibration::builtin().unwrap().tcu.existing_law,
            ExistingLawCal::default()
        );
    }

    #[test]
    fn every_family_covers_every_forward_gear_and_grows_with_its_parameter() {
        let lp = lp();
        let members = [
            ExistingLawCal::default(),
            ExistingLawCal::FirstGearOffset { offset_bar: 0.0 },
            ExistingLawCal::WorstGearSafetyFactor { factor: 1.0 },
        ];
        for law in members {
            for k in 0..=42 {
                let t = 10.0 * k as f64;
                let p = law.pressure_pa(&lp, t);
                for gear in 1..=6 {
                    for hev in [false, true] {
                        assert!(
                            p >= lp.optimal_pa(gear, hev, t) - 1.0,
                            "{} below gear {gear} hev {hev} at {t} N m",
                            law.family()
                        );
                    }
                }
                let q = law
                    .with_parameter(law.parameter(&lp) * 1.5 + 0.1)
                    .pressure_pa(&lp, t);
                assert!(
                    q >= p,
                    "{} falls with its parameter at {t} N m",
                    law.family()
                );
            }
        }
        let off = ExistingLawCal::FirstGearOffset { offset_bar: 0.35 };
        assert!(
            (off.pressure_pa(&lp, 200.0) - lp.optimal_pa(1, false, 200.0) - 0.35e5).abs() < 1e-6
        );
        let sf = ExistingLawCal::WorstGearSafetyFactor { factor: 1.3 };
        assert_eq!(sf.pressure_pa(&lp, 100.0), lp.optimal_pa(1, false, 130.0));
    }

    #[test]
    fn a_member_from_the_file_and_a_bad_parameter_are_named() {
        let text = super::super::BUILTIN_CONTROLLER.replacen(
            "family = \"pinit_slope\"",
            "family = \"first_gear_offset\"\noffset_bar = 0.35",
            1,
        );
        let c = ControllerCalibration::from_toml_str(&text, "c/controller.toml").unwrap();
        assert_eq!(
            c.tcu.existing_law,
            ExistingLawCal::FirstGearOffset { offset_bar: 0.35 }
        );
        let bad = text.replacen("offset_bar = 0.35", "offset_bar = -1.0", 1);
        let e = ControllerCalibration::from_toml_str(&bad, "c/controller.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c/controller.toml") && e.contains("tcu.existing_law.offset_bar"),
            "{e}"
        );
        let unknown = super::super::BUILTIN_CONTROLLER.replacen(
            "family = \"pinit_slope\"",
            "family = \"steepest\"",
            1,
        );
        let e = ControllerCalibration::from_toml_str(&unknown, "c/controller.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c/controller.toml") && e.contains("steepest"),
            "{e}"
        );
    }
}
