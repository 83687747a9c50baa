//! The test bench's driver: follows the drive cycle with feedforward plus PI and outputs the
//! accelerator and brake pedal positions in [0, 1].
//!
//! u = u_ff + K_p e + K_i integral(e) dt, with e = v*(t) - v (m/s) and
//! u_ff = [m_eq (v*(t + t_p) - v) / t_a + F_road(v*)] / F_full, where v* is the cycle speed, t_p
//! the preview time, t_a the time over which the driver means to close the gap, m_eq the
//! equivalent mass and F_road the road load at the target speed. u > 0 is the accelerator
//! (scaled by F_full,accel), u < 0 the brake (scaled by F_full,brake). The integral part is
//! bounded (anti-windup). With a zero target at rest the driver holds the brake.

use serde::Deserialize;

use crate::config::{Check, ConfigError};
use crate::cycle::Cycle;
use crate::vehicle::VehicleParams;

/// Driver parameters (`[driver]` in plant.toml).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverParams {
    /// Preview on the trace, s.
    pub preview_s: f64,
    /// Time over which the feedforward closes the speed gap, s.
    pub accel_gain_s: f64,
    /// Tyre force the driver expects at full accelerator, N.
    pub full_accel_force_n: f64,
    /// Tyre force the driver expects at full brake, N.
    pub full_brake_force_n: f64,
    /// Proportional gain, pedal per m/s.
    pub kp_per_mps: f64,
    /// Integral gain, pedal per m.
    pub ki_per_m: f64,
    /// Bound on the integral part, pedal units.
    pub integrator_limit: f64,
    /// Speed below which the car counts as stopped, m/s.
    pub standstill_speed_mps: f64,
    /// Brake pedal held at rest with a zero target, 0..1.
    pub standstill_brake_pedal: f64,
}

impl DriverParams {
    pub(crate) fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Check::new(file, "driver");
        c.non_negative("preview_s", self.preview_s)?;
        c.positive("accel_gain_s", self.accel_gain_s)?;
        c.positive("full_accel_force_n", self.full_accel_force_n)?;
        c.positive("full_brake_force_n", self.full_brake_force_n)?;
        c.non_negative("kp_per_mps", self.kp_per_mps)?;
        c.non_negative("ki_per_m", self.ki_per_m)?;
        c.within("integrator_limit", self.integrator_limit, 0.0, 1.0)?;
        c.non_negative("standstill_speed_mps", self.standstill_speed_mps)?;
        c.within(
            "standstill_brake_pedal",
            self.standstill_brake_pedal,
            0.0,
            1.0,
        )
    }
}

/// Driver state for one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriverState {
    /// Integral part of the pedal command, pedal units.
    pub integral: f64,
    /// Accelerator pedal, 0..1.
    pub accel_pedal: f64,
    /// Brake pedal, 0..1.
    pub brake_pedal: f64,
    /// Target speed now, m/s.
    pub target_speed_mps: f64,
    /// Cycle search hints for now and for the preview.
    pub cursor: [usize; 2],
}

/// The cycle-following driver.
#[derive(Debug, Clone)]
pub struct Driver {
    p: DriverParams,
    equivalent_mass_kg: f64,
    vehicle: VehicleParams,
}

impl Driver {
    /// A driver for this vehicle.
    pub fn new(p: &DriverParams, vehicle: &VehicleParams) -> Self {
        Self {
            p: p.clone(),
            equivalent_mass_kg: vehicle.equivalent_mass_kg(),
            vehicle: vehicle.clone(),
        }
    }

    /// Pedals at time t for vehicle speed v; advances the integral by dt.
    pub fn step(&self, s: &mut DriverState, cycle: &Cycle, t_s: f64, speed_mps: f64, dt_s: f64) {
        let p = &self.p;
        let target = cycle.speed_at_mps_from(&mut s.cursor[0], t_s);
        let preview = cycle.speed_at_mps_from(&mut s.cursor[1], t_s + p.preview_s);
        s.target_speed_mps = target;
        if target <= 0.0 && preview <= 0.0 && speed_mps.abs() <= p.standstill_speed_mps {
            s.integral = 0.0;
            s.accel_pedal = 0.0;
            s.brake_pedal = p.standstill_brake_pedal;
            return;
        }
        let grade = cycle.grade_at(t_s);
        let road = self.vehicle.road_load(target, grade);
        let road_n = road.aero_n + road.grade_n + road.rolling_n * target.signum();
        let force_n = self.equivalent_mass_kg * (preview - speed_mps) / p.accel_gain_s + road_n;
        let ff = if force_n >= 0.0 {
            force_n / p.full_accel_force_n
        } else {
            force_n / p.full_brake_force_n
        };
        let e = target - speed_mps;
        let lim = p.integrator_limit;
        s.integral = (s.integral + p.ki_per_m * e * dt_s).clamp(-lim, lim);
        let u = ff + p.kp_per_mps * e + s.integral;
        if u >= 0.0 {
            s.accel_pedal = u.min(1.0);
            s.brake_pedal = 0.0;
        } else {
            s.accel_pedal = 0.0;
            s.brake_pedal = (-u).min(1.0);
        }
    }
}
