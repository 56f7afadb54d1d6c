//! Criterion benchmarks of the image path: rendering one frame of the default room (dead-leaves
//! texture, 2 x 2 supersampling, sensor noise) through the paper's cameras at 800 x 600 and
//! 1600 x 1200, and generating the world once.
//!
//! `cargo bench --bench vision` (add `-- --quick` for a fast pass).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::image::Image;
use trifocal_vision::render::{Renderer, SensorSettings, World, WorldSettings};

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

criterion_group!(benches, render);
criterion_main!(benches);
