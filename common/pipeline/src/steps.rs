//! The steps of a run as they are recorded: [`StepLog`]. A run of an hour at 1 kHz has 3.6 M
//! steps (~430 MB of [`StepRecord`]s, ~800 MB of `steps.csv`), so a log that writes to a file
//! ([`StepLog::writing`], the launcher's, opened on the run directory's `steps.csv`) streams
//! each row out as the step arrives, keeps the summary's figures as running aggregates, and
//! holds in memory only a bounded copy for the plots: every step up to [`KEPT_STEPS`], then
//! every 2nd, 4th, ... (the stride doubles each time the copy fills), always with the first
//! and the last step. A log without a file ([`StepLog::in_memory`]: tests, sweeps, replays
//! compared in memory) keeps every step, as it must to write `steps.csv` afterwards; its
//! length is bounded by the scenario's `MAX_STEPS`.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::control_stage::StepPhase;
use crate::output::{STEPS_HEADER, write_step_row};
use crate::runner::StepRecord;

/// Steps a file-backed log keeps in memory at most (~7.5 MB): far more points than a plot
/// draws, and every step of any run shorter than ~20 min at the default 0.3 s period, or 65 s
/// at 1 kHz.
pub const KEPT_STEPS: usize = 1 << 16;

/// The recorded steps of a run: every step written (to `steps.csv`, or kept), the summary's
/// aggregates, and the in-memory copy the plots read (`Deref` to a slice of them, in order).
pub struct StepLog {
    kept: Vec<StepRecord>,
    /// The index in the run (0-based, in arrival order) of each kept step.
    kept_index: Vec<u64>,
    /// Kept steps are those whose index is a multiple of this (and the last one).
    stride: u64,
    /// At most this many kept (`usize::MAX`: every step, no file to hold them).
    cap: usize,
    count: u64,
    skipped: u64,
    max_abs_v: f64,
    max_abs_w: f64,
    approach: ApproachTracker,
    file: Option<PathBuf>,
    writer: Option<BufWriter<File>>,
    /// The first error writing the file (the run goes on; the report says it).
    error: Option<String>,
}

impl StepLog {
    /// Every step in memory (no file).
    pub fn in_memory() -> Self {
        Self {
            kept: Vec::new(),
            kept_index: Vec::new(),
            stride: 1,
            cap: usize::MAX,
            count: 0,
            skipped: 0,
            max_abs_v: 0.0,
            max_abs_w: 0.0,
            approach: ApproachTracker::default(),
            file: None,
            writer: None,
            error: None,
        }
    }

    /// Every step written to `path` (`steps.csv`, created or truncated, its header first) as
    /// it arrives; a bounded copy in memory ([`KEPT_STEPS`]).
    pub fn writing(path: &Path) -> io::Result<Self> {
        let mut writer = BufWriter::with_capacity(1 << 16, File::create(path)?);
        writeln!(writer, "{STEPS_HEADER}")?;
        Ok(Self {
            cap: KEPT_STEPS,
            file: Some(path.to_path_buf()),
            writer: Some(writer),
            ..Self::in_memory()
        })
    }

    /// A log of these steps, in memory.
    pub fn from_steps(steps: impl IntoIterator<Item = StepRecord>) -> Self {
        let mut log = Self::in_memory();
        for s in steps {
            log.push(s);
        }
        log
    }

    /// Records the next step.
    pub fn push(&mut self, step: StepRecord) {
        if let Some(w) = &mut self.writer
            && let Err(e) = write_step_row(&mut *w, &step)
        {
            self.error.get_or_insert_with(|| e.to_string());
            self.writer = None;
        }
        let index = self.count;
        self.count += 1;
        self.skipped += u64::from(step.phase == StepPhase::Skipped);
        self.max_abs_v = self.max_abs_v.max(step.command.v.abs());
        self.max_abs_w = self.max_abs_w.max(step.command.w.abs());
        self.approach.push(index, &step);
        // The last kept step is the newest one even off the stride: drop it when a newer comes.
        if let Some(&last) = self.kept_index.last()
            && last % self.stride != 0
        {
            self.kept.pop();
            self.kept_index.pop();
        }
        self.kept.push(step);
        self.kept_index.push(index);
        if self.kept.len() > self.cap {
            self.stride *= 2;
            let stride = self.stride;
            let n = self.kept.len();
            let mut k = 0;
            // Keep the multiples of the new stride, and the newest step.
            let keep: Vec<bool> = self
                .kept_index
                .iter()
                .enumerate()
                .map(|(i, &ix)| ix % stride == 0 || i == n - 1)
                .collect();
            self.kept.retain(|_| {
                k += 1;
                keep[k - 1]
            });
            self.kept_index = self
                .kept_index
                .iter()
                .zip(&keep)
                .filter_map(|(&ix, &kept)| kept.then_some(ix))
                .collect();
        }
    }

    /// Flushes the file (at the end of the run; pushing after it writes nothing more).
    pub fn finish(&mut self) {
        if let Some(mut w) = self.writer.take()
            && let Err(e) = w.flush()
        {
            self.error.get_or_insert_with(|| e.to_string());
        }
    }

    /// Steps recorded (not only those kept).
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Whether every step is in memory (a log without a file, or one not yet thinned).
    pub fn is_whole(&self) -> bool {
        self.kept.len() as u64 == self.count
    }

    /// Kept steps are every `stride`-th of the run (and the last); 1 when all are kept.
    pub fn stride(&self) -> u64 {
        self.stride
    }

    /// Steps of phase `skipped` (an invalid frame, the previous command held).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Largest |v| commanded, m/s (0 without steps).
    pub fn max_abs_v(&self) -> f64 {
        self.max_abs_v
    }

    /// Largest |w| commanded, rad/s (0 without steps).
    pub fn max_abs_w(&self) -> f64 {
        self.max_abs_w
    }

    /// The approach as [`crate::output::ApproachOut::of`] reads it from every step.
    pub fn approach(&self) -> &ApproachTracker {
        &self.approach
    }

    /// The file the steps were written to, if any.
    pub fn file(&self) -> Option<&Path> {
        self.file.as_deref()
    }

    /// The first error writing the file, if any.
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }
}

impl std::ops::Deref for StepLog {
    type Target = [StepRecord];
    fn deref(&self) -> &[StepRecord] {
        &self.kept
    }
}

impl<'a> IntoIterator for &'a StepLog {
    type Item = &'a StepRecord;
    type IntoIter = std::slice::Iter<'a, StepRecord>;
    fn into_iter(self) -> Self::IntoIter {
        self.kept.iter()
    }
}

impl Default for StepLog {
    fn default() -> Self {
        Self::in_memory()
    }
}

/// The copy holds no file handle (a finished log's is closed already).
impl Clone for StepLog {
    fn clone(&self) -> Self {
        Self {
            kept: self.kept.clone(),
            kept_index: self.kept_index.clone(),
            stride: self.stride,
            cap: self.cap,
            count: self.count,
            skipped: self.skipped,
            max_abs_v: self.max_abs_v,
            max_abs_w: self.max_abs_w,
            approach: self.approach.clone(),
            file: self.file.clone(),
            writer: None,
            error: self.error.clone(),
        }
    }
}

impl std::fmt::Debug for StepLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StepLog")
            .field("count", &self.count)
            .field("kept", &self.kept.len())
            .field("stride", &self.stride)
            .field("file", &self.file)
            .field("error", &self.error)
            .finish()
    }
}

/// The approach read from the steps as they come (`ApproachOut`): the first approach step, the
/// first turn step after it, the first law step after it (the hand-over) and the distance
/// driven in between.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ApproachTracker {
    /// Index of the first approach step.
    pub first: Option<u64>,
    /// Index of the first turn step of the approach.
    pub turn: Option<u64>,
    /// Index of the hand-over (the first law step after the approach), and its t_s.
    pub end: Option<(u64, f64)>,
    /// Sum of |v| over the approach's steps, m/s (times Ts: the path).
    pub sum_abs_v: f64,
}

impl ApproachTracker {
    fn push(&mut self, index: u64, s: &StepRecord) {
        if self.end.is_some() {
            return;
        }
        if self.first.is_none() {
            if !s.phase.is_approach() {
                return;
            }
            self.first = Some(index);
        }
        if s.phase.is_law() {
            self.end = Some((index, s.telemetry.t_s));
            return;
        }
        if self.turn.is_none() && s.phase == StepPhase::ApproachTurn {
            self.turn = Some(index);
        }
        self.sum_abs_v += s.command.v.abs();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control_stage::Telemetry;
    use crate::frame::VelocityCommand;
    use trifocal_geometry::tensor::PlanarPose;

    fn step(seq: u64) -> StepRecord {
        StepRecord {
            seq,
            pose: PlanarPose::new(seq as f64, -1.0, 0.0),
            features_tracked: 60,
            tensor: None,
            command: VelocityCommand {
                frame_seq: seq,
                v: 0.1,
                w: if seq == 7 { -0.3 } else { 0.01 },
            },
            telemetry: Telemetry {
                t_s: seq as f64,
                xi1: 0.0,
                xi2: 0.0,
                xi1d: 0.0,
                xi2d: 0.0,
                psi: 0.0,
                features_used: 60,
            },
            phase: if seq % 10 == 3 {
                StepPhase::Skipped
            } else {
                StepPhase::Track
            },
        }
    }

    #[test]
    fn a_file_backed_log_writes_every_step_and_keeps_a_thinned_copy_with_the_first_and_last() {
        let dir = std::env::temp_dir().join(format!("trifocal-steplog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("steps.csv");
        let n = 3 * KEPT_STEPS as u64 + 12_345;
        let mut log = StepLog::writing(&path).unwrap();
        let mut whole = StepLog::in_memory();
        for seq in 0..n {
            log.push(step(seq));
            whole.push(step(seq));
            assert!(log.len() <= KEPT_STEPS + 1, "{} kept at {seq}", log.len());
        }
        log.finish();
        assert_eq!(log.error(), None);
        assert_eq!((log.count(), whole.count()), (n, n));
        assert!(whole.is_whole() && whole.len() as u64 == n && whole.stride() == 1);
        assert!(!log.is_whole());
        assert_eq!(log.stride(), 4);
        assert_eq!(log.first().unwrap().seq, 0);
        assert_eq!(log.last().unwrap().seq, n - 1);
        // In order, on the stride (but the last).
        for w in log[..log.len() - 1].windows(2) {
            assert_eq!(w[1].seq - w[0].seq, log.stride());
        }
        // The aggregates are over every step, not the kept ones.
        assert_eq!(log.skipped(), whole.skipped());
        assert_eq!(log.skipped(), (0..n).filter(|s| s % 10 == 3).count() as u64);
        assert_eq!(log.max_abs_w(), 0.3);
        assert_eq!(log.max_abs_v(), 0.1);
        // The file is what the whole log writes at the end.
        let mut expected = Vec::new();
        crate::output::write_steps_csv(&mut expected, &whole).unwrap();
        let written = std::fs::read(&path).unwrap();
        assert!(written == expected, "steps.csv differs");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_approach_is_tracked_over_every_step() {
        let phases = [
            StepPhase::InitialMove,
            StepPhase::VirtualTarget,
            StepPhase::ApproachGo,
            StepPhase::Skipped,
            StepPhase::ApproachGo,
            StepPhase::ApproachTurn,
            StepPhase::ApproachGo,
            StepPhase::Rotate,
            StepPhase::ApproachGo,
        ];
        let mut log = StepLog::in_memory();
        for (k, p) in phases.iter().enumerate() {
            log.push(StepRecord {
                phase: *p,
                ..step(k as u64)
            });
        }
        let a = log.approach();
        assert_eq!((a.first, a.turn, a.end), (Some(2), Some(5), Some((7, 7.0))));
        assert!((a.sum_abs_v - 0.5).abs() < 1e-12, "{}", a.sum_abs_v);
    }
}
