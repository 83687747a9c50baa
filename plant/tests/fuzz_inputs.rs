//! Malformed input to every plant loader never panics, and a rejection names the file it was
//! given: plant.toml (alone and through `PlantConfig::load`), gear_train.toml (parse and
//! solve), hydraulics.toml, runner.toml, the drive-cycle CSV and the map/curve CSVs. Each file
//! is mutated by truncation at a byte offset, byte flips, a value replaced by a wrong type,
//! +-1e308, NaN or inf, a duplicated key or row, a deleted line, or emptied.

mod fuzz_support;

use std::path::{Path, PathBuf};

use fuzz_support::{apply, cases, check_answer, every_float_key_rejects_nonfinite, mutation};
use plant::config::{Curve, Grid, PlantParams};
use plant::hydraulics::HydraulicsParams;
use plant::runner::RunnerConfig;
use plant::transmission::{GearTrain, GearTrainConfig};
use plant::{Cycle, Plant, PlantConfig};
use proptest::prelude::*;

const PLANT_TOML: &str = include_str!("../config/plant.toml");
const GEAR_TRAIN_TOML: &str = include_str!("../config/gear_train.toml");
const HYDRAULICS_TOML: &str = include_str!("../config/hydraulics.toml");
const RUNNER_TOML: &str = include_str!("../config/runner.toml");
const FTP72_CSV: &str = include_str!("../data/ftp72.csv");
const BSFC_CSV: &str = include_str!("../data/engine_prius_jpn15_bsfc_gpkwh.csv");
const MAX_TORQUE_CSV: &str = include_str!("../data/engine_saturn19_maxtorque.csv");

proptest! {
    #![proptest_config(cases(3000))]

    #[test]
    fn mutated_plant_toml_never_panics_and_a_rejection_names_the_file(m in mutation()) {
        let origin = "fuzz/plant.toml";
        let text = apply(PLANT_TOML, &m, false);
        let r = PlantParams::from_toml_str(&text, origin);
        check_answer(&r, origin, &m, PLANT_TOML, false)?;
    }

    #[test]
    fn mutated_gear_train_toml_never_panics_in_parse_or_solve(m in mutation()) {
        let origin = "fuzz/gear_train.toml";
        let text = apply(GEAR_TRAIN_TOML, &m, false);
        let r = GearTrainConfig::from_toml_str(&text, origin)
            .and_then(|cfg| GearTrain::solve(&cfg));
        check_answer(&r, origin, &m, GEAR_TRAIN_TOML, false)?;
    }

    #[test]
    fn mutated_hydraulics_toml_never_panics_and_a_rejection_names_the_file(m in mutation()) {
        let origin = "fuzz/hydraulics.toml";
        let text = apply(HYDRAULICS_TOML, &m, false);
        let r = HydraulicsParams::from_toml_str(&text, origin);
        check_answer(&r, origin, &m, HYDRAULICS_TOML, false)?;
    }

    #[test]
    fn mutated_runner_toml_never_panics_and_a_rejection_names_the_file(m in mutation()) {
        let origin = "fuzz/runner.toml";
        let text = apply(RUNNER_TOML, &m, false);
        let r = RunnerConfig::from_toml_str(&text, origin);
        check_answer(&r, origin, &m, RUNNER_TOML, false)?;
    }

    #[test]
    fn mutated_cycle_csv_never_panics_and_a_rejection_names_the_file(m in mutation()) {
        let origin = "fuzz/cycle.csv";
        let text = apply(FTP72_CSV, &m, true);
        let r = Cycle::from_csv_str(&text, origin);
        check_answer(&r, origin, &m, FTP72_CSV, true)?;
        if let Ok(c) = r {
            // An accepted cycle is usable: finite, non-negative speed, increasing time.
            prop_assert!(c.duration_s().is_finite() && c.duration_s() > 0.0);
            prop_assert!(c.speed_mps().iter().all(|v| v.is_finite() && *v >= 0.0));
            prop_assert!(c.time_s().windows(2).all(|w| w[1] > w[0]));
        }
    }

    #[test]
    fn mutated_map_and_curve_csv_never_panic(m in mutation()) {
        let origin = "fuzz/engine_bsfc.csv";
        let text = apply(BSFC_CSV, &m, true);
        let r = Grid::parse(&text, origin).and_then(|g| g.table().map(|_| ()));
        check_answer(&r, origin, &m, BSFC_CSV, true)?;
        let origin = "fuzz/engine_max_torque.csv";
        let text = apply(MAX_TORQUE_CSV, &m, true);
        let r = Curve::parse(&text, origin);
        check_answer(&r, origin, &m, MAX_TORQUE_CSV, true)?;
    }
}

/// A copy of the built-in config/ and data/ folders in a fresh temp dir.
fn config_copy(tag: &str) -> PathBuf {
    let root = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("plant-fuzz-{tag}"));
    let _ = std::fs::remove_dir_all(&root);
    let src = Path::new(env!("CARGO_MANIFEST_DIR"));
    for sub in ["config", "data"] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
        for e in std::fs::read_dir(src.join(sub)).unwrap() {
            let e = e.unwrap();
            if e.path().is_file() {
                std::fs::copy(e.path(), root.join(sub).join(e.file_name())).unwrap();
            }
        }
    }
    root
}

proptest! {
    #![proptest_config(cases(96))]

    /// The whole configuration folder with one of its three TOML files mutated: the load never
    /// panics, a rejection names the mutated file, and an accepted configuration builds a
    /// plant without panicking.
    #[test]
    fn mutated_config_folder_loads_or_names_the_file(which in 0usize..3, m in mutation()) {
        let root = config_copy("folder");
        let (name, base) = [
            ("plant.toml", PLANT_TOML),
            ("gear_train.toml", GEAR_TRAIN_TOML),
            ("hydraulics.toml", HYDRAULICS_TOML),
        ][which];
        let path = root.join("config").join(name);
        std::fs::write(&path, apply(base, &m, false)).unwrap();
        let r = PlantConfig::load(&root.join("config"));
        check_answer(&r, &path.display().to_string(), &m, base, false)?;
        if let Ok(cfg) = r {
            let _ = Plant::new(&cfg, Cycle::builtin_ftp72().slice(0.0, 2.0));
        }
        std::fs::remove_dir_all(&root).unwrap();
    }
}

/// Every float-valued key of a TOML file: NaN, inf and -inf in its place are rejected, and the
/// message names the file and the key.
#[test]
fn plant_toml_rejects_nonfinite_in_every_float_key() {
    every_float_key_rejects_nonfinite(PLANT_TOML, "fuzz/plant.toml", PlantParams::from_toml_str);
}

#[test]
fn hydraulics_toml_rejects_nonfinite_in_every_float_key() {
    every_float_key_rejects_nonfinite(
        HYDRAULICS_TOML,
        "fuzz/hydraulics.toml",
        HydraulicsParams::from_toml_str,
    );
}

#[test]
fn gear_train_toml_rejects_nonfinite_in_every_float_key() {
    every_float_key_rejects_nonfinite(GEAR_TRAIN_TOML, "fuzz/gear_train.toml", |s, o| {
        GearTrainConfig::from_toml_str(s, o).and_then(|c| GearTrain::solve(&c))
    });
}

#[test]
fn runner_toml_rejects_nonfinite_in_every_float_key() {
    every_float_key_rejects_nonfinite(RUNNER_TOML, "fuzz/runner.toml", RunnerConfig::from_toml_str);
}

#[test]
fn empty_files_are_rejected_by_every_plant_loader() {
    assert!(PlantParams::from_toml_str("", "e/plant.toml").is_err());
    assert!(HydraulicsParams::from_toml_str("", "e/hydraulics.toml").is_err());
    assert!(RunnerConfig::from_toml_str("", "e/runner.toml").is_err());
    assert!(GearTrainConfig::from_toml_str("", "e/gear_train.toml")
        .and_then(|c| GearTrain::solve(&c))
        .is_err());
    let e = Cycle::from_csv_str("", "e/cycle.csv")
        .unwrap_err()
        .to_string();
    assert!(e.contains("e/cycle.csv"), "{e}");
}
