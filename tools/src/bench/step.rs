//! step-cost: one closed-loop step in process, with no IPC.
//!
//! Per step k: c_k = t(after apply) - t(before reading the sensors), covering what the plant
//! server does per step besides moving the two samples: the runner's sensor read-out
//! (`PlantRunner::state`), the controller's update (HPCU, TCU, EMS) and the runner's `apply`
//! (command validation, plant integration from t_k to t_k+1, trace digest). The plant side
//! (state + apply) and the controller's share are recorded as histograms of their own. Clock
//! reads cost tens of ns on a VM's vDSO; they are included in c_k.

use std::time::Duration;

use anyhow::{Context, Result};
use controller::{Calibration, Controller};
use hdrhistogram::Histogram;
use plant::runner::{RunnerInputs, RunnerSetup};
use shm_schema::Strategy;
use shm_transport::clock::now_ns;

use super::hist;

/// Steps without a good command before fail-safe, as the plant server's 100 ms default.
const WATCHDOG_STEPS: u64 = 100;

/// Histograms of the in-process step.
pub struct StepCost {
    /// Whole step (sensors + controller + apply), ns.
    pub step: Histogram<u64>,
    /// Plant side only (sensors + apply), ns.
    pub plant: Histogram<u64>,
    /// Controller update only, ns.
    pub controller: Histogram<u64>,
    /// Steps measured.
    pub steps: u64,
    /// Wall time of the loop.
    pub elapsed: Duration,
}

/// Runs the cycle `cycle` (name or path) from 0 for `duration_s` (None: all of it) under
/// `strategy`, with the built-in plant configuration and calibration.
pub fn step_cost(cycle: &str, duration_s: Option<f64>, strategy: Strategy) -> Result<StepCost> {
    let inputs = RunnerInputs {
        cycle: cycle.to_string(),
        duration_s,
        ..RunnerInputs::default()
    };
    // Every step gets its command, so the watchdog (the server's default 100 steps) never trips.
    let RunnerSetup { mut runner, .. } =
        RunnerSetup::build(&inputs, 0, WATCHDOG_STEPS).context("building the plant runner")?;
    let cal = Calibration::builtin().context("loading the built-in calibration")?;
    let mut ctrl = Controller::new(cal, strategy);
    let mut step = hist::new_ns();
    let mut plant_h = hist::new_ns();
    let mut ctrl_h = hist::new_ns();
    let total = runner.total_steps();
    let t_start = now_ns();
    while !runner.done() {
        let t0 = now_ns();
        let state = runner.state();
        let t1 = now_ns();
        let cmd = ctrl.update(&state);
        let t2 = now_ns();
        let row = runner.apply(Some(&cmd));
        let t3 = now_ns();
        std::hint::black_box(row);
        hist::record(&mut step, t3 - t0);
        hist::record(&mut ctrl_h, t2 - t1);
        hist::record(&mut plant_h, (t1 - t0) + (t3 - t2));
    }
    Ok(StepCost {
        step,
        plant: plant_h,
        controller: ctrl_h,
        steps: total,
        elapsed: Duration::from_nanos(now_ns() - t_start),
    })
}
