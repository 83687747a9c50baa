use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::{Header, MAX_ELEMENTS};

/// What the plant's sensors report at step k: everything the control units may read.
///
/// Sign conventions: speeds are positive in the forward driving direction; torques and powers
/// are positive when they drive the vehicle (motoring), negative when generating or braking.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("hil.PlantState.v2")]
pub struct PlantState {
    /// Step, time, version and send stamp.
    pub header: Header,
    /// Accelerator pedal position from the driver, 0..1.
    pub accel_pedal: f64,
    /// Brake pedal position from the driver, 0..1.
    pub brake_pedal: f64,
    /// Vehicle speed, m/s.
    pub vehicle_speed_mps: f64,
    /// Vehicle acceleration over the last step, m/s^2.
    pub vehicle_accel_mps2: f64,
    /// Engine crankshaft speed, rad/s.
    pub engine_speed_rad_s: f64,
    /// Transmission input shaft speed (equal to the traction motor's), rad/s.
    pub input_speed_rad_s: f64,
    /// Transmission output shaft speed, rad/s.
    pub output_speed_rad_s: f64,
    /// Engine full-load torque at the present engine speed, N m.
    pub engine_max_torque_nm: f64,
    /// Motor's motoring torque limit at the present speed, N m (>= 0).
    pub motor_max_torque_nm: f64,
    /// Motor's generating torque limit at the present speed, N m (<= 0).
    pub motor_min_torque_nm: f64,
    /// Battery state of charge, 0..1.
    pub soc: f64,
    /// Battery terminal voltage, V.
    pub battery_voltage_v: f64,
    /// Battery current, A (positive discharging).
    pub battery_current_a: f64,
    /// Power the battery can deliver now, W (>= 0).
    pub battery_max_discharge_w: f64,
    /// Power the battery can accept now, W (>= 0).
    pub battery_max_charge_w: f64,
    /// Measured line pressure, Pa.
    pub line_pressure_pa: f64,
    /// Automatic transmission fluid temperature, deg C.
    pub atf_temp_c: f64,
    /// Flow delivered by the mechanical oil pump, m^3/s.
    pub mop_flow_m3_s: f64,
    /// Flow the hydraulic system consumes (leakage and lubrication), m^3/s.
    pub demand_flow_m3_s: f64,
    /// Measured mode (engine) clutch pressure, Pa.
    pub mode_clutch_pressure_pa: f64,
    /// Measured pressure of each friction element, Pa, in gear-train configuration order.
    pub element_pressure_pa: [f64; MAX_ELEMENTS],
    /// Gear engaged: 1..=6, 0 neutral, -1 reverse. During a shift, the off-going gear.
    pub gear: i32,
    /// [`ShiftPhase`] as u32.
    pub shift_phase: u32,
    /// [`EngineState`] as u32.
    pub engine_state: u32,
    /// [`ModeClutchState`] as u32.
    pub mode_clutch_state: u32,
    /// Bit i set: friction element i is slipping while it should hold. Bit 31: mode clutch
    /// slipping while commanded locked.
    pub slip_flags: u32,
    /// Plant-side fault bits: see the `FAULT_*` constants.
    pub fault_flags: u32,
}

impl PlantState {
    /// The last command carried a non-finite value and was rejected; the previous good one
    /// was held.
    pub const FAULT_COMMAND_REJECTED: u32 = 1 << 0;
    /// The plant is in fail-safe (no command within the watchdog).
    pub const FAULT_FAILSAFE: u32 = 1 << 1;
    /// The last command did not arrive within the step's budget and was held.
    pub const FAULT_LATE_COMMAND: u32 = 1 << 2;
    /// The plant state went non-finite and was clamped; counted in the summary.
    pub const FAULT_NONFINITE_STATE: u32 = 1 << 3;
}

impl Default for PlantState {
    fn default() -> Self {
        Self {
            header: Header::default(),
            accel_pedal: 0.0,
            brake_pedal: 0.0,
            vehicle_speed_mps: 0.0,
            vehicle_accel_mps2: 0.0,
            engine_speed_rad_s: 0.0,
            input_speed_rad_s: 0.0,
            output_speed_rad_s: 0.0,
            engine_max_torque_nm: 0.0,
            motor_max_torque_nm: 0.0,
            motor_min_torque_nm: 0.0,
            soc: 0.0,
            battery_voltage_v: 0.0,
            battery_current_a: 0.0,
            battery_max_discharge_w: 0.0,
            battery_max_charge_w: 0.0,
            line_pressure_pa: 0.0,
            atf_temp_c: 0.0,
            mop_flow_m3_s: 0.0,
            demand_flow_m3_s: 0.0,
            mode_clutch_pressure_pa: 0.0,
            element_pressure_pa: [0.0; MAX_ELEMENTS],
            gear: 0,
            shift_phase: 0,
            engine_state: 0,
            mode_clutch_state: 0,
            slip_flags: 0,
            fault_flags: 0,
        }
    }
}

impl PlantState {
    /// True when every floating-point field is finite.
    pub fn is_finite(&self) -> bool {
        let scalars = [
            self.header.sim_time_s,
            self.accel_pedal,
            self.brake_pedal,
            self.vehicle_speed_mps,
            self.vehicle_accel_mps2,
            self.engine_speed_rad_s,
            self.input_speed_rad_s,
            self.output_speed_rad_s,
            self.engine_max_torque_nm,
            self.motor_max_torque_nm,
            self.motor_min_torque_nm,
            self.soc,
            self.battery_voltage_v,
            self.battery_current_a,
            self.battery_max_discharge_w,
            self.battery_max_charge_w,
            self.line_pressure_pa,
            self.atf_temp_c,
            self.mop_flow_m3_s,
            self.demand_flow_m3_s,
            self.mode_clutch_pressure_pa,
        ];
        scalars.iter().all(|v| v.is_finite())
            && self.element_pressure_pa.iter().all(|v| v.is_finite())
    }
}

/// Phase of a gear shift, as carried in [`PlantState::shift_phase`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ShiftPhase {
    /// No shift in progress.
    None = 0,
    /// On-coming element filling, below its kiss point.
    Fill = 1,
    /// Torque handed over from the off-going to the on-coming element.
    Torque = 2,
    /// On-coming element slipping while the input speed moves to the new ratio.
    Inertia = 3,
}

impl ShiftPhase {
    /// Decodes the wire value; unknown values read as `None`.
    pub fn from_u32(v: u32) -> Self {
        match v {
            1 => Self::Fill,
            2 => Self::Torque,
            3 => Self::Inertia,
            _ => Self::None,
        }
    }
}

/// Engine operating state, as carried in [`PlantState::engine_state`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EngineState {
    /// Not turning, or turning without fuel below firing speed.
    Off = 0,
    /// Turned by the starter-generator towards firing speed.
    Cranking = 1,
    /// Firing (fuel may still be cut).
    Running = 2,
}

impl EngineState {
    /// Decodes the wire value; unknown values read as `Off`.
    pub fn from_u32(v: u32) -> Self {
        match v {
            1 => Self::Cranking,
            2 => Self::Running,
            _ => Self::Off,
        }
    }
}

/// Mode (engine) clutch state, as carried in [`PlantState::mode_clutch_state`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ModeClutchState {
    /// Pressure below the kiss point: no torque.
    Open = 0,
    /// Transmitting its capacity torque with the two sides at different speeds.
    Slipping = 1,
    /// Engine and input shaft turn together.
    Locked = 2,
}

impl ModeClutchState {
    /// Decodes the wire value; unknown values read as `Open`.
    pub fn from_u32(v: u32) -> Self {
        match v {
            1 => Self::Slipping,
            2 => Self::Locked,
            _ => Self::Open,
        }
    }
}
