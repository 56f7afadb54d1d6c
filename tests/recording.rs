//! `run --record` (the recorder service writes run.mcap), `replay run.mcap` and `info run.mcap`
//! end to end: a lockstep recording holds every message sent and replays bit for bit (its
//! estimates, reference views, commands and telemetry, and the run directory's steps.csv); a
//! realtime recording replays given the same inputs in the same order; a cut or damaged file
//! replays up to where it breaks, a file that is not a recording is a clear error.

use std::path::Path;
use std::process::Command;
use std::sync::Mutex;

mod support;
use support::{Sandbox, read, summary};

const LAUNCHER: &str = env!("CARGO_BIN_EXE_trifocal-servo");

/// One test at a time: a realtime run shares the 2 cores with nothing else.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// `trifocal-servo ARGS...`: (exit code, stdout + stderr).
fn launcher(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(LAUNCHER).args(args).output().unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.code(), text)
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&read(path)).unwrap()
}

/// The recording of a run holds every message its processes sent.
fn assert_complete(run: &Path, text: &str) {
    let s = summary(run);
    let r = &s["recording"];
    assert_eq!(r["complete"], true, "{r}\n{text}");
    assert_eq!(r["lost"], 0, "{r}");
    for topic in [
        "feature_frame",
        "tensor_estimate",
        "velocity_command",
        "telemetry",
    ] {
        let t = &r["topics"][topic];
        assert_eq!(t["written"], t["sent"], "{topic}: {r}");
        assert!(
            t["written"].as_u64().unwrap() >= s["steps"].as_u64().unwrap(),
            "{topic}: {r}"
        );
    }
    assert!(text.contains("every message sent is in it"), "{text}");
}

/// `replay FILE --out OUT ARGS`: (exit code, output, replay.json).
fn replay(file: &Path, out: &Path, args: &[&str]) -> (Option<i32>, String, serde_json::Value) {
    let mut all = vec![
        "replay",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    all.extend_from_slice(args);
    let (code, text) = launcher(&all);
    let report = json(&out.join("replay.json"));
    (code, text, report)
}

fn topic<'a>(report: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    report["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == name)
        .unwrap_or_else(|| panic!("no {name} in {report}"))
}

#[test]
fn a_lockstep_recording_holds_every_message_and_replays_bit_for_bit() {
    let _one = serial();
    // Two cases and seeds: the claim is about the recording, not one lucky run.
    for (case, seed) in [("l2-hypercatadioptric", "1"), ("l3-paracatadioptric", "2")] {
        let sandbox = Sandbox::new("reclock");
        let seed_set = format!("seed={seed}");
        let (status, text) = sandbox.run(case, "run", &["--record", "--set", &seed_set]);
        assert_eq!(status.code(), Some(0), "{case}: {text}");
        let run = sandbox.out("run");
        assert_complete(&run, &text);
        let file = run.join("run.mcap");
        let steps = summary(&run)["steps"].as_u64().unwrap();

        for from in ["tensor", "control"] {
            let out = sandbox.out(&format!("replay-{from}"));
            let (code, text, report) = replay(&file, &out, &["--from-stage", from]);
            assert_eq!(code, Some(0), "{case} from {from}: {text}");
            assert_eq!(report["identical"], true, "{report}");
            assert_eq!(report["ended_early"], false, "{report}");
            let names: Vec<&str> = report["topics"]
                .as_array()
                .unwrap()
                .iter()
                .map(|t| t["topic"].as_str().unwrap())
                .collect();
            let expected: &[&str] = match from {
                "tensor" => &[
                    "tensor_estimate",
                    "reference_views",
                    "velocity_command",
                    "telemetry",
                    "run_failure",
                ],
                _ => &[
                    "reference_views",
                    "velocity_command",
                    "telemetry",
                    "run_failure",
                ],
            };
            assert_eq!(names, expected);
            for t in report["topics"].as_array().unwrap() {
                assert_eq!(t["recorded"], t["replayed"], "{t}");
                assert_eq!(t["recorded"], t["identical"], "{t}");
            }
            let commands = topic(&report, "velocity_command")["identical"]
                .as_u64()
                .unwrap();
            assert!(commands >= steps, "{commands} commands for {steps} steps");
            assert_eq!(
                topic(&report, "reference_views")["identical"],
                2,
                "{report}"
            );
            // The run directory again, from the recording alone.
            assert_eq!(
                read(&out.join("steps.csv")),
                read(&run.join("steps.csv")),
                "{case}"
            );
            let again = summary(&out);
            assert_eq!(again["final_pose"], summary(&run)["final_pose"]);
            assert_eq!(again["converged"], true);
            // Latency from the recorded stamps: every command's.
            let e2e = again["latency_us"]["end_to_end"]["count"].as_u64().unwrap();
            assert!(e2e >= steps, "{e2e} latencies for {steps} steps");
            assert!(out.join("path.png").is_file() && out.join("estimate.png").is_file());
        }

        let (code, text) = launcher(&["info", file.to_str().unwrap()]);
        assert_eq!(code, Some(0), "{text}");
        for expect in [
            "/feature_frame",
            "/velocity_command",
            "trifocal_servo/msg/Telemetry",
            "lockstep mode",
            "converged: true",
            "complete: true",
        ] {
            assert!(text.contains(expect), "{expect} not in:\n{text}");
        }
        assert!(sandbox.leftovers().is_empty(), "{:?}", sandbox.leftovers());
    }
}

#[test]
fn a_realtime_recording_replays_given_the_same_inputs() {
    let _one = serial();
    let sandbox = Sandbox::new("recrt");
    let (status, text) = sandbox.run(
        "l2-hypercatadioptric",
        "rt",
        &[&["--record"], support::SHORT_REALTIME].concat(),
    );
    // Far too short to converge: exit 3, no failure.
    assert_eq!(status.code(), Some(3), "{text}");
    let run = sandbox.out("rt");
    let s = summary(&run);
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    // Realtime may lose a message only if the recorder falls 1024 small messages or 64
    // frames behind: at 50 Hz it does not.
    assert_complete(&run, &text);
    let out = sandbox.out("replay");
    let (code, text, report) = replay(&run.join("run.mcap"), &out, &[]);
    assert!(matches!(code, Some(0 | 3)), "{text}");
    // An estimate depends on its frame and the reference views it was computed with, which
    // the recording names: every one is reproduced, whatever the timing was.
    let estimates = topic(&report, "tensor_estimate");
    assert_eq!(estimates["recorded"], estimates["identical"], "{report}");
    assert!(estimates["identical"].as_u64().unwrap() >= s["steps"].as_u64().unwrap());
    // Control joins each estimate with the odometry it had: the recording's order gives it
    // the same one unless a sample was published between an estimate and control's read.
    let commands = topic(&report, "velocity_command");
    let (rec, same) = (
        commands["recorded"].as_u64().unwrap(),
        commands["identical"].as_u64().unwrap(),
    );
    assert!(
        same * 10 >= rec * 9,
        "{same} of {rec} commands reproduced: {report}"
    );
    println!("realtime replay: {same} of {rec} commands identical; {report}");
    assert_eq!(summary(&out)["steps"], s["steps"]);
}

#[test]
fn a_cut_or_damaged_recording_replays_up_to_where_it_breaks() {
    let _one = serial();
    let sandbox = Sandbox::new("reccut");
    let (status, text) = sandbox.run("l1-hypercatadioptric", "run", &["--record"]);
    assert_eq!(status.code(), Some(0), "{text}");
    let run = sandbox.out("run");
    let whole = std::fs::read(run.join("run.mcap")).unwrap();
    let steps = summary(&run)["steps"].as_u64().unwrap();

    // Cut: what a killed recorder leaves (no summary, no footer).
    let cut = sandbox.out("cut.mcap");
    std::fs::write(&cut, &whole[..whole.len() * 6 / 10]).unwrap();
    let out = sandbox.out("replay-cut");
    let (code, text, report) = replay(&cut, &out, &[]);
    // Exit 0: all it holds is reproduced; the report says where it ends.
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("cut short"), "{text}");
    assert_eq!(report["ended_early"], true, "{report}");
    // Everything it holds is reproduced.
    for t in report["topics"].as_array().unwrap() {
        assert_eq!(t["differing"], 0, "{t}");
        assert_eq!(t["only_replayed"], 0, "{t}");
        assert_eq!(t["only_recorded"], 0, "{t}");
    }
    let replayed = summary(&out)["steps"].as_u64().unwrap();
    assert!(
        replayed > steps / 4 && replayed < steps,
        "{replayed} of {steps} steps"
    );
    let full = read(&run.join("steps.csv"));
    let part = read(&out.join("steps.csv"));
    assert!(
        full.starts_with(&part),
        "the cut run's steps are the run's first ones"
    );
    let (code, text) = launcher(&["info", cut.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains("cut short") && text.contains("/feature_frame"),
        "{text}"
    );

    // A damaged chunk: reading stops there, with the reason. The byte flipped is in the middle
    // of the first chunk (a byte of an index between chunks is not checked by any CRC).
    let mut damaged = whole.clone();
    let at = middle_of_first_chunk(&damaged);
    damaged[at] ^= 0x5a;
    let bad = sandbox.out("damaged.mcap");
    std::fs::write(&bad, &damaged).unwrap();
    let (code, text) = launcher(&["info", bad.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("damaged"), "{text}");

    // Not a recording at all, or missing: exit 2 with the file named.
    for (file, expect) in [
        (run.join("steps.csv"), "not an MCAP file"),
        (run.join("nothing.mcap"), "nothing.mcap"),
    ] {
        for verb in ["replay", "info"] {
            let (code, text) = launcher(&[verb, file.to_str().unwrap()]);
            assert_eq!(code, Some(2), "{verb}: {text}");
            assert!(text.contains(expect), "{verb}: {text}");
            assert!(!text.contains("panicked"), "{text}");
        }
    }
    // Options of an image-folder replay are refused for a run.mcap, and the other way round.
    let (code, text) = launcher(&[
        "replay",
        run.join("run.mcap").to_str().unwrap(),
        "--recorded-pace",
    ]);
    assert_eq!(code, Some(2), "{text}");
    assert!(
        text.contains("--recorded-pace is for an image folder"),
        "{text}"
    );
    // An in-process run has no messages to record.
    let (code, text) = launcher(&[
        "run",
        support::scenario("l1-hypercatadioptric").to_str().unwrap(),
        "--in-process",
        "--record",
        "--out",
        sandbox.out("inproc").to_str().unwrap(),
    ]);
    assert_eq!(code, Some(2), "{text}");
    assert!(text.contains("drop --in-process"), "{text}");
}

/// The middle of the first chunk record of an MCAP file: opcode 0x06, a little-endian u64 body
/// length, the body; the record after it starts with a known opcode (message index 0x07, or
/// another chunk).
fn middle_of_first_chunk(file: &[u8]) -> usize {
    (8..file.len().saturating_sub(9))
        .find_map(|at| {
            let len = u64::from_le_bytes(file[at + 1..at + 9].try_into().unwrap()) as usize;
            let next = at.checked_add(9)?.checked_add(len)?;
            (file[at] == 0x06
                && len > 1000
                && next < file.len()
                && matches!(file[next], 0x06 | 0x07))
            .then_some(at + 9 + len / 2)
        })
        .expect("a chunk in the recording")
}
