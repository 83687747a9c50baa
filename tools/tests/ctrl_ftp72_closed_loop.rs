//! Closed loop over FTP-72 in process (the loop of `hil run --transport in-process`): the
//! controller's behaviour on the whole cycle, for both line-pressure strategies.
//!
//! Pins: the EPA speed tolerance everywhere, zero slip events (and slip once the map's pressure
//! margin is removed), Pmax for 0.8 s from the start of every shift, charge sustaining, and the
//! launch sequence of the paper's Figure 15 (moves off in EV near 347 s, HEV near 349 s, 1 -> 2
//! soon after).

use std::sync::OnceLock;

use closed_loop::{build_plant, ClosedLoop, InProcessSpec, Link};
use controller::line_pressure::LinePressureCalibration;
use controller::{Calibration, Controller};
use hil_tools::run::run_in_process;
use plant::runner::RunSummary;
use plant::transmission::gear_train::GearTrain;
use shm_schema::{HpcuMode, Strategy, STEP_S};

const MPH_TO_KMH: f64 = 1.609344;
/// EPA speed tolerance: +-2 mph within +-1 s of the schedule.
const EPA_SPEED_TOL_KMH: f64 = 2.0 * MPH_TO_KMH;
const EPA_TIME_TOL_S: f64 = 1.0;

/// One full-rate trace row, the columns these tests read.
#[derive(Clone, Copy)]
struct Row {
    time_s: f64,
    target_kmh: f64,
    speed_kmh: f64,
    gear: i32,
    gear_cmd: i32,
    mode: u32,
    line_cmd_bar: f64,
    line_bar: f64,
    slip: u8,
}

struct Run {
    rows: Vec<Row>,
    summary: RunSummary,
    p_max_bar: f64,
    nonfinite_states: u64,
}

fn closed_loop(strategy: Strategy, cal: Calibration) -> Run {
    let p_max_bar = cal.line_pressure.p_max_bar;
    let spec = InProcessSpec::new("ftp72", strategy, "ctrl-ftp72");
    let setup = build_plant(&spec.inputs, &spec.options).unwrap();
    let ctrl = Controller::try_new(cal, strategy).unwrap();
    let mut lp = ClosedLoop::new(setup, Link::in_process(ctrl), spec.options.clone()).unwrap();
    let mut rows = Vec::with_capacity(lp.total_steps() as usize);
    while let Some(r) = lp.step() {
        rows.push(Row {
            time_s: r.time_s,
            target_kmh: r.target_speed_kmh,
            speed_kmh: r.vehicle_speed_kmh,
            gear: r.gear,
            gear_cmd: r.gear_cmd,
            mode: r.mode,
            line_cmd_bar: r.line_pressure_cmd_bar,
            line_bar: r.line_pressure_bar,
            slip: r.slip,
        });
    }
    let nonfinite_states = match lp.link() {
        Link::InProcess(p) => p.controller().nonfinite_states(),
        Link::Shm(_) => unreachable!("an in-process loop"),
    };
    let out = lp.finish().unwrap();
    assert!(out.summary.exit_reason.is_completed());
    Run {
        rows,
        summary: out.summary,
        p_max_bar,
        nonfinite_states,
    }
}

fn runs() -> &'static [Run; 2] {
    static RUNS: OnceLock<[Run; 2]> = OnceLock::new();
    RUNS.get_or_init(|| {
        let a =
            std::thread::spawn(|| closed_loop(Strategy::Existing, Calibration::builtin().unwrap()));
        let b = closed_loop(Strategy::Optimal, Calibration::builtin().unwrap());
        [a.join().unwrap(), b]
    })
}

#[test]
fn this_loop_is_the_in_process_run_of_hil_run() {
    for run in runs() {
        let strategy = run.summary.strategy.unwrap();
        let s = run_in_process(&InProcessSpec::new("ftp72", strategy, "hil-run"), false)
            .unwrap()
            .summary;
        assert_eq!(
            s.trace_digest,
            run.summary.trace_digest,
            "{}",
            run.summary.strategy_name()
        );
        assert_eq!(s.steps as usize, run.rows.len());
    }
}

#[test]
fn ftp72_follows_the_trace_within_epa_tolerance_for_both_strategies() {
    for run in runs() {
        let rows = &run.rows;
        let w = (EPA_TIME_TOL_S / STEP_S).round() as usize;
        // Sliding min/max of the target over +-1 s, sampled every 10 ms.
        let mut worst = (0.0f64, 0.0f64);
        for i in (0..rows.len()).step_by(10) {
            let lo = i.saturating_sub(w);
            let hi = (i + w).min(rows.len() - 1);
            let (mn, mx) = rows[lo..=hi]
                .iter()
                .step_by(5)
                .chain(std::iter::once(&rows[hi]))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
                    (a.min(r.target_kmh), b.max(r.target_kmh))
                });
            let v = rows[i].speed_kmh;
            let excess = (v - (mx + EPA_SPEED_TOL_KMH)).max((mn - EPA_SPEED_TOL_KMH) - v);
            if excess > worst.0 {
                worst = (excess, rows[i].time_s);
            }
        }
        assert!(
            worst.0 <= 0.0,
            "{}: speed leaves the EPA band by {:.2} km/h at t = {:.2} s",
            run.summary.strategy_name(),
            worst.0,
            worst.1
        );
        // The summary's own books, over every step, agree.
        assert_eq!(
            run.summary.out_of_band_s,
            0.0,
            "{}",
            run.summary.strategy_name()
        );
        assert!(
            run.summary.speed_error_max_kmh > 0.0
                && run.summary.speed_error_max_kmh < EPA_SPEED_TOL_KMH,
            "{}: speed_error_max_kmh {}",
            run.summary.strategy_name(),
            run.summary.speed_error_max_kmh
        );
        assert!(
            run.summary.exit_detail.is_empty(),
            "{}",
            run.summary.exit_detail
        );
    }
}

#[test]
fn ftp72_has_no_slip_events_for_both_strategies() {
    for run in runs() {
        assert_eq!(
            run.summary.slip_events,
            0,
            "{}",
            run.summary.strategy_name()
        );
        assert!(
            run.rows.iter().all(|r| r.slip == 0),
            "{}",
            run.summary.strategy_name()
        );
        assert_eq!(run.nonfinite_states, 0);
    }
}

#[test]
fn every_shift_holds_pmax_for_0_8_s_in_the_trace() {
    for run in runs() {
        let rows = &run.rows;
        let hold = (0.8 / STEP_S).round() as usize;
        let mut shifts = 0;
        for i in 1..rows.len() {
            if rows[i].gear_cmd == rows[i - 1].gear_cmd {
                continue;
            }
            shifts += 1;
            let end = (i + hold).min(rows.len());
            for r in &rows[i..end] {
                assert!(
                    (r.line_cmd_bar - run.p_max_bar).abs() < 1e-9,
                    "{}: shift {} -> {} at t = {:.3} s: line command {:.3} bar at t = {:.3} s, not Pmax",
                    run.summary.strategy_name(),
                    rows[i - 1].gear_cmd,
                    rows[i].gear_cmd,
                    rows[i].time_s,
                    r.line_cmd_bar,
                    r.time_s
                );
            }
            // The actual line pressure gets there within the hold (regulator response).
            let peak = rows[i..end].iter().map(|r| r.line_bar).fold(0.0, f64::max);
            assert!(
                peak > run.p_max_bar - 1.0,
                "{}: shift at t = {:.3} s peaks at {peak:.2} bar",
                run.summary.strategy_name(),
                rows[i].time_s
            );
            // Pmax is released after the hold when no other shift follows within 0.5 s.
            let later = (end + 500).min(rows.len() - 1);
            if rows[i..=later]
                .iter()
                .all(|r| r.gear_cmd == rows[i].gear_cmd)
            {
                assert!(
                    rows[later].line_cmd_bar < run.p_max_bar,
                    "{}: Pmax still held 1.3 s after the shift at {:.3} s",
                    run.summary.strategy_name(),
                    rows[i].time_s
                );
            }
        }
        assert!(
            shifts >= 50,
            "{}: only {shifts} shifts",
            run.summary.strategy_name()
        );
        assert_eq!(
            shifts as u64, run.summary.shifts,
            "every commanded shift completes"
        );
    }
}

#[test]
fn ftp72_is_charge_sustaining_and_reports_soc_corrected_fuel() {
    for run in runs() {
        let s = &run.summary;
        assert!(
            (s.soc_end - s.soc_start).abs() <= 0.05,
            "{}: SOC {} -> {}",
            s.strategy_name(),
            s.soc_start,
            s.soc_end
        );
        assert!(s.fuel_soc_corrected_g.is_finite() && s.fuel_soc_corrected_g > 0.0);
        assert!(s.fuel_g > 0.0);
    }
}

#[test]
fn launch_at_347_s_is_in_ev_then_hev_near_349_s_then_first_to_second_as_in_figure_15() {
    for run in runs() {
        let name = run.summary.strategy_name();
        let after = |t: f64| run.rows.iter().filter(move |r| r.time_s >= t);
        let moves = after(340.0).find(|r| r.speed_kmh > 0.5).unwrap();
        assert!(
            (346.0..=348.0).contains(&moves.time_s),
            "{name}: moves off at {}",
            moves.time_s
        );
        assert_eq!(
            HpcuMode::from_u32(moves.mode),
            HpcuMode::Ev,
            "{name}: moves off in EV"
        );
        let hev = after(340.0)
            .find(|r| r.mode == HpcuMode::Hev as u32)
            .unwrap();
        assert!(
            (348.5..=350.5).contains(&hev.time_s),
            "{name}: HEV at {}",
            hev.time_s
        );
        let up12 = run
            .rows
            .windows(2)
            .find(|w| w[1].time_s > 340.0 && w[0].gear_cmd == 1 && w[1].gear_cmd == 2)
            .unwrap()[1];
        assert!(
            up12.time_s > hev.time_s && up12.time_s <= hev.time_s + 4.0,
            "{name}: 1 -> 2 at {}",
            up12.time_s
        );
        // Regenerative braking in the stop that follows (383-397 s).
        assert!(
            run.rows
                .iter()
                .any(|r| (383.0..397.0).contains(&r.time_s) && r.mode == HpcuMode::Regen as u32),
            "{name}: no regeneration in the 383-397 s stop"
        );
        // Engaged gear follows the command.
        assert!(run
            .rows
            .iter()
            .filter(|r| r.time_s > 360.0 && r.time_s < 361.0)
            .all(|r| r.gear == r.gear_cmd));
    }
}

/// The optimal map with Pmargin = Phys + Pkiss taken out: max(Pinit, max_i |N_i| T / C_i),
/// with the mode clutch (N = 1) in HEV, from the same gear train `hil map` reads.
fn margin_free(lp: &LinePressureCalibration) -> LinePressureCalibration {
    let train =
        GearTrain::solve(&plant::transmission::gear_train::GearTrainConfig::default_a6mf2h())
            .unwrap();
    let mut out = lp.clone();
    for g in out.gears.iter_mut() {
        let sol = train.gear(g.number).unwrap();
        for (j, &t) in lp.torque_grid_nm.iter().enumerate() {
            let ev = sol
                .engaged
                .iter()
                .map(|&i| sol.torque_ratio[i].abs() * t / train.elements[i].capacity_nm_per_pa)
                .fold(0.0, f64::max);
            let hev = ev.max(t / train.mode_clutch.capacity_nm_per_pa);
            let clamp = |p: f64| (p / 1e5).clamp(lp.p_init_bar, lp.p_max_bar);
            g.ev_bar[j] = clamp(ev);
            g.hev_bar[j] = clamp(hev);
        }
    }
    out
}

#[test]
fn removing_the_pressure_margin_makes_elements_slip() {
    let mut cal = Calibration::builtin().unwrap();
    let reduced = margin_free(&cal.line_pressure);
    assert!(reduced.gears[1]
        .ev_bar
        .iter()
        .zip(&cal.line_pressure.gears[1].ev_bar)
        .any(|(a, b)| a < b));
    cal.line_pressure = reduced;
    let run = closed_loop(Strategy::Optimal, cal);
    println!(
        "margin-free optimal map: {} slip events",
        run.summary.slip_events
    );
    assert!(
        run.summary.slip_events > 0,
        "without Pmargin the optimal map must let elements slip"
    );
}

#[test]
fn controller_mode_clutch_calibration_matches_the_gear_train() {
    // The HPCU's copy of the mode clutch (ramp start, slip-torque bound) is derived from the gear
    // train's [mode_clutch] table; a change there must show up here.
    let train =
        GearTrain::solve(&plant::transmission::gear_train::GearTrainConfig::default_a6mf2h())
            .unwrap();
    let cal = Calibration::builtin().unwrap();
    let m = &cal.controller.mode_change;
    let c_bar = train.mode_clutch.capacity_nm_per_pa * 1e5;
    let kiss_bar = train.mode_clutch.kiss_pressure_pa / 1e5;
    assert!(
        (m.mode_clutch_capacity_nm_per_bar - c_bar).abs() < 0.01 * c_bar,
        "{} vs {c_bar}",
        m.mode_clutch_capacity_nm_per_bar
    );
    assert!(
        (m.mode_clutch_kiss_bar - kiss_bar).abs() < 0.005,
        "{} vs {kiss_bar}",
        m.mode_clutch_kiss_bar
    );
    // The controller's published gear ratios agree with the lever analysis.
    for (i, r) in cal.controller.vehicle.gear_ratios.iter().enumerate() {
        let g = train.gear(i as i32 + 1).unwrap();
        assert!(
            (r - g.ratio).abs() < 1e-3,
            "gear {}: {r} vs {}",
            i + 1,
            g.ratio
        );
    }
}
