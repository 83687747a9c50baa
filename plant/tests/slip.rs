//! Issue 3: with element pressure too low for the torque, slip is detected (with time and
//! element); with the optimal pressure plus margin (paper Sec. 3.4: P_req + Phys + Pkiss) it is
//! not. A stall test: friction brakes hold the car, the motor pushes 150 N m through 1st gear.

use plant::hydraulics::lcsv_current_for_line_pressure_a;
use plant::transmission::GearTrain;
use plant::{Cycle, Plant, PlantConfig, Totals};
use shm_schema::{ControlCommand, Header};

const TORQUE_NM: f64 = 150.0;

/// Runs the stall test with the engaged elements commanded to `element_pa` and the line to
/// `line_pa`.
fn stall(line_pa: f64, element_pa: f64) -> Totals {
    let cfg = PlantConfig::builtin().unwrap();
    let gt = GearTrain::solve(&cfg.gear_train).unwrap();
    let cycle = Cycle::from_csv_str("time_s,speed_kmh\n0,0\n5,0\n", "stall").unwrap();
    let mut plant = Plant::new(&cfg, cycle).unwrap();
    let first = gt.gear(1).unwrap();
    while plant.step_index() < plant.total_steps() {
        let t = plant.step_index() as f64 * 1e-3;
        let mut c = ControlCommand {
            header: Header::new(plant.step_index(), 0),
            gear_cmd: 1,
            lcsv_current_a: lcsv_current_for_line_pressure_a(&cfg.hydraulics, line_pa),
            line_pressure_target_pa: line_pa,
            eop_speed_rad_s: 220.0,
            friction_brake_torque_nm: 4000.0,
            // Torque once the pressures have settled.
            motor_torque_nm: if t >= 1.5 { TORQUE_NM } else { 0.0 },
            ..ControlCommand::default()
        };
        for &i in &first.engaged {
            c.element_pressure_pa[i] = element_pa;
        }
        plant.step(&c);
    }
    plant.totals().clone()
}

/// P_req = max over engaged i of |N_i| T / C_i; margin = Phys + max Pkiss (paper eqs. 11-14).
fn required_and_margin() -> (f64, f64, usize) {
    let cfg = PlantConfig::builtin().unwrap();
    let gt = GearTrain::solve(&cfg.gear_train).unwrap();
    let g = gt.gear(1).unwrap();
    let (mut req, mut worst, mut kiss) = (0.0, 0, 0.0f64);
    for &i in &g.engaged {
        let e = &gt.elements[i];
        let p = g.torque_ratio[i].abs() * TORQUE_NM / e.capacity_nm_per_pa;
        if p > req {
            req = p;
            worst = i;
        }
        kiss = kiss.max(e.kiss_pressure_pa);
    }
    let phys = cfg.hydraulics.regulator.hysteresis_bar * 1e5;
    (req, phys + kiss, worst)
}

#[test]
fn slip_is_detected_when_element_pressure_is_too_low_for_the_torque() {
    let (req, margin, worst) = required_and_margin();
    // Line at the optimal value, but the elements get only 60 % of what they need above kiss.
    let cfg = PlantConfig::builtin().unwrap();
    let gt = GearTrain::solve(&cfg.gear_train).unwrap();
    let low = gt.elements[worst].kiss_pressure_pa + 0.6 * req;
    let t = stall(req + margin, low);
    assert!(t.slip_events >= 1, "{t:?}");
    let ev = t.slip_log[0];
    assert_eq!(
        ev.element as usize, worst,
        "the element with the largest |N_i| / C_i slips"
    );
    assert_eq!(ev.gear, 1);
    assert!(
        ev.time_s >= 1.5 && ev.time_s < 1.6,
        "slip at {} s",
        ev.time_s
    );
    assert!(t.energy.gearbox_slip_j > 0.0);
}

#[test]
fn no_slip_with_the_optimal_pressure_plus_margin() {
    let (req, margin, _) = required_and_margin();
    let p = req + margin;
    let t = stall(p, p);
    assert_eq!(t.slip_events, 0, "{:?}", t.slip_log);
    assert_eq!(t.slip_steps, 0);
}

#[test]
fn three_percent_below_the_requirement_already_slips() {
    let (req, margin, worst) = required_and_margin();
    let cfg = PlantConfig::builtin().unwrap();
    let gt = GearTrain::solve(&cfg.gear_train).unwrap();
    let p = gt.elements[worst].kiss_pressure_pa + 0.97 * req;
    let t = stall(req + margin, p);
    assert!(t.slip_events >= 1);
}
