//! The stages of [`Plant::step`], one method each, in the order they run:
//! 1. [`Plant::step_hydraulics`]: LCSV current, input speed and EOP command give line pressure
//!    and MOP load;
//! 2. [`Plant::step_pressures`]: friction elements and mode clutch follow their commands,
//!    capped by line pressure;
//! 3. [`Plant::gearbox_coupling`]: ratio, capacity and reflected inertia of the present shift
//!    phase, and the mode clutch capacity;
//! 4. [`Plant::torques`]: engine, ISG, motor scaled back to the battery's power limits, road
//!    load and brakes at the speeds of t_k;
//! 5. [`Plant::step_drivetrain`]: the three inertias with their stick-slip couplings, then the
//!    engine stopped at zero speed and shafts creeping to rest set to rest;
//! 6. [`Plant::step_battery`]: terminal power of motor, ISG and EOP; SOC;
//! 7. [`Plant::book_energy`] (energy books, fuel, distance), [`Plant::transitions_and_events`]
//!    (engine state, shift phase, slip events, shifts and mode changes) and
//!    [`Plant::reset_if_nonfinite`];
//! 8. [`Plant::step_driver`]: pedals for t_{k+1}.
//!
//! Each stage reads the plant and the results of the stages before it and writes only its own
//! part of the state; floating-point operations are those of the single-function step, in the
//! same order, so results are bit-identical to it.

use shm_schema::{ControlCommand, HpcuMode, PlantState, MAX_ELEMENTS};

use super::{Plant, M_PER_KM};
use crate::battery::BatteryOutput;
use crate::drivetrain::{self, ChainInput, ChainOutput, ChainState, GEARBOX, GROUND, MODE_CLUTCH};
use crate::engine::EngineOutput;
use crate::hydraulics::HydraulicsInput;
use crate::isg::IsgOutput;
use crate::motor::MotorOutput;
use crate::totals::SlipEvent;
use crate::transmission::shift::{self, GearboxCoupling};

/// Stage 3: the couplings the drivetrain sees this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Couplings {
    /// Gearbox ratio, capacity and reflected inertia.
    pub gb: GearboxCoupling,
    /// Mode clutch capacity, N m.
    pub cap_mc: f64,
}

/// Stage 4: actuator torques and road loads at the speeds of t_k.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Torques {
    /// Engine brake torque and fuel rate.
    pub eng: EngineOutput,
    /// ISG torque and electric power.
    pub isg: IsgOutput,
    /// Motor torque and electric power, within the battery's limits.
    pub mot: MotorOutput,
    /// Vehicle speed at t_k, m/s.
    pub v0: f64,
    /// Friction brake torque at the wheels, N m.
    pub brake_nm: f64,
    /// Aerodynamic drag at the output shaft, N m.
    pub t_aero: f64,
    /// Grade force at the output shaft, N m.
    pub t_grade: f64,
    /// Rolling resistance at the output shaft, N m.
    pub t_roll: f64,
    /// Friction brake at the output shaft, N m.
    pub t_brake: f64,
    /// MOP drag torque at the input shaft, N m.
    pub drag: f64,
}

/// Stage 5: what the drivetrain did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Motion {
    /// Inertias of engine side, input shaft and output side, kg m^2.
    pub inertia: [f64; drivetrain::BODIES],
    /// Coupling torques, mean speeds and dissipation.
    pub out: ChainOutput,
    /// Kinetic energy of an engine stopped from reverse rotation, J.
    pub engine_stop_j: f64,
    /// Kinetic energy of shafts that crept to rest, J.
    pub rest_j: [f64; drivetrain::BODIES],
}

/// Stage 6: the battery's step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct BatteryStep {
    /// Terminal power asked of the battery (motor, ISG, EOP), W.
    pub power_w: f64,
    /// What the battery did.
    pub out: BatteryOutput,
}

impl Plant {
    /// Stage 1: hydraulics for this step; returns the line pressure, Pa.
    #[inline]
    pub(super) fn step_hydraulics(
        &mut self,
        c: &ControlCommand,
        w0: [f64; drivetrain::BODIES],
    ) -> f64 {
        self.hyd = self.hydraulics.step(
            &HydraulicsInput {
                lcsv_current_a: c.lcsv_current_a,
                input_speed_rad_s: w0[1],
                eop_speed_cmd_rad_s: c.eop_speed_rad_s,
            },
            self.dt_s,
        );
        self.hyd.line_pressure_pa
    }

    /// Stage 2: element and mode clutch pressures follow their commands, capped by `line`.
    #[inline]
    pub(super) fn step_pressures(&mut self, c: &ControlCommand, line: f64) {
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
    }

    /// Stage 3: gearbox coupling of the present shift phase and mode clutch capacity.
    #[inline]
    pub(super) fn gearbox_coupling(&self) -> Couplings {
        Couplings {
            gb: shift::coupling(&self.transmission, &self.shift, &self.element_pressure_pa),
            cap_mc: self.mode_clutch.capacity_nm(self.mode_clutch_pressure_pa),
        }
    }

    /// Stage 4: actuator torques (the motor's scaled back to the battery's power limits) and
    /// road loads and brakes at the speeds `w0` and the time `t` of t_k.
    #[inline]
    pub(super) fn torques(
        &self,
        c: &ControlCommand,
        w0: [f64; drivetrain::BODIES],
        t: f64,
    ) -> Torques {
        let eng = self
            .engine
            .output(&self.engine_state, c.engine_torque_nm, w0[0]);
        let isg = self.isg.step(c.isg_torque_nm, w0[0]);
        let mut mot = self.motor.step(c.motor_torque_nm, w0[1]);
        let [_, _, p_dis, p_chg] = self.battery_now;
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
        Torques {
            eng,
            isg,
            mot,
            v0,
            brake_nm,
            t_aero: self.vehicle.force_to_output_torque(road.aero_n),
            t_grade: self.vehicle.force_to_output_torque(road.grade_n),
            t_roll: self.vehicle.force_to_output_torque(road.rolling_n),
            t_brake: brake_nm / self.vehicle.final_drive_ratio,
            drag: self.hyd.mop_torque_nm
                * (w0[1] / self.drag_regularization_rad_s).clamp(-1.0, 1.0),
        }
    }

    /// Stage 5: inertia and ratio changes booked, the chain integrated, then an engine turning
    /// backwards with the mode clutch open stopped and shafts creeping to rest set to rest.
    #[inline]
    pub(super) fn step_drivetrain(
        &mut self,
        cpl: &Couplings,
        tq: &Torques,
        w0: [f64; drivetrain::BODIES],
    ) -> Motion {
        let gb = &cpl.gb;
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
        if cpl.cap_mc <= 0.0 {
            self.chain.locked[MODE_CLUTCH] = false;
        }
        let inp = ChainInput {
            inertia_kgm2: inertia,
            torque_nm: [
                tq.eng.torque_nm + tq.isg.torque_nm,
                tq.mot.torque_nm - tq.drag,
                -(tq.t_aero + tq.t_grade),
            ],
            ratio: [1.0, gb.ratio, 1.0],
            capacity_nm: [cpl.cap_mc, gb.capacity_nm, tq.t_roll + tq.t_brake],
        };
        let out = drivetrain::step(&inp, &mut self.chain, self.dt_s, &self.tol);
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
        Motion {
            inertia,
            out,
            engine_stop_j,
            rest_j,
        }
    }

    /// Stage 6: the battery delivers the motor's, the ISG's and the EOP's power at the OCV and
    /// resistance of t_k; the limits for the next step follow the new SOC.
    #[inline]
    pub(super) fn step_battery(&mut self, tq: &Torques) -> BatteryStep {
        let [ocv_v, r_ohm, _, _] = self.battery_now;
        let p_batt =
            tq.mot.electric_power_w + tq.isg.electric_power_w + self.hyd.eop_electric_power_w;
        let bo = self
            .battery
            .step_at(&mut self.battery_state, p_batt, self.dt_s, ocv_v, r_ohm);
        self.refresh_battery();
        BatteryStep {
            power_w: p_batt,
            out: bo,
        }
    }

    /// Stage 7, books: energy books, fuel and distance of this step.
    #[inline]
    pub(super) fn book_energy(&mut self, tq: &Torques, mo: &Motion, bat: &BatteryStep) {
        let dt = self.dt_s;
        let (eng, isg, mot, bo) = (&tq.eng, &tq.isg, &tq.mot, &bat.out);
        let (t_brake, t_roll, drag) = (tq.t_brake, tq.t_roll, tq.drag);
        let (out, rest_j) = (&mo.out, &mo.rest_j);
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
            e.engine_loss_j += fuel_j - engine_work + mo.engine_stop_j + rest_j[0];
            e.isg_work_j += isg_work;
            e.isg_loss_j += isg.electric_power_w * dt - isg_work;
            e.motor_work_j += motor_work;
            e.motor_loss_j += mot.electric_power_w * dt - motor_work;
            e.mop_j += drag * wm[1] * dt + rest_j[1];
            e.eop_j += self.hyd.eop_electric_power_w * dt;
            e.aero_j += tq.t_aero * wm[2] * dt;
            e.grade_j += tq.t_grade * wm[2] * dt;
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
    }

    /// Stage 7, transitions and events: engine state and shift phase move on; slips (one event
    /// per episode), completed shifts and mode changes are counted. Returns the slip flags.
    #[inline]
    pub(super) fn transitions_and_events(
        &mut self,
        c: &ControlCommand,
        cpl: &Couplings,
        tq: &Torques,
    ) -> u32 {
        let gb = &cpl.gb;
        self.engine.transition(
            &mut self.engine_state,
            c.engine_run == 1,
            tq.isg.torque_nm,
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
        let t1 = (self.k + 1) as f64 * self.dt_s;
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
        slip_flags
    }

    /// Stage 7, non-finite check: a state that went non-finite is reset to rest and counted.
    /// Returns the fault flags.
    #[inline]
    pub(super) fn reset_if_nonfinite(&mut self) -> u32 {
        let finite = self.chain.speed_rad_s.iter().all(|v| v.is_finite())
            && self.battery_state.soc.is_finite()
            && self.element_pressure_pa.iter().all(|v| v.is_finite())
            && self.mode_clutch_pressure_pa.is_finite();
        if finite {
            return 0;
        }
        self.totals.nonfinite_steps += 1;
        self.chain = ChainState::default();
        if !self.battery_state.soc.is_finite() {
            self.battery_state = self.battery.initial_state();
            self.refresh_battery();
        }
        self.element_pressure_pa = [0.0; MAX_ELEMENTS];
        self.mode_clutch_pressure_pa = 0.0;
        PlantState::FAULT_NONFINITE_STATE
    }

    /// Stage 8: acceleration over the step and the driver's pedals for t_{k+1}.
    #[inline]
    pub(super) fn step_driver(&mut self, tq: &Torques) {
        let dt = self.dt_s;
        let t1 = (self.k + 1) as f64 * dt;
        let v1 = self.vehicle.speed_mps(self.chain.speed_rad_s[2]);
        self.accel_mps2 = (v1 - tq.v0) / dt;
        self.driver
            .step(&mut self.driver_state, &self.cycle, t1, v1, dt);
    }
}
