//! Engine management: engine torque, idle stop and start, fuel cut.
//!
//! The EMS turns the HPCU's request into the engine command: brake torque
//! T_e,cmd = clamp(T_e,req, 0, T_e,max(w_e)) with T_e,max the full-load torque the plant reports,
//! and the fuel flag. Idle stop: whenever the mode clutch is open the engine is off (a parallel
//! HEV without a torque converter has no use for idling). Start: fuel goes on once the ISG has
//! cranked the engine above its firing speed. While coupled the engine stays fired, a zero-torque
//! request holding it at its own friction (no drag on the input shaft, which the line pressure
//! would otherwise have to hold); fuel is cut above its maximum speed, and when the clutch opens.

use shm_schema::PlantState;

use crate::calibration::ControllerCalibration;
use crate::hpcu::{EngineRequest, HpcuOutput};
use hil_common::units::RAD_S_PER_RPM;

/// Engine command of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmsOutput {
    /// Brake torque request, N m (>= 0).
    pub engine_torque_nm: f64,
    /// 1 = fuel on, 0 = fuel off.
    pub engine_run: u32,
}

/// The engine management unit.
#[derive(Debug, Clone)]
pub struct Ems {
    firing_rad_s: f64,
    max_rad_s: f64,
    starts: u64,
    was_running: bool,
}

impl Ems {
    /// Builds the unit from a validated calibration.
    pub fn new(cal: &ControllerCalibration) -> Self {
        Self {
            firing_rad_s: cal.ems.engine_firing_speed_rpm * RAD_S_PER_RPM,
            max_rad_s: cal.ems.engine_max_speed_rpm * RAD_S_PER_RPM,
            starts: 0,
            was_running: false,
        }
    }

    /// Engine starts (fuel on after being off).
    pub fn starts(&self) -> u64 {
        self.starts
    }

    /// One update. Never allocates.
    pub fn update(&mut self, s: &PlantState, h: &HpcuOutput) -> EmsOutput {
        let w_e = s.engine_speed_rad_s;
        let overspeed = w_e > self.max_rad_s;
        let out = match h.engine {
            EngineRequest::Off => EmsOutput {
                engine_torque_nm: 0.0,
                engine_run: 0,
            },
            EngineRequest::Start => EmsOutput {
                engine_torque_nm: 0.0,
                engine_run: u32::from(w_e > self.firing_rad_s && !overspeed),
            },
            EngineRequest::Run => {
                let t = h
                    .engine_torque_nm
                    .min(s.engine_max_torque_nm.max(0.0))
                    .max(0.0);
                let fuel = t > 0.0 && !overspeed;
                EmsOutput {
                    engine_torque_nm: if fuel { t } else { 0.0 },
                    // Keep the engine fired while coupled unless overspeed; a zero-torque request
                    // with fuel on holds the engine at its own friction (no drag on the input).
                    engine_run: u32::from(!overspeed),
                }
            }
        };
        let running = out.engine_run == 1;
        if running && !self.was_running {
            self.starts += 1;
        }
        self.was_running = running;
        out
    }
}
