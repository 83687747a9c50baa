//! The plant behind the FMI calls, in plain Rust: parameters, inputs, outputs, the fixed 1 ms
//! step and saved states. The C functions in `abi.rs` are a thin layer over this.
//!
//! Step contract (the same as the closed loop's): the outputs after initialization are
//! `PlantState` 0; `doStep(t, h)` takes the inputs as the answer to the present step k, stamps
//! them with step k, integrates h / 1 ms steps with them (`PlantRunner::apply`, the code every
//! run uses), and leaves `PlantState` k + h / 1 ms in the outputs. A closed loop that reads the
//! outputs, runs a controller on them and sets its command as the inputs before each 1 ms
//! `doStep` is therefore the in-process run, step for step.

use plant::runner::{PlantRunner, RunnerInputs, RunnerSetup};
use shm_schema::fields::{Field, FieldKind};
use shm_schema::{ControlCommand, Header, PlantState, ServiceNames, STEP_S};

use crate::variables::{variables, Causality, Param, Slot, VarType, Variable, MODEL_IDENTIFIER};

/// An error for the importer's log: what was asked and why it cannot be done.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FmuError(pub String);

impl std::fmt::Display for FmuError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

fn a_an(word: &str) -> String {
    let article = if word.starts_with(['I', 'U']) {
        "an"
    } else {
        "a"
    };
    format!("{article} {word}")
}

fn err<T>(msg: impl Into<String>) -> Result<T, FmuError> {
    Err(FmuError(msg.into()))
}

/// Where the FMU is in the FMI state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// After instantiation: parameters and inputs may be set.
    Instantiated,
    /// Between enter and exit of initialization mode.
    Initialization,
    /// Stepping.
    Step,
    /// After terminate.
    Terminated,
}

/// How a `doStep` ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepEnd {
    /// The cycle slice is integrated to its end: no further step is possible.
    pub slice_ended: bool,
}

#[derive(Debug, Clone, PartialEq)]
struct Params {
    cycle: String,
    t0_s: f64,
    duration_s: f64,
    plant_config: String,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            cycle: "ftp72".into(),
            t0_s: 0.0,
            duration_s: 0.0,
            plant_config: String::new(),
        }
    }
}

/// A saved FMU state (`fmi3GetFMUState`).
#[derive(Clone)]
pub struct Saved {
    runner: PlantRunner,
    command: ControlCommand,
    state: PlantState,
}

/// The plant as an FMU instance.
pub struct FmuPlant {
    vars: Vec<Variable>,
    mode: Mode,
    params: Params,
    runner: Option<PlantRunner>,
    built_from: Option<Params>,
    command: ControlCommand,
    state: PlantState,
    run_tag: u32,
}

impl Default for FmuPlant {
    fn default() -> Self {
        Self::new()
    }
}

fn read<T: Copy>(base: *const u8, offset: usize) -> T {
    // SAFETY: `offset` and `T` come from the field tables, whose entries are built with
    // `offset_of!` and type-checked against the struct at compile time, and `base` points to a
    // live struct of that type.
    unsafe { std::ptr::read_unaligned(base.add(offset) as *const T) }
}

fn write<T: Copy>(base: *mut u8, offset: usize, v: T) {
    // SAFETY: as in `read`; every bit pattern is valid for the scalar field types.
    unsafe { std::ptr::write_unaligned(base.add(offset) as *mut T, v) }
}

/// The value of element `i` of `f` in `s`, as f64 (exact for f64, i32 and u32).
fn elem_f64<S>(s: &S, f: &Field, i: usize) -> f64 {
    let base = s as *const S as *const u8;
    let off = f.offset + i * f.kind.size();
    match f.kind {
        FieldKind::F64 => read::<f64>(base, off),
        FieldKind::I32 => f64::from(read::<i32>(base, off)),
        FieldKind::U32 => f64::from(read::<u32>(base, off)),
        FieldKind::U64 => read::<u64>(base, off) as f64,
    }
}

/// Reads element `i` of field `f` from a payload.
pub fn get_elem<S, T: Copy>(s: &S, f: &Field, i: usize) -> T {
    read::<T>(s as *const S as *const u8, f.offset + i * f.kind.size())
}

/// Writes element `i` of field `f` into a payload.
pub fn set_elem<S, T: Copy>(s: &mut S, f: &Field, i: usize, v: T) {
    write::<T>(s as *mut S as *mut u8, f.offset + i * f.kind.size(), v)
}

impl FmuPlant {
    /// A new instance with default parameters (FTP-72 from 0 s to its end, built-in plant).
    pub fn new() -> Self {
        Self {
            vars: variables(),
            mode: Mode::Instantiated,
            params: Params::default(),
            runner: None,
            built_from: None,
            command: ControlCommand::default(),
            state: PlantState::default(),
            run_tag: ServiceNames::run_tag(MODEL_IDENTIFIER),
        }
    }

    /// The state machine's position.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The variable with value reference `vr`, checked to be of type `ty`: its slot and its
    /// index (for messages). No allocation unless it fails.
    fn var(&self, vr: u32, ty: VarType) -> Result<(Slot, usize), FmuError> {
        let i = self.vars.binary_search_by_key(&vr, |v| v.vr).ok();
        match i.map(|i| (i, &self.vars[i])) {
            None => err(format!("value reference {vr}: no such variable")),
            Some((_, v)) if v.ty != ty => err(format!(
                "value reference {vr} ({}) is {}, not {}",
                v.name,
                a_an(v.ty.element()),
                a_an(ty.element())
            )),
            Some((i, v)) => Ok((v.slot, i)),
        }
    }

    fn settable(&self, i: usize) -> Result<(), FmuError> {
        let v = &self.vars[i];
        match (v.causality, self.mode) {
            (Causality::Output | Causality::Independent, _) => {
                err(format!("{} is an output; it cannot be set", v.name))
            }
            (Causality::Parameter, Mode::Instantiated | Mode::Initialization) => Ok(()),
            (Causality::Parameter, _) => err(format!(
                "{} is a fixed parameter; set it before initialization ends",
                v.name
            )),
            (Causality::Input, Mode::Terminated) => {
                err(format!("{}: the instance is terminated", v.name))
            }
            (Causality::Input, _) => Ok(()),
        }
    }

    /// Builds the plant from the parameters if it is not built from the present ones. Errors
    /// say which parameter, file, key or row is bad (the plant's own loader messages).
    pub fn ensure_built(&mut self) -> Result<(), FmuError> {
        if self.runner.is_some() && self.built_from.as_ref() == Some(&self.params) {
            return Ok(());
        }
        let p = &self.params;
        if !(p.t0_s.is_finite() && p.t0_s >= 0.0) {
            return err(format!("t0_s = {}: allowed a finite value >= 0 s", p.t0_s));
        }
        if !(p.duration_s.is_finite() && p.duration_s >= 0.0) {
            return err(format!(
                "duration_s = {}: allowed a finite value >= 0 s (0: to the cycle's end)",
                p.duration_s
            ));
        }
        let inputs = RunnerInputs {
            plant_config: (!p.plant_config.is_empty()).then(|| p.plant_config.clone().into()),
            runner_config: None,
            cycle: p.cycle.clone(),
            t0_s: Some(p.t0_s),
            t1_s: None,
            duration_s: (p.duration_s > 0.0).then_some(p.duration_s),
            ..RunnerInputs::default()
        };
        // The FMU always has a command (its inputs), so no step is ever missing one and the
        // watchdog never counts.
        let setup = RunnerSetup::build(&inputs, self.run_tag, u64::MAX)
            .map_err(|e| FmuError(format!("building the plant: {e}")))?;
        let mut runner = setup.runner;
        self.state = runner.state();
        self.runner = Some(runner);
        self.built_from = Some(self.params.clone());
        Ok(())
    }

    /// Enter initialization mode.
    pub fn enter_initialization(&mut self, start_time_s: f64) -> Result<(), FmuError> {
        if self.mode != Mode::Instantiated {
            return err(format!(
                "enterInitializationMode in {:?} mode: allowed only after instantiation",
                self.mode
            ));
        }
        if start_time_s != 0.0 {
            return err(format!(
                "startTime = {start_time_s} s: the FMU's time starts at 0 at the slice start \
                 (choose the slice with the t0_s parameter)"
            ));
        }
        self.mode = Mode::Initialization;
        Ok(())
    }

    /// Exit initialization mode: the plant is built and its outputs are state 0.
    pub fn exit_initialization(&mut self) -> Result<(), FmuError> {
        if self.mode != Mode::Initialization {
            return err(format!(
                "exitInitializationMode in {:?} mode: allowed only in initialization mode",
                self.mode
            ));
        }
        self.ensure_built()?;
        self.mode = Mode::Step;
        Ok(())
    }

    /// Terminate.
    pub fn terminate(&mut self) {
        self.mode = Mode::Terminated;
    }

    /// Reset to the state after instantiation (parameters to their defaults).
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    fn outputs_ready(&mut self, i: usize) -> Result<(), FmuError> {
        if self.mode == Mode::Instantiated {
            return err(format!(
                "{}: outputs are known from initialization mode on",
                self.vars[i].name
            ));
        }
        self.ensure_built()
    }

    /// Present simulation time (from the slice start), s.
    pub fn time_s(&self) -> f64 {
        self.runner
            .as_ref()
            .map_or(0.0, |r| r.step_index() as f64 * STEP_S)
    }

    /// Gets a Float64.
    pub fn get_f64(&mut self, vr: u32) -> Result<f64, FmuError> {
        let (slot, i) = self.var(vr, VarType::Float64)?;
        Ok(match slot {
            Slot::Time => self.time_s(),
            Slot::Param(Param::T0) => self.params.t0_s,
            Slot::Param(Param::Duration) => self.params.duration_s,
            Slot::Command(f, i) => elem_f64(&self.command, &f, i),
            Slot::State(f, i) => {
                self.outputs_ready(i)?;
                get_elem::<_, f64>(&self.state, &f, i)
            }
            Slot::FuelG => {
                self.outputs_ready(i)?;
                self.runner
                    .as_ref()
                    .map_or(0.0, |r| r.plant().totals().fuel_g)
            }
            _ => return err(format!("{}: not a Float64", self.vars[i].name)),
        })
    }

    /// Sets a Float64.
    pub fn set_f64(&mut self, vr: u32, x: f64) -> Result<(), FmuError> {
        let (slot, i) = self.var(vr, VarType::Float64)?;
        self.settable(i)?;
        match slot {
            Slot::Param(Param::T0) => self.params.t0_s = x,
            Slot::Param(Param::Duration) => self.params.duration_s = x,
            Slot::Command(f, i) => set_elem(&mut self.command, &f, i, x),
            _ => return err(format!("{}: cannot be set", self.vars[i].name)),
        }
        Ok(())
    }

    fn get_int<T: Copy>(&mut self, vr: u32, ty: VarType) -> Result<T, FmuError> {
        let (slot, i) = self.var(vr, ty)?;
        match slot {
            Slot::Command(f, i) => Ok(get_elem::<_, T>(&self.command, &f, i)),
            Slot::State(f, i) => {
                self.outputs_ready(i)?;
                Ok(get_elem::<_, T>(&self.state, &f, i))
            }
            _ => err(format!("{}: not an integer", self.vars[i].name)),
        }
    }

    fn set_int<T: Copy>(&mut self, vr: u32, ty: VarType, x: T) -> Result<(), FmuError> {
        let (slot, i) = self.var(vr, ty)?;
        self.settable(i)?;
        match slot {
            Slot::Command(f, i) => {
                set_elem(&mut self.command, &f, i, x);
                Ok(())
            }
            _ => err(format!("{}: cannot be set", self.vars[i].name)),
        }
    }

    /// Gets an Int32.
    pub fn get_i32(&mut self, vr: u32) -> Result<i32, FmuError> {
        self.get_int(vr, VarType::Int32)
    }
    /// Sets an Int32.
    pub fn set_i32(&mut self, vr: u32, x: i32) -> Result<(), FmuError> {
        self.set_int(vr, VarType::Int32, x)
    }
    /// Gets a UInt32.
    pub fn get_u32(&mut self, vr: u32) -> Result<u32, FmuError> {
        self.get_int(vr, VarType::UInt32)
    }
    /// Sets a UInt32.
    pub fn set_u32(&mut self, vr: u32, x: u32) -> Result<(), FmuError> {
        self.set_int(vr, VarType::UInt32, x)
    }
    /// Gets a UInt64.
    pub fn get_u64(&mut self, vr: u32) -> Result<u64, FmuError> {
        self.get_int(vr, VarType::UInt64)
    }
    /// Sets a UInt64.
    pub fn set_u64(&mut self, vr: u32, x: u64) -> Result<(), FmuError> {
        self.set_int(vr, VarType::UInt64, x)
    }

    /// Gets a String.
    pub fn get_string(&mut self, vr: u32) -> Result<String, FmuError> {
        let (slot, i) = self.var(vr, VarType::String)?;
        match slot {
            Slot::Param(Param::Cycle) => Ok(self.params.cycle.clone()),
            Slot::Param(Param::PlantConfig) => Ok(self.params.plant_config.clone()),
            Slot::TraceDigest => {
                self.outputs_ready(i)?;
                Ok(self
                    .runner
                    .as_ref()
                    .map(|r| r.trace_digest())
                    .unwrap_or_default())
            }
            _ => err(format!("{}: not a String", self.vars[i].name)),
        }
    }

    /// Sets a String.
    pub fn set_string(&mut self, vr: u32, x: &str) -> Result<(), FmuError> {
        let (slot, i) = self.var(vr, VarType::String)?;
        self.settable(i)?;
        match slot {
            Slot::Param(Param::Cycle) => self.params.cycle = x.to_string(),
            Slot::Param(Param::PlantConfig) => self.params.plant_config = x.to_string(),
            _ => return err(format!("{}: cannot be set", self.vars[i].name)),
        }
        Ok(())
    }

    /// The command the inputs hold now (header not yet stamped).
    pub fn command(&self) -> &ControlCommand {
        &self.command
    }

    /// The state the outputs hold now.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Integrates from `t_s` over `h_s`, a whole number of 1 ms steps, with the inputs held.
    /// No allocation.
    pub fn do_step(&mut self, t_s: f64, h_s: f64) -> Result<StepEnd, FmuError> {
        if self.mode != Mode::Step {
            return err(format!(
                "doStep in {:?} mode: allowed after initialization",
                self.mode
            ));
        }
        let Some(runner) = self.runner.as_mut() else {
            return err("doStep: the plant is not built");
        };
        let k = runner.step_index();
        let now = k as f64 * STEP_S;
        if !(t_s.is_finite() && (t_s - now).abs() <= 0.5 * STEP_S) {
            return err(format!(
                "doStep at currentCommunicationPoint = {t_s} s: the FMU is at {now} s (step {k})"
            ));
        }
        let n = (h_s / STEP_S).round();
        if !(h_s.is_finite() && n >= 1.0 && (n * STEP_S - h_s).abs() <= 1e-9 * n.max(1.0)) {
            return err(format!(
                "communicationStepSize = {h_s} s: allowed a whole multiple (>= 1) of the fixed \
                 internal step {STEP_S} s"
            ));
        }
        let n = n as u64;
        let left = runner.total_steps() - k;
        if n > left {
            return err(format!(
                "communicationStepSize = {h_s} s at {now} s: the cycle slice ends at {} s",
                runner.total_steps() as f64 * STEP_S
            ));
        }
        for _ in 0..n {
            let j = runner.step_index();
            let mut cmd = self.command;
            cmd.header = Header::new(j, self.run_tag);
            runner.apply(Some(&cmd));
            self.state = runner.state();
        }
        Ok(StepEnd {
            slice_ended: runner.done(),
        })
    }

    /// Saves the whole state (plant, digests, inputs, outputs).
    pub fn save(&self) -> Result<Saved, FmuError> {
        match &self.runner {
            Some(r) if self.mode == Mode::Step => Ok(Saved {
                runner: r.clone(),
                command: self.command,
                state: self.state,
            }),
            _ => err("getFMUState: allowed after initialization"),
        }
    }

    /// Restores a state saved by [`FmuPlant::save`] (in place, reusing memory).
    pub fn restore(&mut self, s: &Saved) -> Result<(), FmuError> {
        match &mut self.runner {
            Some(r) if self.mode == Mode::Step => {
                r.clone_from(&s.runner);
                self.command = s.command;
                self.state = s.state;
                Ok(())
            }
            _ => err("setFMUState: allowed after initialization"),
        }
    }
}
