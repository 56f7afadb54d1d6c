//! What the end-to-end tests share: a domain and a scratch directory of their own per test,
//! the launcher run under a watchdog, and the run directory's files.

#![allow(dead_code)] // each test binary uses its own part of it

use std::collections::BTreeSet;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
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
    /// Pids of the processes this sandbox started (launchers, hand-started services) and of
    /// their descendants, as far as [`Sandbox::launch`]'s watcher saw them: iceoryx2 names a
    /// node's directory after its creator's pid, and an emptied directory carries no prefix.
    pids: Arc<Mutex<BTreeSet<u32>>>,
    /// When the sandbox began: a node directory older than that is not its own, whatever its
    /// creator's pid says (pids wrap at `/proc/sys/kernel/pid_max`, 32768 by default, and a
    /// test whose shell forks a `sleep` every 50 ms reuses many of them).
    begun: std::time::SystemTime,
}

/// iceoryx2's root folder (its default configuration, which every domain uses).
pub const ICEORYX2_ROOT: &str = "/tmp/iceoryx2";

impl Sandbox {
    pub fn new(tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let domain = format!(
            "t{}_{}_{tag}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        Self::in_domain(&domain, tag)
    }

    /// A sandbox whose runs use `domain` (e.g. `default`, the domain of `launch/run.sh`),
    /// with a scratch directory of its own.
    pub fn in_domain(domain: &str, tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let dir = std::env::temp_dir().join(format!(
            "trifocal-e2e-{domain}-{}-{}-{tag}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self {
            domain: domain.to_string(),
            dir,
            pids: Arc::default(),
            begun: std::time::SystemTime::now(),
        }
    }

    pub fn out(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The file prefix of the domain's iceoryx2 files; `None` for the default domain, whose
    /// prefix (`iox2_`) every iceoryx2 program on the machine shares.
    pub fn prefix(&self) -> Option<String> {
        (self.domain != trifocal_runtime::domain::DEFAULT_DOMAIN)
            .then(|| format!("tfs_{}.", self.domain))
    }

    /// Counts `pid` (a process the test started by hand in the domain) and its descendants as
    /// this sandbox's: their iceoryx2 nodes are the domain's.
    pub fn track(&self, pid: u32) {
        self.pids.lock().unwrap().insert(pid);
        watch_descendants(pid, self.pids.clone());
    }

    /// What the domain's runs left behind (there should be nothing once they are over):
    /// - files carrying the domain's prefix anywhere in /dev/shm and iceoryx2's root folder
    ///   (`nodes/`, `services/`, ...);
    /// - node directories (`nodes/<id>/`, named after the creator's pid) created since the
    ///   sandbox began by a process of this sandbox that is gone, even empty ones;
    /// - the default domain: nodes of this sandbox's processes still listed in the domain.
    pub fn leftovers(&self) -> Vec<String> {
        let mut found = Vec::new();
        if let Some(prefix) = self.prefix() {
            for root in ["/dev/shm", ICEORYX2_ROOT] {
                walk(Path::new(root), &mut |p| {
                    if p.file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with(&prefix))
                    {
                        found.push(p.display().to_string());
                    }
                });
            }
        }
        let pids = self.pids.lock().unwrap().clone();
        let nodes = Path::new(ICEORYX2_ROOT).join("nodes");
        for e in std::fs::read_dir(&nodes).into_iter().flatten().flatten() {
            let path = e.path();
            if !path.is_dir() {
                continue;
            }
            let Some(creator) = node_dir_creator(&path) else {
                continue;
            };
            // Birth time where the file system keeps it, else the last change (later still).
            let made = e
                .metadata()
                .and_then(|m| m.created().or_else(|_| m.modified()));
            // A second's slack: file times come from a coarse clock.
            let since_begun = made.is_ok_and(|t| t + Duration::from_secs(1) >= self.begun);
            if pids.contains(&creator) && !alive(creator) && since_begun {
                let mut inside = Vec::new();
                walk(&path, &mut |p| inside.push(p.display().to_string()));
                found.push(format!("{}/ holding {inside:?}", path.display()));
            }
        }
        if self.prefix().is_none() {
            for (pid, state) in default_domain_nodes() {
                if pids.contains(&pid) {
                    found.push(format!("a {state} node of pid {pid} in the default domain"));
                }
            }
        }
        found.sort();
        found.dedup();
        found
    }

    /// `trifocal-servo run SCENARIO --domain D --out DIR ARGS...`, started; the launcher and
    /// every process it starts are tracked as the sandbox's.
    pub fn launch(&self, scenario_name: &str, out: &str, args: &[&str]) -> Child {
        let child = Command::new(env!("CARGO_BIN_EXE_trifocal-servo"))
            .arg("run")
            .arg(scenario(scenario_name))
            .args(["--domain", &self.domain, "--out"])
            .arg(self.out(out))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the launcher starts");
        self.track(child.id());
        child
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

/// The pid of the process that created an iceoryx2 node directory: its name is the node's
/// `UniqueSystemId` as a decimal u128 (iceoryx2-bb-posix 0.10, `#[repr(C)]`: seconds,
/// nanoseconds, pid, counter, from the low bits up).
pub fn node_dir_creator(dir: &Path) -> Option<u32> {
    let id: u128 = dir.file_name()?.to_str()?.parse().ok()?;
    Some((id >> 64) as u32)
}

/// The nodes of the default domain: (creator pid, "live" or "dead").
fn default_domain_nodes() -> Vec<(u32, &'static str)> {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    let domain =
        trifocal_runtime::domain::Domain::new(trifocal_runtime::domain::DEFAULT_DOMAIN).unwrap();
    let mut nodes = Vec::new();
    let _ = Node::<ipc::Service>::list(domain.config(), |state| {
        let (id, label) = match &state {
            NodeState::Alive(v) => (v.id().value(), "live"),
            NodeState::Dead(v) => (v.id().value(), "dead"),
            NodeState::Inaccessible(id) => (id.value(), "inaccessible"),
            NodeState::Undefined(id) => (id.value(), "undefined"),
        };
        nodes.push(((id >> 64) as u32, label));
        CallbackProgression::Continue
    });
    nodes
}

/// Whether a process `pid` runs (a zombie does not).
pub fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|stat| {
        stat.rfind(')')
            .and_then(|i| stat[i + 1..].split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X")
    })
}

/// Direct children of `pid` (of every thread of it).
pub fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task"))
        .into_iter()
        .flatten()
        .flatten()
    {
        if let Ok(list) = std::fs::read_to_string(task.path().join("children")) {
            out.extend(
                list.split_whitespace()
                    .filter_map(|p| p.parse::<u32>().ok()),
            );
        }
    }
    out
}

/// The children of `parent` with their command names (`/proc/<pid>/comm`, cut to 15
/// characters: "trifocal-contro").
pub fn children_of(parent: u32) -> Vec<(u32, String)> {
    children(parent)
        .into_iter()
        .filter_map(|pid| {
            let comm = std::fs::read_to_string(format!("/proc/{pid}/comm")).ok()?;
            Some((pid, comm.trim_end().to_owned()))
        })
        .collect()
}

/// Waits until the launcher `launcher` runs `binary` (`trifocal-tensor`) in a process other
/// than `not` (a restarted one): its pid.
pub fn service_pid(launcher: u32, binary: &str, not: Option<u32>) -> u32 {
    let start = Instant::now();
    loop {
        if let Some((pid, _)) = children_of(launcher)
            .into_iter()
            .find(|(pid, comm)| binary.starts_with(comm.as_str()) && Some(*pid) != not)
        {
            return pid;
        }
        assert!(start.elapsed() < WATCHDOG, "{binary} never appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Adds the descendants of `root` to `pids` until `root` ends (a thread polling /proc).
fn watch_descendants(root: u32, pids: Arc<Mutex<BTreeSet<u32>>>) {
    std::thread::spawn(move || {
        while alive(root) {
            let mut todo = vec![root];
            while let Some(p) = todo.pop() {
                for c in children(p) {
                    pids.lock().unwrap().insert(c);
                    todo.push(c); // known or not, its own children may be new
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    });
}

fn walk(dir: &Path, f: &mut impl FnMut(&Path)) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        f(&p);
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
///
/// How many frames fit in the run depends on the machine (a loaded one misses camera ticks),
/// so the behaviour is checked instead: steps.csv holds one row per frame, in order, and every
/// frame missing from it is one the launcher reports as dropped (a stage that fell behind takes
/// the newest sample: realtime); and the law ran to its end (`t_end_s`).
pub fn short_realtime_run(sandbox: &Sandbox, extra: &[&str]) -> serde_json::Value {
    let args = [SHORT_REALTIME, extra].concat();
    let (status, text) = sandbox.run("l2-hypercatadioptric", "rt", &args);
    assert_eq!(status.code(), Some(3), "{text}");
    let s = summary(&sandbox.out("rt"));
    assert_eq!(s["failure"], serde_json::Value::Null, "{text}");
    let steps = s["steps"].as_u64().unwrap();
    let csv = read(&sandbox.out("rt").join("steps.csv"));
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len() as u64, steps, "{text}");
    let seqs: Vec<u64> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
    assert_eq!(seqs.first(), Some(&0), "{text}");
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "frames out of order: {seqs:?}"
    );
    let missing: u64 = seqs.windows(2).map(|w| w[1] - w[0] - 1).sum();
    assert_eq!(
        missing,
        dropped_frames(&text),
        "frames missing and not reported: {text}"
    );
    // The initial move (t_s empty or NaN), then the law from t = 0 to its end, 2 s.
    let last_t: f64 = rows.last().unwrap()[1].parse().unwrap();
    // The camera's clock decides the last frame: within a frame of the end, or two when the
    // last one was dropped.
    assert!(
        last_t >= 2.0 - 2.0 * 0.02 - 1e-9,
        "the law stopped at t = {last_t} s: {text}"
    );
    assert!(
        rows.iter().any(|r| r[13] == "initial-move")
            && rows.iter().any(|r| r[13] == "track" || r[13] == "rotate"),
        "phases: {csv}"
    );
    s
}

/// The frames a realtime run reports as dropped (its "note: N frames were dropped"), 0 if none.
pub fn dropped_frames(text: &str) -> u64 {
    text.lines()
        .find_map(|l| l.strip_prefix("note: ")?.split_once(" frames were dropped"))
        .map_or(0, |(n, _)| n.trim().parse().unwrap())
}
