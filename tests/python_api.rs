//! The Python API (apis/python) against the Rust side: `trifocal-servo contract` against the
//! Rust types, the Python mirrors against that JSON, the Python renderer against the synthetic
//! camera, iceoryx2 refusing a Python payload of the wrong size on a service Rust created, and a
//! realtime run driven to convergence by the Python camera of examples/python/camera.py.
//!
//! The Python tests need `python3` with `venv`: they build a virtual environment under the
//! target directory once (`pip install iceoryx2==0.10.0` and apis/python, pinned, and the test-only
//! MCAP readers), and reuse it while apis/python and the pins are unchanged. Without python3 they
//! fail and say what to install, unless `TRIFOCAL_SKIP_PYTHON=1`.
//!
//! A recording (`run --record`'s run.mcap) is read by generic tools only: the `mcap` package and
//! `mcap-ros2-support`'s decoder, which knows nothing of this project but the schema text in the
//! file (tests/python/decode_mcap.py); what they decode is compared with the run's own outputs.

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::io::{BufRead, BufReader};
use std::mem::{align_of, offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

use trifocal_msgs::{self as msgs, Message};

mod support;
use support::{Sandbox, read, scenario, summary};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const LAUNCHER: &str = env!("CARGO_BIN_EXE_trifocal-servo");

fn launcher_json(args: &[&str]) -> serde_json::Value {
    let out = Command::new(LAUNCHER).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "trifocal-servo {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn message<'a>(contract: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    contract["messages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == name)
        .unwrap_or_else(|| panic!("no {name} in the contract"))
}

fn field<'a>(layout: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    layout["fields"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["name"] == name)
        .unwrap_or_else(|| panic!("no field {name} in {}", layout["name"]))
}

#[test]
fn the_contract_json_is_the_rust_types() {
    let c = launcher_json(&["contract"]);
    assert_eq!(c["contract_version"], msgs::CONTRACT_VERSION);
    assert_eq!(c["max_features"], msgs::MAX_FEATURES);
    let frame = message(&c, "FeatureFrame");
    assert_eq!(frame["type_name"], msgs::FeatureFrame::TYPE_NAME);
    assert_eq!(frame["size"], size_of::<msgs::FeatureFrame>());
    assert_eq!(frame["align"], align_of::<msgs::FeatureFrame>());
    let features = field(frame, "features");
    assert_eq!(features["offset"], offset_of!(msgs::FeatureFrame, features));
    assert_eq!(
        features["size"],
        msgs::MAX_FEATURES * size_of::<msgs::Feature>()
    );
    assert_eq!(frame["topic"]["service"], msgs::topic::FEATURE_FRAME);
    assert_eq!(frame["topic"]["event"], msgs::event::FEATURE_FRAME);
    let views = message(&c, "ReferenceViews");
    assert_eq!(
        field(views, "initial")["offset"],
        offset_of!(msgs::ReferenceViews, initial)
    );
    let target = message(&c, "TargetView");
    assert_eq!(target["topic"]["history"], msgs::TargetView::TOPIC.history);
    let poses = message(&c, "GroundTruthPose");
    assert_eq!(poses["topic"]["buffer"], msgs::RECORDER_BUFFER);
    assert_eq!(
        field(message(&c, "RunFailure"), "text")["size"],
        msgs::FAILURE_TEXT_CAPACITY
    );
    assert_eq!(
        c["messages"].as_array().unwrap().len(),
        msgs::ALL_TOPICS.len()
    );
    let image = &c["images"]["user_header"];
    assert_eq!(image["type_name"], "trifocal_servo/ImageHeader/v2");
    assert_eq!(image["size"], size_of::<msgs::ImageHeader>());
    assert_eq!(
        field(image, "format")["offset"],
        offset_of!(msgs::ImageHeader, format)
    );
    assert_eq!(c["domain"]["prefix_of_NAME"], "tfs_NAME.");
    assert_eq!(c["event_ids"]["sent"], msgs::event_id::SENT);
}

/// The wheel the Python package asks for is the iceoryx2 of Cargo.lock: iceoryx2 refuses
/// services another version created.
#[test]
fn the_python_package_pins_the_iceoryx2_of_cargo_lock() {
    let lock = read(&Path::new(ROOT).join("Cargo.lock"));
    let at = lock
        .find("name = \"iceoryx2\"\nversion = \"")
        .expect("iceoryx2 in Cargo.lock");
    let version = lock[at..].split('"').nth(3).unwrap();
    let pyproject = read(&Path::new(ROOT).join("apis/python/pyproject.toml"));
    assert!(
        pyproject.contains(&format!("\"iceoryx2=={version}\"")),
        "apis/python/pyproject.toml must pin iceoryx2=={version}"
    );
    let ipc = read(&Path::new(ROOT).join("apis/python/trifocal_servo/ipc.py"));
    assert!(
        ipc.contains(&format!("ICEORYX2_VERSION = \"{version}\"")),
        "trifocal_servo/ipc.py must check for iceoryx2 {version}"
    );
}

// ---------------------------------------------------------------------------------------------
// The virtual environment
// ---------------------------------------------------------------------------------------------

const ICEORYX2_WHEEL: &str = "iceoryx2==0.10.0";
/// The generic MCAP reader and ROS 2 decoder the recording tests read run.mcap with: test-only
/// (not dependencies of apis/python), pinned so that a new release cannot change the verdict.
const MCAP_WHEELS: [&str; 2] = ["mcap==1.6.0", "mcap-ros2-support==0.6.0"];

/// The venv's python, made once per test binary (the tests of this file share it), or `None`
/// when the Python tests are skipped.
fn python() -> Option<PathBuf> {
    if std::env::var("TRIFOCAL_SKIP_PYTHON").is_ok_and(|v| v == "1") {
        println!("skipped: TRIFOCAL_SKIP_PYTHON=1 (the Python API is not tested)");
        return None;
    }
    static VENV: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    match VENV.get_or_init(make_venv) {
        Ok(p) => Some(p.clone()),
        Err(e) => panic!("{e}"),
    }
}

fn run(cmd: &mut Command) -> Result<Output, String> {
    let out = cmd
        .output()
        .map_err(|e| format!("{cmd:?} cannot start: {e}"))?;
    if out.status.success() {
        Ok(out)
    } else {
        Err(format!(
            "{cmd:?} failed ({}):\n{}{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// The pins and a hash of the package's files: the venv is reinstalled when they change.
fn package_stamp() -> String {
    let mut files = Vec::new();
    let dir = Path::new(ROOT).join("apis/python");
    for sub in [dir.join("pyproject.toml"), dir.join("trifocal_servo")] {
        if sub.is_file() {
            files.push(sub);
        } else {
            for e in std::fs::read_dir(&sub).unwrap().flatten() {
                if e.path().extension().is_some_and(|x| x == "py") {
                    files.push(e.path());
                }
            }
        }
    }
    files.sort();
    let mut h = DefaultHasher::new();
    for f in files {
        f.hash(&mut h);
        std::fs::read(&f).unwrap().hash(&mut h);
    }
    format!(
        "{ICEORYX2_WHEEL} {} {:016x}\n",
        MCAP_WHEELS.join(" "),
        h.finish()
    )
}

fn make_venv() -> Result<PathBuf, String> {
    let python3 = std::env::var("TRIFOCAL_PYTHON").unwrap_or_else(|_| "python3".into());
    if Command::new(&python3).arg("--version").output().is_err() {
        return Err(format!(
            "`{python3}` is missing: the Python API tests need Python >= 3.9 with venv and pip \
             (Debian/Ubuntu: apt-get install python3 python3-venv), or set TRIFOCAL_PYTHON to \
             one; TRIFOCAL_SKIP_PYTHON=1 skips them"
        ));
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("python-api-venv");
    let py = venv.join("bin/python");
    let stamp_path = venv.join("trifocal-stamp");
    let stamp = package_stamp();
    if std::fs::read_to_string(&stamp_path).is_ok_and(|s| s == stamp) && py.exists() {
        return Ok(py);
    }
    let started = Instant::now();
    if !py.exists() {
        run(Command::new(&python3).args(["-m", "venv"]).arg(&venv)).map_err(|e| {
            format!(
                "{e}\n(python3 has no venv module? Debian/Ubuntu: apt-get install python3-venv)"
            )
        })?;
    }
    // `wheel` lets pip build the package without fetching a build environment.
    run(Command::new(&py)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            ICEORYX2_WHEEL,
            "wheel",
        ])
        .args(MCAP_WHEELS))?;
    run(Command::new(&py)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--no-build-isolation",
            "--no-deps",
            "--force-reinstall",
        ])
        .arg(Path::new(ROOT).join("apis/python")))?;
    std::fs::write(&stamp_path, stamp).map_err(|e| e.to_string())?;
    println!(
        "python venv {} ready in {:.1} s",
        venv.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(py)
}

fn python_ok(py: &Path, args: &[&str]) -> String {
    let out = run(Command::new(py).args(args)).unwrap_or_else(|e| panic!("{e}"));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

// ---------------------------------------------------------------------------------------------
// The layouts and the renderer
// ---------------------------------------------------------------------------------------------

#[test]
fn the_python_messages_match_the_rust_contract() {
    let Some(py) = python() else { return };
    let text = python_ok(&py, &["-m", "trifocal_servo.check", "--launcher", LAUNCHER]);
    assert!(text.starts_with("ok: 15 structures"), "{text}");

    // The check can fail: a contract whose FeatureFrame is 8 bytes longer and whose
    // TargetView's features moved is refused, with both named.
    let mut c = launcher_json(&["contract"]);
    let messages = c["messages"].as_array_mut().unwrap();
    let frame = messages
        .iter_mut()
        .find(|m| m["name"] == "FeatureFrame")
        .unwrap();
    frame["size"] = (size_of::<msgs::FeatureFrame>() + 8).into();
    let view = messages
        .iter_mut()
        .find(|m| m["name"] == "TargetView")
        .unwrap();
    view["fields"][3]["offset"] = 48.into();
    let sandbox = Sandbox::new("pycheck");
    let path = sandbox.out("contract.json");
    std::fs::write(&path, c.to_string()).unwrap();
    let out = Command::new(&py)
        .args(["-m", "trifocal_servo.check", "--json"])
        .arg(&path)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("FeatureFrame size: Python 12336, Rust 12344")
            && err.contains("TargetView.features offset: Python 40, Rust 48")
            && err.contains("2 differences"),
        "{err}"
    );
}

/// The Python renderer draws the synthetic camera's views (ids and bearings, noise-free) for
/// both models.
#[test]
fn the_python_scene_renders_as_the_synthetic_camera() {
    let Some(py) = python() else { return };
    for name in ["l2-hypercatadioptric", "l1-perspective"] {
        let path = scenario(name);
        let code = format!(
            "from trifocal_servo.scene import Scene\n\
             s = Scene.load({:?}, {LAUNCHER:?})\n\
             print(len(s.reference['start']['features']), s.check())",
            path.display().to_string()
        );
        let text = python_ok(&py, &["-c", &code]);
        let seen: usize = text.split_whitespace().next().unwrap().parse().unwrap();
        assert!(seen >= 12, "{name}: {text}");
    }
}

/// iceoryx2 compares what Python declares with the service Rust created: a payload of another
/// size under the right type name is refused, the right one accepted.
#[test]
fn iceoryx2_refuses_a_python_payload_of_the_wrong_size() {
    use iceoryx2::prelude::*;
    let Some(py) = python() else { return };
    let sandbox = Sandbox::new("pysize");
    let domain = trifocal_runtime::domain::Domain::new(&sandbox.domain).unwrap();
    {
        let node = domain.node("rust-side").unwrap();
        let t = msgs::FeatureFrame::TOPIC;
        let _service = node
            .service_builder(&ServiceName::new(t.service).unwrap())
            .publish_subscribe::<msgs::FeatureFrame>()
            .history_size(t.history)
            .subscriber_max_buffer_size(t.buffer)
            .max_publishers(t.max_publishers)
            .max_subscribers(t.max_subscribers)
            .create()
            .unwrap();
        let code = format!(
            "import ctypes\n\
             from trifocal_servo import ipc, msgs, topics\n\
             node = ipc.open_node(ipc.run_config(domain={:?}), 'python-side')\n\
             class FeatureFrame(ctypes.Structure):\n\
             \x20   _fields_ = msgs.FeatureFrame._fields_ + [('extra', ctypes.c_uint64)]\n\
             \x20   @staticmethod\n\
             \x20   def type_name(): return msgs.FeatureFrame.type_name()\n\
             try:\n\
             \x20   ipc.open_topic(node, FeatureFrame, topics.FEATURE_FRAME)\n\
             \x20   print('wrong size: accepted')\n\
             except Exception as e:\n\
             \x20   print('wrong size: refused', repr(e))\n\
             ipc.open_topic(node, msgs.FeatureFrame, topics.FEATURE_FRAME)\n\
             print('right size: opened')\n",
            sandbox.domain
        );
        let text = python_ok(&py, &["-c", &code]);
        assert!(
            text.contains("wrong size: refused") && text.contains("IncompatibleTypes"),
            "{text}"
        );
        assert!(text.contains("right size: opened"), "{text}");
    }
    let _ = domain.remove_dead_nodes();
    domain.release_if_unused();
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

// ---------------------------------------------------------------------------------------------
// A run
// ---------------------------------------------------------------------------------------------

/// Realtime runs are timed by the wall clock: one run at a time in this binary.
fn one_run() -> std::sync::MutexGuard<'static, ()> {
    static ONE_RUN: Mutex<()> = Mutex::new(());
    ONE_RUN.lock().unwrap_or_else(|e| e.into_inner())
}

/// The shortest realtime run that converges (~17 s of wall clock): Ts = 20 ms, a start 5 m
/// from the target, the initial move at 0.5 m/s, a law horizon of 12 s instead of 90 s, and
/// the tolerance of so short a horizon (the default 5 cm / 1 deg needs the paper's 90 s: it
/// ends at ~5 cm / ~1.1 deg here).
const SHORT_CONVERGING_RUN: [&str; 18] = [
    "--set",
    "timing.mode=\"realtime\"",
    "--set",
    "timing.period_s=0.02",
    "--set",
    "initial_move.speed_mps=0.5",
    "--set",
    "start=[1,-5,10]",
    "--set",
    "control.tau_s=12",
    "--set",
    "control.tau1_s=2",
    "--set",
    "t_end_s=20",
    "--set",
    "tolerance.position_m=0.15",
    "--set",
    // A 12 s law does not end at rest: in process it ends 6-8 cm and 1.9-2.5 deg off over seeds
    // 1-3 (t_end 20 s); the test is the camera's, the margin is the realtime loop's.
    "tolerance.orientation_deg=5",
];

/// The Python camera of examples/python drives a realtime run (20 ms ticks) to convergence: a
/// short run from a start near the target, with a short law horizon.
#[test]
fn a_python_camera_drives_a_realtime_run_to_convergence() {
    let Some(py) = python() else { return };
    camera_run(&py, "pycamrt", &SHORT_CONVERGING_RUN);
}

/// In lockstep it renders frame n from pose n: the paper's L2 case, to the default tolerance
/// (its own noise draws, so not the synthetic camera's run to the bit).
#[test]
fn a_python_camera_runs_the_paper_case_in_lockstep() {
    let Some(py) = python() else { return };
    let s = camera_run(&py, "pycamls", &[]);
    assert_eq!(s["mode"], "multi-process", "{s}");
}

/// A run of `l2-hypercatadioptric` with `args` and the Python camera as `[services.camera]`,
/// checked: converged, every frame the camera sent received and answered. Its summary.
fn camera_run(py: &Path, tag: &str, args: &[&str]) -> serde_json::Value {
    let _one = one_run();
    let sandbox = Sandbox::new(tag);
    let camera_py = Path::new(ROOT).join("examples/python/camera.py");
    let camera = format!(
        "services.camera={{ command = [{:?}, {:?}] }}",
        py.display().to_string(),
        camera_py.display().to_string()
    );
    let started = Instant::now();
    let (status, text) = sandbox.run(
        "l2-hypercatadioptric",
        "run",
        &args
            .iter()
            .copied()
            .chain(["--set", &camera])
            .collect::<Vec<_>>(),
    );
    let wall = started.elapsed();
    let dir = sandbox.out("run");
    assert_eq!(
        status.code(),
        Some(0),
        "{text}\n{}",
        read(&dir.join("logs/camera.out"))
    );
    let s = summary(&dir);
    assert_eq!(s["converged"], true, "{text}");
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    assert!(!text.contains("warning"), "{text}");
    assert!(!text.contains("dropped"), "{text}");
    let steps = s["steps"].as_u64().unwrap();
    // What the camera sent, by its own count; what the stages received, by theirs.
    let (sent, frames_sent) = camera_sent(&dir);
    assert!(
        sent["target_view_features"].as_u64().unwrap() >= 12,
        "{sent}"
    );
    let tensor = s["latency_us"]["tensor"]["count"].as_u64().unwrap();
    let control = s["latency_us"]["control"]["count"].as_u64().unwrap();
    // Every frame up to the end was received and answered; the stop order reaches the camera
    // and the stages at once, so at most the frame in flight is sent but not processed.
    assert!(
        steps <= tensor && tensor <= frames_sent && frames_sent <= tensor + 2,
        "sent {frames_sent}, tensor {tensor}, steps {steps}: {text}"
    );
    assert!(
        steps <= control && control <= tensor,
        "control {control}, tensor {tensor}"
    );
    // Every step's frame is in steps.csv, in order, none missing.
    let csv = read(&dir.join("steps.csv"));
    let seqs: Vec<u64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(seqs, (0..steps).collect::<Vec<_>>());
    assert!(s["latency_us"].get("camera").is_none(), "{s}");
    assert!(read(&dir.join("logs/camera.out")).contains("camera: stopped after"));
    println!(
        "python camera run ({tag}): {steps} steps, {frames_sent} frames sent, final error {} m / {} deg, {:.1} s",
        s["final_error"]["position_m"],
        s["final_error"]["orientation_deg"],
        wall.as_secs_f64()
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
    s
}

// ---------------------------------------------------------------------------------------------
// Images
// ---------------------------------------------------------------------------------------------

/// A PNG the Rust side wrote, read by the Python PNG reader and sent by `ipc.ImageSender`,
/// reaches a Rust `ImageSubscriber` as written: the image services Python opens are the ones
/// Rust opens (else one of them would fail to open), the header is stamped and shaped, the
/// pixels are the file's. What the Python side refuses: a frame of another byte count, a size
/// beyond the contract's limits, a PNG it does not read.
#[test]
fn a_python_image_reaches_rust_as_the_png_holds_it() {
    use trifocal_msgs::image::IMAGE;
    let Some(py) = python() else { return };
    let sandbox = Sandbox::new("pyimgipc");
    let (w, h) = (97u32, 61u32);
    let mut image = trifocal_vision::image::Image::new(w, h).unwrap();
    {
        let mut v = image.view_mut();
        for j in 0..h {
            for (i, px) in v.row_mut(j).iter_mut().enumerate() {
                *px = ((i as u32 * 7 + j * 13 + (i as u32 * j) % 11) % 256) as u8;
            }
        }
    }
    let png = sandbox.out("grey.png");
    trifocal_vision::png::write_png(&image.view(), &png).unwrap();
    let broken = sandbox.out("broken.png");
    std::fs::write(&broken, b"\x89PNG\r\n\x1a\nnot a png at all").unwrap();
    let domain = trifocal_runtime::domain::Domain::new(&sandbox.domain).unwrap();
    {
        let node = domain.node("rust-side").unwrap();
        let images = trifocal_runtime::ipc::ImageSubscriber::new(&node, IMAGE).unwrap();
        let code = format!(
            "import sys\n\
             from trifocal_servo import ipc, png, topics\n\
             node = ipc.open_node(ipc.run_config(domain={domain:?}), 'python-side')\n\
             img = png.read_grey({png:?})\n\
             sender = ipc.ImageSender(node, topics.IMAGE, img.width, img.height)\n\
             print('subscribers', sender.subscribers())\n\
             sender.send(img.pixels, 7, 1234, 101, 2.5)\n\
             for bad in (lambda: sender.send(img.pixels[1:], 8, 1, 101, 0.0),\n\
             \x20           lambda: ipc.ImageSender(node, topics.IMAGE, 4097, 10),\n\
             \x20           lambda: png.read_grey({broken:?})):\n\
             \x20   try:\n\
             \x20       bad()\n\
             \x20       print('accepted')\n\
             \x20   except ValueError as e:\n\
             \x20       print('refused:', e)\n\
             print('sent', flush=True)\n\
             sys.stdin.readline()\n",
            domain = sandbox.domain,
            png = png.display().to_string(),
            broken = broken.display().to_string(),
        );
        // The Python side keeps its publisher until the image is read (a publisher that goes
        // takes its samples with it): it waits on its stdin.
        let mut child = Command::new(&py)
            .args(["-c", &code])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut text = String::new();
        let mut lines = BufReader::new(child.stdout.take().unwrap());
        while !text.ends_with("sent\n") {
            let before = text.len();
            lines.read_line(&mut text).unwrap();
            assert!(text.len() > before, "python exited early: {text}");
        }
        let mut got = Vec::new();
        let n = images
            .drain(|header, pixels| got.push((*header, pixels.to_vec())))
            .unwrap();
        drop(child.stdin.take());
        assert!(child.wait().unwrap().success(), "{text}");
        assert!(text.contains("subscribers 1"), "{text}");
        assert!(!text.contains("accepted"), "{text}");
        assert!(
            text.contains(&format!("{} B for a {w} x {h} image", w * h - 1))
                && text.contains("4097 x 10 px")
                && text.contains("broken.png"),
            "{text}"
        );
        assert_eq!(n, 1, "one image, the refused ones unsent");
        let (header, pixels) = &got[0];
        assert_eq!(
            (header.width, header.height, header.stride, header.format),
            (w, h, w, msgs::image::pixel_format::MONO8)
        );
        assert_eq!(
            (
                header.header.seq,
                header.header.capture_ns,
                header.header.source
            ),
            (7, 1234, 101)
        );
        assert!(
            header.header.publish_ns > 0 && header.time_s == 2.5,
            "{header:?}"
        );
        assert!(
            pixels.as_slice() == image.data(),
            "the pixels are the PNG's"
        );
    }
    let _ = domain.remove_dead_nodes();
    domain.release_if_unused();
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// examples/python/camera.py --images plays a recorded image run as a real camera streams: it
/// reads no pose (`subscribes = []`, realtime), publishes the teach image, then one recorded
/// frame per Ts, and the built-in tracker does the rest. The robot does not move the images, so
/// the run is open loop: judged by the frames the tracker tracked and the run's end, not by
/// convergence.
#[test]
fn a_python_image_camera_plays_a_recording_through_the_tracker() {
    let Some(py) = python() else { return };
    let _one = one_run();
    let sandbox = Sandbox::new("pyimgcam");
    // A short initial move (2 s instead of 10) in both runs, a loose tolerance: the play is
    // open loop.
    let common = [
        "--set",
        "initial_move.speed_mps=0.5",
        "--set",
        "tolerance.position_m=100",
        "--set",
        "tolerance.orientation_deg=90",
    ];
    // The recording: an image run in process, 2 + 10 s at Ts = 0.3 s: 41 frames.
    let record: Vec<&str> = [
        "--in-process",
        "--record-images",
        "--set",
        "camera.output=\"images\"",
        "--set",
        "t_end_s=10",
    ]
    .into_iter()
    .chain(common)
    .collect();
    let started = Instant::now();
    let (status, text) = sandbox.run("l2-hypercatadioptric", "rec", &record);
    assert_eq!(status.code(), Some(0), "{text}");
    let recorded = started.elapsed();
    let recording = sandbox.out("rec").join("recording");
    let frames = read(&recording.join("frames.csv"))
        .lines()
        .filter(|l| l.contains(".png,"))
        .count() as u64;
    assert!(frames >= 40, "{frames} frames recorded");
    assert!(recording.join("teach/target.png").is_file());

    // The play: a realtime run well within the recording: 2 + 3 s of run, after the seconds
    // of the tracker's start (the frames exposed meanwhile are dropped), ~28 frames of 41.
    let camera_py = Path::new(ROOT).join("examples/python/camera.py");
    let camera = format!(
        "services.camera={{ command = [{:?}, {:?}, \"--images\", {:?}], subscribes = [] }}",
        py.display().to_string(),
        camera_py.display().to_string(),
        recording.display().to_string()
    );
    let play: Vec<&str> = [
        "--set",
        "timing.mode=\"realtime\"",
        "--set",
        "camera.output=\"images\"",
        "--set",
        "t_end_s=3",
        "--set",
        &camera,
    ]
    .into_iter()
    .chain(common)
    .collect();
    let started = Instant::now();
    let (status, text) = sandbox.run("l2-hypercatadioptric", "play", &play);
    let played = started.elapsed();
    let dir = sandbox.out("play");
    let camera_log = read(&dir.join("logs/camera.out"));
    let s = summary(&dir);
    // Open loop: the loose tolerance may or may not be met; never a failure.
    assert_eq!(
        s["failure"],
        serde_json::Value::Null,
        "{text}\n{camera_log}"
    );
    assert!(
        status.code() == Some(0) || status.code() == Some(3),
        "{status}: {text}\n{camera_log}"
    );
    let (sent, frames_sent) = camera_sent(&dir);
    assert_eq!(sent["recording_frames"].as_u64().unwrap(), frames, "{sent}");
    assert!(frames_sent <= frames, "{sent}");
    // The tracker tracked the frames after its start, the stages answered them.
    let tracked = s["latency_us"]["tracker"]["count"].as_u64().unwrap_or(0);
    let steps = s["steps"].as_u64().unwrap();
    assert!(
        tracked >= 5 && steps >= 5,
        "tracked {tracked}, steps {steps}: {s}"
    );
    assert!(
        tracked <= frames_sent,
        "tracked {tracked}, sent {frames_sent}"
    );
    assert!(camera_log.contains("camera: stopped after"), "{camera_log}");
    println!(
        "python image camera: {frames} frames recorded in {:.1} s; played {frames_sent}, \
         tracked {tracked}, {steps} steps in {:.1} s ({status})",
        recorded.as_secs_f64(),
        played.as_secs_f64()
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// What the Python camera says it sent (`RUN_DIR/camera_frames.json`), and how many frames:
/// seq from 0 with no gap.
fn camera_sent(dir: &Path) -> (serde_json::Value, u64) {
    let sent: serde_json::Value =
        serde_json::from_str(&read(&dir.join("camera_frames.json"))).unwrap();
    let frames_sent = sent["frames_sent"].as_u64().unwrap();
    assert_eq!(
        sent["last_seq"].as_u64().unwrap() + 1,
        frames_sent,
        "{sent}"
    );
    (sent, frames_sent)
}

// ---------------------------------------------------------------------------------------------
// A recording, read by a generic decoder
// ---------------------------------------------------------------------------------------------

/// run.mcap as tests/python/decode_mcap.py reads it: the `mcap` reader (chunk CRCs checked) and
/// `mcap-ros2-support`'s decoder, from the schema text in the file and nothing of ours; each
/// message also encoded again from that text, to the recorded bytes or not.
fn decode_recording(py: &Path, file: &Path) -> serde_json::Value {
    let script = Path::new(ROOT).join("tests/python/decode_mcap.py");
    let text = python_ok(py, &[script.to_str().unwrap(), file.to_str().unwrap()]);
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// The size of a topic's message in the contract (`None`: an image topic).
fn contract_size(topic: &str) -> Option<usize> {
    fn is<M: Message>(topic: &str) -> Option<usize> {
        (M::TOPIC.name == topic).then(size_of::<M>)
    }
    is::<msgs::FeatureFrame>(topic)
        .or_else(|| is::<msgs::TargetView>(topic))
        .or_else(|| is::<msgs::ReferenceViews>(topic))
        .or_else(|| is::<msgs::TensorEstimate>(topic))
        .or_else(|| is::<msgs::VelocityCommand>(topic))
        .or_else(|| is::<msgs::Odometry>(topic))
        .or_else(|| is::<msgs::GroundTruthPose>(topic))
        .or_else(|| is::<msgs::Telemetry>(topic))
        .or_else(|| is::<msgs::RunControl>(topic))
        .or_else(|| is::<msgs::RunFailure>(topic))
        .or_else(|| is::<msgs::ControlCheckpoint>(topic))
}

/// Every topic the recorder says it wrote (`recording.topics` of summary.json, which the
/// launcher checked against what each process says it sent) is in the file with as many
/// messages, under the ROS 2 name of its type; a message of the contract is the CDR header and
/// the `#[repr(C)]` struct, and each re-encodes from the schema to the bytes recorded (the
/// definition accounts for every byte). Returns the messages decoded, every topic together.
fn check_topics(decoded: &serde_json::Value, recording: &serde_json::Value) -> u64 {
    assert_eq!(recording["complete"], true, "{recording}");
    assert_eq!(recording["lost"], 0, "{recording}");
    assert_eq!(decoded["profile"], "ros2");
    let written = recording["topics"].as_object().unwrap();
    let in_file = decoded["topics"].as_object().unwrap();
    for name in in_file.keys() {
        let short = name
            .strip_prefix('/')
            .unwrap_or_else(|| panic!("topic {name}"));
        assert!(
            written.contains_key(short),
            "{name} is not a topic of the run"
        );
    }
    let mut total = 0;
    for (name, t) in written {
        let n = t["written"].as_u64().unwrap();
        assert_eq!(t["sent"].as_u64(), Some(n), "{name}: {t}");
        let topic = format!("/{name}");
        let counted = decoded["summary_counts"][&topic].as_u64().unwrap_or(0);
        assert_eq!(counted, n, "{topic}: the file's statistics");
        if n == 0 {
            assert!(in_file.get(&topic).is_none(), "{topic}");
            continue;
        }
        let got = &in_file[&topic];
        assert_eq!(got["count"].as_u64(), Some(n), "{topic} decoded: {got}");
        assert_eq!(got["reencoded_equal"].as_u64(), Some(n), "{topic}: {got}");
        assert_eq!(
            (&got["schema_encoding"], &got["message_encoding"]),
            (&"ros2msg".into(), &"cdr".into()),
            "{topic}"
        );
        match contract_size(name) {
            Some(size) => {
                let camel: String = name
                    .split('_')
                    .map(|w| w[..1].to_uppercase() + &w[1..])
                    .collect();
                assert_eq!(got["schema"], format!("trifocal_servo/msg/{camel}"));
                assert_eq!(got["sizes"], serde_json::json!([4 + size]), "{topic}");
            }
            None => assert_eq!(got["schema"], "sensor_msgs/msg/Image", "{topic}"),
        }
        total += n;
    }
    assert_eq!(recording["messages"].as_u64(), Some(total));
    total
}

/// A decoded float: NaN is null in the JSON.
fn float(v: &serde_json::Value) -> f64 {
    if v.is_null() {
        f64::NAN
    } else {
        v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
    }
}

/// A steps.csv cell: empty is NaN (`cell` of common/pipeline/src/output.rs).
fn cell(s: &str) -> f64 {
    if s.is_empty() {
        f64::NAN
    } else {
        s.parse().unwrap_or_else(|e| panic!("{s:?}: {e}"))
    }
}

/// The same f64 (NaN as NaN).
fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// A topic's decoded messages by `header.seq`, one each.
fn by_seq<'a>(
    decoded: &'a serde_json::Value,
    topic: &str,
) -> std::collections::BTreeMap<u64, &'a serde_json::Value> {
    let mut out = std::collections::BTreeMap::new();
    for m in decoded["decoded"][topic].as_array().map_or(&[][..], |a| a) {
        let seq = m["header"]["seq"].as_u64().unwrap();
        assert!(out.insert(seq, m).is_none(), "{topic}: seq {seq} twice");
    }
    out
}

/// Decoded bearings (`[{track_id, bearing}]`): unit vectors, track ids unique.
fn check_bearings(what: &str, features: &serde_json::Value) -> usize {
    let features = features.as_array().unwrap();
    let mut ids = std::collections::BTreeSet::new();
    for f in features {
        let b: Vec<f64> = f["bearing"].as_array().unwrap().iter().map(float).collect();
        let norm = b.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(b.len() == 3 && (norm - 1.0).abs() < 1e-9, "{what}: {f}");
        assert!(ids.insert(f["track_id"].as_u64().unwrap()), "{what}: {f}");
    }
    features.len()
}

/// A lockstep run with the recorder as a process of its own, its run.mcap decoded by a generic
/// ROS 2 decoder from the schemas the file holds: every message the run's processes sent, and
/// per frame the very command, pose and telemetry the launcher saw on its own subscriptions
/// (steps.csv, bit for bit).
#[test]
fn a_generic_ros2_decoder_reads_a_recording_as_the_run_saw_it() {
    let Some(py) = python() else { return };
    let _one = one_run();
    let sandbox = Sandbox::new("pymcap");
    // A 2 s initial move, then 2 s of law at Ts = 0.3 s: ~14 steps.
    let started = Instant::now();
    let (status, text) = sandbox.run(
        "l2-hypercatadioptric",
        "run",
        &[
            "--record",
            "--set",
            "initial_move.speed_mps=0.5",
            "--set",
            "t_end_s=2",
        ],
    );
    let ran = started.elapsed();
    let dir = sandbox.out("run");
    // Far too short to converge: exit 3, no failure.
    assert_eq!(status.code(), Some(3), "{text}");
    let s = summary(&dir);
    assert_eq!(s["mode"], "multi-process", "{s}");
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    let started = Instant::now();
    let d = decode_recording(&py, &dir.join("run.mcap"));
    let decoding = started.elapsed();
    let messages = check_topics(&d, &s["recording"]);
    assert!(
        d["metadata"]
            .as_object()
            .unwrap()
            .contains_key(trifocal_record::RUN_METADATA),
        "{}",
        d["metadata"]
    );

    // steps.csv, as the launcher wrote it from its own subscriptions.
    let csv = read(&dir.join("steps.csv"));
    let mut lines = csv.lines();
    let columns: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<std::collections::HashMap<&str, &str>> = lines
        .map(|l| columns.iter().copied().zip(l.split(',')).collect())
        .collect();
    let steps = s["steps"].as_u64().unwrap();
    assert_eq!(rows.len() as u64, steps);
    assert!(steps >= 10, "{steps} steps");

    let commands = by_seq(&d, "/velocity_command");
    let poses = by_seq(&d, "/ground_truth_pose");
    let telemetry = by_seq(&d, "/telemetry");
    let frames = by_seq(&d, "/feature_frame");
    let estimates = by_seq(&d, "/tensor_estimate");
    // Lockstep: every frame from 0, none skipped, each answered.
    for (topic, seqs) in [
        ("/velocity_command", commands.keys()),
        ("/ground_truth_pose", poses.keys()),
        ("/telemetry", telemetry.keys()),
        ("/feature_frame", frames.keys()),
        ("/tensor_estimate", estimates.keys()),
    ] {
        let seqs: Vec<u64> = seqs.copied().collect();
        assert_eq!(seqs, (0..seqs.len() as u64).collect::<Vec<_>>(), "{topic}");
        assert!(
            seqs.len() as u64 >= steps,
            "{topic}: {} for {steps} steps",
            seqs.len()
        );
    }
    for row in &rows {
        let seq: u64 = row["seq"].parse().unwrap();
        let (c, p, t, f) = (commands[&seq], poses[&seq], telemetry[&seq], frames[&seq]);
        let pairs = [
            ("v_mps", float(&c["v_mps"]), row["v_mps"]),
            ("w_dps", float(&c["w_radps"]).to_degrees(), row["w_dps"]),
            ("x_m", float(&p["x_m"]), row["x_m"]),
            ("y_m", float(&p["y_m"]), row["y_m"]),
            ("phi_deg", float(&p["phi_rad"]).to_degrees(), row["phi_deg"]),
            ("t_s", float(&t["t_s"]), row["t_s"]),
            ("xi1", float(&t["xi1"]), row["xi1"]),
            ("xi2", float(&t["xi2"]), row["xi2"]),
            ("xi1d", float(&t["xi1d"]), row["xi1d"]),
            ("xi2d", float(&t["xi2d"]), row["xi2d"]),
            ("psi_deg", float(&t["psi_rad"]).to_degrees(), row["psi_deg"]),
        ];
        for (name, got, want) in pairs {
            assert!(
                same(got, cell(want)),
                "frame {seq} {name}: decoded {got}, steps.csv {want:?}"
            );
        }
        let phase = t["phase"].as_u64().unwrap() as u32;
        assert_eq!(msgs::phase::label(phase), Some(row["phase"]), "frame {seq}");
        let used = t["features_used"].as_u64().unwrap();
        assert_eq!(used.to_string(), row["features_used"], "frame {seq}");
        assert!(
            used <= f["len"].as_u64().unwrap(),
            "frame {seq}: {used} of {f}"
        );
    }
    // Every phase a valid code, every frame's bearings unit vectors of distinct tracks in a
    // fixed array of MAX_FEATURES slots.
    for (seq, t) in &telemetry {
        let phase = t["phase"].as_u64().unwrap() as u32;
        assert!(msgs::phase::label(phase).is_some(), "frame {seq}: {t}");
    }
    for (seq, f) in &frames {
        assert_eq!(f["slots"], msgs::MAX_FEATURES, "frame {seq}");
        let n = check_bearings(&format!("frame {seq}"), &f["features"]);
        assert_eq!(f["len"].as_u64(), Some(n as u64));
        assert!(n >= 12, "frame {seq}: {n} features");
    }
    for (seq, e) in &estimates {
        assert_eq!(e["tensor_len"], 27, "estimate {seq}");
    }
    let views = &d["decoded"]["/reference_views"].as_array().unwrap();
    assert!(!views.is_empty());
    for v in views.iter() {
        let target = check_bearings("reference target", &v["target"]);
        let initial = check_bearings("reference initial", &v["initial"]);
        assert!(target >= 12 && initial >= 12, "{v}");
    }
    let orders = d["decoded"]["/run_control"].as_array().unwrap();
    assert!(!orders.is_empty());
    assert!(
        orders
            .iter()
            .all(|o| o["command"] == msgs::run_command::START),
        "{orders:?}"
    );
    println!(
        "recording decoded by mcap-ros2-support: {messages} messages of {steps} steps, run in \
         {:.1} s, decoded in {:.1} s",
        ran.as_secs_f64(),
        decoding.as_secs_f64()
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// An image run's recording: `/image` and `/target_image` decode as the standard
/// `sensor_msgs/msg/Image`, mono8 at the scenario camera's size, one row of `step` bytes per
/// line, and hold the pixels the camera saved on its own path (`--record-images`: the frames
/// as PNG, the teach image as `teach/target.png`).
#[test]
fn a_generic_ros2_decoder_reads_the_images_of_a_recording() {
    let Some(py) = python() else { return };
    let _one = one_run();
    let sandbox = Sandbox::new("pymcapimg");
    // A 2 s initial move, 1 s of law: 11 steps, a dozen frames.
    let started = Instant::now();
    let (status, text) = sandbox.run(
        "l2-hypercatadioptric",
        "run",
        &[
            "--record",
            "--record-images",
            "--set",
            "camera.output=\"images\"",
            "--set",
            "initial_move.speed_mps=0.5",
            "--set",
            "t_end_s=1",
        ],
    );
    let ran = started.elapsed();
    let dir = sandbox.out("run");
    assert_eq!(status.code(), Some(3), "{text}");
    let s = summary(&dir);
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    let pixels = sandbox.out("pixels");
    std::fs::create_dir_all(&pixels).unwrap();
    let script = Path::new(ROOT).join("tests/python/decode_mcap.py");
    let text = python_ok(
        &py,
        &[
            script.to_str().unwrap(),
            dir.join("run.mcap").to_str().unwrap(),
            "--images",
            pixels.to_str().unwrap(),
        ],
    );
    let d: serde_json::Value = serde_json::from_str(&text).unwrap();
    check_topics(&d, &s["recording"]);

    let scenario: toml::Value = toml::from_str(&read(&scenario("l2-hypercatadioptric"))).unwrap();
    let camera = &scenario["camera"];
    let (w, h) = (
        camera["width"].as_integer().unwrap() as u64,
        camera["height"].as_integer().unwrap() as u64,
    );
    let recording = dir.join("recording");
    let mut compared = 0;
    for (topic, expect) in [("/image", 2), ("/target_image", 1)] {
        let images = d["decoded"][topic].as_array().unwrap();
        assert!(images.len() >= expect, "{topic}: {} images", images.len());
        for (i, m) in images.iter().enumerate() {
            assert_eq!(
                (&m["encoding"], &m["is_bigendian"], &m["frame_id"]),
                (&"mono8".into(), &0.into(), &"camera".into()),
                "{topic}: {m}"
            );
            assert_eq!(
                (m["width"].as_u64(), m["height"].as_u64()),
                (Some(w), Some(h))
            );
            let step = m["step"].as_u64().unwrap();
            assert!(step >= w, "{m}");
            assert_eq!(m["data_len"].as_u64(), Some(step * h), "{topic}: {m}");
            // The pixels, against the PNG the camera wrote: frame n is recording/n.png.
            let seq = m["sequence"].as_u64().unwrap();
            let png = match topic {
                "/image" => {
                    assert_eq!(seq, i as u64, "{topic}: frames in order from 0");
                    recording.join(format!("{seq:06}.png"))
                }
                _ => recording.join("teach/target.png"),
            };
            let want = trifocal_vision::png::read_png(&png).unwrap();
            let got = std::fs::read(pixels.join(format!("{}-{seq:06}.gray", &topic[1..]))).unwrap();
            assert_eq!((want.width() as u64, want.height() as u64), (w, h));
            for (j, row) in want.data().chunks_exact(w as usize).enumerate() {
                let at = j * step as usize;
                assert!(
                    &got[at..at + w as usize] == row,
                    "{topic} {seq}: row {j} is not {}'s",
                    png.display()
                );
            }
            compared += 1;
        }
    }
    println!(
        "images decoded by mcap-ros2-support: {compared} compared with their PNG, run in {:.1} s",
        ran.as_secs_f64()
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}
