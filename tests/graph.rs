//! The process graph as data: processes that are not the built-in ones join a run through the
//! scenario alone. This test binary is its own foreign process (`harness = false`): run by the
//! launcher with `TRIFOCAL_TEST_ROLE` set, it plays
//! - `camera`: a camera written from docs/CONTRACT.md with iceoryx2 and the message types only
//!   (none of the project's ports, domains or harnesses): it loads the run's iceoryx2 config
//!   from the run directory, subscribes to `GroundTruthPose` and renders frame n from pose n;
//! - `image-camera`: a camera that publishes images only (the built-in tracker finds the
//!   features), also from the contract alone, with two broken images on purpose;
//! - `observer`: a fifth process that subscribes to the telemetry and, when stopped, writes
//!   what it saw into the run directory.
//!
//! Without the variable it is the test driver: each check below runs the launcher with such a
//! scenario (`cargo test --test graph [FILTER]`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use trifocal_msgs::{self as msgs, Header, Message, Topic, event_id, monotonic_ns};

mod support;
use support::{Sandbox, read, short_realtime_run, summary};

const ROLE: &str = "TRIFOCAL_TEST_ROLE";

fn main() -> std::process::ExitCode {
    if let Ok(role) = std::env::var(ROLE) {
        // iceoryx2 installs its SIGTERM / SIGINT handler on first use: install it now, or a
        // stop order that comes before the first look at the flag kills the process.
        let _ = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
        let result = match role.as_str() {
            "camera" => camera(),
            "image-camera" => image_camera(),
            "observer" => observer(),
            other => Err(format!("unknown role {other}").into()),
        };
        return match result {
            Ok(()) => std::process::ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("{role}: {e}");
                std::process::ExitCode::FAILURE
            }
        };
    }
    driver()
}

// ---------------------------------------------------------------------------------------------
// The driver
// ---------------------------------------------------------------------------------------------

type Check = fn();

const CHECKS: [(&str, Check); 5] = [
    (
        "a_fifth_process_declared_in_the_scenario_joins_the_run",
        a_fifth_process_declared_in_the_scenario_joins_the_run,
    ),
    (
        "a_foreign_camera_on_ground_truth_runs_in_lockstep_as_the_synthetic_one",
        a_foreign_camera_on_ground_truth_runs_in_lockstep_as_the_synthetic_one,
    ),
    (
        "a_foreign_camera_gets_pose_0_in_realtime",
        a_foreign_camera_gets_pose_0_in_realtime,
    ),
    (
        "lockstep_with_a_camera_that_reads_no_pose_is_refused",
        lockstep_with_a_camera_that_reads_no_pose_is_refused,
    ),
    (
        "a_foreign_camera_that_publishes_images_drives_the_run_through_the_tracker",
        a_foreign_camera_that_publishes_images_drives_the_run_through_the_tracker,
    ),
];

/// Runs the checks whose names contain one of the command line's filters (all without one),
/// as libtest would: `--list` lists them, `--ignored` runs none (there are none).
fn driver() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--list") {
        for (name, _) in CHECKS {
            println!("{name}: test");
        }
        return std::process::ExitCode::SUCCESS;
    }
    let filters: Vec<&str> = args
        .iter()
        .map(String::as_str)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let ignored_only = args.iter().any(|a| a == "--ignored");
    let chosen: Vec<_> = CHECKS
        .iter()
        .filter(|(name, _)| {
            !ignored_only && (filters.is_empty() || filters.iter().any(|f| name.contains(f)))
        })
        .collect();
    println!("\nrunning {} tests", chosen.len());
    let mut failed = Vec::new();
    for (name, check) in &chosen {
        match std::panic::catch_unwind(check) {
            Ok(()) => println!("test {name} ... ok"),
            Err(_) => {
                println!("test {name} ... FAILED");
                failed.push(*name);
            }
        }
    }
    println!(
        "\ntest result: {}. {} passed; {} failed; 0 ignored\n",
        if failed.is_empty() { "ok" } else { "FAILED" },
        chosen.len() - failed.len(),
        failed.len()
    );
    if failed.is_empty() {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}

/// `--set services.<name>={ command = [this binary], env = { TRIFOCAL_TEST_ROLE = role }, ... }`.
fn declare(name: &str, role: &str, extra: &str) -> String {
    let exe = std::env::current_exe().unwrap();
    format!(
        "services.{name}={{ command = [{:?}], env = {{ {ROLE} = {role:?} }}{extra} }}",
        exe.display().to_string()
    )
}

fn a_fifth_process_declared_in_the_scenario_joins_the_run() {
    let sandbox = Sandbox::new("fifth");
    // Started through a shell that leaves a helper of its own running: the launcher stops the
    // process's whole group.
    let exe = std::env::current_exe().unwrap().display().to_string();
    let observer = format!(
        "services.observer={{ command = [\"sh\", \"-c\", {:?}, {exe:?}], env = {{ {ROLE} = \"observer\" }}, subscribes = [\"telemetry\"] }}",
        format!("sleep {HELPER_SLEEP} >/dev/null 2>&1 & exec \"$0\" \"$@\"")
    );
    let (status, text) = sandbox.run("l2-hypercatadioptric", "run", &["--set", &observer]);
    assert_eq!(status.code(), Some(0), "{text}");
    let dir = sandbox.out("run");
    let s = summary(&dir);
    assert_eq!(s["converged"], true, "{text}");
    // It ran the whole run: the launcher waited for its subscription before the start, and
    // stopped it (exit 0 after SIGTERM) at the end.
    let steps = s["steps"].as_u64().unwrap();
    // Every step's telemetry, none lost (lockstep may go on a frame or two past the last step
    // before the processes are stopped).
    let seen = read(&dir.join("observer.txt"));
    let counts: Vec<u64> = seen
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    let [count, first, last] = counts[..] else {
        panic!("observer.txt: {seen}");
    };
    assert!(count >= steps && first == 0 && last + 1 == count, "{seen}");
    assert!(
        s["cpu"]["per_process_s"]["observer"].as_f64().is_some(),
        "{s}"
    );
    // Its standard output is kept; a process of the user's own owes no latency file.
    assert!(read(&dir.join("logs/observer.out")).contains("observer: stopped"));
    assert!(!text.contains("warning"), "{text}");
    assert!(s["latency_us"].get("observer").is_none());
    let start = std::time::Instant::now();
    while !helpers_left().is_empty() {
        if start.elapsed() > Duration::from_secs(5) {
            for pid in helpers_left() {
                // SAFETY: kill(2) on the helper this test started.
                unsafe { libc::kill(pid, libc::SIGKILL) };
            }
            panic!("the observer's helper outlived the run");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    for stage in ["camera", "tensor", "control", "plant"] {
        assert!(s["latency_us"][stage]["count"].as_u64().unwrap() >= steps);
    }
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// How long the observer's helper would sleep: the number finds it among the processes.
const HELPER_SLEEP: u32 = 3217;

/// Pids of the processes `sleep HELPER_SLEEP` still running.
fn helpers_left() -> Vec<libc::pid_t> {
    let wanted = format!("sleep\0{HELPER_SLEEP}\0");
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter(|e| std::fs::read(e.path().join("cmdline")).is_ok_and(|c| c == wanted.as_bytes()))
        .filter_map(|e| e.file_name().to_str()?.parse().ok())
        .collect()
}

fn a_foreign_camera_on_ground_truth_runs_in_lockstep_as_the_synthetic_one() {
    let sandbox = Sandbox::new("fcam");
    // The built-in camera's topics (ground_truth_pose included) are the default of
    // [services.camera], whatever its command.
    let camera = declare("camera", "camera", "");
    let (status, text) = sandbox.run("l2-hypercatadioptric", "foreign", &["--set", &camera]);
    assert_eq!(status.code(), Some(0), "{text}");
    let (status, text) = sandbox.run("l2-hypercatadioptric", "in-process", &["--in-process"]);
    assert_eq!(status.code(), Some(0), "{text}");
    let foreign = read(&sandbox.out("foreign").join("steps.csv"));
    assert_eq!(
        foreign,
        read(&sandbox.out("in-process").join("steps.csv")),
        "a lockstep run with the foreign camera differs from the in-process run"
    );
    let s = summary(&sandbox.out("foreign"));
    assert_eq!(s["converged"], true);
    assert!(s["latency_us"].get("camera").is_none(), "{s}");
    assert!(!text.contains("warning"), "{text}");
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

fn a_foreign_camera_gets_pose_0_in_realtime() {
    let sandbox = Sandbox::new("fcamrt");
    let camera = declare("camera", "camera", "");
    // Frame 0 needs pose 0: the launcher waited for the camera's subscription.
    short_realtime_run(&sandbox, &["--set", &camera]);
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

fn lockstep_with_a_camera_that_reads_no_pose_is_refused() {
    let sandbox = Sandbox::new("nopose");
    let camera = declare("camera", "camera", ", subscribes = []");
    let (status, text) = sandbox.run("l2-hypercatadioptric", "run", &["--set", &camera]);
    assert_eq!(status.code(), Some(2), "{text}");
    assert!(
        text.contains("timing.mode = \"lockstep\" needs a camera woken by the plant")
            && text.contains("set timing.mode = \"realtime\""),
        "{text}"
    );
    assert!(!sandbox.out("run").join("summary.json").exists());
}

/// The frames the image camera breaks: one whose header announces more bytes than the sample
/// carries (a truncated slice), one of another size than the scenario's camera.
const TRUNCATED_FRAME: u64 = 4;
const WRONG_SIZE_FRAME: u64 = 6;

/// A real camera only publishes images: the tracker does the rest. The two broken images are
/// counted and skipped frames, not a crash; the run goes on and converges.
fn a_foreign_camera_that_publishes_images_drives_the_run_through_the_tracker() {
    let sandbox = Sandbox::new("icam");
    let camera = declare("camera", "image-camera", "");
    let (status, text) = sandbox.run(
        "l2-hypercatadioptric",
        "run",
        &[
            "--set",
            "camera.output=images",
            "--set",
            &camera,
            // A short run (images cost ~0.1 s a frame in a debug build): the tracker's part.
            "--set",
            "t_end_s=6",
            "--set",
            "tolerance.position_m=100",
            "--set",
            "tolerance.orientation_deg=90",
        ],
    );
    assert_eq!(status.code(), Some(0), "{text}");
    assert!(
        text.contains("note: 2 invalid frames were counted and skipped"),
        "{text}"
    );
    let steps = read(&sandbox.out("run").join("steps.csv"));
    for seq in [TRUNCATED_FRAME, WRONG_SIZE_FRAME] {
        let row = steps
            .lines()
            .find(|l| l.starts_with(&format!("{seq},")))
            .unwrap_or_else(|| panic!("no step {seq}:\n{steps}"));
        assert!(row.contains("skipped"), "frame {seq}: {row}");
    }
    let log = read(&sandbox.out("run").join("logs/tracker.jsonl"));
    assert!(
        log.contains("image skipped: the image needs 480000 B, the sample carries 1000"),
        "{log}"
    );
    assert!(log.contains("\"skipped\":2"), "{log}");
    let s = summary(&sandbox.out("run"));
    assert!(s["latency_us"].get("tracker").is_some(), "{s}");
    assert!(s["latency_us"].get("camera").is_none(), "{s}");
    for png in ["image_target.png", "tracks_initial.png", "tracks_last.png"] {
        assert!(sandbox.out("run").join(png).exists(), "{png}");
    }
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

// ---------------------------------------------------------------------------------------------
// The roles: written from docs/CONTRACT.md, with iceoryx2 and the message types alone
// ---------------------------------------------------------------------------------------------

type Error = Box<dyn std::error::Error>;

/// `--run-dir DIR` of the launcher's arguments.
fn run_dir() -> Result<PathBuf, Error> {
    let args: Vec<String> = std::env::args().collect();
    let i = args
        .iter()
        .position(|a| a == "--run-dir")
        .ok_or("no --run-dir")?;
    Ok(PathBuf::from(args.get(i + 1).ok_or("no --run-dir value")?))
}

/// A node in the run's domain: the launcher writes its iceoryx2 config into the run directory.
fn node(run_dir: &Path, name: &str) -> Result<Node<ipc::Service>, Error> {
    let path = run_dir.join("config/iceoryx2.toml");
    let config = Config::from_file(&FilePath::new(path.to_string_lossy().as_bytes())?)
        .map_err(|e| format!("{e:?}"))?;
    Ok(NodeBuilder::new()
        .name(&NodeName::new(name)?)
        .config(&config)
        .create::<ipc::Service>()
        .map_err(|e| format!("{e:?}"))?)
}

/// The topic with the contract's settings (CONTRACT.md, "Topics and settings").
fn topic<M: Message>(
    node: &Node<ipc::Service>,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, M, ()>,
    Error,
> {
    let t: Topic = M::TOPIC;
    Ok(node
        .service_builder(&ServiceName::new(t.service)?)
        .publish_subscribe::<M>()
        .history_size(t.history)
        .subscriber_max_buffer_size(t.buffer)
        .max_publishers(t.max_publishers)
        .max_subscribers(t.max_subscribers)
        .open_or_create()
        .map_err(|e| format!("{e:?}"))?)
}

fn event(
    node: &Node<ipc::Service>,
    t: Topic,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, Error> {
    Ok(node
        .service_builder(&ServiceName::new(t.event)?)
        .event()
        .open_or_create()
        .map_err(|e| format!("{e:?}"))?)
}

/// The plant's ground-truth poses: a listener on their event, then the subscriber (buffer 4).
#[allow(clippy::type_complexity)]
fn pose_subscription(
    node: &Node<ipc::Service>,
) -> Result<
    (
        iceoryx2::port::listener::Listener<ipc::Service>,
        iceoryx2::port::subscriber::Subscriber<ipc::Service, msgs::GroundTruthPose, ()>,
    ),
    Error,
> {
    let listener = event(node, msgs::GroundTruthPose::TOPIC)?
        .listener_builder()
        .create()?;
    let subscriber = topic::<msgs::GroundTruthPose>(node)?
        .subscriber_builder()
        .buffer_size(4)
        .create()?;
    Ok((listener, subscriber))
}

/// Waits for a notification, or returns `false` on SIGTERM / SIGINT.
fn wait(listener: &iceoryx2::port::listener::Listener<ipc::Service>) -> Result<bool, Error> {
    loop {
        match listener.timed_wait(|_| {}, Duration::from_millis(200)) {
            Ok(n) if n > 0 => return Ok(true),
            Ok(_) | Err(_) => {
                if iceoryx2_bb_posix::signal::SignalHandler::termination_requested() {
                    return Ok(false);
                }
            }
        }
    }
}

/// The camera: target view once, then frame n for the plant's pose n (lockstep), or for the
/// latest pose at every tick of Ts (realtime).
fn camera() -> Result<(), Error> {
    let dir = run_dir()?;
    let scenario = trifocal_pipeline::scenario::Scenario::load(&dir.join("scenario.toml"))?;
    let realtime = scenario.timing.mode == trifocal_pipeline::scenario::TimingMode::Realtime;
    let ts = scenario.timing.period_s;
    let mut render = trifocal_pipeline::camera::SyntheticCamera::new(
        &scenario,
        trifocal_geometry::camera::Camera::new(&scenario.camera)?,
    );
    let source = msgs::source::CAMERA_BASE + 1;
    let node = node(&dir, "foreign-camera")?;
    let frames = topic::<msgs::FeatureFrame>(&node)?
        .publisher_builder()
        .create()?;
    let frames_event = event(&node, msgs::FeatureFrame::TOPIC)?
        .notifier_builder()
        .create()?;
    let target = topic::<msgs::TargetView>(&node)?
        .publisher_builder()
        .create()?;
    let target_event = event(&node, msgs::TargetView::TOPIC)?
        .notifier_builder()
        .create()?;
    let (poses_listener, poses) = pose_subscription(&node)?;
    let sent = EventId::new(event_id::SENT);
    let send = |m: msgs::FeatureFrame| -> Result<(), Error> {
        let mut sample = frames.loan_uninit()?;
        let out = msgs::FeatureFrame::zero_in_place(sample.payload_mut());
        *out = m;
        out.header.stamp_publish();
        unsafe { sample.assume_init() }.send()?;
        frames_event.notify_with_custom_event_id(sent)?;
        Ok(())
    };
    let to_msg = |f: &trifocal_pipeline::frame::FeatureFrame, capture_ns: u64| {
        let mut m = msgs::FeatureFrame::zeroed();
        m.header = Header::new(f.seq, capture_ns, source);
        m.time_s = f.time_s;
        for p in f.features() {
            m.push(msgs::Feature::new(
                p.track_id,
                p.pixel.to_array(),
                p.bearing.to_array(),
            ));
        }
        m
    };

    // The target view, once.
    let mut view = trifocal_pipeline::frame::FeatureFrame::new(0, 0.0);
    render.render_target(&mut view);
    let mut sample = target.loan_uninit()?;
    let out = msgs::TargetView::zero_in_place(sample.payload_mut());
    out.header = Header::new(0, monotonic_ns(), source);
    for p in view.features() {
        out.push(msgs::Feature::new(
            p.track_id,
            p.pixel.to_array(),
            p.bearing.to_array(),
        ));
    }
    out.header.stamp_publish();
    unsafe { sample.assume_init() }.send()?;
    target_event.notify_with_custom_event_id(sent)?;

    let mut frame = trifocal_pipeline::frame::FeatureFrame::new(0, 0.0);
    let mut next = 0u64;
    let mut latest: Option<msgs::GroundTruthPose> = None;
    let mut first_ns = None;
    let mut tick: Option<std::time::Instant> = None;
    loop {
        // Realtime: tick every Ts once the plant has started, on a fixed schedule (a plain
        // sleep of Ts would fall behind by each frame's own time); lockstep: woken by each pose.
        let woke = if realtime && latest.is_some() {
            let due = tick.expect("set at frame 0") + Duration::from_secs_f64(ts);
            tick = Some(due);
            std::thread::sleep(due.saturating_duration_since(std::time::Instant::now()));
            !iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
        } else {
            wait(&poses_listener)?
        };
        if !woke {
            break;
        }
        target.update_connections()?;
        poses_listener.try_wait(|_| {})?;
        while let Some(p) = poses.receive()? {
            let p = *p.payload();
            latest = Some(p);
            if !realtime && p.header.seq == next {
                let pose = trifocal_geometry::tensor::PlanarPose::new(p.x_m, p.y_m, p.phi_rad);
                render.render(pose, next, next as f64 * ts, &mut frame);
                send(to_msg(&frame, monotonic_ns()))?;
                next += 1;
            }
        }
        if let (true, Some(p)) = (realtime, latest) {
            let now = monotonic_ns();
            let t0 = *first_ns.get_or_insert(now);
            tick.get_or_insert_with(std::time::Instant::now);
            // The pose at the exposure: the latest moved on with its command.
            let pose = trifocal_control::integrate(
                trifocal_geometry::tensor::PlanarPose::new(p.x_m, p.y_m, p.phi_rad),
                p.v_mps,
                p.w_radps,
                now.saturating_sub(p.header.capture_ns) as f64 * 1e-9,
            );
            render.render(pose, next, (now - t0) as f64 * 1e-9, &mut frame);
            send(to_msg(&frame, now))?;
            next += 1;
        }
    }
    println!("camera: stopped after {next} frames");
    Ok(())
}

/// An image topic with the contract's settings: a `[u8]` slice with an `ImageHeader`.
fn image_topic(
    node: &Node<ipc::Service>,
    t: Topic,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        [u8],
        msgs::ImageHeader,
    >,
    Error,
> {
    Ok(node
        .service_builder(&ServiceName::new(t.service)?)
        .publish_subscribe::<[u8]>()
        .user_header::<msgs::ImageHeader>()
        .history_size(t.history)
        .subscriber_max_buffer_size(t.buffer)
        .max_publishers(t.max_publishers)
        .max_subscribers(t.max_subscribers)
        .open_or_create()
        .map_err(|e| format!("{e:?}"))?)
}

/// The image camera (lockstep): the teach image once, then image n for the plant's pose n,
/// rendered by the project's renderer but published with iceoryx2 alone. Frames
/// `TRUNCATED_FRAME` and `WRONG_SIZE_FRAME` are broken on purpose.
fn image_camera() -> Result<(), Error> {
    use trifocal_msgs::image::{IMAGE, TARGET_IMAGE};
    let dir = run_dir()?;
    let scenario = trifocal_pipeline::scenario::Scenario::load(&dir.join("scenario.toml"))?;
    let ts = scenario.timing.period_s;
    let model = trifocal_geometry::camera::Camera::new(&scenario.camera)?;
    let (width, height) = (model.width(), model.height());
    let mut render = trifocal_pipeline::image_camera::ImageCamera::new(&scenario, model)?;
    let mut image = trifocal_vision::image::Image::new(width, height)?;
    let source = msgs::source::CAMERA_BASE + 2;
    let node = node(&dir, "foreign-image-camera")?;
    let len = (width * height) as usize;
    let frames = image_topic(&node, IMAGE)?
        .publisher_builder()
        .initial_max_slice_len(len)
        .create()?;
    let frames_event = event(&node, IMAGE)?.notifier_builder().create()?;
    let target = image_topic(&node, TARGET_IMAGE)?
        .publisher_builder()
        .initial_max_slice_len(len)
        .create()?;
    let target_event = event(&node, TARGET_IMAGE)?.notifier_builder().create()?;
    let (poses_listener, poses) = pose_subscription(&node)?;
    let sent = EventId::new(event_id::SENT);
    // One image: its pixels copied into a loaned slice of `bytes.len()`, the header as given.
    type ImagePublisher =
        iceoryx2::port::publisher::Publisher<ipc::Service, [u8], msgs::ImageHeader>;
    let send = |publisher: &ImagePublisher,
                notifier: &iceoryx2::port::notifier::Notifier<ipc::Service>,
                mut header: msgs::ImageHeader,
                bytes: &[u8]|
     -> Result<(), Error> {
        let mut sample = publisher.loan_slice_uninit(bytes.len())?;
        header.header.stamp_publish();
        *sample.user_header_mut() = header;
        sample.write_from_slice(bytes).send()?;
        notifier.notify_with_custom_event_id(sent)?;
        Ok(())
    };

    render.render_target(&mut image.view_mut())?;
    let teach =
        msgs::ImageHeader::mono8(Header::new(0, monotonic_ns(), source), 0.0, width, height);
    send(&target, &target_event, teach, image.data())?;

    let small = trifocal_vision::image::Image::new(width / 2, height / 2)?;
    let mut next = 0u64;
    while wait(&poses_listener)? {
        target.update_connections()?;
        poses_listener.try_wait(|_| {})?;
        while let Some(p) = poses.receive()? {
            let p = *p.payload();
            if p.header.seq != next {
                continue;
            }
            let pose = trifocal_geometry::tensor::PlanarPose::new(p.x_m, p.y_m, p.phi_rad);
            render.render(pose, next, next as f64 * ts, &mut image.view_mut())?;
            let header = Header::new(next, monotonic_ns(), source);
            let header = msgs::ImageHeader::mono8(header, next as f64 * ts, width, height);
            match next {
                // The header announces the whole image; the slice holds 1000 bytes.
                TRUNCATED_FRAME => send(&frames, &frames_event, header, &image.data()[..1000])?,
                WRONG_SIZE_FRAME => {
                    let header = msgs::ImageHeader::mono8(
                        header.header,
                        header.time_s,
                        small.width(),
                        small.height(),
                    );
                    send(&frames, &frames_event, header, small.data())?
                }
                _ => send(&frames, &frames_event, header, image.data())?,
            }
            next += 1;
        }
    }
    println!("image camera: stopped after {next} frames");
    Ok(())
}

/// The fifth process: counts the telemetry it is woken by.
fn observer() -> Result<(), Error> {
    let dir = run_dir()?;
    let node = node(&dir, "observer")?;
    let listener = event(&node, msgs::Telemetry::TOPIC)?
        .listener_builder()
        .create()?;
    let telemetry = topic::<msgs::Telemetry>(&node)?
        .subscriber_builder()
        .buffer_size(msgs::Telemetry::TOPIC.buffer)
        .create()?;
    let (mut count, mut first, mut last) = (0u64, None, 0u64);
    while wait(&listener)? {
        listener.try_wait(|_| {})?;
        while let Some(s) = telemetry.receive()? {
            count += 1;
            first.get_or_insert(s.header.seq);
            last = s.header.seq;
        }
    }
    std::fs::write(
        dir.join("observer.txt"),
        format!(
            "telemetry {count} first {} last {last}\n",
            first.unwrap_or(0)
        ),
    )?;
    println!("observer: stopped after {count} telemetry samples");
    Ok(())
}
