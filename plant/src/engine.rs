//! Engine: full-load curve, BSFC fuel rate, friction (motoring) torque and the off / cranking /
//! running states with fuel cut (paper Sec. 4.1.3).
//!
//! J_e dw_e/dt = T_e - T_clt (+ T_isg), where the brake torque T_e is, when firing with fuel,
//! clamp(T_cmd, 0, T_max(w_e)) and otherwise -T_fric(w_e), with
//! T_fric(w) = (c_0 + c_1 w + c_2 w^2) min(1, w / w_reg) (motoring torque, N m; the ramp below
//! w_reg keeps a stopped engine at rest). Fuel rate mdot = BSFC(T_e, w_e) T_e w_e / 3.6e6 g/s
//! (BSFC in g/kWh). Maps (plant.toml `[data]`): the full-load curve of ADVISOR FC_SI95 (Saturn
//! 1.9 L, 95 kW) scaled by k = `torque_scale` to the target 2.4 L's published peak,
//! T_max,2.4(w) = k T_max,1.9(w); the BSFC of ADVISOR FC_PRIUS_JPN (Prius 1.5 L Atkinson) over
//! its torque axis scaled by k_b = `bsfc_torque_scale` (the displacement ratio: same BMEP, same
//! efficiency), BSFC_2.4(k_b T, w) = BSFC_1.5(T, w). The map must reach the full-load curve's
//! torque and speed (the fuel rate is held at its edges). At zero
//! brake torque (idle) the fuel rate is extrapolated linearly from the map's two lowest rows
//! (the ADVISOR convention for a fuel-use map), floored at zero.

use serde::Deserialize;

use crate::config::{Check, ConfigError, Curve, Grid};
use hil_common::table::{Table1, Table2};
use shm_schema::EngineState;

use hil_common::units::{J_PER_KWH, RAD_S_PER_RPM};

/// Engine parameters (`[engine]` in plant.toml).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngineParams {
    /// Crank, flywheel and damper inertia, kg m^2.
    pub inertia_kgm2: f64,
    /// Torque scale of the full-load curve from its source engine, -.
    pub torque_scale: f64,
    /// Torque scale of the BSFC map from its source engine (the displacement ratio keeps the
    /// BSFC at equal BMEP), -.
    pub bsfc_torque_scale: f64,
    /// A cranked engine fires above this speed, rpm.
    pub firing_speed_rpm: f64,
    /// A running engine stops below this speed, rpm.
    pub stall_speed_rpm: f64,
    /// Rev limiter: no torque above this speed, rpm.
    pub max_speed_rpm: f64,
    /// Friction: constant part c_0, N m.
    pub friction_coulomb_nm: f64,
    /// Friction: linear part c_1, N m s/rad.
    pub friction_viscous_nm_s_per_rad: f64,
    /// Friction: quadratic part c_2, N m s^2/rad^2.
    pub friction_quadratic_nm_s2_per_rad2: f64,
    /// Friction ramp-in speed w_reg, rad/s.
    pub friction_regularization_rad_s: f64,
    /// Fuel lower heating value, J/g.
    pub fuel_lhv_j_per_g: f64,
    /// Fuel density, g/L.
    pub fuel_density_g_per_l: f64,
}

impl EngineParams {
    pub(crate) fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Check::new(file, "engine");
        c.positive("inertia_kgm2", self.inertia_kgm2)?;
        c.positive("torque_scale", self.torque_scale)?;
        c.positive("bsfc_torque_scale", self.bsfc_torque_scale)?;
        c.positive("firing_speed_rpm", self.firing_speed_rpm)?;
        c.within(
            "stall_speed_rpm",
            self.stall_speed_rpm,
            0.0,
            self.firing_speed_rpm,
        )?;
        c.within(
            "max_speed_rpm",
            self.max_speed_rpm,
            self.firing_speed_rpm,
            20_000.0,
        )?;
        c.non_negative("friction_coulomb_nm", self.friction_coulomb_nm)?;
        c.non_negative(
            "friction_viscous_nm_s_per_rad",
            self.friction_viscous_nm_s_per_rad,
        )?;
        c.non_negative(
            "friction_quadratic_nm_s2_per_rad2",
            self.friction_quadratic_nm_s2_per_rad2,
        )?;
        c.positive(
            "friction_regularization_rad_s",
            self.friction_regularization_rad_s,
        )?;
        c.positive("fuel_lhv_j_per_g", self.fuel_lhv_j_per_g)?;
        c.positive("fuel_density_g_per_l", self.fuel_density_g_per_l)
    }
}

/// Checks the source maps: BSFC values > 0, torques >= 0.
pub fn validate_maps(bsfc: &Grid, max_torque: &Curve) -> Result<(), ConfigError> {
    let nc = bsfc.cols.len();
    for (k, &v) in bsfc.values.iter().enumerate() {
        if v <= 0.0 {
            return Err(ConfigError::Data {
                file: bsfc.file.clone(),
                row: bsfc.lines[k / nc],
                message: format!(
                    "column `{} = {}`: BSFC {v} g/kWh; allowed: > 0",
                    bsfc.col_name,
                    bsfc.cols[k % nc]
                ),
            });
        }
    }
    if let Some(&t) = bsfc.rows.first() {
        if t <= 0.0 {
            return Err(ConfigError::Data {
                file: bsfc.file.clone(),
                row: bsfc.lines[0],
                message: format!("torque row {t}; allowed: > 0 N m (idle is extrapolated)"),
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

/// The BSFC grid, scaled, must reach the scaled full-load curve's highest torque and its last
/// speed: the fuel rate is held at the grid's edges, so a map that ends short of them would
/// leave the fuel of the engine's highest torques or speeds uncounted.
pub fn check_coverage(
    p: &EngineParams,
    bsfc: &Grid,
    max_torque: &Curve,
) -> Result<(), ConfigError> {
    let (k, kb) = (p.torque_scale, p.bsfc_torque_scale);
    let t_full = max_torque.y.iter().fold(0.0_f64, |a, &v| a.max(v)) * k;
    let t_top = bsfc.rows.last().copied().unwrap_or(0.0) * kb;
    if t_top < t_full {
        return Err(ConfigError::Data {
            file: bsfc.file.clone(),
            row: bsfc.lines.last().copied().unwrap_or(0),
            message: format!(
                "the top torque row {} N m x bsfc_torque_scale {kb} = {t_top:.1} N m lies \
                 below the full-load curve's {t_full:.1} N m ({} x torque_scale {k}); \
                 allowed: a map that covers the full-load torque",
                bsfc.rows.last().copied().unwrap_or(0.0),
                max_torque.file
            ),
        });
    }
    let n_top = bsfc.cols.last().copied().unwrap_or(0.0);
    let n_full = max_torque.x.last().copied().unwrap_or(0.0);
    if n_top < n_full {
        return Err(ConfigError::Data {
            file: bsfc.file.clone(),
            row: 0,
            message: format!(
                "the top speed column {n_top} rpm lies below the full-load curve's last \
                 speed {n_full} rpm ({}); allowed: a map that covers the full-load speeds",
                max_torque.file
            ),
        });
    }
    Ok(())
}

/// Engine state for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineStateVars {
    /// Operating state.
    pub state: EngineState,
    /// Fuel is cut while the engine is dragged (running, no fuel).
    pub fuel_cut: bool,
}

impl Default for EngineStateVars {
    fn default() -> Self {
        Self {
            state: EngineState::Off,
            fuel_cut: false,
        }
    }
}

/// Brake torque and fuel for one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EngineOutput {
    /// Brake torque at the crank, N m (negative when dragged).
    pub torque_nm: f64,
    /// Fuel rate, g/s.
    pub fuel_rate_g_s: f64,
}

/// The engine with its scaled maps.
#[derive(Debug, Clone)]
pub struct Engine {
    max_torque: Table1,
    fuel_rate: Table2,
    bsfc: Table2,
    p: EngineParams,
    firing_rad_s: f64,
    stall_rad_s: f64,
    max_rad_s: f64,
}

impl Engine {
    /// Builds the scaled full-load curve and the fuel-rate map (torque rows incl. T = 0).
    pub fn new(p: &EngineParams, bsfc: &Grid, max_torque: &Curve) -> Result<Self, ConfigError> {
        check_coverage(p, bsfc, max_torque)?;
        let k = p.torque_scale;
        let max_t = Table1::new(
            "speed_rad_s",
            max_torque.x.iter().map(|v| v * RAD_S_PER_RPM).collect(),
            "max_torque_nm",
            max_torque.y.iter().map(|v| v * k).collect(),
        )
        .map_err(|source| ConfigError::Table {
            file: max_torque.file.clone(),
            source,
        })?;
        let speeds: Vec<f64> = bsfc.cols.iter().map(|v| v * RAD_S_PER_RPM).collect();
        let torques: Vec<f64> = bsfc.rows.iter().map(|v| v * p.bsfc_torque_scale).collect();
        let nc = speeds.len();
        let bsfc_t = Table2::new(
            "torque_nm",
            torques.clone(),
            "speed_rad_s",
            speeds.clone(),
            "bsfc_g_per_kwh",
            bsfc.values.clone(),
        )
        .map_err(|source| ConfigError::Table {
            file: bsfc.file.clone(),
            source,
        })?;
        // Fuel-rate rows: T = 0 (extrapolated) then every map row.
        let mut rows = Vec::with_capacity(torques.len() + 1);
        rows.push(0.0);
        rows.extend_from_slice(&torques);
        let mut rate = vec![0.0; rows.len() * nc];
        for (i, &t) in torques.iter().enumerate() {
            for (j, &w) in speeds.iter().enumerate() {
                rate[(i + 1) * nc + j] = bsfc.values[i * nc + j] * t * w / J_PER_KWH;
            }
        }
        if torques.len() >= 2 {
            let (t1, t2) = (torques[0], torques[1]);
            for j in 0..nc {
                let r1 = rate[nc + j];
                let r2 = rate[2 * nc + j];
                rate[j] = (r1 - t1 * (r2 - r1) / (t2 - t1)).max(0.0);
            }
        }
        let fuel_rate = Table2::new(
            "torque_nm",
            rows,
            "speed_rad_s",
            speeds,
            "fuel_rate_g_s",
            rate,
        )
        .map_err(|source| ConfigError::Table {
            file: bsfc.file.clone(),
            source,
        })?;
        Ok(Self {
            max_torque: max_t,
            fuel_rate,
            bsfc: bsfc_t,
            firing_rad_s: p.firing_speed_rpm * RAD_S_PER_RPM,
            stall_rad_s: p.stall_speed_rpm * RAD_S_PER_RPM,
            max_rad_s: p.max_speed_rpm * RAD_S_PER_RPM,
            p: p.clone(),
        })
    }

    /// Inertia, kg m^2.
    pub fn inertia_kgm2(&self) -> f64 {
        self.p.inertia_kgm2
    }

    /// Fuel LHV, J/g.
    pub fn lhv_j_per_g(&self) -> f64 {
        self.p.fuel_lhv_j_per_g
    }

    /// Full-load brake torque at w, N m (0 above the rev limit).
    #[inline]
    pub fn max_torque_nm(&self, speed_rad_s: f64) -> f64 {
        if speed_rad_s > self.max_rad_s {
            0.0
        } else {
            self.max_torque.eval(speed_rad_s)
        }
    }

    /// Motoring (friction) torque magnitude at w, N m.
    #[inline]
    pub fn friction_nm(&self, speed_rad_s: f64) -> f64 {
        let w = speed_rad_s.max(0.0);
        let p = &self.p;
        let base = p.friction_coulomb_nm
            + p.friction_viscous_nm_s_per_rad * w
            + p.friction_quadratic_nm_s2_per_rad2 * w * w;
        base * (w / p.friction_regularization_rad_s).min(1.0)
    }

    /// Fuel rate at brake torque T and speed w, g/s (map, T clamped to >= 0).
    #[inline]
    pub fn fuel_rate_g_s(&self, torque_nm: f64, speed_rad_s: f64) -> f64 {
        self.fuel_rate.eval(torque_nm.max(0.0), speed_rad_s)
    }

    /// BSFC at (T, w), g/kWh, from the scaled source map.
    pub fn bsfc_g_per_kwh(&self, torque_nm: f64, speed_rad_s: f64) -> f64 {
        self.bsfc.eval(torque_nm, speed_rad_s)
    }

    /// Brake torque and fuel rate for this step, from the state at its start.
    #[inline]
    pub fn output(
        &self,
        s: &EngineStateVars,
        torque_cmd_nm: f64,
        speed_rad_s: f64,
    ) -> EngineOutput {
        let firing = s.state == EngineState::Running && !s.fuel_cut;
        if firing && speed_rad_s <= self.max_rad_s {
            let t = torque_cmd_nm.clamp(0.0, self.max_torque_nm(speed_rad_s));
            EngineOutput {
                torque_nm: t,
                fuel_rate_g_s: self.fuel_rate_g_s(t, speed_rad_s),
            }
        } else {
            EngineOutput {
                torque_nm: -self.friction_nm(speed_rad_s),
                fuel_rate_g_s: 0.0,
            }
        }
    }

    /// State transitions at the end of a step: off -> cranking when the starter turns it,
    /// cranking/off -> running above firing speed with fuel on, running -> off below stall speed
    /// or when fuel is off and the starter does not hold it; fuel cut while dragged.
    #[inline]
    pub fn transition(
        &self,
        s: &mut EngineStateVars,
        run_cmd: bool,
        isg_torque_nm: f64,
        speed_rad_s: f64,
    ) {
        match s.state {
            EngineState::Off | EngineState::Cranking => {
                s.fuel_cut = false;
                if run_cmd && speed_rad_s >= self.firing_rad_s {
                    s.state = EngineState::Running;
                } else if isg_torque_nm > 0.0 {
                    s.state = EngineState::Cranking;
                } else {
                    s.state = EngineState::Off;
                }
            }
            EngineState::Running => {
                if speed_rad_s < self.stall_rad_s {
                    s.state = EngineState::Off;
                    s.fuel_cut = false;
                } else {
                    s.fuel_cut = !run_cmd;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PlantConfig;

    fn engine() -> (Engine, Grid) {
        let c = crate::config::PlantConfig::builtin().unwrap();
        (
            Engine::new(&c.plant.engine, &c.engine_bsfc, &c.engine_max_torque).unwrap(),
            c.engine_bsfc,
        )
    }

    #[test]
    fn fuel_at_three_map_points_equals_the_map() {
        let (e, g) = engine();
        // (row, col) nodes of the source map: (42.44 N m, 1500 rpm), (67.94, 2250),
        // (25.49, 4000).
        let kb = PlantConfig::builtin()
            .unwrap()
            .plant
            .engine
            .bsfc_torque_scale;
        for (i, j) in [(4usize, 3usize), (7, 6), (2, 12)] {
            let t = g.rows[i] * kb;
            let w = g.cols[j] * RAD_S_PER_RPM;
            let bsfc = g.values[i * g.cols.len() + j];
            let expected = bsfc * t * w / 3.6e6;
            let got = e.fuel_rate_g_s(t, w);
            assert!(
                (got - expected).abs() <= 1e-12 * expected,
                "{got} vs {expected}"
            );
            assert!((e.bsfc_g_per_kwh(t, w) - bsfc).abs() < 1e-9);
            // Integrated over one second at 1 kHz by the engine's own output.
            let s = EngineStateVars {
                state: EngineState::Running,
                fuel_cut: false,
            };
            let o = e.output(&s, t, w);
            let grams: f64 = (0..1000).map(|_| o.fuel_rate_g_s * 1e-3).sum();
            assert!((grams - expected).abs() < 1e-9 * expected.max(1.0));
        }
    }

    #[test]
    fn full_load_is_the_saturn_curve_times_1_28() {
        let (e, _) = engine();
        assert!((e.max_torque_nm(2500.0 * RAD_S_PER_RPM) - 165.36 * 1.28).abs() < 1e-9);
        assert_eq!(e.max_torque_nm(7000.0 * RAD_S_PER_RPM), 0.0);
    }

    #[test]
    fn idle_fuel_is_positive_and_below_the_lowest_row() {
        let (e, g) = engine();
        let w = 1000.0 * RAD_S_PER_RPM;
        let idle = e.fuel_rate_g_s(0.0, w);
        let kb = PlantConfig::builtin()
            .unwrap()
            .plant
            .engine
            .bsfc_torque_scale;
        assert!(idle > 0.0 && idle < e.fuel_rate_g_s(g.rows[0] * kb, w));
    }

    #[test]
    fn a_map_short_of_the_full_load_torque_or_speed_is_refused_with_its_file() {
        let c = PlantConfig::builtin().unwrap();
        let mut p = c.plant.engine.clone();
        // Scaled less, the map's top row ends below the full-load curve's 211.7 N m.
        p.bsfc_torque_scale = 1.5;
        let m = Engine::new(&p, &c.engine_bsfc, &c.engine_max_torque)
            .unwrap_err()
            .to_string();
        assert!(
            m.contains("engine_prius_jpn15_bsfc_gpkwh.csv")
                && m.contains("202.5 N m")
                && m.contains("211.7 N m"),
            "{m}"
        );
        let mut short = c.engine_max_torque.clone();
        short.x.push(7000.0);
        short.y.push(100.0);
        let m = Engine::new(&c.plant.engine, &c.engine_bsfc, &short)
            .unwrap_err()
            .to_string();
        assert!(m.contains("6000 rpm") && m.contains("7000 rpm"), "{m}");
    }

    #[test]
    fn fuel_cut_and_cranking_burn_nothing_and_drag() {
        let (e, _) = engine();
        let w = 150.0;
        for s in [
            EngineStateVars {
                state: EngineState::Running,
                fuel_cut: true,
            },
            EngineStateVars {
                state: EngineState::Cranking,
                fuel_cut: false,
            },
        ] {
            let o = e.output(&s, 100.0, w);
            assert_eq!(o.fuel_rate_g_s, 0.0);
            assert!(o.torque_nm < 0.0);
        }
    }

    #[test]
    fn states_follow_cranking_firing_and_stall() {
        let (e, _) = engine();
        let mut s = EngineStateVars::default();
        e.transition(&mut s, true, 50.0, 10.0);
        assert_eq!(s.state, EngineState::Cranking);
        e.transition(&mut s, true, 50.0, 450.0 * RAD_S_PER_RPM);
        assert_eq!(s.state, EngineState::Running);
        e.transition(&mut s, false, 0.0, 1500.0 * RAD_S_PER_RPM);
        assert!(s.fuel_cut);
        e.transition(&mut s, false, 0.0, 300.0 * RAD_S_PER_RPM);
        assert_eq!(s.state, EngineState::Off);
    }
}
