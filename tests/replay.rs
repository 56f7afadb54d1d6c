//! A real camera's kit, end to end through the command line: the teach tool on a rendered
//! target image (and on bad ones), a simulated image run recorded with `--record-images`, and
//! its replay as processes, as fast as they go and at the recorded pace, judged against the
//! recording's ground truth.

mod support;

use std::path::Path;
use std::process::{Command, Stdio};

use support::{Sandbox, finish, read, scenario, summary};
use trifocal_pipeline::teach::{KEYPOINTS_FILE, PREVIEW_FILE, TEACH_FILE, TEACH_IMAGE, Teach};
use trifocal_vision::image::Image;
use trifocal_vision::png::{read_png, write_png};
use trifocal_vision::tracker::{ImageTracker, TrackerSettings};

/// One test of this file at a time: the replay at the recorded pace runs against the wall
/// clock, and two image runs beside it on 2 cores starve it (frames dropped as stale while
/// frame 0 is associated, the run's end never reached).
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static ONE: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

/// `trifocal-servo ARGS...` to the end, under the watchdog.
fn servo(args: &[&dyn AsRef<std::ffi::OsStr>]) -> (Option<i32>, String) {
    let child = Command::new(env!("CARGO_BIN_EXE_trifocal-servo"))
        .args(args.iter().map(|a| a.as_ref()))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the launcher starts");
    let (status, text) = finish(child);
    (status.code(), text)
}

/// The default scenario's target image, rendered into `dir/target.png`.
fn rendered_target(dir: &Path) -> std::path::PathBuf {
    let out = dir.join("render");
    let (code, text) = servo(&[&"render", &scenario("l2-hypercatadioptric"), &"--out", &out]);
    assert_eq!(code, Some(0), "{text}");
    out.join("target.png")
}

#[test]
fn the_teach_tool_writes_what_the_tracker_teaches_and_refuses_bad_images() {
    let _one = one_at_a_time();
    let sandbox = Sandbox::new("teach");
    let image = rendered_target(&sandbox.dir);
    let teach_dir = sandbox.out("teach");
    let calibration = scenario("l2-hypercatadioptric");
    let (code, text) = servo(&[
        &"teach",
        &image,
        &"--calibration",
        &calibration,
        &"--out",
        &teach_dir,
    ]);
    assert_eq!(code, Some(0), "{text}");
    for f in [TEACH_FILE, TEACH_IMAGE, KEYPOINTS_FILE, PREVIEW_FILE] {
        assert!(teach_dir.join(f).is_file(), "{f}: {text}");
    }
    let teach = Teach::load(&teach_dir).unwrap();
    assert_eq!(teach.points.len(), 256);
    // The ids are the tracker's: its teach keypoints on the same image are the file's.
    let camera =
        trifocal_geometry::camera::Camera::new(&teach.calibration).expect("the teach camera");
    let mut tracker = ImageTracker::new(camera, TrackerSettings::default()).unwrap();
    tracker.teach(&read_png(&image).unwrap().view()).unwrap();
    assert_eq!(tracker.teach_features(), teach.keypoints.as_ref());

    // An OpenCV calibration file: the one a scenario imports is the same camera.
    let opencv = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("common/geometry/tests/data/calibrations/omnidir-hyper.yaml");
    let imported = trifocal_geometry::calibration_file::import(&opencv, None).unwrap();
    let sized = sandbox.out(&format!("{}x{}.png", imported.width, imported.height));
    let pixels = read_png(&image).unwrap();
    let mut resized = Image::new(imported.width, imported.height).unwrap();
    let mut out = resized.view_mut();
    for j in 0..imported.height.min(pixels.height()) {
        let n = imported.width.min(pixels.width()) as usize;
        out.row_mut(j)[..n].copy_from_slice(&pixels.view().row(j)[..n]);
    }
    write_png(&resized.view(), &sized).unwrap();
    let from_opencv = sandbox.out("teach-opencv");
    let (code, text) = servo(&[
        &"teach",
        &sized,
        &"--calibration",
        &opencv,
        &"--out",
        &from_opencv,
    ]);
    assert_eq!(code, Some(0), "{text}");
    assert_eq!(Teach::load(&from_opencv).unwrap().calibration, imported);

    // Bad teach images: each a clear error (exit 2) naming the file.
    let flat = sandbox.out("flat.png");
    write_png(&Image::new(800, 600).unwrap().view(), &flat).unwrap();
    let small = sandbox.out("small.png");
    write_png(&Image::new(640, 480).unwrap().view(), &small).unwrap();
    let garbage = sandbox.out("garbage.png");
    std::fs::write(&garbage, b"not an image").unwrap();
    let missing = sandbox.out("missing.png");
    for (bad, words) in [
        (&flat, "only 0 keypoints"),
        (
            &small,
            "(640, 480) px but the calibration is for (800, 600)",
        ),
        (&garbage, "not a PNG"),
        (&missing, "No such file"),
    ] {
        let (code, text) = servo(&[&"teach", bad, &"--calibration", &calibration]);
        assert_eq!(code, Some(2), "{text}");
        assert!(text.contains(words), "{words}: {text}");
        assert!(text.contains(&*bad.to_string_lossy()), "{text}");
        assert!(!text.contains("panicked"), "{text}");
    }
}

/// Several teach images of a camera standing still: the teach is taken from their pixel mean
/// (written as target.png), whose noise is the frames' / sqrt(N) against the clean image; and
/// images of different sizes are refused, naming them.
#[test]
fn the_teach_tool_averages_still_frames() {
    let _one = one_at_a_time();
    let sandbox = Sandbox::new("teach-mean");
    let clean = read_png(&rendered_target(&sandbox.dir)).unwrap();
    // Sensor noise of 6 grey levels (sigma), seeded, on 9 copies.
    let mut rng = trifocal_geometry::synthetic::SeededRng::new(11);
    let (n, sigma) = (9, 6.0);
    let mut files = Vec::new();
    let mut frames = Vec::new();
    for k in 0..n {
        let mut noisy = clean.clone();
        let mut view = noisy.view_mut();
        for j in 0..clean.height() {
            for p in view.row_mut(j) {
                *p = (f64::from(*p) + sigma * rng.normal())
                    .round()
                    .clamp(0.0, 255.0) as u8;
            }
        }
        let file = sandbox.out(&format!("still-{k}.png"));
        write_png(&noisy.view(), &file).unwrap();
        files.push(file);
        frames.push(noisy);
    }
    let rms = |image: &Image| {
        let sq: f64 = image
            .data()
            .iter()
            .zip(clean.data())
            .map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2))
            .sum();
        (sq / image.data().len() as f64).sqrt()
    };
    let calibration = scenario("l2-hypercatadioptric");
    let out = sandbox.out("teach");
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![&"teach"];
    args.extend(files.iter().map(|f| f as &dyn AsRef<std::ffi::OsStr>));
    args.extend([
        &"--calibration" as &dyn AsRef<std::ffi::OsStr>,
        &calibration,
        &"--out",
        &out,
    ]);
    let (code, text) = servo(&args);
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("the mean of 9 images"), "{text}");
    let kept = read_png(&out.join(TEACH_IMAGE)).unwrap();
    assert_eq!(kept, Image::mean(&frames).unwrap());
    let (one, mean) = (rms(&frames[0]), rms(&kept));
    // sigma / sqrt(9) = 2 levels, plus the rounding of the mean and of the clipped dark pixels.
    assert!(mean < 0.45 * one, "mean {mean} levels off, one frame {one}");
    assert!(Teach::load(&out).unwrap().points.len() >= 12);

    let small = sandbox.out("small.png");
    write_png(&Image::new(640, 480).unwrap().view(), &small).unwrap();
    let (code, text) = servo(&[&"teach", &files[0], &small, &"--calibration", &calibration]);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("must all have one size"), "{text}");
    assert!(text.contains("640x480"), "{text}");
}

/// A short image run, recorded: 12 s of the law after the initial move.
const SHORT_RECORDED_RUN: [&str; 8] = [
    "--set",
    "camera.output=images",
    "--set",
    "t_end_s=12",
    "--set",
    "tolerance.position_m=100",
    "--set",
    "tolerance.orientation_deg=90",
];

/// The recorded run's commands and the replay's, step by step: the replay plays the same
/// images from the same poses, so control computes the same commands (to rounding: the
/// odometry is read from the recorded poses' differences instead of the commands, and the
/// pose filter carries those last bits along, 1e-9 deg/s after 100 steps).
fn same_commands(recorded: &str, replayed: &str) -> usize {
    let rows = |text: &str| -> Vec<Vec<String>> {
        text.lines()
            .skip(1)
            .map(|l| l.split(',').map(str::to_owned).collect())
            .collect()
    };
    let (a, b) = (rows(recorded), rows(replayed));
    // The replay ends with the recording's last frame: the recorded run's steps, all of them.
    assert_eq!(a.len(), b.len(), "steps recorded vs replayed");
    for (x, y) in a.iter().zip(&b) {
        // v_mps, w_dps (columns 5 and 6 of steps.csv).
        for c in [5, 6] {
            let (p, q): (f64, f64) = (x[c].parse().unwrap(), y[c].parse().unwrap());
            assert!((p - q).abs() < 1e-7, "step {}: {p} vs {q}", x[0]);
        }
    }
    b.len()
}

#[test]
fn a_recorded_image_run_replays_as_processes_against_its_ground_truth() {
    let _one = one_at_a_time();
    let sandbox = Sandbox::new("replay");
    let recorded = sandbox.out("recorded");
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![
        &"run",
        &"--in-process",
        &"--record-images",
        &"--out",
        &recorded,
    ];
    let l2 = scenario("l2-hypercatadioptric");
    args.push(&l2);
    for a in &SHORT_RECORDED_RUN {
        args.push(a);
    }
    let (code, text) = servo(&args);
    assert_eq!(code, Some(0), "{text}");
    let recording = recorded.join("recording");
    let steps = summary(&recorded)["steps"].as_u64().unwrap();
    let frames = read(&recording.join("frames.csv"));
    assert_eq!(
        frames.lines().filter(|l| l.contains(".png,")).count() as u64,
        steps
    );

    // As fast as the pipeline goes: lockstep, as processes.
    let fast = sandbox.out("fast");
    let (code, text) = servo(&[
        &"replay",
        &recording,
        &"--domain",
        &sandbox.domain,
        &"--out",
        &fast,
    ]);
    assert_eq!(code, Some(0), "{text}");
    let n = same_commands(
        &read(&recorded.join("steps.csv")),
        &read(&fast.join("steps.csv")),
    );
    let report: serde_json::Value = serde_json::from_str(&read(&fast.join("replay.json"))).unwrap();
    assert_eq!(report["frames"].as_u64(), Some(n as u64), "{report}");
    assert_eq!(report["ground_truth"], true);
    assert_eq!(report["failure"], serde_json::Value::Null);
    // A pose from the tensor for every frame of the law: 12 s at 0.3 s.
    assert!(report["estimated"].as_u64().unwrap() >= 39, "{report}");
    // The pose from the tensor against the recording's ground truth: at 0.5 px and 8-9 m
    // from the goal, a few centimetres (the scale is measured once, at the initial move).
    let position = &report["position_error_m"];
    assert!(position["median"].as_f64().unwrap() < 0.1, "{report}");
    assert!(
        report["relative_position_error"]["max"].as_f64().unwrap() < 0.05,
        "{report}"
    );
    assert!(
        report["heading_error_deg"]["max"].as_f64().unwrap() < 0.3,
        "{report}"
    );
    let csv = read(&fast.join("replay.csv"));
    assert_eq!(csv.lines().count(), n + 1);
    // The tracker's features and the tensor's choice among them, frame by frame.
    let law_rows: Vec<(usize, usize)> = csv
        .lines()
        .skip(1)
        .filter(|l| l.contains(",track,"))
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[3].parse().unwrap(), c[4].parse().unwrap())
        })
        .collect();
    assert!(!law_rows.is_empty(), "{csv}");
    assert!(
        law_rows
            .iter()
            .all(|&(tracked, used)| used <= tracked && used >= 12),
        "{law_rows:?}"
    );
    // Every frame of the law has the tensor's quality: a small residual.
    for l in csv.lines().skip(1).filter(|l| l.contains(",track,")) {
        let rms: f64 = l.split(',').nth(5).unwrap().parse().unwrap();
        assert!(rms.is_finite() && (0.0..0.01).contains(&rms), "{l}");
    }
    assert!(fast.join("estimate.png").is_file());

    // A scenario of the user's naming the teach directory relative to itself, run from its
    // own folder as processes: the services read the paths whole from the run directory.
    let scenario_text = format!(
        "{}\n[images]\nteach = \"recorded/recording/teach\"\n",
        read(&l2)
    );
    std::fs::write(sandbox.dir.join("mine.toml"), scenario_text).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_trifocal-servo"))
        .current_dir(&sandbox.dir)
        .args([
            "run",
            "mine.toml",
            "--domain",
            &sandbox.domain,
            "--out",
            "taught",
        ])
        .args(SHORT_PACED_RUN)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (status, text) = finish(child);
    assert_eq!(status.code(), Some(0), "{text}");
    let resolved = read(&sandbox.dir.join("taught/scenario.toml"));
    let teach = recording.join("teach");
    assert!(resolved.contains(&*teach.to_string_lossy()), "{resolved}");
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// 3 s of the law: the realtime replay takes the recording's ~15 s of wall clock.
const SHORT_PACED_RUN: [&str; 8] = [
    "--set",
    "camera.output=images",
    "--set",
    "t_end_s=3",
    "--set",
    "tolerance.position_m=100",
    "--set",
    "tolerance.orientation_deg=90",
];

#[test]
fn a_recording_replays_at_its_recorded_pace_and_bad_recordings_are_refused() {
    let _one = one_at_a_time();
    let sandbox = Sandbox::new("paced");
    let recorded = sandbox.out("recorded");
    let l2 = scenario("l2-hypercatadioptric");
    let mut args: Vec<&dyn AsRef<std::ffi::OsStr>> = vec![
        &"run",
        &"--in-process",
        &"--record-images",
        &"--out",
        &recorded,
        &l2,
    ];
    for a in &SHORT_PACED_RUN {
        args.push(a);
    }
    let (code, text) = servo(&args);
    assert_eq!(code, Some(0), "{text}");
    let recording = recorded.join("recording");

    // At the recorded pace (realtime, Ts = 0.3 s): the frames exposed while frame 0 is
    // associated are dropped, the rest tracked; the poses follow the recording by time.
    let paced = sandbox.out("paced");
    let (code, text) = servo(&[
        &"replay",
        &recording,
        &"--recorded-pace",
        &"--domain",
        &sandbox.domain,
        &"--out",
        &paced,
    ]);
    assert_eq!(code, Some(0), "{text}");
    let report: serde_json::Value =
        serde_json::from_str(&read(&paced.join("replay.json"))).unwrap();
    assert_eq!(report["failure"], serde_json::Value::Null, "{report}");
    assert!(report["estimated"].as_u64().unwrap() >= 5, "{report}");
    assert!(
        report["relative_position_error"]["max"].as_f64().unwrap() < 0.05,
        "{report}"
    );
    assert_eq!(summary(&paced)["mode"], "multi-process");
    // Each step is judged against the recorded pose of the very frame it was computed from.
    let recorded_rows: Vec<Vec<String>> = read(&recording.join("frames.csv"))
        .lines()
        .filter(|l| l.contains(".png,"))
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect();
    let mut judged = 0;
    for row in read(&paced.join("replay.csv")).lines().skip(1) {
        let cells: Vec<&str> = row.split(',').collect();
        let seq: usize = cells[0].parse().unwrap();
        // true_x_m, true_y_m against frames.csv's x_m, y_m.
        for (replayed, recorded) in [(10, 2), (11, 3)] {
            let (a, b): (f64, f64) = (
                cells[replayed].parse().unwrap(),
                recorded_rows[seq][recorded].parse().unwrap(),
            );
            assert!((a - b).abs() < 1e-12, "frame {seq}: {a} vs {b}");
        }
        judged += 1;
    }
    assert!(judged >= 10, "{judged}");

    // A recording whose images went missing, or of another size, or without a teach image.
    let broken = sandbox.out("broken");
    std::fs::create_dir_all(&broken).unwrap();
    let list = read(&recording.join("frames.csv"));
    std::fs::write(broken.join("frames.csv"), &list).unwrap();
    let (code, text) = servo(&[&"replay", &broken, &"--in-process"]);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("000000.png does not exist"), "{text}");
    for f in std::fs::read_dir(&recording).unwrap().flatten() {
        if f.path().extension().is_some_and(|e| e == "png") {
            std::fs::copy(f.path(), broken.join(f.file_name())).unwrap();
        }
    }
    let (code, text) = servo(&[&"replay", &broken, &"--in-process"]);
    assert_eq!(code, Some(2), "{text}");
    assert!(
        text.contains("no teach/ directory: give --teach DIR"),
        "{text}"
    );
    write_png(
        &Image::new(640, 480).unwrap().view(),
        &broken.join("000003.png"),
    )
    .unwrap();
    let teach = recording.join("teach");
    let out = sandbox.out("broken-run");
    let (code, text) = servo(&[
        &"replay",
        &broken,
        &"--teach",
        &teach,
        &"--in-process",
        &"--out",
        &out,
    ]);
    assert_eq!(code, Some(3), "{text}");
    assert!(text.contains("frame 3 is (640, 480) px"), "{text}");
    assert!(!text.contains("panicked"), "{text}");
}
