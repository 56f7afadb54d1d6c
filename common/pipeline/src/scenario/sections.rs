//! The sections of a scenario (its TOML tables) and their defaults.

use serde::{Deserialize, Serialize};
use trifocal_control::{ApproachMode, ApproachParams, ControllerConfig, PlanParams};
use trifocal_geometry::camera::Calibration;
use trifocal_vision::render::{Block, Room, SensorSettings, TextureKind, WorldSettings};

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

/// How the three reference views (the target view, the view at C1, T(0) at C2(0)) are
/// measured: each fixes the virtual target for the whole run, so its noise is a bias no loop
/// filter removes. Each is averaged over frames taken while the robot stands still.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct References {
    /// Frames each reference view is averaged over, in [1, `MAX_STILL_FRAMES`].
    pub still_frames: usize,
}

/// The error model of the simulated wheel odometry, as a differential drive's (Borenstein and
/// Feng's systematic errors: wheel diameter and wheelbase; plus noise growing with the path):
/// fusion must never be tested against the truth. Seeded by the scenario's seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometryErrors {
    /// Relative error of the distance (mean wheel diameter), e.g. 0.01: 1 m reads 1.01 m.
    pub scale_error: f64,
    /// Relative error of the turn angle (wheelbase), e.g. 0.02.
    pub turn_scale_error: f64,
    /// Heading drift per metre driven (unequal wheel diameters), deg/m.
    pub drift_deg_per_m: f64,
    /// Standard deviation of the distance noise, m per sqrt(m) driven.
    pub distance_noise_m: f64,
    /// Standard deviation of the heading noise, deg per sqrt(m) driven.
    pub heading_noise_deg: f64,
}

impl OdometryErrors {
    /// Every term zero: odometry reads the true motion.
    pub const NONE: OdometryErrors = OdometryErrors {
        scale_error: 0.0,
        turn_scale_error: 0.0,
        drift_deg_per_m: 0.0,
        distance_noise_m: 0.0,
        heading_noise_deg: 0.0,
    };

    pub fn is_exact(&self) -> bool {
        *self == Self::NONE
    }
}

/// The pose filter between the tensor stage and the law (`trifocal_control::estimator`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorSettings {
    /// `"ekf"` (the default) or `"none"` (every frame used raw, as before the filter).
    /// Measured in the README: with the filter the omnidirectional worst case at 0.5 px is
    /// 0.6-0.7 cm over seeds 1-10 and over 40 (raw frames, same defaults otherwise: 1.4-1.6 cm
    /// over seeds 1-10).
    pub kind: EstimatorKind,
    /// Squared Mahalanobis distance beyond which a frame is an outlier (default 40; see
    /// `trifocal_control::FilterParams::gate` for why not chi-square's 16.27).
    pub gate: f64,
}

/// Which estimator (TOML: `"ekf"`, `"none"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorKind {
    Ekf,
    None,
}

impl Default for EstimatorSettings {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::Ekf,
            gate: trifocal_control::FilterParams::default().gate,
        }
    }
}

/// Most frames a reference view may be averaged over (`references.still_frames`).
pub const MAX_STILL_FRAMES: usize = 100;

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

/// Saturation of the commands (degrees here, radians in [`Limits`](trifocal_control::Limits)).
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
    /// Realtime: the launcher ends the run as stalled, naming the first stage whose output
    /// stopped, when no step is recorded for this long, s.
    pub stall_timeout_s: f64,
}

/// See [`Timing::mode`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimingMode {
    Lockstep,
    Realtime,
}

/// The processes of a multi-process run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Faults {
    /// Frames (by seq) sent with every bearing set to NaN.
    pub nan_frames: Vec<u64>,
    /// Frames (by seq) sent with no features.
    pub empty_frames: Vec<u64>,
    /// Frames (by seq) whose command control computes as NaN, before its last check (a test
    /// that no NaN reaches the robot: the run ends there with a `non-finite command` failure).
    pub nan_commands: Vec<u64>,
}

impl Faults {
    /// Injects the faults of frame `seq` into it (after any camera rendered it): no features,
    /// or every bearing NaN.
    pub fn apply(&self, seq: u64, time_s: f64, frame: &mut crate::frame::FeatureFrame) {
        if self.empty_frames.contains(&seq) {
            frame.reset(seq, time_s);
        } else if self.nan_frames.contains(&seq) {
            frame.corrupt_bearings();
        }
    }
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

impl Default for OdometryErrors {
    /// A small indoor differential drive after a coarse calibration: wheel diameter 0.5% and
    /// wheelbase 1% off, 0.2 deg/m of drift, 2 mm and 0.1 deg of noise per sqrt(m) (the
    /// magnitudes UMBmark measures before correction are a few times these).
    fn default() -> Self {
        Self {
            scale_error: 0.005,
            turn_scale_error: 0.01,
            drift_deg_per_m: 0.2,
            distance_noise_m: 0.002,
            heading_noise_deg: 0.1,
        }
    }
}

impl Default for References {
    fn default() -> Self {
        // 30 (9 s still at Ts = 0.3 s): over 40 seeds at 0.5 px the omnidirectional cases end
        // at most 1.0-1.3 cm off with 10, 0.7-0.8 cm with 20 and 0.6-0.7 cm with 30 (README).
        Self { still_frames: 30 }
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
            fade_lo: ControllerConfig::default().fade_lo,
            fade_hi: ControllerConfig::default().fade_hi,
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
            stall_timeout_s: 15.0,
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

/// The rendered world (`trifocal-servo render`; image runs): a rectangular room around the
/// target, its surfaces textured. Coordinates in the target frame, heights relative to the
/// cameras.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct World {
    /// The room's walls: x from `x_min_m` to `x_max_m`, y from `y_min_m` to `y_max_m`, m.
    pub x_min_m: f64,
    pub x_max_m: f64,
    pub y_min_m: f64,
    pub y_max_m: f64,
    /// The floor's height below the cameras (negative), m.
    pub floor_z_m: f64,
    /// The walls' top above the cameras, m; the sky is above.
    pub top_z_m: f64,
    /// Blocks standing on the floor (`[[world.blocks]]`: `x_m = [x0, x1]`, `y_m = [y0, y1]`,
    /// `top_z_m`): surfaces at other depths than the walls, for a camera that sees little
    /// else than one wall (the perspective scenarios).
    pub blocks: Vec<Block>,
    /// `dead-leaves` (shapes, noise and grain at every scale, like a natural scene) or
    /// `checker` (1 m squares, a test pattern).
    pub texture: TextureKind,
    /// Texel size, m.
    pub texel_m: f64,
}

impl Default for World {
    fn default() -> Self {
        let r = Room::DEFAULT;
        let w = WorldSettings::default();
        Self {
            x_min_m: r.x_min_m,
            x_max_m: r.x_max_m,
            y_min_m: r.y_min_m,
            y_max_m: r.y_max_m,
            floor_z_m: r.floor_z_m,
            top_z_m: r.top_z_m,
            blocks: w.blocks,
            texture: w.texture,
            texel_m: w.texel_m,
        }
    }
}

impl World {
    /// The renderer's settings.
    pub fn settings(&self) -> WorldSettings {
        WorldSettings {
            room: self.room(),
            blocks: self.blocks.clone(),
            texture: self.texture,
            texel_m: self.texel_m,
        }
    }

    pub fn room(&self) -> Room {
        Room {
            x_min_m: self.x_min_m,
            x_max_m: self.x_max_m,
            y_min_m: self.y_min_m,
            y_max_m: self.y_max_m,
            floor_z_m: self.floor_z_m,
            top_z_m: self.top_z_m,
        }
    }
}

/// Where an image run's images come from and go (`camera.output = "images"`): a teach
/// directory instead of rendering the target image, a recorded folder instead of rendering the
/// frames, and a folder to record them into. Paths are relative to the scenario file's folder.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Images {
    /// A teach directory (`trifocal-servo teach`): its image is the target image p''.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub teach: Option<std::path::PathBuf>,
    /// A recorded folder (`frames.csv` or `*.png`, docs/SCENARIOS.md) played as the frames; its
    /// ground-truth poses, when it has them, are the plant's (the run is open loop). Without
    /// `teach`, the folder's `teach/` is the teach directory.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<std::path::PathBuf>,
    /// Every frame, its capture time and ground-truth pose, the teach directory and the
    /// scenario are written into this folder as a recording (`replay` plays it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub record: Option<std::path::PathBuf>,
}

impl Images {
    /// The teach directory of the run, if it does not render its own: `teach`, or the
    /// replayed recording's.
    pub fn teach_dir(&self) -> Option<std::path::PathBuf> {
        self.teach.clone().or_else(|| {
            self.replay
                .as_ref()
                .map(|r| r.join(crate::recording::TEACH_DIR))
        })
    }
}

/// How the simulated camera forms an image of the world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Render {
    /// Rays per pixel along each axis where an edge between surfaces crosses it (1-4).
    pub supersampling: u32,
    /// Sensor noise, standard deviation in grey levels.
    pub noise_grey: f64,
    /// Lighting gain on every grey level.
    pub gain: f64,
    /// Gaussian blur (defocus), standard deviation in pixels; 0 for none.
    pub blur_px: f64,
}

impl Default for Render {
    fn default() -> Self {
        let s = SensorSettings::default();
        Self {
            supersampling: s.supersampling,
            noise_grey: s.noise_grey,
            gain: s.gain,
            blur_px: s.blur_px,
        }
    }
}

impl Render {
    /// The renderer's settings.
    pub fn settings(&self) -> SensorSettings {
        SensorSettings {
            supersampling: self.supersampling,
            noise_grey: self.noise_grey,
            gain: self.gain,
            blur_px: self.blur_px,
        }
    }
}

/// The camera: its calibration (the geometry crate's schema, also a standalone calibration
/// file) and what the simulated camera hands the pipeline.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CameraSection {
    /// `features`: the ideal features of the point scene (`[points]`, `noise_px`, `[tracking]`
    /// faults); `images`: rendered images of the world (`[world]`, `[render]`), from which the
    /// tracker finds and follows the features.
    pub output: CameraOutput,
    #[serde(flatten)]
    pub calibration: Calibration,
}

/// By hand rather than `#[serde(flatten)]`, which buffers the table and so loses the key
/// paths of the calibration's errors (`camera.width`): `output` is taken out of the table as
/// it streams by, every other key goes to the calibration's own deserialiser through the same
/// map, so its errors keep their keys and lines.
impl<'de> Deserialize<'de> for CameraSection {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Section;
        impl<'de> serde::de::Visitor<'de> for Section {
            type Value = CameraSection;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a camera table")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> Result<CameraSection, A::Error> {
                let mut fields = WithoutOutput { map, output: None };
                let calibration = Calibration::deserialize(
                    serde::de::value::MapAccessDeserializer::new(&mut fields),
                )?;
                Ok(CameraSection {
                    output: fields.output.unwrap_or_default(),
                    calibration,
                })
            }
        }
        deserializer.deserialize_map(Section)
    }
}

/// A map without its `output` entry, which it keeps aside.
struct WithoutOutput<A> {
    map: A,
    output: Option<CameraOutput>,
}

impl<'de, A: serde::de::MapAccess<'de>> serde::de::MapAccess<'de> for &mut WithoutOutput<A> {
    type Error = A::Error;

    fn next_key_seed<K: serde::de::DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, A::Error> {
        use serde::de::IntoDeserializer;
        loop {
            let Some(key) = self.map.next_key::<String>()? else {
                return Ok(None);
            };
            if key == "output" {
                self.output = Some(self.map.next_value()?);
                continue;
            }
            return seed.deserialize(key.into_deserializer()).map(Some);
        }
    }

    fn next_value_seed<V: serde::de::DeserializeSeed<'de>>(
        &mut self,
        seed: V,
    ) -> Result<V::Value, A::Error> {
        self.map.next_value_seed(seed)
    }
}

impl std::ops::Deref for CameraSection {
    type Target = Calibration;
    fn deref(&self) -> &Calibration {
        &self.calibration
    }
}

impl From<Calibration> for CameraSection {
    fn from(calibration: Calibration) -> Self {
        Self {
            output: CameraOutput::default(),
            calibration,
        }
    }
}

/// What the simulated camera publishes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CameraOutput {
    #[default]
    Features,
    Images,
}
