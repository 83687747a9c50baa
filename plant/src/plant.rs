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
//! Each stage is one method in `plant/stages.rs`, with its unit tests; `step` runs them in
//! this order and keeps what the sensors and the trace report.
//!
//! The step neither allocates nor fails: non-finite command fields count as zero here (the
//! runner rejects such commands before they arrive), and a state that goes non-finite is reset
//! to rest, flagged and counted.

use shm_schema::{ControlCommand, ModeClutchState, PlantState, MAX_ELEMENTS, STEP_S};

use crate::battery::{Battery, BatteryState};
use crate::config::{ConfigError, PlantConfig};
use crate::cycle::Cycle;
use crate::driver::{Driver, DriverState};
use crate::drivetrain::{self, ChainState, ChainTolerances, GEARBOX, GROUND, MODE_CLUTCH};
use crate::engine::{Engine, EngineStateVars};
use crate::hydraulics::{Hydraulics, HydraulicsOutput};
use crate::isg::Isg;
use crate::mode_clutch::PressureFollower;
use crate::motor::Motor;
use crate::shift_quality::ShiftRecorder;
use crate::totals::Totals;
use crate::trace::TraceRow;
use crate::transmission::dynamics::{ElementData, Transmission};
use crate::transmission::shift::{self, ShiftState};
use crate::transmission::GearTrain;
use crate::vehicle::VehicleParams;

use hil_common::units::{KMH_PER_MPS, PA_PER_BAR, RAD_S_PER_RPM};

mod stages;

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
    /// Constant HV-bus load of the accessories, W.
    accessory_w: f64,
    element_pressure_pa: [f64; MAX_ELEMENTS],
    element_stroke: [f64; MAX_ELEMENTS],
    mode_clutch_pressure_pa: f64,
    mode_clutch_stroke: f64,
    shift: ShiftState,
    last: LastStep,
    accel_mps2: f64,
    input_inertia_kgm2: f64,
    gearbox_ratio: f64,
    /// Torque the gearbox's other path took from the input in the last step, N m.
    other_torque_nm: f64,
    /// Input and output speeds at the last step's start, rad/s (the other path's last slip).
    prev_io_speed_rad_s: [f64; 2],
    prev_mode: Option<u32>,
    gear_slipping: bool,
    mode_clutch_slipping: bool,
    mode_clutch_held_in_hev: bool,
    totals: Totals,
    /// Shift-quality figures.
    shift_rec: ShiftRecorder,
    /// Element slots of the last shift: on-coming, off-going (for the trace).
    shift_slots: (usize, usize),
    /// Injected actuator faults in force (all nominal unless a scenario sets them).
    actuator: ActuatorFaults,
    /// C_i of each element slot and of the mode clutch (last) as configured, N m/Pa.
    capacity_nominal_nm_per_pa: [f64; MAX_ELEMENTS + 1],
}

/// Actuator faults the plant can be put in between steps (fault injection): a worn MOP, a
/// friction element whose coefficient dropped, a battery whose discharge power is limited.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorFaults {
    /// Fraction of the MOP's nominal flow it delivers (1 nominal).
    pub mop_flow_fraction: f64,
    /// Friction coefficient factor of each element slot, the mode clutch last (1 nominal).
    pub capacity_factor: [f64; MAX_ELEMENTS + 1],
    /// Upper bound on the battery's discharge power, W (infinite nominal).
    pub discharge_limit_w: f64,
    /// Factor on the engine torque asked for while firing (1 nominal): the engine delivers
    /// more or less than its torque model, and so than the TCU's input-torque estimate, says.
    pub engine_torque_factor: f64,
    /// Torque added to the engine torque asked for while firing, N m (0 nominal).
    pub engine_torque_offset_nm: f64,
}

impl Default for ActuatorFaults {
    fn default() -> Self {
        Self {
            mop_flow_fraction: 1.0,
            capacity_factor: [1.0; MAX_ELEMENTS + 1],
            discharge_limit_w: f64::INFINITY,
            engine_torque_factor: 1.0,
            engine_torque_offset_nm: 0.0,
        }
    }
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
            cfg.hydraulics.atf.density_kg_m3,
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
            mode_clutch: ElementData::of(
                &gear_train.mode_clutch,
                &p.mode_clutch.piston_fill,
                cfg.hydraulics.atf.density_kg_m3,
                dt_s,
            ),
            mode_clutch_follower: PressureFollower::new(
                p.mode_clutch.fill_time_constant_s,
                p.mode_clutch.exhaust_time_constant_s,
                dt_s,
                p.numerics.pressure_snap_pa,
            ),
            hyd: hydraulics.output(),
            accessory_w: p.accessories.electrical_load_w,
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
            other_torque_nm: 0.0,
            prev_io_speed_rad_s: [0.0; 2],
            shift,
            last: LastStep::default(),
            accel_mps2: 0.0,
            prev_mode: None,
            gear_slipping: false,
            mode_clutch_slipping: false,
            mode_clutch_held_in_hev: false,
            totals: Totals::new(battery_state.soc, p.transmission.slip_event_log_capacity),
            shift_rec: ShiftRecorder::new(&p.shift_quality, dt_s),
            shift_slots: (MAX_ELEMENTS, MAX_ELEMENTS),
            actuator: ActuatorFaults::default(),
            capacity_nominal_nm_per_pa: [0.0; MAX_ELEMENTS + 1],
        };
        for i in 0..MAX_ELEMENTS {
            plant.capacity_nominal_nm_per_pa[i] = plant.transmission.elements[i].capacity_nm_per_pa;
        }
        plant.capacity_nominal_nm_per_pa[MAX_ELEMENTS] = plant.mode_clutch.capacity_nm_per_pa;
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

    /// Puts the plant's actuators in `f` from the next step on (fault onset or clearance;
    /// between steps, no allocation). Element slots beyond the gear train's are ignored.
    pub fn set_actuator_faults(&mut self, f: &ActuatorFaults) {
        if f.mop_flow_fraction != self.actuator.mop_flow_fraction {
            self.hydraulics.set_mop_flow_fraction(f.mop_flow_fraction);
        }
        for i in 0..MAX_ELEMENTS {
            self.transmission.elements[i].capacity_nm_per_pa =
                self.capacity_nominal_nm_per_pa[i] * f.capacity_factor[i];
        }
        self.mode_clutch.capacity_nm_per_pa =
            self.capacity_nominal_nm_per_pa[MAX_ELEMENTS] * f.capacity_factor[MAX_ELEMENTS];
        self.actuator = *f;
        self.refresh_battery();
    }

    /// The actuator faults in force.
    pub fn actuator_faults(&self) -> &ActuatorFaults {
        &self.actuator
    }

    fn refresh_battery(&mut self) {
        let soc = self.battery_state.soc;
        let (e, r) = self.battery.ocv_and_resistance(soc);
        self.battery_now = [
            e,
            r,
            self.battery
                .max_discharge_at_w(soc, e, r)
                .min(self.actuator.discharge_limit_w),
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

    /// Shift-quality recorder (its log holds the closed records).
    pub fn shift_recorder(&self) -> &ShiftRecorder {
        &self.shift_rec
    }

    /// Closes the shift record still open (end of a run; between steps).
    pub fn finish_shift_records(&mut self) {
        self.shift_rec.finish();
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
            output_torque_nm: self.shift_rec.output_torque_nm,
            jerk_mps3: self.shift_rec.jerk_mps3,
            oncoming_pressure_bar: self.slot_pressure_pa(self.shift_slots.0) / PA_PER_BAR,
            offgoing_pressure_bar: self.slot_pressure_pa(self.shift_slots.1) / PA_PER_BAR,
        }
    }

    fn slot_pressure_pa(&self, slot: usize) -> f64 {
        self.element_pressure_pa.get(slot).copied().unwrap_or(0.0)
    }

    /// Integrates one step t_k -> t_{k+1} with `cmd`. Never panics, never allocates.
    ///
    /// The stages run in the order of the module docs, one method each (module `stages`).
    pub fn step(&mut self, cmd: &ControlCommand) {
        let c = sanitize(cmd);
        let t = self.k as f64 * self.dt_s;
        let w0 = self.chain.speed_rad_s;

        // 1. Hydraulics.
        let line = self.step_hydraulics(&c, w0);
        // 2. Pressures.
        self.step_pressures(&c, line);
        // 3. Gearbox coupling.
        let cpl = self.gearbox_coupling();
        self.shift.forget_released_if_empty(&cpl.gb);
        // 4. Torques.
        let tq = self.torques(&c, w0, t);
        // 5. Drivetrain.
        let mo = self.step_drivetrain(&cpl, &tq, w0);
        // 6. Battery.
        let bat = self.step_battery(&tq);
        // 7. Books, transitions and events, non-finite check.
        self.book_energy(&tq, &mo, &bat);
        let slip_flags = self.transitions_and_events(&c, &cpl, &tq, &mo);
        let fault = self.reset_if_nonfinite();
        // 8. Driver for t_{k+1}.
        self.step_driver(&tq);

        self.last = LastStep {
            engine_torque_nm: tq.eng.torque_nm,
            motor_torque_nm: tq.mot.torque_nm,
            isg_torque_nm: tq.isg.torque_nm,
            brake_torque_nm: tq.brake_nm,
            input_torque_nm: mo.out.coupling_torque_nm[GEARBOX],
            battery_power_w: bat.power_w,
            mop_power_w: tq.drag * mo.out.mean_speed_rad_s[1],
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
            drivetrain::chain_kinetic_energy_j(&mo.inertia, &self.chain);
    }
}
