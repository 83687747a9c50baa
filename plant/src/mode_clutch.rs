//! Mode (engine) clutch: the wet clutch between engine and transmission input (paper Sec. 4.1.4).
//!
//! Capacity T_clt,max = C_mode max(P_c - P_kiss, 0), with C_mode = mu R_eff A n (N m/Pa) and
//! P_kiss = F_s / A from the clutch geometry in gear_train.toml. The actual pressure follows the
//! HPCU's command through first-order fill dynamics, capped by line pressure:
//! dP_c/dt = (min(P_cmd, P_line) - P_c) / tau, tau = tau_fill when rising, tau_exhaust when
//! falling (exact discretisation over the step), and P_c <= P_line. The clutch is a stick-slip
//! coupling, not a spring: Open below the kiss point; Locked while the torque needed to keep
//! engine and input together fits the capacity; Slipping otherwise, transmitting
//! T_clt,max sign(w_e - w_in). The locking logic lives in [`crate::drivetrain`].

use serde::Deserialize;

use crate::config::{Check, ConfigError};

/// Mode clutch pressure dynamics (`[mode_clutch]` in plant.toml).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeClutchParams {
    /// Time constant of a pressure rise, s.
    pub fill_time_constant_s: f64,
    /// Time constant of a pressure fall, s.
    pub exhaust_time_constant_s: f64,
}

impl ModeClutchParams {
    pub(crate) fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Check::new(file, "mode_clutch");
        c.positive("fill_time_constant_s", self.fill_time_constant_s)?;
        c.positive("exhaust_time_constant_s", self.exhaust_time_constant_s)
    }
}

/// First-order pressure follower with separate rise and fall time constants, precomputed as
/// per-step blend factors a = 1 - exp(-dt / tau).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureFollower {
    rise: f64,
    fall: f64,
    snap_pa: f64,
}

impl PressureFollower {
    /// A follower for step dt. Within `snap_pa` of its target the pressure takes the target, so
    /// that an exponential decay ends at zero instead of in subnormal numbers (which cost the
    /// CPU about a hundred cycles per operation).
    pub fn new(
        fill_time_constant_s: f64,
        exhaust_time_constant_s: f64,
        dt_s: f64,
        snap_pa: f64,
    ) -> Self {
        Self {
            rise: 1.0 - (-dt_s / fill_time_constant_s).exp(),
            fall: 1.0 - (-dt_s / exhaust_time_constant_s).exp(),
            snap_pa,
        }
    }

    /// Pressure after one step towards min(command, line), never above line pressure, Pa.
    #[inline]
    pub fn step(&self, pressure_pa: f64, command_pa: f64, line_pa: f64) -> f64 {
        let target = command_pa.max(0.0).min(line_pa);
        let a = if target > pressure_pa {
            self.rise
        } else {
            self.fall
        };
        let p = pressure_pa + a * (target - pressure_pa);
        let p = if (p - target).abs() <= self.snap_pa {
            target
        } else {
            p
        };
        p.min(line_pa).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pressure_rises_first_order_and_is_capped_by_line_pressure() {
        let f = PressureFollower::new(0.05, 0.03, 1e-3, 1e-6);
        let mut p = 0.0;
        for _ in 0..50 {
            p = f.step(p, 10e5, 16e5);
        }
        // One time constant: 1 - 1/e of the step.
        assert!((p / 10e5 - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "{p}");
        for _ in 0..2000 {
            p = f.step(p, 10e5, 6e5);
        }
        assert!(p <= 6e5 && p > 5.99e5);
        assert_eq!(f.step(8e5, 10e5, 5e5), 5e5);
    }

    #[test]
    fn a_decay_to_zero_ends_at_zero_not_in_subnormals() {
        let f = PressureFollower::new(0.05, 0.03, 1e-3, 1e-6);
        let mut p = 16e5;
        for _ in 0..100_000 {
            p = f.step(p, 0.0, 16e5);
            assert!(p == 0.0 || p.is_normal());
        }
        assert_eq!(p, 0.0);
    }
}
