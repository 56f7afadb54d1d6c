//! The `trifocal-servo` command as a user runs it: exit statuses, the run directory, and clear
//! errors for bad scenarios.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_trifocal-servo"))
}

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("launch/scenarios")
        .join(format!("{name}.toml"))
}

/// A fresh directory under the system's temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("trifocal-cli-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("the binary runs")
}

/// Asserts the exit status, showing both streams when it differs.
fn assert_exit(o: &Output, code: i32) {
    assert_eq!(
        o.status.code(),
        Some(code),
        "{}{}",
        text(&o.stdout),
        text(&o.stderr)
    );
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn a_converged_run_writes_its_directory_and_exits_0() {
    let tmp = TempDir::new("ok");
    let out = tmp.0.join("run");
    let o = run(&[
        "run",
        scenario("l2-hypercatadioptric").to_str().unwrap(),
        "--in-process",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_exit(&o, 0);
    // "converged" is also in "NOT converged": the verdict is the line's last word.
    assert!(
        text(&o.stdout)
            .lines()
            .any(|l| l.trim_start().starts_with("final error") && l.ends_with(": converged")),
        "{}",
        text(&o.stdout)
    );
    assert!(!text(&o.stdout).contains("NOT converged"));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "scenario",
        "mode",
        "camera",
        "steps",
        "final_pose",
        "final_error",
        "converged",
        "failure",
        "max_abs_v_mps",
        "max_abs_w_dps",
        "latency_us",
        "budget_s",
        "within_budget",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(summary["mode"], "in-process");
    assert_eq!(summary["converged"], true);
    assert!(summary["final_error"]["position_m"].as_f64().unwrap() < 0.03);
    for stage in ["end_to_end", "camera", "tensor", "control", "plant"] {
        let p = &summary["latency_us"][stage];
        assert!(p["count"].as_u64().unwrap() > 300, "{stage}: {p}");
        assert!(p["p50"].as_f64().unwrap() <= p["max"].as_f64().unwrap());
    }
    for plot in ["path", "pose", "velocities", "outputs", "image"] {
        for ext in ["png", "svg"] {
            let f = out.join(format!("{plot}.{ext}"));
            assert!(
                std::fs::metadata(&f)
                    .map(|m| m.len() > 1000)
                    .unwrap_or(false),
                "{f:?}"
            );
        }
    }
    for stage in ["camera", "tensor", "control", "plant", "end_to_end"] {
        let hgrm = std::fs::read_to_string(out.join(format!("latency_{stage}.hgrm"))).unwrap();
        assert!(
            hgrm.contains("Percentile") && hgrm.contains("#[Max"),
            "{stage}"
        );
    }
    let csv = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(
        lines
            .next()
            .unwrap()
            .starts_with("seq,t_s,x_m,y_m,phi_deg,v_mps,w_dps")
    );
    assert_eq!(lines.count(), summary["steps"].as_u64().unwrap() as usize);
}

#[test]
fn a_run_that_does_not_converge_exits_3() {
    let tmp = TempDir::new("fail");
    let o = run(&[
        "run",
        scenario("l2-hypercatadioptric").to_str().unwrap(),
        "--in-process",
        "--set",
        "start=[8, -4, 0]",
        // Beside the target, without the approach: the published method fails.
        "--set",
        "approach.mode=off",
        "--out",
        tmp.0.to_str().unwrap(),
    ]);
    assert_exit(&o, 3);
    assert!(text(&o.stderr).contains("warning"), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("NOT converged"));
}

#[test]
fn bad_scenarios_exit_2_naming_the_key() {
    let tmp = TempDir::new("bad");
    let file = scenario("l1-perspective");
    for (set, needle) in [
        ("camera.zeta=1.5", "camera.zeta"),
        ("points.cuont=3", "points.cuont"),
        ("noise_px=abc", "noise_px"),
        ("start=[0, 0, 0]", "start"),
        // The process graph is checked with the file, in process too.
        (
            "services.camera.subscribes=[\"ground_truth\"]",
            "services.camera.subscribes",
        ),
        ("services.watch.cpu=0", "services.watch.command"),
        // A built-in service's process: its topics are the contract's, its CPU a number.
        (
            "services.camera.publishes=[\"velocity_command\"]",
            "services.camera.publishes",
        ),
        ("services.camera.cpu=-1", "services.camera.cpu"),
        ("services.camera.cpu=4096", "services.camera.cpu"),
        (
            "services.camera.env={ \"\" = \"1\" }",
            "services.camera.env",
        ),
        ("services.camera.command=\"\"", "services.camera.command"),
        // Frame 0 is the initial image: it cannot be faulted (in either mode).
        ("faults.nan_frames=[0]", "faults.nan_frames"),
        ("faults.empty_frames=[0, 5]", "faults.empty_frames"),
    ] {
        let o = run(&[
            "run",
            file.to_str().unwrap(),
            "--in-process",
            "--set",
            set,
            "--out",
            tmp.0.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "--set {set}");
        let err = text(&o.stderr);
        assert!(
            err.contains(needle) && err.contains("error"),
            "--set {set}: {err}"
        );
    }
    let missing = run(&["run", "no/such/file.toml", "--in-process"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(text(&missing.stderr).contains("no/such/file.toml"));
}

#[test]
fn the_table_command_covers_every_case() {
    let o = bin()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["table"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let rows = text(&o.stdout)
        .lines()
        .filter(|l| l.starts_with("| L"))
        .count();
    assert_eq!(rows, 3 * 3 * 2 * 2);
}

/// The latency harness runs every configuration and writes its report (timings are measured,
/// never asserted: this checks that each configuration ran and recorded every frame).
#[test]
fn bench_measures_every_configuration() {
    let tmp = TempDir::new("bench");
    let out = tmp.0.join("bench");
    let o = run(&["bench", "--frames", "100", "--out", out.to_str().unwrap()]);
    assert_exit(&o, 0);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("latency.json")).unwrap()).unwrap();
    let results = report["results"].as_array().unwrap();
    let kinds: Vec<(&str, &str)> = results
        .iter()
        .map(|r| {
            (
                r["kind"].as_str().unwrap(),
                r["placement"].as_str().unwrap(),
            )
        })
        .collect();
    assert!(kinds.contains(&("in-process", "none")), "{kinds:?}");
    assert!(kinds.contains(&("in-process", "paced")), "{kinds:?}");
    for placement in ["none", "one-core"] {
        assert!(kinds.contains(&("pipeline", placement)), "{kinds:?}");
    }
    assert!(kinds.contains(&("hop", "same-core")), "{kinds:?}");
    for r in results {
        let name = r["name"].as_str().unwrap();
        // Every frame recorded (HdrHistogram may add coordinated-omission corrections on
        // top); a hop sender that wakes late skips grid points instead of bursting, which a
        // loaded debug build does often.
        // The 30 ms hops (images, and the frame for comparison) send 20 samples at --frames 100.
        let least = match (r["kind"].as_str(), r["period_us"].as_u64()) {
            (Some("hop"), Some(30_000)) => 10,
            (Some("hop"), _) => 50,
            _ => 100,
        };
        assert!(r["count"].as_u64().unwrap() >= least, "{name}: {r}");
        let p = ["p50_us", "p90_us", "p99_us", "p999_us", "max_us"].map(|k| r[k].as_f64().unwrap());
        assert!(
            p[0] > 0.0 && p.windows(2).all(|w| w[0] <= w[1]),
            "{name}: {p:?}"
        );
        assert!(out.join(format!("{name}.hgrm")).is_file(), "{name}");
    }
    assert!(report["derived"]["hops_implied"].as_f64().is_some());
    // The overhead is measured from the floor paced as the pipeline.
    assert_eq!(report["derived"]["floor"], "in-process-paced");
    assert!(out.join("latency.png").is_file() && out.join("latency.svg").is_file());
    assert!(text(&o.stdout).contains("| pipeline-one-core | iceoryx2 | one-core |"));
}

/// `render` writes what the simulated camera sees at the target and at the start, as PNG files
/// of the camera's size, and refuses a start outside the room before rendering anything.
#[test]
fn render_writes_the_target_and_start_views() {
    let tmp = TempDir::new("render");
    let out = tmp.0.join("frames");
    let path = scenario("l2-hypercatadioptric");
    let o = run(&[
        "render",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_exit(&o, 0);
    let mut views = Vec::new();
    for name in ["target", "start"] {
        let img = trifocal_vision::png::read_png(&out.join(format!("{name}.png"))).unwrap();
        assert_eq!((img.width(), img.height()), (800, 600));
        views.push(img);
    }
    assert_ne!(views[0], views[1], "the two views differ");
    assert!(text(&o.stdout).contains("rendered in"));

    let o = run(&[
        "render",
        path.to_str().unwrap(),
        "--out",
        tmp.0.join("outside").to_str().unwrap(),
        "--set",
        "start=[20, 0, 0]",
    ]);
    assert_exit(&o, 2);
    let err = text(&o.stderr);
    assert!(
        err.contains("is not inside the room") && err.contains("world.x_min_m"),
        "{err}"
    );
    assert!(!tmp.0.join("outside").exists());
}

/// A CPU that the machine does not have is refused before any process starts, naming the key
/// and the CPUs there are.
#[test]
fn a_service_pinned_to_a_missing_cpu_is_refused() {
    let tmp = TempDir::new("cpu");
    let o = run(&[
        "run",
        scenario("l1-hypercatadioptric").to_str().unwrap(),
        "--domain",
        &format!("cli_cpu_{}", std::process::id()),
        "--set",
        "services.camera.cpu=1000",
        "--out",
        tmp.0.to_str().unwrap(),
    ]);
    assert_exit(&o, 2);
    let err = text(&o.stderr);
    assert!(
        err.contains("services.camera.cpu = 1000: this machine has CPUs 0 to"),
        "{err}"
    );
    assert!(!tmp.0.join("summary.json").exists());
}

/// Fewer than 12 points in view at the start is an impossible scenario: exit 2 with the count,
/// in either mode, before anything moves.
#[test]
fn fewer_than_12_visible_points_exits_2() {
    let tmp = TempDir::new("few");
    for extra in [
        &["--in-process"][..],
        &["--domain", &format!("cli_few_{}", std::process::id())],
    ] {
        let mut args = vec![
            "run",
            // The same start as closed_loop.rs's too_few_visible_points_is_a_clear_error.
            scenario("l2-perspective")
                .to_str()
                .unwrap()
                .to_owned()
                .leak(),
            "--set",
            "points.count=12",
            "--set",
            "start=[4, -9, 80]",
            "--out",
        ];
        args.push(tmp.0.to_str().unwrap());
        args.extend_from_slice(extra);
        let o = run(&args);
        assert_exit(&o, 2);
        let err = text(&o.stderr);
        assert!(
            err.contains("of the scene's points are visible") && err.contains("12"),
            "{extra:?}: {err}"
        );
        assert!(!tmp.0.join("summary.json").exists(), "{extra:?}");
    }
}

/// A bad `--domain` is the option's error, not the scenario file's.
#[test]
fn an_invalid_domain_is_an_error_of_the_option() {
    let file = scenario("l1-hypercatadioptric");
    let o = run(&["run", file.to_str().unwrap(), "--domain", "a/b"]);
    assert_exit(&o, 2);
    let err = text(&o.stderr);
    assert!(
        err.contains("--domain") && err.contains("invalid domain name `a/b`"),
        "{err}"
    );
    assert!(
        !err.contains(file.to_str().unwrap()),
        "blamed on the scenario file: {err}"
    );
}

/// `sweep` runs every start and writes its table, its statistics and a steps.csv per start.
#[test]
fn sweep_runs_every_start_and_writes_its_tables() {
    let tmp = TempDir::new("sweep");
    let out = tmp.0.join("sweep");
    let o = run(&[
        "sweep",
        scenario("l2-hypercatadioptric").to_str().unwrap(),
        "--starts",
        "4",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_exit(&o, 0);
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4, "{csv}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(report["total"], 4, "{report}");
    let converged = report["converged"].as_u64().unwrap();
    assert!(
        text(&o.stdout).contains(&format!("{converged} of 4 starts converged")),
        "{}",
        text(&o.stdout)
    );
    // Starts behind or in front of the target within 5-15 m converge with the approach: the
    // README's 100 of 100 at this noise; a sweep that converges none is broken.
    assert!(converged >= 1, "{report}");
    let per_start = std::fs::read_dir(out.join("starts"))
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".csv"))
        .count();
    assert_eq!(per_start, 4);
}
