//! Loading of the plant's TOML configuration files, with errors that name the file, the key,
//! the value and what is allowed.
//!
//! A plant configuration is `plant.toml` (vehicle, driver, engine, starter-generator, motor,
//! battery, mode clutch, transmission dynamics, numerics), `gear_train.toml` (topology, teeth,
//! friction elements, shaft inertias), `hydraulics.toml` (regulator, solenoid, pumps, ATF) and
//! the map files that `plant.toml` names under `[data]` (paths relative to `plant.toml`). The
//! built-in configuration embeds all of them with `include_str!`, so binaries run from any
//! directory. Every struct denies unknown keys; every physical value is range-checked once here,
//! never in the step.

use std::path::Path;

use serde::Deserialize;

use crate::battery::BatteryParams;
use crate::driver::DriverParams;
use crate::engine::EngineParams;
use crate::isg::IsgParams;
use crate::mode_clutch::ModeClutchParams;
use crate::motor::MotorParams;
use crate::transmission::dynamics::TransmissionParams;
use crate::vehicle::VehicleParams;
use hil_common::csv::{CsvError, CsvText};
use hil_common::table::{Table1, Table2, TableError};

const PLANT_TOML: &str = include_str!("../config/plant.toml");
const ENGINE_BSFC_CSV: &str = include_str!("../data/engine_prius_jpn15_bsfc_gpkwh.csv");
const ENGINE_MAX_TORQUE_CSV: &str = include_str!("../data/engine_saturn19_maxtorque.csv");
const MOTOR_EFF_CSV: &str = include_str!("../data/motor_prius_jpn30_eff.csv");
const MOTOR_MAX_TORQUE_CSV: &str = include_str!("../data/motor_prius_jpn30_maxtorque.csv");

/// Name of the plant parameter file inside a configuration folder.
pub const PLANT_FILE: &str = "plant.toml";
/// Name of the gear-train file inside a configuration folder.
pub const GEAR_TRAIN_FILE: &str = "gear_train.toml";
/// Name of the hydraulics file inside a configuration folder.
pub const HYDRAULICS_FILE: &str = "hydraulics.toml";

/// Why a plant configuration cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A file cannot be read.
    #[error("{file}: cannot read: {message}")]
    Io {
        /// File name.
        file: String,
        /// OS message.
        message: String,
    },
    /// Not valid TOML, a wrong type, a missing or an unknown key.
    #[error("{file}: {message}")]
    Parse {
        /// File name.
        file: String,
        /// Parser message (names the key and line).
        message: String,
    },
    /// A value is out of its allowed range.
    #[error("{file}: key `{key}` = {value}; allowed: {allowed}")]
    Invalid {
        /// File name.
        file: String,
        /// Dotted key.
        key: String,
        /// The value found.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// A map or curve file is malformed.
    #[error("{file}: row {row}: {message}")]
    Data {
        /// File name.
        file: String,
        /// 1-based line number (0: the file as a whole).
        row: usize,
        /// What is wrong, naming the column where it applies.
        message: String,
    },
    /// A map's axes or values are unusable.
    #[error("{file}: {source}")]
    Table {
        /// File or `file: key`.
        file: String,
        /// The table error (names the axis and breakpoint).
        source: TableError,
    },
    /// The gear-train file is unusable.
    #[error(transparent)]
    GearTrain(#[from] crate::transmission::GearTrainError),
    /// The hydraulics file is unusable.
    #[error(transparent)]
    Hydraulics(#[from] crate::hydraulics::HydraulicsError),
}

/// Range checks for one section of one file; errors carry `file` and `section.key`.
pub(crate) struct Check<'a> {
    file: &'a str,
    section: &'a str,
}

impl<'a> Check<'a> {
    pub(crate) fn new(file: &'a str, section: &'a str) -> Self {
        Self { file, section }
    }

    pub(crate) fn err(&self, key: &str, value: impl ToString, allowed: &str) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_string(),
            key: format!("{}.{}", self.section, key),
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }

    /// Finite and > 0.
    pub(crate) fn positive(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.err(key, v, "a finite number > 0"))
        }
    }

    /// Finite and >= 0.
    pub(crate) fn non_negative(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(self.err(key, v, "a finite number >= 0"))
        }
    }

    /// Finite and within [lo, hi].
    pub(crate) fn within(&self, key: &str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(())
        } else {
            Err(self.err(key, v, &format!("a number in [{lo}, {hi}]")))
        }
    }

    /// An efficiency: finite, > 0 and <= 1.
    pub(crate) fn efficiency(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 && v <= 1.0 {
            Ok(())
        } else {
            Err(self.err(key, v, "an efficiency in (0, 1]"))
        }
    }

    /// Wraps a table error with the file and key.
    pub(crate) fn table<T>(&self, key: &str, r: Result<T, TableError>) -> Result<T, ConfigError> {
        r.map_err(|source| ConfigError::Table {
            file: format!("{}: key `{}.{}`", self.file, self.section, key),
            source,
        })
    }
}

/// Paths of the map files, relative to `plant.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataFiles {
    /// Engine BSFC grid, g/kWh, torque rows x speed columns.
    pub engine_bsfc_csv: String,
    /// Engine full-load torque curve.
    pub engine_max_torque_csv: String,
    /// Motor + inverter efficiency grid, speed rows x signed torque columns.
    pub motor_efficiency_csv: String,
    /// Motor continuous torque curve.
    pub motor_max_torque_csv: String,
}

/// Loads on the high-voltage bus that run whatever the drivetrain does (`[accessories]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccessoryParams {
    /// The low-voltage loads (control units, fuel pump, ignition, cooling fan, steering) as
    /// drawn from the HV battery through the DC/DC converter, W; constant over the run.
    pub electrical_load_w: f64,
}

/// Highest accessory load accepted, W (a car's 12 V system supplies a few kW at most).
pub const MAX_ACCESSORY_LOAD_W: f64 = 5000.0;

impl AccessoryParams {
    fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Check::new(file, "accessories");
        c.within(
            "electrical_load_w",
            self.electrical_load_w,
            0.0,
            MAX_ACCESSORY_LOAD_W,
        )
    }
}

/// Numerical settings of the drivetrain solver (not physics; kept in config so that no number
/// hides in code).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NumericsParams {
    /// |slip| below this counts as zero for locking, rad/s.
    pub lock_slip_tolerance_rad_s: f64,
    /// A locked coupling holds while |required torque| <= capacity + this, N m.
    pub capacity_tolerance_nm: f64,
    /// Pump drag on the input shaft ramps in linearly below this speed, rad/s.
    pub drag_regularization_rad_s: f64,
    /// A free shaft slower than this is at rest, rad/s (ends decays before subnormal numbers).
    pub rest_speed_rad_s: f64,
    /// A pressure within this of its target takes the target, Pa (same reason).
    pub pressure_snap_pa: f64,
}

impl NumericsParams {
    fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Check::new(file, "numerics");
        c.positive("lock_slip_tolerance_rad_s", self.lock_slip_tolerance_rad_s)?;
        c.non_negative("capacity_tolerance_nm", self.capacity_tolerance_nm)?;
        c.positive("drag_regularization_rad_s", self.drag_regularization_rad_s)?;
        c.within("rest_speed_rad_s", self.rest_speed_rad_s, 0.0, 1.0e-3)?;
        c.within("pressure_snap_pa", self.pressure_snap_pa, 0.0, 1.0)
    }
}

/// Everything in `plant.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// Map files.
    pub data: DataFiles,
    /// Vehicle and road.
    pub vehicle: VehicleParams,
    /// Cycle-following driver.
    pub driver: DriverParams,
    /// Engine.
    pub engine: EngineParams,
    /// Starter-generator.
    pub isg: IsgParams,
    /// Traction motor.
    pub motor: MotorParams,
    /// High-voltage battery.
    pub battery: BatteryParams,
    /// Mode clutch pressure dynamics.
    pub mode_clutch: ModeClutchParams,
    /// Transmission element dynamics and shifting.
    pub transmission: TransmissionParams,
    /// Shift-quality measurement.
    pub shift_quality: crate::shift_quality::ShiftQualityParams,
    /// Loads on the high-voltage bus besides the drivetrain's.
    pub accessories: AccessoryParams,
    /// Solver numerics.
    pub numerics: NumericsParams,
}

impl PlantParams {
    /// Parses and validates `plant.toml` text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let p: PlantParams = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_string(),
            message: e.to_string(),
        })?;
        p.validate(file)?;
        Ok(p)
    }

    /// Checks every value's range.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        self.vehicle.validate(file)?;
        self.driver.validate(file)?;
        self.engine.validate(file)?;
        self.isg.validate(file)?;
        self.motor.validate(file)?;
        self.battery.validate(file)?;
        self.mode_clutch.validate(file)?;
        self.transmission.validate(file)?;
        self.shift_quality.validate(file)?;
        self.accessories.validate(file)?;
        self.numerics.validate(file)
    }
}

/// A grid read from a map file: row axis x column axis, values row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Source file.
    pub file: String,
    /// Row axis name from the header's first cell (before the backslash).
    pub row_name: String,
    /// Column axis name (after the backslash).
    pub col_name: String,
    /// Row breakpoints.
    pub rows: Vec<f64>,
    /// Column breakpoints.
    pub cols: Vec<f64>,
    /// Values, row-major.
    pub values: Vec<f64>,
    /// 1-based line number of each data row.
    pub lines: Vec<usize>,
}

/// A curve read from a two-column file.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Source file.
    pub file: String,
    /// Column names.
    pub names: [String; 2],
    /// Abscissa.
    pub x: Vec<f64>,
    /// Ordinate.
    pub y: Vec<f64>,
}

/// The CSV text of a map or curve file: `#` comments and blank lines skipped, rows numbered by
/// line.
fn data_lines(text: &str, file: &str) -> Result<CsvText, ConfigError> {
    CsvText::parse(text, file).map_err(|e| match e {
        CsvError::NoHeader { file } => ConfigError::Data {
            file,
            row: 0,
            message: "no header row".into(),
        },
        CsvError::Syntax { file, row, message } => ConfigError::Data { file, row, message },
        e => ConfigError::Data {
            file: file.to_string(),
            row: 0,
            message: e.to_string(),
        },
    })
}

fn parse_num(file: &str, row: usize, column: &str, s: &str) -> Result<f64, ConfigError> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(ConfigError::Data {
            file: file.to_string(),
            row,
            message: format!("column `{column}`: `{}` is not a finite number", s.trim()),
        }),
    }
}

impl Grid {
    /// Parses a grid file: `#` comment lines, a header `rowname\colname,c1,c2,...`, then rows
    /// `r,v1,v2,...`. Axes must rise strictly.
    pub fn parse(text: &str, file: &str) -> Result<Self, ConfigError> {
        let csv = data_lines(text, file)?;
        let hrow = csv.header().line();
        let cells = csv.header().fields();
        let (row_name, col_name) = match cells[0].split_once('\\') {
            Some((a, b)) => (a.to_string(), b.to_string()),
            None => (cells[0].to_string(), String::new()),
        };
        let mut cols = Vec::with_capacity(cells.len().saturating_sub(1));
        for c in &cells[1..] {
            cols.push(parse_num(file, hrow, &format!("header {col_name}"), c)?);
        }
        let mut rows = Vec::new();
        let mut values = Vec::new();
        let mut line_nos = Vec::new();
        for r in csv.rows() {
            let (row, f) = (r.line(), r.fields());
            if f.len() != cells.len() {
                return Err(ConfigError::Data {
                    file: file.to_string(),
                    row,
                    message: format!("{} fields, the header has {}", f.len(), cells.len()),
                });
            }
            rows.push(parse_num(file, row, &row_name, &f[0])?);
            for (j, v) in f[1..].iter().enumerate() {
                values.push(parse_num(
                    file,
                    row,
                    &format!("{col_name} = {}", cols[j]),
                    v,
                )?);
            }
            line_nos.push(row);
        }
        let rising = |row: usize, name: &str, what: &str, v: &[f64]| -> Result<(), ConfigError> {
            match v.windows(2).position(|w| w[1] <= w[0]) {
                Some(i) => Err(ConfigError::Data {
                    file: file.to_string(),
                    row,
                    message: format!(
                        "{what} `{name}`: {} follows {}; allowed: strictly increasing values",
                        v[i + 1],
                        v[i]
                    ),
                }),
                None => Ok(()),
            }
        };
        rising(hrow, &col_name, "header axis", &cols)?;
        if let Some(i) = rows.windows(2).position(|w| w[1] <= w[0]) {
            rising(line_nos[i + 1], &row_name, "row axis", &rows[i..i + 2])?;
        }
        let g = Grid {
            file: file.to_string(),
            row_name,
            col_name,
            rows,
            cols,
            values,
            lines: line_nos,
        };
        g.table()?;
        Ok(g)
    }

    /// The grid as a bilinear table (rows = first axis).
    pub fn table(&self) -> Result<Table2, ConfigError> {
        Table2::new(
            &self.row_name,
            self.rows.clone(),
            &self.col_name,
            self.cols.clone(),
            "values",
            self.values.clone(),
        )
        .map_err(|source| ConfigError::Table {
            file: self.file.clone(),
            source,
        })
    }
}

impl Curve {
    /// Parses a two-column file with a header; x must rise strictly.
    pub fn parse(text: &str, file: &str) -> Result<Self, ConfigError> {
        let csv = data_lines(text, file)?;
        let names = csv.header().fields();
        if names.len() != 2 {
            return Err(ConfigError::Data {
                file: file.to_string(),
                row: 1,
                message: format!("header has {} columns; a curve has 2", names.len()),
            });
        }
        let mut x: Vec<f64> = Vec::new();
        let mut y = Vec::new();
        for r in csv.rows() {
            let (row, f) = (r.line(), r.fields());
            if f.len() != 2 {
                return Err(ConfigError::Data {
                    file: file.to_string(),
                    row,
                    message: format!("{} fields; a curve row has 2", f.len()),
                });
            }
            let xv = parse_num(file, row, &names[0], &f[0])?;
            if let Some(&prev) = x.last() {
                if xv <= prev {
                    return Err(ConfigError::Data {
                        file: file.to_string(),
                        row,
                        message: format!(
                            "column `{}`: {xv} follows {prev}; allowed: strictly increasing values",
                            names[0]
                        ),
                    });
                }
            }
            x.push(xv);
            y.push(parse_num(file, row, &names[1], &f[1])?);
        }
        let c = Curve {
            file: file.to_string(),
            names: [names[0].to_string(), names[1].to_string()],
            x,
            y,
        };
        c.table()?;
        Ok(c)
    }

    /// The curve as a linear table.
    pub fn table(&self) -> Result<Table1, ConfigError> {
        Table1::new(
            &self.names[0],
            self.x.clone(),
            &self.names[1],
            self.y.clone(),
        )
        .map_err(|source| ConfigError::Table {
            file: self.file.clone(),
            source,
        })
    }
}

/// The complete plant configuration.
#[derive(Debug, Clone)]
pub struct PlantConfig {
    /// Where `plant.toml` came from (for messages).
    pub origin: String,
    /// `plant.toml`.
    pub plant: PlantParams,
    /// `gear_train.toml`.
    pub gear_train: crate::transmission::GearTrainConfig,
    /// `hydraulics.toml`.
    pub hydraulics: crate::hydraulics::HydraulicsParams,
    /// Engine BSFC grid, g/kWh (rows torque N m, columns speed rpm), unscaled source map.
    pub engine_bsfc: Grid,
    /// Engine full-load torque, N m over rpm, unscaled.
    pub engine_max_torque: Curve,
    /// Motor efficiency grid (rows speed rpm, columns signed torque N m), unscaled.
    pub motor_efficiency: Grid,
    /// Motor continuous torque, N m over rpm, unscaled.
    pub motor_max_torque: Curve,
    /// Where each file came from, one line each ("gear_train.toml: built in (none in DIR)").
    pub sources: Vec<String>,
}

impl PlantConfig {
    /// The built-in configuration: plant/config/*.toml and plant/data/*.csv as embedded at
    /// build time.
    pub fn builtin() -> Result<Self, ConfigError> {
        let origin = "plant/config/plant.toml (built-in)";
        let plant = PlantParams::from_toml_str(PLANT_TOML, origin)?;
        Self::builtin_maps(
            origin,
            plant,
            crate::transmission::GearTrainConfig::default_a6mf2h(),
            crate::hydraulics::HydraulicsParams::builtin()?,
        )
    }

    /// The built-in TOML texts of `plant.toml`, `gear_train.toml` and `hydraulics.toml`, in
    /// that order, so that a caller can change keys and build with
    /// [`PlantConfig::from_texts`].
    pub fn builtin_texts() -> [&'static str; 3] {
        [
            PLANT_TOML,
            crate::transmission::gear_train::DEFAULT_GEAR_TRAIN_TOML,
            crate::hydraulics::params::BUILTIN_TOML,
        ]
    }

    /// A configuration from the texts of `plant.toml`, `gear_train.toml` and
    /// `hydraulics.toml` (each validated as if loaded from the file named `origins[i]`), with
    /// the built-in maps.
    pub fn from_texts(texts: [&str; 3], origins: [&str; 3]) -> Result<Self, ConfigError> {
        let plant = PlantParams::from_toml_str(texts[0], origins[0])?;
        let gear_train = crate::transmission::GearTrainConfig::from_toml_str(texts[1], origins[1])?;
        let hydraulics = crate::hydraulics::HydraulicsParams::from_toml_str(texts[2], origins[2])?;
        Self::builtin_maps(origins[0], plant, gear_train, hydraulics)
    }

    fn builtin_maps(
        origin: &str,
        plant: PlantParams,
        gear_train: crate::transmission::GearTrainConfig,
        hydraulics: crate::hydraulics::HydraulicsParams,
    ) -> Result<Self, ConfigError> {
        Self::assemble(
            origin.to_string(),
            plant,
            gear_train,
            hydraulics,
            [
                (
                    ENGINE_BSFC_CSV,
                    "plant/data/engine_prius_jpn15_bsfc_gpkwh.csv (built-in)",
                ),
                (
                    ENGINE_MAX_TORQUE_CSV,
                    "plant/data/engine_saturn19_maxtorque.csv (built-in)",
                ),
                (
                    MOTOR_EFF_CSV,
                    "plant/data/motor_prius_jpn30_eff.csv (built-in)",
                ),
                (
                    MOTOR_MAX_TORQUE_CSV,
                    "plant/data/motor_prius_jpn30_maxtorque.csv (built-in)",
                ),
            ],
        )
    }

    /// Loads a configuration from `path`: either a folder holding `plant.toml` (and optionally
    /// `gear_train.toml` and `hydraulics.toml`), or the path of a `plant.toml` whose folder is
    /// searched for the other two. A missing `gear_train.toml` or `hydraulics.toml` means the
    /// built-in one. Map files are read from the `[data]` paths, relative to `plant.toml`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let (dir, plant_path) = if path.is_dir() {
            (path.to_path_buf(), path.join(PLANT_FILE))
        } else {
            (
                path.parent().map(Path::to_path_buf).unwrap_or_default(),
                path.to_path_buf(),
            )
        };
        let read = |p: &Path| -> Result<(String, String), ConfigError> {
            let name = p.display().to_string();
            std::fs::read_to_string(p)
                .map(|t| (t, name.clone()))
                .map_err(|e| ConfigError::Io {
                    file: name,
                    message: e.to_string(),
                })
        };
        let (text, origin) = read(&plant_path)?;
        let plant = PlantParams::from_toml_str(&text, &origin)?;

        let mut sources = vec![format!("{PLANT_FILE}: {origin}")];
        let mut note = |name: &str, p: &Path| {
            sources.push(if p.exists() {
                format!("{name}: {}", p.display())
            } else {
                format!("{name}: built in (none in {})", dir.display())
            })
        };
        let gt_path = dir.join(GEAR_TRAIN_FILE);
        note(GEAR_TRAIN_FILE, &gt_path);
        let hy_path = dir.join(HYDRAULICS_FILE);
        note(HYDRAULICS_FILE, &hy_path);
        let gear_train = if gt_path.exists() {
            let (t, name) = read(&gt_path)?;
            crate::transmission::GearTrainConfig::from_toml_str(&t, &name)?
        } else {
            crate::transmission::GearTrainConfig::default_a6mf2h()
        };
        let hydraulics = if hy_path.exists() {
            let (t, name) = read(&hy_path)?;
            crate::hydraulics::HydraulicsParams::from_toml_str(&t, &name)?
        } else {
            crate::hydraulics::HydraulicsParams::builtin()?
        };

        let d = &plant.data;
        // A data file that cannot be read is named with the plant.toml key that named it.
        let data = |key: &str, rel: &str| -> Result<(String, String), ConfigError> {
            read(&dir.join(rel)).map_err(|e| match e {
                ConfigError::Io { file, message } => ConfigError::Io {
                    file,
                    message: format!("{message} (named by {origin}, key data.{key} = '{rel}')"),
                },
                other => other,
            })
        };
        let files = [
            data("engine_bsfc_csv", &d.engine_bsfc_csv)?,
            data("engine_max_torque_csv", &d.engine_max_torque_csv)?,
            data("motor_efficiency_csv", &d.motor_efficiency_csv)?,
            data("motor_max_torque_csv", &d.motor_max_torque_csv)?,
        ];
        for (key, rel) in [
            ("engine_bsfc_csv", &d.engine_bsfc_csv),
            ("engine_max_torque_csv", &d.engine_max_torque_csv),
            ("motor_efficiency_csv", &d.motor_efficiency_csv),
            ("motor_max_torque_csv", &d.motor_max_torque_csv),
        ] {
            sources.push(format!("data.{key}: {}", dir.join(rel).display()));
        }
        let mut cfg = Self::assemble(
            origin,
            plant,
            gear_train,
            hydraulics,
            [
                (files[0].0.as_str(), files[0].1.as_str()),
                (files[1].0.as_str(), files[1].1.as_str()),
                (files[2].0.as_str(), files[2].1.as_str()),
                (files[3].0.as_str(), files[3].1.as_str()),
            ],
        )?;
        cfg.sources = sources;
        Ok(cfg)
    }

    fn assemble(
        origin: String,
        plant: PlantParams,
        gear_train: crate::transmission::GearTrainConfig,
        hydraulics: crate::hydraulics::HydraulicsParams,
        data: [(&str, &str); 4],
    ) -> Result<Self, ConfigError> {
        let engine_bsfc = Grid::parse(data[0].0, data[0].1)?;
        let engine_max_torque = Curve::parse(data[1].0, data[1].1)?;
        let motor_efficiency = Grid::parse(data[2].0, data[2].1)?;
        let motor_max_torque = Curve::parse(data[3].0, data[3].1)?;
        crate::engine::validate_maps(&engine_bsfc, &engine_max_torque)?;
        crate::engine::check_coverage(&plant.engine, &engine_bsfc, &engine_max_torque)?;
        crate::motor::validate_maps(&motor_efficiency, &motor_max_torque)?;
        Ok(Self {
            origin,
            plant,
            gear_train,
            hydraulics,
            engine_bsfc,
            engine_max_torque,
            motor_efficiency,
            motor_max_torque,
            sources: Vec::new(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_configuration_loads() {
        PlantConfig::builtin().unwrap();
    }

    #[test]
    fn unknown_key_is_refused_naming_file_and_key() {
        let text = PLANT_TOML.replace("[vehicle]\n", "[vehicle]\nmass_lb = 3.0\n");
        let e = PlantParams::from_toml_str(&text, "x/plant.toml").unwrap_err();
        let m = e.to_string();
        assert!(m.contains("x/plant.toml") && m.contains("mass_lb"), "{m}");
    }

    #[test]
    fn negative_mass_is_refused_naming_the_key_and_value() {
        let text = PLANT_TOML.replace("mass_kg = 1704.0", "mass_kg = -5.0");
        let e = PlantParams::from_toml_str(&text, "p.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.toml: key `vehicle.mass_kg` = -5; allowed: a finite number > 0"
        );
    }

    #[test]
    fn efficiency_above_one_is_refused() {
        let text = PLANT_TOML.replace("efficiency = 0.85 ", "efficiency = 1.2 ");
        let e = PlantParams::from_toml_str(&text, "p.toml").unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("isg.efficiency") && m.contains("1.2") && m.contains("(0, 1]"),
            "{m}"
        );
    }

    #[test]
    fn motor_map_efficiency_above_one_names_file_and_row() {
        let text = MOTOR_EFF_CSV.replacen("0.5320", "1.5320", 1);
        let g = Grid::parse(&text, "eff.csv").unwrap();
        let e =
            crate::motor::validate_maps(&g, &Curve::parse(MOTOR_MAX_TORQUE_CSV, "t.csv").unwrap())
                .unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("eff.csv") && m.contains("row 5") && m.contains("1.532"),
            "{m}"
        );
    }

    #[test]
    fn non_monotone_map_axis_names_file_and_breakpoint() {
        let text = ENGINE_BSFC_CSV.replacen(",1500,", ",900,", 1);
        let e = Grid::parse(&text, "bsfc.csv").unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("bsfc.csv") && m.contains("speed_rpm") && m.contains("900"),
            "{m}"
        );
        let text = ENGINE_MAX_TORQUE_CSV.replacen("1500,", "900,", 1);
        let e = Curve::parse(&text, "tq.csv").unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("tq.csv: row 4") && m.contains("strictly increasing"),
            "{m}"
        );
    }

    #[test]
    fn malformed_map_cell_names_row_and_column() {
        let text = ENGINE_BSFC_CSV.replacen("402.4", "abc", 1);
        let e = Grid::parse(&text, "bsfc.csv").unwrap_err();
        let m = e.to_string();
        assert!(m.contains("bsfc.csv: row 5") && m.contains("abc"), "{m}");
    }
}
