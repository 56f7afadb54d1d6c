//! The in-process simulation of a whole run: L2, hypercatadioptric, 60 points, 0.5 px, 100 s at
//! Ts = 0.3 s (369 frames through camera, tensor, control and plant), plots excluded.
//!
//! `cargo bench --bench pipeline` (target: at most 20 ms a run on the 2-core machine).

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use trifocal_pipeline::runner::run_in_process;
use trifocal_pipeline::scenario::Scenario;

fn scenario(name: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("launch/scenarios")
        .join(format!("{name}.toml"));
    Scenario::load(&path).expect("the bundled scenarios are valid")
}

fn whole_run(c: &mut Criterion) {
    let mut g = c.benchmark_group("in_process_run_100s");
    g.sample_size(30);
    for name in ["l2-hypercatadioptric", "l3-perspective"] {
        let s = scenario(name);
        g.bench_function(name, |b| b.iter(|| run_in_process(black_box(&s)).unwrap()));
    }
    g.finish();
}

criterion_group!(benches, whole_run);
criterion_main!(benches);
