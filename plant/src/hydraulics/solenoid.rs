//! LCSV: the normal-high variable-force solenoid that sets the regulator's signal pressure.
//!
//! Static characteristic, linear between two points and flat outside them:
//!
//! ```text
//! p_sig(I) = p_sig_max                                         I <= I_1
//!          = p_sig_max - (p_sig_max - p_sig_min) (I - I_1) / (I_2 - I_1)   I_1 < I < I_2
//!          = p_sig_min                                         I >= I_2
//! ```
//!
//! I coil current in A, p_sig signal pressure in Pa; I_1 = 50 mA, p_sig_max = 500 kPa,
//! I_2 = 850 mA, p_sig_min = 10 kPa \[R\] (TARGET_HEV.md). Normal-high: no current gives the
//! highest signal, hence Pmax at the regulator, which makes zero current the fail-safe. The
//! linear shape between the points is \[A\] (VFS are designed for a near-linear force-current
//! range). The hysteresis of the solenoid is modelled at line level, in the regulator.

use super::params::LcsvParams;
use hil_common::units::PA_PER_KPA;

/// LCSV characteristic in SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lcsv {
    /// I_1, A.
    pub current_at_max_signal_a: f64,
    /// I_2, A.
    pub current_at_min_signal_a: f64,
    /// p_sig_max, Pa.
    pub max_signal_pa: f64,
    /// p_sig_min, Pa.
    pub min_signal_pa: f64,
    /// I_2 - I_1, A.
    current_span_a: f64,
}

impl Lcsv {
    /// From `[lcsv]`.
    pub fn new(p: &LcsvParams) -> Self {
        Self {
            current_at_max_signal_a: p.current_at_max_signal_a,
            current_at_min_signal_a: p.current_at_min_signal_a,
            max_signal_pa: p.max_signal_kpa * PA_PER_KPA,
            min_signal_pa: p.min_signal_kpa * PA_PER_KPA,
            current_span_a: p.current_at_min_signal_a - p.current_at_max_signal_a,
        }
    }

    /// Signal pressure p_sig at coil current `current_a`, Pa. A non-finite current counts as
    /// zero current (an open coil), which gives the maximum.
    pub fn signal_pa(&self, current_a: f64) -> f64 {
        let i = if current_a.is_finite() {
            current_a
        } else {
            0.0
        };
        // A division, not a stored reciprocal, so that I_2 maps exactly onto p_sig_min.
        let x = ((i - self.current_at_max_signal_a) / self.current_span_a).clamp(0.0, 1.0);
        self.max_signal_pa - (self.max_signal_pa - self.min_signal_pa) * x
    }

    /// The current that gives signal pressure `signal_pa` (clamped to the characteristic's
    /// range), A: the inverse of [`Lcsv::signal_pa`] on its sloped part.
    pub fn current_for_signal_a(&self, signal_pa: f64) -> f64 {
        let span_pa = self.max_signal_pa - self.min_signal_pa;
        let x = ((self.max_signal_pa - signal_pa) / span_pa).clamp(0.0, 1.0);
        self.current_at_max_signal_a
            + (self.current_at_min_signal_a - self.current_at_max_signal_a) * x
    }
}
