//! The multi-process pipeline end to end, as a user runs it: `trifocal-servo run` spawning the
//! four services over iceoryx2. Every test uses a domain of its own (so tests in parallel never
//! see each other), has a watchdog, and checks that nothing of its domain is left in shared
//! memory afterwards.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod support;
use support::{Sandbox, WATCHDOG, finish, read, scenario, short_realtime_run, summary};

/// Pids of the processes whose parent is `parent`, with their command names.
fn children_of(parent: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // pid (comm) state ppid ...
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let comm = stat[open + 1..close].to_string();
        let ppid = stat[close + 2..].split_whitespace().nth(1);
        if ppid.and_then(|p| p.parse::<u32>().ok()) == Some(parent) {
            out.push((pid, comm));
        }
    }
    out
}

/// Waits until the launcher `pid` has spawned `name` and its run has recorded a step.
fn wait_for_service(launcher: u32, name: &str) -> u32 {
    let start = Instant::now();
    loop {
        // comm is cut to 15 characters: "trifocal-contro".
        if let Some((pid, _)) = children_of(launcher)
            .into_iter()
            .find(|(_, comm)| name.starts_with(comm.as_str()))
        {
            return pid;
        }
        assert!(start.elapsed() < WATCHDOG, "service {name} never appeared");
        std::thread::sleep(Duration::from_millis(20));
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
    for (name, label, extra) in [
        ("l1-perspective", "l1-perspective", &[][..]),
        ("l2-hypercatadioptric", "l2-hypercatadioptric", &[]),
        ("l3-paracatadioptric", "l3-paracatadioptric", &[]),
        ("l2-hypercatadioptric", "beside", beside),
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
        "faults.nan_frames=[50, 120]",
        "--set",
        "faults.empty_frames=[80]",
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
    assert_eq!(skipped, ["50", "80", "120"]);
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
        let pid = wait_for_service(child.id(), service);
        std::thread::sleep(Duration::from_millis(1500)); // mid-run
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

#[test]
fn stale_resources_of_a_dead_process_are_cleaned_at_start() {
    let sandbox = Sandbox::new("stale");
    // A service started by hand in the domain, then killed: its node, ports and shared memory
    // stay behind.
    let scenario_file = sandbox.out("scenario.toml");
    std::fs::copy(scenario("l1-hypercatadioptric"), &scenario_file).unwrap();
    let mut tensor = Command::new(env!("CARGO_BIN_EXE_trifocal-tensor"))
        .args(["--domain", &sandbox.domain, "--scenario"])
        .arg(&scenario_file)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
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

    let (status, text) = sandbox.run("l1-hypercatadioptric", "run", &[]);
    assert_eq!(status.code(), Some(0), "{text}");
    assert!(
        text.contains("removed the stale resources of 1 dead iceoryx2 node(s)"),
        "{text}"
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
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
    wait_for_service(live.id(), "trifocal-camera");
    let (status, text) = sandbox.run("l1-hypercatadioptric", "second", &[]);
    assert_eq!(status.code(), Some(2), "{text}");
    assert!(
        text.contains(&format!(
            "domain `{}` is in use by another run",
            sandbox.domain
        )),
        "{text}"
    );
    std::thread::sleep(Duration::from_millis(500));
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
