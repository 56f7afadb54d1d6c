//! The geometry core end to end on one synthetic start: T(0) from the initial, current and target
//! views, the recovered angles and scale, and the virtual target built by both transfer sources.
//!
//! `cargo run --release --example virtual_target -- [X_M Y_M PHI_DEG] [NOISE_PX] [SEED]`
//! (default: the paper's L2 start (4, -9, 40 deg), 0.5 px, seed 1; hypercatadioptric camera,
//! 60 points on a ring 4-22 m around the target, initial move d0 = 1 m).

use std::process::ExitCode;

use glam::DVec3;
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::estimate::{TensorEstimator, UnknownSet};
use trifocal_geometry::synthetic::{
    Layout, PAPER_HEIGHTS, SeededRng, ThreeViews, bearing, random_points,
};
use trifocal_geometry::tensor::{PlanarPose, Transfer, line_angle};
use trifocal_geometry::virtual_target::{TransferSource, VirtualTarget, VirtualTargetConfig};

fn main() -> ExitCode {
    let args: Vec<f64> = match std::env::args().skip(1).map(|a| a.parse()).collect() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: arguments are numbers: X_M Y_M PHI_DEG [NOISE_PX] [SEED] ({e})");
            return ExitCode::from(2);
        }
    };
    let (x, y, phi_deg) = match args.as_slice() {
        [x, y, p, ..] => (*x, *y, *p),
        [] => (4.0, -9.0, 40.0),
        _ => {
            eprintln!("error: give the start as three numbers: X_M Y_M PHI_DEG");
            return ExitCode::from(2);
        }
    };
    let noise_px = args.get(3).copied().unwrap_or(0.5);
    let seed = args.get(4).copied().unwrap_or(1.0) as u64;
    let d0 = 1.0;

    let camera = Camera::new(&Calibration::paper_hypercatadioptric()).expect("preset is valid");
    let c1 = PlanarPose::new(x, y, phi_deg.to_radians());
    let c2 = c1.ahead(d0);
    let target = PlanarPose::default();

    let mut rng = SeededRng::new(seed);
    let points = random_points(&mut rng, 60, Layout::PAPER_RING, PAPER_HEIGHTS);
    let views = ThreeViews::new(camera, c1, c2, noise_px);
    let (triplets, seen) = views.observe_all(&mut rng, &points);
    println!(
        "start C1 = ({x}, {y}, {phi_deg} deg), C2(0) = C1 + {d0} m ahead; {} of 60 points in all three views, {noise_px} px noise",
        triplets.len()
    );

    let t0 = match TensorEstimator::new().estimate(&triplets, UnknownSet::Planar12) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("error: T(0): {e}");
            return ExitCode::FAILURE;
        }
    };
    println!(
        "T(0): 12 unknowns, RMS incidence residual {:.2e}, singular ratio {:.3}",
        t0.rms_residual, t0.singular_ratio
    );

    let (tx1, ty1) = c1.translation();
    let true_alpha = 1.0 / if tx1.abs() > ty1.abs() { -tx1 } else { -ty1 };
    for source in [
        TransferSource::InitialTarget,
        TransferSource::InitialCurrent,
    ] {
        let cfg = VirtualTargetConfig {
            tz_norm: 1.0,
            source,
        };
        let vt = match VirtualTarget::from_tensor(&t0.tensor, d0, &cfg) {
            Ok(v) => v,
            Err(e) => {
                eprintln!("error: virtual target: {e}");
                return ExitCode::FAILURE;
            }
        };
        let mut transfers = vec![
            Transfer {
                bearing: DVec3::ZERO,
                ambiguity: 0.0
            };
            triplets.len()
        ];
        if let Err(e) = vt.transfer_all(&triplets, &mut transfers) {
            eprintln!("error: transfer: {e}");
            return ExitCode::FAILURE;
        }
        // Truth: the bearings of a camera right above C3 at tz_norm times the true normaliser
        // (the normalised tensors fix the height in units of T_N; the odometric alpha is only
        // an estimate of 1 / T_N and does not enter the transfer).
        let height = cfg.tz_norm / true_alpha;
        let mut errors: Vec<f64> = transfers
            .iter()
            .zip(&seen)
            .map(|(t, &p)| {
                let want = bearing(target, height, p).expect("points are off the axis");
                line_angle(t.bearing, want)
            })
            .collect();
        errors.sort_by(f64::total_cmp);
        println!(
            "{source:?}: normaliser {}, phi1 {:.3} deg (true {phi_deg}), phi2(0) {:.3} deg, alpha {:.5} (true {true_alpha:.5}), virtual height {:.2} m; virtual bearing error median {:.3} deg, max {:.3} deg",
            vt.normaliser,
            vt.phi1.to_degrees(),
            vt.phi2_0.to_degrees(),
            vt.alpha,
            vt.virtual_height_m,
            errors[errors.len() / 2].to_degrees(),
            errors[errors.len() - 1].to_degrees(),
        );
    }
    ExitCode::SUCCESS
}
