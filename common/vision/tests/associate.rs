//! Wide-baseline association on rendered images, against the renderer's ground truth: the teach
//! image (at the target) and the initial image of the paper's starts L1-L3, hypercatadioptric
//! camera, the default room. A verified match is correct when the world point the teach
//! keypoint shows reprojects into the start view within 2 px of the matched keypoint.

use glam::DVec2;
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::associate::{VerifySettings, associate};
use trifocal_vision::detect::{Detector, Resolution};
use trifocal_vision::image::Image;
use trifocal_vision::render::{Renderer, SensorSettings, World, WorldSettings};

/// The paper's starts L1, L2, L3 (x, y, phi in degrees).
const STARTS: [(&str, [f64; 3]); 3] = [
    ("L1", [-5.0, -13.0, 0.0]),
    ("L2", [4.0, -9.0, 40.0]),
    ("L3", [0.0, -11.0, 0.0]),
];

struct Outcome {
    verified: usize,
    correct: usize,
    candidates: usize,
}

fn associate_starts(resolution: Resolution) -> Vec<(&'static str, Outcome)> {
    let world = World::new(&WorldSettings::default(), 1).unwrap();
    let camera = Camera::new(&Calibration::paper_hypercatadioptric()).unwrap();
    let mut renderer = Renderer::new(camera, SensorSettings::default(), 1).unwrap();
    let mut detector = Detector::new(resolution);
    let mut image = Image::new(800, 600).unwrap();
    let target = PlanarPose::default();
    renderer
        .render(&world, target, 0, &mut image.view_mut())
        .unwrap();
    let teach = detector.detect(&image.view()).unwrap();
    let settings = VerifySettings::for_focal(camera.f_px(), 1.5, 1);
    STARTS
        .iter()
        .enumerate()
        .map(|(k, &(name, [x, y, phi]))| {
            let start = PlanarPose::new(x, y, phi.to_radians());
            renderer
                .render(&world, start, 1 + k as u64, &mut image.view_mut())
                .unwrap();
            let initial = detector.detect(&image.view()).unwrap();
            let a = associate(&camera, &teach, &initial, 0.8, &settings).unwrap();
            // A keypoint on the walls' top edge may sit a fraction of a pixel into the sky (its
            // blob is cut by the silhouette): its truth is the nearest wall point within 2 px.
            let truth = |px: DVec2| -> Option<DVec2> {
                let mut best: Option<(f64, DVec2)> = None;
                for dj in -4..=4 {
                    for di in -4..=4 {
                        let d = DVec2::new(f64::from(di), f64::from(dj)) * 0.5;
                        if d.length() > 2.0 || best.is_some_and(|(b, _)| b <= d.length()) {
                            continue;
                        }
                        if let Some(t) = renderer.reproject(&world, target, px + d, start) {
                            best = Some((d.length(), t));
                        }
                    }
                }
                best.map(|(_, t)| t)
            };
            let correct = a
                .pairs
                .iter()
                .filter(|&&(i, j)| {
                    truth(teach.keypoints[i].pixel)
                        .is_some_and(|t| (t - initial.keypoints[j].pixel).length() < 2.0)
                })
                .count();
            eprintln!(
                "{name} ({resolution:?}): {} + {} keypoints, {} candidate matches, {} verified, \
                 {correct} correct ({:.1} %)",
                teach.len(),
                initial.len(),
                a.candidates,
                a.pairs.len(),
                100.0 * correct as f64 / a.pairs.len().max(1) as f64
            );
            (
                name,
                Outcome {
                    verified: a.pairs.len(),
                    correct,
                    candidates: a.candidates,
                },
            )
        })
        .collect()
}

/// SIFT from the doubled first octave (SIFT's default, and the product's): hundreds of correct
/// matches, few wrong ones after the planar check. Measured 2026-12-17: 268 / 396 / 363 correct
/// of 282 / 411 / 379 verified (95.0-96.4 %) for L1 / L2 / L3, from 320-436 candidates. Nearly
/// every wrong one is a keypoint on the walls' top edge against the sky (its centre pixel
/// shows the sky), where a blob slides along the silhouette between views; the tensor's robust
/// estimation takes the rest.
#[test]
fn the_initial_image_is_associated_with_the_teach_image() {
    for (name, o) in associate_starts(Resolution::Double) {
        let precision = o.correct as f64 / o.verified as f64;
        assert!(o.correct >= 200, "{name}: {} correct", o.correct);
        assert!(precision >= 0.93, "{name}: precision {precision}");
        assert!(
            o.verified < o.candidates,
            "{name}: the check rejects something"
        );
    }
}

/// The native first octave: ~4x faster, a third of the keypoints. Measured 2026-12-17: 61 / 71
/// / 73 correct of 73 / 84 / 83 verified (84-88 %).
/// `cargo test -p trifocal-vision --release --test associate -- --ignored --nocapture`.
#[test]
#[ignore = "figures for comparison (~5 s of SIFT); run with --ignored --nocapture"]
fn association_at_native_resolution() {
    for (name, o) in associate_starts(Resolution::Native) {
        let precision = o.correct as f64 / o.verified as f64;
        assert!(o.correct >= 40, "{name}: {} correct", o.correct);
        assert!(precision >= 0.8, "{name}: precision {precision}");
    }
}
