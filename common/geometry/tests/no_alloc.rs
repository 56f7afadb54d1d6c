//! The per-frame calls allocate nothing once their workspaces exist: a counting global
//! allocator watches estimation (fast path and robust), transfers and the control outputs.

use trifocal_geometry::estimate::{TensorEstimator, UnknownSet};
use trifocal_geometry::robust::{RobustConfig, RobustEstimator, transfer_residual};
use trifocal_geometry::synthetic::{Layout, SeededRng, ThreeViews};
use trifocal_geometry::tensor::{PlanarPose, TrifocalTensor};
use trifocal_geometry::virtual_target::outputs;

mod support;

#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

use alloc_count::allocations_during;

#[test]
fn steady_state_calls_do_not_allocate() {
    let c1 = PlanarPose::new(4.0, -9.0, 0.7);
    let c2 = PlanarPose::new(3.0, -7.0, 0.5);
    let views = ThreeViews {
        tz: -9.5,
        exact_target: true,
        ..support::views(c1, c2)
    };
    let mut triplets = views.scene(&mut SeededRng::new(4), 100, Layout::PAPER_RING);
    for k in 0..20 {
        triplets[k].c2 = triplets[k + 50].c2; // wrong matches for the robust path
    }
    let mut linear = TensorEstimator::new();
    let mut robust = RobustEstimator::new(RobustConfig::default());
    let truth = TrifocalTensor::from_planar_poses(c1, c2, -9.5);
    // Warm-up: whatever lazy initialisation the standard library does (CPU feature detection).
    linear.estimate(&triplets, UnknownSet::Virtual20).unwrap();

    let n = allocations_during(|| {
        for set in [
            UnknownSet::Planar12,
            UnknownSet::Virtual20,
            UnknownSet::All27,
        ] {
            std::hint::black_box(linear.estimate(&triplets, set).unwrap());
        }
        std::hint::black_box(robust.estimate(&triplets, UnknownSet::Virtual20).unwrap());
        for t in &triplets {
            std::hint::black_box(truth.transfer_to_target(t.c1, t.target));
            std::hint::black_box(transfer_residual(&truth, t));
        }
        std::hint::black_box(outputs(&truth, 1.0));
    });
    assert_eq!(n, 0, "{n} heap allocations in the steady state");
}
