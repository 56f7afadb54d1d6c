//! The scenario: every parameter of a run, read from one TOML file (`launch/scenarios/*.toml`).
//!
//! Keys, units, defaults and ranges are documented in `docs/SCENARIOS.md`; the field docs below
//! are the same text. Loading goes through four steps, each with its own class of error (a
//! [`ScenarioError`], whose [`ScenarioError::kind`] tells which), and every error message names
//! the file (or the caller's `origin`) and the dotted key:
//!
//! 1. the text is parsed as TOML ([`ScenarioErrorKind::Syntax`], with toml's line/column
//!    snippet);
//! 2. each `--set KEY=VALUE` override is applied to the parsed table
//!    ([`ScenarioErrorKind::BadOverride`] for a malformed one);
//! 3. the table is checked against the schema (the keys and value types a [`Scenario`]
//!    serialises to): [`ScenarioErrorKind::UnknownKey`] (with a "did you mean" hint) and
//!    [`ScenarioErrorKind::WrongType`]; it is then deserialised, which reports
//!    [`ScenarioErrorKind::MissingKey`] and [`ScenarioErrorKind::BadValue`] (e.g. an unknown
//!    enum variant);
//! 4. [`Scenario::validate`] checks every range ([`ScenarioErrorKind::Invalid`]).
//!
//! An error caused by an override says so (`--set KEY=VALUE: ...`); one caused by the file gives
//! the line of the key when it is known.
//!
//! ```text
//! l2.toml: camera.zeta = 1.5 is outside [0, 1] (line 21)
//! l2.toml: unknown key "points.cuont" (line 31); did you mean "points.count"?
//! l2.toml: missing key "start"; add start = [x_m, y_m, phi_deg], the robot's start pose
//! l2.toml: points.count: expected an integer, found a string ("many") (line 31)
//! l2.toml: --set noise_px=abc: noise_px: expected a number, found a string ("abc")
//! ```
//!
//! The scenario also converts itself into what the stages need ([`Scenario::controller_config`],
//! [`Scenario::layout`], [`Scenario::start_pose`], [`Scenario::transfer_source`], ...): degrees
//! in the file, radians everywhere else.

use std::path::Path;

use serde::{Deserialize, Serialize};
use toml::{Table, Value};
use trifocal_control::{
    ApproachMode, ApproachParams, ControllerConfig, Limits, PlanParams, SuperTwistingGains,
};
use trifocal_geometry::camera::{Calibration, CalibrationError, Camera, ModelKind};
use trifocal_geometry::synthetic::Layout;
use trifocal_geometry::tensor::PlanarPose;
use trifocal_geometry::virtual_target::{TransferSource, VirtualTargetConfig};

/// The default scenario, relative to the workspace root: the paper's L2 start with the
/// hypercatadioptric camera.
pub const DEFAULT_SCENARIO: &str = "launch/scenarios/l2-hypercatadioptric.toml";

/// Fewest scene points a scenario may have. The run needs at least 12 points seen both from the
/// start and in the target view (fewer is a run-time error, `runner::MIN_VISIBLE_POINTS`): T(0)
/// has 12 unknowns and needs 3 triplets at the very least (Tbar(t): 20 and 5), but a usable
/// estimate under noise, and the robust estimator, need far more. A scene with fewer points
/// could never satisfy that.
pub const MIN_POINTS: usize = 12;

/// Most scene points a scenario may have: the capacity of a feature frame.
pub const MAX_POINTS: usize = 256;

/// Largest |psi0| (deg) of the verified domain (docs/METHOD.md 3.11); beyond it
/// [`Scenario::domain_warning`] warns.
pub const DOMAIN_PSI0_DEG: f64 = 50.0;

/// With the perspective camera and the band scene, a start heading beyond this (deg) faces away
/// from the scene and [`Scenario::domain_warning`] warns.
pub const PERSPECTIVE_PHI_WARN_DEG: f64 = 60.0;

/// Every parameter of a run. Field names are the TOML keys.
///
/// Build one with [`Scenario::load`], [`Scenario::load_with_overrides`] or
/// [`Scenario::from_toml_str`], which validate; a value built or changed in code should be
/// checked with [`Scenario::validate`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Free text shown in the summary.
    #[serde(default)]
    pub description: String,
    /// Where the robot is placed (C1): `[x_m, y_m, phi_deg]` in the target frame (the target is
    /// `(0, 0, 0)`, the robot drives along its +y, phi is counter-clockwise). Required.
    pub start: [f64; 3],
    /// Seed of the scene and of the noise (PCG-64).
    #[serde(default = "defaults::seed")]
    pub seed: u64,
    /// Pixel noise, standard deviation per image coordinate, px.
    #[serde(default = "defaults::noise_px")]
    pub noise_px: f64,
    /// Simulated duration of the run after t = 0, s.
    #[serde(default = "defaults::t_end_s")]
    pub t_end_s: f64,
    /// The camera, in the geometry crate's calibration schema (also usable as a standalone
    /// calibration file). Required.
    pub camera: Calibration,
    /// The synthetic scene.
    #[serde(default)]
    pub points: Points,
    /// Imperfect tracking injected by the synthetic camera, and the robust estimator.
    #[serde(default)]
    pub tracking: Tracking,
    /// The open-loop initial move C1 -> C2(0).
    #[serde(default)]
    pub initial_move: InitialMove,
    /// How the virtual target is built.
    #[serde(default)]
    pub virtual_target: VirtualTargetSettings,
    /// Control law parameters.
    #[serde(default)]
    pub control: ControlSettings,
    /// The approach phase for starts beside the target.
    #[serde(default)]
    pub approach: ApproachSettings,
    /// Saturation of the commands.
    #[serde(default)]
    pub limits: LimitSettings,
    /// Loop timing.
    #[serde(default)]
    pub timing: Timing,
    /// When a run counts as converged.
    #[serde(default)]
    pub tolerance: Tolerance,
    /// The processes of a multi-process run.
    #[serde(default)]
    pub services: Services,
    /// Injected bad frames (tests of fault handling).
    #[serde(default)]
    pub faults: Faults,
}

/// The synthetic scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Points {
    /// Number of 3D points, in [`MIN_POINTS`, `MAX_POINTS`].
    pub count: usize,
    /// `ring` (around the target, for omnidirectional cameras) or `band` (ahead of the target,
    /// for a forward perspective camera).
    pub layout: LayoutKind,
    /// Inner ring radius, m (`ring` only).
    pub r_min_m: f64,
    /// Outer ring radius, m (`ring` only).
    pub r_max_m: f64,
    /// Near edge of the band along the target's y, m (`band` only).
    pub y_min_m: f64,
    /// Far edge of the band, m (`band` only).
    pub y_max_m: f64,
    /// Half width of the band, |x| < half_width_m, m (`band` only).
    pub half_width_m: f64,
    /// Lowest point height relative to the cameras' plane, m.
    pub z_min_m: f64,
    /// Highest point height relative to the cameras' plane, m.
    pub z_max_m: f64,
}

/// The shape of the synthetic scene (TOML: `"ring"`, `"band"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LayoutKind {
    /// Around the target, for omnidirectional cameras.
    Ring,
    /// Ahead of the target, for a forward perspective camera.
    Band,
}

/// Imperfect tracking, injected by the synthetic camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tracking {
    /// Probability, per feature and frame, that a feature is not reported.
    pub dropout: f64,
    /// Probability, per feature and frame, that a feature is reported with another point's
    /// measurement (a wrong match).
    pub wrong_match_rate: f64,
    /// Robust (LO-MSAC) tensor estimation: `auto` (on when wrong matches are injected), `on`,
    /// `off`.
    pub robust: RobustMode,
    /// Inlier threshold of the robust estimator, in multiples of the angular noise
    /// (noise_px / f_px).
    pub robust_threshold_sigma: f64,
}

/// Whether the tensor is estimated robustly (TOML: `"auto"`, `"on"`, `"off"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RobustMode {
    /// Robust when wrong matches are injected (`tracking.wrong_match_rate > 0`).
    Auto,
    /// Always robust (LO-MSAC).
    On,
    /// Always the linear estimate.
    Off,
}

/// The open-loop move from C1 to C2(0) that gives T(0) its baseline and the run its scale.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialMove {
    /// Distance, m (measured by odometry).
    pub d0_m: f64,
    /// Speed, m/s.
    pub speed_mps: f64,
}

/// How the virtual target view is built at t = 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VirtualTargetSettings {
    /// `initial-target` (robust default) or `initial-current` (the paper's).
    pub source: SourceKind,
    /// Value of the tz-elements of the normalised virtual tensor.
    pub tz_norm: f64,
}

/// Which two views the scene points are transferred from into the virtual target view (TOML:
/// `"initial-target"`, `"initial-current"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SourceKind {
    /// (initial p, target p''): baseline C1-C3, the robust default.
    InitialTarget,
    /// (initial p, current p'(0)): baseline d0, the paper's choice, much noisier.
    InitialCurrent,
}

/// Control law parameters (docs/METHOD.md 3.7-3.10).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSettings {
    /// Horizon of the xi1 cosine, s.
    pub tau_s: f64,
    /// Duration of the in-place rotation of the initial-motion plan, s.
    pub tau1_s: f64,
    /// Gain K* of xi2d = K* psi in the initial-motion plan.
    pub k_star: f64,
    /// Eq. 10 only for K0 in [k0_min, k0_max].
    pub k0_min: f64,
    /// See `k0_min`.
    pub k0_max: f64,
    /// Eq. 10 needs |psi0| above this, deg.
    pub psi0_min_deg: f64,
    /// Rotations below this are skipped, deg.
    pub min_rotation_deg: f64,
    /// Super-twisting proportional (square-root) gains (channel 1 = xi1/v, channel 2 = xi2/w).
    pub k1: [f64; 2],
    /// Super-twisting integral gains (channel 1, channel 2).
    pub k2: [f64; 2],
    /// Time constant of the psi low-pass, s.
    pub psi_filter_s: f64,
    /// End fade of xi2d between these fractions of |t2(0)|: 0 below `fade_lo`, 1 above
    /// `fade_hi`.
    pub fade_lo: f64,
    /// See `fade_lo`.
    pub fade_hi: f64,
}

/// The approach phase for starts beside the target (docs/METHOD.md, "Starts beside the
/// target"; degrees here, radians in [`ApproachParams`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ApproachSettings {
    /// `auto` (when |psi0| > `trigger_psi_deg`), `on` (always) or `off` (the published method).
    pub mode: ApproachMode,
    /// psiA, deg.
    pub trigger_psi_deg: f64,
    /// psiW: the waypoints' angle from the target's axis, deg.
    pub waypoint_psi_deg: f64,
    /// rW: their distance from the target, m.
    pub waypoint_distance_m: f64,
    /// vA: top speed, m/s.
    pub v_max_mps: f64,
    /// wA: top turn rate, deg/s.
    pub w_max_dps: f64,
    /// kvA: speed per metre to the waypoint, 1/s.
    pub kv: f64,
    /// kwA: turn rate per unit of heading error, 1/s.
    pub kw: f64,
    /// tolA: the waypoint is reached within this distance, m.
    pub waypoint_tolerance_m: f64,
    /// psiE: the go stage ends inside the cone |psi| < psiE on the waypoint's side, deg.
    pub enter_psi_deg: f64,
    /// stallA: no 5 cm of progress within this time is a stall, s.
    pub stall_s: f64,
    /// accA: |dv/dt| bound, m/s^2.
    pub a_max_mps2: f64,
    /// alA: |dw/dt| bound, deg/s^2.
    pub alpha_max_dps2: f64,
    /// The turn ends within this heading error, deg.
    pub turn_tolerance_deg: f64,
    /// After the hand-over at t_B the xi1 cosine runs over [t_B, max(tau, t_B + min_law_s)], s.
    pub min_law_s: f64,
    /// Largest |phi| the approach plans for, deg (180 = any; a perspective camera needs less to
    /// keep its scene in view).
    pub heading_limit_deg: f64,
}

/// Saturation of the commands (degrees here, radians in [`Limits`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitSettings {
    /// |v| bound, m/s.
    pub v_max_mps: f64,
    /// |w| bound, deg/s.
    pub w_max_dps: f64,
    /// |dv/dt| bound, m/s^2.
    pub a_max_mps2: f64,
    /// |dw/dt| bound, deg/s^2.
    pub alpha_max_dps2: f64,
}

/// Loop timing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Loop period Ts, s.
    pub period_s: f64,
    /// `lockstep` (simulated time, as fast as the stages go, deterministic) or `realtime`
    /// (the camera ticks every `period_s` of wall-clock time, the plant integrates in real
    /// time). Multi-process runs only: the in-process runner is always lockstep.
    pub mode: TimingMode,
    /// Lockstep: the plant ends the run with an error when no command arrives for this long, s.
    pub command_timeout_s: f64,
}

/// See [`Timing::mode`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimingMode {
    Lockstep,
    Realtime,
}

/// The processes of a multi-process run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Services {
    /// The camera process: a binary name (looked up next to the launcher, then on PATH) or a
    /// path. Swap in a real camera here (docs/CONTRACT.md, "Write your own camera process").
    pub camera: String,
    /// Optional CPU (0-based) each service is pinned to.
    pub affinity: Affinity,
}

/// CPU pinning per service (absent: the scheduler decides).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Affinity {
    pub camera: Option<usize>,
    pub tensor: Option<usize>,
    pub control: Option<usize>,
    pub plant: Option<usize>,
}

impl Affinity {
    /// (service, cpu) for the pinned ones.
    pub fn pinned(&self) -> impl Iterator<Item = (&'static str, usize)> {
        [
            ("camera", self.camera),
            ("tensor", self.tensor),
            ("control", self.control),
            ("plant", self.plant),
        ]
        .into_iter()
        .filter_map(|(name, cpu)| cpu.map(|c| (name, c)))
    }
}

/// Faults the synthetic camera injects, to exercise the pipeline's handling of bad frames.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Faults {
    /// Frames (by seq) sent with every bearing set to NaN.
    pub nan_frames: Vec<u64>,
    /// Frames (by seq) sent with no features.
    pub empty_frames: Vec<u64>,
}

/// When a run counts as converged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tolerance {
    /// Largest final distance to the target, m.
    pub position_m: f64,
    /// Largest final heading error, deg.
    pub orientation_deg: f64,
}

mod defaults {
    pub fn seed() -> u64 {
        1
    }
    pub fn noise_px() -> f64 {
        0.5
    }
    pub fn t_end_s() -> f64 {
        100.0
    }
}

impl Default for Points {
    fn default() -> Self {
        Self {
            count: 60,
            layout: LayoutKind::Ring,
            r_min_m: 4.0,
            r_max_m: 22.0,
            y_min_m: 4.0,
            y_max_m: 30.0,
            half_width_m: 14.0,
            z_min_m: -0.5,
            z_max_m: 3.0,
        }
    }
}

impl Default for Tracking {
    fn default() -> Self {
        Self {
            dropout: 0.0,
            wrong_match_rate: 0.0,
            robust: RobustMode::Auto,
            robust_threshold_sigma: 5.0,
        }
    }
}

impl Default for InitialMove {
    fn default() -> Self {
        Self {
            d0_m: 1.0,
            speed_mps: 0.1,
        }
    }
}

impl Default for VirtualTargetSettings {
    fn default() -> Self {
        Self {
            source: SourceKind::InitialTarget,
            tz_norm: 1.0,
        }
    }
}

impl Default for ControlSettings {
    fn default() -> Self {
        Self {
            tau_s: 90.0,
            tau1_s: 18.0,
            k_star: 2.0,
            k0_min: PlanParams::default().k0_min,
            k0_max: 10.0,
            psi0_min_deg: 2.0,
            min_rotation_deg: 3.0,
            k1: [0.03, 0.05],
            k2: [0.001, 0.002],
            psi_filter_s: 3.0,
            fade_lo: 0.025,
            fade_hi: 0.05,
        }
    }
}

impl Default for ApproachSettings {
    fn default() -> Self {
        let p = ApproachParams::default();
        Self {
            mode: p.mode,
            trigger_psi_deg: p.psi_trigger.to_degrees(),
            waypoint_psi_deg: p.psi_waypoint.to_degrees(),
            waypoint_distance_m: p.r_waypoint,
            v_max_mps: p.v_max,
            w_max_dps: p.w_max.to_degrees(),
            kv: p.kv,
            kw: p.kw,
            waypoint_tolerance_m: p.tolerance,
            enter_psi_deg: p.psi_enter.to_degrees(),
            stall_s: p.stall_s,
            a_max_mps2: p.a_max,
            alpha_max_dps2: p.alpha_max.to_degrees(),
            turn_tolerance_deg: p.turn_tolerance.to_degrees(),
            min_law_s: p.min_law_s,
            heading_limit_deg: p.heading_limit.to_degrees(),
        }
    }
}

impl ApproachSettings {
    /// The control crate's parameters (radians).
    pub fn params(&self) -> ApproachParams {
        ApproachParams {
            mode: self.mode,
            psi_trigger: self.trigger_psi_deg.to_radians(),
            psi_waypoint: self.waypoint_psi_deg.to_radians(),
            r_waypoint: self.waypoint_distance_m,
            v_max: self.v_max_mps,
            w_max: self.w_max_dps.to_radians(),
            kv: self.kv,
            kw: self.kw,
            tolerance: self.waypoint_tolerance_m,
            psi_enter: self.enter_psi_deg.to_radians(),
            stall_s: self.stall_s,
            a_max: self.a_max_mps2,
            alpha_max: self.alpha_max_dps2.to_radians(),
            turn_tolerance: self.turn_tolerance_deg.to_radians(),
            min_law_s: self.min_law_s,
            heading_limit: self.heading_limit_deg.to_radians(),
        }
    }
}

impl Default for LimitSettings {
    fn default() -> Self {
        Self {
            v_max_mps: 0.5,
            w_max_dps: 30.0,
            a_max_mps2: 0.5,
            alpha_max_dps2: 60.0,
        }
    }
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            period_s: 0.3,
            mode: TimingMode::Lockstep,
            command_timeout_s: 10.0,
        }
    }
}

/// The synthetic camera's binary.
pub const SYNTHETIC_CAMERA: &str = "trifocal-camera";

impl Default for Services {
    fn default() -> Self {
        Self {
            camera: SYNTHETIC_CAMERA.to_string(),
            affinity: Affinity::default(),
        }
    }
}

impl Default for Tolerance {
    fn default() -> Self {
        Self {
            position_m: 0.05,
            orientation_deg: 1.0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// A value that fails a range check of [`Scenario::validate`]. The message starts with the
/// dotted key, e.g. `camera.zeta = 1.5 is outside [0, 1]`.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct InvalidValue {
    /// The dotted key at fault, e.g. `camera.zeta`.
    pub key: String,
    /// Other keys the check involves (`points.r_max_m` for `points.r_min_m < points.r_max_m`).
    pub related: Vec<String>,
    /// The full message, starting with the key.
    pub message: String,
}

impl InvalidValue {
    fn new(key: &str, message: String) -> Self {
        Self {
            key: key.to_owned(),
            related: Vec::new(),
            message,
        }
    }

    fn with_related(mut self, key: &str) -> Self {
        self.related.push(key.to_owned());
        self
    }
}

/// Why a scenario was rejected. Every message starts with the file (the `origin`), names the
/// dotted key at fault, says when the problem came from a `--set KEY=VALUE` override, and gives
/// the line of the key in the file when it is known.
///
/// A pointer-sized wrapper around [`ScenarioErrorKind`] (which has the details), so that
/// `Result<_, ScenarioError>` and the error enums that wrap it stay small.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(transparent)]
pub struct ScenarioError(Box<ScenarioErrorKind>);

impl ScenarioError {
    /// What went wrong, in detail.
    pub fn kind(&self) -> &ScenarioErrorKind {
        &self.0
    }

    /// The file (or origin) the error is about.
    pub fn origin(&self) -> &str {
        self.0.origin()
    }

    /// The dotted key at fault, when the error is about one key.
    pub fn key(&self) -> Option<&str> {
        self.0.key()
    }

    /// The `--set KEY=VALUE` argument the error came from, if any.
    pub fn set_arg(&self) -> Option<&str> {
        self.0.set_arg()
    }
}

impl From<ScenarioErrorKind> for ScenarioError {
    fn from(kind: ScenarioErrorKind) -> Self {
        Self(Box::new(kind))
    }
}

/// The kinds of [`ScenarioError`]; the `Display` of each is the full message.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ScenarioErrorKind {
    /// The file could not be read.
    #[error("cannot read {origin}: {message}")]
    Io {
        /// The file.
        origin: String,
        /// The operating system's message.
        message: String,
    },
    /// The text is not TOML (toml's message: line, column and a snippet).
    #[error("{origin}: invalid TOML: {message}")]
    Syntax {
        /// The file.
        origin: String,
        /// toml's message.
        message: String,
    },
    /// A `--set` argument is malformed (no `=`, empty key or value, unparsable value, or a path
    /// through a value that is not a table).
    #[error("{origin}: --set {arg}: {message}")]
    BadOverride {
        /// The file the override applies to.
        origin: String,
        /// The argument as given.
        arg: String,
        /// What is wrong with it.
        message: String,
    },
    /// A key that is not part of the schema (a typo, or a key in the wrong table).
    #[error("{origin}: {}unknown key \"{key}\"{}{hint}", set_prefix(.set), line_suffix(.line))]
    UnknownKey {
        /// The file.
        origin: String,
        /// Dotted key.
        key: String,
        /// Line of the key in the file (1-based), when it comes from the file.
        line: Option<usize>,
        /// The `--set` argument that introduced it, if any.
        set: Option<String>,
        /// A suggestion (`; did you mean ...`) or the list of valid keys; may be empty.
        hint: String,
    },
    /// A required key (`start`, `camera`, or one of the camera's) is absent.
    #[error("{origin}: {}missing key \"{key}\"{hint}", set_prefix(.set))]
    MissingKey {
        /// The file.
        origin: String,
        /// Dotted key.
        key: String,
        /// The `--set` argument that replaced the enclosing table, if any.
        set: Option<String>,
        /// What to add; may be empty.
        hint: String,
    },
    /// A value of the wrong TOML type (a string for a number, an array of the wrong length...).
    #[error(
        "{origin}: {}{key}: expected {expected}, found {found}{}",
        set_prefix(.set),
        line_suffix(.line)
    )]
    WrongType {
        /// The file.
        origin: String,
        /// Dotted key.
        key: String,
        /// What the schema wants, e.g. `a number`.
        expected: String,
        /// What was given, e.g. `a string ("abc")`.
        found: String,
        /// Line of the key in the file, when it comes from the file.
        line: Option<usize>,
        /// The `--set` argument that set it, if any.
        set: Option<String>,
    },
    /// A value of the right type that serde rejects (an unknown enum variant, an integer too
    /// large for its field); the message is serde's.
    #[error("{origin}: {}{}{message}{}", set_prefix(.set), key_prefix(.key), line_suffix(.line))]
    BadValue {
        /// The file.
        origin: String,
        /// Dotted key (empty if serde did not say).
        key: String,
        /// serde's message.
        message: String,
        /// Line of the key in the file, when it comes from the file.
        line: Option<usize>,
        /// The `--set` argument that set it, if any.
        set: Option<String>,
    },
    /// A value outside its range ([`Scenario::validate`]).
    #[error("{origin}: {}{error}{}", set_prefix(.set), line_suffix(.line))]
    Invalid {
        /// The file.
        origin: String,
        /// The failed check.
        error: InvalidValue,
        /// Line of the key in the file, when it comes from the file.
        line: Option<usize>,
        /// The `--set` argument that set the key, if any.
        set: Option<String>,
    },
}

fn set_prefix(set: &Option<String>) -> String {
    set.as_ref()
        .map(|arg| format!("--set {arg}: "))
        .unwrap_or_default()
}

fn line_suffix(line: &Option<usize>) -> String {
    line.map(|l| format!(" (line {l})")).unwrap_or_default()
}

fn key_prefix(key: &str) -> String {
    if key.is_empty() {
        String::new()
    } else {
        format!("{key}: ")
    }
}

impl ScenarioErrorKind {
    /// The file (or origin) the error is about.
    pub fn origin(&self) -> &str {
        match self {
            Self::Io { origin, .. }
            | Self::Syntax { origin, .. }
            | Self::BadOverride { origin, .. }
            | Self::UnknownKey { origin, .. }
            | Self::MissingKey { origin, .. }
            | Self::WrongType { origin, .. }
            | Self::BadValue { origin, .. }
            | Self::Invalid { origin, .. } => origin,
        }
    }

    /// The dotted key at fault, when the error is about one key.
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::Io { .. } | Self::Syntax { .. } => None,
            Self::BadOverride { arg, .. } => arg
                .split_once('=')
                .map(|(k, _)| k.trim())
                .filter(|k| !k.is_empty()),
            Self::UnknownKey { key, .. }
            | Self::MissingKey { key, .. }
            | Self::WrongType { key, .. } => Some(key),
            Self::BadValue { key, .. } => (!key.is_empty()).then_some(key.as_str()),
            Self::Invalid { error, .. } => Some(&error.key),
        }
    }

    /// The `--set KEY=VALUE` argument the error came from, if any.
    pub fn set_arg(&self) -> Option<&str> {
        match self {
            Self::BadOverride { arg, .. } => Some(arg),
            Self::UnknownKey { set, .. }
            | Self::MissingKey { set, .. }
            | Self::WrongType { set, .. }
            | Self::BadValue { set, .. }
            | Self::Invalid { set, .. } => set.as_deref(),
            Self::Io { .. } | Self::Syntax { .. } => None,
        }
    }
}

/// For callers that validate a scenario built in code (no file): the origin is `scenario`.
impl From<InvalidValue> for ScenarioError {
    fn from(error: InvalidValue) -> Self {
        ScenarioErrorKind::Invalid {
            origin: "scenario".to_owned(),
            error,
            line: None,
            set: None,
        }
        .into()
    }
}

// ---------------------------------------------------------------------------------------------
// Loading
// ---------------------------------------------------------------------------------------------

impl Scenario {
    /// Reads, parses and validates a scenario file. Errors name the path as given.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        Self::load_with_overrides(path, &[])
    }

    /// [`Scenario::load`], with `--set KEY=VALUE` overrides applied, in order, before the schema
    /// check and the validation. KEY is a dotted path (`camera.zeta`, `start`, `points.count`);
    /// VALUE is a TOML value (`0.9`, `1`, `[4, -9, 40]`, `"initial-current"`,
    /// `{ count = 80, layout = "band" }`), or a bare word taken as a string
    /// (`virtual_target.source=initial-current`). Integers are accepted for number keys.
    /// Intermediate tables are created as needed; a key outside the schema is an error that
    /// names the `--set` argument.
    pub fn load_with_overrides(
        path: &Path,
        overrides: &[String],
    ) -> Result<Scenario, ScenarioError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioErrorKind::Io {
            origin: origin.clone(),
            message: e.to_string(),
        })?;
        Self::from_toml_str_with_overrides(&text, &origin, overrides)
    }

    /// Parses and validates a scenario from TOML text; `origin` (usually the file name) starts
    /// every error message.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        Self::from_toml_str_with_overrides(text, origin, &[])
    }

    /// [`Scenario::from_toml_str`] with `--set` overrides (see
    /// [`Scenario::load_with_overrides`]).
    pub fn from_toml_str_with_overrides(
        text: &str,
        origin: &str,
        overrides: &[String],
    ) -> Result<Scenario, ScenarioError> {
        let mut table: Table =
            text.parse()
                .map_err(|e: toml::de::Error| ScenarioErrorKind::Syntax {
                    origin: origin.to_owned(),
                    message: e.to_string().trim_end().to_owned(),
                })?;

        let mut applied = Vec::with_capacity(overrides.len());
        for arg in overrides {
            let bad = |message: String| ScenarioErrorKind::BadOverride {
                origin: origin.to_owned(),
                arg: arg.clone(),
                message,
            };
            let ov = Override::parse(arg).map_err(bad)?;
            ov.apply(&mut table).map_err(bad)?;
            applied.push(ov);
        }

        // Where a problem with `keys` came from: the last override that touched one of them,
        // else the file (with the line of the first of them that the file has).
        let source = |keys: &[&str]| -> (Option<String>, Option<usize>) {
            let set = applied
                .iter()
                .rev()
                .find(|ov| keys.iter().any(|k| ov.touches(k)))
                .map(|ov| ov.arg.clone());
            let line = match set {
                Some(_) => None,
                None => keys.iter().find_map(|k| key_line(text, k)),
            };
            (set, line)
        };

        let schema = schema();
        if let Err(issue) = check_table(&table, &schema, "") {
            return Err(match issue {
                SchemaIssue::Unknown { key } => {
                    let (set, line) = source(&[&key]);
                    ScenarioErrorKind::UnknownKey {
                        origin: origin.to_owned(),
                        hint: unknown_key_hint(&key, &schema),
                        key,
                        line,
                        set,
                    }
                }
                SchemaIssue::Type {
                    key,
                    expected,
                    found,
                } => {
                    let (set, line) = source(&[&key]);
                    ScenarioErrorKind::WrongType {
                        origin: origin.to_owned(),
                        key,
                        expected,
                        found,
                        line,
                        set,
                    }
                }
            }
            .into());
        }

        let scenario: Scenario = table.try_into().map_err(|e: toml::de::Error| {
            let (path, message) = error_path(&e);
            let field = |prefix: &str| {
                message
                    .strip_prefix(prefix)
                    .and_then(|rest| rest.split('`').next())
                    .map(|f| join_key(&path, f))
            };
            if let Some(key) = field("missing field `") {
                let (set, _) = source(&[&key]);
                ScenarioErrorKind::MissingKey {
                    origin: origin.to_owned(),
                    hint: missing_key_hint(&key),
                    key,
                    set,
                }
            } else if let Some(key) = field("unknown field `") {
                // Normally caught by the schema check; kept as a backstop.
                let (set, line) = source(&[&key]);
                ScenarioErrorKind::UnknownKey {
                    origin: origin.to_owned(),
                    hint: unknown_key_hint(&key, &schema),
                    key,
                    line,
                    set,
                }
            } else {
                let (set, line) = source(&[&path]);
                ScenarioErrorKind::BadValue {
                    origin: origin.to_owned(),
                    key: path,
                    message,
                    line,
                    set,
                }
            }
        })?;

        scenario.validate().map_err(|error| {
            let mut keys = vec![error.key.as_str()];
            keys.extend(error.related.iter().map(String::as_str));
            let (set, line) = source(&keys);
            ScenarioErrorKind::Invalid {
                origin: origin.to_owned(),
                error,
                line,
                set,
            }
        })?;
        Ok(scenario)
    }

    /// The scenario as TOML text, every key explicit (e.g. to record the scenario of a run);
    /// [`Scenario::from_toml_str`] reads it back to an equal scenario. Fails only for values
    /// TOML cannot hold (a `seed` above `i64::MAX`, which no file can give).
    pub fn to_toml_string(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }
}

/// One `--set KEY=VALUE`.
struct Override {
    arg: String,
    key: String,
    path: Vec<String>,
    value: Value,
}

impl Override {
    fn parse(arg: &str) -> Result<Override, String> {
        let Some((key, value)) = arg.split_once('=') else {
            return Err("expected KEY=VALUE, e.g. --set camera.zeta=0.8".to_owned());
        };
        let key = key.trim();
        if key.is_empty() {
            return Err("the KEY before '=' is empty".to_owned());
        }
        let path: Vec<String> = key.split('.').map(|s| s.trim().to_owned()).collect();
        let valid_segment = |s: &String| {
            !s.is_empty()
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        };
        if !path.iter().all(valid_segment) {
            return Err(format!(
                "\"{key}\" is not a dotted key (names of letters, digits, '_' and '-' joined \
                 by '.')"
            ));
        }
        let value = value.trim();
        if value.is_empty() {
            return Err("the VALUE after '=' is empty (write \"\" for an empty string)".to_owned());
        }
        let value = match value.parse::<Value>() {
            Ok(v) => v,
            // Quoted strings, arrays and inline tables must be valid TOML; anything else that
            // is not a TOML value is a bare word, taken as a string.
            Err(e) if value.starts_with(['[', '{', '"', '\'']) => {
                return Err(format!(
                    "\"{value}\" is not a valid TOML value: {}",
                    e.message()
                ));
            }
            Err(_) => Value::String(value.to_owned()),
        };
        Ok(Override {
            arg: arg.to_owned(),
            key: path.join("."),
            path,
            value,
        })
    }

    /// Sets the value, creating missing intermediate tables.
    fn apply(&self, table: &mut Table) -> Result<(), String> {
        let (last, parents) = self
            .path
            .split_last()
            .expect("a key has one segment at least");
        let mut t = table;
        for (i, seg) in parents.iter().enumerate() {
            t = match t
                .entry(seg.clone())
                .or_insert_with(|| Value::Table(Table::new()))
            {
                Value::Table(inner) => inner,
                other => {
                    return Err(format!(
                        "{} is {}, not a table",
                        self.path[..=i].join("."),
                        describe(other)
                    ));
                }
            };
        }
        t.insert(last.clone(), self.value.clone());
        Ok(())
    }

    /// Whether this override set `key` or a table containing it, or created `key` as a table.
    fn touches(&self, key: &str) -> bool {
        let within = |long: &str, short: &str| {
            long.strip_prefix(short)
                .is_some_and(|rest| rest.is_empty() || rest.starts_with('.'))
        };
        !key.is_empty() && (within(key, &self.key) || within(&self.key, key))
    }
}

/// The schema: the table every valid scenario serialises to (all keys, with values of the
/// right types; a unified camera so that `camera.zeta` is present).
fn schema() -> Table {
    let reference = Scenario {
        description: String::new(),
        start: [0.0, -1.0, 0.0],
        seed: defaults::seed(),
        noise_px: defaults::noise_px(),
        t_end_s: defaults::t_end_s(),
        camera: Calibration::paper_hypercatadioptric(),
        points: Points::default(),
        tracking: Tracking::default(),
        initial_move: InitialMove::default(),
        virtual_target: VirtualTargetSettings::default(),
        control: ControlSettings::default(),
        approach: ApproachSettings::default(),
        limits: LimitSettings::default(),
        timing: Timing::default(),
        tolerance: Tolerance::default(),
        // Every optional key present, so that the schema knows it.
        services: Services {
            affinity: Affinity {
                camera: Some(0),
                tensor: Some(0),
                control: Some(0),
                plant: Some(0),
            },
            ..Services::default()
        },
        faults: Faults {
            nan_frames: vec![0],
            empty_frames: vec![0],
        },
    };
    Table::try_from(&reference).expect("the reference scenario serialises to a table")
}

enum SchemaIssue {
    Unknown {
        key: String,
    },
    Type {
        key: String,
        expected: String,
        found: String,
    },
}

fn join_key(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_owned()
    } else {
        format!("{prefix}.{key}")
    }
}

/// Checks that every key of `user` exists in `schema` with a compatible value (missing keys are
/// left to serde, which knows the defaults).
fn check_table(user: &Table, schema: &Table, prefix: &str) -> Result<(), SchemaIssue> {
    for (name, value) in user {
        let key = join_key(prefix, name);
        let Some(reference) = schema.get(name) else {
            return Err(SchemaIssue::Unknown { key });
        };
        match (reference, value) {
            (Value::Table(r), Value::Table(u)) => check_table(u, r, &key)?,
            _ if compatible(value, reference) => {}
            _ => {
                return Err(SchemaIssue::Type {
                    expected: match (reference, value) {
                        (Value::Integer(_), Value::Integer(_)) => {
                            "a non-negative integer".to_owned()
                        }
                        _ => expected(reference),
                    },
                    found: describe(value),
                    key,
                });
            }
        }
    }
    Ok(())
}

/// Whether a (non-table) value can take the place of `reference`: integers for numbers,
/// non-negative integers for the unsigned fields, arrays of the same length. A reference array
/// of one element stands for a list of any length (the schema has no fixed-size array of one).
fn compatible(value: &Value, reference: &Value) -> bool {
    match (reference, value) {
        (Value::Array(r), Value::Array(u)) if r.len() == 1 => {
            u.iter().all(|u| compatible(u, &r[0]))
        }
        (Value::Float(_), Value::Float(_) | Value::Integer(_)) => true,
        (Value::Integer(_), Value::Integer(i)) => *i >= 0,
        (Value::String(_), Value::String(_))
        | (Value::Boolean(_), Value::Boolean(_))
        | (Value::Datetime(_), Value::Datetime(_)) => true,
        (Value::Array(r), Value::Array(u)) => {
            r.len() == u.len() && r.iter().zip(u).all(|(r, u)| compatible(u, r))
        }
        _ => false,
    }
}

fn expected(reference: &Value) -> String {
    match reference {
        Value::Float(_) => "a number".to_owned(),
        Value::Integer(_) => "an integer".to_owned(),
        Value::String(_) => "a string".to_owned(),
        Value::Boolean(_) => "a boolean".to_owned(),
        Value::Datetime(_) => "a datetime".to_owned(),
        Value::Table(_) => "a table".to_owned(),
        Value::Array(a) => {
            let what = match a.first() {
                Some(Value::Float(_)) => "numbers",
                Some(Value::Integer(_)) => "integers",
                Some(Value::String(_)) => "strings",
                _ => "values",
            };
            if a.len() == 1 {
                format!("a list of {what}")
            } else {
                format!("an array of {} {what}", a.len())
            }
        }
    }
}

fn describe(value: &Value) -> String {
    match value {
        Value::String(s) => format!("a string ({s:?})"),
        Value::Integer(i) => format!("an integer ({i})"),
        Value::Float(f) => format!("a float ({f})"),
        Value::Boolean(b) => format!("a boolean ({b})"),
        Value::Datetime(d) => format!("a datetime ({d})"),
        Value::Array(a) => {
            let n = a.len();
            let s = if n == 1 { "" } else { "s" };
            format!("an array of {n} value{s} ({value})")
        }
        Value::Table(_) => "a table".to_owned(),
    }
}

/// `; did you mean "..."?` (a close name in the same table, or the same name in another table),
/// else the list of valid keys of the table.
fn unknown_key_hint(key: &str, schema: &Table) -> String {
    let (parent, leaf) = key.rsplit_once('.').unwrap_or(("", key));
    let siblings = if parent.is_empty() {
        Some(schema)
    } else {
        parent
            .split('.')
            .try_fold(schema, |t, seg| t.get(seg).and_then(Value::as_table))
    };
    if let Some(siblings) = siblings {
        let close = siblings
            .keys()
            .map(|k| (edit_distance(k, leaf), k))
            .filter(|(d, _)| *d <= 2.max(leaf.chars().count() / 4))
            .min();
        if let Some((_, k)) = close {
            return format!("; did you mean \"{}\"?", join_key(parent, k));
        }
    }
    let mut elsewhere = Vec::new();
    collect_paths(schema, "", &mut |path| {
        if path.rsplit('.').next() == Some(leaf) && path != key {
            elsewhere.push(path.to_owned());
        }
    });
    if let Some(path) = elsewhere.first() {
        return format!("; did you mean \"{path}\"?");
    }
    match siblings {
        Some(t) => {
            let names: Vec<&str> = t.keys().map(String::as_str).collect();
            let table = if parent.is_empty() {
                "top-level keys".to_owned()
            } else {
                format!("keys in [{parent}]")
            };
            format!("; valid {table}: {}", names.join(", "))
        }
        None => String::new(),
    }
}

fn collect_paths(table: &Table, prefix: &str, f: &mut impl FnMut(&str)) {
    for (name, value) in table {
        let path = join_key(prefix, name);
        f(&path);
        if let Value::Table(t) = value {
            collect_paths(t, &path, f);
        }
    }
}

fn missing_key_hint(key: &str) -> String {
    match key {
        "start" => "; add start = [x_m, y_m, phi_deg], the robot's start pose".to_owned(),
        "camera" => "; add a [camera] table (model, f_px, cx, cy, width, height; zeta for \
                     model = \"unified\")"
            .to_owned(),
        k if k.starts_with("camera.") => "; [camera] needs model, f_px, cx, cy, width and \
                                          height (and zeta for model = \"unified\")"
            .to_owned(),
        _ => String::new(),
    }
}

/// Levenshtein distance, for "did you mean".
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let next = (diag + usize::from(ca != cb))
                .min(row[j] + 1)
                .min(row[j + 1] + 1);
            diag = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

/// The dotted path toml attached to a deserialisation error (printed as "in `a.b`" when the
/// error carries no input text), and its message.
fn error_path(e: &toml::de::Error) -> (String, String) {
    let mut bare = e.clone();
    bare.set_input(None);
    let shown = bare.to_string();
    let path = shown
        .lines()
        .filter_map(|l| l.strip_prefix("in `").and_then(|r| r.strip_suffix('`')))
        .next_back()
        .unwrap_or_default()
        .to_owned();
    (path, e.message().trim_end().to_owned())
}

/// 1-based line of a dotted key in the TOML text, if the text has it.
fn key_line(text: &str, key: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let segments: Vec<&str> = key.split('.').collect();
    for (i, seg) in segments.iter().enumerate() {
        let (k, v) = table.get_key_value(*seg)?;
        if i + 1 == segments.len() {
            let offset = k.span().start.min(text.len());
            return Some(text[..offset].matches('\n').count() + 1);
        }
        table = v.get_ref().as_table()?;
    }
    None
}

// ---------------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------------

fn fmt_list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(f64::to_string).collect();
    format!("[{}]", items.join(", "))
}

fn finite(key: &str, v: f64) -> Result<(), InvalidValue> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(InvalidValue::new(
            key,
            format!("{key} = {v} must be a finite number"),
        ))
    }
}

/// `lo <= v <= hi`.
fn closed(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), InvalidValue> {
    finite(key, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(InvalidValue::new(
            key,
            format!("{key} = {v} is outside [{lo}, {hi}]"),
        ))
    }
}

/// `lo < v <= hi`.
fn left_open(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), InvalidValue> {
    finite(key, v)?;
    if v > lo && v <= hi {
        Ok(())
    } else {
        Err(InvalidValue::new(
            key,
            format!("{key} = {v} is outside ({lo}, {hi}]"),
        ))
    }
}

fn positive(key: &str, v: f64) -> Result<(), InvalidValue> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(InvalidValue::new(key, format!("{key} = {v} must be > 0")))
    }
}

fn non_negative(key: &str, v: f64) -> Result<(), InvalidValue> {
    finite(key, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(InvalidValue::new(key, format!("{key} = {v} must be >= 0")))
    }
}

/// `a < b` (or `a <= b` when `or_equal`); both finite. The error names `a`, with `b` related.
fn ordered((ka, a): (&str, f64), (kb, b): (&str, f64), or_equal: bool) -> Result<(), InvalidValue> {
    finite(ka, a)?;
    finite(kb, b)?;
    let ok = if or_equal { a <= b } else { a < b };
    if ok {
        Ok(())
    } else {
        let op = if or_equal { "<=" } else { "<" };
        Err(InvalidValue::new(ka, format!("{ka} = {a} must be {op} {kb} = {b}")).with_related(kb))
    }
}

impl Scenario {
    /// Checks every range; the first problem found is returned, its message naming the dotted
    /// key (`camera.zeta = 1.5 is outside [0, 1]`). See `docs/SCENARIOS.md` for the ranges.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        // Top level.
        let [x, y, phi] = self.start;
        let start = fmt_list(&self.start);
        if !self.start.iter().all(|v| v.is_finite()) {
            return Err(InvalidValue::new(
                "start",
                format!("start = {start} must be finite"),
            ));
        }
        if x.abs() < 1e-6 && y.abs() < 1e-6 {
            return Err(InvalidValue::new(
                "start",
                format!("start = {start} is at the target: nothing to do"),
            ));
        }
        if phi.abs() >= 90.0 {
            return Err(InvalidValue::new(
                "start",
                format!(
                    "start = {start}: the heading phi = {phi} deg must be within (-90, 90) deg \
                     (the control law is singular at |phi| = 90 deg)"
                ),
            ));
        }
        closed("noise_px", self.noise_px, 0.0, 10.0)?;
        left_open("t_end_s", self.t_end_s, 0.0, 3600.0)?;

        // Camera: the calibration's own checks, keyed `camera.<field>`.
        self.camera.validate().map_err(|e| {
            let key = match e.field() {
                Some(field) => format!("camera.{field}"),
                None => "camera".to_owned(),
            };
            InvalidValue::new(&key, format!("camera.{e}"))
        })?;

        // Scene.
        let p = &self.points;
        if !(MIN_POINTS..=MAX_POINTS).contains(&p.count) {
            return Err(InvalidValue::new(
                "points.count",
                format!(
                    "points.count = {} is outside [{MIN_POINTS}, {MAX_POINTS}] (the run needs \
                     at least {MIN_POINTS} visible points)",
                    p.count
                ),
            ));
        }
        positive("points.r_min_m", p.r_min_m)?;
        ordered(
            ("points.r_min_m", p.r_min_m),
            ("points.r_max_m", p.r_max_m),
            false,
        )?;
        ordered(
            ("points.y_min_m", p.y_min_m),
            ("points.y_max_m", p.y_max_m),
            false,
        )?;
        positive("points.half_width_m", p.half_width_m)?;
        ordered(
            ("points.z_min_m", p.z_min_m),
            ("points.z_max_m", p.z_max_m),
            false,
        )?;

        // Tracking.
        let t = &self.tracking;
        closed("tracking.dropout", t.dropout, 0.0, 0.5)?;
        closed("tracking.wrong_match_rate", t.wrong_match_rate, 0.0, 0.5)?;
        positive("tracking.robust_threshold_sigma", t.robust_threshold_sigma)?;

        // Initial move.
        left_open("initial_move.d0_m", self.initial_move.d0_m, 0.0, 10.0)?;
        left_open(
            "initial_move.speed_mps",
            self.initial_move.speed_mps,
            0.0,
            2.0,
        )?;

        // Virtual target.
        let tz = self.virtual_target.tz_norm;
        finite("virtual_target.tz_norm", tz)?;
        if tz == 0.0 {
            return Err(InvalidValue::new(
                "virtual_target.tz_norm",
                "virtual_target.tz_norm = 0 must be non-zero (the virtual camera would be the \
                 real target)"
                    .to_owned(),
            ));
        }

        // Control.
        let c = &self.control;
        non_negative("control.tau1_s", c.tau1_s)?;
        ordered(
            ("control.tau1_s", c.tau1_s),
            ("control.tau_s", c.tau_s),
            false,
        )?;
        positive("control.k_star", c.k_star)?;
        positive("control.k0_min", c.k0_min)?;
        ordered(
            ("control.k0_min", c.k0_min),
            ("control.k0_max", c.k0_max),
            true,
        )?;
        closed("control.psi0_min_deg", c.psi0_min_deg, 0.0, 45.0)?;
        closed("control.min_rotation_deg", c.min_rotation_deg, 0.0, 45.0)?;
        for (key, gains) in [("control.k1", c.k1), ("control.k2", c.k2)] {
            if !gains.iter().all(|g| g.is_finite() && *g >= 0.0) {
                return Err(InvalidValue::new(
                    key,
                    format!("{key} = {} must be finite and >= 0", fmt_list(&gains)),
                ));
            }
        }
        positive("control.psi_filter_s", c.psi_filter_s)?;
        non_negative("control.fade_lo", c.fade_lo)?;
        ordered(
            ("control.fade_lo", c.fade_lo),
            ("control.fade_hi", c.fade_hi),
            false,
        )?;
        closed("control.fade_hi", c.fade_hi, 0.0, 1.0)?;

        // Approach.
        let a = &self.approach;
        closed("approach.trigger_psi_deg", a.trigger_psi_deg, 0.0, 90.0)?;
        left_open("approach.waypoint_psi_deg", a.waypoint_psi_deg, 0.0, 45.0)?;
        positive("approach.waypoint_distance_m", a.waypoint_distance_m)?;
        positive("approach.v_max_mps", a.v_max_mps)?;
        positive("approach.w_max_dps", a.w_max_dps)?;
        positive("approach.kv", a.kv)?;
        positive("approach.kw", a.kw)?;
        positive("approach.waypoint_tolerance_m", a.waypoint_tolerance_m)?;
        left_open("approach.enter_psi_deg", a.enter_psi_deg, 0.0, 45.0)?;
        positive("approach.stall_s", a.stall_s)?;
        positive("approach.a_max_mps2", a.a_max_mps2)?;
        positive("approach.alpha_max_dps2", a.alpha_max_dps2)?;
        left_open(
            "approach.turn_tolerance_deg",
            a.turn_tolerance_deg,
            0.0,
            10.0,
        )?;
        ordered(
            ("control.tau1_s", c.tau1_s),
            ("approach.min_law_s", a.min_law_s),
            false,
        )?;
        left_open(
            "approach.heading_limit_deg",
            a.heading_limit_deg,
            0.0,
            180.0,
        )?;

        // Limits.
        let l = &self.limits;
        positive("limits.v_max_mps", l.v_max_mps)?;
        positive("limits.w_max_dps", l.w_max_dps)?;
        positive("limits.a_max_mps2", l.a_max_mps2)?;
        positive("limits.alpha_max_dps2", l.alpha_max_dps2)?;

        // Timing and tolerance.
        left_open("timing.period_s", self.timing.period_s, 0.0, 10.0)?;
        left_open(
            "timing.command_timeout_s",
            self.timing.command_timeout_s,
            0.0,
            3600.0,
        )?;
        if self.services.camera.trim().is_empty() {
            return Err(InvalidValue::new(
                "services.camera",
                "services.camera must name the camera binary".to_string(),
            ));
        }
        if let Some((name, cpu)) = self.services.affinity.pinned().find(|&(_, c)| c >= 1024) {
            return Err(InvalidValue::new(
                &format!("services.affinity.{name}"),
                format!("services.affinity.{name} = {cpu} is not a CPU number"),
            ));
        }
        positive("tolerance.position_m", self.tolerance.position_m)?;
        positive("tolerance.orientation_deg", self.tolerance.orientation_deg)?;
        Ok(())
    }

    /// The angle of the start around the target, seen along the target's forward axis:
    /// `psi0 = atan(x / y)`, deg. 0 straight behind (or in front of) the target, ±90 beside it.
    pub fn psi0_deg(&self) -> f64 {
        let [x, y, _] = self.start;
        (x / y).atan().to_degrees()
    }

    /// A warning when the run is outside the verified domain (docs/METHOD.md 3.11): a start
    /// beside the target (|psi| > [`DOMAIN_PSI0_DEG`] at C2(0), after the initial move) that
    /// the approach does not take (`approach.mode = "off"`, or a trigger above that |psi|), or
    /// a perspective camera that starts facing away from its scene. `None` for the paper's
    /// starts L1-L3.
    pub fn domain_warning(&self) -> Option<String> {
        let [x, y, phi] = self.start;
        let mut warnings = Vec::new();
        // The law starts, and the approach decides, at C2(0), after the initial move.
        let c2 = self.start_pose().ahead(self.initial_move.d0_m);
        let psi_t0 = (c2.x / c2.y).atan();
        let approach = self.approach.params();
        if psi_t0.to_degrees().abs() > DOMAIN_PSI0_DEG && !approach.triggers(psi_t0) {
            warnings.push(format!(
                "the start (x = {x} m, y = {y} m) lies beside the target: after the initial \
                 move psi = atan(x/y) = {:.1} deg is outside the verified domain |psi| < \
                 {DOMAIN_PSI0_DEG} deg (starts roughly behind or in front of the target) and \
                 the approach does not take it (approach.mode = \"{}\", trigger_psi_deg = {}); \
                 psi wraps at y = 0 and the run may fail",
                psi_t0.to_degrees(),
                approach.mode.label(),
                self.approach.trigger_psi_deg,
            ));
        }
        if self.camera.model == ModelKind::Perspective {
            match self.points.layout {
                LayoutKind::Band if phi.abs() > PERSPECTIVE_PHI_WARN_DEG => {
                    warnings.push(format!(
                        "the perspective camera starts facing away from the scene (phi = {phi} \
                         deg, |phi| > {PERSPECTIVE_PHI_WARN_DEG} deg; the band lies ahead of \
                         the target, along +y): features will be lost and the run may fail"
                    ));
                }
                LayoutKind::Ring => warnings.push(
                    "the perspective camera sees only the part of the ring scene ahead of it; \
                     points.layout = \"band\" is the scene meant for it"
                        .to_owned(),
                ),
                LayoutKind::Band => {}
            }
        }
        (!warnings.is_empty()).then(|| warnings.join("; "))
    }

    // -----------------------------------------------------------------------------------------
    // Conversions for the stages (degrees here, radians there)
    // -----------------------------------------------------------------------------------------

    /// The control law's configuration: Ts, tau, the plan parameters, the super-twisting gains,
    /// the psi filter, the end fade and the limits, degrees converted to radians;
    /// `min_cos2_phi` keeps its default.
    pub fn controller_config(&self) -> ControllerConfig {
        let c = &self.control;
        let l = &self.limits;
        ControllerConfig {
            ts: self.timing.period_s,
            tau: c.tau_s,
            plan: PlanParams {
                k0_min: c.k0_min,
                k0_max: c.k0_max,
                psi0_min: c.psi0_min_deg.to_radians(),
                k_star: c.k_star,
                tau1: c.tau1_s,
                min_rotation: c.min_rotation_deg.to_radians(),
            },
            gains: SuperTwistingGains { k1: c.k1, k2: c.k2 },
            psi_tc: c.psi_filter_s,
            fade_lo: c.fade_lo,
            fade_hi: c.fade_hi,
            limits: Limits {
                v_max: l.v_max_mps,
                w_max: l.w_max_dps.to_radians(),
                a_max: l.a_max_mps2,
                alpha_max: l.alpha_max_dps2.to_radians(),
            },
            min_cos2_phi: ControllerConfig::default().min_cos2_phi,
            approach: self.approach.params(),
        }
    }

    /// The scene layout for `synthetic::random_points`.
    pub fn layout(&self) -> Layout {
        let p = &self.points;
        match p.layout {
            LayoutKind::Ring => Layout::Ring {
                r_min: p.r_min_m,
                r_max: p.r_max_m,
            },
            LayoutKind::Band => Layout::Band {
                y_min: p.y_min_m,
                y_max: p.y_max_m,
                half_width: p.half_width_m,
            },
        }
    }

    /// The points' height range `(z_min_m, z_max_m)` for `synthetic::random_points`.
    pub fn heights(&self) -> (f64, f64) {
        (self.points.z_min_m, self.points.z_max_m)
    }

    /// The start pose C1, phi in radians.
    pub fn start_pose(&self) -> PlanarPose {
        let [x, y, phi_deg] = self.start;
        PlanarPose::new(x, y, phi_deg.to_radians())
    }

    /// The transfer source of the virtual target.
    pub fn transfer_source(&self) -> TransferSource {
        match self.virtual_target.source {
            SourceKind::InitialTarget => TransferSource::InitialTarget,
            SourceKind::InitialCurrent => TransferSource::InitialCurrent,
        }
    }

    /// The virtual target's configuration (tz_norm and transfer source).
    pub fn virtual_target_config(&self) -> VirtualTargetConfig {
        VirtualTargetConfig {
            tz_norm: self.virtual_target.tz_norm,
            source: self.transfer_source(),
        }
    }

    /// The camera model of the `camera` table (validated again, so this is safe on a scenario
    /// built in code).
    pub fn camera_model(&self) -> Result<Camera, CalibrationError> {
        Camera::new(&self.camera)
    }
}
