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
    let path = histogram_path(dir, stage);
    let mut out = BufWriter::new(
        File::create(&path).map_err(|e| format!("cannot write {}: {e}", path.display()))?,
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

/// Waits on `waitset` and hands every wake-up to `on_event` until SIGTERM or SIGINT (a clean
/// stop, `Ok`) or until `on_event` fails (that error).
pub fn run_waitset(
    waitset: &iceoryx2::waitset::WaitSet<iceoryx2::prelude::ipc::Service>,
    mut on_event: impl FnMut(
        iceoryx2::waitset::WaitSetAttachmentId<iceoryx2::prelude::ipc::Service>,
    ) -> Result<(), ServiceError>,
) -> Result<(), ServiceError> {
    use iceoryx2::prelude::CallbackProgression;
    let mut failure = None;
    let result = waitset.wait_and_process(|id| match on_event(id) {
        Ok(()) => CallbackProgression::Continue,
        Err(e) => {
            failure = Some(e);
            CallbackProgression::Stop
        }
    });
    if let Some(e) = failure {
        return Err(e);
    }
    result
        .map(|_| ())
        .map_err(|e| format!("waiting for events failed: {e:?}").into())
}

/// A WaitSet of the run's processes (signals handled: SIGTERM / SIGINT end the wait).
pub fn waitset() -> Result<iceoryx2::waitset::WaitSet<iceoryx2::prelude::ipc::Service>, ServiceError>
{
    iceoryx2::prelude::WaitSetBuilder::new()
        .create::<iceoryx2::prelude::ipc::Service>()
        .map_err(|e| format!("cannot create a WaitSet: {e:?}").into())
}
