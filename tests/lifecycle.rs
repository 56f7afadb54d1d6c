//! A run's life from outside, as a hostile user or a busy machine treats it: Ctrl-Z and `fg`,
//! SIGHUP and SIGTERM, a service killed or frozen (SIGSTOP) mid-run, two runs into one run
//! directory, a run directory reused. Whatever ends a run, its directory keeps the steps so far
//! and a summary whose `failure` says what ended it; nothing of its domain is left in shared
//! memory. Each test has a domain of its own and a watchdog; "the run is going" is read from
//! the camera's own per-frame log lines, never guessed with a sleep.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod support;
use support::{
    SHORT_REALTIME, Sandbox, WATCHDOG, children_of, finish, read, scenario, service_pid, summary,
};

/// The camera logs every frame it publishes (`seq`) into logs/camera.jsonl at this level.
const FRAME_LOG: (&str, &str) = ("TRIFOCAL_LOG", "info,trifocal_runtime::camera=trace");

/// `trifocal-servo run l2-hypercatadioptric --domain DOMAIN --out OUT ARGS...`, started, with
/// the camera's per-frame log on.
fn launch(domain: &str, out: &Path, args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_trifocal-servo"))
        .arg("run")
        .arg(scenario("l2-hypercatadioptric"))
        .args(["--domain", domain, "--out"])
        .arg(out)
        .args(args)
        .env(FRAME_LOG.0, FRAME_LOG.1)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the launcher starts")
}

/// Waits until the camera of the run in `out` has published frame `seq` (its log says so):
/// the run has started and its steps are being recorded.
fn wait_for_frame(launcher: &mut Child, out: &Path, seq: u64) {
    let log = out.join("logs/camera.jsonl");
    let start = Instant::now();
    loop {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        let newest = text
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter(|v| v["fields"]["message"] == "frame")
            .filter_map(|v| v["fields"]["seq"].as_u64())
            .max();
        if newest.is_some_and(|n| n >= seq) {
            return;
        }
        if let Some(status) = launcher.try_wait().unwrap() {
            panic!("the launcher ended ({status}) before frame {seq}");
        }
        assert!(start.elapsed() < WATCHDOG, "frame {seq} never came");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `/proc/PID/stat`: (command name, state, parent pid).
fn stat(pid: u32) -> Option<(String, char, u32)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let (open, close) = (stat.find('(')?, stat.rfind(')')?);
    let mut rest = stat[close + 2..].split_whitespace();
    let state = rest.next()?.chars().next()?;
    let ppid = rest.next()?.parse().ok()?;
    Some((stat[open + 1..close].to_string(), state, ppid))
}

fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: kill(2) on a process this test started (or one of its launcher's children).
    assert_eq!(unsafe { libc::kill(pid as libc::pid_t, sig) }, 0);
}

/// Waits until every process in `pids` is in `state` ('T': stopped).
fn wait_for_state(pids: &[u32], state: char) {
    let start = Instant::now();
    while !pids
        .iter()
        .all(|&p| stat(p).is_some_and(|(_, s, _)| s == state))
    {
        assert!(
            start.elapsed() < WATCHDOG,
            "{pids:?} never reached state {state}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// steps.csv's rows: (seq, t_s, x_m, y_m); t_s is NaN before the law starts (the initial
/// move has no law time).
fn steps(out: &Path) -> Vec<(f64, f64, f64, f64)> {
    read(&out.join("steps.csv"))
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<f64> = l
                .split(',')
                .take(4)
                .map(|v| match v {
                    "" => f64::NAN,
                    v => v.parse().unwrap(),
                })
                .collect();
            (f[0], f[1], f[2], f[3])
        })
        .collect()
}

/// What every run that ended before its end leaves: steps.csv up to the end, as many rows as
/// the summary counts, a summary whose failure contains `failure`, the latency histograms of
/// the stages that lived to the end, and nothing in shared memory.
fn assert_kept(sandbox: &Sandbox, out: &Path, failure: &str, living: &[&str], text: &str) {
    let s = summary(out);
    let said = s["failure"]
        .as_str()
        .unwrap_or_else(|| panic!("no failure: {text}"));
    assert!(
        said.contains(failure),
        "failure {said:?}, expected {failure:?}: {text}"
    );
    assert_eq!(s["converged"], false);
    let rows = steps(out).len() as u64;
    assert!(rows >= 5, "{rows} steps kept: {text}");
    assert_eq!(s["steps"].as_u64(), Some(rows), "{text}");
    for stage in living {
        assert!(
            out.join(format!("latency_{stage}.hgrm")).is_file(),
            "{stage}: {text}"
        );
        assert!(
            s["latency_us"][stage]["count"].as_u64().unwrap() > 0,
            "{stage}: {text}"
        );
    }
    assert_eq!(sandbox.leftovers(), Vec::<String>::new(), "{text}");
}

/// A realtime run long enough to be stopped mid-way (30 s at 20 ms).
const LONG_REALTIME: &[&str] = &[
    "--set",
    "timing.mode=\"realtime\"",
    "--set",
    "timing.period_s=0.02",
    "--set",
    "t_end_s=30",
];

#[test]
fn ctrl_z_pauses_a_realtime_run_and_fg_resumes_it_with_no_stall_and_no_jump() {
    let sandbox = Sandbox::new("tstp");
    let out = sandbox.out("rt");
    // A stall timeout shorter than the pause: a pause counted as silence would end the run.
    let args = [SHORT_REALTIME, &["--set", "timing.stall_timeout_s=1"]].concat();
    let mut launcher = launch(&sandbox.domain, &out, &args);
    let paused = Duration::from_millis(1500);
    // Twice: in the initial move (1 m at 0.5 m/s: frames 0 to 100; a robot moved through the
    // pause would jump 0.75 m) and in the law (whose time must leave the pause out).
    for frame in [50, 130] {
        wait_for_frame(&mut launcher, &out, frame);
        let services: Vec<u32> = children_of(launcher.id())
            .into_iter()
            .map(|(p, _)| p)
            .collect();
        assert_eq!(services.len(), 4);
        signal(launcher.id(), libc::SIGTSTP);
        // The services stop with the launcher, as a shell job does.
        wait_for_state(&[&services[..], &[launcher.id()]].concat(), 'T');
        std::thread::sleep(paused);
        signal(launcher.id(), libc::SIGCONT);
    }
    let (status, text) = finish(launcher);
    assert_eq!(
        status.code(),
        Some(3),
        "the short run ends normally: {text}"
    );
    assert!(
        text.contains("paused") && text.contains("resumed"),
        "{text}"
    );
    let s = summary(&out);
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    // The pause is left out of the run's time and the robot does not move through it: from
    // step to step, the law's time advances by about Ts (far less than the pause) and the
    // robot by no more than v_max (0.5 m/s) allows over the frames between the two steps and
    // the plant's 2 Ts watchdog.
    let rows = steps(&out);
    assert!(
        rows.iter().filter(|r| r.1.is_finite()).count() > 5,
        "{text}"
    );
    for pair in rows.windows(2) {
        let ((seq0, t0, x0, y0), (seq1, t1, x1, y1)) = (pair[0], pair[1]);
        let dt = t1 - t0;
        assert!(
            dt.is_nan() || dt < paused.as_secs_f64() / 3.0,
            "the law's time jumped by {dt} s at frame {seq0}: {text}"
        );
        let frames_s = (seq1 - seq0) * 0.02;
        let moved = (x1 - x0).hypot(y1 - y0);
        assert!(
            moved <= 0.5 * (frames_s + 0.04) + 1e-3,
            "the robot jumped {moved} m between frames {seq0} and {seq1}: {text}"
        );
    }
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

#[test]
fn sighup_and_sigterm_stop_a_run_cleanly_and_keep_its_steps() {
    for (sig, name) in [(libc::SIGHUP, "SIGHUP"), (libc::SIGTERM, "SIGTERM")] {
        let sandbox = Sandbox::new(&name.to_lowercase());
        let out = sandbox.out("rt");
        let mut launcher = launch(&sandbox.domain, &out, LONG_REALTIME);
        wait_for_frame(&mut launcher, &out, 10);
        signal(launcher.id(), sig);
        let (status, text) = finish(launcher);
        assert_eq!(status.code(), Some(128 + sig), "{name}: {text}");
        assert!(
            text.contains(&format!("interrupted: every service was stopped ({name})")),
            "{text}"
        );
        assert_kept(
            &sandbox,
            &out,
            &format!("({name})"),
            &["camera", "tensor", "control", "plant"],
            &text,
        );
    }
}

#[test]
fn a_killed_service_is_named_and_the_steps_before_it_are_kept() {
    let sandbox = Sandbox::new("kill9");
    let out = sandbox.out("rt");
    let mut launcher = launch(&sandbox.domain, &out, LONG_REALTIME);
    wait_for_frame(&mut launcher, &out, 10);
    signal(
        service_pid(launcher.id(), "trifocal-control", None),
        libc::SIGKILL,
    );
    let (status, text) = finish(launcher);
    assert_eq!(status.code(), Some(2), "{text}");
    assert_kept(
        &sandbox,
        &out,
        "service `control`",
        &["camera", "tensor", "plant"],
        &text,
    );
    assert!(
        summary(&out)["failure"]
            .as_str()
            .unwrap()
            .contains("SIGKILL")
    );
}

#[test]
fn a_frozen_stage_in_realtime_is_named_and_the_run_kept() {
    for (service, topic) in [
        ("tensor", "tensor_estimate"),
        ("plant", "ground_truth_pose"),
    ] {
        let sandbox = Sandbox::new(&format!("stop_{service}"));
        let out = sandbox.out("rt");
        let args = [LONG_REALTIME, &["--set", "timing.stall_timeout_s=1"]].concat();
        let mut launcher = launch(&sandbox.domain, &out, &args);
        wait_for_frame(&mut launcher, &out, 10);
        signal(
            service_pid(launcher.id(), &format!("trifocal-{service}"), None),
            libc::SIGSTOP,
        );
        let (status, text) = finish(launcher);
        assert_eq!(status.code(), Some(2), "{service}: {text}");
        // The frozen one is continued to stop: it too saves its histograms.
        assert_kept(
            &sandbox,
            &out,
            "the run stalled at frame",
            &["camera", "tensor", "control", "plant"],
            &text,
        );
        let failure = summary(&out)["failure"].as_str().unwrap().to_owned();
        assert!(
            failure.contains(&format!("`{service}`")) && failure.contains(topic),
            "{service}: {failure}"
        );
        for other in ["camera", "tensor", "control", "plant"]
            .iter()
            .filter(|o| **o != service)
        {
            assert!(!failure.contains(&format!("`{other}`")), "{failure}");
        }
    }
}

#[test]
fn a_frozen_stage_in_lockstep_is_named_by_the_plants_watchdog() {
    let sandbox = Sandbox::new("stop_lockstep");
    let out = sandbox.out("ls");
    // Long enough not to end before the freeze.
    let args = [
        "--set",
        "t_end_s=3000",
        "--set",
        "timing.command_timeout_s=1",
    ];
    let mut launcher = launch(&sandbox.domain, &out, &args);
    wait_for_frame(&mut launcher, &out, 10);
    signal(
        service_pid(launcher.id(), "trifocal-tensor", None),
        libc::SIGSTOP,
    );
    let (status, text) = finish(launcher);
    assert_eq!(status.code(), Some(2), "{text}");
    assert_kept(
        &sandbox,
        &out,
        "the tensor service sent nothing for frame",
        &["camera", "tensor", "control", "plant"],
        &text,
    );
}

#[test]
fn a_second_run_into_a_live_run_directory_is_refused() {
    let (a, b) = (Sandbox::new("dir_a"), Sandbox::new("dir_b"));
    let out = a.out("shared");
    let mut first = launch(&a.domain, &out, LONG_REALTIME);
    wait_for_frame(&mut first, &out, 1);
    // Another domain, so only the run directory is shared.
    let (status, text) = finish(launch(&b.domain, &out, LONG_REALTIME));
    assert_eq!(status.code(), Some(2), "{text}");
    assert!(text.contains("is in use by another run"), "{text}");
    signal(first.id(), libc::SIGINT);
    let (status, text) = finish(first);
    assert_eq!(status.code(), Some(130), "{text}");
    // The first run's directory is the first run's alone.
    assert_eq!(
        summary(&out)["steps"].as_u64(),
        Some(steps(&out).len() as u64)
    );
    assert_eq!(a.leftovers(), Vec::<String>::new());
    assert_eq!(b.leftovers(), Vec::<String>::new());
}

fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn a_reused_run_directory_holds_only_the_new_runs_files_and_a_foreign_one_is_refused() {
    let sandbox = Sandbox::new("reuse");
    let out = sandbox.out("run");
    let short = ["--set", "t_end_s=3"];
    let (status, text) = sandbox.run("l2-hypercatadioptric", "run", &short);
    assert_eq!(status.code(), Some(3), "{text}");
    let multi = names(&out);
    for f in ["scenario.toml", "logs", "config", "latency_tensor.hdr"] {
        assert!(multi.contains(&f.to_owned()), "{f}: {multi:?}");
    }
    let in_process = [&short[..], &["--in-process"]].concat();
    let (status, text) = sandbox.run("l2-hypercatadioptric", "run", &in_process);
    assert_eq!(status.code(), Some(3), "{text}");
    // Exactly what an in-process run writes into a fresh directory.
    let (status, text) = sandbox.run("l2-hypercatadioptric", "fresh", &in_process);
    assert_eq!(status.code(), Some(3), "{text}");
    assert_eq!(names(&out), names(&sandbox.out("fresh")));
    assert_eq!(summary(&out)["mode"], "in-process");

    // A directory of someone else's: refused, untouched.
    let foreign: PathBuf = sandbox.out("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    std::fs::write(foreign.join("steps.csv"), "mine too").unwrap();
    let (status, text) = sandbox.run("l2-hypercatadioptric", "foreign", &in_process);
    assert_eq!(status.code(), Some(2), "{text}");
    assert!(
        text.contains("not a run directory") && text.contains("notes.txt"),
        "{text}"
    );
    assert_eq!(read(&foreign.join("steps.csv")), "mine too");
    assert_eq!(names(&foreign), ["notes.txt", "steps.csv"]);
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

#[test]
fn sigterm_stops_an_in_process_run_and_keeps_its_steps() {
    use std::io::BufRead;
    let sandbox = Sandbox::new("inproc");
    let out = sandbox.out("ip");
    let mut launcher = Command::new(env!("CARGO_BIN_EXE_trifocal-servo"))
        .arg("run")
        .arg(scenario("l2-hypercatadioptric"))
        .arg("--in-process")
        .arg("--out")
        .arg(&out)
        // Far longer than the test: it ends by the signal.
        .args(["--set", "t_end_s=3600", "--set", "timing.period_s=0.01"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the launcher starts");
    // It says it runs once the scenario is loaded and its signal handler is in place.
    let mut stderr = std::io::BufReader::new(launcher.stderr.take().unwrap());
    let mut said = String::new();
    while !said.contains("in-process ...") {
        assert!(stderr.read_line(&mut said).unwrap() > 0, "{said}");
    }
    signal(launcher.id(), libc::SIGTERM);
    let start = Instant::now();
    let status = loop {
        if let Some(s) = launcher.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < WATCHDOG,
            "the in-process run did not stop"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    std::io::Read::read_to_string(&mut stderr, &mut said).unwrap();
    assert_eq!(status.code(), Some(128 + libc::SIGTERM), "{said}");
    assert!(said.contains("interrupted"), "{said}");
    let s = summary(&out);
    assert!(s["failure"].as_str().unwrap().contains("(SIGTERM)"), "{s}");
    assert_eq!(s["steps"].as_u64(), Some(steps(&out).len() as u64));
}
