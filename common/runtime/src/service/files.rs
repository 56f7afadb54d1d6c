//! The files a service leaves in the run directory besides its log: its stage-time histogram
//! (`latency_<name>.hdr`, HdrHistogram V2 binary, lossless; the launcher turns it into the
//! `.hgrm` text) and its steady-state allocation count (`steady_<name>.txt`).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};

use super::ServiceError;

/// The file a histogram is saved in: `latency_<name>.hdr`.
pub fn histogram_path(run_dir: &Path, name: &str) -> PathBuf {
    run_dir.join(format!("latency_{name}.hdr"))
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

/// Reads a histogram [`write_histogram`] wrote.
pub fn load_histogram(path: &Path) -> Result<Histogram<u64>, ServiceError> {
    let mut file = File::open(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    Deserializer::new()
        .deserialize(&mut file)
        .map_err(|e| format!("cannot read {}: {e:?}", path.display()).into())
}

/// Where a service's steady-state counts go.
pub fn steady_state_path(run_dir: &Path, service: &str) -> PathBuf {
    run_dir.join(format!("steady_{service}.txt"))
}

/// Writes `frames allocations samples_sent`.
pub(super) fn write_steady_state(
    run_dir: &Path,
    service: &str,
    (frames, allocations, sent): (u64, u64, u64),
) -> Result<(), ServiceError> {
    let path = steady_state_path(run_dir, service);
    std::fs::write(&path, format!("{frames} {allocations} {sent}\n"))
        .map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}

/// Reads what a service's steady state saved: (frames, allocations, samples sent).
pub fn load_steady_state(run_dir: &Path, service: &str) -> Option<(u64, u64, u64)> {
    let text = std::fs::read_to_string(steady_state_path(run_dir, service)).ok()?;
    let mut it = text.split_whitespace().map(|w| w.parse::<u64>().ok());
    Some((it.next()??, it.next()??, it.next()??))
}

/// Where a process's samples sent per topic go (`sent_<service>.txt`, one `topic count` line
/// each): what the recorder's counts are checked against.
pub fn sent_path(run_dir: &Path, service: &str) -> PathBuf {
    run_dir.join(format!("sent_{service}.txt"))
}

/// Writes `topic count` lines (short topic names).
pub fn write_topic_counts(path: &Path, counts: &[(&str, u64)]) -> Result<(), ServiceError> {
    let text: String = counts.iter().map(|(t, n)| format!("{t} {n}\n")).collect();
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}

/// Reads what [`write_topic_counts`] wrote; `None` when the file is missing or malformed.
pub fn load_topic_counts(path: &Path) -> Option<Vec<(String, u64)>> {
    let text = std::fs::read_to_string(path).ok()?;
    text.lines()
        .map(|line| {
            let (topic, n) = line.split_once(' ')?;
            Some((topic.to_owned(), n.parse().ok()?))
        })
        .collect()
}

/// What the recorder wrote per topic (`recorded.txt`, as [`write_topic_counts`]).
pub fn recorded_path(run_dir: &Path) -> PathBuf {
    run_dir.join("recorded.txt")
}
