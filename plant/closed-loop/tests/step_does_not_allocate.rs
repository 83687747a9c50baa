//! `ClosedLoop::step` is the 1 ms hot path of every run: it must not allocate. A counting global
//! allocator sees every allocation made while the in-process loop steps through the launch,
//! the first shifts and the EV to HEV change of FTP-72, under both strategies and both pacings'
//! bookkeeping (lockstep untimed, lockstep timed, as the shm server times every step), and with
//! the MOP's `required_flow` power model.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use closed_loop::{InProcessSpec, LoopOptions};
use shm_schema::Strategy;

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn the_loop_step_does_not_allocate_through_launch_shifts_and_mode_change() {
    for strategy in [Strategy::Existing, Strategy::Optimal] {
        for measure_latency in [false, true] {
            let mut spec = InProcessSpec::new("ftp72", strategy, "noalloc");
            spec.inputs.t0_s = Some(340.0);
            spec.inputs.duration_s = Some(30.0);
            spec.options = LoopOptions {
                measure_latency,
                ..spec.options
            };
            let mut lp = spec.build().expect("loop");
            // The first step connects (in process: at once) and starts the clock.
            assert!(lp.step().is_some());
            let before = ALLOCS.load(Ordering::Relaxed);
            let mut n = 0u64;
            let mut checksum = 0.0;
            while let Some(row) = lp.step() {
                checksum += row.line_pressure_bar;
                n += 1;
            }
            let after = ALLOCS.load(Ordering::Relaxed);
            assert_eq!(n, 29_999);
            assert!(checksum > 0.0);
            assert_eq!(
                after - before,
                0,
                "allocations inside ClosedLoop::step ({strategy}, timed {measure_latency})"
            );
            let out = lp.finish().expect("finish");
            assert!(out.summary.shifts > 0, "the slice shifts");
            assert!(out.summary.mode_changes > 0, "the slice changes mode");
        }
    }
    the_required_flow_pump_model_does_not_allocate_in_the_step();
}

/// A plant configuration folder whose MOP uses the paper's eq. 2 (`required_flow`).
fn required_flow_config() -> std::path::PathBuf {
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let root = std::env::temp_dir().join(format!("hil-noalloc-rf-{}", std::process::id()));
    for sub in ["config", "data"] {
        let to = root.join(sub);
        std::fs::create_dir_all(&to).unwrap();
        for e in std::fs::read_dir(src.join(sub)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
    let h = root.join("config/hydraulics.toml");
    let text = std::fs::read_to_string(&h).unwrap();
    let edited = text.replacen(
        "pump_power_model = \"displacement\"",
        "pump_power_model = \"required_flow\"",
        1,
    );
    assert_ne!(text, edited, "hydraulics.toml names its pump power model");
    std::fs::write(&h, edited).unwrap();
    root.join("config")
}

/// Run from the test above: the counter is global, so no other test may step beside it.
fn the_required_flow_pump_model_does_not_allocate_in_the_step() {
    let dir = required_flow_config();
    let mut spec = InProcessSpec::new("ftp72", Strategy::Optimal, "noalloc-rf");
    spec.inputs.plant_config = Some(dir.clone());
    spec.inputs.t0_s = Some(340.0);
    spec.inputs.duration_s = Some(30.0);
    let mut lp = spec.build().expect("loop");
    assert!(lp.step().is_some());
    let before = ALLOCS.load(Ordering::Relaxed);
    let mut n = 0u64;
    while lp.step().is_some() {
        n += 1;
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    assert_eq!(n, 29_999);
    assert_eq!(
        after - before,
        0,
        "allocations inside ClosedLoop::step (required_flow)"
    );
    let out = lp.finish().expect("finish");
    assert!(out.summary.energy_j["mop_j"] > 0.0);
    let _ = std::fs::remove_dir_all(dir.parent().unwrap());
}
