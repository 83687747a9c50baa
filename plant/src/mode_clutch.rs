//! Mode (engine) clutch: the wet clutch between engine and transmission input (paper Sec. 4.1.4).
//!
//! Capacity T_clt,max = C_mode max(P_c - P_kiss, 0), with C_mode = mu R_eff A n (N m/Pa) and
//! P_kiss = F_s / A from the clutch geometry in gear_train.toml. The actual pressure follows the
//! HPCU's command through first-order fill dynamics, capped by line pressure:
//! dP_c/dt = (min(P_cmd, P_line) - P_c) / tau, tau = tau_fill when rising, tau_exhaust when
//! falling (exact discretisation over the step), and P_c <= P_line. Before the plates touch the
//! piston strokes against its return spring for t_stroke, and P_c stays at or below P_kiss. The clutch is a stick-slip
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
    /// Time to stroke the piston against its return spring before the plates touch, s.
    pub piston_stroke_time_s: f64,
}

impl ModeClutchParams {
    pub(crate) fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Check::new(file, "mode_clutch");
        c.positive("fill_time_constant_s", self.fill_time_constant_s)?;
        c.positive("exhaust_time_constant_s", self.exhaust_time_constant_s)?;
        c.positive("piston_stroke_time_s", self.piston_stroke_time_s)
    }
}

/// First-order pressure follower with separate rise and fall time constants, precomputed as
/// per-step blend factors a = 1 - exp(-dt / tau).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureFollower {
    rise: f64,
    fall: f64,
    stroke_per_step: f64,
    snap_pa: f64,
}

impl PressureFollower {
    /// A follower for step dt. Within `snap_pa` of its target the pressure takes the target, so
    /// that an exponential decay ends at zero instead of in subnormal numbers (which cost the
    /// CPU about a hundred cycles per operation).
    pub fn new(
        fill_time_constant_s: f64,
        exhaust_time_constant_s: f64,
        piston_stroke_time_s: f64,
        dt_s: f64,
        snap_pa: f64,
    ) -> Self {
        Self {
            rise: 1.0 - (-dt_s / fill_time_constant_s).exp(),
            fall: 1.0 - (-dt_s / exhaust_time_constant_s).exp(),
            stroke_per_step: dt_s / piston_stroke_time_s,
            snap_pa,
        }
    }

    /// Pressure of an element with a piston: while the piston strokes (fraction `stroke` from 0
    /// released to 1 plates touching) the chamber pressure cannot exceed the kiss point
    /// (capacity zero); the piston strokes at 1 / t_stroke while the available pressure
    /// min(command, line) exceeds the kiss point. On release the pressure decays first; the
    /// piston returns at the same rate once it is below the kiss point.
    #[inline]
    pub fn step_piston(
        &self,
        pressure_pa: f64,
        stroke: &mut f64,
        command_pa: f64,
        line_pa: f64,
        kiss_pa: f64,
    ) -> f64 {
        let applied = command_pa.min(line_pa) > kiss_pa;
        if applied {
            *stroke = (*stroke + self.stroke_per_step).min(1.0);
        } else if pressure_pa <= kiss_pa {
            *stroke = (*stroke - self.stroke_per_step).max(0.0);
        }
        let p = self.step(pressure_pa, command_pa, line_pa);
        if *stroke < 1.0 {
            p.min(kiss_pa)
        } else {
            p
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
        let f = PressureFollower::new(0.05, 0.03, 0.1, 1e-3, 1e-6);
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
        let f = PressureFollower::new(0.05, 0.03, 0.1, 1e-3, 1e-6);
        let mut p = 16e5;
        for _ in 0..100_000 {
            p = f.step(p, 0.0, 16e5);
            assert!(p == 0.0 || p.is_normal());
        }
        assert_eq!(p, 0.0);
    }

    #[test]
    fn no_pressure_above_kiss_until_the_piston_has_stroked() {
        let f = PressureFollower::new(0.05, 0.03, 0.1, 1e-3, 1e-6);
        let (mut p, mut stroke) = (0.0, 0.0);
        for _ in 0..99 {
            p = f.step_piston(p, &mut stroke, 10e5, 16e5, 1.2e5);
            assert!(p <= 1.2e5);
        }
        for _ in 0..50 {
            p = f.step_piston(p, &mut stroke, 10e5, 16e5, 1.2e5);
        }
        assert!(p > 5e5, "{p}");
        // Released, the pressure decays with the exhaust time constant, not at once.
        let p1 = f.step_piston(p, &mut stroke, 0.0, 16e5, 1.2e5);
        assert!(p1 > 0.9 * p && stroke == 1.0, "{p1} {stroke}");
        // Without line pressure above kiss the piston does not move.
        let mut s2 = 0.0;
        f.step_piston(0.0, &mut s2, 10e5, 1.0e5, 1.2e5);
        assert_eq!(s2, 0.0);
    }
}
