//! `derived.toml`: the calibration values that follow from the plant's gear train and hydraulics,
//! written by `hil map` and never edited by hand:
//!
//! - `[vehicle] gear_ratios`: r_j = w_in / w_out of each forward gear, from the lever analysis of
//!   the tooth counts (rounded to the published precision, [`RATIO_RESOLUTION`]);
//! - `[mode_change]`: the mode clutch's kiss point Pkiss = Fs / A (bar) and its capacity
//!   coefficient C_mode = mu R_eff A n (N m/bar), from the gear train's `[mode_clutch]` table;
//! - `[tcu.lcsv]`: the normal-high VFS characteristic (current to signal pressure) and the
//!   regulator gain (signal pressure onto Pinit..Pmax), from the hydraulics' `[lcsv]` and
//!   `[regulator]` tables;
//! - `[tcu.eop]`: the electric oil pump's displacement and speed range, from `[eop]`.
//!
//! The sections and keys are those of `controller.toml`, which no longer holds these keys (a
//! derived key there is refused as unknown); [`DerivedCalibration::apply_to`] puts them into
//! the [`ControllerCalibration`] the control units read.

use serde::Deserialize;

use super::{lcsv, mode_change, vehicle, CalibrationError, ControllerCalibration};

/// File name of the derived calibration inside a calibration directory.
pub const DERIVED_FILE: &str = "derived.toml";

/// Built-in derived calibration.
pub(crate) const BUILTIN_DERIVED: &str = include_str!("../../calibration/derived.toml");

/// Origin named in errors for the built-in derived calibration.
pub const BUILTIN_DERIVED_ORIGIN: &str = "controller/calibration/derived.toml (built in)";

/// Gear ratios are written rounded to this step: the precision the ratios are published with.
pub const RATIO_RESOLUTION: f64 = 1.0e-3;
/// The mode clutch's kiss point is written rounded to this step, bar.
pub const KISS_RESOLUTION_BAR: f64 = 1.0e-3;
/// The mode clutch's capacity coefficient is written rounded to this step, N m/bar.
pub const CAPACITY_RESOLUTION_NM_PER_BAR: f64 = 1.0e-2;

/// Keys of `derived.toml` (dotted, as in `controller.toml`), for the hint on a derived key found
/// in `controller.toml`.
pub(crate) const DERIVED_KEYS: [&str; 10] = [
    "vehicle.gear_ratios",
    "mode_change.mode_clutch_kiss_bar",
    "mode_change.mode_clutch_capacity_nm_per_bar",
    "tcu.lcsv.vfs_current_ma",
    "tcu.lcsv.vfs_signal_kpa",
    "tcu.lcsv.regulator_signal_kpa",
    "tcu.lcsv.regulator_line_bar",
    "tcu.eop.displacement_cc_per_rev",
    "tcu.eop.min_speed_rpm",
    "tcu.eop.max_speed_rpm",
];

/// `x` rounded to a multiple of `step` (`step` = 10^-k), as the nearest f64 to the decimal: the
/// value a TOML literal with k decimals reads as.
pub fn round_to(x: f64, step: f64) -> f64 {
    let per_unit = (1.0 / step).round();
    (x * per_unit).round() / per_unit
}

/// `[vehicle]` of `derived.toml`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DerivedVehicle {
    /// Forward gear ratios w_in / w_out, 1st first.
    pub gear_ratios: Vec<f64>,
}

/// `[mode_change]` of `derived.toml`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DerivedModeChange {
    /// Mode clutch kiss point Fs / A, bar.
    pub mode_clutch_kiss_bar: f64,
    /// Mode clutch capacity coefficient C_mode, N m per bar above the kiss point.
    pub mode_clutch_capacity_nm_per_bar: f64,
}

/// `[tcu.lcsv]` of `derived.toml`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DerivedLcsv {
    /// Solenoid current breakpoints, mA.
    pub vfs_current_ma: Vec<f64>,
    /// Signal pressure at each current, kPa (falling: normal-high).
    pub vfs_signal_kpa: Vec<f64>,
    /// Signal pressure breakpoints of the regulator gain, kPa.
    pub regulator_signal_kpa: Vec<f64>,
    /// Line pressure at each signal pressure, bar.
    pub regulator_line_bar: Vec<f64>,
}

/// `[tcu.eop]` of `derived.toml`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DerivedEop {
    /// Displacement, cm^3 per revolution.
    pub displacement_cc_per_rev: f64,
    /// Lowest running speed, rpm.
    pub min_speed_rpm: f64,
    /// Highest speed, rpm.
    pub max_speed_rpm: f64,
}

/// `[tcu]` of `derived.toml`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DerivedTcu {
    /// Solenoid and regulator characteristics.
    pub lcsv: DerivedLcsv,
    /// Electric oil pump.
    pub eop: DerivedEop,
}

/// The whole of `derived.toml`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DerivedCalibration {
    /// Gear ratios.
    pub vehicle: DerivedVehicle,
    /// Mode clutch.
    pub mode_change: DerivedModeChange,
    /// Solenoid, regulator, electric oil pump.
    pub tcu: DerivedTcu,
}

impl DerivedCalibration {
    /// Parses and validates `derived.toml` text; `origin` names the file in errors.
    pub fn from_toml_str(s: &str, origin: &str) -> Result<Self, CalibrationError> {
        let d: Self = toml::from_str(s).map_err(|e| CalibrationError::Parse {
            file: origin.into(),
            message: e.to_string(),
        })?;
        d.validate(origin)?;
        Ok(d)
    }

    /// The derived calibration embedded in the binary.
    pub fn builtin() -> Result<Self, CalibrationError> {
        Self::from_toml_str(BUILTIN_DERIVED, BUILTIN_DERIVED_ORIGIN)
    }

    /// Checks every value with the same rules as the sections they go into; `f` names the file.
    pub fn validate(&self, f: &str) -> Result<(), CalibrationError> {
        vehicle::validate_gear_ratios(&self.vehicle.gear_ratios, f)?;
        let m = &self.mode_change;
        mode_change::validate_mode_clutch(
            m.mode_clutch_kiss_bar,
            m.mode_clutch_capacity_nm_per_bar,
            f,
        )?;
        let l = &self.tcu.lcsv;
        lcsv::validate_characteristics(
            &l.vfs_current_ma,
            &l.vfs_signal_kpa,
            &l.regulator_signal_kpa,
            &l.regulator_line_bar,
            f,
        )?;
        let e = &self.tcu.eop;
        super::eop::validate_pump(
            e.displacement_cc_per_rev,
            e.min_speed_rpm,
            e.max_speed_rpm,
            f,
        )?;
        Ok(())
    }

    /// Puts the derived values into `c`, replacing what it holds for them.
    pub fn apply_to(&self, c: &mut ControllerCalibration) {
        c.vehicle.gear_ratios.clone_from(&self.vehicle.gear_ratios);
        c.mode_change.mode_clutch_kiss_bar = self.mode_change.mode_clutch_kiss_bar;
        c.mode_change.mode_clutch_capacity_nm_per_bar =
            self.mode_change.mode_clutch_capacity_nm_per_bar;
        let (l, d) = (&mut c.tcu.lcsv, &self.tcu.lcsv);
        l.vfs_current_ma.clone_from(&d.vfs_current_ma);
        l.vfs_signal_kpa.clone_from(&d.vfs_signal_kpa);
        l.regulator_signal_kpa.clone_from(&d.regulator_signal_kpa);
        l.regulator_line_bar.clone_from(&d.regulator_line_bar);
        let (e, d) = (&mut c.tcu.eop, &self.tcu.eop);
        e.displacement_cc_per_rev = d.displacement_cc_per_rev;
        e.min_speed_rpm = d.min_speed_rpm;
        e.max_speed_rpm = d.max_speed_rpm;
    }

    /// The derived values `c` holds.
    pub fn of(c: &ControllerCalibration) -> Self {
        let (l, e) = (&c.tcu.lcsv, &c.tcu.eop);
        Self {
            vehicle: DerivedVehicle {
                gear_ratios: c.vehicle.gear_ratios.clone(),
            },
            mode_change: DerivedModeChange {
                mode_clutch_kiss_bar: c.mode_change.mode_clutch_kiss_bar,
                mode_clutch_capacity_nm_per_bar: c.mode_change.mode_clutch_capacity_nm_per_bar,
            },
            tcu: DerivedTcu {
                lcsv: DerivedLcsv {
                    vfs_current_ma: l.vfs_current_ma.clone(),
                    vfs_signal_kpa: l.vfs_signal_kpa.clone(),
                    regulator_signal_kpa: l.regulator_signal_kpa.clone(),
                    regulator_line_bar: l.regulator_line_bar.clone(),
                },
                eop: DerivedEop {
                    displacement_cc_per_rev: e.displacement_cc_per_rev,
                    min_speed_rpm: e.min_speed_rpm,
                    max_speed_rpm: e.max_speed_rpm,
                },
            },
        }
    }
}

/// A parser message naming a derived key (refused as unknown in `controller.toml`), with a hint
/// where the key lives now.
pub(crate) fn hint_for_derived_key(message: &str) -> Option<String> {
    let key = DERIVED_KEYS.iter().find_map(|k| {
        let leaf = k.rsplit('.').next().unwrap_or(k);
        message
            .contains(&format!("unknown field `{leaf}`"))
            .then_some(*k)
    })?;
    Some(format!(
        "{message}\n`{key}` follows from the plant's gear train or hydraulics: it lives in \
         {DERIVED_FILE}, which `hil map` writes"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_gives_the_f64_of_the_decimal_literal() {
        assert_eq!(round_to(4.212048192771084, RATIO_RESOLUTION), 4.212);
        assert_eq!(round_to(1.7998892120204923, RATIO_RESOLUTION), 1.8);
        assert_eq!(round_to(1.0000000000000058, RATIO_RESOLUTION), 1.0);
        assert_eq!(round_to(1.1386138613861385, KISS_RESOLUTION_BAR), 1.139);
        assert_eq!(round_to(43.8123, CAPACITY_RESOLUTION_NM_PER_BAR), 43.81);
    }

    #[test]
    fn builtin_derived_calibration_loads_and_round_trips_through_a_controller_calibration() {
        let d = DerivedCalibration::builtin().unwrap();
        assert_eq!(d.vehicle.gear_ratios.len(), 6);
        let mut c = ControllerCalibration::builtin().unwrap();
        assert_eq!(DerivedCalibration::of(&c), d);
        c.vehicle.gear_ratios[0] = 9.0;
        d.apply_to(&mut c);
        assert_eq!(DerivedCalibration::of(&c), d);
    }

    #[test]
    fn a_rising_vfs_characteristic_is_refused_naming_the_derived_file() {
        let e = DerivedCalibration::from_toml_str(
            &BUILTIN_DERIVED.replacen(
                "vfs_signal_kpa = [500.0, 10.0]",
                "vfs_signal_kpa = [10.0, 500.0]",
                1,
            ),
            "cal/derived.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("cal/derived.toml")
                && e.contains("vfs_signal_kpa")
                && e.contains("normal-high"),
            "{e}"
        );
    }

    #[test]
    fn a_derived_key_in_controller_toml_is_refused_pointing_at_the_derived_file() {
        let text = super::super::BUILTIN_CONTROLLER.replacen(
            "[vehicle]\n",
            "[vehicle]\ngear_ratios = [3.0, 2.0]\n",
            1,
        );
        let e = ControllerCalibration::from_toml_str(&text, "cal/controller.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cal/controller.toml")
                && e.contains("gear_ratios")
                && e.contains(DERIVED_FILE)
                && e.contains("hil map"),
            "{e}"
        );
    }
}
