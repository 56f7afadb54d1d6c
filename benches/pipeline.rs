//! The in-process simulation of a whole run: L2, hypercatadioptric, 60 points, 0.5 px, 100 s at
//! Ts = 0.3 s (369 frames through camera, tensor, control and plant), plots excluded.
//!
//! `cargo bench --bench pipeline` (target: at most 20 ms a run on the 2-core machine).
//!
//! Also one control step in the law's tracking phase (`ControlStage::step`: the measurement
//! from Tbar(t), the IO-linearising law, super-twisting, saturation; target at most 5 us), raw
//! and with the pose filter (`_ekf`: predict, correct, the measurement of the filtered pose).

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use trifocal_geometry::camera::Camera;
use trifocal_pipeline::camera::SyntheticCamera;
use trifocal_pipeline::frame::{FeatureFrame, ViewSet};
use trifocal_pipeline::plant::Plant;
use trifocal_pipeline::runner::{control_stage, run_in_process, tensor_stage};
use trifocal_pipeline::scenario::{EstimatorKind, Scenario};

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

fn control_step(c: &mut Criterion) {
    for (label, kind) in [
        ("control_stage_step_tracking", "none"),
        ("control_stage_step_tracking_ekf", "ekf"),
    ] {
        let mut s = scenario("l2-hypercatadioptric");
        s.estimator.kind = match kind {
            "ekf" => EstimatorKind::Ekf,
            _ => EstimatorKind::None,
        };
        control_step_of(c, label, &s);
    }
}

/// One control step of `s` in the law's tracking phase, under `label`.
fn control_step_of(c: &mut Criterion, label: &str, s: &Scenario) {
    let camera = Camera::new(&s.camera).unwrap();
    let mut synthetic = SyntheticCamera::new(s, camera);
    let mut frame = FeatureFrame::new(0, 0.0);
    synthetic.render_target(&mut frame);
    let mut tensor = tensor_stage(s, &camera);
    let mut control = control_stage(s, ViewSet::from_frame(&frame));
    let mut plant = Plant::new(s.start_pose());
    let ts = s.timing.period_s;
    // Drive the run into the law's tracking phase (10 s after t = 0).
    let mut seq = 0;
    let estimate = loop {
        synthetic.render(plant.pose(), seq, seq as f64 * ts, &mut frame);
        let estimate = tensor.step(&frame).unwrap();
        let out = control
            .step(&frame, &plant.odometry(), estimate.as_ref())
            .unwrap();
        if let Some(refs) = &out.references {
            tensor.set_references(refs.clone());
        }
        plant.step(&out.command, ts).expect("a valid command");
        seq += 1;
        if out.telemetry.t_s >= 10.0 {
            synthetic.render(plant.pose(), seq, seq as f64 * ts, &mut frame);
            break tensor.step(&frame).unwrap().unwrap();
        }
    };
    // Standing where it is: the same reading at every iteration.
    let odometry = plant.odometry();
    let mut estimate = estimate;
    c.bench_function(label, |b| {
        b.iter(|| {
            // The same measurement at the next instant: the law's state moves on as in a run.
            frame.seq += 1;
            frame.time_s += ts;
            estimate.frame_seq = frame.seq;
            black_box(control.step(&frame, &odometry, Some(&estimate)).unwrap())
        })
    });
}

criterion_group!(benches, whole_run, control_step);
criterion_main!(benches);
