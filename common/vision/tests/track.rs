//! Feature tracking over rendered sequences, against the renderer's ground truth: the robot
//! drives a smooth path from a start of the paper to the target, the tracks start at the
//! initial image's SIFT keypoints, and every frame each live track is compared with where the
//! world point its seed shows reprojects from the current pose.

use glam::DVec2;
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::detect::{Detector, Resolution};
use trifocal_vision::image::Image;
use trifocal_vision::render::{Block, Renderer, SensorSettings, World, WorldSettings};
use trifocal_vision::track::{FeatureTracker, TrackSettings};
use trifocal_vision::tracker::{ImageTracker, RecoverSettings, Recovered, TrackerSettings};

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

/// Live tracks, the median and p95 error of the correct ones (px, NaN when none) and the
/// wrong ones, from each live track's distance to its ground truth (`None`: its point is not
/// seen from there).
fn judge(distances: impl Iterator<Item = Option<f64>>) -> (usize, f64, f64, usize) {
    let mut errors = Vec::new();
    let mut wrong = 0;
    for d in distances {
        match d {
            Some(d) if d <= WRONG_PX => errors.push(d),
            _ => wrong += 1,
        }
    }
    errors.sort_by(f64::total_cmp);
    let q = |p: f64| {
        errors
            .get(((errors.len() as f64 - 1.0) * p) as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    (errors.len() + wrong, q(0.5), q(0.95), wrong)
}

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
        stats.frames.push(judge(tracker.live().map(|t| {
            renderer
                .reproject(&world, poses[0], seed_pixel(t.id), pose)
                .map(|truth| (truth - t.pixel).length())
        })));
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

/// The four blocks of the perspective scenario files (launch/scenarios/lN-perspective.toml).
fn furnished() -> WorldSettings {
    let block = |x_m, y_m, top_z_m| Block { x_m, y_m, top_z_m };
    WorldSettings {
        blocks: vec![
            block([-6.0, -4.5], [6.0, 7.0], 2.0),
            block([-1.5, 0.0], [9.0, 10.0], 1.5),
            block([3.0, 4.5], [5.5, 6.5], 2.5),
            block([1.5, 2.5], [11.0, 12.0], 3.0),
        ],
        ..WorldSettings::default()
    }
}

/// Per frame: live tracks, those anchored in the teach image, median and p95 error of the
/// correct ones (px) and the wrong ones; each track against where its *teach keypoint's*
/// world point reprojects (the point the target view promises under its id).
#[derive(Default)]
struct TeachStats {
    started: usize,
    frames: Vec<(usize, usize, f64, f64, usize)>,
    recovered: Recovered,
}

/// The whole tracker (teach at the target, association of the first image, then following)
/// over a drive from `start` to the target, once per recovery setting, on the same frames.
fn taught_drive(
    camera: Camera,
    world: &WorldSettings,
    start: PlanarPose,
    frames: usize,
    seed: u64,
    recover: &[RecoverSettings],
) -> Vec<TeachStats> {
    let world = World::new(world, seed).unwrap();
    let mut renderer = Renderer::new(camera, SensorSettings::default(), seed).unwrap();
    let mut image = Image::new(camera.width(), camera.height()).unwrap();
    let target = PlanarPose::default();
    // The teach image's noise is a frame's of its own.
    renderer
        .render(&world, target, u64::MAX, &mut image.view_mut())
        .unwrap();
    let mut trackers: Vec<ImageTracker> = recover
        .iter()
        .map(|&recover| {
            let settings = TrackerSettings {
                resolution: Resolution::Native,
                seed,
                recover,
                ..TrackerSettings::default()
            };
            let mut tracker = ImageTracker::new(camera, settings).unwrap();
            tracker.teach(&image.view()).unwrap();
            tracker
        })
        .collect();
    let teach: Vec<DVec2> = trackers[0]
        .teach_features()
        .unwrap()
        .keypoints
        .iter()
        .map(|k| k.pixel)
        .collect();
    let poses = path(start, frames);
    renderer
        .render(&world, poses[0], 0, &mut image.view_mut())
        .unwrap();
    let mut stats: Vec<TeachStats> = trackers
        .iter_mut()
        .map(|t| TeachStats {
            started: t.start(&image.view()).unwrap().tracks,
            ..TeachStats::default()
        })
        .collect();
    for (k, &pose) in poses.iter().enumerate().skip(1) {
        renderer
            .render(&world, pose, k as u64, &mut image.view_mut())
            .unwrap();
        for (tracker, stats) in trackers.iter_mut().zip(&mut stats) {
            tracker.track(&image.view()).unwrap();
            let in_teach = tracker.tracks().live().filter(|t| t.in_reference).count();
            let (live, median, p95, wrong) = judge(tracker.tracks().live().map(|t| {
                renderer
                    .reproject(&world, target, teach[t.id as usize], pose)
                    .map(|truth| (truth - t.pixel).length())
            }));
            stats.frames.push((live, in_teach, median, p95, wrong));
            stats.recovered = tracker.recovered();
        }
    }
    stats
}

fn report_taught(name: &str, s: &TeachStats) {
    let f = &s.frames;
    eprintln!(
        "{name}: {} tracks started, recovered {:?}; frame: live (in the teach image), \
         median/p95 px against the teach keypoints, wrong",
        s.started, s.recovered
    );
    for i in [0, 24, 49, 74, 99, 124]
        .into_iter()
        .filter(|&i| i + 1 < f.len())
        .chain([f.len() - 1])
    {
        let (live, in_teach, med, p95, wrong) = f[i];
        eprintln!(
            "  {:4}: {live:4} ({in_teach:3}) {med:.3}/{p95:.3} {wrong}",
            i + 1
        );
    }
}

/// A perspective camera drives from `start` to the target in the furnished room: the initial
/// image's templates fit less and less as the scene grows ~2x in the view, so tracks end and
/// the re-anchored ones keep an error. Taken back from the teach image, more of them live to
/// the end, closer to the teach keypoints they stand for, with at most one more wrong one than
/// after the first frame (the association's own wrong matches).
fn taken_back(start: usize, seed: u64) {
    let (name, [x, y, phi]) = STARTS[start];
    let start = PlanarPose::new(x, y, phi.to_radians());
    let never = RecoverSettings {
        every_frames: 0,
        ..RecoverSettings::default()
    };
    let runs = taught_drive(
        camera("perspective"),
        &furnished(),
        start,
        120,
        seed,
        &[RecoverSettings::default(), never],
    );
    let (with, without) = (&runs[0], &runs[1]);
    let name = format!("{name} perspective seed {seed}");
    report_taught(&format!("{name}, recovering"), with);
    report_taught(&format!("{name}, not recovering"), without);
    let (live, in_teach, median, p95, wrong) = *with.frames.last().unwrap();
    let (live_without, _, median_without, ..) = *without.frames.last().unwrap();
    let wrong_at_start = with.frames[0].4;
    assert!(
        with.recovered.lost > 0 && in_teach > live / 2,
        "{name}: {in_teach} of {live} in the teach image, {:?}",
        with.recovered
    );
    assert!(
        live > live_without,
        "{name}: {live} live tracks at the end recovering, {live_without} not"
    );
    assert!(
        median <= 0.5 * median_without && median <= 0.05,
        "{name}: median {median} px recovering, {median_without} px not"
    );
    assert!(p95 <= 0.5, "{name}: p95 {p95} px at the end");
    assert!(
        wrong <= wrong_at_start + 1,
        "{name}: {wrong} of {live} wrong at the end, {wrong_at_start} at the start"
    );
}

#[test]
fn near_the_target_tracks_are_taken_back_from_the_teach_image() {
    taken_back(0, 1);
}

/// L2 and L3 as well, two seeds (~2 min).
#[test]
#[ignore = "about 2 minutes; run with cargo test --release -p trifocal-vision --test track -- --ignored taken_back"]
fn every_perspective_start_has_its_tracks_taken_back() {
    for start in 0..3 {
        for seed in [2, 3] {
            taken_back(start, seed);
        }
    }
}
