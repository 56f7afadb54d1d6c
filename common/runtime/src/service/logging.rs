//! A service's log: a JSON-lines file in the run directory (`logs/<name>.jsonl`, `info` and up)
//! and stderr, shared with the launcher's terminal (warnings and errors only).

use std::fs::File;
use std::path::Path;
use std::sync::Mutex;

use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};

use super::ServiceError;

/// Environment variable with a `tracing` filter (e.g. `debug`, `trifocal=trace`) for both
/// outputs; default `info` in the log file, `warn` on stderr.
pub const LOG_ENV: &str = "TRIFOCAL_LOG";

pub(super) fn init(name: &str, run_dir: Option<&Path>) -> Result<(), ServiceError> {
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
            let path = logs.join(format!("{name}.jsonl"));
            // A process the launcher started again goes on with the dead one's log.
            let file = if std::env::var_os(super::RESTART_ENV).is_some() {
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(path)?
            } else {
                File::create(path)?
            };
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
