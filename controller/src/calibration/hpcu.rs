//! `[hpcu]`: the hybrid control unit's mode selection and power split (paper section 4.2.4).
//!
//! The engine is coupled (HEV) when the driver's power demand exceeds PWRset_HEV or the vehicle
//! speed exceeds Vset_HEV, and released below each minus its hysteresis; SOC thresholds force
//! or forbid charging; regenerative braking fades from full to none between two speeds.

use hil_common::validate::{check_order, check_positive, check_range, ValidationError};
use serde::Deserialize;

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
    /// SOC feedback above `soc_max_charge`: battery discharge power per unit SOC excess, kW
    /// (the motor takes that power from the engine's share in HEV).
    pub soc_feedback_kw_per_soc: f64,
    /// Highest discharge power the SOC feedback asks for, kW.
    pub discharge_power_max_kw: f64,
    /// SOC the recoverable kinetic energy at 100 km/h stands for: the charge-sustaining band
    /// sits this much x (v / 100 km/h)^2 lower while moving, so that the stop refills it.
    pub kinetic_soc_reserve_at_100_kmh: f64,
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
    /// EV glide: once the (kinetic-corrected) SOC reaches `ev_glide_soc_on`, drive electrically
    /// at light load up to `ev_glide_max_speed_kmh`, the engine stopped, until SOC is back at
    /// `soc_target`; off, the engine is always coupled above Vset_HEV.
    pub ev_glide: bool,
    /// SOC at which EV glide begins (between `soc_target` and `soc_max_charge`).
    pub ev_glide_soc_on: f64,
    /// Highest vehicle speed of EV glide, km/h.
    pub ev_glide_max_speed_kmh: f64,
    /// Highest required power of EV glide, kW (re-entered below this minus `pwr_hysteresis_kw`).
    pub ev_glide_power_max_kw: f64,
}

impl HpcuCal {
    /// Checks every value and the order of the thresholds; `f` names the file in errors.
    pub fn validate(&self, f: &str) -> Result<(), ValidationError> {
        let h = self;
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
        check_range(
            f,
            "hpcu.soc_feedback_kw_per_soc",
            h.soc_feedback_kw_per_soc,
            0.0,
            10000.0,
            "kW per unit SOC",
        )?;
        check_range(
            f,
            "hpcu.discharge_power_max_kw",
            h.discharge_power_max_kw,
            0.0,
            200.0,
            "kW",
        )?;
        check_range(
            f,
            "hpcu.kinetic_soc_reserve_at_100_kmh",
            h.kinetic_soc_reserve_at_100_kmh,
            0.0,
            0.5,
            "",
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
        check_range(
            f,
            "hpcu.ev_glide_soc_on",
            h.ev_glide_soc_on,
            h.soc_target,
            h.soc_max_charge,
            "(from soc_target to soc_max_charge)",
        )?;
        check_positive(
            f,
            "hpcu.ev_glide_max_speed_kmh",
            h.ev_glide_max_speed_kmh,
            250.0,
            "km/h",
        )?;
        check_range(
            f,
            "hpcu.ev_glide_power_max_kw",
            h.ev_glide_power_max_kw,
            h.pwr_hysteresis_kw,
            200.0,
            "kW (at least pwr_hysteresis_kw)",
        )
    }
}
