//! Feature tracking over rendered sequences, against the renderer's ground truth: the robot
//! drives a smooth path from a start of the paper to the target, the tracks start at the
//! initial image's SIFT keypoints, and every frame each live track is compared with where the
//! world point its seed shows reprojects from the current pose.

use glam::DVec2;
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::detect::{Detector, Resolution};
use trifocal_vision::image::Image;
use trifocal_vision::render::{Renderer, SensorSettings, World, WorldSettings};
use trifocal_vision::track::{FeatureTracker, TrackSettings};

/// A smooth drive from `start` to the target (the origin, heading 0): a cubic Bezier curve whose
/// ends are tangent to the start's and the target's headings, at constant speed along the
/// parameter, heading along the tangent. `frames` poses, the first the start.
fn path(start: PlanarPose, frames: usize) -> Vec<PlanarPose> {
    let p0 = DVec2::new(start.x, start.y);
    let p3 = DVec2::ZERO;
    let reach = p0.length() / 3.0;
    // Headings are measured from the y axis (the robot's forward at phi = 0), counter-clockwise.
    let forward = |phi: f64| DVec2::new(-phi.sin(), phi.cos());
    let p1 = p0 + forward(start.phi) * reach;
    let p2 = p3 - forward(0.0) * reach;
    (0..frames)
        .map(|k| {
            let t = k as f64 / (frames - 1) as f64;
            let s = 1.0 - t;
            let p = p0 * s.powi(3) + p1 * 3.0 * s * s * t + p2 * 3.0 * s * t * t + p3 * t.powi(3);
            let d = (p1 - p0) * 3.0 * s * s + (p2 - p1) * 6.0 * s * t + (p3 - p2) * 3.0 * t * t;
            PlanarPose::new(p.x, p.y, (-d.x).atan2(d.y))
        })
        .collect()
}

struct Stats {
    started: usize,
    /// Per frame: live tracks, median and p95 error of the correct ones (px), wrong ones.
    frames: Vec<(usize, f64, f64, usize)>,
    reanchors: u32,
}

/// A track is wrong when it is more than this far from its ground truth.
const WRONG_PX: f64 = 3.0;

fn sequence(camera: Camera, start: PlanarPose, frames: usize, seed: u64) -> Stats {
    let world = World::new(&WorldSettings::default(), seed).unwrap();
    let mut renderer = Renderer::new(camera, SensorSettings::default(), seed).unwrap();
    let mut image = Image::new(camera.width(), camera.height()).unwrap();
    let poses = path(start, frames);
    renderer
        .render(&world, poses[0], 0, &mut image.view_mut())
        .unwrap();
    let keypoints = Detector::new(Resolution::Native)
        .detect(&image.view())
        .unwrap()
        .keypoints;
    let seeds: Vec<(u32, DVec2)> = keypoints
        .iter()
        .enumerate()
        .filter(|(_, k)| renderer.surface_point(&world, poses[0], k.pixel).is_some())
        .map(|(i, k)| (i as u32, k.pixel))
        .collect();
    let mut tracker = FeatureTracker::new(TrackSettings::default()).unwrap();
    let started = tracker.start(&image.view(), seeds.iter().copied()).unwrap();
    let seed_pixel = |id: u32| keypoints[id as usize].pixel;
    let mut stats = Stats {
        started,
        frames: Vec::new(),
        reanchors: 0,
    };
    for (k, &pose) in poses.iter().enumerate().skip(1) {
        renderer
            .render(&world, pose, k as u64, &mut image.view_mut())
            .unwrap();
        tracker.track(&image.view()).unwrap();
        let mut errors = Vec::new();
        let mut wrong = 0;
        for t in tracker.live() {
            match renderer.reproject(&world, poses[0], seed_pixel(t.id), pose) {
                Some(truth) if (truth - t.pixel).length() <= WRONG_PX => {
                    errors.push((truth - t.pixel).length())
                }
                _ => wrong += 1,
            }
        }
        errors.sort_by(f64::total_cmp);
        let q = |p: f64| {
            errors
                .get(((errors.len() as f64 - 1.0) * p) as usize)
                .copied()
        };
        stats.frames.push((
            errors.len() + wrong,
            q(0.5).unwrap_or(f64::NAN),
            q(0.95).unwrap_or(f64::NAN),
            wrong,
        ));
    }
    stats.reanchors = tracker.tracks().iter().map(|t| t.reanchors).sum();
    stats
}

fn report(name: &str, s: &Stats) {
    let f = &s.frames;
    let at = |i: usize| f[i.min(f.len() - 1)];
    eprintln!(
        "{name}: {} tracks started, {} re-anchorings; frame: live, median/p95 px, wrong",
        s.started, s.reanchors
    );
    for i in [0, 9, 24, 49, 99, 199]
        .into_iter()
        .filter(|&i| i + 1 < f.len())
        .chain([f.len() - 1])
    {
        let (live, med, p95, wrong) = at(i);
        eprintln!("  {:4}: {live:4} {med:.3}/{p95:.3} {wrong}", i + 1);
    }
}

/// What a sequence must show: `min_live` tracks left at the end, sub-pixel accuracy, almost no wrong
/// ids, and no drift (the error at the end no larger than early on).
fn check(name: &str, s: &Stats, min_live: usize, drift_floor_px: f64) {
    report(name, s);
    let f = &s.frames;
    let (live, median, p95, wrong) = *f.last().unwrap();
    assert!(live >= min_live, "{name}: only {live} tracks at the end");
    assert!(
        median <= 0.15,
        "{name}: median error {median} px at the end"
    );
    assert!(p95 <= 0.6, "{name}: p95 error {p95} px at the end");
    let wrong_rate = wrong as f64 / live as f64;
    assert!(
        wrong_rate <= 0.02,
        "{name}: {wrong} of {live} tracks wrong at the end"
    );
    // Early on, the floor near the robot still has tracks (they end within ~25 frames); the
    // walls' tracks set the error from then on.
    let early = f[24].1;
    assert!(
        median <= (2.0 * early).max(drift_floor_px),
        "{name}: drift, median {median} px at the end vs {early} px at frame 25"
    );
}

fn camera(name: &str) -> Camera {
    Camera::new(&match name {
        "hyper" => Calibration::paper_hypercatadioptric(),
        "para" => Calibration::paper_paracatadioptric(),
        _ => Calibration::paper_perspective(),
    })
    .unwrap()
}

/// The paper's starts as the scenario files give them (x, y, phi in degrees).
const STARTS: [(&str, [f64; 3]); 3] = [
    ("L1", [0.0, -11.0, 0.0]),
    ("L2", [4.0, -9.0, 40.0]),
    ("L3", [-5.0, -13.0, 0.0]),
];

fn drive(camera_name: &str, start: usize, seed: u64) {
    let (name, [x, y, phi]) = STARTS[start];
    let s = sequence(
        camera(camera_name),
        PlanarPose::new(x, y, phi.to_radians()),
        150,
        seed,
    );
    // A perspective camera sees a quarter of the room, and less of it as it nears the wall;
    // the wall grows in its view (3x), so its tracks re-anchor and keep those alignments'
    // error: 0.04 px median at frame 25, 0.10 px at the end (L1, measured).
    let (min_live, drift_floor_px) = if camera_name == "perspective" {
        (50, 0.15)
    } else {
        (100, 0.1)
    };
    check(
        &format!("{name} {camera_name} seed {seed}"),
        &s,
        min_live,
        drift_floor_px,
    );
}

#[test]
fn hypercatadioptric_l1_drive_is_tracked_without_drift() {
    drive("hyper", 0, 1);
}

#[test]
fn paracatadioptric_l2_drive_is_tracked_without_drift() {
    drive("para", 1, 2);
}

/// The whole matrix: 3 cameras x L1-L3 x 2 seeds (~5 min).
#[test]
#[ignore = "about 5 minutes; run with cargo test --release -p trifocal-vision --test track -- --ignored"]
fn every_camera_and_start_is_tracked_without_drift() {
    for camera_name in ["hyper", "para", "perspective"] {
        for start in 0..3 {
            for seed in [3, 4] {
                drive(camera_name, start, seed);
            }
        }
    }
}
