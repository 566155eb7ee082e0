//! IK of one pose (8 pulley cables), batch IK of 10,000 poses, warm-started FK, on IPAnema 3.
//! `cargo bench -p cableref-core --bench kinematics`

use std::hint::black_box;

use cableref_core::{FkOptions, Robot};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn ipanema() -> Robot {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/robots/ipanema3.toml"
    ))
    .unwrap();
    Robot::from_toml_str(&text).unwrap()
}

fn bench(c: &mut Criterion) {
    let robot = ipanema();
    let pose = [0.21, -0.34, 1.1, 0.02, -0.03, 0.05];
    let mut out = vec![0.0; robot.n_cables()];
    c.bench_function("ik_one_pose_8_pulleys", |b| {
        b.iter(|| robot.ik_into(black_box(&pose), &mut out).unwrap())
    });

    let n = 10_000;
    let poses: Vec<[f64; 6]> = (0..n)
        .map(|k| {
            let t = k as f64 / n as f64;
            [2.0 * t - 1.0, 1.0 - t, 0.5 + t, 0.1 * t, -0.05 * t, 0.2 * t]
        })
        .collect();
    let mut batch = vec![0.0; n * robot.n_cables()];
    let mut g = c.benchmark_group("ik_batch");
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("10000_poses", |b| {
        b.iter(|| robot.ik_batch(black_box(&poses), &mut batch).unwrap())
    });
    g.finish();

    // Warm start: the last pose of a 1 ms cycle is about 0.1 mm and 0.01 deg away.
    let lengths = robot.ik(&pose).unwrap();
    let guess = [0.2101, -0.3399, 1.1001, 0.0201, -0.0301, 0.0501];
    let opt = FkOptions::default();
    c.bench_function("fk_warm", |b| {
        b.iter(|| robot.fk(black_box(&lengths), Some(&guess), &opt).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
