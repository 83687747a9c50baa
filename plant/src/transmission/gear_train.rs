//! Gear-train configuration and its per-gear lever solution.
//!
//! The configuration names shafts, planetary sets (kind, sun and ring teeth, and the shaft each
//! member sits on), friction elements (a brake ties one shaft to the housing, a clutch ties two
//! shafts), an optional one-way clutch in parallel with a brake, the mode clutch, per-shaft
//! inertias and the engagement chart. [`GearTrain::solve`] validates it and runs the lever
//! analysis (see [`super::lever`]) for every gear:
//!
//! - ratio `r = w_in / w_out` (-), negative speed ratio on the output for reverse is reported
//!   as a positive `ratio` with `number = -1` and a negative `shaft_speed_ratio[out]`;
//! - `N_i = T_i / T_in` (-), the torque element i applies to its (first) shaft per unit input
//!   torque, positive in the input's direction of rotation (so both 1st-gear brakes of the
//!   A6MF2H carry positive N, as in the paper's N_BK1 = (a+1)/c, N_BK2 = a);
//! - reflected inertia at the input `J_refl = sum_s J_s (w_s / w_in)^2` (kg m^2).
//!
//! The one-way clutch is not a separate slot: it shares its brake's shaft and its chart entry,
//! so the lever analysis gives the whole reaction to that brake. That is the conservative case
//! the line-pressure map must cover (coast and regeneration overrun the one-way clutch, leaving
//! the brake alone), and it matches the paper's sizing of BK2 in 1st.

use std::collections::BTreeMap;

use serde::Deserialize;

use super::friction::{ElementKind, FrictionElement, FrictionGeometry};
use super::lever::{self, LeverError};
use super::planetary::{willis_coefficients, PlanetaryKind};
use super::GearTrainError;

/// Reverse gear number (as in `shm_schema::GEAR_REVERSE`).
pub const REVERSE: i32 = -1;

/// One planetary set as configured.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanetaryConfig {
    /// Set name (A, B, D).
    pub name: String,
    /// Single or double pinion.
    pub kind: PlanetaryKind,
    /// Sun teeth (> 0).
    pub sun_teeth: i64,
    /// Ring teeth (> sun teeth).
    pub ring_teeth: i64,
    /// Shaft the sun sits on.
    pub sun: String,
    /// Shaft the ring sits on.
    pub ring: String,
    /// Shaft the carrier sits on.
    pub carrier: String,
}

/// One friction element as configured; its order is the wire slot order.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElementConfig {
    /// Element name (UD, LR, 26, OD, 35R).
    pub name: String,
    /// Brake or clutch.
    pub kind: ElementKind,
    /// One shaft for a brake, two for a clutch.
    pub shafts: Vec<String>,
    /// Friction coefficient in ATF, dimensionless.
    pub friction_coefficient: f64,
    /// Inner friction radius, mm.
    pub inner_radius_mm: f64,
    /// Outer friction radius, mm.
    pub outer_radius_mm: f64,
    /// Piston area, cm^2.
    pub piston_area_cm2: f64,
    /// Number of friction surfaces.
    pub friction_surfaces: i64,
    /// Return-spring force, N.
    pub return_spring_force_n: f64,
}

impl ElementConfig {
    /// The friction geometry of this element.
    pub fn geometry(&self) -> FrictionGeometry {
        FrictionGeometry {
            friction_coefficient: self.friction_coefficient,
            inner_radius_mm: self.inner_radius_mm,
            outer_radius_mm: self.outer_radius_mm,
            piston_area_cm2: self.piston_area_cm2,
            friction_surfaces: self.friction_surfaces,
            return_spring_force_n: self.return_spring_force_n,
        }
    }
}

/// The mode clutch (engine to transmission input), same friction model, N = 1 in every gear.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeClutchConfig {
    /// Name used in reports.
    pub name: String,
    /// Friction coefficient in ATF, dimensionless.
    pub friction_coefficient: f64,
    /// Inner friction radius, mm.
    pub inner_radius_mm: f64,
    /// Outer friction radius, mm.
    pub outer_radius_mm: f64,
    /// Piston area, cm^2.
    pub piston_area_cm2: f64,
    /// Number of friction surfaces.
    pub friction_surfaces: i64,
    /// Return-spring force, N.
    pub return_spring_force_n: f64,
}

impl ModeClutchConfig {
    /// The friction geometry of the mode clutch.
    pub fn geometry(&self) -> FrictionGeometry {
        FrictionGeometry {
            friction_coefficient: self.friction_coefficient,
            inner_radius_mm: self.inner_radius_mm,
            outer_radius_mm: self.outer_radius_mm,
            piston_area_cm2: self.piston_area_cm2,
            friction_surfaces: self.friction_surfaces,
            return_spring_force_n: self.return_spring_force_n,
        }
    }
}

/// A one-way clutch acting in parallel with a brake.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OneWayClutchConfig {
    /// Name used in reports.
    pub name: String,
    /// Shaft it holds against reverse rotation.
    pub shaft: String,
    /// The brake it acts in parallel with (same shaft).
    pub parallel_to: String,
}

/// One engagement-chart entry.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearConfig {
    /// Gear name ("1".."6", "R").
    pub name: String,
    /// Gear number on the wire: 1.. forward, -1 reverse.
    pub number: i64,
    /// Engaged element names.
    pub engaged: Vec<String>,
}

/// Input-torque range over which the line-pressure map is tabulated.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapGridConfig {
    /// Largest transmission input torque the map must cover, N m.
    pub input_torque_max_nm: f64,
    /// Spacing of the torque breakpoints, N m.
    pub input_torque_step_nm: f64,
}

impl MapGridConfig {
    /// Breakpoints `0, step, 2 step, ...` up to the first one at or above the maximum.
    pub fn breakpoints_nm(&self) -> Vec<f64> {
        let n = (self.input_torque_max_nm / self.input_torque_step_nm).ceil() as usize;
        (0..=n)
            .map(|i| i as f64 * self.input_torque_step_nm)
            .collect()
    }
}

/// The whole gear-train configuration file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearTrainConfig {
    /// Name of the transmission.
    pub name: String,
    /// Shaft names; the order is the order of every per-shaft vector.
    pub shafts: Vec<String>,
    /// Shaft the input torque acts on.
    pub input_shaft: String,
    /// Shaft that drives the final drive.
    pub output_shaft: String,
    /// Rotational inertia of each shaft's members, kg m^2 (keyed by shaft name).
    pub shaft_inertia_kg_m2: BTreeMap<String, f64>,
    /// Planetary sets.
    #[serde(rename = "planetary")]
    pub planetaries: Vec<PlanetaryConfig>,
    /// Friction elements, in wire slot order.
    #[serde(rename = "element")]
    pub elements: Vec<ElementConfig>,
    /// One-way clutches (each in parallel with a brake).
    #[serde(rename = "one_way_clutch", default)]
    pub one_way_clutches: Vec<OneWayClutchConfig>,
    /// Mode clutch between engine and input.
    pub mode_clutch: ModeClutchConfig,
    /// Engagement chart, in order.
    #[serde(rename = "gear")]
    pub gears: Vec<GearConfig>,
    /// Torque grid of the line-pressure map.
    pub map: MapGridConfig,
    /// Where the configuration came from (file path), for error messages.
    #[serde(skip)]
    pub origin: String,
}

/// The built-in configuration text.
pub const DEFAULT_GEAR_TRAIN_TOML: &str = include_str!("../../config/gear_train.toml");
/// Origin reported for the built-in configuration.
pub const DEFAULT_GEAR_TRAIN_ORIGIN: &str = "plant/config/gear_train.toml";

impl GearTrainConfig {
    /// Parses a configuration; `origin` names the file in errors. Validation happens in
    /// [`GearTrain::solve`]; unknown keys are rejected here.
    pub fn from_toml_str(s: &str, origin: &str) -> Result<Self, GearTrainError> {
        let mut cfg: Self = toml::from_str(s).map_err(|e| GearTrainError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        cfg.origin = origin.to_string();
        Ok(cfg)
    }

    /// Reads and parses a configuration file.
    pub fn from_path(path: &std::path::Path) -> Result<Self, GearTrainError> {
        let origin = path.display().to_string();
        let s = std::fs::read_to_string(path).map_err(|e| GearTrainError::Parse {
            origin: origin.clone(),
            message: format!("cannot read: {e}"),
        })?;
        Self::from_toml_str(&s, &origin)
    }

    /// The A6MF2H configuration shipped in `plant/config/gear_train.toml`.
    pub fn default_a6mf2h() -> Self {
        // Invariant: the embedded file is parsed by the test suite
        // (`builtin_config_parses_and_solves`), so this cannot fail in a tested build.
        Self::from_toml_str(DEFAULT_GEAR_TRAIN_TOML, DEFAULT_GEAR_TRAIN_ORIGIN)
            .expect("built-in gear_train.toml is valid")
    }
}

/// A one-way clutch resolved to indices.
#[derive(Debug, Clone, PartialEq)]
pub struct OneWayClutch {
    /// Name.
    pub name: String,
    /// Shaft index.
    pub shaft: usize,
    /// Index of the brake it parallels.
    pub parallel_to: usize,
}

/// Lever solution of one gear.
#[derive(Debug, Clone, PartialEq)]
pub struct GearSolution {
    /// Gear name ("1".."6", "R").
    pub name: String,
    /// Gear number: 1.. forward, -1 reverse.
    pub number: i32,
    /// Ratio `|w_in / w_out|`, positive also for reverse.
    pub ratio: f64,
    /// Indices of the engaged elements.
    pub engaged: Vec<usize>,
    /// Signed `N_i = T_i / T_in` per element index; 0 for elements not engaged.
    pub torque_ratio: Vec<f64>,
    /// `w_s / w_in` per shaft.
    pub shaft_speed_ratio: Vec<f64>,
    /// Torque the output shaft delivers to the load per unit input torque (= signed ratio
    /// `w_in / w_out`, negative in reverse).
    pub output_torque_ratio: f64,
    /// Inertia of all shafts reflected to the input, `sum J_s (w_s/w_in)^2`, kg m^2.
    pub reflected_inertia_kg_m2: f64,
}

impl GearSolution {
    /// Largest `|N_i| / C_i` over the engaged elements, Pa per N m of input torque.
    pub fn max_pressure_per_torque(&self, elements: &[FrictionElement]) -> f64 {
        self.engaged
            .iter()
            .map(|&i| self.torque_ratio[i].abs() / elements[i].capacity_nm_per_pa)
            .fold(0.0, f64::max)
    }
}

/// The validated gear train with every gear solved.
#[derive(Debug, Clone, PartialEq)]
pub struct GearTrain {
    /// Transmission name.
    pub name: String,
    /// Shaft names.
    pub shafts: Vec<String>,
    /// Input shaft index.
    pub input_shaft: usize,
    /// Output shaft index.
    pub output_shaft: usize,
    /// Per-shaft inertia, kg m^2.
    pub shaft_inertia_kg_m2: Vec<f64>,
    /// Friction elements in wire slot order.
    pub elements: Vec<FrictionElement>,
    /// Mode clutch (N = 1 in every gear).
    pub mode_clutch: FrictionElement,
    /// One-way clutches.
    pub one_way_clutches: Vec<OneWayClutch>,
    /// Gears in chart order.
    pub gears: Vec<GearSolution>,
}

struct Ctx<'a> {
    origin: &'a str,
    shafts: &'a [String],
}

impl Ctx<'_> {
    fn shaft(&self, key: String, name: &str) -> Result<usize, GearTrainError> {
        self.shafts
            .iter()
            .position(|s| s == name)
            .ok_or_else(|| GearTrainError::UnknownShaft {
                origin: self.origin.to_string(),
                key,
                value: name.to_string(),
                known: self.shafts.join(", "),
            })
    }

    fn invalid(&self, key: String, value: impl ToString, reason: impl ToString) -> GearTrainError {
        GearTrainError::Invalid {
            origin: self.origin.to_string(),
            key,
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }
}

impl GearTrain {
    /// The built-in A6MF2H gear train, solved.
    pub fn builtin() -> Result<Self, GearTrainError> {
        Self::solve(&GearTrainConfig::default_a6mf2h())
    }

    /// Validates the configuration and solves every gear of the chart.
    pub fn solve(cfg: &GearTrainConfig) -> Result<Self, GearTrainError> {
        let origin = if cfg.origin.is_empty() {
            "gear-train config"
        } else {
            &cfg.origin
        };
        let ctx = Ctx {
            origin,
            shafts: &cfg.shafts,
        };
        let n = cfg.shafts.len();
        if n < 2 {
            return Err(ctx.invalid(
                "shafts".into(),
                format!("{:?}", cfg.shafts),
                "need at least 2 shafts",
            ));
        }
        for (i, s) in cfg.shafts.iter().enumerate() {
            if s.is_empty() || cfg.shafts[..i].contains(s) {
                return Err(ctx.invalid(
                    format!("shafts[{i}]"),
                    format!("\"{s}\""),
                    "shaft names must be unique and non-empty",
                ));
            }
        }
        let input = ctx.shaft("input_shaft".into(), &cfg.input_shaft)?;
        let output = ctx.shaft("output_shaft".into(), &cfg.output_shaft)?;
        if input == output {
            return Err(ctx.invalid(
                "output_shaft".into(),
                format!("\"{}\"", cfg.output_shaft),
                "must differ from input_shaft",
            ));
        }

        let m = &cfg.map;
        if !(m.input_torque_max_nm.is_finite() && m.input_torque_max_nm > 0.0) {
            return Err(ctx.invalid(
                "map.input_torque_max_nm".into(),
                m.input_torque_max_nm,
                "must be finite and > 0 N m",
            ));
        }
        if !(m.input_torque_step_nm.is_finite()
            && m.input_torque_step_nm > 0.0
            && m.input_torque_step_nm * 1000.0 >= m.input_torque_max_nm)
        {
            return Err(ctx.invalid(
                "map.input_torque_step_nm".into(),
                m.input_torque_step_nm,
                "must be finite, > 0 and at least input_torque_max_nm / 1000",
            ));
        }

        // Inertias: every shaft exactly once.
        let mut inertia = vec![f64::NAN; n];
        for (name, &j) in &cfg.shaft_inertia_kg_m2 {
            let idx = ctx.shaft(format!("shaft_inertia_kg_m2.{name}"), name)?;
            if !(j.is_finite() && j >= 0.0) {
                return Err(ctx.invalid(
                    format!("shaft_inertia_kg_m2.{name}"),
                    j,
                    "must be finite and >= 0 kg m^2",
                ));
            }
            inertia[idx] = j;
        }
        if let Some(i) = inertia.iter().position(|j| j.is_nan()) {
            return Err(ctx.invalid(
                format!("shaft_inertia_kg_m2.{}", cfg.shafts[i]),
                "(missing)",
                "every shaft needs an inertia in kg m^2",
            ));
        }

        // Planetary sets -> kinematic rows.
        if cfg.planetaries.is_empty() {
            return Err(ctx.invalid("planetary".into(), "[]", "need at least one planetary set"));
        }
        let mut rows: Vec<Vec<f64>> = Vec::with_capacity(cfg.planetaries.len() + 4);
        for (k, p) in cfg.planetaries.iter().enumerate() {
            let key = |f: &str| format!("planetary[{k}].{f} (set {})", p.name);
            if p.sun_teeth <= 0 {
                return Err(ctx.invalid(
                    key("sun_teeth"),
                    p.sun_teeth,
                    "tooth count must be a positive integer",
                ));
            }
            if p.ring_teeth <= 0 {
                return Err(ctx.invalid(
                    key("ring_teeth"),
                    p.ring_teeth,
                    "tooth count must be a positive integer",
                ));
            }
            if p.ring_teeth <= p.sun_teeth {
                return Err(ctx.invalid(
                    key("ring_teeth"),
                    p.ring_teeth,
                    format!(
                        "the ring must have more teeth than its sun (sun_teeth = {})",
                        p.sun_teeth
                    ),
                ));
            }
            let s = ctx.shaft(key("sun"), &p.sun)?;
            let r = ctx.shaft(key("ring"), &p.ring)?;
            let c = ctx.shaft(key("carrier"), &p.carrier)?;
            if s == r || s == c || r == c {
                return Err(ctx.invalid(
                    key("carrier"),
                    format!("sun {}, ring {}, carrier {}", p.sun, p.ring, p.carrier),
                    "sun, ring and carrier must sit on three different shafts (two on one shaft lock the set)",
                ));
            }
            let w = willis_coefficients(p.kind, p.sun_teeth as f64, p.ring_teeth as f64);
            let mut row = vec![0.0; n];
            row[s] = w[0];
            row[r] = w[1];
            row[c] = w[2];
            rows.push(row);
        }

        // Friction elements.
        let mut elements = Vec::with_capacity(cfg.elements.len());
        for (i, e) in cfg.elements.iter().enumerate() {
            let key = format!("element[{i}] ({})", e.name);
            if e.name.is_empty() || cfg.elements[..i].iter().any(|o| o.name == e.name) {
                return Err(ctx.invalid(
                    format!("{key}.name"),
                    format!("\"{}\"", e.name),
                    "element names must be unique and non-empty",
                ));
            }
            let want = match e.kind {
                ElementKind::Brake => 1,
                ElementKind::Clutch => 2,
            };
            if e.shafts.len() != want {
                return Err(ctx.invalid(
                    format!("{key}.shafts"),
                    format!("{:?}", e.shafts),
                    format!("a {:?} names exactly {want} shaft(s)", e.kind).to_lowercase(),
                ));
            }
            let mut idx = Vec::with_capacity(want);
            for (j, s) in e.shafts.iter().enumerate() {
                idx.push(ctx.shaft(format!("{key}.shafts[{j}]"), s)?);
            }
            if want == 2 && idx[0] == idx[1] {
                return Err(ctx.invalid(
                    format!("{key}.shafts"),
                    format!("{:?}", e.shafts),
                    "a clutch joins two different shafts",
                ));
            }
            elements.push(FrictionElement::new(
                &e.name,
                e.kind,
                idx,
                &e.geometry(),
                origin,
                &key,
            )?);
        }
        if elements.is_empty() || elements.len() > shm_schema::MAX_ELEMENTS {
            return Err(ctx.invalid(
                "element".into(),
                elements.len(),
                format!(
                    "need 1..={} elements (wire slots)",
                    shm_schema::MAX_ELEMENTS
                ),
            ));
        }
        let known_elements = || {
            cfg.elements
                .iter()
                .map(|e| e.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mode_clutch = FrictionElement::new(
            &cfg.mode_clutch.name,
            ElementKind::Clutch,
            Vec::new(),
            &cfg.mode_clutch.geometry(),
            origin,
            "mode_clutch",
        )?;

        let mut one_way_clutches = Vec::with_capacity(cfg.one_way_clutches.len());
        for (i, o) in cfg.one_way_clutches.iter().enumerate() {
            let key = format!("one_way_clutch[{i}]");
            let shaft = ctx.shaft(format!("{key}.shaft"), &o.shaft)?;
            let parallel_to = cfg
                .elements
                .iter()
                .position(|e| e.name == o.parallel_to)
                .ok_or_else(|| GearTrainError::UnknownElement {
                    origin: origin.to_string(),
                    key: format!("{key}.parallel_to"),
                    value: o.parallel_to.clone(),
                    known: known_elements(),
                })?;
            let b = &elements[parallel_to];
            if b.kind != ElementKind::Brake || b.shafts[0] != shaft {
                return Err(ctx.invalid(
                    format!("{key}.parallel_to"),
                    format!("\"{}\"", o.parallel_to),
                    format!("must be a brake on shaft {}", o.shaft),
                ));
            }
            one_way_clutches.push(OneWayClutch {
                name: o.name.clone(),
                shaft,
                parallel_to,
            });
        }

        // Gears.
        if cfg.gears.is_empty() {
            return Err(ctx.invalid(
                "gear".into(),
                "[]",
                "the engagement chart needs at least one gear",
            ));
        }
        let mut gears = Vec::with_capacity(cfg.gears.len());
        for (g, gc) in cfg.gears.iter().enumerate() {
            let key = format!("gear[{g}] ({})", gc.name);
            if gc.name.is_empty() || cfg.gears[..g].iter().any(|o| o.name == gc.name) {
                return Err(ctx.invalid(
                    format!("{key}.name"),
                    format!("\"{}\"", gc.name),
                    "gear names must be unique and non-empty",
                ));
            }
            if !(gc.number == i64::from(REVERSE) || (1..=16).contains(&gc.number))
                || cfg.gears[..g].iter().any(|o| o.number == gc.number)
            {
                return Err(ctx.invalid(
                    format!("{key}.number"),
                    gc.number,
                    "must be unique, 1..=16 forward or -1 reverse",
                ));
            }
            let engaged_txt = format!("{:?}", gc.engaged);
            let mut engaged = Vec::with_capacity(gc.engaged.len());
            for (j, name) in gc.engaged.iter().enumerate() {
                let i = cfg
                    .elements
                    .iter()
                    .position(|e| &e.name == name)
                    .ok_or_else(|| GearTrainError::UnknownElement {
                        origin: origin.to_string(),
                        key: format!("{key}.engaged[{j}]"),
                        value: name.clone(),
                        known: known_elements(),
                    })?;
                if engaged.contains(&i) {
                    return Err(ctx.invalid(
                        format!("{key}.engaged"),
                        &engaged_txt,
                        format!("element {name} listed twice"),
                    ));
                }
                engaged.push(i);
            }
            let mut grows = rows.clone();
            for &i in &engaged {
                let e = &elements[i];
                let mut row = vec![0.0; n];
                row[e.shafts[0]] = 1.0;
                if let Some(&b) = e.shafts.get(1) {
                    row[b] = -1.0;
                }
                grows.push(row);
            }
            let sol = lever::solve(n, &grows, input, output).map_err(|err| match err {
                LeverError::Underdetermined { degrees_of_freedom } => GearTrainError::Underdetermined {
                    origin: origin.to_string(),
                    key: format!("{key}.engaged"),
                    gear: gc.name.clone(),
                    engaged: engaged_txt.clone(),
                    degrees_of_freedom,
                },
                other => GearTrainError::OverConstrained {
                    origin: origin.to_string(),
                    key: format!("{key}.engaged"),
                    gear: gc.name.clone(),
                    engaged: engaged_txt.clone(),
                    detail: match other {
                        LeverError::OverConstrained { degrees_of_freedom: 0, .. } => {
                            "these elements lock the gear train (no degree of freedom left)".to_string()
                        }
                        LeverError::OverConstrained { rows, rank, .. } => format!(
                            "{} of the {rows} constraints are redundant, so the torque split among the \
                             elements is statically indeterminate (drop an element)",
                            rows - rank
                        ),
                        LeverError::InputHeld => "the input shaft is held (the train is locked)".to_string(),
                        LeverError::OutputHeld => "the output shaft is held (no drive through the train)".to_string(),
                        _ => "the lever system is singular".to_string(),
                    },
                },
            })?;
            let number = gc.number as i32;
            let w_out = sol.speed_ratio[output];
            if (number == REVERSE) != (w_out < 0.0) {
                return Err(ctx.invalid(
                    format!("{key}.number"),
                    gc.number,
                    format!(
                        "the engaged elements give output speed ratio {w_out:.4} (negative is reverse); \
                         number -1 is for reverse only"
                    ),
                ));
            }
            let mut torque_ratio = vec![0.0; elements.len()];
            for (j, &i) in engaged.iter().enumerate() {
                torque_ratio[i] = sol.reaction[rows.len() + j];
            }
            let reflected = inertia
                .iter()
                .zip(&sol.speed_ratio)
                .map(|(j, w)| j * w * w)
                .sum();
            gears.push(GearSolution {
                name: gc.name.clone(),
                number,
                ratio: 1.0 / w_out.abs(),
                engaged,
                torque_ratio,
                output_torque_ratio: -sol.output_torque_ratio,
                shaft_speed_ratio: sol.speed_ratio,
                reflected_inertia_kg_m2: reflected,
            });
        }

        Ok(Self {
            name: cfg.name.clone(),
            shafts: cfg.shafts.clone(),
            input_shaft: input,
            output_shaft: output,
            shaft_inertia_kg_m2: inertia,
            elements,
            mode_clutch,
            one_way_clutches,
            gears,
        })
    }

    /// The solution of gear `gear` (1.. forward, -1 reverse), if the chart has it.
    pub fn gear(&self, gear: i32) -> Option<&GearSolution> {
        self.gears.iter().find(|g| g.number == gear)
    }

    /// Index of the element called `name`.
    pub fn element_index(&self, name: &str) -> Option<usize> {
        self.elements.iter().position(|e| e.name == name)
    }

    /// Index of the shaft called `name`.
    pub fn shaft_index(&self, name: &str) -> Option<usize> {
        self.shafts.iter().position(|s| s == name)
    }
}
