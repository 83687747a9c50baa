//! `plant_step`: wall time of one 1 ms `Plant::step` over the scripted 60 s manoeuvre (EV launch,
//! shifts, engine start and HEV, regen, idle), replayed from recorded commands so that only the
//! plant is timed. Goal: under 1 us per step.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use plant::{Plant, PlantConfig};
use shm_schema::ControlCommand;

#[path = "../tests/common/mod.rs"]
mod common;

fn recorded() -> (Plant, Vec<ControlCommand>) {
    let cfg = PlantConfig::builtin().expect("built-in configuration");
    let fresh = Plant::new(&cfg, common::manoeuvre_cycle()).expect("plant");
    let mut plant = fresh.clone();
    let mut script = common::Script::new(&cfg);
    let mut cmds = Vec::with_capacity(plant.total_steps() as usize);
    common::run(&mut plant, &mut script, |_, _, c| cmds.push(*c));
    (fresh, cmds)
}

fn bench(c: &mut Criterion) {
    let (fresh, cmds) = recorded();
    let mut g = c.benchmark_group("plant");
    g.throughput(Throughput::Elements(1));
    g.bench_function("plant_step", |b| {
        b.iter_custom(|iters| {
            let mut plant = fresh.clone();
            let mut k = 0usize;
            let mut total = Duration::ZERO;
            let mut left = iters;
            while left > 0 {
                let n = left.min((cmds.len() - k) as u64) as usize;
                let start = Instant::now();
                for cmd in &cmds[k..k + n] {
                    plant.step(black_box(cmd));
                }
                total += start.elapsed();
                black_box(plant.sensors());
                left -= n as u64;
                k += n;
                if k == cmds.len() {
                    plant = fresh.clone();
                    k = 0;
                }
            }
            total
        })
    });
    g.bench_function("plant_step_with_sensors_and_trace_row", |b| {
        b.iter_custom(|iters| {
            let mut plant = fresh.clone();
            let mut k = 0usize;
            let start = Instant::now();
            for _ in 0..iters {
                black_box(plant.sensors());
                black_box(plant.trace_row());
                plant.step(black_box(&cmds[k]));
                k += 1;
                if k == cmds.len() {
                    plant = fresh.clone();
                    k = 0;
                }
            }
            start.elapsed()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
