//! Supervised restart end to end (`[services.<name>] restart = "on-failure"`, docs/CONTRACT.md,
//! "Restarts"): kill -9 of the tensor or the control service mid-run, in lockstep and in a
//! short realtime run; the launcher starts it again, the restarted stage goes on where the dead
//! one was, and the summary counts the restarts and the frames lost. Past `max_restarts` the
//! run fails naming the service; without a policy a death ends the run as before. Every kill
//! waits for a real sign that the law runs (the test's own subscriber sees control's telemetry
//! of a tracking step), not for a sleep.

use std::path::Path;
use std::time::{Duration, Instant};

use trifocal_msgs::{self as msgs, phase};
use trifocal_runtime::domain::Domain;
use trifocal_runtime::ipc::Subscriber;

mod support;
use support::{SHORT_REALTIME, Sandbox, WATCHDOG, finish, read, service_pid, summary};

/// Lines of `log` (a service's `logs/<name>.jsonl`) that contain `text`.
fn log_lines(log: &Path, text: &str) -> usize {
    std::fs::read_to_string(log)
        .map(|s| s.lines().filter(|l| l.contains(text)).count())
        .unwrap_or(0)
}

/// Waits until `log` holds `count` lines with `text`, under the watchdog.
fn wait_for_log(log: &Path, text: &str, count: usize) {
    let start = Instant::now();
    while log_lines(log, text) < count {
        assert!(
            start.elapsed() < WATCHDOG,
            "{} never held {count} lines with {text:?}",
            log.display()
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn kill9(pid: u32) {
    // SAFETY: kill(2) on a process of this test's launcher.
    let r = unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
    assert_eq!(r, 0, "kill {pid}: the service had already ended");
}

/// `--set services.NAME.restart="on-failure"` with a short backoff, and `max_restarts`.
fn policy(name: &str, max_restarts: u32) -> Vec<String> {
    [
        format!("services.{name}.restart=\"on-failure\""),
        format!("services.{name}.restart_backoff_s=0.2"),
        format!("services.{name}.max_restarts={max_restarts}"),
    ]
    .into_iter()
    .flat_map(|set| ["--set".to_owned(), set])
    .collect()
}

/// Control's log line when it announces reference views: the second (virtual) set means the
/// law runs.
const REFERENCES_PUBLISHED: &str = "reference views published";

/// Waits, with a subscriber of the test's own in the run's domain, until control has sent the
/// telemetry of a few tracking steps (the law runs, away from the steps that announce
/// reference views). The subscriber is gone when this returns: the run's domain is left as
/// the launcher leaves it.
fn wait_for_tracking(sandbox: &Sandbox, steps: usize) {
    trifocal_runtime::domain::quiet_iceoryx2_logs();
    let domain = Domain::new(&sandbox.domain).unwrap();
    let node = domain.node("restart_test").unwrap();
    let telemetry = Subscriber::<msgs::Telemetry>::polled(&node, msgs::RECORDER_BUFFER).unwrap();
    let start = Instant::now();
    let mut tracking = 0;
    while tracking < steps {
        telemetry
            .drain(|m| tracking += usize::from(m.phase == phase::TRACK))
            .unwrap();
        assert!(start.elapsed() < WATCHDOG, "no tracking step was seen");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Starts a run with `args`, kills `service` once the law runs, and returns the run's exit
/// status and output.
fn kill_mid_run(
    sandbox: &Sandbox,
    out: &str,
    service: &str,
    args: &[String],
) -> (Option<i32>, String) {
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let child = sandbox.launch("l2-hypercatadioptric", out, &args);
    let binary = format!("trifocal-{service}");
    let pid = service_pid(child.id(), &binary, None);
    wait_for_log(
        &sandbox.out(out).join("logs/control.jsonl"),
        REFERENCES_PUBLISHED,
        2,
    );
    wait_for_tracking(sandbox, 5);
    kill9(pid);
    let (status, text) = finish(child);
    (status.code(), text)
}

/// The frames of `steps.csv`, in order.
fn step_seqs(dir: &Path) -> Vec<u64> {
    let csv = read(&dir.join("steps.csv"));
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|c| *c == "seq")
        .expect("a seq column");
    lines
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect()
}

fn check_restarted(s: &serde_json::Value, service: &str, text: &str) {
    let r = &s["restarts"];
    assert_eq!(r["per_service"][service], 1, "{text}");
    assert_eq!(r["total"], 1, "{text}");
    assert!(
        text.contains(&format!("service `{service}` died during the run"))
            && text.contains(&format!("service `{service}` started again")),
        "{text}"
    );
    // The printed summary says it too.
    let lost = r["frames_lost"].as_u64().unwrap();
    assert!(
        text.contains(&format!("restarts: 1 ({service} 1), {lost} frames lost")),
        "{text}"
    );
}

fn lockstep_restart(service: &str) {
    let sandbox = Sandbox::new(&format!("ls_{service}"));
    let (code, text) = kill_mid_run(&sandbox, "run", service, &policy(service, 2));
    assert_eq!(code, Some(0), "{text}");
    let s = summary(&sandbox.out("run"));
    assert_eq!(s["converged"], true, "{text}");
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    check_restarted(&s, service, &text);
    // The frame in flight was exposed again: every frame has its step, none twice.
    let seqs = step_seqs(&sandbox.out("run"));
    assert!(
        seqs.iter().enumerate().all(|(i, &q)| q == i as u64),
        "steps.csv is not every frame once: {seqs:?}"
    );
    assert!(
        s["restarts"]["frames_lost"].as_u64().unwrap() <= 1,
        "{text}"
    );
    if service == "control" {
        // The restarted process went on from the dead one's checkpoint (its log follows the
        // dead one's).
        let log = sandbox.out("run").join("logs/control.jsonl");
        assert_eq!(log_lines(&log, "restored from the checkpoint"), 1, "{text}");
    }
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

#[test]
fn lockstep_kill_of_the_tensor_service_is_restarted_and_the_run_converges() {
    lockstep_restart("tensor");
}

#[test]
fn lockstep_kill_of_control_is_restarted_from_its_checkpoint_and_the_run_converges() {
    lockstep_restart("control");
}

fn realtime_restart(service: &str) {
    let sandbox = Sandbox::new(&format!("rt_{service}"));
    let args: Vec<String> = SHORT_REALTIME
        .iter()
        .map(|a| a.to_string())
        .chain(policy(service, 2))
        .collect();
    let (code, text) = kill_mid_run(&sandbox, "run", service, &args);
    // A short realtime run is too short to converge (support::SHORT_REALTIME): exit 3, no
    // failure.
    assert_eq!(code, Some(3), "{text}");
    let s = summary(&sandbox.out("run"));
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    check_restarted(&s, service, &text);
    // 0.2 s of backoff at 20 ms a frame, at least, went by without a step.
    let lost = s["restarts"]["frames_lost"].as_u64().unwrap();
    assert!(lost >= 10, "{lost} frames lost: {text}");
    // The run went on after the restart: steps after the gap, the law's 2 s to the end.
    let seqs = step_seqs(&sandbox.out("run"));
    let gap = seqs
        .windows(2)
        .map(|w| w[1] - w[0])
        .max()
        .unwrap_or_default();
    assert!(gap >= 10, "no outage in steps.csv: {seqs:?}");
    let after = seqs.windows(2).position(|w| w[1] - w[0] == gap).unwrap();
    assert!(
        seqs.len() - after > 5,
        "no steps after the restart: {seqs:?}"
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

#[test]
fn realtime_kill_of_the_tensor_service_is_restarted_and_the_run_goes_on() {
    realtime_restart("tensor");
}

#[test]
fn realtime_kill_of_control_is_restarted_and_the_run_goes_on() {
    realtime_restart("control");
}

#[test]
fn a_death_past_max_restarts_ends_the_run_naming_the_service() {
    let sandbox = Sandbox::new("max");
    let args = policy("control", 1);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let child = sandbox.launch("l2-hypercatadioptric", "run", &args);
    let log = sandbox.out("run").join("logs/control.jsonl");
    let first = service_pid(child.id(), "trifocal-control", None);
    wait_for_log(&log, REFERENCES_PUBLISHED, 2);
    wait_for_tracking(&sandbox, 5);
    kill9(first);
    // The restarted control has taken a step from the checkpoint: kill it too.
    wait_for_log(&log, "restored from the checkpoint", 1);
    let second = service_pid(child.id(), "trifocal-control", Some(first));
    kill9(second);
    let (status, text) = finish(child);
    assert_eq!(status.code(), Some(2), "{text}");
    assert!(
        text.contains("service `control` died during the run again")
            && text.contains("services.control.max_restarts = 1"),
        "{text}"
    );
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}

#[test]
fn without_a_policy_a_killed_stage_ends_the_lockstep_run_as_before() {
    let sandbox = Sandbox::new("never");
    let (code, text) = kill_mid_run(&sandbox, "run", "tensor", &[]);
    assert_eq!(code, Some(2), "{text}");
    assert!(
        text.contains("service `tensor` (pid ") && text.contains("died during the run"),
        "{text}"
    );
    assert!(!text.contains("started again"), "{text}");
    assert_eq!(sandbox.leftovers(), Vec::<String>::new());
}
