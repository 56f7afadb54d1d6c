//! The sweep: many starts of one scenario, run in process and in parallel, to measure the
//! method's domain of validity (docs/METHOD.md 3.11) — `trifocal-servo sweep SCENARIO.toml
//! --starts N --seed S`.
//!
//! 1. [`starts`] draws N start poses from a [`StartDistribution`] around the target. Start `i`
//!    depends only on `(seed, i)`: a sweep with more starts begins with the same ones.
//! 2. [`run_sweep`] runs the base scenario once per start, with only `start` replaced, on a
//!    few worker threads, and returns one [`SweepOutcome`] per start, in start order.
//! 3. [`report`] aggregates the outcomes into a [`SweepReport`] (success rate, rate by bearing,
//!    by psi0, by heading, inside and outside the documented domain, error statistics), and
//!    [`sweep_csv`] lists them one row per start.
//!
//! Everything is deterministic: the same base scenario, starts and seed give the same outcomes
//! (apart from the wall-clock fields of each [`Summary`]) whatever the number of threads.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::Serialize;
use trifocal_geometry::synthetic::SeededRng;

use crate::output::{Summary, write_steps_csv};
use crate::runner::{Failure, run_in_process};
use crate::scenario::{DOMAIN_PSI0_DEG, Scenario};

/// Where the sweep's starts are drawn, in the target frame (the target is at `(0, 0)`, facing
/// +y; see [`Scenario::start`]).
///
/// Start `i` is drawn as follows, each quantity independently and uniformly in its half-open
/// range `[lo, hi)`:
///
/// - the **distance** `r` (m) from the target, uniform in `distance_m = (d_min, d_max)` (uniform
///   in `r`, not over the annulus' area);
/// - the **bearing** `beta` (deg), the angle of the start around the target measured from the
///   target's rear axis, uniform in `bearing_deg`: `beta = 0` is directly behind the target,
///   `(x, y) = (0, -r)`; positive `beta` turns towards +x, so `x = r sin(beta)`,
///   `y = -r cos(beta)`; `beta = ±90` is beside the target (`y = 0`) and `beta = ±180` in front
///   of it, `(0, r)`;
/// - the **heading** `phi` (deg), the robot's heading in the target frame, uniform in
///   `heading_deg`: 0 faces the target's forward direction +y, counter-clockwise positive
///   (the scenario's `start[2]`).
///
/// The start is `[x_m, y_m, phi_deg] = [r sin(beta), -r cos(beta), phi]`. Behind the target
/// (`|beta| < 90`) its `psi0 = atan(x / y)` is `-beta`; in general `psi0` is `-beta` wrapped into
/// (-90, 90] deg, so the documented domain `|psi0| < 50 deg` covers bearings within 50 deg of
/// the rear or of the front axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StartDistribution {
    /// `(d_min, d_max)`, m.
    pub distance_m: (f64, f64),
    /// `(beta_min, beta_max)`, deg, from the target's rear axis towards +x.
    pub bearing_deg: (f64, f64),
    /// `(phi_min, phi_max)`, deg, 0 facing +y.
    pub heading_deg: (f64, f64),
}

impl Default for StartDistribution {
    /// Distance 5 to 15 m, every bearing (-180 to 180 deg), heading -80 to 80 deg.
    fn default() -> Self {
        Self {
            distance_m: (5.0, 15.0),
            bearing_deg: (-180.0, 180.0),
            heading_deg: (-80.0, 80.0),
        }
    }
}

impl StartDistribution {
    /// Checks that every bound is finite, each range has `lo <= hi`, and the distances are
    /// positive. (A heading range reaching ±90 deg is allowed: such starts become outcomes with
    /// an error, as the scenario's validation rejects them.)
    pub fn validate(&self) -> Result<(), String> {
        for (name, (lo, hi)) in [
            ("distance_m", self.distance_m),
            ("bearing_deg", self.bearing_deg),
            ("heading_deg", self.heading_deg),
        ] {
            if !lo.is_finite() || !hi.is_finite() {
                return Err(format!("{name} = ({lo}, {hi}) must be finite"));
            }
            if lo > hi {
                return Err(format!(
                    "{name} = ({lo}, {hi}): the lower bound exceeds the upper"
                ));
            }
        }
        if self.distance_m.0 <= 0.0 {
            return Err(format!(
                "distance_m = ({}, {}) must be positive (a start at the target has nothing to do)",
                self.distance_m.0, self.distance_m.1
            ));
        }
        Ok(())
    }
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
fn splitmix64(z: u64) -> u64 {
    let mut z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of start `index`'s own generator: a mix of the sweep seed and the index.
pub fn start_seed(seed: u64, index: usize) -> u64 {
    splitmix64(seed ^ splitmix64(index as u64))
}

/// Start `index` of the sweep with seed `seed`: drawn by its own [`SeededRng`] (portable PCG-64)
/// seeded with [`start_seed`]`(seed, index)`, in the order distance, bearing, heading (see
/// [`StartDistribution`]). Depends only on `(dist, seed, index)`.
pub fn start(dist: &StartDistribution, seed: u64, index: usize) -> [f64; 3] {
    let mut rng = SeededRng::new(start_seed(seed, index));
    let r = rng.range(dist.distance_m.0, dist.distance_m.1);
    let beta = rng
        .range(dist.bearing_deg.0, dist.bearing_deg.1)
        .to_radians();
    let phi = rng.range(dist.heading_deg.0, dist.heading_deg.1);
    [r * beta.sin(), -r * beta.cos(), phi]
}

/// The first `n` starts of the sweep with seed `seed`: `[start(dist, seed, 0), ...,
/// start(dist, seed, n - 1)]`, so the first `n` of a longer sweep are the same.
pub fn starts(dist: &StartDistribution, n: usize, seed: u64) -> Vec<[f64; 3]> {
    (0..n).map(|i| start(dist, seed, i)).collect()
}

/// The bearing of a start around the target (see [`StartDistribution`]): `atan2(x, -y)`, deg,
/// in (-180, 180]; 0 behind the target, ±180 in front of it.
pub fn bearing_deg(start: [f64; 3]) -> f64 {
    start[0].atan2(-start[1]).to_degrees()
}

/// The distance of a start from the target, m.
pub fn distance_m(start: [f64; 3]) -> f64 {
    start[0].hypot(start[1])
}

/// `psi0 = atan(x / y)`, deg (as [`Scenario::psi0_deg`]): 0 behind or in front of the target,
/// ±90 beside it. NaN at the target itself.
pub fn psi0_deg(start: [f64; 3]) -> f64 {
    (start[0] / start[1]).atan().to_degrees()
}

/// How one start ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum OutcomeKind {
    /// Ran to the end within the scenario's tolerance.
    Converged,
    /// Ran to the end, but ended outside the tolerance.
    OutsideTolerance,
    /// Stopped: too few features matched ([`Failure::FeaturesLost`]).
    FeaturesLost,
    /// Stopped: |phi| reached 90 deg ([`Failure::HeadingLimit`]).
    HeadingLimit,
    /// Stopped: the tensor estimation failed ([`Failure::Estimation`]).
    EstimationFailed,
    /// Stopped: the control stage failed ([`Failure::Control`]).
    ControlFailed,
    /// Stopped: an image could not be rendered or tracked ([`Failure::Camera`]).
    CameraFailed,
    /// Stopped: a non-finite estimate, command or pose, or a command beyond the limits
    /// ([`Failure::NonFinite`], [`Failure::OutOfLimits`]).
    UnsafeValue,
    /// Could not run: the start is invalid (e.g. |phi| >= 90 deg), too few points are visible
    /// from it, or the run panicked.
    Error,
}

impl OutcomeKind {
    /// The label used in `sweep.csv` and the report (`converged`, `outside-tolerance`,
    /// `features-lost`, `heading-limit`, `estimation-failed`, `control-failed`, `camera-failed`,
    /// `unsafe-value`, `error`).
    pub fn label(self) -> &'static str {
        match self {
            Self::Converged => "converged",
            Self::OutsideTolerance => "outside-tolerance",
            Self::FeaturesLost => "features-lost",
            Self::HeadingLimit => "heading-limit",
            Self::EstimationFailed => "estimation-failed",
            Self::ControlFailed => "control-failed",
            Self::CameraFailed => "camera-failed",
            Self::UnsafeValue => "unsafe-value",
            Self::Error => "error",
        }
    }
}

/// One start of a sweep and what came of it.
#[derive(Clone, Debug, Serialize)]
pub struct SweepOutcome {
    /// The start's index in the sweep.
    pub index: usize,
    /// `[x_m, y_m, phi_deg]` in the target frame.
    pub start: [f64; 3],
    /// `atan(x / y)`, deg.
    pub psi0_deg: f64,
    /// How it ended.
    pub kind: OutcomeKind,
    /// The run's summary (named `start-NNNN`, mode `in-process`), when the run started; `None`
    /// with `error`. Its latency and wall-time fields are the only ones that vary between
    /// identical sweeps.
    pub summary: Option<Summary>,
    /// Why the run could not start (invalid start, too few visible points, panic).
    pub error: Option<String>,
    /// The run's `steps.csv` (empty with `error`), so that the caller can write one per start.
    #[serde(skip)]
    pub steps_csv: Vec<u8>,
}

impl SweepOutcome {
    /// Whether the run converged (within the scenario's tolerance, with no failure).
    pub fn converged(&self) -> bool {
        self.kind == OutcomeKind::Converged
    }

    /// The failure of the run, or the error that kept it from running.
    pub fn failure(&self) -> Option<&str> {
        self.error
            .as_deref()
            .or_else(|| self.summary.as_ref()?.failure.as_deref())
    }
}

/// Runs `base` once per start, `base` with its `start` replaced and nothing else: in particular
/// the scenario's own `seed` is kept, so every start sees the same scene (the same 3-D points,
/// the same target image) and draws its noise from the same stream; only the robot's start
/// differs. Each run is [`run_in_process`], deterministic, so the outcomes do not depend on
/// `threads` or on the scheduling.
///
/// A start that fails [`Scenario::validate`] (e.g. `|phi| >= 90` deg, or at the target), one
/// from which too few points are visible, or a run that panics becomes an outcome with
/// `error` set and no summary; the others carry the run's [`Summary`] and `steps.csv`.
///
/// The runs are spread over `threads` workers (at least 1, at most one per start; crossbeam
/// scoped threads) that take the next start from a shared atomic counter. The outcomes are
/// returned in start order. `progress(done, total)` is called after each finished start, from
/// the worker that ran it; `done` counts the starts finished so far (calls from different
/// workers may arrive slightly out of order).
pub fn run_sweep(
    base: &Scenario,
    starts: &[[f64; 3]],
    threads: usize,
    progress: impl Fn(usize, usize) + Sync,
) -> Vec<SweepOutcome> {
    let indexed: Vec<(usize, [f64; 3])> = starts.iter().copied().enumerate().collect();
    parallel_map(&indexed, threads, progress, |&(i, start)| {
        run_start(base, i, start)
    })
}

/// `f` applied to every item on `threads` workers (at least 1, at most one per item; crossbeam
/// scoped threads taking the next item from a shared counter); the results in item order.
/// `progress(done, total)` is called after each item, from the worker that ran it.
pub fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    progress: impl Fn(usize, usize) + Sync,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let total = items.len();
    let workers = threads.clamp(1, total.max(1));
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let mut results: Vec<(usize, R)> = crossbeam::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|_| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= total {
                            break;
                        }
                        mine.push((i, f(&items[i])));
                        let finished = done.fetch_add(1, Ordering::AcqRel) + 1;
                        progress(finished, total);
                    }
                    mine
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a worker panicked"))
            .collect()
    })
    .expect("a worker panicked");
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}

/// One start: validate, run, summarise; errors and panics become an outcome with `error`.
fn run_start(base: &Scenario, index: usize, start: [f64; 3]) -> SweepOutcome {
    let mut outcome = SweepOutcome {
        index,
        start,
        psi0_deg: psi0_deg(start),
        kind: OutcomeKind::Error,
        summary: None,
        error: None,
        steps_csv: Vec::new(),
    };
    let mut scenario = base.clone();
    scenario.start = start;
    if let Err(e) = scenario.validate() {
        outcome.error = Some(format!("invalid start: {e}"));
        return outcome;
    }
    let run = match catch_unwind(AssertUnwindSafe(|| run_in_process(&scenario))) {
        Ok(Ok(run)) => run,
        Ok(Err(e)) => {
            outcome.error = Some(e.to_string());
            return outcome;
        }
        Err(panic) => {
            let message = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "(no message)".to_owned());
            outcome.error = Some(format!("the run panicked: {message}"));
            return outcome;
        }
    };
    let summary = Summary::new(&format!("start-{index:04}"), &scenario, "in-process", &run);
    outcome.kind = match &run.failure {
        None if summary.converged => OutcomeKind::Converged,
        None => OutcomeKind::OutsideTolerance,
        Some(Failure::FeaturesLost { .. }) => OutcomeKind::FeaturesLost,
        Some(Failure::HeadingLimit { .. }) => OutcomeKind::HeadingLimit,
        Some(Failure::Estimation(_)) => OutcomeKind::EstimationFailed,
        Some(Failure::Control(_)) => OutcomeKind::ControlFailed,
        Some(Failure::Camera(_)) => OutcomeKind::CameraFailed,
        Some(Failure::Aborted(_)) => OutcomeKind::Error,
        Some(Failure::NonFinite { .. } | Failure::OutOfLimits { .. }) => OutcomeKind::UnsafeValue,
    };
    write_steps_csv(&mut outcome.steps_csv, &run.steps).expect("writing to a Vec cannot fail");
    outcome.summary = Some(summary);
    outcome
}

// ---------------------------------------------------------------------------------------------
// Report
// ---------------------------------------------------------------------------------------------

/// The success rate of the starts whose binned quantity lies in `[lo_deg, hi_deg)` (the last bin
/// of a set also takes its upper edge).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BinRate {
    pub lo_deg: f64,
    pub hi_deg: f64,
    /// Starts in the bin (errors included).
    pub total: usize,
    /// Of which converged.
    pub converged: usize,
    /// `converged / total`; `None` for an empty bin.
    pub success_rate: Option<f64>,
}

impl BinRate {
    fn new(lo_deg: f64, hi_deg: f64) -> Self {
        Self {
            lo_deg,
            hi_deg,
            total: 0,
            converged: 0,
            success_rate: None,
        }
    }

    fn add(&mut self, converged: bool) {
        self.total += 1;
        self.converged += usize::from(converged);
    }

    fn finish(&mut self) {
        self.success_rate = (self.total > 0).then(|| self.converged as f64 / self.total as f64);
    }
}

/// How many starts ended each way ([`OutcomeKind`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct OutcomeCounts {
    pub converged: usize,
    pub outside_tolerance: usize,
    pub features_lost: usize,
    pub heading_limit: usize,
    pub estimation_failed: usize,
    pub control_failed: usize,
    pub camera_failed: usize,
    pub unsafe_value: usize,
    pub error: usize,
}

/// What a sweep measured (`sweep.json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepReport {
    /// Starts in the sweep: `converged + failed + errors`.
    pub total: usize,
    /// Runs that ended within the scenario's tolerance.
    pub converged: usize,
    /// Runs that started but did not converge (stopped by a failure, or ended outside the
    /// tolerance).
    pub failed: usize,
    /// Starts that could not run ([`OutcomeKind::Error`]).
    pub errors: usize,
    /// `converged / total` (0 for an empty sweep).
    pub success_rate: f64,
    /// The same counts by outcome.
    pub by_outcome: OutcomeCounts,
    /// Starts inside the documented domain, `|psi0| < DOMAIN_PSI0_DEG` (50 deg): bin [0, 50).
    pub inside_domain: BinRate,
    /// Starts outside it, `|psi0|` in [50, 90].
    pub outside_domain: BinRate,
    /// 12 bins of 30 deg of the bearing around the target ([`bearing_deg`]), from
    /// [-180, -150) to [150, 180]; 0 is behind the target.
    pub by_bearing: Vec<BinRate>,
    /// 6 bins of 30 deg of psi0, from [-90, -60) to [60, 90].
    pub by_psi0: Vec<BinRate>,
    /// 6 bins of 30 deg of the start heading phi, from [-90, -60) to [60, 90].
    pub by_heading: Vec<BinRate>,
    /// Median final distance to the target of the converged runs, m.
    pub median_position_error_m_converged: Option<f64>,
    /// Largest final distance to the target of the converged runs, m.
    pub max_position_error_m_converged: Option<f64>,
    /// Median final heading error of the converged runs, deg.
    pub median_orientation_error_deg_converged: Option<f64>,
    /// Largest final heading error of the converged runs, deg.
    pub max_orientation_error_deg_converged: Option<f64>,
    /// Median final distance to the target of every run that started, m.
    pub median_position_error_m_all: Option<f64>,
}

/// `n` bins of equal width over `[lo, hi]`.
fn bins(lo: f64, hi: f64, n: usize) -> Vec<BinRate> {
    let w = (hi - lo) / n as f64;
    (0..n)
        .map(|i| BinRate::new(lo + i as f64 * w, lo + (i + 1) as f64 * w))
        .collect()
}

/// Adds a start with quantity `v` to the bin it falls in (none if `v` is NaN or outside).
fn add_to(bins: &mut [BinRate], v: f64, converged: bool) {
    let (Some(first), Some(last)) = (bins.first(), bins.last()) else {
        return;
    };
    if !(first.lo_deg..=last.hi_deg).contains(&v) {
        return;
    }
    let w = first.hi_deg - first.lo_deg;
    let i = (((v - first.lo_deg) / w) as usize).min(bins.len() - 1);
    bins[i].add(converged);
}

pub(crate) fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

pub(crate) fn max(v: &[f64]) -> Option<f64> {
    v.iter().copied().reduce(f64::max)
}

/// Aggregates a sweep's outcomes.
pub fn report(outcomes: &[SweepOutcome]) -> SweepReport {
    let mut counts = OutcomeCounts::default();
    let mut inside = BinRate::new(0.0, DOMAIN_PSI0_DEG);
    let mut outside = BinRate::new(DOMAIN_PSI0_DEG, 90.0);
    let mut by_bearing = bins(-180.0, 180.0, 12);
    let mut by_psi0 = bins(-90.0, 90.0, 6);
    let mut by_heading = bins(-90.0, 90.0, 6);
    let (mut pos_conv, mut ori_conv, mut pos_all) = (Vec::new(), Vec::new(), Vec::new());
    for o in outcomes {
        let ok = o.converged();
        *match o.kind {
            OutcomeKind::Converged => &mut counts.converged,
            OutcomeKind::OutsideTolerance => &mut counts.outside_tolerance,
            OutcomeKind::FeaturesLost => &mut counts.features_lost,
            OutcomeKind::HeadingLimit => &mut counts.heading_limit,
            OutcomeKind::EstimationFailed => &mut counts.estimation_failed,
            OutcomeKind::ControlFailed => &mut counts.control_failed,
            OutcomeKind::CameraFailed => &mut counts.camera_failed,
            OutcomeKind::UnsafeValue => &mut counts.unsafe_value,
            OutcomeKind::Error => &mut counts.error,
        } += 1;
        let psi0 = o.psi0_deg.abs();
        if psi0 < DOMAIN_PSI0_DEG {
            inside.add(ok);
        } else if psi0 <= 90.0 {
            outside.add(ok);
        }
        add_to(&mut by_bearing, bearing_deg(o.start), ok);
        add_to(&mut by_psi0, o.psi0_deg, ok);
        add_to(&mut by_heading, o.start[2], ok);
        if let Some(s) = &o.summary {
            pos_all.push(s.final_error.position_m);
            if ok {
                pos_conv.push(s.final_error.position_m);
                ori_conv.push(s.final_error.orientation_deg);
            }
        }
    }
    for b in by_bearing
        .iter_mut()
        .chain(&mut by_psi0)
        .chain(&mut by_heading)
        .chain([&mut inside, &mut outside])
    {
        b.finish();
    }
    let total = outcomes.len();
    let converged = counts.converged;
    let errors = counts.error;
    SweepReport {
        total,
        converged,
        failed: total - converged - errors,
        errors,
        success_rate: if total == 0 {
            0.0
        } else {
            converged as f64 / total as f64
        },
        by_outcome: counts,
        inside_domain: inside,
        outside_domain: outside,
        by_bearing,
        by_psi0,
        by_heading,
        max_position_error_m_converged: max(&pos_conv),
        median_position_error_m_converged: median(pos_conv),
        max_orientation_error_deg_converged: max(&ori_conv),
        median_orientation_error_deg_converged: median(ori_conv),
        median_position_error_m_all: median(pos_all),
    }
}

/// Header of `sweep.csv`.
pub const SWEEP_HEADER: &str = "index,x_m,y_m,phi_deg,distance_m,bearing_deg,psi0_deg,outcome,\
                                converged,position_error_m,orientation_error_deg,failure";

/// `sweep.csv`: [`SWEEP_HEADER`], then one row per start, in the order given. Angles in
/// degrees; the error cells are empty for a start that could not run; `failure` is the run's
/// failure or the error, empty when none, quoted when it holds a comma or a quote.
pub fn sweep_csv(outcomes: &[SweepOutcome]) -> String {
    let mut out = String::with_capacity(128 * (outcomes.len() + 1));
    out.push_str(SWEEP_HEADER);
    out.push('\n');
    for o in outcomes {
        let [x, y, phi] = o.start;
        let (pos, ori) = o
            .summary
            .as_ref()
            .map_or((String::new(), String::new()), |s| {
                (
                    cell(s.final_error.position_m),
                    cell(s.final_error.orientation_deg),
                )
            });
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{}\n",
            o.index,
            cell(x),
            cell(y),
            cell(phi),
            cell(distance_m(o.start)),
            cell(bearing_deg(o.start)),
            cell(o.psi0_deg),
            o.kind.label(),
            o.converged(),
            pos,
            ori,
            quote(o.failure().unwrap_or(""))
        ));
    }
    out
}

/// Shortest representation that reads back to the same f64, empty for NaN.
fn cell(v: f64) -> String {
    if v.is_nan() {
        String::new()
    } else {
        format!("{v}")
    }
}

/// A CSV field, quoted (with doubled quotes) when it needs to be.
fn quote(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}
