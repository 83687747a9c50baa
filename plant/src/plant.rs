//! The plant: one fixed 1 ms step of the whole powertrain, vehicle and driver.
//!
//! Stages of [`Plant::step`], integrating t_k -> t_{k+1} with the command that answers state k:
//! 1. hydraulics: LCSV current, input speed and EOP command give line pressure and MOP load;
//! 2. pressures: friction elements and mode clutch follow their commands, capped by line
//!    pressure;
//! 3. gearbox coupling: ratio, capacity and reflected inertia of the present shift phase;
//! 4. torques: engine (state, full load, friction), ISG, motor (limits, map) scaled back to the
//!    battery's power limits, road load and brakes at the vehicle speed of t_k;
//! 5. drivetrain: three inertias with stick-slip couplings ([`crate::drivetrain`]);
//! 6. battery: terminal power of motor, ISG and EOP; SOC;
//! 7. books, events (slip, shifts, mode changes), engine state and shift phase transitions;
//! 8. driver: pedals for t_{k+1}.
//!
//! The step neither allocates nor fails: non-finite command fields count as zero here (the
//! runner rejects such commands before they arrive), and a state that goes non-finite is reset
//! to rest, flagged and counted.

use shm_schema::{ControlCommand, HpcuMode, ModeClutchState, PlantState, MAX_ELEMENTS, STEP_S};

use crate::battery::{Battery, BatteryState};
use crate::config::{ConfigError, PlantConfig};
use crate::cycle::Cycle;
use crate::driver::{Driver, DriverState};
use crate::drivetrain::{
    self, ChainInput, ChainState, ChainTolerances, GEARBOX, GROUND, MODE_CLUTCH,
};
use crate::engine::{Engine, EngineStateVars};
use crate::hydraulics::{Hydraulics, HydraulicsInput, HydraulicsOutput};
use crate::isg::Isg;
use crate::mode_clutch::PressureFollower;
use crate::motor::Motor;
use crate::totals::{SlipEvent, Totals};
use crate::trace::TraceRow;
use crate::transmission::dynamics::{ElementData, Transmission};
use crate::transmission::shift::{self, ShiftState};
use crate::transmission::GearTrain;
use crate::vehicle::VehicleParams;

use hil_common::units::{KMH_PER_MPS, M_PER_KM, PA_PER_BAR, RAD_S_PER_RPM};

/// Why a plant cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// The configuration is unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The gear train cannot be solved.
    #[error(transparent)]
    GearTrain(#[from] crate::transmission::GearTrainError),
}

/// What the last step did, kept for sensors and the trace.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct LastStep {
    engine_torque_nm: f64,
    motor_torque_nm: f64,
    isg_torque_nm: f64,
    brake_torque_nm: f64,
    input_torque_nm: f64,
    battery_power_w: f64,
    mop_power_w: f64,
    eop_power_w: f64,
    line_pressure_cmd_pa: f64,
    hpcu_mode: u32,
    gear_cmd: i32,
    slip_flags: u32,
    fault_flags: u32,
}

/// The plant model with its state.
#[derive(Debug, Clone)]
pub struct Plant {
    dt_s: f64,
    vehicle: VehicleParams,
    driver: Driver,
    engine: Engine,
    isg: Isg,
    motor: Motor,
    battery: Battery,
    mode_clutch: ElementData,
    mode_clutch_follower: PressureFollower,
    transmission: Transmission,
    hydraulics: Hydraulics,
    cycle: Cycle,
    tol: ChainTolerances,
    drag_regularization_rad_s: f64,
    rest_speed_rad_s: f64,
    total_steps: u64,

    k: u64,
    chain: ChainState,
    driver_state: DriverState,
    engine_state: EngineStateVars,
    battery_state: BatteryState,
    /// E (V) and R (ohm) at the present SOC, and the power limits there (discharge, charge), W.
    battery_now: [f64; 4],
    hyd: HydraulicsOutput,
    element_pressure_pa: [f64; MAX_ELEMENTS],
    element_stroke: [f64; MAX_ELEMENTS],
    mode_clutch_pressure_pa: f64,
    mode_clutch_stroke: f64,
    shift: ShiftState,
    last: LastStep,
    accel_mps2: f64,
    input_inertia_kgm2: f64,
    gearbox_ratio: f64,
    prev_mode: Option<u32>,
    gear_slipping: bool,
    mode_clutch_slipping: bool,
    mode_clutch_held_in_hev: bool,
    totals: Totals,
}

#[inline]
fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        0.0
    }
}

fn sanitize(c: &ControlCommand) -> ControlCommand {
    let mut s = *c;
    s.engine_torque_nm = finite_or_zero(c.engine_torque_nm);
    s.isg_torque_nm = finite_or_zero(c.isg_torque_nm);
    s.motor_torque_nm = finite_or_zero(c.motor_torque_nm);
    s.friction_brake_torque_nm = finite_or_zero(c.friction_brake_torque_nm);
    s.mode_clutch_pressure_pa = finite_or_zero(c.mode_clutch_pressure_pa);
    for p in &mut s.element_pressure_pa {
        *p = finite_or_zero(*p);
    }
    s.lcsv_current_a = finite_or_zero(c.lcsv_current_a);
    s.line_pressure_target_pa = finite_or_zero(c.line_pressure_target_pa);
    s.eop_speed_rad_s = finite_or_zero(c.eop_speed_rad_s);
    s.input_torque_est_nm = finite_or_zero(c.input_torque_est_nm);
    s
}

impl Plant {
    /// A plant at rest at the start of `cycle`: engine off, mode clutch open, the configured
    /// initial gear with its elements unpressurised, hydraulics drained, SOC at its initial value.
    pub fn new(cfg: &PlantConfig, cycle: Cycle) -> Result<Plant, PlantError> {
        let p = &cfg.plant;
        let dt_s = STEP_S;
        let gear_train = GearTrain::solve(&cfg.gear_train)?;
        let engine = Engine::new(&p.engine, &cfg.engine_bsfc, &cfg.engine_max_torque)?;
        let motor = Motor::new(&p.motor, &cfg.motor_efficiency, &cfg.motor_max_torque)?;
        let battery = Battery::new(&p.battery)?;
        let transmission = Transmission::new(
            &gear_train,
            &p.transmission,
            dt_s,
            p.numerics.pressure_snap_pa,
        )?;
        let shift = ShiftState::new(&transmission, p.transmission.initial_gear);
        let hydraulics = Hydraulics::new(&cfg.hydraulics);
        let driver = Driver::new(&p.driver, &p.vehicle);
        let battery_state = battery.initial_state();
        let total_steps = (cycle.duration_s() / dt_s).round() as u64;
        let mut plant = Plant {
            dt_s,
            vehicle: p.vehicle.clone(),
            driver,
            engine,
            isg: Isg::new(&p.isg),
            motor,
            battery,
            mode_clutch: ElementData {
                capacity_nm_per_pa: gear_train.mode_clutch.capacity_nm_per_pa,
                kiss_pressure_pa: gear_train.mode_clutch.kiss_pressure_pa,
            },
            mode_clutch_follower: PressureFollower::new(
                p.mode_clutch.fill_time_constant_s,
                p.mode_clutch.exhaust_time_constant_s,
                p.mode_clutch.piston_stroke_time_s,
                dt_s,
                p.numerics.pressure_snap_pa,
            ),
            hyd: hydraulics.output(),
            transmission,
            hydraulics,
            cycle,
            tol: ChainTolerances {
                slip_rad_s: p.numerics.lock_slip_tolerance_rad_s,
                capacity_nm: p.numerics.capacity_tolerance_nm,
            },
            drag_regularization_rad_s: p.numerics.drag_regularization_rad_s,
            rest_speed_rad_s: p.numerics.rest_speed_rad_s,
            total_steps,
            k: 0,
            chain: ChainState {
                speed_rad_s: [0.0; drivetrain::BODIES],
                locked: [false, p.transmission.initial_gear != 0, true],
                direction: [0.0; drivetrain::BODIES],
            },
            driver_state: DriverState::default(),
            engine_state: EngineStateVars::default(),
            battery_state,
            battery_now: [0.0; 4],
            element_pressure_pa: [0.0; MAX_ELEMENTS],
            element_stroke: [0.0; MAX_ELEMENTS],
            mode_clutch_pressure_pa: 0.0,
            mode_clutch_stroke: 0.0,
            input_inertia_kgm2: 0.0,
            gearbox_ratio: shift.last_ratio,
            shift,
            last: LastStep::default(),
            accel_mps2: 0.0,
            prev_mode: None,
            gear_slipping: false,
            mode_clutch_slipping: false,
            mode_clutch_held_in_hev: false,
            totals: Totals::new(battery_state.soc, p.transmission.slip_event_log_capacity),
        };
        plant.input_inertia_kgm2 = plant.inertias()[1];
        plant.refresh_battery();
        plant
            .driver
            .step(&mut plant.driver_state, &plant.cycle, 0.0, 0.0, 0.0);
        Ok(plant)
    }

    /// Puts the vehicle in motion at `speed_mps` before the first step (coast-down tests, bench
    /// starts): output speed set, input speed tied to it when the gearbox is locked, road
    /// friction released, kinetic energy booked as the start value. Ignored after step 0.
    pub fn set_vehicle_speed_mps(&mut self, speed_mps: f64) {
        if self.k != 0 || !speed_mps.is_finite() {
            return;
        }
        let w_out = self.vehicle.output_speed_rad_s(speed_mps);
        self.chain.speed_rad_s[2] = w_out;
        self.chain.locked[GROUND] = w_out == 0.0;
        if self.chain.locked[GEARBOX] {
            self.chain.speed_rad_s[1] = self.gearbox_ratio * w_out;
        }
        if self.chain.locked[MODE_CLUTCH] {
            self.chain.speed_rad_s[0] = self.chain.speed_rad_s[1];
        }
        let ke = self.kinetic_energy_j();
        self.totals.energy.kinetic_start_j = ke;
        self.totals.energy.kinetic_end_j = ke;
        let v = self.vehicle.speed_mps(self.chain.speed_rad_s[2]);
        self.driver
            .step(&mut self.driver_state, &self.cycle, 0.0, v, 0.0);
    }

    fn refresh_battery(&mut self) {
        let soc = self.battery_state.soc;
        let (e, r) = self.battery.ocv_and_resistance(soc);
        self.battery_now = [
            e,
            r,
            self.battery.max_discharge_at_w(soc, e, r),
            self.battery.max_charge_at_w(soc, e, r),
        ];
    }

    fn inertias(&self) -> [f64; drivetrain::BODIES] {
        let gb = shift::coupling(&self.transmission, &self.shift, &self.element_pressure_pa);
        [
            self.engine.inertia_kgm2() + self.isg.inertia_kgm2(),
            self.motor.inertia_kgm2 + gb.reflected_inertia_kgm2,
            self.vehicle.output_inertia_kgm2(),
        ]
    }

    /// Current step number k.
    pub fn step_index(&self) -> u64 {
        self.k
    }

    /// Steps in the cycle: duration / dt.
    pub fn total_steps(&self) -> u64 {
        self.total_steps
    }

    /// The cycle being driven.
    pub fn cycle(&self) -> &Cycle {
        &self.cycle
    }

    /// Run totals so far.
    pub fn totals(&self) -> &Totals {
        &self.totals
    }

    /// Vehicle speed, m/s.
    pub fn vehicle_speed_mps(&self) -> f64 {
        self.vehicle.speed_mps(self.chain.speed_rad_s[2])
    }

    /// Kinetic energy of the drivetrain and vehicle now, J.
    pub fn kinetic_energy_j(&self) -> f64 {
        drivetrain::chain_kinetic_energy_j(&self.inertias(), &self.chain)
    }

    fn mode_clutch_state(&self) -> ModeClutchState {
        if self.chain.locked[MODE_CLUTCH] {
            ModeClutchState::Locked
        } else if self.mode_clutch.capacity_nm(self.mode_clutch_pressure_pa) > 0.0 {
            ModeClutchState::Slipping
        } else {
            ModeClutchState::Open
        }
    }

    /// Sensors at t_k. Allocates nothing.
    pub fn sensors(&self) -> PlantState {
        let w = self.chain.speed_rad_s;
        let soc = self.battery_state.soc;
        let mut st = PlantState {
            header: shm_schema::Header::new(self.k, 0),
            accel_pedal: self.driver_state.accel_pedal,
            brake_pedal: self.driver_state.brake_pedal,
            vehicle_speed_mps: self.vehicle.speed_mps(w[2]),
            vehicle_accel_mps2: self.accel_mps2,
            engine_speed_rad_s: w[0],
            input_speed_rad_s: w[1],
            output_speed_rad_s: w[2],
            engine_max_torque_nm: self.engine.max_torque_nm(w[0]),
            motor_max_torque_nm: self.motor.max_torque_nm(w[1]),
            motor_min_torque_nm: -self.motor.max_torque_nm(w[1]),
            soc,
            battery_voltage_v: self.battery_state.voltage_v,
            battery_current_a: self.battery_state.current_a,
            battery_max_discharge_w: self.battery_now[2],
            battery_max_charge_w: self.battery_now[3],
            line_pressure_pa: self.hyd.line_pressure_pa,
            atf_temp_c: self.hyd.atf_temp_c,
            mop_flow_m3_s: self.hyd.mop_flow_m3_s,
            demand_flow_m3_s: self.hyd.demand_flow_m3_s,
            mode_clutch_pressure_pa: self.mode_clutch_pressure_pa,
            element_pressure_pa: self.element_pressure_pa,
            gear: self.shift.gear,
            shift_phase: self.shift.phase as u32,
            engine_state: self.engine_state.state as u32,
            mode_clutch_state: self.mode_clutch_state() as u32,
            slip_flags: self.last.slip_flags,
            fault_flags: self.last.fault_flags,
        };
        st.header.sim_time_s = self.k as f64 * self.dt_s;
        st
    }

    /// The trace row for t_k.
    pub fn trace_row(&self) -> TraceRow {
        let w = self.chain.speed_rad_s;
        TraceRow {
            step: self.k,
            time_s: self.k as f64 * self.dt_s,
            target_speed_kmh: self.driver_state.target_speed_mps * KMH_PER_MPS,
            vehicle_speed_kmh: self.vehicle.speed_mps(w[2]) * KMH_PER_MPS,
            accel_pedal: self.driver_state.accel_pedal,
            brake_pedal: self.driver_state.brake_pedal,
            gear: self.shift.gear,
            gear_cmd: self.last.gear_cmd,
            mode: self.last.hpcu_mode,
            shift_phase: self.shift.phase as u32,
            engine_state: self.engine_state.state as u32,
            mode_clutch_state: self.mode_clutch_state() as u32,
            input_torque_nm: self.last.input_torque_nm,
            line_pressure_cmd_bar: self.last.line_pressure_cmd_pa / PA_PER_BAR,
            line_pressure_bar: self.hyd.line_pressure_pa / PA_PER_BAR,
            mode_clutch_pressure_bar: self.mode_clutch_pressure_pa / PA_PER_BAR,
            engine_speed_rpm: w[0] / RAD_S_PER_RPM,
            motor_speed_rpm: w[1] / RAD_S_PER_RPM,
            engine_torque_nm: self.last.engine_torque_nm,
            motor_torque_nm: self.last.motor_torque_nm,
            isg_torque_nm: self.last.isg_torque_nm,
            friction_brake_torque_nm: self.last.brake_torque_nm,
            soc: self.battery_state.soc,
            battery_power_w: self.last.battery_power_w,
            mop_power_w: self.last.mop_power_w,
            eop_power_w: self.last.eop_power_w,
            fuel_g: self.totals.fuel_g,
            slip: u8::from(self.last.slip_flags != 0),
        }
    }

    /// Integrates one step t_k -> t_{k+1} with `cmd`. Never panics, never allocates.
    pub fn step(&mut self, cmd: &ControlCommand) {
        let dt = self.dt_s;
        let c = sanitize(cmd);
        let t = self.k as f64 * dt;
        let w0 = self.chain.speed_rad_s;
        let mut fault = 0u32;

        // 1. Hydraulics.
        self.hyd = self.hydraulics.step(
            &HydraulicsInput {
                lcsv_current_a: c.lcsv_current_a,
                input_speed_rad_s: w0[1],
                eop_speed_cmd_rad_s: c.eop_speed_rad_s,
            },
            dt,
        );
        let line = self.hyd.line_pressure_pa;

        // 2. Pressures.
        self.transmission.step_pressures(
            &mut self.element_pressure_pa,
            &mut self.element_stroke,
            &c.element_pressure_pa,
            line,
        );
        self.mode_clutch_pressure_pa = self.mode_clutch_follower.step_piston(
            self.mode_clutch_pressure_pa,
            &mut self.mode_clutch_stroke,
            c.mode_clutch_pressure_pa,
            line,
            self.mode_clutch.kiss_pressure_pa,
        );

        // 3. Gearbox coupling.
        let gb = shift::coupling(&self.transmission, &self.shift, &self.element_pressure_pa);
        let cap_mc = self.mode_clutch.capacity_nm(self.mode_clutch_pressure_pa);

        // 4. Torques.
        let eng = self
            .engine
            .output(&self.engine_state, c.engine_torque_nm, w0[0]);
        let isg = self.isg.step(c.isg_torque_nm, w0[0]);
        let mut mot = self.motor.step(c.motor_torque_nm, w0[1]);
        let [ocv_v, r_ohm, p_dis, p_chg] = self.battery_now;
        let p_other = isg.electric_power_w + self.hyd.eop_electric_power_w;
        if mot.electric_power_w > 0.0 && mot.electric_power_w + p_other > p_dis {
            let scale = ((p_dis - p_other) / mot.electric_power_w).clamp(0.0, 1.0);
            mot = self.motor.step(mot.torque_nm * scale, w0[1]);
        } else if mot.electric_power_w < 0.0 && mot.electric_power_w + p_other < -p_chg {
            let scale = ((-p_chg - p_other) / mot.electric_power_w).clamp(0.0, 1.0);
            mot = self.motor.step(mot.torque_nm * scale, w0[1]);
        }
        let v0 = self.vehicle.speed_mps(w0[2]);
        let road = self.vehicle.road_load(v0, self.cycle.grade_at(t));
        let brake_nm = c
            .friction_brake_torque_nm
            .clamp(0.0, self.vehicle.max_friction_brake_torque_nm);
        let t_aero = self.vehicle.force_to_output_torque(road.aero_n);
        let t_grade = self.vehicle.force_to_output_torque(road.grade_n);
        let t_roll = self.vehicle.force_to_output_torque(road.rolling_n);
        let t_brake = brake_nm / self.vehicle.final_drive_ratio;
        let drag =
            self.hyd.mop_torque_nm * (w0[1] / self.drag_regularization_rad_s).clamp(-1.0, 1.0);

        // 5. Drivetrain.
        let inertia = [
            self.engine.inertia_kgm2() + self.isg.inertia_kgm2(),
            self.motor.inertia_kgm2 + gb.reflected_inertia_kgm2,
            self.vehicle.output_inertia_kgm2(),
        ];
        if inertia[1] != self.input_inertia_kgm2 {
            self.totals.energy.inertia_change_j +=
                0.5 * (inertia[1] - self.input_inertia_kgm2) * w0[1] * w0[1];
            self.input_inertia_kgm2 = inertia[1];
        }
        if gb.ratio != self.gearbox_ratio {
            let slip = w0[1] - gb.ratio * w0[2];
            if self.chain.locked[GEARBOX] && slip.abs() > self.tol.slip_rad_s {
                self.chain.locked[GEARBOX] = false;
                self.chain.direction[GEARBOX] = slip.signum();
            }
            self.gearbox_ratio = gb.ratio;
        }
        if cap_mc <= 0.0 {
            self.chain.locked[MODE_CLUTCH] = false;
        }
        let inp = ChainInput {
            inertia_kgm2: inertia,
            torque_nm: [
                eng.torque_nm + isg.torque_nm,
                mot.torque_nm - drag,
                -(t_aero + t_grade),
            ],
            ratio: [1.0, gb.ratio, 1.0],
            capacity_nm: [cap_mc, gb.capacity_nm, t_roll + t_brake],
        };
        let out = drivetrain::step(&inp, &mut self.chain, dt, &self.tol);
        let mut engine_stop_j = 0.0;
        if self.chain.speed_rad_s[0] < 0.0 && !self.chain.locked[MODE_CLUTCH] {
            let w = self.chain.speed_rad_s[0];
            engine_stop_j = 0.5 * inertia[0] * w * w;
            self.chain.speed_rad_s[0] = 0.0;
        }
        // Shafts creeping to rest (drag ramps make the decay exponential) end at zero rather
        // than in subnormal numbers; the last kinetic energy goes to the drag that stopped them.
        let mut rest_j = [0.0; drivetrain::BODIES];
        for (i, w) in self.chain.speed_rad_s.iter_mut().enumerate() {
            if *w != 0.0 && w.abs() < self.rest_speed_rad_s {
                rest_j[i] = 0.5 * inertia[i] * *w * *w;
                *w = 0.0;
            }
        }

        // 6. Battery.
        let p_batt = mot.electric_power_w + isg.electric_power_w + self.hyd.eop_electric_power_w;
        let bo = self
            .battery
            .step_at(&mut self.battery_state, p_batt, dt, ocv_v, r_ohm);
        self.refresh_battery();

        // 7. Books.
        let wm = out.mean_speed_rad_s;
        let fuel_g = eng.fuel_rate_g_s * dt;
        let fuel_j = fuel_g * self.engine.lhv_j_per_g();
        let engine_work = eng.torque_nm * wm[0] * dt;
        let isg_work = isg.torque_nm * wm[0] * dt;
        let motor_work = mot.torque_nm * wm[1] * dt;
        let ground = out.dissipated_j[GROUND];
        let brake_share = if t_brake + t_roll > 0.0 {
            t_brake / (t_brake + t_roll)
        } else {
            0.0
        };
        {
            let e = &mut self.totals.energy;
            e.fuel_j += fuel_j;
            e.engine_work_j += engine_work;
            e.engine_loss_j += fuel_j - engine_work + engine_stop_j + rest_j[0];
            e.isg_work_j += isg_work;
            e.isg_loss_j += isg.electric_power_w * dt - isg_work;
            e.motor_work_j += motor_work;
            e.motor_loss_j += mot.electric_power_w * dt - motor_work;
            e.mop_j += drag * wm[1] * dt + rest_j[1];
            e.eop_j += self.hyd.eop_electric_power_w * dt;
            e.aero_j += t_aero * wm[2] * dt;
            e.grade_j += t_grade * wm[2] * dt;
            e.brake_j += ground * brake_share;
            e.rolling_j += ground * (1.0 - brake_share) + rest_j[2];
            e.mode_clutch_slip_j += out.dissipated_j[MODE_CLUTCH];
            e.gearbox_slip_j += out.dissipated_j[GEARBOX];
            e.battery_chemical_j += bo.chemical_power_w * dt;
            e.battery_loss_j += bo.loss_w * dt;
            e.battery_terminal_j += bo.terminal_power_w * dt;
        }
        self.totals.fuel_g += fuel_g;
        self.totals.distance_km += self.vehicle.speed_mps(wm[2]) * dt / M_PER_KM;

        // Transitions and events.
        self.engine.transition(
            &mut self.engine_state,
            c.engine_run == 1,
            isg.torque_nm,
            self.chain.speed_rad_s[0],
        );
        let ev = shift::update(
            &self.transmission,
            &mut self.shift,
            c.gear_cmd,
            &self.element_pressure_pa,
            self.chain.locked[GEARBOX],
        );
        if ev.completed {
            self.totals.shifts += 1;
        }
        let t1 = (self.k + 1) as f64 * dt;
        let mut slip_flags = 0u32;
        let gear_slipping = gb.holding && self.shift.gear != 0 && !self.chain.locked[GEARBOX];
        if gear_slipping {
            slip_flags |= 1 << gb.limiting_slot;
            if !self.gear_slipping {
                self.totals.record_slip(SlipEvent {
                    time_s: t1,
                    step: self.k + 1,
                    element: gb.limiting_slot as u32,
                    gear: self.shift.gear,
                });
            }
        }
        self.gear_slipping = gear_slipping;
        // The mode clutch should hold once it has locked in HEV with its full apply pressure
        // commanded (the command at or above the line pressure asked for); slipping while the
        // HPCU still ramps it is engagement, not a slip event.
        let hev = HpcuMode::from_u32(c.hpcu_mode) == HpcuMode::Hev;
        let fully_applied = c.mode_clutch_pressure_pa >= c.line_pressure_target_pa;
        if !hev || !fully_applied {
            self.mode_clutch_held_in_hev = false;
        } else if self.chain.locked[MODE_CLUTCH] {
            self.mode_clutch_held_in_hev = true;
        }
        let mc_slipping = self.mode_clutch_held_in_hev && !self.chain.locked[MODE_CLUTCH];
        if mc_slipping {
            slip_flags |= 1 << SlipEvent::MODE_CLUTCH;
            if !self.mode_clutch_slipping {
                self.totals.record_slip(SlipEvent {
                    time_s: t1,
                    step: self.k + 1,
                    element: SlipEvent::MODE_CLUTCH,
                    gear: self.shift.gear,
                });
            }
        }
        self.mode_clutch_slipping = mc_slipping;
        if slip_flags != 0 {
            self.totals.slip_steps += 1;
        }
        if let Some(prev) = self.prev_mode {
            if prev != c.hpcu_mode {
                self.totals.mode_changes += 1;
            }
        }
        self.prev_mode = Some(c.hpcu_mode);

        // Non-finite state: reset to rest, flag and count.
        let finite = self.chain.speed_rad_s.iter().all(|v| v.is_finite())
            && self.battery_state.soc.is_finite()
            && self.element_pressure_pa.iter().all(|v| v.is_finite())
            && self.mode_clutch_pressure_pa.is_finite();
        if !finite {
            fault |= PlantState::FAULT_NONFINITE_STATE;
            self.totals.nonfinite_steps += 1;
            self.chain = ChainState::default();
            if !self.battery_state.soc.is_finite() {
                self.battery_state = self.battery.initial_state();
                self.refresh_battery();
            }
            self.element_pressure_pa = [0.0; MAX_ELEMENTS];
            self.mode_clutch_pressure_pa = 0.0;
        }

        // 8. Driver for t_{k+1}.
        let v1 = self.vehicle.speed_mps(self.chain.speed_rad_s[2]);
        self.accel_mps2 = (v1 - v0) / dt;
        self.driver
            .step(&mut self.driver_state, &self.cycle, t1, v1, dt);

        self.last = LastStep {
            engine_torque_nm: eng.torque_nm,
            motor_torque_nm: mot.torque_nm,
            isg_torque_nm: isg.torque_nm,
            brake_torque_nm: brake_nm,
            input_torque_nm: out.coupling_torque_nm[GEARBOX],
            battery_power_w: p_batt,
            mop_power_w: drag * wm[1],
            eop_power_w: self.hyd.eop_electric_power_w,
            line_pressure_cmd_pa: c.line_pressure_target_pa,
            hpcu_mode: c.hpcu_mode,
            gear_cmd: c.gear_cmd,
            slip_flags,
            fault_flags: fault,
        };
        self.k += 1;
        self.totals.steps = self.k;
        self.totals.soc_end = self.battery_state.soc;
        self.totals.energy.kinetic_end_j =
            drivetrain::chain_kinetic_energy_j(&inertia, &self.chain);
    }
}
