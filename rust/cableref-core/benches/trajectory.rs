//! Per-sample cost of the septic sampler and the batch of a 2 s move at 1 ms (IPAnema 3).
//! `cargo bench -p cableref-core --bench trajectory`

use std::hint::black_box;
use std::sync::Arc;

use cableref_core::trajectory::{Space, Timing, Trajectory};
use cableref_core::Robot;
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/robots/ipanema3.toml"
    ))
    .unwrap();
    let robot = Arc::new(Robot::from_toml_str(&text).unwrap());
    let start = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let end = [0.2, -0.1, 1.1, 0.02, -0.03, 0.1];
    let traj = Arc::new(
        Trajectory::new(
            robot,
            &start,
            &end,
            Timing::Duration(2.0),
            Space::Operational,
        )
        .unwrap(),
    );
    let mut out = vec![0.0; 8];
    c.bench_function("sampler_next_into_per_sample", |b| {
        let mut s = traj.sampler(1e-3).unwrap();
        b.iter(|| {
            if s.next_into(&mut out).unwrap().is_none() {
                s.rewind();
            }
        })
    });
    c.bench_function("sample_batch_2s_at_1ms", |b| {
        b.iter(|| black_box(traj.sample(1e-3).unwrap()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
