//! A scripted control sequence for plant tests and the step benchmark: a small, deterministic
//! stand-in for the controllers (EV launch, shifts 1-2-3, engine start by the ISG and mode-clutch
//! engagement, HEV cruise, engine stop, regenerative and friction braking, idle with the EOP).
#![allow(dead_code)]

use plant::hydraulics::{lcsv_current_for_line_pressure_a, HydraulicsParams};
use plant::transmission::GearTrain;
use plant::{Cycle, Plant, PlantConfig};
use shm_schema::{ControlCommand, EngineState, Header, HpcuMode, ModeClutchState, PlantState};

/// 60 s test cycle: launch to 50 km/h, cruise, stop.
pub const MANOEUVRE_CSV: &str = "time_s,speed_kmh\n0,0\n2,0\n22,50\n40,50\n55,0\n60,0\n";

/// The 60 s manoeuvre cycle.
pub fn manoeuvre_cycle() -> Cycle {
    Cycle::from_csv_str(MANOEUVRE_CSV, "manoeuvre").unwrap()
}

/// Script settings.
#[derive(Clone, Debug)]
pub struct Script {
    engaged: Vec<Vec<usize>>,
    gear_numbers: Vec<i32>,
    hyd: HydraulicsParams,
    /// Line pressure asked for outside shifts, Pa.
    pub line_pa: f64,
    /// HEV window, s.
    pub hev_from_s: f64,
    /// End of the HEV window, s.
    pub hev_until_s: f64,
    gear: i32,
    previous_gear: i32,
    shift_hold_until_s: f64,
    clutch_cmd_pa: f64,
}

impl Script {
    /// A script for this configuration.
    pub fn new(cfg: &PlantConfig) -> Self {
        let gt = GearTrain::solve(&cfg.gear_train).unwrap();
        Self {
            engaged: gt.gears.iter().map(|g| g.engaged.clone()).collect(),
            gear_numbers: gt.gears.iter().map(|g| g.number).collect(),
            hyd: cfg.hydraulics,
            line_pa: 10.0e5,
            hev_from_s: 10.0,
            hev_until_s: 38.0,
            gear: 1,
            previous_gear: 1,
            shift_hold_until_s: 0.0,
            clutch_cmd_pa: 0.0,
        }
    }

    fn engaged(&self, gear: i32) -> &[usize] {
        let i = self.gear_numbers.iter().position(|&g| g == gear).unwrap();
        &self.engaged[i]
    }

    /// The command answering state `s`.
    pub fn command(&mut self, s: &PlantState) -> ControlCommand {
        let t = s.header.sim_time_s;
        let v = s.vehicle_speed_mps;
        let dt = shm_schema::STEP_S;
        // Shift schedule on speed with hysteresis.
        let want = match self.gear {
            1 if v > 5.0 => 2,
            2 if v > 9.0 => 3,
            2 if v < 3.5 => 1,
            3 if v < 7.5 => 2,
            g => g,
        };
        if want != self.gear {
            self.previous_gear = self.gear;
            self.gear = want;
            self.shift_hold_until_s = t + 0.8;
        }
        // The off-going elements hold until the on-coming ones have stroked.
        let overlap = t < self.shift_hold_until_s - 0.8 + 0.15;
        let shifting = t < self.shift_hold_until_s;
        let line = if shifting { 16.0e5 } else { self.line_pa };
        let mut c = ControlCommand {
            header: Header::new(s.header.step, 0),
            gear_cmd: self.gear,
            lcsv_current_a: lcsv_current_for_line_pressure_a(&self.hyd, line),
            line_pressure_target_pa: line,
            ..ControlCommand::default()
        };
        if overlap {
            for &i in self.engaged(self.previous_gear) {
                c.element_pressure_pa[i] = line;
            }
        }
        for &i in self.engaged(self.gear) {
            c.element_pressure_pa[i] = line;
        }
        c.eop_speed_rad_s = if v < 3.0 { 220.0 } else { 0.0 };

        let hev = t >= self.hev_from_s && t < self.hev_until_s && v > 3.0;
        let demand = s.accel_pedal * 205.0;
        if hev {
            c.hpcu_mode = HpcuMode::Hev as u32;
            c.engine_run = 1;
            let running = EngineState::from_u32(s.engine_state) == EngineState::Running;
            if !running || s.engine_speed_rad_s < 0.9 * s.input_speed_rad_s {
                if s.engine_speed_rad_s < 0.9 * s.input_speed_rad_s {
                    c.isg_torque_nm = 45.0;
                }
                c.engine_torque_nm = 20.0;
                c.motor_torque_nm = demand;
            } else {
                self.clutch_cmd_pa = (self.clutch_cmd_pa + 20.0e5 * dt).min(line);
                let locked =
                    ModeClutchState::from_u32(s.mode_clutch_state) == ModeClutchState::Locked;
                let applied = locked && s.mode_clutch_pressure_pa > 0.9 * line;
                let te = if applied { 60.0 } else { 20.0 };
                c.engine_torque_nm = te;
                c.motor_torque_nm = if applied { demand - te } else { demand };
            }
        } else {
            self.clutch_cmd_pa = 0.0;
            if s.brake_pedal > 0.0 && v > 0.5 {
                c.hpcu_mode = HpcuMode::Regen as u32;
                c.motor_torque_nm = -(s.brake_pedal * 300.0).min(120.0);
                c.friction_brake_torque_nm = s.brake_pedal * 2500.0;
            } else {
                c.hpcu_mode = HpcuMode::Ev as u32;
                c.motor_torque_nm = demand;
                c.friction_brake_torque_nm = s.brake_pedal * 3000.0;
            }
        }
        c.mode_clutch_pressure_pa = self.clutch_cmd_pa;
        c.input_torque_est_nm = c.motor_torque_nm + c.engine_torque_nm;
        c
    }
}

/// Runs the plant to the end of its cycle under the script; calls `each` with every state and
/// command.
pub fn run(
    plant: &mut Plant,
    script: &mut Script,
    mut each: impl FnMut(&Plant, &PlantState, &ControlCommand),
) {
    while plant.step_index() < plant.total_steps() {
        let s = plant.sensors();
        let c = script.command(&s);
        each(plant, &s, &c);
        plant.step(&c);
    }
}
