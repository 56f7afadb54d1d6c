//! Supervision: wait until every port of the graph is connected, send the start order, then
//! record the run from its topics and watch the children until the run ends, a child dies,
//! the run stalls or Ctrl-C arrives.

use std::time::{Duration, Instant};

use iceoryx2::prelude::CallbackProgression;
use trifocal_msgs::{Header, monotonic_ns, run_command, source};
use trifocal_pipeline::runner::Failure;
use trifocal_pipeline::scenario::{CameraOutput, Scenario};
use trifocal_runtime::assemble::{Outcome, RunAssembler};
use trifocal_runtime::graph::Graph;

use super::LaunchError;
use super::children::{self, Child};
use super::ports::Ports;
use super::restart::{Respawn, Restarts};

/// How long the services get to connect every port.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);
/// How often the launcher looks at its children while the run goes on.
const SUPERVISION_PERIOD: Duration = Duration::from_millis(50);

/// How the topics said the run ended, as the launcher's result.
fn ended(outcome: Outcome) -> Result<Option<Failure>, LaunchError> {
    match outcome {
        Outcome::Finished(failure) => Ok(failure),
        Outcome::CannotStart(e) => Err(LaunchError::Run(e)),
        Outcome::Stalled { frame_seq, detail } => Err(LaunchError::Stalled { frame_seq, detail }),
        Outcome::Malformed(m) => Err(LaunchError::Malformed(m)),
    }
}

/// Restarts per service that may restart, and the frames lost with the dead processes.
type RestartCounts = (Vec<(String, u32)>, u64);

/// Connects, starts and records the run until it ends, its steps into `steps`: how it ended,
/// its record and its restarts.
pub(super) fn supervise(
    scenario: &Scenario,
    steps: trifocal_pipeline::steps::StepLog,
    graph: &Graph,
    ports: &Ports,
    children: &mut [Child],
    respawn: &Respawn<'_>,
) -> Result<(Option<Failure>, RunAssembler, RestartCounts), LaunchError> {
    let mut restarts = Restarts::new(graph);
    // An image camera teaches and associates before it opens its topics (SIFT on two images:
    // seconds, more in a debug build or at high resolution).
    let connect_timeout = match scenario.camera.output {
        CameraOutput::Features => CONNECT_TIMEOUT,
        CameraOutput::Images => CONNECT_TIMEOUT * 4,
    };
    let deadline = Instant::now() + connect_timeout;
    let mut run = RunAssembler::with_steps(scenario, steps);
    loop {
        if trifocal_runtime::domain::termination_requested() {
            return Err(LaunchError::Interrupted);
        }
        children::check(children)?;
        // A service that cannot start publishes why before it exits (e.g. too few points).
        ports.drain_into(&mut run)?;
        if let Some(outcome) = run.advance() {
            let counts = restarts.finish(&run);
            return ended(outcome).map(|f| (f, run, counts));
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
    // The launcher's own watchdog, beyond the plant's: no new step for this long.
    let silence =
        Duration::from_secs_f64(scenario.timing.command_timeout_s) + Duration::from_secs(5);
    let mut last_progress = (0usize, Instant::now());
    let mut result: Option<Result<Option<Failure>, LaunchError>> = None;
    let waited = waitset.wait_and_process(|_| {
        let step = (|| {
            ports.drain_into(&mut run)?;
            if let Some(outcome) = run.advance() {
                return ended(outcome).map(Some);
            }
            if restarts.check(children, graph, ports, &mut run, respawn)? {
                // The restart took its backoff: the silence starts again.
                last_progress.1 = Instant::now();
            }
            if run.steps_recorded() != last_progress.0 {
                last_progress = (run.steps_recorded(), Instant::now());
            } else if last_progress.1.elapsed() > silence {
                return Err(LaunchError::Stalled {
                    frame_seq: run.next_seq(),
                    detail: format!("no step was recorded for {silence:?}"),
                });
            }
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
    drop(guards);
    let counts = restarts.finish(&run);
    match (result, waited) {
        (Some(r), _) => r.map(|f| (f, run, counts)),
        (None, Ok(_)) => Err(LaunchError::Interrupted),
        (None, Err(e)) => Err(LaunchError::Wait(format!("{e:?}"))),
    }
}
