//! step-cost: one closed-loop step in process, with no IPC.
//!
//! Per step k: c_k = t(after `ClosedLoop::step`) - t(before it), covering what the plant server
//! does per step besides moving the two samples: the runner's sensor read-out, the controller's
//! update (HPCU, TCU, EMS), the command's validation, the plant's integration from t_k to
//! t_{k+1} and the trace digest. It is the same loop `hil run` uses, with the in-process link
//! and per-step timing on: the controller's share is the loop's turnaround histogram (state
//! handed over to command back), the plant's the loop's plant-step histogram (validation and
//! integration). Clock reads cost tens of ns on a VM's vDSO; they are included in c_k.

use std::time::Duration;

use anyhow::Result;
use closed_loop::{InProcessSpec, LoopOptions};
use hdrhistogram::Histogram;
use shm_schema::Strategy;
use shm_transport::clock::now_ns;

use super::hist;

/// Histograms of the in-process step.
pub struct StepCost {
    /// Whole step (sensors + controller + apply + record), ns.
    pub step: Histogram<u64>,
    /// Plant side: command validation and integration, ns.
    pub plant: Histogram<u64>,
    /// Controller update, ns.
    pub controller: Histogram<u64>,
    /// Steps measured.
    pub steps: u64,
    /// Wall time of the loop.
    pub elapsed: Duration,
}

/// Runs the cycle `cycle` (name or path) from 0 for `duration_s` (None: all of it) under
/// `strategy`, with the built-in plant configuration and calibration.
pub fn step_cost(cycle: &str, duration_s: Option<f64>, strategy: Strategy) -> Result<StepCost> {
    let mut spec = InProcessSpec::new(cycle, strategy, "bench-step");
    spec.inputs.duration_s = duration_s;
    spec.options = LoopOptions {
        measure_latency: true,
        ..spec.options
    };
    let mut lp = spec.build().map_err(crate::run::loop_error)?;
    let mut step = hist::new_ns();
    let total = lp.total_steps();
    let t_start = now_ns();
    loop {
        let t0 = now_ns();
        let row = lp.step();
        let t1 = now_ns();
        if row.is_none() {
            break;
        }
        std::hint::black_box(row);
        hist::record(&mut step, t1 - t0);
    }
    let elapsed = Duration::from_nanos(now_ns() - t_start);
    let [turnaround, _, plant_step, _] = lp.latency();
    let (controller, plant) = (turnaround.hist.clone(), plant_step.hist.clone());
    let out = lp.finish().map_err(crate::run::loop_error)?;
    if !out.summary.exit_reason.is_completed() {
        anyhow::bail!(
            "step-cost run ended early: {}: {}",
            out.summary.exit_reason,
            out.summary.exit_detail
        );
    }
    Ok(StepCost {
        step,
        plant,
        controller,
        steps: total,
        elapsed,
    })
}
