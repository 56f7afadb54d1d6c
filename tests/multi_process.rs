//! The multi-process pipeline end to end, as a user runs it: `trifocal-servo run` spawning the
//! four services over iceoryx2. Every test uses a domain of its own (so tests in parallel never
//! see each other), has a watchdog, and checks that nothing of its domain is left in shared
//! memory afterwards.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod support;
use support::{
    Sandbox, WATCHDOG, finish, read, scenario, service_pid, short_realtime_run, summary,
};

/// Waits until the run writing into `sandbox.out(out)` has sent the telemetry of frame `seq`
/// (what the launcher records as a step): a real sign that the run is under way, where a
/// sleep would only guess. The test's subscriber joins once the plant has logged the start,
/// so that it never counts in the launcher's start condition, and leaves at once.
fn wait_for_step(sandbox: &Sandbox, out: &str, seq: u64) {
    let log = sandbox.out(out).join("logs/plant.jsonl");
    let start = Instant::now();
    while !std::fs::read_to_string(&log).is_ok_and(|l| l.contains("\"message\":\"start\"")) {
        assert!(
            start.elapsed() < WATCHDOG,
            "the plant never started ({})",
            log.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let domain = trifocal_runtime::domain::Domain::new(&sandbox.domain).unwrap();
    let node = domain.node("test-watch").unwrap();
    let telemetry =
        trifocal_runtime::ipc::Subscriber::<trifocal_msgs::Telemetry>::polled(&node, 16).unwrap();
    let mut latest = 0;
    while latest < seq {
        telemetry
            .drain(|m| latest = latest.max(m.header.seq))
            .unwrap();
        assert!(
            start.elapsed() < WATCHDOG,
            "no telemetry of frame {seq} (latest {latest})"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

const REALTIME: [&str; 6] = [
    "--set",
    "timing.mode=\"realtime\"",
    "--set",
    "timing.period_s=0.02",
    "--set",
    "t_end_s=30",
];

#[test]
fn lockstep_reproduces_the_in_process_run_exactly() {
    let sandbox = Sandbox::new("repro");
    // One camera model per start, so all three models cross the process boundary; and a start
    // beside the target, whose approach phases cross it too.
    let beside: &[&str] = &["--set", "start=[10, 0, 0]"];
    // The pose filter predicts with the plant's odometry messages.
    let filtered: &[&str] = &["--set", "estimator.kind=\"ekf\""];
    for (name, label, extra) in [
        ("l1-perspective", "l1-perspective", &[][..]),
        ("l2-hypercatadioptric", "l2-hypercatadioptric", &[]),
        ("l3-paracatadioptric", "l3-paracatadioptric", &[]),
        ("l2-hypercatadioptric", "beside", beside),
        ("l3-hypercatadioptric", "filtered", filtered),
    ] {
        let (status, text) = sandbox.run(name, label, extra);
        let in_process = format!("{label}-in-process");
        let in_args: Vec<&str> = extra.iter().copied().chain(["--in-process"]).collect();
        let (in_status, in_text) = sandbox.run(name, &in_process, &in_args);
        assert_eq!(in_status.code(), Some(0), "{label} in process: {in_text}");
        assert_eq!(status.code(), Some(0), "{label}: {text}");
        let multi = read(&sandbox.out(label).join("steps.csv"));
        assert_eq!(
            multi,
            read(&sandbox.out(&in_process).join("steps.csv")),
            "{label}: the multi-process steps.csv differs"
        );
        assert_eq!(
            multi.contains(",approach-go\n") && multi.contains(",approach-turn\n"),
            label == "beside",
            "{label}: approach phases"
        );
        let name = label;
        assert!(multi.lines().count() > 300);
        let s = summary(&sandbox.out(name));
        assert_eq!(s["mode"], "multi-process");
        assert_eq!(s["converged"], true);
        assert_eq!(
            s["virtual_target"],
            summary(&sandbox.out(&in_process))["virtual_target"]
        );
        // Every frame's end-to-end latency after frame 0 (the start) was measured at the plant.
        let steps = s["steps"].as_u64().unwrap();
        assert!(s["latency_us"]["end_to_end"]["count"].as_u64().unwrap() >= steps - 1);
        for stage in ["camera", "tensor", "control", "plant"] {
            assert!(
                s["latency_us"][stage]["count"].as_u64().unwrap() >= steps,
                "{stage}"
            );
            assert!(
                sandbox
                    .out(name)
                    .join(format!("latency_{stage}.hgrm"))
                    .is_file()
            );
            assert!(
                sandbox
                    .out(name)
                    .join(format!("logs/{stage}.jsonl"))
                    .is_file()
            );
        }
        // The steady state (second half of the run) allocates nothing of its own: iceoryx2
        // 0.10's one block per loaned sample is all; and no service logs per frame.
        for service in ["camera", "tensor", "control", "plant"] {
            let steady = &s["steady_state"][service];
            let frames = steady["frames"].as_u64().unwrap();
            assert!(frames > 100, "{service}: {steady}");
            assert_eq!(
                steady["heap_allocations"], steady["samples_sent"],
                "{service}"
            );
            let sent_per_frame = steady["samples_sent"].as_u64().unwrap() / frames;
            // Control: its checkpoint, command and telemetry.
            let most = if service == "control" { 3 } else { 2 };
            assert!((1..=most).contains(&sent_per_frame), "{service}: {steady}");
            let log = read(&sandbox.out(name).join(format!("logs/{service}.jsonl")));
            assert!(log.lines().count() < 20, "{service} logs per frame:\n{log}");
        }
        // The CPU time of every process (wait4's resource usage).
        let cpu = &s["cpu"];
        for process in ["camera", "tensor", "control", "plant", "launcher"] {
            let seconds = cpu["per_process_s"][process].as_f64();
            assert!(seconds.is_some_and(|t| t > 0.0), "cpu of {process}: {cpu}");
        }
        assert!(cpu["services_s"].as_f64().unwrap() > 0.0, "{cpu}");
        assert!(cpu["wall_s"].as_f64().unwrap() > 0.0, "{cpu}");
        assert!(
            read(&sandbox.out(name).join("config/iceoryx2.toml"))
                .contains(&format!("prefix = \"tfs_{}.\"", sandbox.domain))
        );
    }
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// From rendered images the camera process renders and the tracker process tracks as the
/// in-process runner does: the same steps, bit for bit, and the same images kept in the run
/// directory. (A shorter run: images cost ~0.1 s a frame in a debug build.)
/// A short run from images (~0.1 s a frame in a debug build), ending short of the target with a
/// tolerance it meets, so that it exits 0.
const SHORT_IMAGE_RUN: [&str; 8] = [
    "--set",
    "camera.output=images",
    "--set",
    "t_end_s=15",
    "--set",
    "tolerance.position_m=100",
    "--set",
    "tolerance.orientation_deg=90",
];

/// Realtime from images: the tracker keeps up at Ts = 0.3 s (frame 0's association, seconds,
/// drops the frames exposed meanwhile), and the run goes on to its end.
#[test]
#[ignore = "a realtime image run, ~45 s of wall clock: cargo test --test multi_process -- --ignored realtime_image"]
fn a_realtime_image_run_keeps_up() {
    let sandbox = Sandbox::new("rtimages");
    let args = [&SHORT_IMAGE_RUN[..], &["--set", "timing.mode=realtime"]].concat();
    let (status, text) = sandbox.run("l2-hypercatadioptric", "rt", &args);
    assert_eq!(status.code(), Some(0), "{text}");
    let s = summary(&sandbox.out("rt"));
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    // 15 s of the law at 0.3 s after the initial move, a few frames dropped at the start.
    let steps = s["steps"].as_u64().unwrap();
    assert!(steps >= 45, "{steps} steps: {text}");
    let tracker = &s["latency_us"]["tracker"];
    assert!(tracker["count"].as_u64().unwrap() + 1 >= steps, "{s}");
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// A teach image the tracker cannot use (black: no light) is "the camera cannot start", the same
/// sentence and exit status as processes (a RunFailure CAMERA_START from the tracker) as in
/// process.
#[test]
fn a_black_teach_image_cannot_start_a_run_in_either_mode() {
    let sandbox = Sandbox::new("blackteach");
    let args = [
        "--set",
        "camera.output=images",
        "--set",
        "render.gain=0.001",
        "--set",
        "render.noise_grey=0",
    ];
    for (out, extra) in [("multi", None), ("single", Some("--in-process"))] {
        let mut all = args.to_vec();
        all.extend(extra);
        let (status, text) = sandbox.run("l2-hypercatadioptric", out, &all);
        assert_eq!(status.code(), Some(2), "{out}: {text}");
        assert!(
            text.contains(
                "the camera cannot start: the teach image has 0 keypoints, at least 12 are needed"
            ),
            "{out}: {text}"
        );
    }
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

#[test]
fn a_lockstep_image_run_reproduces_the_in_process_run_exactly() {
    let sandbox = Sandbox::new("images");
    let args = SHORT_IMAGE_RUN;
    let (status, text) = sandbox.run("l2-hypercatadioptric", "multi", &args);
    assert_eq!(status.code(), Some(0), "{text}");
    let mut in_process = args.to_vec();
    in_process.push("--in-process");
    let (status, text) = sandbox.run("l2-hypercatadioptric", "single", &in_process);
    assert_eq!(status.code(), Some(0), "{text}");
    let steps = read(&sandbox.out("multi").join("steps.csv"));
    assert!(steps.lines().count() > 50, "{steps}");
    assert_eq!(steps, read(&sandbox.out("single").join("steps.csv")));
    for dir in ["multi", "single"] {
        for file in [
            "image_target.png",
            "image_initial.png",
            "image_last.png",
            "tracks_initial.png",
            "tracks_last.png",
        ] {
            let path = sandbox.out(dir).join(file);
            let image = trifocal_vision::png::read_png(&path).unwrap();
            assert_eq!(
                (image.width(), image.height()),
                (800, 600),
                "{}",
                path.display()
            );
        }
    }
    // The same teach and initial images (the camera and tracker processes may take one frame
    // past the last step, at the plant's final pose, so the last images can differ).
    for file in [
        "image_target.png",
        "image_initial.png",
        "tracks_initial.png",
    ] {
        let same = std::fs::read(sandbox.out("multi").join(file)).unwrap()
            == std::fs::read(sandbox.out("single").join(file)).unwrap();
        assert!(same, "{file} differs");
    }
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

#[test]
fn invalid_frames_are_counted_and_skipped_in_both_modes() {
    let sandbox = Sandbox::new("nan");
    let faults = [
        "--set",
        // Frames of the law (t = 0 is frame 93: 29 still, 34 moving, 30 at C2(0)).
        "faults.nan_frames=[110, 180]",
        "--set",
        "faults.empty_frames=[140]",
    ];
    let (status, text) = sandbox.run("l2-hypercatadioptric", "multi", &faults);
    assert_eq!(status.code(), Some(0), "{text}");
    assert!(
        text.contains("3 invalid frames were counted and skipped"),
        "{text}"
    );
    let mut in_process = faults.to_vec();
    in_process.push("--in-process");
    let (status, text) = sandbox.run("l2-hypercatadioptric", "single", &in_process);
    assert_eq!(status.code(), Some(0), "{text}");
    let steps = read(&sandbox.out("multi").join("steps.csv"));
    assert_eq!(steps, read(&sandbox.out("single").join("steps.csv")));
    let skipped: Vec<&str> = steps
        .lines()
        .filter(|l| l.ends_with(",skipped"))
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(skipped, ["110", "140", "180"]);
    // Control holds its command on a skipped frame: the same v and w as the frame before.
    let header: Vec<&str> = steps.lines().next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (v, w) = (column("v_mps"), column("w_dps"));
    let rows: Vec<Vec<&str>> = steps
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    for frame in [110, 140, 180] {
        let i = rows.iter().position(|r| r[0] == frame.to_string()).unwrap();
        let (before, at) = (&rows[i - 1], &rows[i]);
        assert_eq!(
            (at[v], at[w]),
            (before[v], before[w]),
            "frame {frame}: the command changed on a skipped frame"
        );
        // Not trivially so: the command changes on the frames around it.
        assert!(
            before[v].parse::<f64>().unwrap() != 0.0,
            "frame {frame}: {before:?}"
        );
    }
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

#[test]
fn a_killed_service_ends_the_run_with_its_name_and_the_next_run_starts_cleanly() {
    let sandbox = Sandbox::new("kill");
    for service in [
        "trifocal-camera",
        "trifocal-tensor",
        "trifocal-control",
        "trifocal-plant",
    ] {
        let child = sandbox.launch("l2-hypercatadioptric", service, &REALTIME);
        let pid = service_pid(child.id(), service, None);
        // Mid-run: a few steps recorded.
        wait_for_step(&sandbox, service, 5);
        // SAFETY: kill(2) on a process of this test.
        unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
        let (status, text) = finish(child);
        let name = service.trim_start_matches("trifocal-");
        assert_eq!(status.code(), Some(2), "{service}: {text}");
        assert!(
            text.contains(&format!("service `{name}` (pid {pid}) died during the run"))
                && text.contains("signal 9 (SIGKILL)"),
            "{service}: {text}"
        );
        assert_eq!(
            sandbox.leftovers(),
            Vec::<String>::new(),
            "after killing {service}"
        );
    }
    // The same domain works again at once.
    let (status, text) = sandbox.run("l1-hypercatadioptric", "after", &[]);
    assert_eq!(status.code(), Some(0), "{text}");
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// A tensor service started by hand in `sandbox`'s domain, then killed once it is up: its node,
/// ports and shared memory stay behind.
fn kill_a_hand_started_tensor(sandbox: &Sandbox, scenario_file: &std::path::Path) {
    let mut tensor = Command::new(env!("CARGO_BIN_EXE_trifocal-tensor"))
        .args(["--domain", &sandbox.domain, "--scenario"])
        .arg(scenario_file)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    sandbox.track(tensor.id());
    let start = Instant::now();
    while sandbox.leftovers().len() < 3 {
        assert!(
            start.elapsed() < WATCHDOG,
            "the tensor service never came up"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    tensor.kill().unwrap();
    tensor.wait().unwrap();
    assert!(!sandbox.leftovers().is_empty());
}

#[test]
fn stale_resources_of_a_dead_process_are_cleaned_at_start() {
    let sandbox = Sandbox::new("stale");
    // A service started by hand in the domain, then killed: its node, ports and shared memory
    // stay behind.
    let scenario_file = sandbox.out("scenario.toml");
    std::fs::copy(scenario("l1-hypercatadioptric"), &scenario_file).unwrap();
    kill_a_hand_started_tensor(&sandbox, &scenario_file);

    let (status, text) = sandbox.run("l1-hypercatadioptric", "run", &[]);
    assert_eq!(status.code(), Some(0), "{text}");
    assert!(
        text.contains("removed the stale resources of 1 dead iceoryx2 node(s)"),
        "{text}"
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// A node directory an earlier run left behind is not this sandbox's, even when one of this
/// sandbox's processes got the same pid (pids wrap at 32768 by default): the leftovers check
/// must not blame a run for what it never made.
#[test]
fn an_older_node_directory_of_a_reused_pid_is_not_a_leftover() {
    let mut gone = Command::new("true").spawn().unwrap();
    gone.wait().unwrap();
    let pid = gone.id();
    // A node id as iceoryx2 writes it (seconds, nanoseconds, pid, counter from the low bits).
    let id = (0x7e57_u128 << 96) | (u128::from(pid) << 64) | 12345;
    let node_dir = std::path::Path::new(support::ICEORYX2_ROOT)
        .join("nodes")
        .join(id.to_string());
    std::fs::create_dir_all(&node_dir).unwrap();
    std::fs::write(node_dir.join("earlier_run.service_tag"), "").unwrap();
    std::thread::sleep(Duration::from_millis(1100));
    let sandbox = Sandbox::new("reusedpid");
    sandbox.track(pid);
    let found = sandbox.leftovers();
    std::fs::remove_dir_all(&node_dir).unwrap();
    assert_eq!(found, Vec::<String>::new());
    // The same directory made after the sandbox began is its leftover.
    let later = Sandbox::new("reusedpid");
    later.track(pid);
    std::fs::create_dir_all(&node_dir).unwrap();
    let found = later.leftovers();
    std::fs::remove_dir_all(&node_dir).unwrap();
    assert_eq!(found.len(), 1, "{found:?}");
}

#[test]
fn runs_in_parallel_in_two_domains_both_converge() {
    let a = Sandbox::new("para");
    let b = Sandbox::new("parb");
    let first = a.launch("l2-hypercatadioptric", "a", &[]);
    let second = b.launch("l3-hypercatadioptric", "b", &[]);
    let (sa, ta) = finish(first);
    let (sb, tb) = finish(second);
    assert_eq!(sa.code(), Some(0), "{ta}");
    assert_eq!(sb.code(), Some(0), "{tb}");
    assert_eq!(summary(&a.out("a"))["converged"], true);
    assert_eq!(summary(&b.out("b"))["converged"], true);
    assert_eq!(a.leftovers(), Vec::<String>::new());
    assert_eq!(b.leftovers(), Vec::<String>::new());
}

#[test]
fn a_second_run_in_a_live_domain_is_refused_and_ctrl_c_stops_cleanly() {
    let sandbox = Sandbox::new("busy");
    let live = sandbox.launch("l2-hypercatadioptric", "live", &REALTIME);
    service_pid(live.id(), "trifocal-camera", None);
    let (status, text) = sandbox.run("l1-hypercatadioptric", "second", &[]);
    assert_eq!(status.code(), Some(2), "{text}");
    assert!(
        text.contains(&format!(
            "domain `{}` is in use by another run",
            sandbox.domain
        )),
        "{text}"
    );
    wait_for_step(&sandbox, "live", 3);
    // Ctrl-C.
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(live.id() as libc::pid_t, libc::SIGINT) };
    let (status, text) = finish(live);
    assert_eq!(status.code(), Some(130), "{text}");
    assert!(
        text.contains("interrupted: every service was stopped"),
        "{text}"
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

#[test]
fn a_foreign_payload_type_on_a_topic_is_a_clear_error() {
    use iceoryx2::prelude::*;
    let sandbox = Sandbox::new("wrong");
    let domain = trifocal_runtime::domain::Domain::new(&sandbox.domain).unwrap();
    {
        // Another program owns `trifocal_servo/feature_frame` with u64 samples.
        let node = NodeBuilder::new()
            .config(domain.config())
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap();
        let _foreign = node
            .service_builder(&ServiceName::new(trifocal_msgs::topic::FEATURE_FRAME).unwrap())
            .publish_subscribe::<u64>()
            .open_or_create()
            .unwrap();
        let (status, text) = sandbox.run("l1-hypercatadioptric", "run", &[]);
        assert_eq!(status.code(), Some(2), "{text}");
        assert!(
            text.contains("trifocal_servo/feature_frame") && text.contains("another payload type"),
            "{text}"
        );
        assert!(!text.contains("panicked"), "{text}");
    }
    domain.release_if_unused();
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

#[test]
fn a_realtime_run_records_every_frame() {
    let sandbox = Sandbox::new("rt");
    let s = short_realtime_run(&sandbox, &[]);
    let steps = s["steps"].as_u64().unwrap();
    // Every frame after frame 0 (the start).
    assert!(s["latency_us"]["end_to_end"]["count"].as_u64().unwrap() >= steps - 1);
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// Timing, not behaviour: a realtime run at Ts = 10 ms for 20 s stays within its budget.
/// `cargo test --release --test multi_process -- --ignored --nocapture`.
#[test]
#[ignore = "timing figure: run on an idle machine"]
fn realtime_at_10_ms_stays_within_budget() {
    let sandbox = Sandbox::new("rt10");
    let args = [
        "--set",
        "timing.mode=\"realtime\"",
        "--set",
        "timing.period_s=0.01",
        "--set",
        "t_end_s=20",
    ];
    let (status, text) = sandbox.run("l2-hypercatadioptric", "rt", &args);
    assert!(
        status.code() == Some(0) || status.code() == Some(3),
        "{text}"
    );
    let s = summary(&sandbox.out("rt"));
    println!(
        "{}",
        serde_json::to_string_pretty(&s["latency_us"]).unwrap()
    );
    assert_eq!(s["within_budget"], true);
}

/// `launch/run.sh` runs in the `default` domain (iceoryx2's default configuration, shared with
/// any iceoryx2 program and any other run on the machine). A run there converges and leaves
/// none of its nodes, node directories or topics behind. One default run at a time: while a
/// user's (or another test's) run holds the domain, this one is refused, which it waits out.
#[test]
fn a_run_in_the_default_domain_converges_and_leaves_nothing() {
    use trifocal_runtime::domain::{DEFAULT_DOMAIN, Domain, DomainLock};
    let sandbox = Sandbox::in_domain(DEFAULT_DOMAIN, "default");
    let start = Instant::now();
    let (status, text) = loop {
        let (status, text) = sandbox.run("l1-hypercatadioptric", "run", &[]);
        if status.code() == Some(2) && text.contains("domain `default` is in use by another run") {
            assert!(
                start.elapsed() < WATCHDOG,
                "the default domain stayed busy: {text}"
            );
            std::thread::sleep(Duration::from_millis(500));
            continue;
        }
        break (status, text);
    };
    assert_eq!(status.code(), Some(0), "{text}");
    assert!(text.contains("domain `default`"), "{text}");
    let s = summary(&sandbox.out("run"));
    assert_eq!(s["converged"], true);
    // iox2 with the run directory's config sees the default domain: no prefix of ours.
    let config = read(&sandbox.out("run").join("config/iceoryx2.toml"));
    assert!(config.contains("prefix = \"iox2_\""), "{config}");
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
    // No topic of ours is left in the domain, unless another run holds it by now.
    let domain = Domain::new(DEFAULT_DOMAIN).unwrap();
    if let Some(lock) = DomainLock::try_lock(&domain).unwrap() {
        use iceoryx2::prelude::*;
        let mut ours = Vec::new();
        ipc::Service::list(domain.config(), |service| {
            let name = service.static_details.name().to_string();
            if name.starts_with("trifocal_servo/") {
                ours.push(name);
            }
            CallbackProgression::Continue
        })
        .unwrap();
        drop(lock);
        assert_eq!(
            ours,
            Vec::<String>::new(),
            "topics left in the default domain"
        );
    }
}

/// A multi-process run that fails (the scene lost from view) exits 3, with the failure in the
/// summary and on the terminal.
#[test]
fn a_failed_multi_process_run_exits_3_with_its_failure() {
    let sandbox = Sandbox::new("failed");
    // The published law from beside the target turns the perspective camera away from the
    // scene (common/pipeline/tests/closed_loop.rs: losing_the_scene_is_reported_as_a_failure).
    let args = ["--set", "start=[6, -3, -30]", "--set", "approach.mode=off"];
    let (status, text) = sandbox.run("l2-perspective", "run", &args);
    assert_eq!(status.code(), Some(3), "{text}");
    let s = summary(&sandbox.out("run"));
    assert_eq!(s["converged"], false, "{s}");
    let failure = s["failure"]
        .as_str()
        .unwrap_or_else(|| panic!("no failure: {s}"));
    assert!(failure.contains("features"), "{failure}");
    assert!(
        text.contains("NOT converged") && text.contains(failure),
        "{text}"
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// The launcher cleans what dead runs left in any registered domain, not only the one it runs
/// in: a service started by hand in domain A and killed leaves its node in A; a run in domain
/// B removes it and releases A.
#[test]
fn stale_resources_of_another_domain_are_cleaned_at_start() {
    let a = Sandbox::new("stalea");
    let b = Sandbox::new("staleb");
    let scenario_file = a.out("scenario.toml");
    std::fs::copy(scenario("l1-hypercatadioptric"), &scenario_file).unwrap();
    kill_a_hand_started_tensor(&a, &scenario_file);
    // A is a domain a launcher used (its registry entry, held by no run). Registered only now:
    // a launcher starting meanwhile would find it empty and forget it.
    let registry = trifocal_runtime::domain::registry_dir();
    std::fs::create_dir_all(&registry).unwrap();
    std::fs::write(registry.join(&a.domain), "0\n").unwrap();

    let (status, text) = b.run("l1-hypercatadioptric", "run", &[]);
    assert_eq!(status.code(), Some(0), "{text}");
    // Any launcher that starts meanwhile (another test's, in its own domain) cleans A as well,
    // so which one said "removed the stale resources" is not this test's to know: A is clean.
    assert_eq!(
        a.leftovers(),
        Vec::<String>::new(),
        "domain A after a run in B"
    );
    assert!(!registry.join(&a.domain).exists(), "A is still registered");
    assert_eq!(b.leftovers(), Vec::<String>::new());
}

/// A launcher killed with SIGKILL cannot stop its services: the kernel sends each one SIGTERM
/// (PR_SET_PDEATHSIG), and each stops cleanly (its log says so, its histograms are saved); the
/// next run in the domain removes what the launcher itself left.
#[test]
fn a_killed_launcher_takes_its_services_with_it() {
    let sandbox = Sandbox::new("killlauncher");
    let child = sandbox.launch("l2-hypercatadioptric", "run", &REALTIME);
    let services: Vec<u32> = [
        "trifocal-camera",
        "trifocal-tensor",
        "trifocal-control",
        "trifocal-plant",
    ]
    .iter()
    .map(|name| service_pid(child.id(), name, None))
    .collect();
    wait_for_step(&sandbox, "run", 3);
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGKILL) };
    let (status, _) = finish(child);
    assert_eq!(status.code(), None, "killed by a signal");
    let start = Instant::now();
    while services.iter().any(|&pid| support::alive(pid)) {
        assert!(
            start.elapsed() < WATCHDOG,
            "services outlived their launcher"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    for name in ["camera", "tensor", "control", "plant"] {
        let log = read(&sandbox.out("run").join(format!("logs/{name}.jsonl")));
        assert!(
            log.contains(&format!("{name} stopped")),
            "{name} did not stop cleanly:\n{log}"
        );
    }
    eprintln!("left by the killed launcher: {:?}", sandbox.leftovers());
    // Whatever the launcher itself left (its node), the next run in the domain cleans.
    let (status, text) = sandbox.run("l1-hypercatadioptric", "after", &[]);
    assert_eq!(status.code(), Some(0), "{text}");
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// A process of the user's own that ignores SIGTERM is killed after the grace period (5 s),
/// and the run still ends as it should.
#[test]
fn a_process_that_ignores_sigterm_is_killed_after_the_grace_period() {
    let sandbox = Sandbox::new("stubborn");
    let pid_file = sandbox.out("stubborn.pid");
    let command = format!(
        "services.stubborn.command=[\"sh\", \"-c\", \"trap '' TERM; echo $$ > {}; while true; do sleep 0.05; done\"]",
        pid_file.display()
    );
    let begun = Instant::now();
    let (status, text) = sandbox.run("l1-hypercatadioptric", "run", &["--set", &command]);
    let took = begun.elapsed();
    assert_eq!(status.code(), Some(0), "{text}");
    assert!(
        text.contains("warning: service `stubborn` ignored SIGTERM: killed"),
        "{text}"
    );
    // The grace period was granted (a lower bound: a loaded machine only adds to it).
    assert!(took >= Duration::from_secs(5), "{took:?}");
    let pid: u32 = read(&pid_file).trim().parse().unwrap();
    assert!(
        !support::alive(pid),
        "the stubborn process {pid} still runs"
    );
    assert_eq!(summary(&sandbox.out("run"))["converged"], true);
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// The latency figures are checked against a known delay: the tensor service spends 40 ms more
/// on every frame (`TRIFOCAL_FAULT_DELAY_US`), and the end-to-end latency moves by that much,
/// as does the tensor's stage time. A unit mix-up (ns, us, ms) is off by a factor of 1000.
#[test]
fn the_end_to_end_latency_moves_by_a_known_delay() {
    const DELAY_US: f64 = 40_000.0;
    let sandbox = Sandbox::new("delay");
    let short = ["--set", "t_end_s=6"];
    let (status, text) = sandbox.run("l1-hypercatadioptric", "base", &short);
    assert_eq!(status.code(), Some(3), "{text}");
    let delayed = [
        &short[..],
        &[
            "--set",
            "services.tensor.env={ TRIFOCAL_FAULT_DELAY_US = \"40000\" }",
        ],
    ]
    .concat();
    let (status, text) = sandbox.run("l1-hypercatadioptric", "delayed", &delayed);
    assert_eq!(status.code(), Some(3), "{text}");
    let (base, slow) = (
        summary(&sandbox.out("base")),
        summary(&sandbox.out("delayed")),
    );
    // Lockstep: the same frames either way.
    assert_eq!(base["steps"], slow["steps"]);
    let p = |s: &serde_json::Value, stage: &str, q: &str| {
        s["latency_us"][stage][q]
            .as_f64()
            .unwrap_or_else(|| panic!("{stage} {q}: {s}"))
    };
    for stage in ["end_to_end", "tensor"] {
        let (b, d) = (p(&base, stage, "p50"), p(&slow, stage, "p50"));
        let moved = d - b;
        assert!(
            (0.9 * DELAY_US..=1.5 * DELAY_US).contains(&moved),
            "{stage}: p50 {b} us -> {d} us, moved {moved} us for a delay of {DELAY_US} us"
        );
        // The typical frame is no faster than the delay itself.
        assert!(d >= DELAY_US, "{stage}: {}", slow["latency_us"][stage]);
    }
    // The other stages are not delayed.
    let control = p(&slow, "control", "p50");
    assert!(control < 0.5 * DELAY_US, "control p50 {control} us");
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// A realtime period the machine cannot hold (0.5 ms: the plant's watchdog of 2 Ts = 1 ms
/// trips at nearly every frame) gives one clear message, not one warning per frame; and no
/// service writes colour escapes into a stderr that is not a terminal.
#[test]
fn a_period_too_short_for_the_machine_says_so_once() {
    let sandbox = Sandbox::new("tooshort");
    let args = [
        "--set",
        "timing.mode=\"realtime\"",
        "--set",
        "timing.period_s=0.0005",
        "--set",
        "t_end_s=1",
        "--set",
        "initial_move.speed_mps=0.5",
    ];
    let (status, text) = sandbox.run("l2-hypercatadioptric", "run", &args);
    assert_eq!(status.code(), Some(3), "{text}");
    let stops = text.lines().filter(|l| l.contains("robot stopped")).count();
    assert!(stops <= 1, "{stops} lines about the robot stopped:\n{text}");
    assert!(
        text.lines().count() < 30,
        "{} lines of output:\n{text}",
        text.lines().count()
    );
    if stops == 1 {
        assert!(
            text.contains("the loop cannot keep up with timing.period_s = 0.0005 s"),
            "{text}"
        );
    }
    assert!(
        !text.contains('\u{1b}'),
        "colour escapes in a pipe:\n{text:?}"
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

/// Realtime, the plant stops the robot when no command came for 2 Ts: control frozen
/// (SIGSTOP) for a second during the initial move at 0.5 m/s, the robot moves no more than
/// the 2 Ts before the watchdog (and one frame), not the half metre a second of the last
/// command would take it.
#[test]
fn the_realtime_watchdog_stops_the_robot_when_commands_stop() {
    const FREEZE: Duration = Duration::from_millis(1200);
    let sandbox = Sandbox::new("watchdog");
    let args = [
        "--set",
        "timing.mode=\"realtime\"",
        "--set",
        "timing.period_s=0.05",
        "--set",
        "t_end_s=1",
        "--set",
        "initial_move.d0_m=3",
        "--set",
        "initial_move.speed_mps=0.5",
    ];
    let child = sandbox.launch("l2-hypercatadioptric", "run", &args);
    let control = service_pid(child.id(), "trifocal-control", None);
    // Into the move: after the 29 still frames at C1.
    wait_for_step(&sandbox, "run", 34);
    // SAFETY: kill(2) on a process of this test.
    unsafe { libc::kill(control as libc::pid_t, libc::SIGSTOP) };
    std::thread::sleep(FREEZE);
    // SAFETY: as above.
    unsafe { libc::kill(control as libc::pid_t, libc::SIGCONT) };
    let (status, text) = finish(child);
    assert!(matches!(status.code(), Some(0) | Some(3)), "{text}");
    let log = read(&sandbox.out("run").join("logs/plant.jsonl"));
    assert!(
        log.contains("no command for 100ms (2 Ts): robot stopped"),
        "{log}"
    );
    // The frozen stretch: the longest time between two recorded frames of the move.
    let csv = read(&sandbox.out("run").join("steps.csv"));
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .filter(|l| l.ends_with(",initial-move"))
        .map(|l| {
            l.split(',')
                .take(4)
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let (i, gap) = rows
        .windows(2)
        .enumerate()
        .map(|(i, w)| (i, w[1][0] - w[0][0]))
        .fold(
            (0, 0.0),
            |best, (i, g)| if g > best.1 { (i, g) } else { best },
        );
    // A second at 20 frames a second, give or take what the loaded machine drops.
    assert!(
        gap >= 10.0,
        "no frozen stretch in the move: largest gap {gap} frames\n{csv}"
    );
    let (a, b) = (&rows[i], &rows[i + 1]);
    let moved = (b[2] - a[2]).hypot(b[3] - a[3]);
    // 2 Ts and a frame at 0.5 m/s is 0.075 m; the freeze without a watchdog 0.6 m.
    assert!(
        moved < 0.3,
        "the robot moved {moved} m while control was frozen"
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}
