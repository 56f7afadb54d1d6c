//! Supervision: wait until every port of the graph is connected, send the start order, then
//! record the run from its topics and watch the children until the run ends, a child dies,
//! the run stalls or a signal asks it to stop. Ctrl-Z (SIGTSTP) pauses the run: the children's
//! groups are stopped, then the launcher; `fg` (SIGCONT) continues them and the watchdog counts
//! from there.
//!
//! Whatever ends it, the supervisor hands back the run assembled so far with how it ended, so
//! the run directory keeps every step recorded before the end.

use std::time::{Duration, Instant};

use iceoryx2::prelude::CallbackProgression;
use trifocal_msgs::{Header, monotonic_ns, run_command, source};
use trifocal_pipeline::runner::Failure;
use trifocal_pipeline::scenario::{CameraOutput, Scenario, TimingMode};
use trifocal_runtime::assemble::{Outcome, RunAssembler, Stage, StageOutputs};
use trifocal_runtime::graph::Graph;
use trifocal_runtime::signals;

use super::LaunchError;
use super::children::{self, Child};
use super::ports::Ports;
use super::restart::{Respawn, Restarts};

/// How long the services get to connect every port.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);
/// How often the launcher looks at its children while the run goes on.
const SUPERVISION_PERIOD: Duration = Duration::from_millis(50);
/// Lockstep: the launcher's backstop beyond the plant's own watchdog (which names the silent
/// stage itself, unless the plant is the silent one).
const LOCKSTEP_BACKSTOP: Duration = Duration::from_secs(5);

/// A supervised run: what the topics recorded, and how it ended.
pub(super) struct Supervised {
    pub(super) run: RunAssembler,
    /// The start order was sent: the run has steps to keep, whatever ended it.
    pub(super) started: bool,
    /// `Ok`: it ran to its end, or a stage ended it (the failure). `Err`: the launcher ended it
    /// (a stall, a dead service, a signal) or it never started.
    pub(super) ended: Result<Option<Failure>, LaunchError>,
    /// Restarts per service that may restart, and the frames lost with the dead processes.
    pub(super) restarts: (Vec<(String, u32)>, u64),
}

/// How the topics said the run ended, as the launcher's result.
fn ended(outcome: Outcome) -> Result<Option<Failure>, LaunchError> {
    match outcome {
        Outcome::Finished(failure) => Ok(failure),
        Outcome::CannotStart(e) => Err(LaunchError::Run(e)),
        Outcome::Stalled { frame_seq, detail } => Err(LaunchError::Stalled { frame_seq, detail }),
        Outcome::Malformed(m) => Err(LaunchError::Malformed(m)),
    }
}

/// Connects, starts and records the run until it ends, its steps into `steps`.
pub(super) fn supervise(
    scenario: &Scenario,
    steps: trifocal_pipeline::steps::StepLog,
    graph: &Graph,
    ports: &Ports,
    children: &mut [Child],
    respawn: &Respawn<'_>,
) -> Supervised {
    let mut run = RunAssembler::with_steps(scenario, steps);
    let mut restarts = Restarts::new(graph);
    let mut started = false;
    let ended =
        connect_and_start(scenario, graph, ports, children, &mut run).and_then(|before_start| {
            match before_start {
                Some(end) => Ok(end),
                None => {
                    started = true;
                    watch(
                        scenario,
                        graph,
                        ports,
                        children,
                        &mut run,
                        &mut restarts,
                        respawn,
                    )
                }
            }
        });
    let restarts = restarts.finish(&run);
    Supervised {
        run,
        started,
        ended,
        restarts,
    }
}

/// A termination signal ends the run; a pause request pauses it (returns how long).
fn signals_between_events(children: &[Child]) -> Result<Option<Duration>, LaunchError> {
    if let Some(signal) = signals::termination_signal() {
        return Err(LaunchError::Interrupted { signal });
    }
    Ok(pause_if_asked(children))
}

/// Ctrl-Z: the children's groups are stopped, then the launcher itself, until SIGCONT (`fg`,
/// `bg`, `kill -CONT`); then the children are continued. How long the pause lasted.
fn pause_if_asked(children: &[Child]) -> Option<Duration> {
    if !signals::take_pause_request() {
        return None;
    }
    let began = Instant::now();
    children::pause(children);
    eprintln!("paused: every service is stopped; `fg` (SIGCONT) resumes the run");
    signals::stop_self();
    // The continue that woke us is this pause's, not a stop from outside.
    let _ = signals::take_resumed();
    children::resume(children);
    let paused = began.elapsed();
    eprintln!("resumed after {:.1} s", paused.as_secs_f64());
    Some(paused)
}

/// Until every port is connected, then the start order. `Some`: the run ended before it
/// started (a service reported that it cannot start).
fn connect_and_start(
    scenario: &Scenario,
    graph: &Graph,
    ports: &Ports,
    children: &mut [Child],
    run: &mut RunAssembler,
) -> Result<Option<Option<Failure>>, LaunchError> {
    // An image camera teaches and associates before it opens its topics (SIFT on two images:
    // seconds, more in a debug build or at high resolution).
    let connect_timeout = match scenario.camera.output {
        CameraOutput::Features => CONNECT_TIMEOUT,
        CameraOutput::Images => CONNECT_TIMEOUT * 4,
    };
    let mut deadline = Instant::now() + connect_timeout;
    loop {
        if let Some(paused) = signals_between_events(children)? {
            deadline += paused;
        }
        children::check(children)?;
        // A service that cannot start publishes why before it exits (e.g. too few points).
        ports.drain_into(run)?;
        if let Some(outcome) = run.advance() {
            return ended(outcome).map(Some);
        }
        let missing = ports.missing(graph);
        if missing.is_empty() {
            break;
        }
        if Instant::now() > deadline {
            return Err(LaunchError::NotConnected {
                timeout: connect_timeout,
                missing,
            });
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    ports.run_control.send(|m| {
        m.header = Header::new(0, monotonic_ns(), source::LAUNCHER);
        m.command = run_command::START;
    })?;
    Ok(None)
}

/// The launcher's own watchdog: no new step for `timeout`.
struct Watchdog {
    timeout: Duration,
    lockstep: bool,
    /// Steps recorded at the last progress, when it was, and what each stage had sent then.
    steps: usize,
    since: Instant,
    outputs: StageOutputs,
}

impl Watchdog {
    fn new(scenario: &Scenario) -> Self {
        let lockstep = scenario.timing.mode == TimingMode::Lockstep;
        let timeout = if lockstep {
            Duration::from_secs_f64(scenario.timing.command_timeout_s) + LOCKSTEP_BACKSTOP
        } else {
            Duration::from_secs_f64(scenario.timing.stall_timeout_s)
        };
        Self {
            timeout,
            lockstep,
            steps: 0,
            since: Instant::now(),
            outputs: StageOutputs::default(),
        }
    }

    /// A pause is no silence: count from now.
    fn restart(&mut self) {
        self.since = Instant::now();
    }

    fn check(&mut self, run: &RunAssembler, graph: &Graph) -> Result<(), LaunchError> {
        if run.steps_recorded() != self.steps {
            self.steps = run.steps_recorded();
            self.since = Instant::now();
            self.outputs = run.outputs();
            return Ok(());
        }
        if self.since.elapsed() <= self.timeout {
            return Ok(());
        }
        let frame_seq = run.next_seq();
        // Lockstep: each stage waits for the one before, so the silent one is the first with
        // nothing for this frame. Realtime: the camera ticks on its own clock and the stages
        // before the silent one go on: it is the first that sent nothing since the last step.
        let silent = if self.lockstep {
            run.silent_at(frame_seq)
        } else {
            run.outputs().first_silent_since(&self.outputs)
        };
        let timeout = self.timeout;
        let detail = match silent {
            Some(stage) => {
                let topic = stage.topic();
                let by = publisher(graph, stage)
                    .map_or_else(|| stage.label().to_owned(), |name| format!("`{name}`"));
                let others = match stage {
                    Stage::Camera => String::new(),
                    _ if self.lockstep => String::new(),
                    _ => " while the stages before it went on".to_owned(),
                };
                format!(
                    "{by} ({}) published no {} for {timeout:?}{others}: no step was recorded",
                    stage.label(),
                    topic.name
                )
            }
            None => format!(
                "every stage kept publishing, but no step could be recorded for {timeout:?}"
            ),
        };
        Err(LaunchError::Stalled { frame_seq, detail })
    }
}

/// The process of the graph that publishes `stage`'s output (the tracker, in an image run).
fn publisher(graph: &Graph, stage: Stage) -> Option<&str> {
    let topic = stage.topic();
    graph
        .services()
        .iter()
        .find(|s| s.publishes.iter().any(|t| t.name == topic.name))
        .map(|s| s.name.as_str())
}

/// Records the started run until it ends; a dead service whose policy allows it is started
/// again.
fn watch(
    scenario: &Scenario,
    graph: &Graph,
    ports: &Ports,
    children: &mut [Child],
    run: &mut RunAssembler,
    restarts: &mut Restarts,
    respawn: &Respawn<'_>,
) -> Result<Option<Failure>, LaunchError> {
    let waitset = trifocal_runtime::ipc::waitset()?;
    let attach = |l| {
        waitset
            .attach_notification(l)
            .map_err(|e| LaunchError::Wait(format!("{e:?}")))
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
        .map_err(|e| LaunchError::Wait(format!("{e:?}")))?;
    let mut watchdog = Watchdog::new(scenario);
    let mut result: Option<Result<Option<Failure>, LaunchError>> = None;
    let end = loop {
        let waited = waitset.wait_and_process(|_| {
            let step = (|| {
                if signals_between_events(children)?.is_some() {
                    watchdog.restart();
                }
                ports.drain_into(run)?;
                if let Some(outcome) = run.advance() {
                    return ended(outcome).map(Some);
                }
                if restarts.check(children, graph, ports, run, respawn)? {
                    // The restart took its backoff: the silence starts again.
                    watchdog.restart();
                }
                // Stopped from outside (SIGSTOP, then SIGCONT): the silence was ours.
                if signals::take_resumed() {
                    watchdog.restart();
                }
                watchdog.check(run, graph)?;
                Ok(None)
            })();
            match step {
                Ok(None) => CallbackProgression::Continue,
                Ok(Some(failure)) => {
                    result = Some(Ok(failure));
                    CallbackProgression::Stop
                }
                Err(e) => {
                    result = Some(Err(e));
                    CallbackProgression::Stop
                }
            }
        });
        if let Some(r) = result.take() {
            break r;
        }
        // A signal woke the wait (EINTR): a termination ends the run, a pause pauses it, any
        // other (SIGCONT, SIGWINCH ...) is no reason to stop.
        match (waited, signals_between_events(children)) {
            (_, Err(e)) => break Err(e),
            (Err(e), _) => break Err(LaunchError::Wait(format!("{e:?}"))),
            (Ok(_), Ok(Some(_))) => watchdog.restart(),
            (Ok(_), Ok(None)) => {}
        }
    };
    drop(guards);
    end
}
