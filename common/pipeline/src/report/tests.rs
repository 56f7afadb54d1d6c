use super::*;
use crate::runner::run_in_process;
use crate::scenario::Scenario;

/// A directory under the system's temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let dir = std::env::temp_dir().join(format!(
            "trifocal-servo-plots-{tag}-{}-{nanos}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).expect("temp dir");
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn scenario() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../launch/scenarios/l2-hypercatadioptric.toml");
    if path.exists() {
        Scenario::load_with_overrides(&path, &[]).expect("scenario")
    } else {
        Scenario::from_toml_str(
            "start = [4, -9, 40]\n[camera]\nmodel = \"unified\"\nzeta = 0.9\n\
             f_px = 178.13692828863557\ncx = 400\ncy = 300\nwidth = 800\nheight = 600\n",
            "l2 (inline)",
        )
        .expect("scenario")
    }
}

#[test]
fn writes_all_twelve_files_for_l2() {
    let scenario = scenario();
    let run = run_in_process(&scenario).expect("run");
    let camera = scenario.camera_model().expect("camera");
    let dir = TempDir::new("l2");
    let files = write_plots(&dir.0, &run, &camera, "l2-hypercatadioptric").expect("plots");
    assert_eq!(files.len(), 12, "{files:?}");
    for stem in ["path", "pose", "velocities", "outputs", "image", "estimate"] {
        for ext in ["png", "svg"] {
            let f = dir.0.join(format!("{stem}.{ext}"));
            let len = std::fs::metadata(&f).map(|m| m.len()).unwrap_or(0);
            assert!(
                len > 1000,
                "{} missing or too small ({len} bytes)",
                f.display()
            );
            assert!(files.contains(&f));
        }
    }
    if let Ok(keep) = std::env::var("TRIFOCAL_PLOTS_KEEP") {
        // For looking at the figures: copy them somewhere that outlives the test.
        let keep = PathBuf::from(keep);
        std::fs::create_dir_all(&keep).expect("keep dir");
        for f in &files {
            std::fs::copy(f, keep.join(f.file_name().expect("name"))).expect("copy");
        }
    }
}

/// The estimate figure's pose, against the plant's ground truth: noise-free it is the truth;
/// at 0.5 px within a few per cent of the distance to the goal (the scale and the reference
/// views are measured once, with their noise, so the error is mostly a bias that shrinks with
/// the distance).
#[test]
fn the_pose_from_the_tensor_is_the_ground_truth() {
    for (noise, max_relative, max_deg) in [(0.0, 1e-6, 1e-6), (0.5, 0.1, 0.5)] {
        let mut scenario = scenario();
        scenario.noise_px = noise;
        if noise == 0.0 {
            // The scale comes from odometry: with its errors the pose is off by them.
            scenario.odometry = crate::scenario::OdometryErrors::NONE;
        }
        let run = run_in_process(&scenario).expect("run");
        let alpha = run.virtual_target.expect("t = 0 reached").alpha;
        let (mut n, mut worst, mut worst_deg) = (0, 0f64, 0f64);
        // Away from the goal, where psi = atan(x / y) is 0/0.
        for s in run.steps.iter().filter(|s| s.pose.x.hypot(s.pose.y) > 0.5) {
            let Some(e) = s.estimated_pose(alpha) else {
                continue;
            };
            n += 1;
            let off = (e.x - s.pose.x).hypot(e.y - s.pose.y);
            worst = worst.max(off / s.pose.x.hypot(s.pose.y));
            worst_deg = worst_deg.max((e.phi - s.pose.phi).to_degrees().abs());
        }
        assert!(n > 200, "{n} estimates");
        assert!(
            worst < max_relative && worst_deg < max_deg,
            "noise {noise}: {worst} of the distance, {worst_deg} deg"
        );
    }
}

#[test]
fn an_empty_run_is_an_error_not_a_panic() {
    let scenario = scenario();
    let mut run = run_in_process(&scenario).expect("run");
    let camera = scenario.camera_model().expect("camera");
    run.steps = crate::steps::StepLog::default();
    run.images = Default::default();
    let dir = TempDir::new("empty");
    assert!(write_plots(&dir.0, &run, &camera, "empty").is_err());

    // Steps before t = 0 only: outputs are all NaN, that figure is skipped.
    let mut run = run_in_process(&scenario).expect("run");
    run.steps = crate::steps::StepLog::from_steps(
        run.steps
            .iter()
            .copied()
            .filter(|s| !s.telemetry.t_s.is_finite()),
    );
    let files = write_plots(&dir.0, &run, &camera, "initial move only").expect("plots");
    assert_eq!(files.len(), 8, "{files:?}");
    assert!(!files.iter().any(|f| f.ends_with("outputs.png")));
}

#[test]
fn time_axis_extrapolates_before_t0() {
    let scenario = scenario();
    let run = run_in_process(&scenario).expect("run");
    let axis = TimeAxis::new(&run.steps);
    let ts = scenario.timing.period_s;
    assert!((axis.period - ts).abs() < 1e-12);
    let i0 = run
        .steps
        .iter()
        .position(|s| s.telemetry.t_s == 0.0)
        .expect("t = 0 reached");
    assert_eq!(axis.t[i0], 0.0);
    assert!((axis.t[0] + i0 as f64 * ts).abs() < 1e-9);
    assert!(axis.t.windows(2).all(|w| w[1] > w[0]));
}
