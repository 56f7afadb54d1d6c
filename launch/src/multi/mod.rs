//! The multi-process run: the launcher claims an iceoryx2 domain, cleans what dead runs left,
//! spawns the processes of the run's graph ([`children`]), waits until every port is
//! connected, starts the plant, records the run from the topics and supervises the children
//! ([`supervise`]), stops them, and leaves nothing of the run in shared memory. The record it
//! returns is the same `RunRecord` the in-process runner produces, so the run directory is
//! written by the same code in both modes.

mod children;
mod ports;
mod restart;
mod supervise;

use std::path::Path;
use std::time::{Duration, Instant};

use trifocal_pipeline::runner::{
    Failure, Latency, ProcessUse, RecordingCheck, RunError, RunRecord, STAGES,
};
use trifocal_pipeline::scenario::{Scenario, TimingMode};
use trifocal_runtime::domain::{Domain, DomainError, DomainLock, clean_stale_domains};
use trifocal_runtime::graph::{END_TO_END, Graph};
use trifocal_runtime::ipc::IpcError;
use trifocal_runtime::service::{self, files, histogram_path, load_histogram};

/// Why a multi-process run did not produce a record.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error(transparent)]
    Scenario(#[from] trifocal_pipeline::scenario::InvalidValue),
    #[error(transparent)]
    Domain(#[from] DomainError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("{what} {}: {source}", path.display())]
    Io {
        what: &'static str,
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("cannot start the {name} service `{program}`: {source}")]
    Spawn {
        name: String,
        program: String,
        source: std::io::Error,
    },
    #[error("services.{name}.cpu = {cpu}: this machine has CPUs 0 to {}", cpus - 1)]
    NoSuchCpu {
        name: String,
        cpu: usize,
        cpus: usize,
    },
    #[error(
        "the services did not connect within {timeout:?}: {}; a process must open every topic \
         its [services.<name>] publishes / subscribes lists (or the built-in service's) name, \
         e.g. a camera that does not read GroundTruthPose (a real one) declares subscribes = [] \
         and runs in realtime",
        missing.join("; ")
    )]
    NotConnected {
        timeout: Duration,
        missing: Vec<String>,
    },
    #[error("waiting for the run: {0}")]
    Wait(String),
    #[error("{0}")]
    Internal(String),
    #[error("a malformed message: {0}")]
    Malformed(String),
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(
        "service `{name}` (pid {pid}) died during the run: {status}; the other services were \
         stopped (the robot with them)"
    )]
    ServiceDied {
        name: String,
        pid: u32,
        status: String,
    },
    #[error(
        "service `{name}` died during the run again ({status}) after {restarts} restarts: \
         services.{name}.max_restarts = {restarts} allows no more; the other services were \
         stopped (the robot with them)"
    )]
    RestartsExhausted {
        name: String,
        restarts: u32,
        status: String,
    },
    #[error("the run stalled at frame {frame_seq}: {detail}")]
    Stalled { frame_seq: u64, detail: String },
    #[error(
        "interrupted: every service was stopped ({})",
        trifocal_runtime::signals::signal_name(*signal)
    )]
    Interrupted { signal: i32 },
}

impl LaunchError {
    pub(crate) fn io(what: &'static str, path: &Path, source: std::io::Error) -> Self {
        LaunchError::Io {
            what,
            path: path.to_path_buf(),
            source,
        }
    }
}

/// A multi-process run that started: its record, and what ended it when the launcher did.
pub struct MultiRun {
    /// Every step recorded until the end; its `failure` says what ended the run.
    pub record: RunRecord,
    /// The launcher ended the run (a stall, a dead service, a signal): the error that sets
    /// the exit status, once the run directory is written.
    pub aborted: Option<LaunchError>,
}

/// Runs `scenario` as separate processes in `domain`, writing the services' logs and latency
/// files into `run_dir` (claimed by the caller and emptied of an earlier run's files:
/// [`crate::rundir::claim`]). An error: the run did not start (or could not be set up); once
/// it has started, whatever ends it, the record of its steps comes back ([`MultiRun`]).
pub fn run_multi_process(
    scenario: &Scenario,
    domain_name: &str,
    run_dir: &Path,
) -> Result<MultiRun, LaunchError> {
    let wall = Instant::now();
    let launcher_sent = trifocal_runtime::ipc::sent_per_topic();
    // Ctrl-C, SIGTERM and SIGHUP from here on are recorded, not fatal: the run stops its
    // services and cleans up. Ctrl-Z pauses the run (the services with the launcher).
    trifocal_runtime::signals::install(trifocal_runtime::signals::TerminalStop::Pause);
    trifocal_runtime::domain::quiet_iceoryx2_logs();
    let graph = Graph::new(scenario)?;
    let domain = Domain::new(domain_name)?;
    let cleanup = clean_stale_domains(&domain)?;
    for w in &cleanup.warnings {
        eprintln!("warning: {w}");
    }
    if cleanup.dead_nodes > 0 {
        eprintln!(
            "removed the stale resources of {} dead iceoryx2 node(s) left by earlier runs",
            cleanup.dead_nodes
        );
    }
    let lock = DomainLock::acquire(&domain)?;
    let cpus = trifocal_runtime::process::available_cpus();
    if let Some(s) = graph.services().iter().find(|s| s.cpu >= Some(cpus)) {
        return Err(LaunchError::NoSuchCpu {
            name: s.name.clone(),
            cpu: s.cpu.unwrap_or_default(),
            cpus,
        });
    }

    // The services read the resolved scenario; iox2 run from the run directory sees the domain.
    let text = scenario
        .to_toml_string()
        .map_err(|e| LaunchError::Internal(format!("cannot serialise the scenario: {e}")))?;
    let write = |path: &Path, bytes: &str| {
        std::fs::write(path, bytes).map_err(|e| LaunchError::io("cannot write", path, e))
    };
    write(&run_dir.join("scenario.toml"), &text)?;
    let config_dir = run_dir.join("config");
    std::fs::create_dir_all(&config_dir)
        .map_err(|e| LaunchError::io("cannot create", &config_dir, e))?;
    write(&config_dir.join("iceoryx2.toml"), &domain.iox2_config())?;
    // Each step is written as it is assembled: a run of any length in a fixed memory.
    let steps_csv = run_dir.join("steps.csv");
    let steps = trifocal_pipeline::steps::StepLog::writing(&steps_csv)
        .map_err(|e| LaunchError::io("cannot create", &steps_csv, e))?;

    // No `?` in here: whatever happens, the domain is cleaned below.
    let result = (|| {
        let node = domain.node("launcher")?;
        let ports = ports::Ports::new(&node, &graph, scenario.timing.mode == TimingMode::Lockstep)?;
        let spawned_at = Instant::now();
        let mut running = Vec::new();
        let mut spawned = Ok(());
        for s in graph.services() {
            match children::spawn(s, &domain, run_dir) {
                Ok(c) => running.push(c),
                Err(e) => {
                    spawned = Err(e);
                    break;
                }
            }
        }
        let respawn = restart::Respawn {
            domain: &domain,
            run_dir,
            lockstep: scenario.timing.mode == TimingMode::Lockstep,
        };
        let result = spawned.and_then(|()| {
            let supervised =
                supervise::supervise(scenario, steps, &graph, &ports, &mut running, &respawn);
            let (run, restarts) = (supervised.run, supervised.restarts);
            match supervised.ended {
                Ok(failure) => Ok((failure, None, run, restarts)),
                // A stage found the run impossible before its first step (too few points):
                // an error of the scenario, as in process, with no run to keep.
                Err(e @ LaunchError::Run(_)) => Err(e),
                // The run started: the steps before the end are kept, and the failure says
                // what ended it.
                Err(e) if supervised.started => Ok((
                    Some(Failure::Aborted(e.to_string())),
                    Some(e),
                    run,
                    restarts,
                )),
                Err(e) => Err(e),
            }
        });
        children::stop(&mut running);
        let wall_s = spawned_at.elapsed().as_secs_f64();
        result.map(|(failure, aborted, run, (restarts, frames_lost))| {
            let mut per_process: Vec<(String, f64)> = running
                .iter()
                .filter_map(|c| Some((c.name.clone(), c.status?.1)))
                .collect();
            per_process.push((
                "launcher".to_string(),
                trifocal_runtime::process::own_cpu_s(),
            ));
            let steady_state = running
                .iter()
                .filter(|c| graph.service(&c.name).is_none_or(|s| !s.is_recorder()))
                .filter_map(|c| {
                    let (frames, allocations, sent) = service::load_steady_state(run_dir, &c.name)?;
                    Some((c.name.clone(), frames, allocations, sent))
                })
                .collect();
            let processes = ProcessUse {
                per_process,
                steady_state,
                wall_s,
                recording: check_recording(&graph, run_dir, &launcher_sent).map(|mut r| {
                    // A process killed and started again wrote no counts of its own.
                    let restarted: Vec<&str> = restarts
                        .iter()
                        .filter(|(_, n)| *n > 0)
                        .map(|(name, _)| name.as_str())
                        .collect();
                    if !restarted.is_empty() && r.problem.is_none() {
                        r.problem = Some(format!(
                            "{} restarted: what the dead process sent is in the file but \
                             not in any count, so the file cannot be checked complete",
                            restarted.join(", ")
                        ));
                    }
                    r
                }),
                restarts,
                frames_lost,
            };
            (failure, aborted, run, processes)
        })
    })();

    // Every node of the run is gone: remove what the killed ones left, then the domain's
    // global_mgmt file, and forget the domain.
    let _ = domain.remove_dead_nodes();
    if domain.release_if_unused() {
        lock.forget();
    }
    let (failure, aborted, run, processes) = result?;
    let run = run.finish();
    if run.dropped > 0 {
        eprintln!(
            "note: {} frames were dropped (realtime: a stage that fell behind took the newest \
             sample, or control skipped a frame estimated against replaced reference views)",
            run.dropped
        );
    }
    // Counted from the recorded steps (every one of them), not from the frames the launcher
    // happened to see.
    let skipped = run.steps.skipped();
    if skipped > 0 {
        eprintln!("note: {skipped} invalid frames were counted and skipped");
    }
    let record = RunRecord {
        final_pose: run.final_pose,
        steps: run.steps,
        failure,
        images: run.images,
        latency: read_latency(&graph, run_dir),
        virtual_target: run.virtual_target,
        wall_s: wall.elapsed().as_secs_f64(),
        processes: Some(processes),
        rendered: None,
    };
    Ok(MultiRun { record, aborted })
}

/// The recorder's file in the run directory.
pub const RECORDING_FILE: &str = "run.mcap";

/// What the recorder wrote (`recorded.txt`) against what the processes sent (each one's
/// `sent_<name>.txt`, the launcher's own counters): `None` for a run without a recorder.
fn check_recording(
    graph: &Graph,
    run_dir: &Path,
    launcher_before: &[(trifocal_msgs::Topic, u64)],
) -> Option<RecordingCheck> {
    let recorder = graph.services().iter().find(|s| s.is_recorder())?;
    let path = run_dir.join(RECORDING_FILE);
    let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
    let written = files::load_topic_counts(&files::recorded_path(run_dir));
    let problem = written.is_none().then(|| {
        format!(
            "the recorder left no counts (it died or was killed: see logs/{}.jsonl); {} may be \
             cut short",
            recorder.name, RECORDING_FILE
        )
    });
    let written = written.unwrap_or_default();
    // Senders per topic: ours keep counts; a process of the user's own does not.
    let mut sent: std::collections::BTreeMap<&str, Option<u64>> = Default::default();
    for s in graph.services().iter().filter(|s| !s.is_recorder()) {
        let counts = files::load_topic_counts(&files::sent_path(run_dir, &s.name));
        for t in &s.publishes {
            let n = counts.as_ref().map(|c| {
                c.iter()
                    .find(|(name, _)| name == t.name)
                    .map_or(0, |(_, n)| *n)
            });
            let entry = sent.entry(t.name).or_insert(Some(0));
            *entry = entry.zip(n).map(|(a, b)| a + b);
        }
    }
    // This process may have run other runs before (a bench, a sweep): this run's part only.
    for (t, n) in trifocal_runtime::ipc::sent_per_topic() {
        let before = launcher_before
            .iter()
            .find(|(u, _)| *u == t)
            .map_or(0, |(_, n)| *n);
        let entry = sent.entry(t.name).or_insert(Some(0));
        *entry = entry.map(|a| a + n - before);
    }
    let topics = recorder
        .subscribes
        .iter()
        .map(|t| {
            let w = written
                .iter()
                .find(|(name, _)| name == t.name)
                .map_or(0, |(_, n)| *n);
            (t.name.to_owned(), w, sent.get(t.name).copied().flatten())
        })
        .collect();
    Some(RecordingCheck {
        file: RECORDING_FILE.to_owned(),
        bytes,
        topics,
        problem,
    })
}

/// The histograms the processes saved: every one of the graph's that wrote one (a process of
/// the user's own need not), and the end to end the plant measured (a plant of the user's own
/// need not either).
fn read_latency(graph: &Graph, run_dir: &Path) -> Latency {
    let mut latency = Latency::new();
    for name in graph.histograms() {
        let path = histogram_path(run_dir, name);
        if !path.exists() {
            // Ours always save one (the plant the end-to-end one too); a process of the
            // user's own need not.
            let owner = if name == END_TO_END { "plant" } else { name };
            let ours = graph.service(owner).is_some_and(|s| s.builtin_binary);
            if ours {
                eprintln!(
                    "warning: no latency for {name}: {} is missing",
                    path.display()
                );
            }
            continue;
        }
        match load_histogram(&path) {
            Ok(h) if name == END_TO_END => latency.end_to_end = h,
            Ok(h) => latency.stages.push((name.to_owned(), h)),
            Err(e) => eprintln!("warning: no latency for {name}: {e}"),
        }
    }
    // The pipeline's stages in its order, as in process; the user's processes after them.
    latency.stages.sort_by_key(|(name, _)| {
        STAGES
            .iter()
            .position(|s| s == name)
            .unwrap_or(STAGES.len())
    });
    latency
}
