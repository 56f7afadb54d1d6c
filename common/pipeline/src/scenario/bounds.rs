//! What a run's length costs, and the bounds on it ([`Scenario::check_run_length`]): each key
//! may be within its own range while their combination asks for billions of control steps
//! (`t_end_s = 3600` at `timing.period_s = 1e-9`; an initial move at `speed_mps = 1e-9`), which
//! no machine can hold or finish. Every verb (run, sweep, replay, bench) validates its
//! scenario, so the combination is refused at load, with the keys, their values and the count.

use super::{CameraOutput, InvalidValue, Scenario, TimingMode};

/// Most control steps one run may take (the law's, the initial move's and the virtual-target
/// frame: [`Scenario::max_steps`]).
///
/// Derivation. Everything a run keeps per step is bounded by the step count: a row of
/// `steps.csv` (at most ~256 bytes: 21 columns, numbers printed in full), the in-memory copy
/// of the steps the plots and the summary read (capped, see `runner::StepLog`), and one frame,
/// estimate, command, telemetry and pose through the pipeline. A budget of 1 GiB for
/// `steps.csv` at 256 bytes a row gives 2^22 = 4 194 304 steps. The longest legitimate run,
/// one hour (`t_end_s` <= 3600) at 1 kHz, is 3.6 M law steps plus an initial move of ~10 k
/// steps (1 m at 0.1 m/s): within the bound with 14% to spare.
pub const MAX_STEPS: u64 = 1 << 22;

/// Longest initial move, s (`initial_move.d0_m / initial_move.speed_mps`). The same hour as the
/// longest law phase (`t_end_s` <= 3600): the move is open loop and holds the robot on a
/// straight line, which no room is long enough to drive for longer at a speed that measures
/// anything (10 m, the largest `d0_m`, at 1 cm/s takes 1000 s). Without it a slow move with a
/// long period passes the step count and a realtime run still lasts days.
pub const MAX_MOVE_S: f64 = 3600.0;

/// Most bytes of images a run may record (`images.record`): frames times width times height,
/// one byte a grey pixel. The PNGs of rendered frames (texture, sensor noise) compress to ~60-90%
/// of that, so it bounds the disk a recording takes. 64 GiB is an hour of 640x480 frames at 60
/// Hz; beyond it a run fills the disk before it ends.
pub const MAX_RECORDED_IMAGE_BYTES: u64 = 64 << 30;

impl Scenario {
    /// Law steps: `t_end_s / timing.period_s`, rounded (the run ends with the step at which
    /// that many have been taken since t = 0). For a scenario that passed
    /// [`Scenario::validate`] (bounded by [`MAX_STEPS`]).
    pub fn law_steps(&self) -> u64 {
        law_steps_f64(self).round() as u64
    }

    /// Steps the initial move may take before the run counts it as failed: its nominal steps
    /// (`d0_m / speed_mps / period_s`, rounded up) plus the virtual-target frame and t = 0 (+2);
    /// in realtime the camera's ticks jitter and odometry lags the frames by a step, so a
    /// quarter more and +5 frames.
    pub fn move_steps(&self) -> u64 {
        move_steps_f64(self) as u64
    }

    /// Steps a whole run takes at most: [`Scenario::law_steps`] + [`Scenario::move_steps`] + 1.
    pub fn max_steps(&self) -> u64 {
        self.law_steps() + self.move_steps() + 1
    }

    /// The bounds of [`MAX_STEPS`], [`MAX_MOVE_S`] and [`MAX_RECORDED_IMAGE_BYTES`]; called by
    /// [`Scenario::validate`] once every key involved has passed its own range.
    pub(super) fn check_run_length(&self) -> Result<(), InvalidValue> {
        let (t_end, ts) = (self.t_end_s, self.timing.period_s);
        let (d0, speed) = (self.initial_move.d0_m, self.initial_move.speed_mps);
        let move_s = d0 / speed;
        if move_s > MAX_MOVE_S {
            return Err(InvalidValue::new(
                "initial_move.speed_mps",
                format!(
                    "initial_move.speed_mps = {speed} m/s with initial_move.d0_m = {d0} m: the \
                     initial move would take {move_s:.3e} s, more than the {MAX_MOVE_S} s \
                     allowed; drive it faster or shorter"
                ),
            )
            .with_related("initial_move.d0_m"));
        }
        let law = law_steps_f64(self);
        let moving = move_steps_f64(self);
        let total = law + moving + 1.0;
        if total > MAX_STEPS as f64 {
            // Blame the larger share: the law's (t_end_s / period_s) or the move's.
            let (key, related): (&str, &[&str]) = if law >= moving {
                ("timing.period_s", &["t_end_s"])
            } else {
                (
                    "initial_move.speed_mps",
                    &["initial_move.d0_m", "timing.period_s"],
                )
            };
            let mut e = InvalidValue::new(
                key,
                format!(
                    "t_end_s = {t_end} s, timing.period_s = {ts} s, initial_move.d0_m = {d0} m, \
                     initial_move.speed_mps = {speed} m/s: the run would take {} control steps \
                     ({} for t_end_s / timing.period_s, {} for the initial move d0_m / \
                     speed_mps / period_s and its margin), more than the {MAX_STEPS} allowed \
                     (1 hour at 1 kHz is 3600000); use a longer period, a shorter run or a \
                     faster initial move",
                    count(total),
                    count(law),
                    count(moving),
                ),
            );
            for k in related {
                e = e.with_related(*k);
            }
            return Err(e);
        }
        if self.camera.output == CameraOutput::Images && self.images.record.is_some() {
            let pixels = f64::from(self.camera.width) * f64::from(self.camera.height);
            let bytes = total * pixels;
            if bytes > MAX_RECORDED_IMAGE_BYTES as f64 {
                return Err(InvalidValue::new(
                    "images.record",
                    format!(
                        "images.record: {} frames of {}x{} px (t_end_s = {t_end} s at \
                         timing.period_s = {ts} s, and the initial move) would record {:.1} GiB \
                         of images, more than the {} GiB allowed; record a shorter run or a \
                         longer period",
                        count(total),
                        self.camera.width,
                        self.camera.height,
                        bytes / (1u64 << 30) as f64,
                        MAX_RECORDED_IMAGE_BYTES >> 30,
                    ),
                )
                .with_related("timing.period_s")
                .with_related("t_end_s"));
            }
        }
        Ok(())
    }
}

/// In floating point: a period of 1e-300 s must give a huge count, not a saturated integer.
fn law_steps_f64(s: &Scenario) -> f64 {
    (s.t_end_s / s.timing.period_s).round()
}

fn move_steps_f64(s: &Scenario) -> f64 {
    // The still frames at C1 and at C2(0) (the reference views) come before and after it.
    let nominal = (s.initial_move.d0_m / s.initial_move.speed_mps / s.timing.period_s).ceil()
        + 2.0 * s.references.still_frames as f64;
    match s.timing.mode {
        TimingMode::Lockstep => nominal + 2.0,
        TimingMode::Realtime => nominal + (nominal / 4.0).floor() + 5.0 + 2.0,
    }
}

/// A step count as an integer when it is one that prints well, else in scientific notation.
fn count(n: f64) -> String {
    if n < 1e15 {
        format!("{n:.0}")
    } else {
        format!("{n:.3e}")
    }
}
