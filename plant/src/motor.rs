//! Traction motor: speed-dependent torque limits and an efficiency map, motoring and generating
//! (paper Sec. 4.1.1).
//!
//! |T_m| <= T_max(w) (continuous curve; generating mirrors motoring), T_max = 0 above the
//! maximum speed. Electrical power at the inverter's DC side:
//! P_el = T_m w / eta(w, T_m) when motoring (T_m w >= 0), P_el = T_m w eta(w, T_m) when generating.
//! eta is the ADVISOR MC_PRIUS_JPN 30 kW motor + inverter map, its torque axis scaled by
//! s_T = 205/305 and its speed axis by s_w = 1400/940 (so 305 N m to 940 rpm becomes 205 N m to
//! 1400 rpm, the target's 30 kW corner) [A]; efficiency values are kept.

use serde::Deserialize;

use crate::config::{Check, ConfigError, Curve, Grid};
use hil_common::table::{Table1, Table2};

use hil_common::units::RAD_S_PER_RPM;

/// Motor parameters (`[motor]` in plant.toml).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Torque scale applied to the source maps, -.
    pub torque_scale: f64,
    /// Speed scale applied to the source maps, -.
    pub speed_scale: f64,
    /// Speed above which the motor gives no torque, rpm.
    pub max_speed_rpm: f64,
    /// Rotor inertia, kg m^2.
    pub inertia_kgm2: f64,
    /// Floor on the interpolated efficiency, -.
    pub min_efficiency: f64,
}

impl MotorParams {
    pub(crate) fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Check::new(file, "motor");
        c.positive("torque_scale", self.torque_scale)?;
        c.positive("speed_scale", self.speed_scale)?;
        c.positive("max_speed_rpm", self.max_speed_rpm)?;
        c.positive("inertia_kgm2", self.inertia_kgm2)?;
        c.efficiency("min_efficiency", self.min_efficiency)
    }
}

/// Checks the source maps: efficiency values in (0, 1], torque values >= 0.
pub fn validate_maps(eff: &Grid, max_torque: &Curve) -> Result<(), ConfigError> {
    let nc = eff.cols.len();
    for (k, &v) in eff.values.iter().enumerate() {
        if !(v > 0.0 && v <= 1.0) {
            let i = k / nc;
            return Err(ConfigError::Data {
                file: eff.file.clone(),
                row: eff.lines[i],
                message: format!(
                    "column `{} = {}`: efficiency {v}; allowed: (0, 1]",
                    eff.col_name,
                    eff.cols[k % nc]
                ),
            });
        }
    }
    if let Some((i, &v)) = max_torque.y.iter().enumerate().find(|(_, v)| **v < 0.0) {
        return Err(ConfigError::Data {
            file: max_torque.file.clone(),
            row: 0,
            message: format!("point {i}: torque {v}; allowed: >= 0 N m"),
        });
    }
    Ok(())
}

/// The motor with its scaled maps (speed in rad/s, torque in N m).
#[derive(Debug, Clone)]
pub struct Motor {
    max_torque: Table1,
    efficiency: Table2,
    max_speed_rad_s: f64,
    min_efficiency: f64,
    /// Rotor inertia, kg m^2.
    pub inertia_kgm2: f64,
}

/// What the motor does in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorOutput {
    /// Shaft torque delivered, N m (motoring > 0).
    pub torque_nm: f64,
    /// DC electrical power drawn, W (generating < 0).
    pub electric_power_w: f64,
}

impl Motor {
    /// Builds the scaled maps.
    pub fn new(p: &MotorParams, eff: &Grid, max_torque: &Curve) -> Result<Self, ConfigError> {
        let ws = p.speed_scale * RAD_S_PER_RPM;
        let max_torque = Table1::new(
            "speed_rad_s",
            max_torque.x.iter().map(|v| v * ws).collect(),
            "max_torque_nm",
            max_torque.y.iter().map(|v| v * p.torque_scale).collect(),
        )
        .map_err(|source| ConfigError::Table {
            file: max_torque.file.clone(),
            source,
        })?;
        let efficiency = Table2::new(
            "speed_rad_s",
            eff.rows.iter().map(|v| v * ws).collect(),
            "torque_nm",
            eff.cols.iter().map(|v| v * p.torque_scale).collect(),
            "efficiency",
            eff.values.clone(),
        )
        .map_err(|source| ConfigError::Table {
            file: eff.file.clone(),
            source,
        })?;
        Ok(Self {
            max_torque,
            efficiency,
            max_speed_rad_s: p.max_speed_rpm * RAD_S_PER_RPM,
            min_efficiency: p.min_efficiency,
            inertia_kgm2: p.inertia_kgm2,
        })
    }

    /// Motoring torque limit at speed w, N m (>= 0); the generating limit is its negative.
    #[inline]
    pub fn max_torque_nm(&self, speed_rad_s: f64) -> f64 {
        let w = speed_rad_s.abs();
        if w > self.max_speed_rad_s {
            0.0
        } else {
            self.max_torque.eval(w)
        }
    }

    /// Efficiency at (w, T), -.
    #[inline]
    pub fn efficiency(&self, speed_rad_s: f64, torque_nm: f64) -> f64 {
        self.efficiency
            .eval(speed_rad_s.abs(), torque_nm)
            .max(self.min_efficiency)
    }

    /// DC power for shaft torque T at speed w, W.
    #[inline]
    pub fn electric_power_w(&self, speed_rad_s: f64, torque_nm: f64) -> f64 {
        let mech = torque_nm * speed_rad_s;
        let eta = self.efficiency(speed_rad_s, torque_nm);
        if mech >= 0.0 {
            mech / eta
        } else {
            mech * eta
        }
    }

    /// Limits the commanded torque and returns torque and DC power.
    #[inline]
    pub fn step(&self, torque_cmd_nm: f64, speed_rad_s: f64) -> MotorOutput {
        let lim = self.max_torque_nm(speed_rad_s);
        let t = torque_cmd_nm.clamp(-lim, lim);
        MotorOutput {
            torque_nm: t,
            electric_power_w: self.electric_power_w(speed_rad_s, t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motor() -> Motor {
        let c = crate::config::PlantConfig::builtin().unwrap();
        Motor::new(&c.plant.motor, &c.motor_efficiency, &c.motor_max_torque).unwrap()
    }

    #[test]
    fn torque_limit_is_205_nm_to_1400_rpm_and_about_30_kw_beyond() {
        let m = motor();
        assert!((m.max_torque_nm(1000.0 * RAD_S_PER_RPM) - 205.0).abs() < 0.01);
        assert!((m.max_torque_nm(1399.0 * RAD_S_PER_RPM) - 205.0).abs() < 0.01);
        let w = 3000.0 * RAD_S_PER_RPM;
        let p = m.max_torque_nm(w) * w;
        assert!((p - 30_000.0).abs() < 1500.0, "{p}");
        assert_eq!(m.max_torque_nm(9000.0 * RAD_S_PER_RPM), 0.0);
    }

    #[test]
    fn motoring_draws_more_and_generating_returns_less_than_shaft_power() {
        let m = motor();
        let w = 2000.0 * RAD_S_PER_RPM;
        let up = m.step(100.0, w);
        let down = m.step(-100.0, w);
        assert!(up.electric_power_w > 100.0 * w);
        assert!(down.electric_power_w > -100.0 * w && down.electric_power_w < 0.0);
    }

    #[test]
    fn efficiency_at_a_scaled_grid_node_equals_the_source_map() {
        let m = motor();
        // Source node: 3000 rpm, 65 N m -> 0.9120.
        let w = 3000.0 * 1.489362 * RAD_S_PER_RPM;
        let t = 65.0 * 0.672131;
        assert!((m.efficiency(w, t) - 0.9120).abs() < 1e-9);
    }
}
