//! AT hydraulics: LCSV, regulator valve, MOP and EOP, and the flow the system consumes.
//!
//! Signal path, each stage in its own file (paper section 2.2; TARGET_HEV.md):
//!
//! ```text
//! I_lcsv --solenoid.rs--> p_sig --regulator.rs--> P_cmd --play(Phys)--> P_h
//! w_in   --pumps.rs (MOP)--> Q_mop \
//! w_eop  --pumps.rs (EOP)--> Q_eop  +--> Q_sup --flow.rs--> P_flow: Qreq(P_flow, nu(T_atf)) = Q_sup
//! tau dP/dt = min(P_h, P_flow) - P                            line pressure P, Pa
//! T_mop = P D_mop / (2 pi eta_mech eta_seal)    P_mop = T_mop w_in = P Q_mop / eta_mop (eq. 2)
//!   (or, `pump_power_model = "required_flow"`: P_mop = P min(Qreq, Q_mop) / eta_mop)
//! P_eop,el = P Q_eop / (eta_eop eta_motor eta_dcdc)
//! ```
//!
//! Symbols: I_lcsv LCSV current (A); p_sig VFS signal pressure (Pa); P_cmd the line pressure
//! the current asks for, in [Pinit, Pmax] (Pa); Phys the hysteresis band (Pa); w_in AT input
//! shaft speed and w_eop EOP speed (rad/s); Q flows (m^3/s); nu ATF kinematic viscosity (cSt)
//! at the ATF temperature T_atf (degC); tau the regulator time constant (s).
//!
//! Line-pressure sag: while the pumps deliver more than the system consumes at P_h the
//! regulator spills the excess and P follows P_h. When they deliver less (MOP slow or stopped,
//! EOP off, hot thin fluid) the spill port closes and the line holds only the pressure P_flow
//! at which leakage equals supply; with both pumps stopped P_flow = 0 and the line drains with
//! tau. Demand is reported at the actual pressure P.
//!
//! All parameters come from `plant/config/hydraulics.toml` ([`HydraulicsParams`]); components
//! convert them to SI once in [`Hydraulics::new`]. [`Hydraulics::step`] does not allocate and
//! cannot fail: non-finite inputs count as zero current, standstill and EOP off.

pub mod flow;
pub mod params;
pub mod pumps;
pub mod regulator;
pub mod solenoid;

pub use flow::{FlowDemand, Viscosity};
pub use params::{
    AtfParams, EopParams, FlowDemandParams, HydraulicsError, HydraulicsParams, LcsvParams,
    MopParams, PumpPowerModel, RegulatorParams, RegulatorResponseParams,
};
pub use pumps::{Eop, Mop};
pub use regulator::Regulator;
pub use solenoid::Lcsv;

/// Inputs of one hydraulics step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HydraulicsInput {
    /// LCSV coil current, A (0 gives Pmax).
    pub lcsv_current_a: f64,
    /// AT input shaft speed, rad/s (the MOP's speed).
    pub input_speed_rad_s: f64,
    /// EOP speed command, rad/s (below the EOP's minimum speed: off).
    pub eop_speed_cmd_rad_s: f64,
}

/// Outputs of the hydraulics at the end of a step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HydraulicsOutput {
    /// Actual line pressure, Pa: after regulator dynamics, hysteresis and flow sag.
    pub line_pressure_pa: f64,
    /// Line pressure the LCSV current commands (nominal characteristic), Pa.
    pub line_pressure_cmd_pa: f64,
    /// Load torque of the MOP on the input shaft, N m, >= 0, opposing rotation.
    pub mop_torque_nm: f64,
    /// Flow the MOP delivers, m^3/s.
    pub mop_flow_m3_s: f64,
    /// Flow the EOP delivers, m^3/s.
    pub eop_flow_m3_s: f64,
    /// Flow the system consumes at the actual line pressure (leakage + lubrication), m^3/s.
    pub demand_flow_m3_s: f64,
    /// Shaft power the MOP draws from the input shaft, W (>= 0); equals torque * speed.
    pub mop_power_w: f64,
    /// Power the EOP draws from the HV battery through the DC/DC converter, W (>= 0).
    pub eop_electric_power_w: f64,
    /// Speed the EOP runs at, rad/s.
    pub eop_speed_rad_s: f64,
    /// ATF temperature, degC.
    pub atf_temp_c: f64,
    /// ATF kinematic viscosity, cSt.
    pub atf_viscosity_cst: f64,
    /// True when the pumps' flow, not the regulator, sets the line-pressure target.
    pub flow_limited: bool,
}

/// The hydraulic system: derived constants and the state of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hydraulics {
    lcsv: Lcsv,
    regulator: Regulator,
    mop: Mop,
    eop: Eop,
    demand: FlowDemand,
    /// Play-operator state P_h, Pa.
    hysteresis_state_pa: f64,
    /// Line pressure P, Pa.
    line_pressure_pa: f64,
    /// dt the cached step fraction holds for, s.
    cached_dt_s: f64,
    /// 1 - exp(-dt/tau) for `cached_dt_s`.
    cached_fraction: f64,
    out: HydraulicsOutput,
}

/// LCSV signal pressure at coil current `current_a`, Pa: the VFS characteristic (500 kPa at
/// 50 mA and below, 10 kPa at 850 mA and above with the built-in parameters).
pub fn lcsv_pressure_pa(p: &HydraulicsParams, current_a: f64) -> f64 {
    Lcsv::new(&p.lcsv).signal_pa(current_a)
}

/// Line pressure the regulator is commanded to at LCSV current `current_a`, Pa, in
/// [Pinit, Pmax] (nominal, falling-pressure branch; before hysteresis and dynamics).
pub fn line_pressure_cmd_pa(p: &HydraulicsParams, current_a: f64) -> f64 {
    let lcsv = Lcsv::new(&p.lcsv);
    Regulator::new(p, &lcsv).command_pa(lcsv.signal_pa(current_a))
}

/// LCSV current that commands line pressure `line_pa` (clamped to [Pinit, Pmax]), A: the
/// inverse of [`line_pressure_cmd_pa`].
pub fn lcsv_current_for_line_pressure_a(p: &HydraulicsParams, line_pa: f64) -> f64 {
    let lcsv = Lcsv::new(&p.lcsv);
    let signal = Regulator::new(p, &lcsv).signal_for_command_pa(line_pa);
    lcsv.current_for_signal_a(signal)
}

impl Hydraulics {
    /// The system at rest: pumps stopped, line drained (P = 0), solenoid de-energised (the
    /// hysteresis state at Pmax). `p` should have passed [`HydraulicsParams::validate`].
    pub fn new(p: &HydraulicsParams) -> Self {
        let lcsv = Lcsv::new(&p.lcsv);
        let regulator = Regulator::new(p, &lcsv);
        let demand = FlowDemand::fit(p);
        let mut h = Self {
            lcsv,
            regulator,
            mop: Mop::new(&p.mop),
            eop: Eop::new(&p.eop),
            demand,
            hysteresis_state_pa: regulator.p_max_pa,
            line_pressure_pa: 0.0,
            // No valid dt is 0, so the first step computes the fraction.
            cached_dt_s: 0.0,
            cached_fraction: 0.0,
            out: HydraulicsOutput::default(),
        };
        let rest = HydraulicsInput::default();
        let p_cmd = h.command_pa(&rest);
        let flow_limited = h.flow_pressure_pa(&rest) < p_cmd;
        h.out = h.evaluate(&rest, p_cmd, flow_limited);
        h
    }

    /// Puts the system in the steady state for `inp` (as if it had been held for a long time
    /// after a falling command) and returns its output.
    pub fn settle(&mut self, inp: &HydraulicsInput) -> HydraulicsOutput {
        let p_cmd = self.command_pa(inp);
        self.hysteresis_state_pa = p_cmd;
        let p_flow = self.flow_pressure_pa(inp);
        self.line_pressure_pa = p_cmd.min(p_flow);
        self.out = self.evaluate(inp, p_cmd, p_flow < p_cmd);
        self.out
    }

    /// Advances the hydraulics by `dt_s` (a non-positive or non-finite dt leaves the state as it
    /// is) and returns the output at the end of the step. No allocation.
    pub fn step(&mut self, inp: &HydraulicsInput, dt_s: f64) -> HydraulicsOutput {
        let p_cmd = self.command_pa(inp);
        let p_flow = self.flow_pressure_pa(inp);
        if dt_s > 0.0 && dt_s.is_finite() {
            self.hysteresis_state_pa = self.regulator.play(self.hysteresis_state_pa, p_cmd);
            let target = self.hysteresis_state_pa.min(p_flow);
            if dt_s != self.cached_dt_s {
                self.cached_dt_s = dt_s;
                self.cached_fraction = self.regulator.step_fraction(dt_s);
            }
            self.line_pressure_pa += self.cached_fraction * (target - self.line_pressure_pa);
        }
        self.out = self.evaluate(inp, p_cmd, p_flow < self.hysteresis_state_pa);
        self.out
    }

    /// Output of the last step (or of `new`/`settle`).
    pub fn output(&self) -> HydraulicsOutput {
        self.out
    }

    /// Changes the ATF temperature, degC (re-evaluates the viscosity; not for the hot path of
    /// a fixed-temperature run, but allocation free).
    pub fn set_atf_temp_c(&mut self, temp_c: f64) {
        self.demand.set_temp_c(temp_c);
    }

    /// The LCSV characteristic.
    pub fn lcsv(&self) -> &Lcsv {
        &self.lcsv
    }
    /// The regulator valve constants.
    pub fn regulator(&self) -> &Regulator {
        &self.regulator
    }
    /// The mechanical oil pump.
    pub fn mop(&self) -> &Mop {
        &self.mop
    }

    /// The MOP delivering `fraction` of its nominal flow ([`Mop::set_flow_fraction`]).
    pub fn set_mop_flow_fraction(&mut self, fraction: f64) {
        self.mop.set_flow_fraction(fraction);
    }
    /// The electric oil pump.
    pub fn eop(&self) -> &Eop {
        &self.eop
    }
    /// The flow demand at the present ATF temperature.
    pub fn demand(&self) -> &FlowDemand {
        &self.demand
    }
    /// Play-operator (hysteresis) state P_h, Pa.
    pub fn hysteresis_state_pa(&self) -> f64 {
        self.hysteresis_state_pa
    }

    fn command_pa(&self, inp: &HydraulicsInput) -> f64 {
        self.regulator
            .command_pa(self.lcsv.signal_pa(inp.lcsv_current_a))
    }

    fn flow_pressure_pa(&self, inp: &HydraulicsInput) -> f64 {
        let q =
            self.mop.flow_m3_s(inp.input_speed_rad_s) + self.eop.flow_m3_s(inp.eop_speed_cmd_rad_s);
        self.demand.pressure_for_flow_pa(q)
    }

    fn evaluate(&self, inp: &HydraulicsInput, p_cmd: f64, flow_limited: bool) -> HydraulicsOutput {
        let p = self.line_pressure_pa;
        let demand_flow_m3_s = self.demand.flow_m3_s(p);
        let mop = self.mop.point(inp.input_speed_rad_s, p, demand_flow_m3_s);
        let eop = self.eop.point(inp.eop_speed_cmd_rad_s, p);
        HydraulicsOutput {
            line_pressure_pa: p,
            line_pressure_cmd_pa: p_cmd,
            mop_torque_nm: mop.torque_nm,
            mop_flow_m3_s: mop.flow_m3_s,
            eop_flow_m3_s: eop.pump.flow_m3_s,
            demand_flow_m3_s,
            mop_power_w: mop.shaft_power_w,
            eop_electric_power_w: eop.electric_power_w,
            eop_speed_rad_s: eop.pump.speed_rad_s,
            atf_temp_c: self.demand.temp_c(),
            atf_viscosity_cst: self.demand.viscosity_cst(),
            flow_limited,
        }
    }
}
