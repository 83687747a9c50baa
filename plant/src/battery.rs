//! High-voltage battery: internal-resistance model (paper Sec. 4.1.2).
//!
//! Terminal voltage U = E(SOC) - i R(SOC); for a terminal power P (W, discharge > 0) the current
//! is the smaller root of R i^2 - E i + P = 0: i = (E - sqrt(E^2 - 4 R P)) / (2 R). SOC follows
//! d SOC / dt = -i / (3600 Q) with Q the capacity in Ah. E is the open-circuit voltage (V) and R
//! the internal resistance (ohm), both tables over SOC. Power limits: discharge
//! min(P_dis,max, U_min (E - U_min) / R) and zero at SOC_min; charge
//! min(P_chg,max, U_max (U_max - E) / R) and zero at SOC_max. Chemical power E i, loss i^2 R.

use serde::Deserialize;

use crate::config::{Check, ConfigError};
use hil_common::table::Table1;

// Seconds per hour (Ah to As).
use hil_common::units::S_PER_H;

/// Battery parameters (`[battery]` in plant.toml).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatteryParams {
    /// Capacity, Ah.
    pub capacity_ah: f64,
    /// SOC at the start of a run, 0..1.
    pub soc_initial: f64,
    /// SOC below which no discharge is allowed.
    pub soc_min: f64,
    /// SOC above which no charge is allowed.
    pub soc_max: f64,
    /// SOC breakpoints of the tables, strictly increasing.
    pub soc_breakpoints: Vec<f64>,
    /// Open-circuit voltage at the breakpoints, V.
    pub ocv_v: Vec<f64>,
    /// Internal resistance at the breakpoints, ohm.
    pub internal_resistance_ohm: Vec<f64>,
    /// Discharge power limit, W.
    pub max_discharge_power_w: f64,
    /// Charge power limit, W.
    pub max_charge_power_w: f64,
    /// Lowest terminal voltage, V.
    pub min_voltage_v: f64,
    /// Highest terminal voltage, V.
    pub max_voltage_v: f64,
}

impl BatteryParams {
    pub(crate) fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Check::new(file, "battery");
        c.positive("capacity_ah", self.capacity_ah)?;
        c.within("soc_initial", self.soc_initial, 0.0, 1.0)?;
        c.within("soc_min", self.soc_min, 0.0, 1.0)?;
        c.within("soc_max", self.soc_max, self.soc_min, 1.0)?;
        c.positive("max_discharge_power_w", self.max_discharge_power_w)?;
        c.positive("max_charge_power_w", self.max_charge_power_w)?;
        c.positive("min_voltage_v", self.min_voltage_v)?;
        c.within(
            "max_voltage_v",
            self.max_voltage_v,
            self.min_voltage_v,
            f64::MAX,
        )?;
        for (i, &v) in self.ocv_v.iter().enumerate() {
            c.positive(&format!("ocv_v[{i}]"), v)?;
        }
        for (i, &v) in self.internal_resistance_ohm.iter().enumerate() {
            c.positive(&format!("internal_resistance_ohm[{i}]"), v)?;
        }
        self.tables(file).map(|_| ())
    }

    fn tables(&self, file: &str) -> Result<(Table1, Table1), ConfigError> {
        let c = Check::new(file, "battery");
        let ocv = c.table(
            "ocv_v",
            Table1::new(
                "soc_breakpoints",
                self.soc_breakpoints.clone(),
                "ocv_v",
                self.ocv_v.clone(),
            ),
        )?;
        let r = c.table(
            "internal_resistance_ohm",
            Table1::new(
                "soc_breakpoints",
                self.soc_breakpoints.clone(),
                "internal_resistance_ohm",
                self.internal_resistance_ohm.clone(),
            ),
        )?;
        Ok((ocv, r))
    }
}

/// Battery state for one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BatteryState {
    /// State of charge, 0..1.
    pub soc: f64,
    /// Terminal voltage over the last step, V.
    pub voltage_v: f64,
    /// Current over the last step, A (discharge > 0).
    pub current_a: f64,
}

/// What the battery did in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BatteryOutput {
    /// Terminal power delivered, W.
    pub terminal_power_w: f64,
    /// Chemical power E i, W.
    pub chemical_power_w: f64,
    /// Ohmic loss i^2 R, W.
    pub loss_w: f64,
}

/// The battery model.
#[derive(Debug, Clone)]
pub struct Battery {
    ocv: Table1,
    resistance: Table1,
    capacity_as: f64,
    p: BatteryParams,
}

impl Battery {
    /// Builds the tables. The parameters must have been validated.
    pub fn new(p: &BatteryParams) -> Result<Self, ConfigError> {
        let (ocv, resistance) = p.tables("battery")?;
        Ok(Self {
            ocv,
            resistance,
            capacity_as: p.capacity_ah * S_PER_H,
            p: p.clone(),
        })
    }

    /// The initial state.
    pub fn initial_state(&self) -> BatteryState {
        let soc = self.p.soc_initial;
        BatteryState {
            soc,
            voltage_v: self.ocv.eval(soc),
            current_a: 0.0,
        }
    }

    /// Open-circuit voltage at SOC, V.
    #[inline]
    pub fn ocv_v(&self, soc: f64) -> f64 {
        self.ocv.eval(soc)
    }

    /// Internal resistance at SOC, ohm.
    #[inline]
    pub fn resistance_ohm(&self, soc: f64) -> f64 {
        self.resistance.eval(soc)
    }

    /// Open-circuit voltage and internal resistance at SOC, (V, ohm).
    #[inline]
    pub fn ocv_and_resistance(&self, soc: f64) -> (f64, f64) {
        (self.ocv.eval(soc), self.resistance.eval(soc))
    }

    /// Power the battery can deliver now, W (>= 0).
    #[inline]
    pub fn max_discharge_w(&self, soc: f64) -> f64 {
        let (e, r) = self.ocv_and_resistance(soc);
        self.max_discharge_at_w(soc, e, r)
    }

    /// Discharge limit for a known E and R, W.
    #[inline]
    pub fn max_discharge_at_w(&self, soc: f64, e: f64, r: f64) -> f64 {
        if soc <= self.p.soc_min {
            return 0.0;
        }
        let umin = self.p.min_voltage_v;
        let by_voltage = (umin * (e - umin) / r).max(0.0);
        self.p.max_discharge_power_w.min(by_voltage)
    }

    /// Power the battery can accept now, W (>= 0).
    #[inline]
    pub fn max_charge_w(&self, soc: f64) -> f64 {
        let (e, r) = self.ocv_and_resistance(soc);
        self.max_charge_at_w(soc, e, r)
    }

    /// Charge limit for a known E and R, W.
    #[inline]
    pub fn max_charge_at_w(&self, soc: f64, e: f64, r: f64) -> f64 {
        if soc >= self.p.soc_max {
            return 0.0;
        }
        let umax = self.p.max_voltage_v;
        let by_voltage = (umax * (umax - e) / r).max(0.0);
        self.p.max_charge_power_w.min(by_voltage)
    }

    /// Current for terminal power P at SOC: i = (E - sqrt(E^2 - 4 R P)) / (2 R). P above the
    /// matched-load maximum E^2 / (4 R) is clamped to it.
    #[inline]
    pub fn current_a(&self, soc: f64, power_w: f64) -> f64 {
        let (e, r) = self.ocv_and_resistance(soc);
        Self::current_at_a(e, r, power_w)
    }

    #[inline]
    fn current_at_a(e: f64, r: f64, power_w: f64) -> f64 {
        let disc = (e * e - 4.0 * r * power_w).max(0.0);
        (e - disc.sqrt()) / (2.0 * r)
    }

    /// Delivers terminal power P for dt and updates SOC, voltage and current.
    #[inline]
    pub fn step(&self, s: &mut BatteryState, power_w: f64, dt_s: f64) -> BatteryOutput {
        let (e, r) = self.ocv_and_resistance(s.soc);
        self.step_at(s, power_w, dt_s, e, r)
    }

    /// [`Battery::step`] with E and R already evaluated at the state's SOC.
    #[inline]
    pub fn step_at(
        &self,
        s: &mut BatteryState,
        power_w: f64,
        dt_s: f64,
        e: f64,
        r: f64,
    ) -> BatteryOutput {
        let i = Self::current_at_a(e, r, power_w);
        s.current_a = i;
        s.voltage_v = e - i * r;
        s.soc -= i * dt_s / self.capacity_as;
        BatteryOutput {
            terminal_power_w: s.voltage_v * i,
            chemical_power_w: e * i,
            loss_w: i * i * r,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat_params() -> BatteryParams {
        BatteryParams {
            capacity_ah: 5.2,
            soc_initial: 0.8,
            soc_min: 0.0,
            soc_max: 1.0,
            soc_breakpoints: vec![0.0, 1.0],
            ocv_v: vec![270.0, 270.0],
            internal_resistance_ohm: vec![0.2, 0.2],
            max_discharge_power_w: 40_000.0,
            max_charge_power_w: 40_000.0,
            min_voltage_v: 200.0,
            max_voltage_v: 300.0,
        }
    }

    #[test]
    fn soc_after_constant_power_discharge_matches_the_closed_form() {
        // Constant E and R: i = (E - sqrt(E^2 - 4 R P)) / 2R is constant and
        // SOC(t) = SOC0 - i t / (3600 Q).
        let p = flat_params();
        let b = Battery::new(&p).unwrap();
        let mut s = b.initial_state();
        let power = 10_000.0;
        let dt = 1e-3;
        let n = 600_000; // 600 s
        for _ in 0..n {
            b.step(&mut s, power, dt);
        }
        let (e, r): (f64, f64) = (270.0, 0.2);
        let i = (e - (e * e - 4.0 * r * power).sqrt()) / (2.0 * r);
        let soc = 0.8 - i * 600.0 / (3600.0 * 5.2);
        assert!((s.soc - soc).abs() < 1e-9, "{} vs {}", s.soc, soc);
        assert!((s.voltage_v * s.current_a - power).abs() < 1e-6);
    }

    #[test]
    fn power_balance_chemical_equals_terminal_plus_loss() {
        let b =
            Battery::new(&crate::config::PlantConfig::builtin().unwrap().plant.battery).unwrap();
        let mut s = b.initial_state();
        for p in [20_000.0, -15_000.0, 0.0] {
            let o = b.step(&mut s, p, 1e-3);
            assert!((o.chemical_power_w - o.terminal_power_w - o.loss_w).abs() < 1e-6);
            assert!((o.terminal_power_w - p).abs() < 1e-6);
        }
    }

    #[test]
    fn limits_vanish_at_the_soc_bounds() {
        let mut p = flat_params();
        p.soc_min = 0.3;
        p.soc_max = 0.7;
        let b = Battery::new(&p).unwrap();
        assert_eq!(b.max_discharge_w(0.3), 0.0);
        assert_eq!(b.max_charge_w(0.7), 0.0);
        assert!(b.max_discharge_w(0.5) > 0.0 && b.max_charge_w(0.5) > 0.0);
    }
}
