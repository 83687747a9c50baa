//! `hil ool`: derive the engine's optimal operating line (OOL) from its BSFC map and write it as
//! the controller's calibration file `controller/calibration/engine_ool.toml`.
//!
//! At each speed column n of the map, the OOL torque is the brake torque of least brake-specific
//! fuel consumption within the full-load curve:
//!
//! T_OOL(n) = s_b * argmin_{T <= s T_max(n) / s_b} bsfc(n, T)
//!
//! with bsfc linear in T between the map's torque rows (so the minimum lies on a row or on the
//! full-load limit), s_b the BSFC map's torque scale and s the full-load curve's, both from the
//! plant configuration (the map is a 1.5 L engine's, the curve a 1.9 L engine's, each scaled to
//! the 2.4 L target; TARGET_HEV.md), T_max the full-load curve of the source file. Where several
//! torques share the least BSFC (the map's plateaus) the lowest is taken: the same fuel per kWh
//! with less surplus to store. The paper's HEV split (section 4.2.2) runs the engine on this line.
//!
//! Inputs come from the plant configuration (`[data]` and `[engine] torque_scale`,
//! `bsfc_torque_scale` of plant.toml),
//! so the line always matches the map the plant burns fuel by.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use hil_common::csv::CsvText;
use hil_common::table;

use crate::BadInput;

/// Options of `hil ool`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Plant configuration whose engine map and torque scale the line is derived from.
    #[arg(long, default_value_os_t = default_plant_config())]
    pub plant_config: PathBuf,
    /// Where to write the calibration file.
    #[arg(long, default_value_os_t = default_output())]
    pub output: PathBuf,
    /// Only compare the derivation with the file at --output; exit 1 if they differ.
    #[arg(long)]
    pub check: bool,
}

/// The workspace's plant configuration.
pub fn default_plant_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../plant/config/plant.toml")
}

/// The workspace's engine OOL calibration file.
pub fn default_output() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../controller/calibration/engine_ool.toml")
}

/// One point of the line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OolPoint {
    /// Engine speed, rpm.
    pub speed_rpm: f64,
    /// Brake torque of least BSFC (scaled to the target engine), N m.
    pub torque_nm: f64,
    /// BSFC there, g/kWh.
    pub bsfc_g_per_kwh: f64,
}

/// A BSFC grid: torque rows x speed columns, g/kWh.
#[derive(Debug, Clone, PartialEq)]
pub struct BsfcMap {
    /// Speed columns, rpm.
    pub speed_rpm: Vec<f64>,
    /// Torque rows, N m (source engine).
    pub torque_nm: Vec<f64>,
    /// bsfc[row][col], g/kWh.
    pub bsfc: Vec<Vec<f64>>,
}

fn bad(msg: String) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg))
}

/// The CSV text of a map file (`#` comments and blank lines skipped, rows numbered by line).
fn read_csv(text: &str, file: &str) -> Result<CsvText> {
    CsvText::parse(text, file).map_err(|e| bad(e.to_string()))
}

fn parse_num(file: &str, line: usize, col: usize, s: &str) -> Result<f64> {
    let v: f64 = s.trim().parse().map_err(|_| {
        bad(format!(
            "{file}: line {line}, column {col}: '{s}' is not a number"
        ))
    })?;
    if !v.is_finite() {
        return Err(bad(format!(
            "{file}: line {line}, column {col}: {v} is not finite"
        )));
    }
    Ok(v)
}

fn check_rising(file: &str, what: &str, v: &[f64]) -> Result<()> {
    for i in 1..v.len() {
        if v[i] <= v[i - 1] {
            return Err(bad(format!(
                "{file}: {what} must rise strictly, but entry {i} ({}) does not exceed entry {} ({})",
                v[i],
                i - 1,
                v[i - 1]
            )));
        }
    }
    Ok(())
}

/// Parses the BSFC CSV: `#` comment lines, a header `torque_Nm\speed_rpm,<speeds>`, then one
/// row per torque.
pub fn parse_bsfc(text: &str, file: &str) -> Result<BsfcMap> {
    let csv = read_csv(text, file)?;
    let hl = csv.header().line();
    let speed_rpm = csv
        .header()
        .fields()
        .iter()
        .enumerate()
        .skip(1)
        .map(|(c, s)| parse_num(file, hl, c + 1, s))
        .collect::<Result<Vec<_>>>()?;
    if speed_rpm.is_empty() {
        return Err(bad(format!(
            "{file}: line {hl}: header has no speed columns"
        )));
    }
    check_rising(file, "the speed columns", &speed_rpm)?;
    let mut torque_nm = Vec::new();
    let mut bsfc = Vec::new();
    for r in csv.rows() {
        let (ln, cells) = (r.line(), r.fields());
        if cells.len() != speed_rpm.len() + 1 {
            return Err(bad(format!(
                "{file}: line {ln}: {} cells; allowed: {} (torque + one per speed column)",
                cells.len(),
                speed_rpm.len() + 1
            )));
        }
        torque_nm.push(parse_num(file, ln, 1, &cells[0])?);
        let row = cells[1..]
            .iter()
            .enumerate()
            .map(|(c, s)| parse_num(file, ln, c + 2, s))
            .collect::<Result<Vec<_>>>()?;
        if let Some(v) = row.iter().find(|v| **v <= 0.0) {
            return Err(bad(format!(
                "{file}: line {ln}: BSFC {v} g/kWh; allowed: above 0"
            )));
        }
        bsfc.push(row);
    }
    if torque_nm.len() < 2 {
        return Err(bad(format!(
            "{file}: {} torque rows; allowed: at least 2",
            torque_nm.len()
        )));
    }
    check_rising(file, "the torque rows", &torque_nm)?;
    Ok(BsfcMap {
        speed_rpm,
        torque_nm,
        bsfc,
    })
}

/// Parses the full-load CSV: header `speed_rpm,max_torque_Nm`, then rows.
pub fn parse_max_torque(text: &str, file: &str) -> Result<(Vec<f64>, Vec<f64>)> {
    let mut n = Vec::new();
    let mut t = Vec::new();
    for r in read_csv(text, file)?.rows() {
        let (ln, cells) = (r.line(), r.fields());
        if cells.len() != 2 {
            return Err(bad(format!(
                "{file}: line {ln}: {} cells; allowed: 2",
                cells.len()
            )));
        }
        n.push(parse_num(file, ln, 1, &cells[0])?);
        t.push(parse_num(file, ln, 2, &cells[1])?);
    }
    if n.is_empty() {
        return Err(bad(format!("{file}: no rows")));
    }
    check_rising(file, "speed_rpm", &n)?;
    Ok((n, t))
}

/// The full-load curve at `v`: slope form on the segment to the left of a breakpoint, the last
/// breakpoint included ([`table::eval_slope_left_closed`]).
fn interp(x: &[f64], y: &[f64], v: f64) -> f64 {
    table::eval_slope_left_closed(x, y, v)
}

/// The line at every speed column of the map.
pub fn derive(
    map: &BsfcMap,
    full_load: &(Vec<f64>, Vec<f64>),
    full_load_scale: f64,
    torque_scale: f64,
) -> Vec<OolPoint> {
    let mut out = Vec::with_capacity(map.speed_rpm.len());
    for (c, &n) in map.speed_rpm.iter().enumerate() {
        // The full-load limit in the map's own torque units.
        let t_max = interp(&full_load.0, &full_load.1, n) * full_load_scale / torque_scale;
        let col: Vec<f64> = map.bsfc.iter().map(|r| r[c]).collect();
        // Candidates: every torque row within the full-load limit, and the limit itself.
        let mut best: Option<(f64, f64)> = None;
        let mut consider = |t: f64, b: f64| match best {
            Some((_, bb)) if b >= bb => {}
            _ => best = Some((t, b)),
        };
        for (i, &t) in map.torque_nm.iter().enumerate() {
            if t <= t_max {
                consider(t, col[i]);
            }
        }
        if t_max >= map.torque_nm[0] && t_max <= map.torque_nm[map.torque_nm.len() - 1] {
            consider(t_max, interp(&map.torque_nm, &col, t_max));
        }
        if let Some((t, b)) = best {
            out.push(OolPoint {
                speed_rpm: n,
                torque_nm: t * torque_scale,
                bsfc_g_per_kwh: b,
            });
        }
    }
    out
}

/// The calibration file text for a line.
pub fn render(points: &[OolPoint], source: &str, torque_scale: f64) -> String {
    let list = |f: &dyn Fn(&OolPoint) -> f64| {
        points
            .iter()
            .map(|p| format!("{:.3}", f(p)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Engine optimal operating line: brake torque of least BSFC at each speed."
    );
    let _ = writeln!(
        s,
        "# [D] written by `hil ool` from the plant's engine map; do not edit by hand:"
    );
    let _ = writeln!(
        s,
        "# regenerate with `hil ool` (a test keeps this file equal to the derivation)."
    );
    let _ = writeln!(s, "source = \"{source}\"");
    let _ = writeln!(s, "torque_scale = {torque_scale}");
    let _ = writeln!(s, "speed_rpm = [{}]", list(&|p| p.speed_rpm));
    let _ = writeln!(s, "torque_nm = [{}]", list(&|p| p.torque_nm));
    let _ = writeln!(s, "bsfc_g_per_kwh = [{}]", list(&|p| p.bsfc_g_per_kwh));
    s
}

/// Reads the plant configuration and derives the file text.
pub fn derive_from_plant_config(plant_config: &Path) -> Result<String> {
    let file = plant_config.display().to_string();
    let text = std::fs::read_to_string(plant_config)
        .map_err(|e| bad(format!("{file}: cannot read: {e}")))?;
    let v: toml::Table = toml::from_str(&text).map_err(|e| bad(format!("{file}: {e}")))?;
    let get_str = |table: &str, key: &str| -> Result<String> {
        v.get(table)
            .and_then(|t| t.get(key))
            .and_then(|x| x.as_str())
            .map(str::to_owned)
            .ok_or_else(|| {
                bad(format!(
                    "{file}: key `{table}.{key}` missing or not a string"
                ))
            })
    };
    let get_scale = |key: &str| -> Result<f64> {
        let scale = v
            .get("engine")
            .and_then(|t| t.get(key))
            .and_then(|x| x.as_float())
            .ok_or_else(|| {
                bad(format!(
                    "{file}: key `engine.{key}` missing or not a number"
                ))
            })?;
        if !(scale > 0.0 && scale.is_finite()) {
            return Err(bad(format!(
                "{file}: key `engine.{key}` = {scale}; allowed: above 0"
            )));
        }
        Ok(scale)
    };
    let full_scale = get_scale("torque_scale")?;
    let scale = get_scale("bsfc_torque_scale")?;
    let dir = plant_config.parent().unwrap_or(Path::new("."));
    let bsfc_rel = get_str("data", "engine_bsfc_csv")?;
    let max_rel = get_str("data", "engine_max_torque_csv")?;
    let read = |rel: &str| -> Result<(String, String)> {
        let p = dir.join(rel);
        let f = p.display().to_string();
        let t = std::fs::read_to_string(&p).map_err(|e| bad(format!("{f}: cannot read: {e}")))?;
        Ok((t, f))
    };
    let (bt, bf) = read(&bsfc_rel)?;
    let (mt, mf) = read(&max_rel)?;
    let map = parse_bsfc(&bt, &bf)?;
    let full = parse_max_torque(&mt, &mf)?;
    let points = derive(&map, &full, full_scale, scale);
    let name = Path::new(&bsfc_rel)
        .file_name()
        .map_or(bsfc_rel.clone(), |n| n.to_string_lossy().into_owned());
    Ok(render(
        &points,
        &format!("plant/data/{name} x engine.bsfc_torque_scale of plant/config/plant.toml"),
        scale,
    ))
}

/// Runs the subcommand.
pub fn main(args: Args) -> Result<ExitCode> {
    let text = derive_from_plant_config(&args.plant_config)?;
    // The text must load as the controller's calibration before it is written.
    controller::OolCalibration::from_toml_str(&text, "derived engine_ool.toml")
        .map_err(|e| bad(e.to_string()))?;
    if args.check {
        let committed = std::fs::read_to_string(&args.output)
            .with_context(|| format!("reading {}", args.output.display()))?;
        if committed == text {
            crate::outln!("{} matches the derivation", args.output.display());
            return Ok(ExitCode::SUCCESS);
        }
        eprintln!(
            "{} differs from the derivation; run `hil ool` to regenerate",
            args.output.display()
        );
        return Ok(ExitCode::from(crate::exit::FAULT));
    }
    std::fs::write(&args.output, &text)
        .with_context(|| format!("writing {}", args.output.display()))?;
    crate::out!("{text}");
    crate::outln!("wrote {}", args.output.display());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn committed_engine_ool_equals_the_derivation() {
        let derived = derive_from_plant_config(&default_plant_config()).unwrap();
        let committed = std::fs::read_to_string(default_output()).unwrap();
        assert_eq!(
            committed, derived,
            "engine_ool.toml is stale: run `hil ool`"
        );
    }

    #[test]
    fn ool_picks_least_bsfc_within_full_load() {
        let map = parse_bsfc(
            "# c\nt\\n,1000,2000\n10,400,380\n20,300,250\n30,280,260\n",
            "m.csv",
        )
        .unwrap();
        let full = (vec![1000.0, 2000.0], vec![25.0, 40.0]);
        let p = derive(&map, &full, 2.0, 2.0);
        // 1000 rpm: row 30 lies beyond full load (25); at the limit the interpolated BSFC is
        // 290, below row 20's 300, so the limit wins.
        assert_eq!(p[0].torque_nm, 50.0);
        assert!((p[0].bsfc_g_per_kwh - 290.0).abs() < 1e-12);
        // 2000 rpm: least BSFC on row 20.
        assert_eq!(p[1].torque_nm, 40.0);
        assert_eq!(p[1].bsfc_g_per_kwh, 250.0);
    }

    #[test]
    fn the_full_load_limit_is_taken_to_the_maps_torque_scale() {
        // Map of a smaller engine scaled by 2, full-load curve given for the target (scale 1):
        // 25 N m of the target is 12.5 N m of the map, where the limit (BSFC 400 + 0.25 x -100
        // = 375) beats row 10's 400.
        let map = parse_bsfc("t\\n,1000\n10,400\n20,300\n", "m.csv").unwrap();
        let p = derive(&map, &(vec![1000.0], vec![25.0]), 1.0, 2.0);
        assert_eq!(p[0].torque_nm, 25.0);
        assert!((p[0].bsfc_g_per_kwh - 375.0).abs() < 1e-12);
    }

    #[test]
    fn plateau_takes_the_lowest_torque() {
        let map = parse_bsfc("t\\n,1000\n10,300\n20,250\n30,250\n", "m.csv").unwrap();
        let p = derive(&map, &(vec![1000.0], vec![100.0]), 1.0, 1.0);
        assert_eq!(p[0].torque_nm, 20.0);
    }

    #[test]
    fn bad_bsfc_files_name_file_and_line() {
        let e = parse_bsfc("t\\n,1000,900\n10,1,2\n20,1,2\n", "m.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("m.csv") && e.contains("speed columns"), "{e}");
        let e = parse_bsfc("t\\n,1000\n10,x\n20,1\n", "m.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("'x'"), "{e}");
        let e = parse_bsfc("t\\n,1000\n20,1\n10,1\n", "m.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("torque rows"), "{e}");
    }
}
