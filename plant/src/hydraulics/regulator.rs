//! Regulator valve: LCSV signal to line pressure, hysteresis band, first-order response.
//!
//! Static map (the spool balances signal force plus spring against line pressure, so the map is
//! affine; its two constants follow from the end points \[D\]):
//!
//! ```text
//! P_cmd = Pinit + (Pmax - Pinit) * (p_sig - p_sig_min) / (p_sig_max - p_sig_min)
//! ```
//!
//! With Pinit = 4 bar, Pmax = 16 bar and the LCSV's 10..500 kPa, the gain is 2.45 Pa/Pa.
//!
//! Hysteresis (paper section 3.3.1, Fig. 4: the pressure for falling and rising current lie on
//! two branches Phys apart, "the actual line pressure can be lower than the required line
//! pressure by as much as Phys"). Modelled as a play (backlash) operator on the pressure
//! command, one-sided below it:
//!
//! ```text
//! P_h[k] = clamp(P_h[k-1], L(P_cmd[k]), P_cmd[k])
//! L(P_cmd) = max(P_cmd - Phys, Pinit, 2 P_cmd - Pmax)
//! ```
//!
//! A command that falls drags P_h down with it (P_h = P_cmd: the nominal characteristic is the
//! falling-pressure branch); a command that rises leaves P_h up to Phys below it (P_h =
//! P_cmd - Phys once it rose by more than Phys); small reversals inside the band do not move
//! P_h at all. The settled line pressure thus always lies in [P_cmd - Phys, P_cmd], which is
//! what the paper's margin Pmargin = Phys + Pkiss covers. The band closes at both ends of the
//! range, as the loop of a saturating valve does: at Pinit the regulator sits on its floor,
//! and towards Pmax the solenoid reaches its stop (signal saturated), so the band narrows
//! linearly over the last Phys and zero current gives exactly Pmax from either direction \[A\].
//!
//! Response: the line pressure P follows its target first-order,
//!
//! ```text
//! tau dP/dt = P_target - P,   P_target = min(P_h, P_flow)
//! ```
//!
//! integrated exactly over a step (P += (1 - exp(-dt/tau)) (P_target - P)). P_flow is the
//! pressure the pumps' flow can hold against the leakage (see flow.rs); tau lumps the
//! regulator spool and the line's compliance \[A\].

use super::params::HydraulicsParams;
use super::solenoid::Lcsv;
use hil_common::units::PA_PER_BAR;

/// Regulator valve constants in SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Regulator {
    /// Pinit, Pa.
    pub p_init_pa: f64,
    /// Pmax, Pa.
    pub p_max_pa: f64,
    /// Phys, Pa.
    pub hysteresis_pa: f64,
    /// tau, s.
    pub time_constant_s: f64,
    /// Lowest LCSV signal, Pa (maps to Pinit).
    signal_min_pa: f64,
    /// dP_cmd / dp_sig, Pa/Pa. \[D\]
    gain: f64,
}

impl Regulator {
    /// From `[regulator]`, `[regulator_response]` and the LCSV's signal range.
    pub fn new(p: &HydraulicsParams, lcsv: &Lcsv) -> Self {
        let p_init_pa = p.regulator.p_init_bar * PA_PER_BAR;
        let p_max_pa = p.regulator.p_max_bar * PA_PER_BAR;
        Self {
            p_init_pa,
            p_max_pa,
            hysteresis_pa: p.regulator.hysteresis_bar * PA_PER_BAR,
            time_constant_s: p.regulator_response.time_constant_s,
            signal_min_pa: lcsv.min_signal_pa,
            gain: (p_max_pa - p_init_pa) / (lcsv.max_signal_pa - lcsv.min_signal_pa),
        }
    }

    /// Commanded line pressure P_cmd for LCSV signal pressure `signal_pa`, Pa, in
    /// [Pinit, Pmax].
    pub fn command_pa(&self, signal_pa: f64) -> f64 {
        // max/min rather than clamp: never panics, even for unvalidated limits.
        (self.p_init_pa + self.gain * (signal_pa - self.signal_min_pa))
            .min(self.p_max_pa)
            .max(self.p_init_pa)
    }

    /// LCSV signal pressure that commands line pressure `line_pa` (clamped to
    /// [Pinit, Pmax]), Pa: the inverse of [`Regulator::command_pa`].
    pub fn signal_for_command_pa(&self, line_pa: f64) -> f64 {
        let p = line_pa.min(self.p_max_pa).max(self.p_init_pa);
        self.signal_min_pa + (p - self.p_init_pa) / self.gain
    }

    /// One step of the play operator: the new hysteresis state for command `p_cmd_pa` (in
    /// [Pinit, Pmax]).
    pub fn play(&self, state_pa: f64, p_cmd_pa: f64) -> f64 {
        let lower = (p_cmd_pa - self.hysteresis_pa)
            .max(self.p_init_pa)
            .max(2.0 * p_cmd_pa - self.p_max_pa);
        state_pa.max(lower).min(p_cmd_pa)
    }

    /// Fraction of the remaining error closed in one step of `dt_s`: 1 - exp(-dt/tau).
    pub fn step_fraction(&self, dt_s: f64) -> f64 {
        -(-dt_s / self.time_constant_s).exp_m1()
    }
}
