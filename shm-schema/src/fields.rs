//! The payloads' fields as data: name, byte offset, scalar type, element count, unit, range and
//! a one-line description, for every field of [`PlantState`] and [`ControlCommand`].
//!
//! Other views of the contract (the FMU's modelDescription.xml and its get/set functions) are
//! generated from these tables, so they name, place and type each field exactly as the structs
//! do. Each entry is built by a macro that takes the offset with `offset_of!` and checks the
//! declared type against the struct's field at compile time; `tests/fields.rs` checks that the
//! entries cover every byte of each struct but repr(C) padding, so a field added to a struct and
//! not to its table fails the build's tests.

use core::mem::offset_of;

use crate::{ControlCommand, PlantState, MAX_ELEMENTS};

/// Scalar type of a field (of each element, for an array).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// `f64`.
    F64,
    /// `i32`.
    I32,
    /// `u32`.
    U32,
    /// `u64`.
    U64,
}

impl FieldKind {
    /// Size of one element in bytes.
    pub const fn size(self) -> usize {
        match self {
            Self::F64 | Self::U64 => 8,
            Self::I32 | Self::U32 => 4,
        }
    }
}

/// A Rust type a wire field may have: a scalar, or an array of one.
pub trait WireType {
    /// Scalar type of each element.
    const KIND: FieldKind;
    /// Number of elements (1 for a scalar).
    const LEN: usize;
}

impl WireType for f64 {
    const KIND: FieldKind = FieldKind::F64;
    const LEN: usize = 1;
}
impl WireType for i32 {
    const KIND: FieldKind = FieldKind::I32;
    const LEN: usize = 1;
}
impl WireType for u32 {
    const KIND: FieldKind = FieldKind::U32;
    const LEN: usize = 1;
}
impl WireType for u64 {
    const KIND: FieldKind = FieldKind::U64;
    const LEN: usize = 1;
}
impl<T: WireType, const N: usize> WireType for [T; N] {
    const KIND: FieldKind = T::KIND;
    const LEN: usize = N;
}

/// One field of a wire payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Field {
    /// Dotted path of the field in its struct (`header.step`, `soc`).
    pub name: &'static str,
    /// Byte offset in the struct.
    pub offset: usize,
    /// Scalar type of each element.
    pub kind: FieldKind,
    /// Number of elements (1 for a scalar).
    pub len: usize,
    /// Unit of a floating-point field (empty: none); `1` for a ratio.
    pub unit: &'static str,
    /// Smallest value the contract allows, if it says.
    pub min: Option<f64>,
    /// Largest value the contract allows, if it says.
    pub max: Option<f64>,
    /// True for a header field (step, time, version, tag, stamp) rather than a signal.
    pub header: bool,
    /// What the field holds.
    pub description: &'static str,
}

impl Field {
    /// Bytes the field occupies.
    pub const fn size(&self) -> usize {
        self.kind.size() * self.len
    }
}

macro_rules! field {
    ($S:ty, $($f:ident).+ : $T:ty, $unit:expr, $min:expr, $max:expr, $hdr:expr, $desc:expr) => {{
        // The declared type must be the struct field's type.
        #[allow(dead_code)]
        fn declared_type_matches(s: &$S) -> $T {
            s.$($f).+
        }
        Field {
            name: stringify!($($f).+),
            offset: offset_of!($S, $($f).+),
            kind: <$T as WireType>::KIND,
            len: <$T as WireType>::LEN,
            unit: $unit,
            min: $min,
            max: $max,
            header: $hdr,
            description: $desc,
        }
    }};
}

macro_rules! header_fields {
    ($S:ty) => {
        [
            field!($S, header.schema_version: u32, "", None, None, true,
                "Wire contract version of the sender"),
            field!($S, header.run_tag: u32, "", None, None, true,
                "Tag derived from the run id"),
            field!($S, header.step: u64, "", None, None, true, "Step number k"),
            field!($S, header.sim_time_s: f64, "s", None, None, true,
                "Simulated time k * dt"),
            field!($S, header.send_time_ns: u64, "", None, None, true,
                "Sender's monotonic clock at send, ns (0: not stamped)"),
        ]
    };
}

const fn concat<const A: usize, const B: usize, const C: usize>(
    a: [Field; A],
    b: [Field; B],
) -> [Field; C] {
    assert!(A + B == C);
    let mut out = [a[0]; C];
    let mut i = 0;
    while i < A {
        out[i] = a[i];
        i += 1;
    }
    while i < C {
        out[i] = b[i - A];
        i += 1;
    }
    out
}

const PLANT_STATE_SIGNALS: [Field; 27] = [
    field!(PlantState, accel_pedal: f64, "1", Some(0.0), Some(1.0), false,
        "Accelerator pedal position from the driver"),
    field!(PlantState, brake_pedal: f64, "1", Some(0.0), Some(1.0), false,
        "Brake pedal position from the driver"),
    field!(PlantState, vehicle_speed_mps: f64, "m/s", None, None, false, "Vehicle speed"),
    field!(PlantState, vehicle_accel_mps2: f64, "m/s2", None, None, false,
        "Vehicle acceleration over the last step"),
    field!(PlantState, engine_speed_rad_s: f64, "rad/s", None, None, false,
        "Engine crankshaft speed"),
    field!(PlantState, input_speed_rad_s: f64, "rad/s", None, None, false,
        "Transmission input shaft speed (equal to the traction motor's)"),
    field!(PlantState, output_speed_rad_s: f64, "rad/s", None, None, false,
        "Transmission output shaft speed"),
    field!(PlantState, engine_max_torque_nm: f64, "N.m", None, None, false,
        "Engine full-load torque at the present engine speed"),
    field!(PlantState, motor_max_torque_nm: f64, "N.m", Some(0.0), None, false,
        "Motor's motoring torque limit at the present speed"),
    field!(PlantState, motor_min_torque_nm: f64, "N.m", None, Some(0.0), false,
        "Motor's generating torque limit at the present speed"),
    field!(PlantState, soc: f64, "1", Some(0.0), Some(1.0), false, "Battery state of charge"),
    field!(PlantState, battery_voltage_v: f64, "V", None, None, false,
        "Battery terminal voltage"),
    field!(PlantState, battery_current_a: f64, "A", None, None, false,
        "Battery current (positive discharging)"),
    field!(PlantState, battery_max_discharge_w: f64, "W", Some(0.0), None, false,
        "Power the battery can deliver now"),
    field!(PlantState, battery_max_charge_w: f64, "W", Some(0.0), None, false,
        "Power the battery can accept now"),
    field!(PlantState, line_pressure_pa: f64, "Pa", None, None, false,
        "Measured line pressure"),
    field!(PlantState, atf_temp_c: f64, "degC", None, None, false,
        "Automatic transmission fluid temperature"),
    field!(PlantState, mop_flow_m3_s: f64, "m3/s", None, None, false,
        "Flow delivered by the mechanical oil pump"),
    field!(PlantState, demand_flow_m3_s: f64, "m3/s", None, None, false,
        "Flow the hydraulic system consumes (leakage and lubrication)"),
    field!(PlantState, mode_clutch_pressure_pa: f64, "Pa", None, None, false,
        "Measured mode (engine) clutch pressure"),
    field!(PlantState, element_pressure_pa: [f64; MAX_ELEMENTS], "Pa", None, None, false,
        "Measured pressure of each friction element, gear-train configuration order"),
    field!(PlantState, gear: i32, "", Some(-1.0), Some(6.0), false,
        "Gear engaged: 1..6, 0 neutral, -1 reverse; during a shift the off-going gear"),
    field!(PlantState, shift_phase: u32, "", Some(0.0), Some(3.0), false,
        "Shift phase: 0 none, 1 fill, 2 torque, 3 inertia"),
    field!(PlantState, engine_state: u32, "", Some(0.0), Some(2.0), false,
        "Engine state: 0 off, 1 cranking, 2 running"),
    field!(PlantState, mode_clutch_state: u32, "", Some(0.0), Some(2.0), false,
        "Mode clutch state: 0 open, 1 slipping, 2 locked"),
    field!(PlantState, slip_flags: u32, "", None, None, false,
        "Bit i: element i slips while it should hold; bit 31: mode clutch slips while locked"),
    field!(PlantState, fault_flags: u32, "", None, None, false,
        "Plant-side fault bits: 1 command rejected, 2 fail-safe, 4 late command, 8 non-finite state"),
];

const CONTROL_COMMAND_SIGNALS: [Field; 16] = [
    field!(ControlCommand, engine_torque_nm: f64, "N.m", None, None, false,
        "EMS: requested engine brake torque (limited to the full-load curve)"),
    field!(ControlCommand, isg_torque_nm: f64, "N.m", None, None, false,
        "HPCU: starter-generator torque at the crankshaft (cranking > 0)"),
    field!(ControlCommand, motor_torque_nm: f64, "N.m", None, None, false,
        "HPCU: traction motor torque at the input shaft"),
    field!(ControlCommand, friction_brake_torque_nm: f64, "N.m", Some(0.0), None, false,
        "HPCU: friction brake torque summed over the wheels"),
    field!(ControlCommand, mode_clutch_pressure_pa: f64, "Pa", None, None, false,
        "HPCU: mode (engine) clutch pressure command"),
    field!(ControlCommand, element_pressure_pa: [f64; MAX_ELEMENTS], "Pa", None, None, false,
        "TCU: pressure command of each friction element, gear-train configuration order"),
    field!(ControlCommand, lcsv_current_a: f64, "A", None, None, false,
        "TCU: line-pressure solenoid (normal-high VFS) current; zero gives Pmax"),
    field!(ControlCommand, line_pressure_target_pa: f64, "Pa", None, None, false,
        "TCU: the line pressure the current was chosen for (for traces)"),
    field!(ControlCommand, eop_speed_rad_s: f64, "rad/s", None, None, false,
        "TCU: electric oil pump speed command (0 = off)"),
    field!(ControlCommand, input_torque_est_nm: f64, "N.m", None, None, false,
        "TCU: the input torque the line pressure was chosen for"),
    field!(ControlCommand, gear_cmd: i32, "", Some(-1.0), Some(6.0), false,
        "TCU: gear to be in: 1..6, 0 neutral, -1 reverse; a change starts a shift"),
    field!(ControlCommand, engine_run: u32, "", Some(0.0), Some(1.0), false,
        "EMS: 1 fuel on, 0 fuel off"),
    field!(ControlCommand, hpcu_mode: u32, "", Some(0.0), Some(2.0), false,
        "HPCU mode: 0 EV, 1 HEV, 2 regen"),
    field!(ControlCommand, strategy: u32, "", Some(0.0), Some(1.0), false,
        "Line-pressure strategy in force: 0 existing, 1 optimal"),
    field!(ControlCommand, flags: u32, "", None, None, false,
        "Controller flags: 1 shift Pmax hold, 2 safe command"),
    field!(ControlCommand, calibration_id: u32, "", None, None, false,
        "Low 32 bits of the xxh3 digest of the controller's calibration (0: not given)"),
];

/// Every field of [`PlantState`], header first, in declaration order.
pub const PLANT_STATE_FIELDS: [Field; 32] = concat(header_fields!(PlantState), PLANT_STATE_SIGNALS);

/// Every field of [`ControlCommand`], header first, in declaration order.
pub const CONTROL_COMMAND_FIELDS: [Field; 21] =
    concat(header_fields!(ControlCommand), CONTROL_COMMAND_SIGNALS);
