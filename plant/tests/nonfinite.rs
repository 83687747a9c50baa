//! Issue 3: `Plant::step` never panics and keeps a finite state when fed non-finite or absurd
//! commands (the runner rejects such commands; the plant must survive them anyway).

use plant::{Cycle, Plant, PlantConfig};
use shm_schema::{ControlCommand, MAX_ELEMENTS};

#[test]
fn nan_inf_and_huge_commands_leave_the_state_finite() {
    let cfg = PlantConfig::builtin().unwrap();
    let cycle = Cycle::from_csv_str("time_s,speed_kmh\n0,0\n3,30\n", "c").unwrap();
    let mut plant = Plant::new(&cfg, cycle).unwrap();
    let values = [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1e300,
        -1e300,
        0.0,
        200.0,
    ];
    let mut k = 0usize;
    while plant.step_index() < plant.total_steps() {
        let v = values[k % values.len()];
        let w = values[(k / 7) % values.len()];
        let c = ControlCommand {
            engine_torque_nm: v,
            isg_torque_nm: w,
            motor_torque_nm: v,
            friction_brake_torque_nm: w,
            mode_clutch_pressure_pa: v,
            element_pressure_pa: [w; MAX_ELEMENTS],
            lcsv_current_a: v,
            line_pressure_target_pa: w,
            eop_speed_rad_s: v,
            input_torque_est_nm: w,
            gear_cmd: (k % 9) as i32 - 1,
            engine_run: (k % 2) as u32,
            hpcu_mode: (k % 4) as u32,
            ..ControlCommand::default()
        };
        plant.step(&c);
        let s = plant.sensors();
        assert!(s.is_finite(), "step {k}: {s:?}");
        k += 1;
    }
    assert!(plant.totals().energy.residual_j().is_finite());
}
