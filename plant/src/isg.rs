//! Integrated starter-generator (ISG): the belt-driven machine that cranks the engine for the
//! EV to HEV change (paper Sec. 2.1).
//!
//! Torque at the crankshaft |T_isg| <= min(T_max, P_max / |w_e|); electrical power
//! P_el = T w / eta when motoring (T w >= 0), T w eta when generating. T_max, P_max and eta are
//! given at the crank (belt ratio folded in); the rotor inertia reflected through the belt adds
//! to the engine shaft.

use serde::Deserialize;

use crate::config::{Check, ConfigError};

/// ISG parameters (`[isg]` in plant.toml).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IsgParams {
    /// Power limit, W.
    pub max_power_w: f64,
    /// Torque limit at the crank, N m.
    pub max_torque_nm: f64,
    /// Machine + inverter efficiency, -.
    pub efficiency: f64,
    /// Rotor inertia reflected to the crank, kg m^2.
    pub inertia_kgm2: f64,
}

impl IsgParams {
    pub(crate) fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Check::new(file, "isg");
        c.positive("max_power_w", self.max_power_w)?;
        c.positive("max_torque_nm", self.max_torque_nm)?;
        c.efficiency("efficiency", self.efficiency)?;
        c.non_negative("inertia_kgm2", self.inertia_kgm2)
    }
}

/// What the ISG does in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IsgOutput {
    /// Torque at the crank, N m.
    pub torque_nm: f64,
    /// Electrical power drawn, W (generating < 0).
    pub electric_power_w: f64,
}

/// The starter-generator.
#[derive(Debug, Clone)]
pub struct Isg {
    p: IsgParams,
}

impl Isg {
    /// The machine.
    pub fn new(p: &IsgParams) -> Self {
        Self { p: p.clone() }
    }

    /// Reflected inertia, kg m^2.
    pub fn inertia_kgm2(&self) -> f64 {
        self.p.inertia_kgm2
    }

    /// Torque limit at crank speed w, N m.
    #[inline]
    pub fn max_torque_nm(&self, speed_rad_s: f64) -> f64 {
        let w = speed_rad_s.abs();
        if w * self.p.max_torque_nm > self.p.max_power_w {
            self.p.max_power_w / w
        } else {
            self.p.max_torque_nm
        }
    }

    /// Limits the command and returns torque and power.
    #[inline]
    pub fn step(&self, torque_cmd_nm: f64, speed_rad_s: f64) -> IsgOutput {
        let lim = self.max_torque_nm(speed_rad_s);
        let t = torque_cmd_nm.clamp(-lim, lim);
        let mech = t * speed_rad_s;
        let electric_power_w = if mech >= 0.0 {
            mech / self.p.efficiency
        } else {
            mech * self.p.efficiency
        };
        IsgOutput {
            torque_nm: t,
            electric_power_w,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torque_is_limited_by_torque_then_power() {
        let isg = Isg::new(&IsgParams {
            max_power_w: 8500.0,
            max_torque_nm: 60.0,
            efficiency: 0.85,
            inertia_kgm2: 0.01,
        });
        assert_eq!(isg.step(100.0, 10.0).torque_nm, 60.0);
        let o = isg.step(100.0, 300.0);
        assert!((o.torque_nm * 300.0 - 8500.0).abs() < 1e-9);
        assert!((o.electric_power_w - 8500.0 / 0.85).abs() < 1e-9);
        assert!(isg.step(-30.0, 200.0).electric_power_w > -30.0 * 200.0);
    }
}
