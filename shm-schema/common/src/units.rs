//! Unit conversions between the customary units of the data files (bar, kPa, rpm, km/h, kW,
//! kWh, Ah, mm, cm^2, cc, l/min, degC) and SI, as constants and a few functions.
//!
//! Each constant is the exact factor written as a literal (or the quotient of two literals),
//! so that `x * PA_PER_BAR` is bit-identical to the `x * 1.0e5` it replaces. Division and
//! multiplication by a reciprocal are not interchangeable in floating point: `x / KMH_PER_MPS`
//! and `x * MPS_PER_KMH` can differ in the last bit, and so can `x * RAD_S_PER_RPM` and
//! `x * TAU / 60.0`; every site keeps the operation it has always used, and the constants and
//! functions below name both forms where both are in use.

use std::f64::consts::TAU;

/// Pa in one bar.
pub const PA_PER_BAR: f64 = 1.0e5;
/// Pa in one kPa.
pub const PA_PER_KPA: f64 = 1.0e3;
/// m^3 in one cm^3 (cc).
pub const M3_PER_CC: f64 = 1.0e-6;
/// m^3/s in one l/min.
pub const M3_S_PER_L_MIN: f64 = 1.0e-3 / 60.0;
/// m in one mm.
pub const M_PER_MM: f64 = 1.0e-3;
/// m^2 in one cm^2.
pub const M2_PER_CM2: f64 = 1.0e-4;
/// m in one km.
pub const M_PER_KM: f64 = 1000.0;
/// s in one h.
pub const S_PER_H: f64 = 3600.0;
/// W in one kW.
pub const W_PER_KW: f64 = 1.0e3;
/// J in one kJ.
pub const J_PER_KJ: f64 = 1.0e3;
/// J (W s) in one kWh.
pub const J_PER_KWH: f64 = 3.6e6;
/// A in one mA.
pub const A_PER_MA: f64 = 1.0e-3;

/// rad/s in one rpm, `PI / 30`. As f64 this equals `TAU / 60` bit for bit (a unit test checks
/// it), but `rpm * RAD_S_PER_RPM` is not always `rpm * TAU / 60.0`: see [`rad_s_from_rpm_tau`].
pub const RAD_S_PER_RPM: f64 = std::f64::consts::PI / 30.0;

/// km/h in one m/s. `v_mps * KMH_PER_MPS` gives km/h and `v_kmh / KMH_PER_MPS` gives m/s.
pub const KMH_PER_MPS: f64 = 3.6;
/// m/s in one km/h, the rounded reciprocal `1 / 3.6`. `v_kmh * MPS_PER_KMH` is not always
/// `v_kmh / KMH_PER_MPS`; the controller has always used this form, the plant the division.
pub const MPS_PER_KMH: f64 = 1.0 / 3.6;

/// Kelvin at 0 degC.
pub const KELVIN_AT_0C: f64 = 273.15;

/// Absolute temperature, K, of `t_c` degC.
#[inline]
pub fn celsius_to_kelvin(t_c: f64) -> f64 {
    t_c + KELVIN_AT_0C
}

/// rad/s of `rpm`, computed as `rpm * TAU / 60.0` (multiply, then divide): the form the bench
/// test has always used, which can differ in the last bit from `rpm * RAD_S_PER_RPM`.
#[inline]
pub fn rad_s_from_rpm_tau(rpm: f64) -> f64 {
    rpm * TAU / 60.0
}

/// rpm of `w_rad_s`, computed as `w_rad_s * 60.0 / TAU` (multiply, then divide).
#[inline]
pub fn rpm_from_rad_s_tau(w_rad_s: f64) -> f64 {
    w_rad_s * 60.0 / TAU
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn rpm_factor_is_the_same_bits_from_pi_and_from_tau() {
        assert_eq!(RAD_S_PER_RPM.to_bits(), (TAU / 60.0).to_bits());
        assert_eq!(RAD_S_PER_RPM.to_bits(), (PI / 30.0).to_bits());
    }

    #[test]
    fn constants_are_the_literals_they_replace() {
        assert_eq!(PA_PER_BAR, 100_000.0);
        assert_eq!(PA_PER_KPA, 1000.0);
        assert_eq!(KMH_PER_MPS, 3.6);
        assert_eq!(MPS_PER_KMH, 1.0 / 3.6);
        assert_eq!(J_PER_KWH, 3_600_000.0);
        assert_eq!(M3_S_PER_L_MIN, 0.001 / 60.0);
        assert_eq!(celsius_to_kelvin(0.0), 273.15);
    }

    #[test]
    fn tau_forms_round_trip_approximately() {
        let w = rad_s_from_rpm_tau(3000.0);
        assert!((w - 3000.0 * RAD_S_PER_RPM).abs() < 1e-12);
        assert!((rpm_from_rad_s_tau(w) - 3000.0).abs() < 1e-9);
    }
}
