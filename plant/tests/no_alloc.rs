//! Issue 3: no allocation inside `Plant::step` (nor in `sensors` and `trace_row`), counted by a
//! global allocator over a full scripted manoeuvre with shifts, engine start, slip and regen.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use plant::{Plant, PlantConfig};

struct Counting;

// Per thread, so that tests running in parallel do not count each other.
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    if COUNTING.with(Cell::get) {
        ALLOCS.with(|a| a.set(a.get() + 1));
    }
}

fn counting(on: bool) {
    COUNTING.with(|c| c.set(on));
}

fn allocs() -> u64 {
    ALLOCS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_sensors_and_trace_row_never_allocate() {
    let cfg = PlantConfig::builtin().unwrap();
    let mut plant = Plant::new(&cfg, common::manoeuvre_cycle()).unwrap();
    let mut script = common::Script::new(&cfg);
    // Commands are computed outside the counted region; the plant calls are inside it.
    let mut steps = 0u64;
    while plant.step_index() < plant.total_steps() {
        counting(true);
        let s = plant.sensors();
        let _row = plant.trace_row();
        counting(false);
        let c = script.command(&s);
        counting(true);
        plant.step(&c);
        counting(false);
        steps += 1;
    }
    assert_eq!(steps, 60_000);
    assert!(plant.totals().shifts > 0);
    assert_eq!(allocs(), 0, "allocations inside the step");
}

#[test]
fn the_counter_sees_an_allocation() {
    counting(true);
    let before = allocs();
    let v: Vec<u64> = std::hint::black_box(Vec::with_capacity(16));
    counting(false);
    drop(v);
    assert!(allocs() > before);
}
