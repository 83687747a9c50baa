//! The vehicle's control units as pure update functions over a [`shm_schema::PlantState`]:
//! HPCU (mode selection, power split, regeneration), TCU (shift schedule, shift execution, line
//! pressure) and EMS (engine torque, start and stop). Depends on the wire contract and its
//! calibration files only, never on the plant model.
//!
//! One step: the controller answers PlantState k with ControlCommand k,
//! u_k = f(x_k, s_k) where x_k are the sensors at t_k and s_k the units' internal state (timers
//! count steps through `header.step`; no clock is read). The units run in the order HPCU (torque
//! split and mode clutch), EMS (engine command), TCU (gear, element pressures, line pressure for
//! the torque the HPCU just commanded, EOP). A state with a non-finite field gets the safe
//! command: zero LCSV current (normal-high solenoid, so Pmax), zero motor, engine and ISG torque,
//! engine fuel off, the present gear held; the state is not used and a counter counts it.

pub mod calibration;
pub mod ems;
pub mod hpcu;
pub mod line_pressure;
pub mod shift_schedule;
pub mod tcu;
pub mod vfs;

use shm_schema::{ControlCommand, Header, PlantState, Strategy, MAX_ELEMENTS, SCHEMA_VERSION};

pub use calibration::{Calibration, CalibrationError, ControllerCalibration, OolCalibration};
pub use hpcu::{Coupling, Hpcu, HpcuOutput};
pub use tcu::{Tcu, TcuOutput};

/// Event counters of a controller run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// States answered with the safe command because a field was not finite.
    pub nonfinite_states: u64,
    /// States answered.
    pub updates: u64,
    /// Upshifts started.
    pub upshifts: u64,
    /// Downshifts started.
    pub downshifts: u64,
    /// EV to HEV changes completed (mode clutch locked).
    pub mode_changes: u64,
    /// Engine starts abandoned (no synchronisation in time).
    pub aborted_starts: u64,
    /// Engine starts (fuel on after off).
    pub engine_starts: u64,
}

/// HPCU + EMS + TCU with their calibration.
#[derive(Debug, Clone)]
pub struct Controller {
    hpcu: hpcu::Hpcu,
    tcu: tcu::Tcu,
    ems: ems::Ems,
    strategy: Strategy,
    p_max_pa: f64,
    nonfinite: u64,
    updates: u64,
}

impl Controller {
    /// Builds the controller; fails if the calibration is inconsistent.
    pub fn try_new(cal: Calibration, strategy: Strategy) -> Result<Self, CalibrationError> {
        cal.check_consistent("calibration")?;
        Ok(Self {
            hpcu: hpcu::Hpcu::new(&cal)?,
            tcu: tcu::Tcu::new(&cal, strategy)?,
            ems: ems::Ems::new(&cal.controller),
            strategy,
            p_max_pa: cal.line_pressure.p_max_pa(),
            nonfinite: 0,
            updates: 0,
        })
    }

    /// Builds the controller from a calibration obtained through [`Calibration::builtin`] or
    /// [`Calibration::load`].
    ///
    /// # Panics
    /// Only if `cal` was assembled by hand and is inconsistent; use [`Controller::try_new`] then.
    pub fn new(cal: Calibration, strategy: Strategy) -> Self {
        // Invariant: builtin() and load() validate every table this constructor interpolates,
        // so try_new cannot fail for their results.
        Self::try_new(cal, strategy).expect("calibration validated by Calibration::builtin/load")
    }

    /// Answers PlantState k with ControlCommand k. Never allocates, never panics.
    pub fn update(&mut self, state: &PlantState) -> ControlCommand {
        self.updates += 1;
        let header = Header {
            schema_version: SCHEMA_VERSION,
            send_time_ns: 0,
            ..state.header
        };
        if !state.is_finite() {
            self.nonfinite += 1;
            return self.safe_command(header);
        }
        let h = self.hpcu.update(state, self.tcu.gear_cmd());
        let e = self.ems.update(state, &h);
        let t = self.tcu.update(state, &h);
        let mut cmd = ControlCommand {
            header,
            engine_torque_nm: e.engine_torque_nm,
            isg_torque_nm: h.isg_torque_nm,
            motor_torque_nm: h.motor_torque_nm,
            friction_brake_torque_nm: h.friction_brake_torque_nm,
            mode_clutch_pressure_pa: h.mode_clutch_pressure_pa,
            engine_run: e.engine_run,
            hpcu_mode: h.mode as u32,
            strategy: self.strategy as u32,
            ..ControlCommand::default()
        };
        tcu::Tcu::fill(&t, &mut cmd);
        if !cmd.is_finite() {
            // Defensive: a calibration edge case must never put a NaN on the wire.
            self.nonfinite += 1;
            return self.safe_command(header);
        }
        cmd
    }

    fn safe_command(&self, header: Header) -> ControlCommand {
        let gear = self.tcu.gear_cmd();
        let mut cmd = ControlCommand::failsafe(header, gear);
        cmd.flags |= ControlCommand::FLAG_SAFE_COMMAND;
        cmd.strategy = self.strategy as u32;
        cmd.line_pressure_target_pa = self.p_max_pa;
        // Hold the present gear: its elements stay applied (capped by line pressure in the plant).
        let mut element = [0.0; MAX_ELEMENTS];
        for &slot in self.tcu.engaged_slots(gear) {
            if slot < MAX_ELEMENTS {
                element[slot] = self.p_max_pa;
            }
        }
        cmd.element_pressure_pa = element;
        cmd
    }

    /// States answered with the safe command because they carried a non-finite field.
    pub fn nonfinite_states(&self) -> u64 {
        self.nonfinite
    }

    /// All event counters.
    pub fn counters(&self) -> Counters {
        Counters {
            nonfinite_states: self.nonfinite,
            updates: self.updates,
            upshifts: self.tcu.upshifts(),
            downshifts: self.tcu.downshifts(),
            mode_changes: self.hpcu.mode_changes(),
            aborted_starts: self.hpcu.aborted_starts(),
            engine_starts: self.ems.starts(),
        }
    }

    /// Line-pressure strategy in force.
    pub fn strategy(&self) -> Strategy {
        self.strategy
    }

    /// The HPCU (for inspection in tests and tools).
    pub fn hpcu(&self) -> &hpcu::Hpcu {
        &self.hpcu
    }
}
