//! The service harness: what every service binary does around its loop, written once. A
//! service is a [`Service`]: it opens its ports and builds its stage in [`Service::new`], names
//! the one listener that wakes it and, if any, its next deadline; [`main`] does the rest:
//! - the command line every service takes ([`ServiceArgs`], the launcher passes all of it);
//! - logging: a JSON-lines file in the run directory plus stderr ([`logging`]);
//! - the loop: a first pass without waiting (a sample may be queued already), then waits on
//!   the listener until it is notified, the deadline passes or SIGTERM / SIGINT arrives
//!   ([`wait_on`]), never busy;
//! - per frame ([`Work`]): the stage-time histogram and the steady-state allocation count;
//! - on exit: the histograms and the counts saved into the run directory ([`files`]), and the
//!   exit status (0 after a clean stop, 1 with the error logged).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use trifocal_pipeline::scenario::Scenario;

use crate::domain::{DEFAULT_DOMAIN, Domain};
use crate::ipc::IpcNode;

pub mod files;
pub mod logging;
mod steady;

pub use files::{
    histogram_path, load_histogram, load_steady_state, steady_state_path, write_histogram,
};
pub use logging::LOG_ENV;
pub use trifocal_pipeline::runner::{latency_histogram, record_ns};

/// The command line every service takes (the launcher passes all of it).
#[derive(Clone, Debug, Parser)]
pub struct ServiceArgs {
    /// The iceoryx2 domain of the run.
    #[arg(long, default_value = DEFAULT_DOMAIN)]
    pub domain: String,
    /// The run's scenario (the launcher writes the resolved one into the run directory).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Where the log (`logs/<service>.jsonl`) and the latency histogram
    /// (`latency_<service>.hdr`) go. Without it: stderr only, no files.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
}

/// The environment variable in which the launcher passes every process the name the graph
/// gives it (`[services.<name>]`).
pub const SERVICE_NAME_ENV: &str = "TRIFOCAL_SERVICE";

/// Set (to the number of the restart, from 1) in the environment of a process the launcher
/// starts again during a run (`[services.<name>] restart = "on-failure"`): its log goes on
/// after the dead one's.
pub const RESTART_ENV: &str = "TRIFOCAL_RESTART";

/// Set (to the number of the restart, from 1) in the environment of a control process the
/// launcher starts again during a run, when it holds a checkpoint to hand over: the process
/// takes no step before it has restored it (docs/CONTRACT.md, "Restarts").
pub const RESTORE_ENV: &str = "TRIFOCAL_RESTORE";

/// A service's start-up state.
pub struct ServiceContext {
    /// The name the graph gives it (`TRIFOCAL_SERVICE`), else [`Service::NAME`]: its node, log,
    /// latency and steady-state files.
    pub name: String,
    pub domain: Domain,
    pub scenario: Scenario,
    pub run_dir: Option<PathBuf>,
}

impl ServiceContext {
    /// The service's iceoryx2 node, named after it.
    pub fn node(&self) -> Result<IpcNode, crate::ipc::IpcError> {
        self.domain.node(&self.name)
    }
}

/// Anything that ends a service with an error.
pub type ServiceError = Box<dyn std::error::Error + Send + Sync>;

/// A service of the pipeline: its ports and stage, woken by one listener.
pub trait Service: Sized {
    /// Its name when the launcher gives it none: node, log file, latency and steady-state
    /// files.
    const NAME: &'static str;

    /// Opens the ports and builds the stage.
    fn new(ctx: &ServiceContext) -> Result<Self, ServiceError>;

    /// The listener whose notification wakes it now.
    fn listener(&self) -> &Listener<ipc::Service>;

    /// When it must wake with no sample (a timer, a watchdog); `None`: only for samples.
    fn deadline(&self) -> Option<Instant> {
        None
    }

    /// One wake-up: [`Wake::Events`] (its listener was notified, or the first pass) or
    /// [`Wake::Deadline`].
    fn wake(&mut self, wake: Wake, work: &mut Work) -> Result<(), ServiceError>;

    /// Leaving, after SIGTERM or SIGINT: last samples, the final log line.
    fn stop(&mut self, _work: &mut Work) -> Result<(), ServiceError> {
        Ok(())
    }
}

/// What the harness measures of a service's frames.
pub struct Work {
    name: String,
    latency: Histogram<u64>,
    steady: steady::SteadyState,
    /// Histograms saved beside the stage's own (the plant's end-to-end latency).
    extra: Vec<(&'static str, Histogram<u64>)>,
}

impl Work {
    fn new(name: &str, scenario: &Scenario) -> Self {
        Self {
            name: name.to_owned(),
            latency: latency_histogram(),
            steady: steady::SteadyState::new(scenario),
            extra: Vec::new(),
        }
    }

    /// A frame's work begins: counted for the steady state (before any of its work) and
    /// timed from now until [`Work::end`].
    pub fn begin(&mut self, seq: u64) -> Instant {
        self.steady.frame(seq);
        Instant::now()
    }

    /// The frame's work begun at `begun` is done: its time goes into the stage's histogram.
    pub fn end(&mut self, begun: Instant) {
        record_ns(&mut self.latency, begun.elapsed().as_nanos() as u64);
    }

    /// A histogram saved as `latency_<name>.hdr` beside the stage's own.
    pub fn histogram(&mut self, name: &'static str) -> &mut Histogram<u64> {
        let i = match self.extra.iter().position(|(n, _)| *n == name) {
            Some(i) => i,
            None => {
                self.extra.push((name, latency_histogram()));
                self.extra.len() - 1
            }
        };
        &mut self.extra[i].1
    }

    /// Saves the histograms and the steady-state counts into the run directory (no files
    /// without one), and logs the counts.
    fn save(&self, run_dir: Option<&Path>) -> Result<(), ServiceError> {
        let counts = self.steady.counts();
        let (frames, allocations, sent) = counts;
        tracing::info!(frames, allocations, sent, "steady-state heap allocations");
        let Some(dir) = run_dir else {
            return Ok(());
        };
        files::write_steady_state(dir, &self.name, counts)?;
        let sent: Vec<(&str, u64)> = crate::ipc::sent_per_topic()
            .into_iter()
            .map(|(t, n)| (t.name, n))
            .collect();
        files::write_topic_counts(&files::sent_path(dir, &self.name), &sent)?;
        write_histogram(&histogram_path(dir, &self.name), &self.latency)?;
        for (name, h) in &self.extra {
            write_histogram(&histogram_path(dir, name), h)?;
        }
        Ok(())
    }
}

/// A service binary's `main`: parses the command line, sets up logging, runs `S` until SIGTERM
/// or SIGINT and turns the result into the exit status: 0 after a clean stop, 1 with the error
/// logged otherwise.
pub fn main<S: Service>() -> ExitCode {
    crate::domain::install_signal_handler();
    let args = ServiceArgs::parse();
    crate::domain::quiet_iceoryx2_logs();
    let name = std::env::var(SERVICE_NAME_ENV).unwrap_or_else(|_| S::NAME.to_owned());
    let name = name.as_str();
    if let Err(e) = logging::init(name, args.run_dir.as_deref()) {
        eprintln!("{name}: cannot set up logging: {e}");
        return ExitCode::FAILURE;
    }
    let result = start(name, &args).and_then(|ctx| {
        tracing::info!(domain = ctx.domain.name(), "{name} started");
        run::<S>(&ctx)
    });
    match result {
        Ok(()) => {
            tracing::info!("{name} stopped");
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{name}: {e}");
            ExitCode::FAILURE
        }
    }
}

fn start(name: &str, args: &ServiceArgs) -> Result<ServiceContext, ServiceError> {
    let domain = Domain::new(&args.domain)?;
    let scenario = Scenario::load(&args.scenario)?;
    if let Some(dir) = &args.run_dir {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create run directory {}: {e}", dir.display()))?;
    }
    Ok(ServiceContext {
        name: name.to_owned(),
        domain,
        scenario,
        run_dir: args.run_dir.clone(),
    })
}

/// The loop: a first pass, then one wake-up at a time until a stop is asked for.
fn run<S: Service>(ctx: &ServiceContext) -> Result<(), ServiceError> {
    let mut service = S::new(ctx)?;
    let mut work = Work::new(&ctx.name, &ctx.scenario);
    // The first pass does not wait: a sample may be queued already.
    let mut wake = Wake::Events;
    while wake != Wake::Stop {
        service.wake(wake, &mut work)?;
        wake = wait_on(service.listener(), service.deadline())?;
    }
    service.stop(&mut work)?;
    work.save(ctx.run_dir.as_deref())
}

/// What [`wait_on`] returned for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// The listener was notified (its wake-ups are consumed: drain the subscriber now).
    Events,
    /// The deadline passed first.
    Deadline,
    /// SIGTERM or SIGINT: leave the loop.
    Stop,
}

/// Longest a wait blocks before it looks at the termination flag again: it only matters when a
/// signal lands between the flag check and the blocking call.
const STOP_CHECK: std::time::Duration = std::time::Duration::from_secs(1);

/// Waits on one listener until it is notified, `deadline` passes, or SIGTERM / SIGINT arrives.
/// A service waits this way rather than on an iceoryx2 WaitSet, which allocates on the heap at
/// every wake-up (0.10): with one wake-up source per service, blocking on the listener itself
/// is all a WaitSet would do, with no allocation and one syscall less.
pub fn wait_on(
    listener: &iceoryx2::port::listener::Listener<iceoryx2::prelude::ipc::Service>,
    deadline: Option<std::time::Instant>,
) -> Result<Wake, ServiceError> {
    use iceoryx2::port::listener::ListenerWaitError;
    use iceoryx2_bb_posix::signal::SignalHandler;
    loop {
        if SignalHandler::termination_requested() {
            return Ok(Wake::Stop);
        }
        let now = std::time::Instant::now();
        let slice = match deadline {
            Some(d) if d <= now => return Ok(Wake::Deadline),
            Some(d) => (d - now).min(STOP_CHECK),
            None => STOP_CHECK,
        };
        match listener.timed_wait(|_| {}, slice) {
            Ok(0) => continue,
            Ok(_) => return Ok(Wake::Events),
            // A signal interrupted the wait: the flag (checked first thing) says whether it
            // asks us to stop; any other signal is no reason to.
            Err(ListenerWaitError::InterruptSignal) => continue,
            Err(e) => return Err(format!("waiting for a wake-up failed: {e:?}").into()),
        }
    }
}
