//! Calibration of the control units: the files a TCU/HPCU ships with, never a plant model.
//!
//! Three files make one [`Calibration`]:
//! - `line_pressure.toml`: the optimal line-pressure map per gear and mode, P_j(T_in), and the
//!   existing law, both derived offline by `hil map` from the lever analysis (paper section 3);
//! - `controller.toml`: shift schedule, mode-selection thresholds (PWRset_HEV, Vset_HEV, paper
//!   section 4.2.4), power-split and mode-change settings, the TCU's copy of the normal-high VFS
//!   characteristic, EOP settings;
//! - `engine_ool.toml`: the engine's optimal operating line T_OOL(w_e), the torque of least
//!   brake-specific fuel consumption at each speed, derived offline by `hil ool` from the BSFC map
//!   (paper section 4.2.2).
//!
//! Every table is validated once at load: breakpoints strictly increasing, counts consistent
//! with the gear count, values inside physical ranges. Errors name the file, the key, the value
//! and what is allowed.

use std::path::Path;

use hil_common::table::{Table1, TableError};
use serde::Deserialize;

use crate::line_pressure::LinePressureCalibration;

/// Built-in controller calibration, so that binaries run from any directory.
const BUILTIN_CONTROLLER: &str = include_str!("../calibration/controller.toml");
/// Built-in engine optimal operating line.
const BUILTIN_OOL: &str = include_str!("../calibration/engine_ool.toml");

/// Relative tolerance between the controller's gear ratios and the line-pressure map's (the map
/// carries the lever-analysis ratios; the controller the published, rounded ones).
const RATIO_TOLERANCE: f64 = 2.0e-3;

/// File name of the controller calibration inside a calibration directory.
pub const CONTROLLER_FILE: &str = "controller.toml";
/// File name of the line-pressure calibration inside a calibration directory.
pub const LINE_PRESSURE_FILE: &str = "line_pressure.toml";
/// File name of the engine optimal operating line inside a calibration directory.
pub const OOL_FILE: &str = "engine_ool.toml";

/// Why a calibration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file cannot be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// File path.
        file: String,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The TOML does not parse or does not fit the schema (unknown key, missing key, wrong type).
    #[error("{file}: {message}")]
    Parse {
        /// File path or origin.
        file: String,
        /// Parser message (names the key and the line).
        message: String,
    },
    /// A value lies outside its allowed range.
    #[error("{file}: key `{key}` = {value}: allowed {allowed}")]
    OutOfRange {
        /// File path or origin.
        file: String,
        /// Dotted key path, with an index where the key is an array.
        key: String,
        /// The offending value.
        value: f64,
        /// The allowed range, in words.
        allowed: String,
    },
    /// Breakpoints that must rise strictly do not.
    #[error(
        "{file}: key `{key}`: breakpoints must be strictly increasing, but [{index}] = {value} \
         does not exceed [{prev_index}] = {prev}"
    )]
    NotMonotone {
        /// File path or origin.
        file: String,
        /// Dotted key path.
        key: String,
        /// Index of the offending element.
        index: usize,
        /// Its value.
        value: f64,
        /// Index of the element before it.
        prev_index: usize,
        /// That element's value.
        prev: f64,
    },
    /// A table's length disagrees with the gear count or with its axis.
    #[error("{file}: key `{key}` has {found} entries; allowed: exactly {expected} ({why})")]
    Count {
        /// File path or origin.
        file: String,
        /// Dotted key path.
        key: String,
        /// Entries found.
        found: usize,
        /// Entries required.
        expected: usize,
        /// What fixes the count.
        why: String,
    },
    /// Two keys that must be ordered are not.
    #[error("{file}: keys `{key_low}` = {low} and `{key_high}` = {high}: allowed only finite values with {key_low} < {key_high}")]
    Order {
        /// File path or origin.
        file: String,
        /// Key that must be the lower one.
        key_low: String,
        /// Its value.
        low: f64,
        /// Key that must be the higher one.
        key_high: String,
        /// Its value.
        high: f64,
    },
    /// The line-pressure calibration is unusable.
    #[error(transparent)]
    LinePressure(#[from] crate::line_pressure::LinePressureError),
    /// The files disagree with each other.
    #[error("{file}: {message}")]
    Inconsistent {
        /// File whose key disagrees.
        file: String,
        /// What disagrees, with both values.
        message: String,
    },
}

/// One-dimensional piecewise-linear table, clamped at both ends. Evaluation never allocates.
/// A [`hil_common::table::Table1`] whose errors name the calibration file and keys.
#[derive(Debug, Clone, PartialEq)]
pub struct Lookup1(Table1);

impl Lookup1 {
    /// Builds a table after checking that `x` rises strictly and both have the same, non-zero,
    /// length and are finite.
    pub fn new(
        file: &str,
        key_x: &str,
        x: &[f64],
        key_y: &str,
        y: &[f64],
    ) -> Result<Self, CalibrationError> {
        Table1::with_min_len(1, key_x, x.to_vec(), key_y, y.to_vec())
            .map(Self)
            .map_err(|e| match e {
                TableError::TooShort { axis, len, min } => CalibrationError::Count {
                    file: file.into(),
                    key: axis,
                    found: len,
                    expected: min,
                    why: "a table needs at least one breakpoint".into(),
                },
                TableError::Shape {
                    what,
                    found,
                    expected,
                } => CalibrationError::Count {
                    file: file.into(),
                    key: what,
                    found,
                    expected,
                    why: format!("one value per breakpoint of `{key_x}`"),
                },
                TableError::NonFinite { what, index, value } => CalibrationError::OutOfRange {
                    file: file.into(),
                    key: format!("{what}[{index}]"),
                    value,
                    allowed: "a finite number".into(),
                },
                TableError::NotMonotone {
                    axis,
                    index,
                    value,
                    previous,
                } => CalibrationError::NotMonotone {
                    file: file.into(),
                    key: axis,
                    index,
                    value,
                    prev_index: index - 1,
                    prev: previous,
                },
            })
    }

    /// Linear interpolation, clamped to the end values outside the breakpoints: the slope form
    /// on the segment to the left of a breakpoint ([`Table1::eval_slope_left`]).
    #[inline]
    pub fn eval(&self, x: f64) -> f64 {
        self.0.eval_slope_left(x)
    }

    /// The breakpoints.
    pub fn xs(&self) -> &[f64] {
        self.0.x()
    }

    /// The values.
    pub fn ys(&self) -> &[f64] {
        self.0.y()
    }
}

/// Fails unless every element is finite.
pub(crate) fn check_finite(file: &str, key: &str, v: &[f64]) -> Result<(), CalibrationError> {
    for (i, &x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(CalibrationError::OutOfRange {
                file: file.into(),
                key: format!("{key}[{i}]"),
                value: x,
                allowed: "a finite number".into(),
            });
        }
    }
    Ok(())
}

/// Fails unless the elements rise strictly.
pub(crate) fn check_increasing(file: &str, key: &str, v: &[f64]) -> Result<(), CalibrationError> {
    for i in 1..v.len() {
        if v[i] <= v[i - 1] {
            return Err(CalibrationError::NotMonotone {
                file: file.into(),
                key: key.into(),
                index: i,
                value: v[i],
                prev_index: i - 1,
                prev: v[i - 1],
            });
        }
    }
    Ok(())
}

/// Fails unless `lo <= value <= hi` (and finite).
pub(crate) fn check_range(
    file: &str,
    key: &str,
    value: f64,
    lo: f64,
    hi: f64,
    unit: &str,
) -> Result<(), CalibrationError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(CalibrationError::OutOfRange {
            file: file.into(),
            key: key.into(),
            value,
            allowed: format!("{lo} to {hi} {unit}").trim_end().to_string(),
        })
    }
}

/// Fails unless `lo < value <= hi` (and finite).
pub(crate) fn check_positive(
    file: &str,
    key: &str,
    value: f64,
    hi: f64,
    unit: &str,
) -> Result<(), CalibrationError> {
    if value.is_finite() && value > 0.0 && value <= hi {
        Ok(())
    } else {
        Err(CalibrationError::OutOfRange {
            file: file.into(),
            key: key.into(),
            value,
            allowed: format!("above 0 and at most {hi} {unit}")
                .trim_end()
                .to_string(),
        })
    }
}

fn check_order(
    file: &str,
    key_low: &str,
    low: f64,
    key_high: &str,
    high: f64,
) -> Result<(), CalibrationError> {
    if low.is_finite() && high.is_finite() && low < high {
        Ok(())
    } else {
        Err(CalibrationError::Order {
            file: file.into(),
            key_low: key_low.into(),
            low,
            key_high: key_high.into(),
            high,
        })
    }
}

/// `[vehicle]`: what the controller knows of the driveline to turn wheel torque into input
/// torque: T_in = T_wheel / (r_g * r_fd); v = w_out * R_t / r_fd.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VehicleCal {
    /// Forward gear ratios w_in / w_out, 1st first.
    pub gear_ratios: Vec<f64>,
    /// Final drive ratio.
    pub final_drive_ratio: f64,
    /// Tyre rolling radius, m.
    pub tyre_radius_m: f64,
    /// Speed below which the vehicle counts as stopped, km/h.
    pub standstill_speed_kmh: f64,
}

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

/// `[hpcu]`: mode selection and power split.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HpcuCal {
    /// PWRset_HEV, kW.
    pub pwr_set_hev_kw: f64,
    /// Hysteresis below PWRset_HEV, kW.
    pub pwr_hysteresis_kw: f64,
    /// Vset_HEV, km/h.
    pub v_set_hev_kmh: f64,
    /// Hysteresis below Vset_HEV, km/h.
    pub v_hysteresis_kmh: f64,
    /// Least time in HEV before a return to EV, s.
    pub min_mode_dwell_s: f64,
    /// Input speed needed to couple the engine, rpm.
    pub engine_on_min_input_speed_rpm: f64,
    /// Input speed below which HEV is left, rpm.
    pub engine_off_input_speed_rpm: f64,
    /// SOC below which the engine runs whenever it can be coupled.
    pub soc_min_ev: f64,
    /// Charge-sustaining target SOC.
    pub soc_target: f64,
    /// SOC above which no surplus charging happens.
    pub soc_max_charge: f64,
    /// Hysteresis on `soc_min_ev`.
    pub soc_hysteresis: f64,
    /// Surplus charging power at or below the target SOC, kW.
    pub charge_power_max_kw: f64,
    /// SOC below which the motor does not assist.
    pub assist_soc_min: f64,
    /// Fraction of the battery's reported power limits used.
    pub battery_power_margin: f64,
    /// Full regenerative braking above this speed, km/h.
    pub regen_full_speed_kmh: f64,
    /// No regenerative braking below this speed, km/h.
    pub regen_zero_speed_kmh: f64,
    /// Slew limit of the input-torque demand, N m/s.
    pub torque_rate_limit_nm_per_s: f64,
}

/// `[mode_change]`: EV to HEV sequence (crank, synchronise, engage, blend) and back.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ModeChangeCal {
    /// ISG torque limit at the crank, N m.
    pub isg_max_torque_nm: f64,
    /// ISG speed-matching proportional gain, N m per rad/s.
    pub isg_speed_kp_nm_per_rad_s: f64,
    /// ISG speed-matching integral gain, N m per rad.
    pub isg_speed_ki_nm_per_rad: f64,
    /// Slip below which the mode clutch may engage, rpm.
    pub sync_tolerance_rpm: f64,
    /// Time the slip must stay within tolerance, s.
    pub sync_hold_s: f64,
    /// A start not synchronised within this is abandoned, s.
    pub crank_timeout_s: f64,
    /// Mode clutch pressure at the start of the ramp, bar.
    pub mode_clutch_kiss_bar: f64,
    /// Mode clutch capacity coefficient C_mode, N m per bar above the kiss point.
    pub mode_clutch_capacity_nm_per_bar: f64,
    /// Engagement ramp rate, bar/s.
    pub mode_clutch_ramp_bar_per_s: f64,
    /// Motor-to-engine torque blend time, s.
    pub blend_in_s: f64,
    /// Engine-to-motor torque blend time, s.
    pub blend_out_s: f64,
    /// Clutch release time before the engine stops, s.
    pub release_s: f64,
    /// Least time the engine stays off before it is started again, s.
    pub restart_delay_s: f64,
}

/// `[ems]`: engine management.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EmsCal {
    /// Fuel on above this speed during a start, rpm.
    pub engine_firing_speed_rpm: f64,
    /// Highest engine speed, rpm (fuel cut above).
    pub engine_max_speed_rpm: f64,
}

/// `[tcu.shift_schedule]`: up and down lines over speed against pedal.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ShiftScheduleCal {
    /// Pedal breakpoints, 0..1.
    pub pedal: Vec<f64>,
    /// Row i: speed of the shift (i+1) -> (i+2), km/h, per pedal breakpoint.
    pub upshift_kmh: Vec<Vec<f64>>,
    /// Row i: speed of the shift (i+2) -> (i+1), km/h, per pedal breakpoint.
    pub downshift_kmh: Vec<Vec<f64>>,
    /// Least gap between an up line and the down line below it, km/h.
    pub min_hysteresis_kmh: f64,
}

/// `[tcu.lcsv]`: the TCU's copy of the normal-high VFS and the regulator gain.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LcsvCal {
    /// Solenoid current breakpoints, mA.
    pub vfs_current_ma: Vec<f64>,
    /// Signal pressure at each current, kPa (falling: normal-high).
    pub vfs_signal_kpa: Vec<f64>,
    /// Signal pressure breakpoints of the regulator gain, kPa.
    pub regulator_signal_kpa: Vec<f64>,
    /// Line pressure at each signal pressure, bar.
    pub regulator_line_bar: Vec<f64>,
    /// Lag of element pressure behind the line-pressure target (sum of the first-order time
    /// constants of regulator and element apply), s; the target leads a rising torque by it.
    pub pressure_lag_s: f64,
}

/// `[tcu.eop]`: electric oil pump.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EopCal {
    /// Displacement, cm^3 per revolution.
    pub displacement_cc_per_rev: f64,
    /// Lowest running speed, rpm.
    pub min_speed_rpm: f64,
    /// Highest speed, rpm.
    pub max_speed_rpm: f64,
    /// EOP on when MOP flow < this x demand.
    pub on_flow_ratio: f64,
    /// EOP off when MOP flow > this x demand.
    pub off_flow_ratio: f64,
    /// EOP delivers this x the flow deficit.
    pub flow_margin: f64,
}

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
}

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
    /// Parses and validates `controller.toml` text; `origin` names the file in errors.
    pub fn from_toml_str(s: &str, origin: &str) -> Result<Self, CalibrationError> {
        let cal: Self = toml::from_str(s).map_err(|e| CalibrationError::Parse {
            file: origin.into(),
            message: e.to_string(),
        })?;
        cal.validate(origin)?;
        Ok(cal)
    }

    /// The calibration embedded in the binary.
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

    /// Checks every value and table; `f` names the file in errors.
    pub fn validate(&self, f: &str) -> Result<(), CalibrationError> {
        let v = &self.vehicle;
        if v.gear_ratios.is_empty() || v.gear_ratios.len() > shm_schema::MAX_ELEMENTS + 4 {
            return Err(CalibrationError::Count {
                file: f.into(),
                key: "vehicle.gear_ratios".into(),
                found: v.gear_ratios.len(),
                expected: v.gear_ratios.len().clamp(1, 12),
                why: "between 1 and 12 forward gears".into(),
            });
        }
        for (i, &r) in v.gear_ratios.iter().enumerate() {
            check_positive(f, &format!("vehicle.gear_ratios[{i}]"), r, 10.0, "")?;
        }
        for i in 1..v.gear_ratios.len() {
            if v.gear_ratios[i] >= v.gear_ratios[i - 1] {
                return Err(CalibrationError::OutOfRange {
                    file: f.into(),
                    key: format!("vehicle.gear_ratios[{i}]"),
                    value: v.gear_ratios[i],
                    allowed: format!(
                        "below the ratio of the gear before it ({})",
                        v.gear_ratios[i - 1]
                    ),
                });
            }
        }
        check_positive(
            f,
            "vehicle.final_drive_ratio",
            v.final_drive_ratio,
            10.0,
            "",
        )?;
        check_range(f, "vehicle.tyre_radius_m", v.tyre_radius_m, 0.15, 0.6, "m")?;
        check_positive(
            f,
            "vehicle.standstill_speed_kmh",
            v.standstill_speed_kmh,
            5.0,
            "km/h",
        )?;

        let p = &self.pedal;
        Lookup1::new(
            f,
            "pedal.speed_kmh",
            &p.speed_kmh,
            "pedal.full_accel_wheel_torque_nm",
            &p.full_accel_wheel_torque_nm,
        )?;
        for (i, &t) in p.full_accel_wheel_torque_nm.iter().enumerate() {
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
            p.full_brake_wheel_torque_nm,
            30000.0,
            "N m",
        )?;

        let h = &self.hpcu;
        check_positive(f, "hpcu.pwr_set_hev_kw", h.pwr_set_hev_kw, 200.0, "kW")?;
        check_range(
            f,
            "hpcu.pwr_hysteresis_kw",
            h.pwr_hysteresis_kw,
            0.0,
            h.pwr_set_hev_kw,
            "kW (at most pwr_set_hev_kw)",
        )?;
        check_positive(f, "hpcu.v_set_hev_kmh", h.v_set_hev_kmh, 250.0, "km/h")?;
        check_range(
            f,
            "hpcu.v_hysteresis_kmh",
            h.v_hysteresis_kmh,
            0.0,
            h.v_set_hev_kmh,
            "km/h (at most v_set_hev_kmh)",
        )?;
        check_range(
            f,
            "hpcu.min_mode_dwell_s",
            h.min_mode_dwell_s,
            0.0,
            60.0,
            "s",
        )?;
        check_positive(
            f,
            "hpcu.engine_off_input_speed_rpm",
            h.engine_off_input_speed_rpm,
            8000.0,
            "rpm",
        )?;
        check_order(
            f,
            "hpcu.engine_off_input_speed_rpm",
            h.engine_off_input_speed_rpm,
            "hpcu.engine_on_min_input_speed_rpm",
            h.engine_on_min_input_speed_rpm,
        )?;
        for (k, x) in [
            ("hpcu.soc_min_ev", h.soc_min_ev),
            ("hpcu.soc_target", h.soc_target),
            ("hpcu.soc_max_charge", h.soc_max_charge),
            ("hpcu.assist_soc_min", h.assist_soc_min),
        ] {
            check_range(f, k, x, 0.0, 1.0, "")?;
        }
        check_range(f, "hpcu.soc_hysteresis", h.soc_hysteresis, 0.0, 0.2, "")?;
        check_order(
            f,
            "hpcu.soc_min_ev",
            h.soc_min_ev,
            "hpcu.soc_target",
            h.soc_target,
        )?;
        check_order(
            f,
            "hpcu.soc_target",
            h.soc_target,
            "hpcu.soc_max_charge",
            h.soc_max_charge,
        )?;
        check_range(
            f,
            "hpcu.charge_power_max_kw",
            h.charge_power_max_kw,
            0.0,
            200.0,
            "kW",
        )?;
        check_positive(
            f,
            "hpcu.battery_power_margin",
            h.battery_power_margin,
            1.0,
            "",
        )?;
        check_range(
            f,
            "hpcu.regen_zero_speed_kmh",
            h.regen_zero_speed_kmh,
            0.0,
            50.0,
            "km/h",
        )?;
        check_order(
            f,
            "hpcu.regen_zero_speed_kmh",
            h.regen_zero_speed_kmh,
            "hpcu.regen_full_speed_kmh",
            h.regen_full_speed_kmh,
        )?;
        check_positive(
            f,
            "hpcu.torque_rate_limit_nm_per_s",
            h.torque_rate_limit_nm_per_s,
            1.0e6,
            "N m/s",
        )?;

        let m = &self.mode_change;
        check_positive(
            f,
            "mode_change.isg_max_torque_nm",
            m.isg_max_torque_nm,
            500.0,
            "N m",
        )?;
        check_positive(
            f,
            "mode_change.isg_speed_kp_nm_per_rad_s",
            m.isg_speed_kp_nm_per_rad_s,
            100.0,
            "N m per rad/s",
        )?;
        check_range(
            f,
            "mode_change.isg_speed_ki_nm_per_rad",
            m.isg_speed_ki_nm_per_rad,
            0.0,
            10000.0,
            "N m per rad",
        )?;
        check_positive(
            f,
            "mode_change.sync_tolerance_rpm",
            m.sync_tolerance_rpm,
            500.0,
            "rpm",
        )?;
        check_range(f, "mode_change.sync_hold_s", m.sync_hold_s, 0.0, 2.0, "s")?;
        check_positive(
            f,
            "mode_change.crank_timeout_s",
            m.crank_timeout_s,
            20.0,
            "s",
        )?;
        check_range(
            f,
            "mode_change.mode_clutch_kiss_bar",
            m.mode_clutch_kiss_bar,
            0.0,
            10.0,
            "bar",
        )?;
        check_positive(
            f,
            "mode_change.mode_clutch_capacity_nm_per_bar",
            m.mode_clutch_capacity_nm_per_bar,
            1000.0,
            "N m/bar",
        )?;
        check_positive(
            f,
            "mode_change.mode_clutch_ramp_bar_per_s",
            m.mode_clutch_ramp_bar_per_s,
            10000.0,
            "bar/s",
        )?;
        check_positive(f, "mode_change.blend_in_s", m.blend_in_s, 10.0, "s")?;
        check_positive(f, "mode_change.blend_out_s", m.blend_out_s, 10.0, "s")?;
        check_range(f, "mode_change.release_s", m.release_s, 0.0, 10.0, "s")?;
        check_range(
            f,
            "mode_change.restart_delay_s",
            m.restart_delay_s,
            0.0,
            60.0,
            "s",
        )?;

        let e = &self.ems;
        check_positive(
            f,
            "ems.engine_firing_speed_rpm",
            e.engine_firing_speed_rpm,
            3000.0,
            "rpm",
        )?;
        check_order(
            f,
            "ems.engine_firing_speed_rpm",
            e.engine_firing_speed_rpm,
            "hpcu.engine_off_input_speed_rpm",
            h.engine_off_input_speed_rpm,
        )?;
        check_order(
            f,
            "hpcu.engine_on_min_input_speed_rpm",
            h.engine_on_min_input_speed_rpm,
            "ems.engine_max_speed_rpm",
            e.engine_max_speed_rpm,
        )?;
        check_positive(
            f,
            "ems.engine_max_speed_rpm",
            e.engine_max_speed_rpm,
            12000.0,
            "rpm",
        )?;

        let t = &self.tcu;
        check_positive(f, "tcu.pmax_hold_s", t.pmax_hold_s, 10.0, "s")?;
        check_range(
            f,
            "tcu.min_shift_interval_s",
            t.min_shift_interval_s,
            0.0,
            60.0,
            "s",
        )?;
        check_range(
            f,
            "tcu.torque_reserve_factor",
            t.torque_reserve_factor,
            1.0,
            2.0,
            "",
        )?;
        check_positive(
            f,
            "tcu.oncoming_ramp_bar_per_s",
            t.oncoming_ramp_bar_per_s,
            10000.0,
            "bar/s",
        )?;
        self.validate_schedule(f)?;

        let l = &t.lcsv;
        Lookup1::new(
            f,
            "tcu.lcsv.vfs_current_ma",
            &l.vfs_current_ma,
            "tcu.lcsv.vfs_signal_kpa",
            &l.vfs_signal_kpa,
        )?;
        if l.vfs_current_ma.len() < 2 {
            return Err(CalibrationError::Count {
                file: f.into(),
                key: "tcu.lcsv.vfs_current_ma".into(),
                found: l.vfs_current_ma.len(),
                expected: 2,
                why: "at least two points to invert".into(),
            });
        }
        check_range(
            f,
            "tcu.lcsv.vfs_current_ma[0]",
            l.vfs_current_ma[0],
            0.0,
            2000.0,
            "mA",
        )?;
        // Normal-high: signal falls strictly as current rises, or the inverse is not unique.
        let neg: Vec<f64> = l.vfs_signal_kpa.iter().map(|x| -x).collect();
        check_increasing(f, "tcu.lcsv.vfs_signal_kpa (must fall: normal-high)", &neg)?;
        Lookup1::new(
            f,
            "tcu.lcsv.regulator_signal_kpa",
            &l.regulator_signal_kpa,
            "tcu.lcsv.regulator_line_bar",
            &l.regulator_line_bar,
        )?;
        check_increasing(f, "tcu.lcsv.regulator_line_bar", &l.regulator_line_bar)?;
        for (i, &p) in l.regulator_line_bar.iter().enumerate() {
            check_positive(
                f,
                &format!("tcu.lcsv.regulator_line_bar[{i}]"),
                p,
                100.0,
                "bar",
            )?;
        }

        check_range(
            f,
            "tcu.lcsv.pressure_lag_s",
            l.pressure_lag_s,
            0.0,
            2.0,
            "s",
        )?;

        let o = &t.eop;
        check_positive(
            f,
            "tcu.eop.displacement_cc_per_rev",
            o.displacement_cc_per_rev,
            100.0,
            "cm^3/rev",
        )?;
        check_positive(f, "tcu.eop.min_speed_rpm", o.min_speed_rpm, 10000.0, "rpm")?;
        check_order(
            f,
            "tcu.eop.min_speed_rpm",
            o.min_speed_rpm,
            "tcu.eop.max_speed_rpm",
            o.max_speed_rpm,
        )?;
        check_range(f, "tcu.eop.on_flow_ratio", o.on_flow_ratio, 1.0, 10.0, "")?;
        check_order(
            f,
            "tcu.eop.on_flow_ratio",
            o.on_flow_ratio,
            "tcu.eop.off_flow_ratio",
            o.off_flow_ratio,
        )?;
        check_range(f, "tcu.eop.flow_margin", o.flow_margin, 1.0, 10.0, "")?;
        Ok(())
    }

    fn validate_schedule(&self, f: &str) -> Result<(), CalibrationError> {
        let s = &self.tcu.shift_schedule;
        let n = self.gear_count();
        check_finite(f, "tcu.shift_schedule.pedal", &s.pedal)?;
        check_increasing(f, "tcu.shift_schedule.pedal", &s.pedal)?;
        if s.pedal.is_empty() {
            return Err(CalibrationError::Count {
                file: f.into(),
                key: "tcu.shift_schedule.pedal".into(),
                found: 0,
                expected: 1,
                why: "at least one pedal breakpoint".into(),
            });
        }
        for (i, &p) in s.pedal.iter().enumerate() {
            check_range(
                f,
                &format!("tcu.shift_schedule.pedal[{i}]"),
                p,
                0.0,
                1.0,
                "",
            )?;
        }
        check_range(
            f,
            "tcu.shift_schedule.min_hysteresis_kmh",
            s.min_hysteresis_kmh,
            0.0,
            50.0,
            "km/h",
        )?;
        for (key, rows) in [
            ("tcu.shift_schedule.upshift_kmh", &s.upshift_kmh),
            ("tcu.shift_schedule.downshift_kmh", &s.downshift_kmh),
        ] {
            if rows.len() != n - 1 {
                return Err(CalibrationError::Count {
                    file: f.into(),
                    key: key.into(),
                    found: rows.len(),
                    expected: n - 1,
                    why: format!("one shift line per pair of adjacent gears; vehicle.gear_ratios has {n} gears"),
                });
            }
            for (i, row) in rows.iter().enumerate() {
                let k = format!("{key}[{i}]");
                if row.len() != s.pedal.len() {
                    return Err(CalibrationError::Count {
                        file: f.into(),
                        key: k,
                        found: row.len(),
                        expected: s.pedal.len(),
                        why: "one speed per breakpoint of tcu.shift_schedule.pedal".into(),
                    });
                }
                for (j, &v) in row.iter().enumerate() {
                    check_range(f, &format!("{k}[{j}]"), v, 0.0, 300.0, "km/h")?;
                }
            }
        }
        for i in 0..n - 1 {
            for j in 0..s.pedal.len() {
                let up = s.upshift_kmh[i][j];
                let down = s.downshift_kmh[i][j];
                if up - down < s.min_hysteresis_kmh {
                    return Err(CalibrationError::OutOfRange {
                        file: f.into(),
                        key: format!("tcu.shift_schedule.downshift_kmh[{i}][{j}]"),
                        value: down,
                        allowed: format!(
                            "at most upshift_kmh[{i}][{j}] - min_hysteresis_kmh = {} km/h (shift {}-{} hysteresis)",
                            up - s.min_hysteresis_kmh,
                            i + 1,
                            i + 2
                        ),
                    });
                }
                if i > 0 && s.upshift_kmh[i][j] <= s.upshift_kmh[i - 1][j] {
                    return Err(CalibrationError::NotMonotone {
                        file: f.into(),
                        key: format!("tcu.shift_schedule.upshift_kmh[..][{j}] (over gears)"),
                        index: i,
                        value: s.upshift_kmh[i][j],
                        prev_index: i - 1,
                        prev: s.upshift_kmh[i - 1][j],
                    });
                }
                if i > 0 && s.downshift_kmh[i][j] <= s.downshift_kmh[i - 1][j] {
                    return Err(CalibrationError::NotMonotone {
                        file: f.into(),
                        key: format!("tcu.shift_schedule.downshift_kmh[..][{j}] (over gears)"),
                        index: i,
                        value: s.downshift_kmh[i][j],
                        prev_index: i - 1,
                        prev: s.downshift_kmh[i - 1][j],
                    });
                }
            }
        }
        Ok(())
    }
}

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
        Lookup1::new(origin, "speed_rpm", &c.speed_rpm, "torque_nm", &c.torque_nm)?;
        Lookup1::new(
            origin,
            "speed_rpm",
            &c.speed_rpm,
            "bsfc_g_per_kwh",
            &c.bsfc_g_per_kwh,
        )?;
        check_positive(origin, "torque_scale", c.torque_scale, 10.0, "")?;
        for (i, &t) in c.torque_nm.iter().enumerate() {
            check_positive(origin, &format!("torque_nm[{i}]"), t, 2000.0, "N m")?;
        }
        for (i, &b) in c.bsfc_g_per_kwh.iter().enumerate() {
            check_range(
                origin,
                &format!("bsfc_g_per_kwh[{i}]"),
                b,
                150.0,
                2000.0,
                "g/kWh",
            )?;
        }
        Ok(c)
    }

    /// The line embedded in the binary.
    pub fn builtin() -> Result<Self, CalibrationError> {
        Self::from_toml_str(
            BUILTIN_OOL,
            "controller/calibration/engine_ool.toml (built in)",
        )
    }
}

/// Everything the control units load.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// Optimal and existing line-pressure laws, engagement chart.
    pub line_pressure: LinePressureCalibration,
    /// Shift schedule, HPCU/EMS/TCU settings.
    pub controller: ControllerCalibration,
    /// Engine optimal operating line.
    pub ool: OolCalibration,
}

impl Calibration {
    /// The calibration embedded in the binary.
    pub fn builtin() -> Result<Self, CalibrationError> {
        let line_pressure = LinePressureCalibration::builtin();
        let controller = ControllerCalibration::builtin()?;
        let ool = OolCalibration::builtin()?;
        let cal = Self {
            line_pressure,
            controller,
            ool,
        };
        cal.check_consistent("controller/calibration (built in)")?;
        Ok(cal)
    }

    /// Loads the three files from `dir`.
    pub fn load(dir: &Path) -> Result<Self, CalibrationError> {
        let read = |name: &str| -> Result<(String, String), CalibrationError> {
            let p = dir.join(name);
            let file = p.display().to_string();
            std::fs::read_to_string(&p)
                .map(|s| (s, file.clone()))
                .map_err(|source| CalibrationError::Io { file, source })
        };
        let (lp, lp_file) = read(LINE_PRESSURE_FILE)?;
        let line_pressure = LinePressureCalibration::from_toml_str(&lp, &lp_file)?;
        let (c, c_file) = read(CONTROLLER_FILE)?;
        let controller = ControllerCalibration::from_toml_str(&c, &c_file)?;
        let (o, o_file) = read(OOL_FILE)?;
        let ool = OolCalibration::from_toml_str(&o, &o_file)?;
        let cal = Self {
            line_pressure,
            controller,
            ool,
        };
        cal.check_consistent(&c_file)?;
        Ok(cal)
    }

    /// Cross-file checks: the controller's gear count must match the line-pressure map's, and
    /// every forward gear must have an engagement in the chart.
    pub fn check_consistent(&self, file: &str) -> Result<(), CalibrationError> {
        let n = self.controller.gear_count();
        let lp_n = self.line_pressure.forward_gear_count();
        if n != lp_n {
            return Err(CalibrationError::Count {
                file: file.into(),
                key: "vehicle.gear_ratios".into(),
                found: n,
                expected: lp_n,
                why: format!("{LINE_PRESSURE_FILE} has {lp_n} forward gears"),
            });
        }
        for g in 1..=n as i32 {
            let slots = self.line_pressure.engaged_slots(g);
            if slots.is_empty() || slots.iter().any(|&s| s >= shm_schema::MAX_ELEMENTS) {
                return Err(CalibrationError::Inconsistent {
                    file: LINE_PRESSURE_FILE.into(),
                    message: format!(
                        "gear {g} has engaged slots {slots:?}; allowed: at least one slot, each below {}",
                        shm_schema::MAX_ELEMENTS
                    ),
                });
            }
            let r = self.controller.vehicle.gear_ratios[(g - 1) as usize];
            if let Some(lp_r) = self.line_pressure.ratio(g) {
                if (r - lp_r).abs() > RATIO_TOLERANCE * lp_r {
                    return Err(CalibrationError::Inconsistent {
                        file: file.into(),
                        message: format!(
                            "key `vehicle.gear_ratios[{}]` = {r}; allowed: the ratio of gear {g} in {LINE_PRESSURE_FILE} ({lp_r}) within {}%",
                            g - 1,
                            RATIO_TOLERANCE * 100.0
                        ),
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edited(from: &str, to: &str) -> Result<ControllerCalibration, CalibrationError> {
        assert!(
            BUILTIN_CONTROLLER.contains(from),
            "test edit target missing: {from}"
        );
        ControllerCalibration::from_toml_str(
            &BUILTIN_CONTROLLER.replacen(from, to, 1),
            "cal/controller.toml",
        )
    }

    #[test]
    fn builtin_calibration_loads_and_is_consistent() {
        let c = ControllerCalibration::builtin().unwrap();
        assert_eq!(c.gear_count(), 6);
        OolCalibration::builtin().unwrap();
        Calibration::builtin().unwrap();
    }

    #[test]
    fn unknown_key_is_refused_naming_it_and_the_file() {
        let e = edited("[hpcu]\n", "[hpcu]\nturbo_boost_bar = 1.0\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cal/controller.toml") && e.contains("turbo_boost_bar"),
            "{e}"
        );
    }

    #[test]
    fn shift_lines_inconsistent_with_gear_count_are_refused() {
        let e = edited(
            "    [65.0, 72.0, 85.0, 105.0, 130.0, 160.0],  # [A] 5-6\n",
            "",
        )
        .unwrap_err();
        let m = e.to_string();
        assert!(matches!(e, CalibrationError::Count { .. }), "{m}");
        assert!(
            m.contains("upshift_kmh") && m.contains("6 gears") && m.contains("cal/controller.toml"),
            "{m}"
        );
    }

    #[test]
    fn gear_ratio_count_must_match_line_pressure_map() {
        let mut cal = Calibration::builtin().unwrap();
        cal.controller.vehicle.gear_ratios.pop();
        let e = cal
            .check_consistent("cal/controller.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("vehicle.gear_ratios") && e.contains("5 entries") && e.contains("exactly 6"),
            "{e}"
        );
    }

    #[test]
    fn non_monotone_breakpoints_are_refused_with_index_and_values() {
        let e = edited("speed_kmh = [0.0, 200.0]", "speed_kmh = [0.0, 0.0]").unwrap_err();
        let m = e.to_string();
        assert!(
            matches!(e, CalibrationError::NotMonotone { index: 1, .. }),
            "{m}"
        );
        assert!(
            m.contains("pedal.speed_kmh") && m.contains("[1] = 0"),
            "{m}"
        );
        let e = edited("pedal = [0.0, 0.2, 0.4,", "pedal = [0.0, 0.4, 0.2,")
            .unwrap_err()
            .to_string();
        assert!(e.contains("tcu.shift_schedule.pedal"), "{e}");
    }

    #[test]
    fn out_of_range_values_are_refused_with_the_allowed_range() {
        let e = edited("soc_target = 0.60", "soc_target = 1.60")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("hpcu.soc_target") && e.contains("1.6") && e.contains("allowed"),
            "{e}"
        );
        let e = edited("tyre_radius_m = 0.325", "tyre_radius_m = -0.3")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("vehicle.tyre_radius_m") && e.contains("0.15 to 0.6 m"),
            "{e}"
        );
        let e = edited("pmax_hold_s = 0.8", "pmax_hold_s = nan")
            .unwrap_err()
            .to_string();
        assert!(e.contains("tcu.pmax_hold_s"), "{e}");
    }

    #[test]
    fn down_line_above_up_line_is_refused() {
        let e = edited("[8.0, 10.0, 14.0,", "[8.0, 19.0, 14.0,")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("downshift_kmh[0][1]") && e.contains("hysteresis"),
            "{e}"
        );
    }

    #[test]
    fn rising_vfs_characteristic_is_refused() {
        let e = edited(
            "vfs_signal_kpa = [500.0, 10.0]",
            "vfs_signal_kpa = [10.0, 500.0]",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("vfs_signal_kpa") && e.contains("normal-high"),
            "{e}"
        );
    }

    #[test]
    fn lookup_interpolates_and_clamps() {
        let t = Lookup1::new("f", "x", &[0.0, 1.0, 3.0], "y", &[0.0, 10.0, 30.0]).unwrap();
        assert_eq!(t.eval(-1.0), 0.0);
        assert_eq!(t.eval(0.5), 5.0);
        assert_eq!(t.eval(2.0), 20.0);
        assert_eq!(t.eval(9.0), 30.0);
        assert!(Lookup1::new("f", "x", &[0.0, 0.0], "y", &[1.0, 2.0]).is_err());
        assert!(Lookup1::new("f", "x", &[0.0, 1.0], "y", &[1.0]).is_err());
    }
}

#[cfg(test)]
mod load_tests {
    use super::*;

    fn dir_with(controller: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!(
            "ctrl-cal-{}-{}",
            std::process::id(),
            controller.len()
        ));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join(CONTROLLER_FILE), controller).unwrap();
        std::fs::write(
            d.join(LINE_PRESSURE_FILE),
            crate::line_pressure::BUILTIN_LINE_PRESSURE,
        )
        .unwrap();
        std::fs::write(d.join(OOL_FILE), BUILTIN_OOL).unwrap();
        d
    }

    #[test]
    fn load_reads_a_calibration_folder() {
        let d = dir_with(BUILTIN_CONTROLLER);
        let c = Calibration::load(&d).unwrap();
        assert_eq!(c.controller, ControllerCalibration::builtin().unwrap());
    }

    #[test]
    fn load_errors_name_the_file_path() {
        let d = dir_with(&BUILTIN_CONTROLLER.replacen("[ems]\n", "[ems]\nidle_rpm = 1.0\n", 1));
        let e = Calibration::load(&d).unwrap_err().to_string();
        assert!(
            e.contains(&d.join(CONTROLLER_FILE).display().to_string()) && e.contains("idle_rpm"),
            "{e}"
        );
        let missing = d.join("nowhere");
        let e = Calibration::load(&missing).unwrap_err().to_string();
        assert!(
            e.contains("line_pressure.toml") && e.contains("cannot read"),
            "{e}"
        );
    }

    #[test]
    fn controller_ratios_must_match_the_line_pressure_map() {
        let mut cal = Calibration::builtin().unwrap();
        cal.controller.vehicle.gear_ratios[2] = 1.9;
        let e = cal
            .check_consistent("cal/controller.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("vehicle.gear_ratios[2]") && e.contains("1.9"),
            "{e}"
        );
    }
}
