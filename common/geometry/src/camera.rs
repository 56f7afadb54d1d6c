//! Camera models: the only place where pixels exist.
//!
//! Everything downstream works on unit bearing vectors in the robot frame (x lateral, y forward,
//! z up), so the estimators never see which sensor produced a measurement. This module converts
//! between the two at the camera edge, for two central models:
//!
//! * **perspective**: a pinhole whose optical axis is robot +y, image u along robot +x and image
//!   v (downwards) along robot −z: `u = f·bx/by + cx`, `v = −f·bz/by + cy`.
//! * **unified** (Geyer–Daniilidis / Barreto / Mei sphere model of central catadioptric cameras),
//!   mirror axis = robot +z, with mirror parameter ζ ∈ [0, 1] (1 = parabolic, (0, 1) hyperbolic,
//!   0 = a pinhole looking along +z): for a unit bearing `b`,
//!   `u = f·bx/(bz+ζ) + cx`, `v = f·by/(bz+ζ) + cy`. This is exactly OpenCV contrib's `omnidir`
//!   (Mei) model with `xi = ζ`, `K = [f 0 cx; 0 f cy; 0 0 1]`, no distortion and identity pose.
//!
//! Real calibrations add what OpenCV's and Kalibr's do: a focal length along v of its own
//! (`fy_px`), skew (`skew_px`), and lens distortion on the normalised plane between the model
//! and `K` ([`Distortion`], module `distortion`): `u = f_px·d.x + skew_px·d.y + cx`,
//! `v = fy_px·d.y + cy` with `d = D(m)` and `m` the model's normalised point above. Without
//! them the formulas above are computed exactly as written (the same floating-point
//! operations), so the ideal cameras' results do not change.
//!
//! # Visibility
//!
//! [`Camera::project`] returns `None` unless the bearing is really seen by the sensor:
//!
//! * perspective: the point must be in front of the image plane, `by > MIN_DEPTH`;
//! * unified: the point must be in front of the *second* projection centre `(0, 0, −ζ)`,
//!   `bz + ζ > MIN_DEPTH`. The line from that centre through a pixel's normalised point meets the
//!   unit sphere twice, once with `bz + ζ > 0` and once with `bz + ζ ≤ 0`; the lifting (the
//!   paper's eq. 2) returns the first, so only the open cap `bz > −ζ` is mapped one-to-one onto
//!   the image plane. Points below it (for ζ < 1; for ζ = 1 only the pole `(0, 0, −1)`) are
//!   imaged by no ray of the model: the same formula would put them on pixels that belong to
//!   other bearings, so they are rejected even when that pixel is inside the image. The cap
//!   boundary `bz = −ζ` maps to infinity, hence the small margin. No other condition is needed:
//!   on the cap the model is a bijection onto the plane, and the image rectangle does the rest.
//!
//!   This follows the model (as OpenCV and the reference data do), not a particular mirror. A
//!   physical hyperbolic mirror of parameter ζ reflects only the smaller cap inside its
//!   asymptotic cone, `bz > −ζ/(1 + √(1 − ζ²))`, whose boundary images at the finite radius
//!   `f·√(2(1+s)/s)/ζ`, `s = √(1 − ζ²)` (≈ 508 px for the paper's ζ = 0.9 camera, just outside
//!   its 800×600 image), and its rim limits the field further. Such limits belong to a
//!   per-sensor image mask; the same model also describes fisheye lenses, which have no
//!   asymptote;
//! * both: the pixel must be finite and inside the image, `0 ≤ u < width`, `0 ≤ v < height`
//!   (continuous pixel coordinates).
//!
//! [`Camera::lift`] does not require the pixel to be inside the image: sub-pixel trackers and
//! virtual points may legitimately sit just outside the frame, and every finite pixel has a ray
//! in both models.

use std::path::{Path, PathBuf};

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

pub use crate::distortion::Distortion;

/// Smallest accepted depth along the viewing axis (`by` for perspective, `bz + ζ` for unified) of
/// a unit bearing. It rejects points on or numerically at the horizon of the model, whose
/// projection is infinite or meaningless; a point that close projects at least ~1e9·f pixels away
/// from the principal point, so nothing observable is lost.
pub const MIN_DEPTH: f64 = 1e-9;

/// Which projection model a camera uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// Pinhole camera looking along robot +y.
    Perspective,
    /// Unified sphere model of central catadioptric cameras, mirror axis robot +z.
    Unified,
}

/// One calibration schema, used both as a standalone TOML file and as a scenario's `camera`
/// table, so that a calibrated sensor and a simulated one are described identically.
///
/// Deserialising does not validate (serde cannot express the cross-field rules); use
/// [`Calibration::from_toml_str`], [`Calibration::load`], [`Calibration::validate`] or
/// [`Camera::new`]. TOML integers are accepted for the `f64` fields (`cx = 400` works).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Projection model.
    pub model: ModelKind,
    /// Mirror parameter ζ ∈ [0, 1] of the unified model. Required for `unified` and rejected for
    /// `perspective`, so that a stray value is never silently ignored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zeta: Option<f64>,
    /// Focal length in pixels (along u; along v too unless `fy_px` is given).
    pub f_px: f64,
    /// Focal length along v, pixels, when the pixels are not square (OpenCV's `fy`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fy_px: Option<f64>,
    /// Skew, pixels: `u = f_px x + skew_px y + cx` (OpenCV omnidir's `s`, `K[0][1]`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub skew_px: f64,
    /// Principal point, pixels. May lie outside the image (off-centre mirrors, crops).
    pub cx: f64,
    /// Principal point, pixels.
    pub cy: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Lens distortion on the normalised plane ([`Distortion`]), e.g.
    /// `distortion = { kind = "radtan", k1 = -0.28, k2 = 0.07, p1 = 0.0012, p2 = -0.0008 }`.
    #[serde(default, skip_serializing_if = "Distortion::is_none")]
    pub distortion: Distortion,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// Why a calibration was rejected. Every message names the offending field (or the TOML key
/// and line, or the file), so a user can fix the input without reading code.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// A floating-point field is NaN or infinite.
    #[error("{field} must be finite (got {value})")]
    NonFinite {
        /// Field name.
        field: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// ζ is outside the physically meaningful range of the unified model.
    #[error("zeta = {0} is outside [0, 1]")]
    ZetaOutOfRange(f64),
    /// The focal length is zero or negative.
    #[error("f_px must be > 0 (got {0})")]
    NonPositiveFocal(f64),
    /// `width` or `height` is zero.
    #[error("{0} must be > 0")]
    EmptyImage(&'static str),
    /// The unified model needs ζ.
    #[error("zeta is required for the unified model")]
    MissingZeta,
    /// ζ was given for the perspective model, which has no such parameter.
    #[error("zeta is not a parameter of the perspective model (got {0}); remove it")]
    UnexpectedZeta(f64),
    /// The TOML text does not parse into a [`Calibration`] (toml's message names key and line).
    #[error("invalid calibration: {0}")]
    Toml(String),
    /// A calibration file could not be read.
    #[error("cannot read {}: {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's message.
        message: String,
    },
    /// `fy_px` is zero or negative.
    #[error("fy_px must be > 0 (got {0})")]
    NonPositiveFocalY(f64),
    /// A distortion that the model does not have, or one that cannot be undone over the image.
    #[error("distortion: {0}")]
    Distortion(String),
    /// Another tool's calibration file (OpenCV, Kalibr) does not hold a calibration this
    /// project can use.
    #[error("{0}")]
    Import(String),
    /// A calibration file was read but is invalid.
    #[error("{}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong with its content.
        source: Box<CalibrationError>,
    },
}

impl CalibrationError {
    /// The calibration field at fault, if the error is about one field. Lets a caller that
    /// embeds the calibration in a larger document (a scenario's `camera` table) report the
    /// full key path, e.g. `camera.zeta`.
    pub fn field(&self) -> Option<&'static str> {
        match self {
            Self::NonFinite { field, .. } | Self::EmptyImage(field) => Some(field),
            Self::ZetaOutOfRange(_) | Self::MissingZeta | Self::UnexpectedZeta(_) => Some("zeta"),
            Self::NonPositiveFocal(_) => Some("f_px"),
            Self::NonPositiveFocalY(_) => Some("fy_px"),
            Self::Distortion(_) => Some("distortion"),
            Self::File { source, .. } => source.field(),
            Self::Toml(_) | Self::Io { .. } | Self::Import(_) => None,
        }
    }
}

impl Calibration {
    /// Parses and validates a calibration from TOML text.
    pub fn from_toml_str(s: &str) -> Result<Calibration, CalibrationError> {
        let cal: Calibration = toml::from_str(s)
            .map_err(|e| CalibrationError::Toml(e.to_string().trim_end().to_owned()))?;
        cal.validate()?;
        Ok(cal)
    }

    /// Reads, parses and validates a calibration file; every error names the path.
    pub fn load(path: &Path) -> Result<Calibration, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|e| CalibrationError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text).map_err(|e| CalibrationError::File {
            path: path.to_path_buf(),
            source: Box::new(e),
        })
    }

    /// Checks every field; the first problem found is returned.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        let finite = |field: &'static str, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(CalibrationError::NonFinite { field, value })
            }
        };
        match (self.model, self.zeta) {
            (ModelKind::Unified, None) => return Err(CalibrationError::MissingZeta),
            (ModelKind::Unified, Some(z)) => {
                finite("zeta", z)?;
                if !(0.0..=1.0).contains(&z) {
                    return Err(CalibrationError::ZetaOutOfRange(z));
                }
            }
            (ModelKind::Perspective, Some(z)) => return Err(CalibrationError::UnexpectedZeta(z)),
            (ModelKind::Perspective, None) => {}
        }
        finite("f_px", self.f_px)?;
        if self.f_px <= 0.0 {
            return Err(CalibrationError::NonPositiveFocal(self.f_px));
        }
        if let Some(fy) = self.fy_px {
            finite("fy_px", fy)?;
            if fy <= 0.0 {
                return Err(CalibrationError::NonPositiveFocalY(fy));
            }
        }
        finite("skew_px", self.skew_px)?;
        finite("cx", self.cx)?;
        finite("cy", self.cy)?;
        if self.width == 0 {
            return Err(CalibrationError::EmptyImage("width"));
        }
        if self.height == 0 {
            return Err(CalibrationError::EmptyImage("height"));
        }
        for (name, value) in self.distortion.coefficients() {
            if !value.is_finite() {
                return Err(CalibrationError::Distortion(format!(
                    "{name} must be finite (got {value})"
                )));
            }
        }
        if matches!(self.distortion, Distortion::Equidistant { .. })
            && self.model == ModelKind::Unified
        {
            return Err(CalibrationError::Distortion(
                "equidistant is a perspective (fisheye) lens's; the unified model takes radtan \
                 (OpenCV omnidir's D)"
                    .into(),
            ));
        }
        if !self.distortion.is_none() {
            self.check_invertible()?;
        }
        Ok(())
    }

    /// Every pixel on the image's border (every 4 px) must lift, and project back to itself:
    /// a distortion that folds over inside the image (coefficients of another model, or a
    /// sign error) would give some pixels no ray, or the ray of another pixel.
    fn check_invertible(&self) -> Result<(), CalibrationError> {
        let camera = Camera::from_valid(self);
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let steps =
            |n: f64| (0..=(n / 4.0).ceil() as u32).map(move |k| (f64::from(k) * 4.0).min(n));
        let border = steps(w)
            .flat_map(|u| [DVec2::new(u, 0.0), DVec2::new(u, h)])
            .chain(steps(h).flat_map(|v| [DVec2::new(0.0, v), DVec2::new(w, v)]));
        for pixel in border {
            let back = camera.lift(pixel).and_then(|b| camera.project_unbounded(b));
            match back {
                Some(p) if (p - pixel).length() <= 1e-6 => {}
                _ => {
                    return Err(CalibrationError::Distortion(format!(
                        "it cannot be undone at pixel ({:.0}, {:.0}) of the {}x{} image: the \
                         coefficients fold the image over (another model's, or a sign error?)",
                        pixel.x, pixel.y, self.width, self.height
                    )));
                }
            }
        }
        Ok(())
    }

    /// The paper's simulated perspective camera: 800×600, f = 400 px, centred principal point.
    pub fn paper_perspective() -> Calibration {
        Self::paper(ModelKind::Perspective, None, 400.0)
    }

    /// The paper's simulated paracatadioptric camera (ζ = 1), 800×600, centred principal point.
    pub fn paper_paracatadioptric() -> Calibration {
        Self::paper(ModelKind::Unified, Some(1.0), 210.062_261_462_912_94)
    }

    /// The paper's simulated hypercatadioptric camera (ζ = 0.9), 800×600, centred principal
    /// point.
    pub fn paper_hypercatadioptric() -> Calibration {
        Self::paper(ModelKind::Unified, Some(0.9), 178.136_928_288_635_57)
    }

    fn paper(model: ModelKind, zeta: Option<f64>, f_px: f64) -> Calibration {
        Calibration {
            model,
            zeta,
            f_px,
            fy_px: None,
            skew_px: 0.0,
            cx: 400.0,
            cy: 300.0,
            width: 800,
            height: 600,
            distortion: Distortion::None,
        }
    }
}

/// A validated camera: converts between robot-frame bearings and pixels.
///
/// `project` and `lift` run per feature per frame: they allocate nothing and never panic, and
/// return `None` for any input without a meaningful answer (NaN, infinities, zero vectors,
/// points the sensor cannot see).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    model: ModelKind,
    /// ζ for the unified model; unused (0) for perspective.
    zeta: f64,
    f_px: f64,
    fy_px: f64,
    skew_px: f64,
    cx: f64,
    cy: f64,
    width: u32,
    height: u32,
    distortion: Distortion,
    /// The distortion's [`Distortion::valid_radius`]: rays beyond it are not imaged.
    valid_radius: f64,
}

impl Camera {
    /// Builds a camera from a calibration, validating it first.
    pub fn new(cal: &Calibration) -> Result<Camera, CalibrationError> {
        cal.validate()?;
        Ok(Self::from_valid(cal))
    }

    /// The camera of a calibration whose fields have been checked.
    fn from_valid(cal: &Calibration) -> Camera {
        Camera {
            model: cal.model,
            zeta: cal.zeta.unwrap_or(0.0),
            f_px: cal.f_px,
            fy_px: cal.fy_px.unwrap_or(cal.f_px),
            skew_px: cal.skew_px,
            cx: cal.cx,
            cy: cal.cy,
            width: cal.width,
            height: cal.height,
            distortion: cal.distortion,
            valid_radius: cal.distortion.valid_radius(),
        }
    }

    /// A validated perspective camera.
    pub fn perspective(
        f_px: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    ) -> Result<Camera, CalibrationError> {
        Self::new(&Calibration {
            model: ModelKind::Perspective,
            zeta: None,
            f_px,
            fy_px: None,
            skew_px: 0.0,
            cx,
            cy,
            width,
            height,
            distortion: Distortion::None,
        })
    }

    /// A validated unified (catadioptric) camera.
    pub fn unified(
        zeta: f64,
        f_px: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    ) -> Result<Camera, CalibrationError> {
        Self::new(&Calibration {
            model: ModelKind::Unified,
            zeta: Some(zeta),
            f_px,
            fy_px: None,
            skew_px: 0.0,
            cx,
            cy,
            width,
            height,
            distortion: Distortion::None,
        })
    }

    /// The calibration this camera was built from (for logs and scenario files).
    pub fn calibration(&self) -> Calibration {
        Calibration {
            model: self.model,
            zeta: self.zeta(),
            f_px: self.f_px,
            fy_px: (self.fy_px != self.f_px).then_some(self.fy_px),
            skew_px: self.skew_px,
            cx: self.cx,
            cy: self.cy,
            width: self.width,
            height: self.height,
            distortion: self.distortion,
        }
    }

    /// Pixel of a robot-frame bearing, or `None` if the sensor does not see it (see the module
    /// docs for the visibility rules). The bearing need not be unit.
    pub fn project(&self, bearing: DVec3) -> Option<DVec2> {
        self.project_unbounded(bearing)
            .filter(|&px| self.contains(px))
    }

    /// Like [`project`](Self::project) without the image-bounds test, for plotting virtual points
    /// that fall outside the frame. Still `None` for points behind the model's projection
    /// centre, whose formula would give a wrong pixel.
    pub fn project_unbounded(&self, bearing: DVec3) -> Option<DVec2> {
        let b = unit(bearing)?;
        let (num, depth) = match self.model {
            // Image u = robot x, image v (down) = robot −z.
            ModelKind::Perspective => (DVec2::new(b.x, -b.z), b.y),
            ModelKind::Unified => (DVec2::new(b.x, b.y), b.z + self.zeta),
        };
        if depth <= MIN_DEPTH {
            return None;
        }
        let px = if self.distortion.is_none() {
            // The ideal lens, in the order of operations the reference data were checked in.
            DVec2::new(
                num.x * (self.f_px / depth) + self.skew_px * (num.y / depth) + self.cx,
                num.y * (self.fy_px / depth) + self.cy,
            )
        } else {
            let m = num / depth;
            // Beyond the fold the formula puts the ray over nearer ones: not imaged.
            if !(m.length() < self.valid_radius) {
                return None;
            }
            let d = self.distortion.distort(m);
            DVec2::new(
                self.f_px * d.x + self.skew_px * d.y + self.cx,
                self.fy_px * d.y + self.cy,
            )
        };
        px.is_finite().then_some(px)
    }

    /// Unit robot-frame bearing of a pixel. The pixel need not be inside the image (trackers can
    /// leave the frame by a fraction of a pixel). `None` only for non-finite pixels, or pixels so
    /// far out (≳ 1e150·f) that the arithmetic overflows.
    pub fn lift(&self, pixel: DVec2) -> Option<DVec3> {
        if !pixel.is_finite() {
            return None;
        }
        let my = (pixel.y - self.cy) / self.fy_px;
        let d = DVec2::new((pixel.x - self.cx - self.skew_px * my) / self.f_px, my);
        // No ray where the distortion cannot be undone.
        let m = self.distortion.undistort(d, self.valid_radius)?;
        let ray = match self.model {
            ModelKind::Perspective => DVec3::new(m.x, 1.0, -m.y),
            ModelKind::Unified => {
                // The paper's eq. 2 in an algebraically identical form. Eq. 2 writes the point as
                // (1/η + ζ)·(x, y, 1/(1 + ζη)), and η is infinite on the circle ζ²r² = 1: the
                // horizon bz = 0, in the middle of a typical image (a removable singularity).
                // With t = 1/η + ζ = (ζ + γ)/(1 + r²) the same point is (t·x, t·y, t − ζ), and
                // t − ζ = (γ − ζr²)/(1 + r²), finite everywhere. t > 0, so the point is always
                // on the visible cap bz > −ζ and project(lift(px)) = px.
                let zeta = self.zeta;
                let r2 = m.length_squared();
                let gamma = (1.0 + (1.0 - zeta * zeta) * r2).sqrt();
                let denom = 1.0 + r2;
                let t = (zeta + gamma) / denom;
                DVec3::new(t * m.x, t * m.y, (gamma - zeta * r2) / denom)
            }
        };
        // Already unit for the unified model up to rounding; normalise anyway so callers can rely
        // on it.
        unit(ray)
    }

    /// Whether a pixel lies inside the image, `0 ≤ u < width`, `0 ≤ v < height`.
    pub fn contains(&self, pixel: DVec2) -> bool {
        (0.0..f64::from(self.width)).contains(&pixel.x)
            && (0.0..f64::from(self.height)).contains(&pixel.y)
    }

    /// Image width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Focal length in pixels.
    pub fn f_px(&self) -> f64 {
        self.f_px
    }

    /// Principal point `(cx, cy)` in pixels.
    pub fn principal_point(&self) -> DVec2 {
        DVec2::new(self.cx, self.cy)
    }

    /// Projection model.
    pub fn model(&self) -> ModelKind {
        self.model
    }

    /// ζ for the unified model, `None` for perspective.
    pub fn zeta(&self) -> Option<f64> {
        match self.model {
            ModelKind::Perspective => None,
            ModelKind::Unified => Some(self.zeta),
        }
    }

    /// Angular standard deviation (radians) of a bearing whose pixel has isotropic noise of
    /// `sigma_px`, for setting thresholds on bearings: `sigma_px / f_px`.
    ///
    /// This is an approximation: it is exact at the principal point of a perspective camera and
    /// too large towards the edges (the true value shrinks by cos θ tangentially, cos² θ
    /// radially, θ off-axis). For the unified model the local scale varies over the image —
    /// `(1 + ζ)·sigma_px/f_px` on the mirror axis, between `ζ²` and `ζ` times `sigma_px/f_px`
    /// at the horizon bz = 0, less below it — so `sigma_px / f_px` is only the right order of
    /// magnitude (a factor ~2 either way over the useful field), not a bound.
    pub fn angular_sigma(&self, sigma_px: f64) -> f64 {
        sigma_px / self.f_px
    }
}

/// `v / |v|`, or `None` for zero or non-finite vectors. Scales by the largest component first, so
/// huge (or subnormal) but finite vectors do not overflow (or underflow) on the way.
#[inline]
fn unit(v: DVec3) -> Option<DVec3> {
    if !v.is_finite() {
        return None;
    }
    let scale = v.abs().max_element();
    if scale == 0.0 {
        return None;
    }
    // Largest component is now ±1, so the length is in [1, √3].
    Some((v / scale).normalize())
}
