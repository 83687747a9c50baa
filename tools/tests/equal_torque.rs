//! Issue 14: the paper's "4th below 2nd" figure read from the map at equal input torque
//! approaches `1 - C_UD / (N_UD C_mode)` as the torque grows.

use controller::line_pressure::LinePressureCalibration;
use hil_tools::{equal_torque, map};
use plant::transmission::GearTrain;

fn limit_pct(train: &GearTrain) -> f64 {
    let ud = train
        .elements
        .iter()
        .position(|e| e.name == "UD")
        .expect("UD element");
    let n_ud = train.gear(2).expect("2nd").torque_ratio[ud].abs();
    equal_torque::limit_pct(
        train.elements[ud].capacity_nm_per_pa,
        n_ud,
        train.mode_clutch.capacity_nm_per_pa,
    )
}

#[test]
fn equal_torque_4th_below_2nd_approaches_the_capacity_limit_as_torque_grows() {
    let (cfg, lim) = map::builtin_inputs().expect("built-in inputs");
    let train = GearTrain::solve(&cfg).expect("solves");
    let limit = limit_pct(&train);
    assert!(limit > 0.0 && limit < 100.0, "limit {limit}");

    // The lever analysis without floor or cap: the gap to the limit shrinks towards zero.
    let (g2, g4) = (train.gear(2).unwrap(), train.gear(4).unwrap());
    let r = |t: f64| {
        let p2 = map::required_pa(&train, g2, true, &lim, t);
        let p4 = map::required_pa(&train, g4, true, &lim, t);
        100.0 * (p2 - p4) / p2
    };
    let mut last_gap = f64::INFINITY;
    for t in [100.0, 300.0, 1e3, 1e4, 1e5, 1e7] {
        let gap = (limit - r(t)).abs();
        assert!(gap < last_gap, "gap {gap} at {t} N m did not shrink");
        last_gap = gap;
    }
    assert!(last_gap < 1e-3, "gap at 1e7 N m: {last_gap} points");

    // The committed map (what the TCU runs) rises towards the limit over the torques where
    // neither gear is at Pinit or Pmax, and stays below it.
    let lp = LinePressureCalibration::builtin();
    let mut last = f64::NEG_INFINITY;
    for k in 0..=11 {
        let t = 150.0 + 25.0 * k as f64;
        let v = equal_torque::fourth_below_second_hev_pct(&lp, t);
        assert!(v > last, "r({t}) = {v} does not rise (previous {last})");
        assert!(v < limit, "r({t}) = {v} above the limit {limit}");
        last = v;
    }
    // The mean over a range lies between its ends.
    let mean = equal_torque::mean_over_range_pct(&lp, 150.0, 250.0);
    assert!(
        mean > equal_torque::fourth_below_second_hev_pct(&lp, 150.0)
            && mean < equal_torque::fourth_below_second_hev_pct(&lp, 250.0)
    );
}
