//! Issue 14: the HPCU sustains charge by its own SOC feedback on any standard cycle, under both
//! line-pressure strategies, and nothing slips.

use controller::{Calibration, OolCalibration};
use hil_tools::ool;
use hil_tools::study::run_with;
use plant::config::{Grid, PlantConfig};
use plant::cycle::Cycle;
use shm_schema::Strategy;

/// Largest |SOC end - SOC start| allowed (issue 14).
const DSOC_MAX: f64 = 0.05;

fn cycles() -> [(&'static str, Cycle); 2] {
    let hwfet = concat!(env!("CARGO_MANIFEST_DIR"), "/../plant/data/hwfet.csv");
    [
        ("FTP-72", Cycle::resolve("ftp72").expect("ftp72")),
        ("HWFET", Cycle::resolve(hwfet).expect("hwfet.csv")),
    ]
}

#[test]
fn soc_ends_within_0_05_of_its_start_on_ftp72_and_hwfet_under_both_strategies_without_slip() {
    let cfg = PlantConfig::builtin().unwrap();
    let cal = Calibration::builtin().unwrap();
    for (name, cycle) in cycles() {
        for strategy in [Strategy::Existing, Strategy::Optimal] {
            let s = run_with(&cfg, &cal, &cycle, strategy).expect("run");
            let dsoc = s.soc_end - s.soc_start;
            assert!(
                dsoc.abs() <= DSOC_MAX,
                "{name} {strategy}: SOC {} -> {} (dSOC {dsoc:+.4})",
                s.soc_start,
                s.soc_end
            );
            assert_eq!(s.slip_events, 0, "{name} {strategy}: slip");
        }
    }
}

#[test]
fn without_the_soc_feedback_the_highway_fills_the_battery() {
    // The negative control: the feedback and the kinetic reserve off, HWFET ends far above
    // its start, so the test above can fail.
    let cfg = PlantConfig::builtin().unwrap();
    let mut cal = Calibration::builtin().unwrap();
    cal.controller.hpcu.soc_feedback_kw_per_soc = 0.0;
    cal.controller.hpcu.kinetic_soc_reserve_at_100_kmh = 0.0;
    let [_, (_, hwfet)] = cycles();
    let s = run_with(&cfg, &cal, &hwfet, Strategy::Existing).expect("run");
    assert!(
        s.soc_end - s.soc_start > DSOC_MAX,
        "SOC {} -> {}",
        s.soc_start,
        s.soc_end
    );
}

/// HWFET fuel the car's EPA label implies, g: 40 mpg highway, unadjusted by EPA's label formula
/// 1/(0.001376 + 1.3466/HWFET) to about 57 mpg, 4.1 L/100 km over 16.51 km at 0.745 kg/L
/// (../shared/reference/data/SOURCES.md).
const HWFET_LABEL_G: f64 = 505.0;

/// The plant and calibration as they were before the Atkinson map: the Saturn 1.9 L BSFC map at
/// the full-load curve's scale (1.28) and the optimal operating line `hil ool` derives from it.
fn saturn_map(cfg: &mut PlantConfig, cal: &mut Calibration) {
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../plant/data/");
    let read = |f: &str| std::fs::read_to_string(format!("{data}{f}")).expect(f);
    let bsfc = read("engine_saturn19_bsfc_gpkwh.csv");
    let full = read("engine_saturn19_maxtorque.csv");
    let k = cfg.plant.engine.torque_scale;
    cfg.engine_bsfc = Grid::parse(&bsfc, "engine_saturn19_bsfc_gpkwh.csv").unwrap();
    cfg.plant.engine.bsfc_torque_scale = k;
    let map = ool::parse_bsfc(&bsfc, "saturn").unwrap();
    let full = ool::parse_max_torque(&full, "saturn").unwrap();
    let line = ool::render(&ool::derive(&map, &full, k, k), "saturn", k);
    cal.ool = OolCalibration::from_toml_str(&line, "saturn ool").unwrap();
}

#[test]
fn hwfet_is_within_10_percent_of_the_label_on_the_atkinson_map_and_not_on_the_saturn_map() {
    let [_, (_, hwfet)] = cycles();
    let cfg = PlantConfig::builtin().unwrap();
    let cal = Calibration::builtin().unwrap();
    for strategy in [Strategy::Existing, Strategy::Optimal] {
        let s = run_with(&cfg, &cal, &hwfet, strategy).expect("run");
        let off = s.fuel_soc_corrected_g / HWFET_LABEL_G - 1.0;
        assert!(
            off.abs() <= 0.10,
            "{strategy}: HWFET takes {:.1} g SOC-corrected, label {HWFET_LABEL_G} g ({:+.1} %)",
            s.fuel_soc_corrected_g,
            100.0 * off
        );
    }
    // The negative control: the same plant on the conventional engine's map burns more than
    // 10 % above the label, so the bound above can fail and the map is what meets it.
    let (mut cfg, mut cal) = (cfg, cal);
    saturn_map(&mut cfg, &mut cal);
    let s = run_with(&cfg, &cal, &hwfet, Strategy::Existing).expect("run");
    assert!(
        s.fuel_soc_corrected_g > 1.10 * HWFET_LABEL_G,
        "on the Saturn map HWFET takes {:.1} g",
        s.fuel_soc_corrected_g
    );
}

#[test]
fn ev_glide_is_deterministic_charge_sustaining_and_lowers_the_highway_fuel() {
    let cfg = PlantConfig::builtin().unwrap();
    let [_, (_, hwfet)] = cycles();
    let run = |glide: bool| {
        let mut cal = Calibration::builtin().unwrap();
        cal.controller.hpcu.ev_glide = glide;
        run_with(&cfg, &cal, &hwfet, Strategy::Existing).expect("run")
    };
    let (on, off) = (run(true), run(false));
    assert_eq!(
        run(true).trace_digest,
        on.trace_digest,
        "EV glide is deterministic"
    );
    for (name, s) in [("glide", &on), ("no glide", &off)] {
        assert!(
            (s.soc_end - s.soc_start).abs() <= DSOC_MAX,
            "{name}: SOC {} -> {}",
            s.soc_start,
            s.soc_end
        );
        assert_eq!(s.slip_events, 0, "{name}: slip");
        assert_eq!(s.out_of_band_s, 0.0, "{name}: out of EPA's speed band");
    }
    assert!(
        on.fuel_soc_corrected_g < off.fuel_soc_corrected_g,
        "HWFET {:.1} g with the glide, {:.1} g without",
        on.fuel_soc_corrected_g,
        off.fuel_soc_corrected_g
    );
}
