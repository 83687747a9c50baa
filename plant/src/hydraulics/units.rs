//! Unit conversions between the config's customary units and SI (definitions, not parameters).

/// Pa in one bar.
pub const PA_PER_BAR: f64 = 1.0e5;
/// Pa in one kPa.
pub const PA_PER_KPA: f64 = 1.0e3;
/// m^3 in one cm^3.
pub const M3_PER_CC: f64 = 1.0e-6;
/// rad/s in one rpm.
pub const RAD_S_PER_RPM: f64 = std::f64::consts::TAU / 60.0;
/// Kelvin at 0 degC.
const KELVIN_AT_0C: f64 = 273.15;

/// Absolute temperature, K, of `t_c` degC.
pub fn celsius_to_kelvin(t_c: f64) -> f64 {
    t_c + KELVIN_AT_0C
}
