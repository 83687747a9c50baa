//! Issue 3: bad input gets a clear error naming the file and the key or row: negative mass, an
//! efficiency above 1, a map whose axis is not monotone, and cycle CSVs with a missing column,
//! non-increasing time, or negative or non-finite speed.

use std::path::{Path, PathBuf};

use plant::{Cycle, PlantConfig};

/// A copy of the built-in configuration folder layout (config/ + data/) in a temp dir.
fn config_copy(tag: &str) -> PathBuf {
    let root =
        std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("plant-bad-input-{tag}"));
    let _ = std::fs::remove_dir_all(&root);
    let src = Path::new(env!("CARGO_MANIFEST_DIR"));
    for sub in ["config", "data"] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
        for e in std::fs::read_dir(src.join(sub)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), root.join(sub).join(e.file_name())).unwrap();
        }
    }
    root
}

fn edit(path: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.contains(from), "{from} not in {}", path.display());
    std::fs::write(path, text.replacen(from, to, 1)).unwrap();
}

fn load_err(root: &Path) -> String {
    PlantConfig::load(&root.join("config"))
        .unwrap_err()
        .to_string()
}

#[test]
fn a_copy_of_the_builtin_folder_loads() {
    let root = config_copy("ok");
    let cfg = PlantConfig::load(&root.join("config")).unwrap();
    assert_eq!(cfg.plant, PlantConfig::builtin().unwrap().plant);
    PlantConfig::load(&root.join("config").join("plant.toml")).unwrap();
}

#[test]
fn negative_mass_names_file_key_value_and_range() {
    let root = config_copy("mass");
    let file = root.join("config/plant.toml");
    edit(&file, "mass_kg = 1704.0", "mass_kg = -1704.0");
    let m = load_err(&root);
    assert!(
        m.contains("plant.toml") && m.contains("vehicle.mass_kg") && m.contains("-1704"),
        "{m}"
    );
    assert!(m.contains("allowed"), "{m}");
}

#[test]
fn a_negative_accessory_load_and_a_map_short_of_full_load_are_refused_at_load() {
    let root = config_copy("accessory");
    let file = root.join("config/plant.toml");
    edit(
        &file,
        "electrical_load_w = 350.0",
        "electrical_load_w = -350.0",
    );
    let m = load_err(&root);
    assert!(
        m.contains("plant.toml")
            && m.contains("accessories.electrical_load_w")
            && m.contains("-350"),
        "{m}"
    );
    assert!(m.contains("allowed"), "{m}");
    // Scaled by 1.28 instead of 1.6, the Atkinson map's top row (135 N m) reaches 172.8 N m,
    // short of the 211.7 N m full load: its fuel there would be held at the edge.
    let root = config_copy("coverage");
    let file = root.join("config/plant.toml");
    edit(&file, "bsfc_torque_scale = 1.6", "bsfc_torque_scale = 1.28");
    let m = load_err(&root);
    assert!(
        m.contains("engine_prius_jpn15_bsfc_gpkwh.csv")
            && m.contains("172.8 N m")
            && m.contains("211.7 N m")
            && m.contains("allowed"),
        "{m}"
    );
}

#[test]
fn efficiency_above_one_names_file_and_key() {
    let root = config_copy("eff");
    edit(
        &root.join("config/plant.toml"),
        "efficiency = 0.85 ",
        "efficiency = 1.05 ",
    );
    let m = load_err(&root);
    assert!(
        m.contains("plant.toml") && m.contains("isg.efficiency") && m.contains("1.05"),
        "{m}"
    );
}

#[test]
fn motor_map_efficiency_above_one_names_the_data_file_and_row() {
    let root = config_copy("map-eff");
    edit(
        &root.join("data/motor_prius_jpn30_eff.csv"),
        "0.6840,0.7030",
        "1.6840,0.7030",
    );
    let m = load_err(&root);
    assert!(
        m.contains("motor_prius_jpn30_eff.csv") && m.contains("row 6") && m.contains("1.684"),
        "{m}"
    );
}

#[test]
fn non_monotone_map_axis_names_the_data_file_and_breakpoint() {
    let root = config_copy("axis");
    edit(
        &root.join("data/engine_prius_jpn15_bsfc_gpkwh.csv"),
        ",3000,3250,",
        ",3250,3000,",
    );
    let m = load_err(&root);
    assert!(
        m.contains("engine_prius_jpn15_bsfc_gpkwh.csv: row 3") && m.contains("3000 follows 3250"),
        "{m}"
    );
    let root = config_copy("axis-row");
    edit(
        &root.join("data/engine_prius_jpn15_bsfc_gpkwh.csv"),
        "42.44,",
        "30.00,",
    );
    let m = load_err(&root);
    assert!(
        m.contains("engine_prius_jpn15_bsfc_gpkwh.csv: row 8") && m.contains("30 follows 34.04"),
        "{m}"
    );
}

#[test]
fn unknown_key_and_missing_data_file_are_named() {
    let root = config_copy("key");
    edit(
        &root.join("config/plant.toml"),
        "[battery]\n",
        "[battery]\ncapacity_mah = 5200.0\n",
    );
    let m = load_err(&root);
    assert!(
        m.contains("plant.toml") && m.contains("capacity_mah"),
        "{m}"
    );
    let root = config_copy("file");
    std::fs::remove_file(root.join("data/engine_saturn19_maxtorque.csv")).unwrap();
    let m = load_err(&root);
    assert!(
        m.contains("engine_saturn19_maxtorque.csv") && m.contains("cannot read"),
        "{m}"
    );
}

fn cycle_err(name: &str, text: &str) -> String {
    let path =
        std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("plant-cycle-{name}.csv"));
    std::fs::write(&path, text).unwrap();
    let m = Cycle::resolve(path.to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(m.contains(&path.display().to_string()), "{m}");
    m
}

#[test]
fn cycle_csv_errors_name_the_file_row_and_column() {
    let m = cycle_err("missing", "time_s,kmh\n0,0\n1,2\n");
    assert!(m.contains("speed_kmh") && m.contains("row 1"), "{m}");
    let m = cycle_err("time", "time_s,speed_kmh\n0,0\n1,2\n0.5,3\n");
    assert!(
        m.contains("row 4") && m.contains("time_s") && m.contains("increasing"),
        "{m}"
    );
    let m = cycle_err("neg", "time_s,speed_kmh\n0,0\n1,-3\n");
    assert!(
        m.contains("row 3") && m.contains("speed_kmh") && m.contains("-3"),
        "{m}"
    );
    let m = cycle_err("nan", "time_s,speed_kmh\n0,0\n1,nan\n");
    assert!(m.contains("row 3") && m.contains("NaN"), "{m}");
    let m = cycle_err("text", "time_s,speed_kmh\n0,0\n1,fast\n");
    assert!(m.contains("row 3") && m.contains("fast"), "{m}");
    assert!(Cycle::resolve("ftp72").is_ok());
    let m = Cycle::resolve("/nonexistent/cycle.csv")
        .unwrap_err()
        .to_string();
    assert!(m.contains("/nonexistent/cycle.csv"), "{m}");
}
