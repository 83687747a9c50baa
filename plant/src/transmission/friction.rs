//! Wet multi-plate friction elements (brakes, clutches, the mode clutch) and the regulator limits
//! the line-pressure map is bounded by.
//!
//! Capacity (paper eqs. 3-4, TARGET_HEV.md):
//!
//! `T_max(P) = C_i * max(P - Pkiss, 0)`, `C_i = mu * R_eff * A * n` (N m / Pa),
//! `R_eff = 2 (Ro^3 - Ri^3) / (3 (Ro^2 - Ri^2))` (m, uniform pressure over an annulus),
//! `Pkiss = Fs / A` (Pa, paper eq. 11),
//!
//! with mu the friction coefficient in ATF (-), Ri, Ro the inner and outer friction radii (m),
//! A the piston area (m^2), n the number of friction surfaces (-) and Fs the return-spring force
//! (N) that the piston must overcome before the plates touch.

use serde::Deserialize;

use super::GearTrainError;

use hil_common::units::{M2_PER_CM2, M_PER_MM, PA_PER_BAR};

/// What an element ties together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ElementKind {
    /// Ties one shaft to the housing.
    Brake,
    /// Ties two shafts together.
    Clutch,
}

/// Friction geometry as written in the configuration.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrictionGeometry {
    /// Friction coefficient of the plates in ATF, dimensionless.
    pub friction_coefficient: f64,
    /// Inner radius of the friction annulus, mm.
    pub inner_radius_mm: f64,
    /// Outer radius of the friction annulus, mm.
    pub outer_radius_mm: f64,
    /// Apply-piston area, cm^2.
    pub piston_area_cm2: f64,
    /// Number of friction surfaces (two per friction plate).
    pub friction_surfaces: i64,
    /// Return-spring force at the kiss point, N.
    pub return_spring_force_n: f64,
}

/// A friction element with its capacity precomputed.
#[derive(Debug, Clone, PartialEq)]
pub struct FrictionElement {
    /// Name as in the configuration (UD, LR, 26, OD, 35R, MODE).
    pub name: String,
    /// Brake or clutch.
    pub kind: ElementKind,
    /// Shaft indices: one for a brake, two for a clutch (torque reported on the first), none for
    /// the mode clutch, which sits outside the gear train between engine and input.
    pub shafts: Vec<usize>,
    /// Friction coefficient, dimensionless.
    pub friction_coefficient: f64,
    /// Inner friction radius, m.
    pub inner_radius_m: f64,
    /// Outer friction radius, m.
    pub outer_radius_m: f64,
    /// Effective radius `2 (Ro^3 - Ri^3) / (3 (Ro^2 - Ri^2))`, m.
    pub effective_radius_m: f64,
    /// Piston area, m^2.
    pub area_m2: f64,
    /// Number of friction surfaces.
    pub friction_surfaces: u32,
    /// Return-spring force, N.
    pub return_spring_force_n: f64,
    /// Capacity coefficient `C_i = mu * R_eff * A * n`, N m per Pa above the kiss point.
    pub capacity_nm_per_pa: f64,
    /// Kiss-point pressure `Fs / A`, Pa.
    pub kiss_pressure_pa: f64,
}

impl FrictionElement {
    /// Builds and validates an element; `key` is the configuration path used in errors.
    pub fn new(
        name: &str,
        kind: ElementKind,
        shafts: Vec<usize>,
        g: &FrictionGeometry,
        origin: &str,
        key: &str,
    ) -> Result<Self, GearTrainError> {
        let bad = |field: &str, value: String, reason: &str| GearTrainError::Invalid {
            origin: origin.to_string(),
            key: format!("{key}.{field}"),
            value,
            reason: reason.to_string(),
        };
        let finite_pos = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, v.to_string(), "must be finite and > 0"))
            }
        };
        if !(g.friction_coefficient.is_finite()
            && g.friction_coefficient > 0.0
            && g.friction_coefficient < 1.0)
        {
            return Err(bad(
                "friction_coefficient",
                g.friction_coefficient.to_string(),
                "must be finite and in (0, 1)",
            ));
        }
        finite_pos("inner_radius_mm", g.inner_radius_mm)?;
        finite_pos("outer_radius_mm", g.outer_radius_mm)?;
        if g.outer_radius_mm <= g.inner_radius_mm {
            return Err(bad(
                "outer_radius_mm",
                g.outer_radius_mm.to_string(),
                &format!(
                    "must be larger than inner_radius_mm = {}",
                    g.inner_radius_mm
                ),
            ));
        }
        finite_pos("piston_area_cm2", g.piston_area_cm2)?;
        if g.friction_surfaces < 1 || g.friction_surfaces > 64 {
            return Err(bad(
                "friction_surfaces",
                g.friction_surfaces.to_string(),
                "must be an integer in 1..=64",
            ));
        }
        if !(g.return_spring_force_n.is_finite() && g.return_spring_force_n >= 0.0) {
            return Err(bad(
                "return_spring_force_n",
                g.return_spring_force_n.to_string(),
                "must be finite and >= 0",
            ));
        }
        let ri = g.inner_radius_mm * M_PER_MM;
        let ro = g.outer_radius_mm * M_PER_MM;
        let area = g.piston_area_cm2 * M2_PER_CM2;
        let n = g.friction_surfaces as u32;
        let r_eff = effective_radius_m(ri, ro);
        Ok(Self {
            name: name.to_string(),
            kind,
            shafts,
            friction_coefficient: g.friction_coefficient,
            inner_radius_m: ri,
            outer_radius_m: ro,
            effective_radius_m: r_eff,
            area_m2: area,
            friction_surfaces: n,
            return_spring_force_n: g.return_spring_force_n,
            capacity_nm_per_pa: g.friction_coefficient * r_eff * area * f64::from(n),
            kiss_pressure_pa: g.return_spring_force_n / area,
        })
    }

    /// Torque capacity at apply pressure `pressure_pa`: `C_i * max(P - Pkiss, 0)`, N m. No alloc.
    #[inline]
    pub fn capacity_nm(&self, pressure_pa: f64) -> f64 {
        self.capacity_nm_per_pa * (pressure_pa - self.kiss_pressure_pa).max(0.0)
    }

    /// Apply pressure needed to hold `torque_nm` (sign ignored): `|T| / C_i + Pkiss`, Pa.
    #[inline]
    pub fn pressure_for_torque_pa(&self, torque_nm: f64) -> f64 {
        torque_nm.abs() / self.capacity_nm_per_pa + self.kiss_pressure_pa
    }
}

/// Effective friction radius of a uniformly loaded annulus, m.
pub fn effective_radius_m(inner_m: f64, outer_m: f64) -> f64 {
    2.0 * (outer_m.powi(3) - inner_m.powi(3)) / (3.0 * (outer_m.powi(2) - inner_m.powi(2)))
}

/// Line-pressure limits of the regulator, read from the `[regulator]` table of hydraulics.toml.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegulatorLimits {
    /// Regulator floor Pinit (lowest controllable line pressure), Pa.
    pub p_init_pa: f64,
    /// Maximum line pressure Pmax (zero solenoid current), Pa.
    pub p_max_pa: f64,
    /// Line-pressure hysteresis of the LCSV, Phys, Pa.
    pub hysteresis_pa: f64,
}

impl RegulatorLimits {
    /// The built-in hydraulics configuration's limits.
    pub fn builtin() -> Result<Self, GearTrainError> {
        Self::from_toml_str(
            include_str!("../../config/hydraulics.toml"),
            "plant/config/hydraulics.toml",
        )
    }

    /// Reads `p_init_bar`, `p_max_bar` and `hysteresis_bar` from the `[regulator]` table. The
    /// rest of the file (and other keys of that table) belong to the hydraulics model, which
    /// validates them itself.
    pub fn from_toml_str(s: &str, origin: &str) -> Result<Self, GearTrainError> {
        let doc: toml::Table = toml::from_str(s).map_err(|e| GearTrainError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        let missing = |key: &str| GearTrainError::Invalid {
            origin: origin.to_string(),
            key: key.to_string(),
            value: "(missing)".to_string(),
            reason: "required: a number in bar".to_string(),
        };
        let reg = doc
            .get("regulator")
            .and_then(|v| v.as_table())
            .ok_or_else(|| missing("regulator"))?;
        let get = |k: &str| -> Result<f64, GearTrainError> {
            let key = format!("regulator.{k}");
            let v = reg.get(k).ok_or_else(|| missing(&key))?;
            let x = v
                .as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .ok_or_else(|| GearTrainError::Invalid {
                    origin: origin.to_string(),
                    key: key.clone(),
                    value: v.to_string(),
                    reason: "must be a number in bar".to_string(),
                })?;
            if !(x.is_finite() && x >= 0.0) {
                return Err(GearTrainError::Invalid {
                    origin: origin.to_string(),
                    key,
                    value: x.to_string(),
                    reason: "must be finite and >= 0".to_string(),
                });
            }
            Ok(x * PA_PER_BAR)
        };
        let lim = Self {
            p_init_pa: get("p_init_bar")?,
            p_max_pa: get("p_max_bar")?,
            hysteresis_pa: get("hysteresis_bar")?,
        };
        if lim.p_max_pa <= lim.p_init_pa {
            return Err(GearTrainError::Invalid {
                origin: origin.to_string(),
                key: "regulator.p_max_bar".to_string(),
                value: (lim.p_max_pa / PA_PER_BAR).to_string(),
                reason: format!("must be above p_init_bar = {}", lim.p_init_pa / PA_PER_BAR),
            });
        }
        Ok(lim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn effective_radius_of_thin_annulus_is_its_mean_radius() {
        let r = effective_radius_m(0.100, 0.1001);
        assert!((r - 0.10005).abs() < 1e-7);
    }

    #[test]
    fn capacity_is_zero_below_kiss_point_and_linear_above() {
        let g = FrictionGeometry {
            friction_coefficient: 0.12,
            inner_radius_mm: 60.0,
            outer_radius_mm: 80.0,
            piston_area_cm2: 80.0,
            friction_surfaces: 6,
            return_spring_force_n: 800.0,
        };
        let e = FrictionElement::new("X", ElementKind::Brake, vec![0], &g, "t", "element[0]")
            .expect("valid geometry");
        assert!((e.kiss_pressure_pa - 1.0e5).abs() < 1e-6);
        assert_eq!(e.capacity_nm(0.5e5), 0.0);
        let c = 0.12 * effective_radius_m(0.06, 0.08) * 80.0e-4 * 6.0;
        assert!((e.capacity_nm(3.0e5) - c * 2.0e5).abs() < 1e-9);
        assert!((e.pressure_for_torque_pa(e.capacity_nm(7.0e5)) - 7.0e5).abs() < 1e-6);
    }

    #[test]
    fn regulator_limits_read_only_their_table() {
        let s = "[regulator]\np_init_bar = 4.0\np_max_bar = 16\nhysteresis_bar = 0.5\nother_s = 1\n[mop]\nx = 1\n";
        let l = RegulatorLimits::from_toml_str(s, "h.toml").expect("valid");
        assert_eq!(l.p_max_pa, 16.0e5);
        let e = RegulatorLimits::from_toml_str("[regulator]\np_init_bar = 4.0\n", "h.toml")
            .expect_err("missing keys");
        let msg = e.to_string();
        assert!(
            msg.contains("h.toml") && msg.contains("regulator.p_max_bar"),
            "{msg}"
        );
    }
}
