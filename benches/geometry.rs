//! Criterion micro-benchmarks of the geometry core: linear estimation (12/20/27 unknowns at
//! N = 20, 60, 100, 256), point transfer and robust estimation.
//!
//! `cargo bench --bench geometry` (add `-- --quick` for a fast pass).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::estimate::{BearingTriplet, TensorEstimator, UnknownSet};
use trifocal_geometry::robust::{RobustConfig, RobustEstimator};
use trifocal_geometry::synthetic::{Layout, SeededRng, ThreeViews};
use trifocal_geometry::tensor::{PlanarPose, TrifocalTensor};

/// `n` triplets of the paper's ring scene through the hypercatadioptric camera at 0.5 px, the
/// target view at height `tz` (exact when virtual, as the pipeline's virtual target is).
fn triplets(n: usize, tz: f64, seed: u64) -> Vec<BearingTriplet> {
    let camera = Camera::new(&Calibration::paper_hypercatadioptric()).expect("preset");
    let views = ThreeViews {
        tz,
        exact_target: tz != 0.0,
        ..ThreeViews::new(
            camera,
            PlanarPose::new(4.0, -9.0, 0.7),
            PlanarPose::new(3.0, -6.0, 0.4),
            0.5,
        )
    };
    views.scene(&mut SeededRng::new(seed), n, Layout::PAPER_RING)
}

fn estimation(c: &mut Criterion) {
    let mut g = c.benchmark_group("estimate");
    let mut est = TensorEstimator::new();
    for (name, set, tz) in [
        ("planar12", UnknownSet::Planar12, 0.0),
        ("virtual20", UnknownSet::Virtual20, -10.0),
        ("all27", UnknownSet::All27, -10.0),
    ] {
        for n in [20, 60, 100, 256] {
            let data = triplets(n, tz, 7);
            g.bench_with_input(BenchmarkId::new(name, n), &data, |b, data| {
                b.iter(|| est.estimate(black_box(data), set).unwrap())
            });
        }
    }
    g.finish();
}

fn transfer(c: &mut Criterion) {
    // Virtual-target transfer: (initial, target) bearings into the virtual view with the tensor
    // of (C3bar, C1, C3), 100 points.
    let data = triplets(100, 0.0, 9);
    let c1 = PlanarPose::new(4.0, -9.0, 0.7);
    let tensor = TrifocalTensor::from_planar_poses(c1, PlanarPose::default(), -9.5);
    c.bench_function("transfer_to_target/100", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for t in black_box(&data) {
                acc += tensor.transfer_to_target(t.c1, t.target).bearing.x;
            }
            acc
        })
    });
}

fn robust(c: &mut Criterion) {
    // 60 triplets, 30% wrong matches (C2 bearings swapped between points).
    let mut g = c.benchmark_group("ransac_30pct");
    for (name, set, tz) in [
        ("planar12", UnknownSet::Planar12, 0.0),
        ("virtual20", UnknownSet::Virtual20, -10.0),
    ] {
        let mut data = triplets(60, tz, 13);
        for k in 0..9 {
            let (a, b) = (2 * k, 2 * k + 31);
            let tmp = data[a].c2;
            data[a].c2 = data[b].c2;
            data[b].c2 = tmp;
        }
        let mut est = RobustEstimator::new(RobustConfig::default());
        g.bench_function(name, |b| {
            b.iter(|| est.estimate(black_box(&data), set).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, estimation, transfer, robust);
criterion_main!(benches);
