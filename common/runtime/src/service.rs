//! What every service binary does around its loop: the shared command line, logging (stderr
//! plus a JSON-lines file in the run directory), the stage-time histogram written on exit, and
//! the exit status.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;

use clap::Parser;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};
use trifocal_pipeline::scenario::Scenario;

use crate::domain::{DEFAULT_DOMAIN, Domain};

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
    /// (`latency_<stage>.hdr`) go. Without it: stderr only, no files.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
}

/// A service's start-up state.
pub struct ServiceContext {
    pub name: &'static str,
    pub domain: Domain,
    pub scenario: Scenario,
    pub run_dir: Option<PathBuf>,
}

/// Anything that ends a service with an error.
pub type ServiceError = Box<dyn std::error::Error + Send + Sync>;

/// Environment variable with a `tracing` filter (e.g. `debug`, `trifocal=trace`) for both
/// outputs; default `info` in the log file, `warn` on stderr.
pub const LOG_ENV: &str = "TRIFOCAL_LOG";

/// Parses the command line, sets up logging, runs `body` and turns its result into the exit
/// status: 0 after a clean stop (SIGTERM / SIGINT), 1 with the error logged otherwise.
pub fn main(
    name: &'static str,
    body: impl FnOnce(&ServiceContext) -> Result<(), ServiceError>,
) -> ExitCode {
    crate::domain::install_signal_handler();
    let args = ServiceArgs::parse();
    crate::domain::quiet_iceoryx2_logs();
    if let Err(e) = init_logging(name, args.run_dir.as_deref()) {
        eprintln!("{name}: cannot set up logging: {e}");
        return ExitCode::FAILURE;
    }
    let context = match start(name, &args) {
        Ok(c) => c,
        Err(e) => {
            tracing::error!("{name}: {e}");
            return ExitCode::FAILURE;
        }
    };
    tracing::info!(domain = context.domain.name(), "{name} started");
    match body(&context) {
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

fn start(name: &'static str, args: &ServiceArgs) -> Result<ServiceContext, ServiceError> {
    let domain = Domain::new(&args.domain)?;
    let scenario = Scenario::load(&args.scenario)?;
    if let Some(dir) = &args.run_dir {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create run directory {}: {e}", dir.display()))?;
    }
    Ok(ServiceContext {
        name,
        domain,
        scenario,
        run_dir: args.run_dir.clone(),
    })
}

/// Logging: the JSON-lines file gets `info` and up, stderr (shared with the launcher's terminal)
/// only warnings and errors; `TRIFOCAL_LOG` sets both.
fn init_logging(name: &str, run_dir: Option<&Path>) -> Result<(), ServiceError> {
    let filter = |default: &str| {
        EnvFilter::try_from_env(LOG_ENV).unwrap_or_else(|_| EnvFilter::new(default))
    };
    let stderr = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_filter(filter("warn"));
    let file = match run_dir {
        Some(dir) => {
            let logs = dir.join("logs");
            std::fs::create_dir_all(&logs)?;
            let file = File::create(logs.join(format!("{name}.jsonl")))?;
            Some(
                tracing_subscriber::fmt::layer()
                    .json()
                    .with_writer(Mutex::new(file))
                    .with_filter(filter("info")),
            )
        }
        None => None,
    };
    tracing_subscriber::registry()
        .with(stderr)
        .with(file)
        .try_init()?;
    Ok(())
}

pub use trifocal_pipeline::runner::{latency_histogram, record_ns};

/// The file a stage's histogram is saved in: `latency_<stage>.hdr` (HdrHistogram V2 binary,
/// lossless; the launcher turns it into the `.hgrm` text).
pub fn histogram_path(run_dir: &Path, stage: &str) -> PathBuf {
    run_dir.join(format!("latency_{stage}.hdr"))
}

/// Saves a stage's histogram into the run directory (no-op without one).
pub fn save_histogram(
    run_dir: Option<&Path>,
    stage: &str,
    h: &Histogram<u64>,
) -> Result<(), ServiceError> {
    let Some(dir) = run_dir else {
        return Ok(());
    };
    write_histogram(&histogram_path(dir, stage), h)
}

/// Writes a histogram to `path` (HdrHistogram V2 binary).
pub fn write_histogram(path: &Path, h: &Histogram<u64>) -> Result<(), ServiceError> {
    let mut out = BufWriter::new(
        File::create(path).map_err(|e| format!("cannot write {}: {e}", path.display()))?,
    );
    V2Serializer::new()
        .serialize(h, &mut out)
        .map_err(|e| format!("cannot serialise {}: {e:?}", path.display()))?;
    out.flush()?;
    Ok(())
}

/// Reads a histogram [`save_histogram`] wrote.
pub fn load_histogram(path: &Path) -> Result<Histogram<u64>, ServiceError> {
    let mut file = File::open(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    Deserializer::new()
        .deserialize(&mut file)
        .map_err(|e| format!("cannot read {}: {e:?}", path.display()).into())
}

/// Pins the calling thread (and the process it will exec into) to one CPU. Async-signal-safe:
/// usable between fork and exec.
pub fn pin_to_cpu(cpu: usize) -> std::io::Result<()> {
    // SAFETY: cpu_set_t is plain data; CPU_SET checks nothing beyond the set's size, which
    // `cpu < CPU_SETSIZE` guarantees.
    unsafe {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Err(std::io::Error::from_raw_os_error(libc::EINVAL));
        }
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// CPUs this process may run on.
pub fn available_cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A WaitSet (the launcher's, which waits on several topics and a timer; signals handled:
/// SIGTERM / SIGINT end the wait).
pub fn waitset() -> Result<iceoryx2::waitset::WaitSet<iceoryx2::prelude::ipc::Service>, ServiceError>
{
    iceoryx2::prelude::WaitSetBuilder::new()
        .create::<iceoryx2::prelude::ipc::Service>()
        .map_err(|e| format!("cannot create a WaitSet: {e:?}").into())
}

/// Heap allocations of a service in its steady state, counted by `alloc_count` (install
/// `alloc_count::CountingAllocator` as the binary's global allocator): from the frame at half
/// the run's length (the law has long started) to the end, with the samples the service sent
/// meanwhile (iceoryx2 allocates once per loan). Saved as `steady_<service>.txt`:
/// `frames allocations samples_sent`.
pub struct SteadyState {
    from_seq: u64,
    /// (allocations, samples sent) when the window opened.
    start: Option<(u64, u64)>,
    /// The counts when the latest frame began: the window ends there, so that the shutdown's
    /// own allocations (logging, files) are not counted.
    latest: (u64, u64),
    frames: u64,
}

impl SteadyState {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            from_seq: trifocal_pipeline::runner::RunLength::new(scenario).max_steps() / 2,
            start: None,
            latest: (0, 0),
            frames: 0,
        }
    }

    /// Call once per frame handled, before handling it.
    pub fn frame(&mut self, seq: u64) {
        let now = (
            alloc_count::process_allocations(),
            crate::ipc::samples_sent(),
        );
        if self.start.is_none() && seq >= self.from_seq {
            self.start = Some(now);
        }
        if self.start.is_some() {
            self.latest = now;
            self.frames += 1;
        }
    }

    /// (frames handled in full, heap allocations, samples sent) of the steady state: from the
    /// start of its first frame to the start of the latest one.
    pub fn counts(&self) -> (u64, u64, u64) {
        match self.start {
            Some((a, s)) => (self.frames - 1, self.latest.0 - a, self.latest.1 - s),
            None => (0, 0, 0),
        }
    }

    /// Writes the counts into the run directory (no-op without one) and logs them.
    pub fn save(&self, run_dir: Option<&Path>, service: &str) -> Result<(), ServiceError> {
        let (frames, allocations, sent) = self.counts();
        tracing::info!(frames, allocations, sent, "steady-state heap allocations");
        let Some(dir) = run_dir else {
            return Ok(());
        };
        let path = steady_state_path(dir, service);
        std::fs::write(&path, format!("{frames} {allocations} {sent}\n"))
            .map_err(|e| format!("cannot write {}: {e}", path.display()).into())
    }
}

/// Where [`SteadyState::save`] writes a service's counts.
pub fn steady_state_path(run_dir: &Path, service: &str) -> PathBuf {
    run_dir.join(format!("steady_{service}.txt"))
}

/// Reads what [`SteadyState::save`] wrote: (frames, allocations, samples sent).
pub fn load_steady_state(run_dir: &Path, service: &str) -> Option<(u64, u64, u64)> {
    let text = std::fs::read_to_string(steady_state_path(run_dir, service)).ok()?;
    let mut it = text.split_whitespace().map(|w| w.parse::<u64>().ok());
    Some((it.next()??, it.next()??, it.next()??))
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
