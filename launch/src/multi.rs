//! The multi-process run: the launcher claims an iceoryx2 domain, cleans what dead runs left,
//! spawns the four services, waits until every port is connected, starts the plant, records
//! the run from the topics (telemetry, commands, ground truth, failures), supervises the
//! children, stops them, and leaves nothing of the run in shared memory. The record it returns
//! is the same `RunRecord` the in-process runner produces, so the run directory is written by
//! the same code in both modes.

use std::collections::{BTreeMap, VecDeque};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use glam::{DVec2, DVec3};
use trifocal_msgs::{self as msgs, Header, Message, monotonic_ns, run_command, source};
use trifocal_pipeline::control_stage::{StepPhase, Telemetry};
use trifocal_pipeline::frame::{Feature, FeatureFrame, ReferenceViews, VelocityCommand};
use trifocal_pipeline::runner::{
    Failure, Images, Latency, ProcessUse, RunError, RunLength, RunRecord, StepRecord, StepVerdict,
    VirtualTargetSummary,
};
use trifocal_pipeline::scenario::{Scenario, TimingMode};
use trifocal_runtime::convert::{
    ReportedEnd, command_from_msg, failure_from_msg, frame_from_msg, pose_at, pose_from_msg,
    references_from_msg, telemetry_from_msg,
};
use trifocal_runtime::domain::{Domain, DomainLock, clean_stale_domains};
use trifocal_runtime::ipc::{IpcNode, Publisher, Subscriber};
use trifocal_runtime::service::{self, histogram_path, load_histogram};

/// How long the services get to connect every port.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);
/// How long a service gets between SIGTERM and SIGKILL.
const STOP_GRACE: Duration = Duration::from_secs(5);
/// How often the launcher looks at its children while the run goes on.
const SUPERVISION_PERIOD: Duration = Duration::from_millis(50);

/// Why a multi-process run did not produce a record.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("{0}")]
    Setup(String),
    #[error(transparent)]
    Run(#[from] RunError),
    #[error(
        "service `{name}` (pid {pid}) died during the run: {status}; the other services were \
         stopped (the robot with them)"
    )]
    ServiceDied {
        name: &'static str,
        pid: u32,
        status: String,
    },
    #[error("the run stalled at frame {frame_seq}: {detail}")]
    Stalled { frame_seq: u64, detail: String },
    #[error("interrupted: every service was stopped")]
    Interrupted,
}

fn setup<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> LaunchError + '_ {
    move |e| LaunchError::Setup(format!("{what}: {e}"))
}

/// One service of the run.
struct Service {
    name: &'static str,
    child: Child,
    /// Set once it exited (on its own or stopped): its status and CPU time, s.
    status: Option<(ExitStatus, f64)>,
}

impl Service {
    /// Reaps the service if it has exited (`block`: wait for it), with its CPU time from
    /// wait4's resource usage (microsecond resolution; /proc's ticks are 10 ms).
    fn reap(&mut self, block: bool) -> Option<(ExitStatus, f64)> {
        if self.status.is_some() {
            return self.status;
        }
        self.status = trifocal_runtime::process::reap(self.child.id(), block);
        self.status
    }
}

fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit status {code}"),
        (None, Some(sig)) => format!("killed by signal {sig}{}", signal_name(sig)),
        _ => status.to_string(),
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGKILL => " (SIGKILL)",
        libc::SIGTERM => " (SIGTERM)",
        libc::SIGSEGV => " (SIGSEGV)",
        libc::SIGABRT => " (SIGABRT)",
        libc::SIGINT => " (SIGINT)",
        _ => "",
    }
}

/// Where a service's binary is: a path as given, else next to the launcher, else on PATH.
fn locate(binary: &str) -> PathBuf {
    let given = Path::new(binary);
    if given.components().count() > 1 {
        return given.to_path_buf();
    }
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
    {
        let next_to_us = dir.join(binary);
        if next_to_us.is_file() {
            return next_to_us;
        }
    }
    given.to_path_buf()
}

fn spawn(
    name: &'static str,
    binary: &str,
    domain: &Domain,
    run_dir: &Path,
    cpu: Option<usize>,
) -> Result<Service, LaunchError> {
    let path = locate(binary);
    let mut command = Command::new(&path);
    command
        .arg("--domain")
        .arg(domain.name())
        .arg("--scenario")
        .arg(run_dir.join("scenario.toml"))
        .arg("--run-dir")
        .arg(run_dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    // SAFETY: only async-signal-safe calls between fork and exec (setpgid, prctl, getppid,
    // sched_setaffinity).
    let launcher = std::process::id() as libc::pid_t;
    unsafe {
        command.pre_exec(move || {
            // Its own process group: Ctrl-C in the terminal reaches only the launcher, which
            // stops the services in order (SIGTERM, then SIGKILL after a grace period).
            if libc::setpgid(0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // A launcher that dies (even by SIGKILL) takes its services with it.
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The launcher died before the line above: nobody would ever stop this service.
            if libc::getppid() != launcher {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            if let Some(cpu) = cpu {
                service::pin_to_cpu(cpu)?;
            }
            Ok(())
        });
    }
    let child = command.spawn().map_err(|e| {
        LaunchError::Setup(format!(
            "cannot start the {name} service `{}`: {e}",
            path.display()
        ))
    })?;
    Ok(Service {
        name,
        child,
        status: None,
    })
}

/// The launcher's ports: everything it records, and the start order for the plant.
struct Ports {
    telemetry: Subscriber<msgs::Telemetry>,
    commands: Subscriber<msgs::VelocityCommand>,
    poses: Subscriber<msgs::GroundTruthPose>,
    failures: Subscriber<msgs::RunFailure>,
    references: Subscriber<msgs::ReferenceViews>,
    target_view: Subscriber<msgs::TargetView>,
    frames: Subscriber<msgs::FeatureFrame>,
    estimates: Subscriber<msgs::TensorEstimate>,
    /// Read by nobody: only there to count the odometry topic's ports before the start.
    odometry: Subscriber<msgs::Odometry>,
    run_control: Publisher<msgs::RunControl>,
    evented: bool,
}

impl Ports {
    /// `evented`: wake the launcher for every sample (lockstep, which runs too fast for a
    /// periodic drain); otherwise (realtime) the per-frame topics are read on the supervision
    /// tick, so that no service on the loop's critical path spends a wake-up on the recorder.
    fn new(node: &IpcNode, evented: bool) -> Result<Self, LaunchError> {
        let e = |e: trifocal_runtime::ipc::IpcError| LaunchError::Setup(e.to_string());
        let all = msgs::RECORDER_BUFFER;
        fn per_frame<M: Message>(
            node: &IpcNode,
            buffer: usize,
            evented: bool,
        ) -> Result<Subscriber<M>, trifocal_runtime::ipc::IpcError> {
            if evented {
                Subscriber::new(node, buffer)
            } else {
                Subscriber::polled(node, buffer)
            }
        }
        Ok(Self {
            telemetry: per_frame(node, all, evented).map_err(e)?,
            commands: per_frame(node, all, evented).map_err(e)?,
            poses: per_frame(node, all, evented).map_err(e)?,
            failures: Subscriber::new(node, msgs::RunFailure::TOPIC.buffer).map_err(e)?,
            references: Subscriber::new(node, msgs::ReferenceViews::TOPIC.buffer).map_err(e)?,
            target_view: Subscriber::new(node, 1).map_err(e)?,
            frames: per_frame(node, msgs::FeatureFrame::TOPIC.buffer, evented).map_err(e)?,
            estimates: per_frame(node, msgs::TensorEstimate::TOPIC.buffer, evented).map_err(e)?,
            odometry: Subscriber::polled(node, 1).map_err(e)?,
            run_control: Publisher::new(node).map_err(e)?,
            evented,
        })
    }

    /// The topics whose expected (publishers, subscribers) are not all connected yet, counting
    /// the launcher's own ports.
    fn missing(&self, synthetic_camera: bool) -> Vec<String> {
        let checks = [
            ("feature_frame", self.frames.connections(), (1, 3)),
            ("target_view", self.target_view.connections(), (1, 2)),
            ("reference_views", self.references.connections(), (1, 2)),
            ("tensor_estimate", self.estimates.connections(), (1, 2)),
            ("velocity_command", self.commands.connections(), (1, 2)),
            (
                "ground_truth_pose",
                self.poses.connections(),
                (1, 1 + usize::from(synthetic_camera)),
            ),
            ("telemetry", self.telemetry.connections(), (1, 1)),
            ("odometry", self.odometry.connections(), (1, 2)),
            ("run_control", self.run_control.connections(), (1, 1)),
            ("run_failure", self.failures.connections(), (3, 1)),
        ];
        checks
            .into_iter()
            .filter(|(_, (p, s), (wp, ws))| p < wp || s < ws)
            .map(|(name, (p, s), (wp, ws))| {
                format!("{name}: {p}/{wp} publishers, {s}/{ws} subscribers")
            })
            .collect()
    }
}

/// The run as the launcher sees it on the topics.
struct Recorder {
    lockstep: bool,
    length: RunLength,
    start_pose: trifocal_geometry::tensor::PlanarPose,
    telemetry: BTreeMap<u64, (Telemetry, StepPhase, u64)>,
    commands: BTreeMap<u64, VelocityCommand>,
    /// Lockstep: ground truth by frame.
    poses_by_seq: BTreeMap<u64, msgs::GroundTruthPose>,
    /// Realtime: the latest ground-truth samples, in order.
    pose_history: VecDeque<msgs::GroundTruthPose>,
    steps: Vec<StepRecord>,
    next_seq: u64,
    dropped: u64,
    /// A stage ended the run at this frame: steps before it count.
    failure_at: Option<(u64, Failure)>,
    done: Option<Result<Option<Failure>, LaunchError>>,
    final_pose: Option<trifocal_geometry::tensor::PlanarPose>,
    images: Images,
    virtual_target: Option<VirtualTargetSummary>,
    last_seq: LastSeq,
    recent_frames: VecDeque<(u64, Vec<Feature>)>,
    plain: FeatureFrame,
    refs: ReferenceViews,
}

/// Highest frame each stage has published, to name a silent one.
#[derive(Default)]
struct LastSeq {
    frame: Option<u64>,
    estimate: Option<u64>,
    command: Option<u64>,
}

impl Recorder {
    fn new(scenario: &Scenario) -> Self {
        Self {
            lockstep: scenario.timing.mode == TimingMode::Lockstep,
            length: RunLength::new(scenario),
            start_pose: scenario.start_pose(),
            telemetry: BTreeMap::new(),
            commands: BTreeMap::new(),
            poses_by_seq: BTreeMap::new(),
            pose_history: VecDeque::new(),
            steps: Vec::new(),
            next_seq: 0,
            dropped: 0,
            failure_at: None,
            done: None,
            final_pose: None,
            images: Images::default(),
            virtual_target: None,
            last_seq: LastSeq::default(),
            recent_frames: VecDeque::new(),
            plain: FeatureFrame::new(0, 0.0),
            refs: ReferenceViews::empty(),
        }
    }

    /// Reads every topic. Failures first: whatever a stage sent before its failure is then
    /// queued already.
    fn drain(&mut self, ports: &Ports) -> Result<(), LaunchError> {
        let ipc = |e: trifocal_runtime::ipc::IpcError| LaunchError::Setup(e.to_string());
        let mut reported = Vec::new();
        ports
            .failures
            .drain(|m| reported.push((m.header.seq, m.header.source, failure_from_msg(m))))
            .map_err(ipc)?;
        let mut bad = None;
        ports
            .telemetry
            .drain(|m| match telemetry_from_msg(m) {
                Ok((t, p)) => {
                    self.telemetry
                        .insert(m.header.seq, (t, p, m.header.capture_ns));
                }
                Err(e) => bad = Some(format!("telemetry {}: {e}", m.header.seq)),
            })
            .map_err(ipc)?;
        ports
            .commands
            .drain(|m| {
                self.last_seq.command = self.last_seq.command.max(Some(m.header.seq));
                self.commands.insert(m.header.seq, command_from_msg(m));
            })
            .map_err(ipc)?;
        ports
            .poses
            .drain(|m| {
                if self.lockstep {
                    self.poses_by_seq.insert(m.header.seq, *m);
                } else {
                    if self.pose_history.len() == 256 {
                        self.pose_history.pop_front();
                    }
                    self.pose_history.push_back(*m);
                }
            })
            .map_err(ipc)?;
        ports
            .references
            .drain(|m| match references_from_msg(m, &mut self.refs) {
                Ok(()) => {
                    if let Some(vt) = VirtualTargetSummary::from_references(&self.refs) {
                        self.images.virtual_target = self.refs.target.iter().collect();
                        self.virtual_target = Some(vt);
                    }
                }
                Err(e) => bad = Some(format!("reference views: {e}")),
            })
            .map_err(ipc)?;
        ports
            .target_view
            .drain(|m| {
                self.images.target = m.features().iter().map(feature).collect();
            })
            .map_err(ipc)?;
        ports
            .frames
            .drain(|m| {
                self.last_seq.frame = self.last_seq.frame.max(Some(m.header.seq));
                if frame_from_msg(m, &mut self.plain).is_ok() {
                    if m.header.seq == 0 {
                        self.images.initial = self.plain.features().to_vec();
                    }
                    // The last image is the frame of the last recorded step: keep the newest
                    // few frames until their steps are recorded (see `advance`).
                    // The oldest buffer is reused: no allocation per frame once four are held.
                    let mut features = match self.recent_frames.len() {
                        4 => self
                            .recent_frames
                            .pop_front()
                            .map(|(_, f)| f)
                            .unwrap_or_default(),
                        _ => Vec::new(),
                    };
                    features.clear();
                    features.extend_from_slice(self.plain.features());
                    self.recent_frames.push_back((m.header.seq, features));
                }
            })
            .map_err(ipc)?;
        ports
            .estimates
            .drain(|m| self.last_seq.estimate = self.last_seq.estimate.max(Some(m.header.seq)))
            .map_err(ipc)?;
        if let Some(e) = bad {
            return Err(LaunchError::Setup(format!("a malformed message: {e}")));
        }
        for (seq, from, end) in reported {
            self.report(seq, from, end);
        }
        self.advance();
        Ok(())
    }

    fn report(&mut self, seq: u64, from: u32, end: ReportedEnd) {
        if self.done.is_some() || self.failure_at.is_some() {
            return;
        }
        match end {
            ReportedEnd::Failed(f) => self.failure_at = Some((seq, f)),
            ReportedEnd::CannotStart(e) => self.done = Some(Err(LaunchError::Run(e))),
            ReportedEnd::Stalled {
                frame_seq,
                timeout_s,
            } => {
                let silent = match &self.last_seq {
                    l if l.frame.is_none_or(|s| s < frame_seq) => "the camera",
                    l if l.estimate.is_none_or(|s| s < frame_seq) => "the tensor service",
                    _ => "the control service",
                };
                self.done = Some(Err(LaunchError::Stalled {
                    frame_seq,
                    detail: format!(
                        "{silent} sent nothing for frame {frame_seq}; no command reached the plant within {timeout_s} s"
                    ),
                }));
            }
            ReportedEnd::Unknown { kind, text } => {
                self.failure_at = Some((
                    seq,
                    Failure::Control(format!("failure kind {kind} from source {from}: {text}")),
                ))
            }
        }
    }

    /// The pose at frame `seq` (captured at `capture_ns`) and after its command, when known.
    fn poses_of(
        &self,
        seq: u64,
        capture_ns: u64,
    ) -> Option<(
        trifocal_geometry::tensor::PlanarPose,
        trifocal_geometry::tensor::PlanarPose,
    )> {
        if self.lockstep {
            let at = self.poses_by_seq.get(&seq)?;
            let after = self.poses_by_seq.get(&(seq + 1))?;
            Some((pose_from_msg(at), pose_from_msg(after)))
        } else {
            // The first pose after this step's command (not the newest: the recorder reads the
            // topics in batches in realtime).
            let after = self.pose_history.iter().find(|p| p.header.seq > seq)?;
            let at = self
                .pose_history
                .iter()
                .rev()
                .find(|p| p.header.capture_ns <= capture_ns)
                .map_or(self.start_pose, |p| pose_at(p, capture_ns));
            Some((at, pose_from_msg(after)))
        }
    }

    /// Records every step whose samples are all in, in order, and decides the end.
    fn advance(&mut self) {
        while self.done.is_none() {
            let seq = self.next_seq;
            if let Some((at, failure)) = &self.failure_at
                && seq >= *at
            {
                self.final_pose = if self.lockstep {
                    self.poses_by_seq.get(&seq).map(pose_from_msg)
                } else {
                    self.pose_history.back().map(pose_from_msg)
                };
                self.done = Some(Ok(Some(failure.clone())));
                return;
            }
            let Some(&(telemetry, phase, capture_ns)) = self.telemetry.get(&seq) else {
                // Realtime: control skips frames it cannot use (lockstep never does), and
                // sends nothing once a stage has ended the run.
                if !self.lockstep {
                    let later = self.telemetry.range(seq..).next().map(|(&s, _)| s);
                    let failed_at = self.failure_at.as_ref().map(|(at, _)| *at);
                    if let Some(next) = later.into_iter().chain(failed_at).min() {
                        self.dropped += next - seq;
                        self.next_seq = next;
                        continue;
                    }
                }
                return;
            };
            let Some(&command) = self.commands.get(&seq) else {
                return;
            };
            let Some((pose, after)) = self.poses_of(seq, capture_ns) else {
                return;
            };
            self.telemetry.remove(&seq);
            self.commands.remove(&seq);
            if let Some((_, features)) = self.recent_frames.iter().find(|(s, _)| *s == seq) {
                self.images.last.clone_from(features);
            }
            self.steps.push(StepRecord {
                seq,
                pose,
                command,
                telemetry,
                phase,
            });
            self.next_seq = seq + 1;
            match self.length.after_step(seq, phase, telemetry.t_s, after) {
                StepVerdict::Continue => {}
                StepVerdict::Last => {
                    self.final_pose = Some(after);
                    self.done = Some(Ok(None));
                }
                StepVerdict::Failed(f) => {
                    self.final_pose = Some(after);
                    self.done = Some(Ok(Some(f)));
                }
            }
        }
    }
}

fn feature(f: &msgs::Feature) -> Feature {
    Feature {
        track_id: f.track_id,
        pixel: DVec2::from_array(f.pixel),
        bearing: DVec3::from_array(f.bearing),
    }
}

/// Runs `scenario` as separate processes in `domain`, writing the services' logs and latency
/// files into `run_dir`.
pub fn run_multi_process(
    scenario: &Scenario,
    domain_name: &str,
    run_dir: &Path,
) -> Result<RunRecord, LaunchError> {
    let wall = Instant::now();
    // Ctrl-C from here on is recorded, not fatal: the run stops its services and cleans up.
    trifocal_runtime::domain::install_signal_handler();
    trifocal_runtime::domain::quiet_iceoryx2_logs();
    let domain = Domain::new(domain_name).map_err(setup("domain"))?;
    let cleanup = clean_stale_domains(&domain).map_err(setup("cleaning stale resources"))?;
    for w in &cleanup.warnings {
        eprintln!("warning: {w}");
    }
    if cleanup.dead_nodes > 0 {
        eprintln!(
            "removed the stale resources of {} dead iceoryx2 node(s) left by earlier runs",
            cleanup.dead_nodes
        );
    }
    let lock = DomainLock::acquire(&domain).map_err(|e| LaunchError::Setup(e.to_string()))?;
    let cpus = service::available_cpus();
    if let Some((name, cpu)) = scenario
        .services
        .iter()
        .filter_map(|(name, s)| Some((name, s.cpu?)))
        .find(|&(_, c)| c >= cpus)
    {
        return Err(LaunchError::Setup(format!(
            "services.{name}.cpu = {cpu}: this machine has CPUs 0 to {}",
            cpus - 1
        )));
    }

    // The services read the resolved scenario; iox2 run from the run directory sees the domain.
    let text = scenario
        .to_toml_string()
        .map_err(setup("cannot serialise the scenario"))?;
    std::fs::write(run_dir.join("scenario.toml"), text)
        .map_err(setup("cannot write scenario.toml"))?;
    let config_dir = run_dir.join("config");
    std::fs::create_dir_all(&config_dir).map_err(setup("cannot create config/"))?;
    std::fs::write(config_dir.join("iceoryx2.toml"), domain.iox2_config())
        .map_err(setup("cannot write config/iceoryx2.toml"))?;
    for stage in ["camera", "tensor", "control", "plant", "end_to_end"] {
        let _ = std::fs::remove_file(histogram_path(run_dir, stage));
        let _ = std::fs::remove_file(service::steady_state_path(run_dir, stage));
    }

    // No `?` in here: whatever happens, the domain is cleaned below.
    let result = (|| {
        let node = domain
            .node("launcher")
            .map_err(|e| LaunchError::Setup(e.to_string()))?;
        let ports = Ports::new(&node, scenario.timing.mode == TimingMode::Lockstep)?;
        let cpu = |name: &str| scenario.services.get(name).and_then(|s| s.cpu);
        let camera = scenario
            .services
            .get("camera")
            .and_then(|s| s.command.as_ref()?.first().cloned())
            .unwrap_or_else(|| "trifocal-camera".to_owned());
        let mut services = Vec::new();
        let plan: [(&'static str, &str, Option<usize>); 4] = [
            ("plant", "trifocal-plant", cpu("plant")),
            ("control", "trifocal-control", cpu("control")),
            ("tensor", "trifocal-tensor", cpu("tensor")),
            ("camera", camera.as_str(), cpu("camera")),
        ];
        let spawned_at = Instant::now();
        let mut spawned = Ok(());
        for (name, binary, cpu) in plan {
            match spawn(name, binary, &domain, run_dir, cpu) {
                Ok(s) => services.push(s),
                Err(e) => {
                    spawned = Err(e);
                    break;
                }
            }
        }
        let result = spawned.and_then(|()| supervise(scenario, &ports, &mut services));
        stop(&mut services);
        let wall_s = spawned_at.elapsed().as_secs_f64();
        result.map(|(failure, recorder)| {
            let mut per_process: Vec<(String, f64)> = services
                .iter()
                .filter_map(|s| Some((s.name.to_string(), s.status?.1)))
                .collect();
            per_process.push((
                "launcher".to_string(),
                trifocal_runtime::process::own_cpu_s(),
            ));
            let steady_state = services
                .iter()
                .filter_map(|s| {
                    let (frames, allocations, sent) = service::load_steady_state(run_dir, s.name)?;
                    Some((s.name.to_string(), frames, allocations, sent))
                })
                .collect();
            let processes = ProcessUse {
                per_process,
                steady_state,
                wall_s,
            };
            (failure, recorder, processes)
        })
    })();

    // Every node of the run is gone: remove what the killed ones left, then the domain's
    // global_mgmt file, and forget the domain.
    let _ = domain.remove_dead_nodes();
    if domain.release_if_unused() {
        lock.forget();
    }
    let (failure, mut recorder, processes) = result?;
    let latency = read_latency(run_dir);
    if recorder.dropped > 0 {
        eprintln!(
            "note: {} frames were skipped by control (realtime)",
            recorder.dropped
        );
    }
    // Counted from the recorded steps (every one of them), not from the frames the recorder
    // happened to see.
    let skipped = recorder
        .steps
        .iter()
        .filter(|s| s.phase == StepPhase::Skipped)
        .count();
    if skipped > 0 {
        eprintln!("note: {skipped} invalid frames were counted and skipped");
    }
    Ok(RunRecord {
        final_pose: recorder.final_pose.unwrap_or(recorder.start_pose),
        steps: std::mem::take(&mut recorder.steps),
        failure,
        images: std::mem::take(&mut recorder.images),
        latency,
        virtual_target: recorder.virtual_target,
        wall_s: wall.elapsed().as_secs_f64(),
        processes: Some(processes),
    })
}

fn check_children(services: &mut [Service]) -> Result<(), LaunchError> {
    for s in services.iter_mut() {
        if s.status.is_some() {
            continue;
        }
        if let Some((status, _)) = s.reap(false) {
            return Err(LaunchError::ServiceDied {
                name: s.name,
                pid: s.child.id(),
                status: describe(status),
            });
        }
    }
    Ok(())
}

/// Connects, starts and records the run until it ends.
/// Returns how the run ended and its record.
fn supervise(
    scenario: &Scenario,
    ports: &Ports,
    services: &mut [Service],
) -> Result<(Option<Failure>, Recorder), LaunchError> {
    let synthetic = scenario
        .services
        .get("camera")
        .is_none_or(|s| s.command.is_none());
    let deadline = Instant::now() + CONNECT_TIMEOUT;
    let mut recorder = Recorder::new(scenario);
    loop {
        if trifocal_runtime::domain::termination_requested() {
            return Err(LaunchError::Interrupted);
        }
        check_children(services)?;
        // A service that cannot start publishes why before it exits (e.g. too few points).
        recorder.drain(ports)?;
        if let Some(done) = recorder.done.take() {
            return done.map(|f| (f, recorder));
        }
        let missing = ports.missing(synthetic);
        if missing.is_empty() {
            break;
        }
        if Instant::now() > deadline {
            return Err(LaunchError::Setup(format!(
                "the services did not connect within {CONNECT_TIMEOUT:?}: {}",
                missing.join("; ")
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    ports
        .run_control
        .send(|m| {
            m.header = Header::new(0, monotonic_ns(), source::LAUNCHER);
            m.command = run_command::START;
        })
        .map_err(|e| LaunchError::Setup(e.to_string()))?;

    let waitset = service::waitset().map_err(|e| LaunchError::Setup(e.to_string()))?;
    let attach = |l| {
        waitset
            .attach_notification(l)
            .map_err(|e| LaunchError::Setup(format!("{e:?}")))
    };
    let mut guards = vec![
        attach(ports.failures.listener())?,
        attach(ports.references.listener())?,
        attach(ports.target_view.listener())?,
    ];
    if ports.evented {
        guards.push(attach(ports.telemetry.listener())?);
        guards.push(attach(ports.commands.listener())?);
        guards.push(attach(ports.poses.listener())?);
        guards.push(attach(ports.frames.listener())?);
        guards.push(attach(ports.estimates.listener())?);
    }
    let _tick = waitset
        .attach_interval(SUPERVISION_PERIOD)
        .map_err(|e| LaunchError::Setup(format!("{e:?}")))?;
    // The launcher's own watchdog, beyond the plant's: no new step for this long.
    let silence =
        Duration::from_secs_f64(scenario.timing.command_timeout_s) + Duration::from_secs(5);
    let mut last_progress = (0usize, Instant::now());
    let mut outcome: Option<Result<Option<Failure>, LaunchError>> = None;
    let run = waitset.wait_and_process(|_| {
        let step = (|| {
            recorder.drain(ports)?;
            if recorder.done.is_none() {
                check_children(services)?;
            }
            if recorder.steps.len() != last_progress.0 {
                last_progress = (recorder.steps.len(), Instant::now());
            } else if last_progress.1.elapsed() > silence {
                return Err(LaunchError::Stalled {
                    frame_seq: recorder.next_seq,
                    detail: format!("no step was recorded for {silence:?}"),
                });
            }
            Ok(())
        })();
        match step {
            Err(e) => {
                outcome = Some(Err(e));
                iceoryx2::prelude::CallbackProgression::Stop
            }
            Ok(()) => match recorder.done.take() {
                Some(done) => {
                    outcome = Some(done);
                    iceoryx2::prelude::CallbackProgression::Stop
                }
                None => iceoryx2::prelude::CallbackProgression::Continue,
            },
        }
    });
    match (outcome, run) {
        (Some(done), _) => done.map(|f| (f, recorder)),
        (None, Ok(_)) => Err(LaunchError::Interrupted),
        (None, Err(e)) => Err(LaunchError::Setup(format!("waiting for the run: {e:?}"))),
    }
}

/// SIGTERM to every service still running, SIGKILL after the grace period.
fn stop(services: &mut [Service]) {
    for s in services.iter_mut().filter(|s| s.status.is_none()) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            libc::kill(s.child.id() as libc::pid_t, libc::SIGTERM);
        }
    }
    let deadline = Instant::now() + STOP_GRACE;
    for s in services.iter_mut().filter(|s| s.status.is_none()) {
        loop {
            if let Some((status, _)) = s.reap(false) {
                if !status.success() {
                    eprintln!(
                        "warning: service `{}` ended with {}",
                        s.name,
                        describe(status)
                    );
                }
                break;
            }
            if Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            } else {
                eprintln!("warning: service `{}` ignored SIGTERM: killed", s.name);
                // SAFETY: kill(2) on our own, not yet reaped, child.
                unsafe {
                    libc::kill(s.child.id() as libc::pid_t, libc::SIGKILL);
                }
                s.reap(true);
                break;
            }
        }
    }
}

/// The stages' histograms the services saved (an empty one for a service that saved none).
fn read_latency(run_dir: &Path) -> Latency {
    let mut latency = Latency::new();
    let slots: [(&str, &mut hdrhistogram::Histogram<u64>); 5] = [
        ("camera", &mut latency.camera),
        ("tensor", &mut latency.tensor),
        ("control", &mut latency.control),
        ("plant", &mut latency.plant),
        ("end_to_end", &mut latency.end_to_end),
    ];
    for (stage, slot) in slots {
        match load_histogram(&histogram_path(run_dir, stage)) {
            Ok(h) => *slot = h,
            Err(e) => eprintln!("warning: no latency for {stage}: {e}"),
        }
    }
    latency
}
