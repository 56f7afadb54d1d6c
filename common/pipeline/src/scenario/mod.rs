//! The scenario: every parameter of a run, read from one TOML file (`launch/scenarios/*.toml`).
//!
//! Keys, units, defaults and ranges are documented in `docs/SCENARIOS.md`; the field docs below
//! are the same text. Loading ([`load`](Scenario::load_with_overrides)) goes through four steps,
//! each with its own class of error (a [`ScenarioError`], whose [`ScenarioError::kind`] tells
//! which), and every error message names the file (or the caller's `origin`) and the dotted key:
//!
//! 1. the text is parsed as TOML ([`ScenarioErrorKind::Syntax`], with toml's line/column
//!    snippet);
//! 2. each `--set KEY=VALUE` override is applied to the parsed table (`overrides`,
//!    [`ScenarioErrorKind::BadOverride`] for a malformed one);
//! 3. the table is deserialised by serde through a TOML-value deserializer whose errors keep
//!    serde's structure (`de`; `serde_path_to_error` gives the dotted key):
//!    [`ScenarioErrorKind::UnknownKey`] (with a "did you mean" hint),
//!    [`ScenarioErrorKind::MissingKey`], [`ScenarioErrorKind::WrongType`] (described from the
//!    `schema`, the table every valid scenario serialises to) and
//!    [`ScenarioErrorKind::BadValue`] (e.g. an unknown enum variant);
//! 4. [`Scenario::validate`] checks every range, and the caller's own check (the launcher's
//!    process graph) runs last ([`ScenarioErrorKind::Invalid`], `validate`).
//!
//! An error caused by an override says so (`--set KEY=VALUE: ...`); one caused by the file gives
//! the line of the key when it is known (toml's spans).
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

use serde::{Deserialize, Serialize};
use trifocal_control::{ControllerConfig, Limits, PlanParams, SuperTwistingGains};
use trifocal_geometry::camera::{CalibrationError, Camera, ModelKind};
use trifocal_geometry::synthetic::Layout;
use trifocal_geometry::tensor::PlanarPose;
use trifocal_geometry::virtual_target::{TransferSource, VirtualTargetConfig};

mod bounds;
mod de;
mod error;
mod load;
mod overrides;
mod schema;
mod sections;
mod services;
mod validate;

pub use bounds::{MAX_MOVE_S, MAX_RECORDED_IMAGE_BYTES, MAX_STEPS};
pub use error::{InvalidValue, ScenarioError, ScenarioErrorKind};
pub use load::ExtraCheck;
pub use schema::closest;
pub use sections::*;
pub use services::{
    DEFAULT_MAX_RESTARTS, DEFAULT_RESTART_BACKOFF_S, MAX_RESTART_BACKOFF_S, MAX_RESTARTS,
    RESTARTABLE, Restart, RestartPolicy, ServiceSpec, Services,
};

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

/// Smallest |virtual_target.tz_norm|. The heading is read from the tz-elements,
/// `T131, T132 = tz_norm (-cos phi, sin phi)` of the normalised Tbar(t), whose estimation noise
/// does not shrink with tz_norm: the heading's noise grows as 1 / |tz_norm|. Runs fail from
/// |tz_norm| = 1e-3 with every camera (L1-L3, |phi| reaches 90 deg); 0.1 is 100 times above
/// that, and the smallest value evaluated over a whole sweep (docs/METHOD.md: it works, a little
/// worse than 1).
pub const MIN_TZ_NORM: f64 = 0.1;

/// Largest |virtual_target.tz_norm|. The virtual camera is `|tz_norm| |T_N|` (~10 m times
/// tz_norm) away from the real ones, and the scene (4-30 m across) shrinks in its view as
/// 1 / tz_norm: the bearings' horizontal components, and with them the part of the normal
/// matrix of the 20-unknown estimate they carry, vanish until the estimator finds its null
/// space no longer one-dimensional (`DEGENERATE_EIGEN_RATIO`). Measured: degenerate from 1e5
/// (the band scene of the perspective camera) and 1e6 (the ring); at 1e300 the law overflows to
/// NaN. 1000 is 100 times below the first failure.
pub const MAX_TZ_NORM: f64 = 1000.0;

/// Largest |psi0| (deg) of the verified domain (docs/METHOD.md 3.11); beyond it
/// [`Scenario::domain_warning`] warns.
pub const DOMAIN_PSI0_DEG: f64 = 50.0;

/// With the perspective camera and the band scene, a start heading beyond this (deg) faces away
/// from the scene and [`Scenario::domain_warning`] warns.
pub const PERSPECTIVE_PHI_WARN_DEG: f64 = 60.0;

/// Every parameter of a run. Field names are the TOML keys.
///
/// Build one with [`Scenario::load`], [`Scenario::load_with_overrides`],
/// [`Scenario::load_checked`] or [`Scenario::from_toml_str`], which validate; a value built or
/// changed in code should be checked with [`Scenario::validate`].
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
    pub camera: CameraSection,
    /// The synthetic scene.
    #[serde(default)]
    pub points: Points,
    /// Imperfect tracking injected by the synthetic camera, and the robust estimator.
    #[serde(default)]
    pub tracking: Tracking,
    /// The open-loop initial move C1 -> C2(0).
    #[serde(default)]
    pub initial_move: InitialMove,
    /// How the reference views are measured.
    #[serde(default)]
    pub references: References,
    /// The error model of the simulated wheel odometry.
    #[serde(default)]
    pub odometry: OdometryErrors,
    /// The pose filter between the tensor stage and the law.
    #[serde(default)]
    pub estimator: EstimatorSettings,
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
    /// The processes of a multi-process run (`[services.<name>]`): changes to the built-in
    /// ones, and processes of the user's own.
    #[serde(default, skip_serializing_if = "Services::is_empty")]
    pub services: Services,
    /// Injected bad frames (tests of fault handling).
    #[serde(default)]
    pub faults: Faults,
    /// The rendered world (images).
    #[serde(default)]
    pub world: World,
    /// How the simulated camera forms its images.
    #[serde(default)]
    pub render: Render,
    /// Teach, replayed and recorded images.
    #[serde(default)]
    pub images: Images,
}

/// The synthetic scene.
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

impl Scenario {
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

    /// The pose filter's parameters, `None` for `estimator.kind = "none"`.
    pub fn estimator_params(&self) -> Option<trifocal_control::FilterParams> {
        match self.estimator.kind {
            EstimatorKind::None => None,
            EstimatorKind::Ekf => Some(trifocal_control::FilterParams {
                gate: self.estimator.gate,
                ..Default::default()
            }),
        }
    }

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
