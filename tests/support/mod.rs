//! What the end-to-end tests share: a domain and a scratch directory of their own per test,
//! the launcher run under a watchdog, and the run directory's files.

#![allow(dead_code)] // each test binary uses its own part of it

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// Longest any launcher of these tests may take (debug build, 2 busy cores).
pub const WATCHDOG: Duration = Duration::from_secs(120);

pub fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("launch/scenarios")
        .join(format!("{name}.toml"))
}

/// A test's own domain and scratch directory; on drop, the directory goes and the domain is
/// checked for leftovers by the test that asks.
pub struct Sandbox {
    pub domain: String,
    pub dir: PathBuf,
}

impl Sandbox {
    pub fn new(tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let domain = format!(
            "t{}_{}_{tag}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        let dir = std::env::temp_dir().join(format!("trifocal-e2e-{domain}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self { domain, dir }
    }

    pub fn out(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// Files of this domain in /dev/shm and iceoryx2's directory (there should be none once
    /// its runs are over).
    pub fn leftovers(&self) -> Vec<String> {
        let prefix = format!("tfs_{}.", self.domain);
        let mut found = Vec::new();
        for root in ["/dev/shm", "/tmp/iceoryx2"] {
            walk(Path::new(root), &mut |p| {
                if p.contains(&prefix) {
                    found.push(p.to_string());
                }
            });
        }
        found
    }

    /// `trifocal-servo run SCENARIO --domain D --out DIR ARGS...`, started.
    pub fn launch(&self, scenario_name: &str, out: &str, args: &[&str]) -> Child {
        Command::new(env!("CARGO_BIN_EXE_trifocal-servo"))
            .arg("run")
            .arg(scenario(scenario_name))
            .args(["--domain", &self.domain, "--out"])
            .arg(self.out(out))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the launcher starts")
    }

    /// Runs the launcher to the end (watchdog included): (status, stdout + stderr).
    pub fn run(&self, scenario_name: &str, out: &str, args: &[&str]) -> (ExitStatus, String) {
        finish(self.launch(scenario_name, out, args))
    }
}

impl Drop for Sandbox {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn walk(dir: &Path, f: &mut impl FnMut(&str)) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        f(&p.display().to_string());
        if p.is_dir() {
            walk(&p, f);
        }
    }
}

/// Waits for `child` under the watchdog (killed and failed beyond it), with its output.
pub fn finish(mut child: Child) -> (ExitStatus, String) {
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > WATCHDOG {
            let _ = child.kill();
            let _ = child.wait();
            // What it said until then: the only clue to where it hung.
            let mut text = String::new();
            for pipe in [
                child.stdout.take().map(|p| Box::new(p) as Box<dyn Read>),
                child.stderr.take().map(|p| Box::new(p) as Box<dyn Read>),
            ]
            .into_iter()
            .flatten()
            {
                let mut pipe = pipe;
                let _ = pipe.read_to_string(&mut text);
            }
            panic!("the launcher did not finish within {WATCHDOG:?}; it printed:\n{text}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut text = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut text)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut text)
        .unwrap();
    (status, text)
}

pub fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

pub fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&read(&dir.join("summary.json"))).unwrap()
}

/// The overrides of a short realtime run (below).
pub const SHORT_REALTIME: &[&str] = &[
    "--set",
    "timing.mode=\"realtime\"",
    "--set",
    "timing.period_s=0.02",
    "--set",
    "t_end_s=2",
    "--set",
    "initial_move.speed_mps=0.5",
];

/// A short realtime run (20 ms period, 2 s of law after an initial move of 1 m at 0.5 m/s,
/// `extra` arguments added): far too short to converge (tau is 90 s), so exit 3 with no failure,
/// and every frame recorded. Returns its summary.
pub fn short_realtime_run(sandbox: &Sandbox, extra: &[&str]) -> serde_json::Value {
    let args = [SHORT_REALTIME, extra].concat();
    let (status, text) = sandbox.run("l2-hypercatadioptric", "rt", &args);
    assert_eq!(status.code(), Some(3), "{text}");
    let s = summary(&sandbox.out("rt"));
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    let steps = s["steps"].as_u64().unwrap();
    // 2 s at 20 ms after an initial move of 1 m at 0.5 m/s.
    assert!((200..=215).contains(&steps), "{steps} steps: {text}");
    s
}
