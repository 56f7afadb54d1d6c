//! Criterion benchmarks of the image path: rendering one frame of the default room (dead-leaves
//! texture, 2 x 2 supersampling, sensor noise) through the paper's cameras at 800 x 600 and
//! 1600 x 1200, and generating the world once; then the tracker's stages on rendered views of the
//! hypercatadioptric camera at both sizes: SIFT detection (native and doubled first octave, once
//! per image at the start), the association of the teach and initial images (once per run), and
//! following up to 256 tracks into one more frame (every frame).
//!
//! `cargo bench --bench vision` (add `-- --quick` for a fast pass).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::associate::{VerifySettings, associate};
use trifocal_vision::detect::{Detector, Resolution};
use trifocal_vision::image::Image;
use trifocal_vision::render::{Renderer, SensorSettings, World, WorldSettings};
use trifocal_vision::track::{FeatureTracker, TrackSettings};

/// The paper's camera `cal` at `scale` times its 800 x 600 size.
fn scaled(cal: Calibration, scale: f64) -> Camera {
    Camera::new(&Calibration {
        f_px: cal.f_px * scale,
        cx: cal.cx * scale,
        cy: cal.cy * scale,
        width: (f64::from(cal.width) * scale) as u32,
        height: (f64::from(cal.height) * scale) as u32,
        ..cal
    })
    .expect("a scaled preset")
}

fn render(c: &mut Criterion) {
    let world = World::new(&WorldSettings::default(), 1).expect("default world");
    let pose = PlanarPose::new(4.0, -9.0, 40f64.to_radians());
    let mut g = c.benchmark_group("render");
    g.sample_size(20);
    for (name, cal) in [
        ("hypercatadioptric", Calibration::paper_hypercatadioptric()),
        ("perspective", Calibration::paper_perspective()),
    ] {
        for scale in [1.0, 2.0] {
            let camera = scaled(cal.clone(), scale);
            let mut r = Renderer::new(camera, SensorSettings::default(), 1).expect("renderer");
            let mut img = Image::new(camera.width(), camera.height()).expect("size");
            let id = format!("{name}/{}x{}", camera.width(), camera.height());
            let mut frame = 0;
            g.bench_function(BenchmarkId::from_parameter(id), |b| {
                b.iter(|| {
                    frame += 1;
                    r.render(&world, pose, frame, &mut img.view_mut())
                        .expect("inside the room");
                    black_box(img.data()[0])
                })
            });
        }
    }
    // Without supersampling (the texture pyramid still filters): the cost of one ray per
    // element.
    let camera = scaled(Calibration::paper_hypercatadioptric(), 1.0);
    let sensor = SensorSettings {
        supersampling: 1,
        ..SensorSettings::default()
    };
    let mut r = Renderer::new(camera, sensor, 1).expect("renderer");
    let mut img = Image::new(camera.width(), camera.height()).expect("size");
    g.bench_function("hypercatadioptric/800x600/supersampling-1", |b| {
        b.iter(|| {
            r.render(&world, pose, 1, &mut img.view_mut())
                .expect("inside the room");
            black_box(img.data()[0])
        })
    });
    g.finish();
    let mut g = c.benchmark_group("world");
    g.sample_size(10);
    g.bench_function("default-room", |b| {
        b.iter(|| {
            black_box(
                World::new(&WorldSettings::default(), 1)
                    .expect("world")
                    .bytes(),
            )
        })
    });
    g.finish();
}

fn tracker(c: &mut Criterion) {
    let world = World::new(&WorldSettings::default(), 1).expect("default world");
    let start = PlanarPose::new(4.0, -9.0, 40f64.to_radians());
    for scale in [1.0, 2.0] {
        let camera = scaled(Calibration::paper_hypercatadioptric(), scale);
        let size = format!("{}x{}", camera.width(), camera.height());
        let mut r = Renderer::new(camera, SensorSettings::default(), 1).expect("renderer");
        let mut shoot = |pose: PlanarPose, frame: u64| {
            let mut img = Image::new(camera.width(), camera.height()).expect("size");
            r.render(&world, pose, frame, &mut img.view_mut())
                .expect("inside the room");
            img
        };
        let target = shoot(PlanarPose::default(), 0);
        // The first frames of a drive from the start: 4 cm and 0.1 deg a frame.
        let frames: Vec<Image> = (0..30)
            .map(|k| {
                let k = f64::from(k);
                shoot(
                    PlanarPose::new(
                        start.x - 0.026 * k,
                        start.y + 0.03 * k,
                        start.phi - 0.002 * k,
                    ),
                    1 + k as u64,
                )
            })
            .collect();

        let mut g = c.benchmark_group("tracker");
        g.sample_size(10);
        let mut teach = None;
        let mut initial = None;
        for (name, resolution) in [
            ("native", Resolution::Native),
            ("double", Resolution::Double),
        ] {
            let mut d = Detector::new(resolution);
            g.bench_function(format!("detect-{name}/{size}"), |b| {
                b.iter(|| black_box(d.detect(&frames[0].view()).expect("detect").len()))
            });
            if resolution == Resolution::Double {
                teach = Some(d.detect(&target.view()).expect("detect"));
                initial = Some(d.detect(&frames[0].view()).expect("detect"));
            }
        }
        let (teach, initial) = (teach.expect("detected"), initial.expect("detected"));
        let verify = VerifySettings::for_focal(camera.f_px(), 1.5, 1);
        g.bench_function(format!("associate/{size}"), |b| {
            b.iter(|| {
                black_box(
                    associate(&camera, &teach, &initial, 0.8, &verify)
                        .expect("associated")
                        .pairs
                        .len(),
                )
            })
        });
        let a = associate(&camera, &teach, &initial, 0.8, &verify).expect("associated");
        let mut tracks = FeatureTracker::new(TrackSettings::default()).expect("settings");
        let live = tracks
            .start(
                &frames[0].view(),
                a.pairs
                    .iter()
                    .take(256)
                    .map(|&(t, i)| (t as u32, initial.keypoints[i].pixel)),
            )
            .expect("started");
        // Back and forth along the drive, one frame per iteration, so the tracks stay on.
        let order: Vec<usize> = (1..frames.len())
            .chain((0..frames.len() - 1).rev())
            .collect();
        let mut at = 0;
        g.bench_function(format!("track-{live}/{size}"), |b| {
            b.iter(|| {
                at = (at + 1) % order.len();
                black_box(tracks.track(&frames[order[at]].view()).expect("tracked"))
            })
        });
        g.finish();
    }
}

criterion_group!(benches, render, tracker);
criterion_main!(benches);
