//! Lever analysis of the A6MF2H gear train (issue 2): published ratios, the paper's closed-form
//! 1st-gear torque ratios, torque and power balance, kinematic consistency of engaged elements,
//! a property test over random tooth counts, and errors for bad configurations.

use plant::transmission::gear_train::DEFAULT_GEAR_TRAIN_TOML;
use plant::transmission::{
    ElementKind, GearSolution, GearTrain, GearTrainConfig, GearTrainError, PlanetaryKind,
};
use proptest::prelude::*;

fn builtin() -> GearTrain {
    GearTrain::solve(&GearTrainConfig::default_a6mf2h()).expect("built-in config solves")
}

fn planetary<'a>(cfg: &'a GearTrainConfig, name: &str) -> &'a plant::transmission::PlanetaryConfig {
    cfg.planetaries
        .iter()
        .find(|p| p.name == name)
        .expect("set exists")
}

/// Checks every balance the issue asks for on one solved train; returns the worst residual.
fn balances(gt: &GearTrain, cfg: &GearTrainConfig) -> f64 {
    let mut worst: f64 = 0.0;
    for g in &gt.gears {
        worst = worst.max(gear_residual(gt, cfg, g));
    }
    worst
}

fn gear_residual(gt: &GearTrain, cfg: &GearTrainConfig, g: &GearSolution) -> f64 {
    let w = &g.shaft_speed_ratio;
    let mut worst: f64 = 0.0;
    // Torque balance of the whole train: input + brake reactions + load = 0 (clutch torques are
    // internal and cancel).
    let brakes: f64 = g
        .engaged
        .iter()
        .filter(|&&i| gt.elements[i].kind == ElementKind::Brake)
        .map(|&i| g.torque_ratio[i])
        .sum();
    worst = worst.max((1.0 + brakes - g.output_torque_ratio).abs());
    // Power balance: input power = output power (brakes still, clutches locked).
    let p_in = 1.0 * w[gt.input_shaft];
    let p_out = g.output_torque_ratio * w[gt.output_shaft];
    worst = worst.max((p_in - p_out).abs());
    // Output torque ratio equals the (signed) speed ratio.
    worst = worst.max((g.output_torque_ratio * w[gt.output_shaft] - 1.0).abs());
    for &i in &g.engaged {
        let e = &gt.elements[i];
        match e.kind {
            ElementKind::Brake => worst = worst.max(w[e.shafts[0]].abs()),
            ElementKind::Clutch => worst = worst.max((w[e.shafts[0]] - w[e.shafts[1]]).abs()),
        }
        assert!(
            g.torque_ratio[i].is_finite() && g.torque_ratio[i] != 0.0,
            "gear {} element {}",
            g.name,
            e.name
        );
    }
    for (i, n) in g.torque_ratio.iter().enumerate() {
        if !g.engaged.contains(&i) {
            assert_eq!(
                *n, 0.0,
                "gear {}: element {} not engaged but carries torque",
                g.name, gt.elements[i].name
            );
        }
    }
    // Every set's Willis equation holds for the reported speeds.
    for p in &cfg.planetaries {
        let (s, r) = (p.sun_teeth as f64, p.ring_teeth as f64);
        let ws = w[gt.shaft_index(&p.sun).expect("shaft")];
        let wr = w[gt.shaft_index(&p.ring).expect("shaft")];
        let wc = w[gt.shaft_index(&p.carrier).expect("shaft")];
        let res = match p.kind {
            PlanetaryKind::SinglePinion => ws * s + wr * r - wc * (s + r),
            PlanetaryKind::DoublePinion => ws * s - wr * r - wc * (s - r),
        };
        worst = worst.max(res.abs() / (s + r));
    }
    // Shaft by shaft, the external torques (input, load, element reactions) must be carried by
    // the sets on that shaft in their static splits 1 : R/S : -(1+R/S) or 1 : -R/S : R/S-1:
    // external[s] + sum_k lambda_k split_k[s] = 0 must have a solution lambda.
    let n = gt.shafts.len();
    let mut ext = vec![0.0; n];
    ext[gt.input_shaft] += 1.0;
    ext[gt.output_shaft] -= g.output_torque_ratio;
    for &i in &g.engaged {
        let e = &gt.elements[i];
        ext[e.shafts[0]] += g.torque_ratio[i];
        if let Some(&b) = e.shafts.get(1) {
            ext[b] -= g.torque_ratio[i];
        }
    }
    let a = nalgebra::DMatrix::from_fn(n, cfg.planetaries.len(), |row, k| {
        let p = &cfg.planetaries[k];
        let (s, r) = (p.sun_teeth as f64, p.ring_teeth as f64);
        let split = match p.kind {
            PlanetaryKind::SinglePinion => [1.0, r / s, -(1.0 + r / s)],
            PlanetaryKind::DoublePinion => [1.0, -r / s, r / s - 1.0],
        };
        let members = [&p.sun, &p.ring, &p.carrier];
        members
            .iter()
            .zip(split)
            .filter(|(m, _)| gt.shaft_index(m) == Some(row))
            .map(|(_, t)| t)
            .sum::<f64>()
    });
    let b = nalgebra::DVector::from_fn(n, |row, _| -ext[row]);
    let lambda = a
        .clone()
        .svd(true, true)
        .solve(&b, 1e-12)
        .expect("least squares");
    let residual = (a * lambda - b).amax();
    worst = worst.max(residual);
    worst
}

#[test]
fn ratios_match_published_a6mf2h_values_within_0_001() {
    let gt = builtin();
    let published = [
        (1, 4.212),
        (2, 2.637),
        (3, 1.800),
        (4, 1.386),
        (5, 1.000),
        (6, 0.772),
        (-1, 3.385),
    ];
    for (gear, r) in published {
        let g = gt.gear(gear).expect("gear in chart");
        assert!(
            (g.ratio - r).abs() < 0.001,
            "gear {gear}: ratio {} vs published {r}",
            g.ratio
        );
    }
    assert!(gt.gear(-1).expect("reverse").shaft_speed_ratio[gt.output_shaft] < 0.0);
    assert_eq!(gt.gears.len(), 7);
}

#[test]
fn first_gear_torque_ratios_match_paper_closed_form() {
    let cfg = GearTrainConfig::default_a6mf2h();
    let gt = builtin();
    let d = planetary(&cfg, "D");
    let a_set = planetary(&cfg, "A");
    let a = d.ring_teeth as f64 / d.sun_teeth as f64 - 1.0;
    let c = a_set.ring_teeth as f64 / a_set.sun_teeth as f64;
    let g1 = gt.gear(1).expect("1st");
    let ud = gt.element_index("UD").expect("UD");
    let lr = gt.element_index("LR").expect("LR");
    assert!(
        (g1.torque_ratio[ud] - (a + 1.0) / c).abs() < 1e-12,
        "N_UD = {}",
        g1.torque_ratio[ud]
    );
    assert!(
        (g1.torque_ratio[lr] - a).abs() < 1e-12,
        "N_LR = {}",
        g1.torque_ratio[lr]
    );
    assert_eq!(g1.engaged, vec![ud, lr]);
}

#[test]
fn every_gear_balances_torque_and_power_and_respects_engaged_elements() {
    let cfg = GearTrainConfig::default_a6mf2h();
    let gt = builtin();
    let worst = balances(&gt, &cfg);
    assert!(worst < 1e-12, "worst residual {worst:e}");
}

#[test]
fn element_order_is_wire_slot_order_and_mode_clutch_is_separate() {
    let gt = builtin();
    let names: Vec<&str> = gt.elements.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(names, ["UD", "LR", "26", "OD", "35R"]);
    assert_eq!(gt.shafts, ["IN", "S_A", "S_B", "C_BD", "R_AD", "OUT"]);
    assert!(gt.mode_clutch.shafts.is_empty());
    assert_eq!(gt.one_way_clutches.len(), 1);
    assert_eq!(gt.one_way_clutches[0].parallel_to, 1);
}

#[test]
fn direct_fifth_gear_splits_input_torque_between_od_and_35r() {
    // 5th is direct drive (all shafts at input speed); OD and 35R together carry the input torque.
    let gt = builtin();
    let g5 = gt.gear(5).expect("5th");
    assert!(g5.shaft_speed_ratio.iter().all(|w| (w - 1.0).abs() < 1e-12));
    let od = gt.element_index("OD").expect("OD");
    let c35 = gt.element_index("35R").expect("35R");
    assert!((g5.torque_ratio[od] + g5.torque_ratio[c35] - 1.0).abs() < 1e-12);
    assert!(
        (g5.torque_ratio[od] - 1.2955).abs() < 1e-3,
        "OD carries {}",
        g5.torque_ratio[od]
    );
}

#[test]
fn capacity_coefficients_follow_geometry() {
    let cfg = GearTrainConfig::default_a6mf2h();
    let gt = builtin();
    for (e, c) in gt.elements.iter().zip(&cfg.elements) {
        let (ri, ro) = (c.inner_radius_mm * 1e-3, c.outer_radius_mm * 1e-3);
        let r_eff = 2.0 * (ro.powi(3) - ri.powi(3)) / (3.0 * (ro * ro - ri * ri));
        let a = c.piston_area_cm2 * 1e-4;
        let want = c.friction_coefficient * r_eff * a * c.friction_surfaces as f64;
        assert!((e.capacity_nm_per_pa - want).abs() < 1e-15, "{}", e.name);
        assert!((e.kiss_pressure_pa - c.return_spring_force_n / a).abs() < 1e-9);
        assert!(
            e.kiss_pressure_pa > 0.8e5 && e.kiss_pressure_pa < 1.5e5,
            "{} Pkiss in TARGET_HEV range",
            e.name
        );
    }
}

#[test]
fn reflected_inertia_sums_shaft_inertias_by_speed_ratio_squared() {
    let gt = builtin();
    for g in &gt.gears {
        let want: f64 = gt
            .shaft_inertia_kg_m2
            .iter()
            .zip(&g.shaft_speed_ratio)
            .map(|(j, w)| j * w * w)
            .sum();
        assert!((g.reflected_inertia_kg_m2 - want).abs() < 1e-15);
        assert!(g.reflected_inertia_kg_m2 >= gt.shaft_inertia_kg_m2[gt.input_shaft]);
    }
}

fn with_teeth(a: (i64, i64), b: (i64, i64), d: (i64, i64)) -> GearTrainConfig {
    let mut cfg = GearTrainConfig::default_a6mf2h();
    for p in &mut cfg.planetaries {
        let (s, r) = match p.name.as_str() {
            "A" => a,
            "B" => b,
            _ => d,
        };
        p.sun_teeth = s;
        p.ring_teeth = r;
    }
    cfg
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn random_valid_tooth_counts_keep_every_balance(
        sa in 15i64..50, da in 10i64..70,
        sb in 15i64..50, db in 10i64..70,
        sd in 15i64..50, dd in 10i64..70,
    ) {
        let cfg = with_teeth((sa, sa + da), (sb, sb + db), (sd, sd + dd));
        let gt = GearTrain::solve(&cfg).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let worst = balances(&gt, &cfg);
        prop_assert!(worst < 1e-9, "worst residual {:e}", worst);
        // The paper's closed form holds for any teeth.
        let a = (sd + dd) as f64 / sd as f64 - 1.0;
        let c = (sa + da) as f64 / sa as f64;
        let g1 = gt.gear(1).expect("1st");
        prop_assert!((g1.torque_ratio[0] - (a + 1.0) / c).abs() < 1e-9);
        prop_assert!((g1.torque_ratio[1] - a).abs() < 1e-9);
    }
}

// ---- bad input ----

fn bad(toml: &str) -> GearTrainError {
    match GearTrainConfig::from_toml_str(toml, "bad_gear_train.toml") {
        Err(e) => e,
        Ok(cfg) => match GearTrain::solve(&cfg) {
            Err(e) => e,
            Ok(_) => panic!("config was accepted"),
        },
    }
}

fn replace_once(from: &str, to: &str) -> String {
    assert_eq!(
        DEFAULT_GEAR_TRAIN_TOML.matches(from).count(),
        1,
        "pattern {from:?} must be unique"
    );
    DEFAULT_GEAR_TRAIN_TOML.replacen(from, to, 1)
}

fn assert_names(e: &GearTrainError, parts: &[&str]) {
    let msg = e.to_string();
    assert!(msg.contains("bad_gear_train.toml"), "no file in: {msg}");
    for p in parts {
        assert!(msg.contains(p), "{p:?} missing in: {msg}");
    }
}

#[test]
fn builtin_solution_has_no_nan() {
    let gt = builtin();
    for g in &gt.gears {
        assert!(g.ratio.is_finite() && g.reflected_inertia_kg_m2.is_finite());
        assert!(g
            .torque_ratio
            .iter()
            .chain(&g.shaft_speed_ratio)
            .all(|v| v.is_finite()));
    }
}

#[test]
fn unknown_shaft_is_rejected_naming_key_and_known_shafts() {
    let e = bad(&replace_once("sun = \"S_A\"", "sun = \"S_Q\""));
    assert!(matches!(e, GearTrainError::UnknownShaft { .. }));
    assert_names(&e, &["planetary[0].sun", "S_Q", "unknown shaft", "S_A"]);
    let e = bad(&replace_once(
        "shafts = [\"S_B\", \"IN\"]",
        "shafts = [\"S_B\", \"INPUT\"]",
    ));
    assert_names(
        &e,
        &["element[4] (35R).shafts[1]", "INPUT", "unknown shaft"],
    );
}

#[test]
fn chart_leaving_a_gear_underdetermined_is_rejected() {
    let e = bad(&replace_once(
        "engaged = [\"UD\", \"26\"]",
        "engaged = [\"UD\"]",
    ));
    assert!(
        matches!(
            e,
            GearTrainError::Underdetermined {
                degrees_of_freedom: 2,
                ..
            }
        ),
        "{e:?}"
    );
    assert_names(
        &e,
        &[
            "gear[1] (2).engaged",
            "underdetermined",
            "2 degrees of freedom",
        ],
    );
}

#[test]
fn chart_locking_the_train_is_rejected_as_over_constrained() {
    let e = bad(&replace_once(
        "engaged = [\"UD\", \"26\"]",
        "engaged = [\"UD\", \"26\", \"LR\"]",
    ));
    assert!(matches!(e, GearTrainError::OverConstrained { .. }), "{e:?}");
    assert_names(&e, &["gear[1] (2).engaged", "over-constrained", "lock"]);
    // OD + LR: the input is tied to a held carrier.
    let e = bad(&replace_once(
        "engaged = [\"OD\", \"26\"]",
        "engaged = [\"OD\", \"LR\"]",
    ));
    assert_names(&e, &["gear[5] (6).engaged", "over-constrained"]);
}

#[test]
fn redundant_elements_are_rejected_as_statically_indeterminate() {
    // A second brake on C_BD duplicates LR: still one degree of freedom, but the split between
    // the two brakes is undefined.
    let extra = "[[element]]\nname = \"LR2\"\nkind = \"brake\"\nshafts = [\"C_BD\"]\n\
        friction_coefficient = 0.12\ninner_radius_mm = 70.0\nouter_radius_mm = 80.0\n\
        piston_area_cm2 = 80.0\nfriction_surfaces = 4\nreturn_spring_force_n = 900.0\n\n[[one_way_clutch]]";
    let s = replace_once("[[one_way_clutch]]", extra).replacen(
        "engaged = [\"UD\", \"LR\"]",
        "engaged = [\"UD\", \"LR\", \"LR2\"]",
        1,
    );
    let e = bad(&s);
    assert!(matches!(e, GearTrainError::OverConstrained { .. }), "{e:?}");
    assert_names(
        &e,
        &[
            "gear[0] (1).engaged",
            "redundant",
            "statically indeterminate",
        ],
    );
}

#[test]
fn zero_or_negative_teeth_are_rejected() {
    let e = bad(&replace_once("sun_teeth = 26 ", "sun_teeth = 0 "));
    assert_names(
        &e,
        &["planetary[1].sun_teeth (set B)", "= 0", "positive integer"],
    );
    let e = bad(&replace_once("ring_teeth = 76 ", "ring_teeth = -76 "));
    assert_names(
        &e,
        &["planetary[2].ring_teeth (set D)", "-76", "positive integer"],
    );
}

#[test]
fn ring_not_larger_than_sun_is_rejected() {
    let e = bad(&replace_once("ring_teeth = 83 ", "ring_teeth = 32 "));
    assert_names(
        &e,
        &[
            "planetary[0].ring_teeth (set A)",
            "= 32",
            "more teeth than its sun",
        ],
    );
    let e = bad(&replace_once("ring_teeth = 88 ", "ring_teeth = 20 "));
    assert_names(&e, &["planetary[1].ring_teeth", "more teeth than its sun"]);
}

#[test]
fn unknown_keys_are_rejected_with_their_name() {
    let e = bad(&replace_once(
        "input_shaft = \"IN\"",
        "input_shaft = \"IN\"\ngear_count = 6",
    ));
    assert!(matches!(e, GearTrainError::Parse { .. }));
    assert_names(&e, &["gear_count", "unknown field"]);
    let e = bad(&replace_once(
        "return_spring_force_n = 850.0",
        "return_spring_force_n = 850.0\nspring_rate_n_per_mm = 40.0",
    ));
    assert_names(&e, &["spring_rate_n_per_mm", "unknown field"]);
    let e = bad(&replace_once("IN = 0.012", "IN = 0.012\nSHAFT_X = 0.01"));
    assert_names(&e, &["shaft_inertia_kg_m2.SHAFT_X", "unknown shaft"]);
}

#[test]
fn unknown_element_in_chart_and_bad_geometry_are_rejected() {
    let e = bad(&replace_once(
        "engaged = [\"UD\", \"OD\"]",
        "engaged = [\"UD\", \"C3\"]",
    ));
    assert_names(
        &e,
        &[
            "gear[3] (4).engaged[1]",
            "C3",
            "unknown element",
            "UD, LR, 26, OD, 35R",
        ],
    );
    let e = bad(&replace_once(
        "inner_radius_mm = 72.0",
        "inner_radius_mm = 95.0",
    ));
    assert_names(
        &e,
        &[
            "element[0] (UD).outer_radius_mm",
            "larger than inner_radius_mm",
        ],
    );
    let e = bad(&replace_once(
        "piston_area_cm2 = 73.0",
        "piston_area_cm2 = nan",
    ));
    assert_names(&e, &["element[0] (UD).piston_area_cm2", "finite"]);
}

#[test]
fn reverse_number_must_match_a_reversing_chart_entry() {
    let e = bad(&replace_once("number = -1", "number = 7"));
    assert_names(&e, &["gear[6] (R).number", "reverse"]);
}

#[test]
fn one_way_clutch_must_parallel_a_brake_on_its_shaft() {
    let e = bad(&replace_once(
        "parallel_to = \"LR\"",
        "parallel_to = \"OD\"",
    ));
    assert_names(
        &e,
        &["one_way_clutch[0].parallel_to", "OD", "brake on shaft C_BD"],
    );
    let e = bad(&replace_once(
        "parallel_to = \"LR\"",
        "parallel_to = \"XX\"",
    ));
    assert_names(&e, &["one_way_clutch[0].parallel_to", "unknown element"]);
}
