//! Inverse of the line-pressure control solenoid (LCSV) and regulator: line-pressure target to
//! solenoid current.
//!
//! The LCSV is a normal-high variable-force solenoid: signal pressure p_s(i) falls from
//! 500 kPa at 50 mA to 10 kPa at 850 mA (TARGET_HEV.md [R]); below 50 mA it stays at its
//! maximum, so zero current gives maximum line pressure (paper section 3.3.1). The regulator
//! valve turns the signal into line pressure P_L = g(p_s), rising from Pinit to Pmax. The TCU
//! holds its own copy of both characteristics (calibration `[tcu.lcsv]`) and inverts them:
//! i = p_s^-1(g^-1(P_L)). A target at or above the line at the lowest calibrated current maps to
//! zero current.

use crate::calibration::{CalibrationError, LcsvCal, Lookup1};
use hil_common::units::{A_PER_MA, PA_PER_BAR, PA_PER_KPA};

/// Precomputed inverse characteristic. Evaluation never allocates.
#[derive(Debug, Clone)]
pub struct InverseVfs {
    /// Line pressure (Pa) -> signal pressure (Pa).
    line_to_signal: Lookup1,
    /// Signal pressure (Pa, rising) -> current (A, falling).
    signal_to_current: Lookup1,
    /// Line pressure reached with zero current, Pa.
    p_line_max_pa: f64,
    /// Line pressure at the highest current, Pa.
    p_line_min_pa: f64,
}

impl InverseVfs {
    /// Builds the inverse from the calibration tables (validated at load).
    pub fn new(cal: &LcsvCal, file: &str) -> Result<Self, CalibrationError> {
        let line_pa: Vec<f64> = cal
            .regulator_line_bar
            .iter()
            .map(|b| b * PA_PER_BAR)
            .collect();
        let sig_pa: Vec<f64> = cal
            .regulator_signal_kpa
            .iter()
            .map(|k| k * PA_PER_KPA)
            .collect();
        let line_to_signal = Lookup1::new(
            file,
            "tcu.lcsv.regulator_line_bar",
            &line_pa,
            "tcu.lcsv.regulator_signal_kpa",
            &sig_pa,
        )?;
        // The VFS table falls with current; reverse it so the signal axis rises.
        let vfs_sig_pa: Vec<f64> = cal
            .vfs_signal_kpa
            .iter()
            .rev()
            .map(|k| k * PA_PER_KPA)
            .collect();
        let vfs_i_a: Vec<f64> = cal
            .vfs_current_ma
            .iter()
            .rev()
            .map(|m| m * A_PER_MA)
            .collect();
        let signal_to_current = Lookup1::new(
            file,
            "tcu.lcsv.vfs_signal_kpa",
            &vfs_sig_pa,
            "tcu.lcsv.vfs_current_ma",
            &vfs_i_a,
        )?;
        let forward = Lookup1::new(
            file,
            "tcu.lcsv.regulator_signal_kpa",
            &sig_pa,
            "tcu.lcsv.regulator_line_bar",
            &line_pa,
        )?;
        let p_line_max_pa = forward.eval(vfs_sig_pa[vfs_sig_pa.len() - 1]);
        let p_line_min_pa = forward.eval(vfs_sig_pa[0]);
        Ok(Self {
            line_to_signal,
            signal_to_current,
            p_line_max_pa,
            p_line_min_pa,
        })
    }

    /// Solenoid current, A, for a line-pressure target, Pa. Targets at or above the pressure of
    /// the lowest calibrated current give zero current (normal-high: maximum pressure).
    pub fn current_a(&self, line_pressure_pa: f64) -> f64 {
        if !line_pressure_pa.is_finite() || line_pressure_pa >= self.p_line_max_pa {
            return 0.0;
        }
        let signal = self
            .line_to_signal
            .eval(line_pressure_pa.max(self.p_line_min_pa));
        self.signal_to_current.eval(signal)
    }

    /// The forward characteristic, for checks: line pressure, Pa, the calibration predicts
    /// for a current, A.
    pub fn line_pressure_pa(&self, current_a: f64) -> f64 {
        // Invert the inverse by bisection; only tests and tools call this.
        let (mut lo, mut hi) = (self.p_line_min_pa, self.p_line_max_pa);
        if current_a <= self.signal_to_current.ys()[self.signal_to_current.ys().len() - 1] {
            return self.p_line_max_pa;
        }
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if self.current_a(mid) > current_a {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    /// Highest line pressure (zero current), Pa.
    pub fn p_line_max_pa(&self) -> f64 {
        self.p_line_max_pa
    }

    /// Lowest line pressure (highest current), Pa.
    pub fn p_line_min_pa(&self) -> f64 {
        self.p_line_min_pa
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::ControllerCalibration;

    fn vfs() -> InverseVfs {
        let c = ControllerCalibration::builtin().unwrap();
        InverseVfs::new(&c.tcu.lcsv, "test").unwrap()
    }

    #[test]
    fn pmax_target_gives_zero_current() {
        let v = vfs();
        assert_eq!(v.current_a(16.0e5), 0.0);
        assert_eq!(v.current_a(20.0e5), 0.0);
        assert_eq!(v.current_a(f64::NAN), 0.0);
    }

    #[test]
    fn pinit_target_gives_the_highest_current() {
        let v = vfs();
        assert!((v.current_a(4.0e5) - 0.850).abs() < 1e-12);
        assert!((v.current_a(1.0e5) - 0.850).abs() < 1e-12);
    }

    #[test]
    fn current_falls_as_target_rises_and_round_trips() {
        let v = vfs();
        let mut last = f64::INFINITY;
        for k in 0..=120 {
            let p = 4.0e5 + k as f64 * 1.0e4;
            let i = v.current_a(p);
            assert!(i <= last, "current must not rise with pressure");
            last = i;
            if p < 15.9e5 {
                assert!((v.line_pressure_pa(i) - p).abs() < 10.0, "{p} -> {i}");
            }
        }
        // Middle of the range: signal 255 kPa -> 450 mA, line 10 bar.
        assert!((v.current_a(10.0e5) - 0.450).abs() < 1e-9);
    }
}
