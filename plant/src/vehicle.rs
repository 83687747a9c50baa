//! Vehicle and road: mass, road load, friction brakes, tyre and final drive.
//!
//! Longitudinal balance (paper Sec. 4.1.6):
//! (m + J_w / r^2) dv/dt = F_drive - F_roll - F_aero - F_grade - F_brake, with
//! F_roll = C_rr m g cos(theta), F_aero = 0.5 rho C_d A v |v|, F_grade = m g sin(theta),
//! theta = atan(grade). Symbols: m vehicle test mass (kg), J_w wheel inertia (kg m^2), r tyre
//! rolling radius (m), v speed (m/s), rho air density (kg/m^3), C_d drag coefficient, A frontal
//! area (m^2), C_rr rolling-resistance coefficient, g gravity (m/s^2).
//! The transmission output shaft turns at w_out = N_f v / r (N_f final drive). The drivetrain
//! works at that shaft: the vehicle reflects J_out = (m r^2 + J_w) / N_f^2 there, aero and grade
//! as smooth torques, and rolling resistance plus friction brakes as a Coulomb friction to ground
//! (it holds the car at rest and cannot push it backwards).

use serde::Deserialize;

use crate::config::{Check, ConfigError};

/// Vehicle parameters (`[vehicle]` in plant.toml).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Test mass, kg.
    pub mass_kg: f64,
    /// Aerodynamic drag coefficient, -.
    pub drag_coefficient: f64,
    /// Frontal area, m^2.
    pub frontal_area_m2: f64,
    /// Rolling-resistance coefficient, -.
    pub rolling_resistance_coefficient: f64,
    /// Air density, kg/m^3.
    pub air_density_kg_m3: f64,
    /// Gravity, m/s^2.
    pub gravity_m_s2: f64,
    /// Tyre rolling radius, m.
    pub tyre_radius_m: f64,
    /// Final drive ratio N_f, -.
    pub final_drive_ratio: f64,
    /// Rotational inertia of all wheels (with tyres, rotors, half shafts), kg m^2.
    pub wheel_inertia_kgm2: f64,
    /// Largest friction brake torque, summed over the wheels, N m.
    pub max_friction_brake_torque_nm: f64,
    /// Steepest road grade a cycle may ask for, up or down, % (rise over run x 100).
    pub max_grade_pct: f64,
}

impl VehicleParams {
    pub(crate) fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Check::new(file, "vehicle");
        c.positive("mass_kg", self.mass_kg)?;
        c.positive("drag_coefficient", self.drag_coefficient)?;
        c.positive("frontal_area_m2", self.frontal_area_m2)?;
        c.within(
            "rolling_resistance_coefficient",
            self.rolling_resistance_coefficient,
            0.0,
            0.1,
        )?;
        c.positive("air_density_kg_m3", self.air_density_kg_m3)?;
        c.positive("gravity_m_s2", self.gravity_m_s2)?;
        c.positive("tyre_radius_m", self.tyre_radius_m)?;
        c.positive("final_drive_ratio", self.final_drive_ratio)?;
        c.non_negative("wheel_inertia_kgm2", self.wheel_inertia_kgm2)?;
        c.non_negative(
            "max_friction_brake_torque_nm",
            self.max_friction_brake_torque_nm,
        )?;
        c.within("max_grade_pct", self.max_grade_pct, 0.0, 100.0)
    }

    /// Vehicle inertia reflected to the transmission output shaft, kg m^2.
    pub fn output_inertia_kgm2(&self) -> f64 {
        (self.mass_kg * self.tyre_radius_m * self.tyre_radius_m + self.wheel_inertia_kgm2)
            / (self.final_drive_ratio * self.final_drive_ratio)
    }

    /// Equivalent translating mass m + J_w / r^2, kg.
    pub fn equivalent_mass_kg(&self) -> f64 {
        self.mass_kg + self.wheel_inertia_kgm2 / (self.tyre_radius_m * self.tyre_radius_m)
    }

    /// Vehicle speed from output shaft speed, m/s.
    #[inline]
    pub fn speed_mps(&self, output_speed_rad_s: f64) -> f64 {
        output_speed_rad_s * self.tyre_radius_m / self.final_drive_ratio
    }

    /// Output shaft speed from vehicle speed, rad/s.
    #[inline]
    pub fn output_speed_rad_s(&self, speed_mps: f64) -> f64 {
        speed_mps * self.final_drive_ratio / self.tyre_radius_m
    }

    /// The road's forces at speed v and grade (rise/run).
    #[inline]
    pub fn road_load(&self, speed_mps: f64, grade: f64) -> RoadLoad {
        // cos(atan(g)) = 1 / sqrt(1 + g^2), sin(atan(g)) = g / sqrt(1 + g^2).
        let (cos, sin) = if grade == 0.0 {
            (1.0, 0.0)
        } else {
            let h = (1.0 + grade * grade).sqrt();
            (1.0 / h, grade / h)
        };
        let mg = self.mass_kg * self.gravity_m_s2;
        RoadLoad {
            rolling_n: self.rolling_resistance_coefficient * mg * cos,
            aero_n: 0.5
                * self.air_density_kg_m3
                * self.drag_coefficient
                * self.frontal_area_m2
                * speed_mps
                * speed_mps.abs(),
            grade_n: mg * sin,
        }
    }

    /// Converts a force at the tyre to a torque at the transmission output shaft, N m.
    #[inline]
    pub fn force_to_output_torque(&self, force_n: f64) -> f64 {
        force_n * self.tyre_radius_m / self.final_drive_ratio
    }
}

/// Road forces at the tyre contact, N. `rolling_n` is a magnitude (it opposes motion);
/// `aero_n` and `grade_n` are signed, positive against forward motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadLoad {
    /// Rolling resistance magnitude.
    pub rolling_n: f64,
    /// Aerodynamic drag, sign of v.
    pub aero_n: f64,
    /// Grade force, positive uphill.
    pub grade_n: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> VehicleParams {
        crate::config::PlantConfig::builtin().unwrap().plant.vehicle
    }

    #[test]
    fn road_load_at_100_kmh_is_the_textbook_sum() {
        let p = params();
        let v = 100.0 / 3.6;
        let r = p.road_load(v, 0.0);
        let aero = 0.5 * 1.2 * 0.25 * 2.25 * v * v;
        assert!((r.aero_n - aero).abs() < 1e-9);
        assert!((r.rolling_n - 0.009 * 1704.0 * 9.81).abs() < 1e-9);
        assert_eq!(r.grade_n, 0.0);
    }

    #[test]
    fn grade_force_is_mg_sin_theta() {
        let p = params();
        let r = p.road_load(0.0, 0.1);
        let theta = 0.1f64.atan();
        assert!((r.grade_n - 1704.0 * 9.81 * theta.sin()).abs() < 1e-9);
        assert!((r.rolling_n - 0.009 * 1704.0 * 9.81 * theta.cos()).abs() < 1e-9);
    }

    #[test]
    fn output_speed_and_vehicle_speed_are_inverse() {
        let p = params();
        let w = p.output_speed_rad_s(12.5);
        assert!((p.speed_mps(w) - 12.5).abs() < 1e-12);
    }
}
