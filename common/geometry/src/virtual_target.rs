//! The virtual target at t = 0 (docs/METHOD.md, 3.2-3.5) and the control outputs (3.7).
//!
//! From T(0), the tensor of (target C3, initial C1, current C2(0)) estimated with its 12 planar
//! unknowns, and the odometric length d0 of the initial straight move, [`VirtualTarget`]
//! recovers the normaliser, phi1, phi2(0), the signed scale alpha, and builds the tensors that
//! put a virtual target camera C3bar at height `virtual_height_m` above C3 (tz = `tz_norm` in
//! normalised units). It then transfers each point into C3bar's view, the virtual target
//! bearings pbar'' that Tbar(t) is estimated against for the rest of the run.

use glam::DVec3;

use crate::angles::{AngleFit, AnglesError, planar_angles_fit};
use crate::estimate::{BearingTriplet, View};
use crate::tensor::{Element, Transfer, TrifocalTensor};

/// Which two views a point is transferred from into the virtual target view.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum TransferSource {
    /// The robust default: (initial p, target p'') with the tensor of (C3bar, C1, C3). Its
    /// baseline is C1-C3 (~10 m), which keeps the goal within ~1 cm at 0.5 px noise.
    #[default]
    InitialTarget,
    /// The paper's choice: (initial p, current p'(0)) with Tbar(0), the tensor of
    /// (C3bar, C1, C2(0)). Its baseline is only d0 (~1 m): at 0.5 px the goal ends 0.4-2.2 m
    /// off. Kept for comparison.
    InitialCurrent,
}

/// Choices made when building the virtual target.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VirtualTargetConfig {
    /// Value of the tz-elements in the normalised tensor (the paper recommends 1). Any non-zero
    /// finite value works; its sign and the sign of alpha decide whether C3bar is above or
    /// below the real cameras.
    pub tz_norm: f64,
    pub source: TransferSource,
}

impl Default for VirtualTargetConfig {
    fn default() -> Self {
        Self {
            tz_norm: 1.0,
            source: TransferSource::default(),
        }
    }
}

/// Largest accepted angle (rad) between the displacement C1 -> C2(0) that T(0) implies and the
/// heading line of phi1. The move is straight ahead, so beyond 45 deg the sideways part
/// dominates and T(0) is wrong; at 0.5 px with 60 points the angle stays below ~8 deg.
pub const MAX_MOVE_ANGLE_ERROR: f64 = std::f64::consts::FRAC_PI_4;

/// Why the virtual target could not be built or a point not transferred.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum VirtualTargetError {
    #[error("T(0) has a non-finite element ({element} = {value})")]
    NonFiniteTensor { element: Element, value: f64 },
    #[error(
        "cannot normalise T(0): T313 = {t313:e} and T323 = {t323:e} are both (numerically) zero \
         (is C1 at the target pose?)"
    )]
    NoNormaliser { t313: f64, t323: f64 },
    #[error("the odometric distance d0 = {0} m must be finite and positive")]
    BadDistance(f64),
    #[error("tz_norm = {0} must be finite and non-zero")]
    BadTzNorm(f64),
    #[error("cannot recover phi1, phi2(0) from T(0): {0}")]
    Angles(#[from] AnglesError),
    #[error(
        "the scale alpha = {0:e} recovered from the initial move is (numerically) zero or not \
         finite: the tensor does not see C2(0) displaced from C1 along the robot's heading"
    )]
    BadAlpha(f64),
    #[error(
        "T(0) sees the initial move {angle_deg:.1} deg off the robot's heading line: the tensor \
         is inconsistent with a straight forward move, so the sign of alpha cannot be trusted"
    )]
    MoveNotAlongHeading { angle_deg: f64 },
    #[error("{got} output slots for {need} triplets: the output slice must be as long")]
    OutputLength { got: usize, need: usize },
    #[error("triplet {index}: the {view} bearing is zero-length or not finite")]
    InvalidBearing { index: usize, view: View },
}

/// A bearing that cannot be transferred: zero-length or not finite.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the {0} bearing is zero-length or not finite")]
pub struct InvalidBearing(pub View);

/// The control outputs read from a normalised virtual-target tensor Tbar (eq. 7 and 3.7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outputs {
    /// `T332 = alpha (x sin phi - y cos phi)`.
    pub xi1: f64,
    /// `T132 / T131 = -tan(phi)`: infinite at |phi| = 90 deg, where the controller fails.
    pub xi2: f64,
    /// Heading over the full circle, `atan2(T132/tz_norm, -T131/tz_norm)`.
    pub phi: f64,
    /// Lateral angle `atan(x/y)` by the paper's formula with the heading above; in
    /// [-pi/2, pi/2], 0 when its ratio is 0/0 (exactly at the goal).
    pub psi: f64,
    /// `|t2| = |(T331, T332)|` (= |alpha| times the distance to the goal): the controller fades
    /// xi2d as it falls below ~5% of its initial value, where psi is ill-defined.
    pub t2_norm: f64,
}

/// The outputs of a normalised Tbar whose tz-elements equal `tz_norm` (non-zero; a zero
/// `tz_norm` makes phi, hence psi, NaN).
pub fn outputs(tbar: &TrifocalTensor, tz_norm: f64) -> Outputs {
    outputs_of_elements(
        [tbar.t131(), tbar.t132(), tbar.t331(), tbar.t332()],
        tz_norm,
    )
}

/// [`outputs`] from the four elements they read, `[T131, T132, T331, T332]` (e.g. of a pose
/// that a filter estimated rather than of a measured tensor).
pub fn outputs_of_elements([t131, t132, t331, t332]: [f64; 4], tz_norm: f64) -> Outputs {
    let phi = (t132 / tz_norm).atan2(-t131 / tz_norm);
    let (s, c) = phi.sin_cos();
    // Numerator alpha x, denominator -alpha y: atan(x/y) whatever the sign of alpha. Exactly at
    // the goal it is 0/0: 0 there, the value the end fade gives xi2d (a law that lands on the
    // goal exactly, as the implicit super-twisting does on ideal measurements, must not fault).
    let (num, den) = (-(t332 * s - t331 * c), t332 * c + t331 * s);
    let psi = if num == 0.0 && den == 0.0 {
        0.0
    } else {
        (num / den).atan()
    };
    Outputs {
        xi1: t332,
        xi2: t132 / t131,
        phi,
        psi,
        t2_norm: t331.hypot(t332),
    }
}

/// The virtual target built at t = 0, and everything recovered on the way.
#[derive(Clone, Debug, PartialEq)]
pub struct VirtualTarget {
    /// T313 or T323, whichever was larger in magnitude in T(0); every later Tbar(t) is divided
    /// by the same element.
    pub normaliser: Element,
    /// Heading of C1 (rad).
    pub phi1: f64,
    /// Heading of C2(0) (rad).
    pub phi2_0: f64,
    /// Quality of the angle fit (residual, |(c, s)| against 1).
    pub angle_fit: AngleFit,
    /// `1 / T_N` (1/m, signed), T_N the metric value of the normaliser element.
    pub alpha: f64,
    /// Angle (rad) between the displacement C1 -> C2(0) seen by the tensor and the heading
    /// line of phi1: near 0 when the move was straight and the tensor is good.
    pub move_angle_error: f64,
    pub tz_norm: f64,
    /// Metric height of C3bar above the real cameras, `tz_norm / alpha` (negative = below).
    pub virtual_height_m: f64,
    /// T(0) divided by the normaliser.
    pub t0: TrifocalTensor,
    /// Tbar(0), the tensor of (C3bar, C1, C2(0)), normalised (eq. 4 + 5 from the recovered
    /// parameters).
    pub tbar0: TrifocalTensor,
    /// The tensor of (C3bar, C1, C3), normalised: eq. 4 + 5 with phi2 = 0 and t2 = 0.
    pub tbar_c1_c3: TrifocalTensor,
    /// xi1(0) = T332 of Tbar(0), the start of the xi1d cosine.
    pub xi1_0: f64,
    /// xi2(0) = T132/T131 of Tbar(0) = -tan(phi2(0)).
    pub xi2_0: f64,
    /// psi(0) = atan(x/y) at C2(0), by the paper's formula on Tbar(0).
    pub psi_0: f64,
    /// `|t2|` of Tbar(0), the reference for fading xi2d.
    pub t2_norm_0: f64,
    /// The source used by [`VirtualTarget::transfer`] and [`VirtualTarget::transfer_all`].
    pub source: TransferSource,
}

impl VirtualTarget {
    /// Builds the virtual target from T(0) and the odometric length `d0` (m) of the straight
    /// initial move C1 -> C2(0). T(0) may have any scale and sign; only its 12 planar elements
    /// are used (a 27-unknown estimate works too), but all 27 must be finite.
    pub fn from_tensor(
        t0_estimate: &TrifocalTensor,
        d0: f64,
        cfg: &VirtualTargetConfig,
    ) -> Result<Self, VirtualTargetError> {
        if !(d0.is_finite() && d0 > 0.0) {
            return Err(VirtualTargetError::BadDistance(d0));
        }
        let tz_norm = cfg.tz_norm;
        if !(tz_norm.is_finite() && tz_norm != 0.0) {
            return Err(VirtualTargetError::BadTzNorm(tz_norm));
        }
        if let Some((n, &value)) = t0_estimate
            .to_flat()
            .iter()
            .enumerate()
            .find(|(_, v)| !v.is_finite())
        {
            let element = Element {
                i: (n / 9) as u8,
                j: (n / 3 % 3) as u8,
                k: (n % 3) as u8,
            };
            return Err(VirtualTargetError::NonFiniteTensor { element, value });
        }
        let (t313, t323) = (t0_estimate.t313(), t0_estimate.t323());
        let no_normaliser = VirtualTargetError::NoNormaliser { t313, t323 };
        let normaliser = if t313.abs() > t323.abs() {
            Element::T313
        } else {
            Element::T323
        };
        let t0 = t0_estimate
            .normalised_by(normaliser)
            .map_err(|_| no_normaliser)?;

        let angle_fit = planar_angles_fit(&t0)?;
        let (phi1, phi2_0) = (angle_fit.angles.phi1, angle_fit.angles.phi2);
        let t1 = (-t0.t313(), -t0.t323());
        let t2 = (t0.t331(), t0.t332());

        // Camera centres in normalised units, alpha times the metric ones; the robot moved d0
        // along its heading, so the signed projection of their difference on it gives alpha
        // with its sign (a wrong sign drives the robot away).
        let centre1 = centre(t1, phi1);
        let centre2 = centre(t2, phi2_0);
        let moved = (centre2.0 - centre1.0, centre2.1 - centre1.1);
        let (s1, c1) = phi1.sin_cos();
        let along = moved.0 * -s1 + moved.1 * c1;
        let across = moved.0 * c1 + moved.1 * s1;
        let alpha = along / d0;
        // |Ct1| = |t1| is alpha times the distance C1-C3: a move below 1e-9 of it is rounding.
        let distance1 = t1.0.hypot(t1.1);
        if !(alpha.is_finite() && along.abs() > 1e-9 * distance1) {
            return Err(VirtualTargetError::BadAlpha(alpha));
        }
        // Angle to the heading *line* (alpha's sign is what flips the direction).
        let move_angle_error = across.abs().atan2(along.abs());
        if move_angle_error > MAX_MOVE_ANGLE_ERROR {
            return Err(VirtualTargetError::MoveNotAlongHeading {
                angle_deg: move_angle_error.to_degrees(),
            });
        }

        let tbar0 = TrifocalTensor::from_parameters(phi1, t1, phi2_0, t2, tz_norm);
        let tbar_c1_c3 = TrifocalTensor::from_parameters(phi1, t1, 0.0, (0.0, 0.0), tz_norm);
        let out0 = outputs(&tbar0, tz_norm);
        Ok(Self {
            normaliser,
            phi1,
            phi2_0,
            angle_fit,
            alpha,
            move_angle_error,
            tz_norm,
            virtual_height_m: tz_norm / alpha,
            t0,
            tbar0,
            tbar_c1_c3,
            xi1_0: out0.xi1,
            xi2_0: out0.xi2,
            psi_0: out0.psi,
            t2_norm_0: out0.t2_norm,
            source: cfg.source,
        })
    }

    /// The tensor that transfers from `source`'s two views into the virtual target view.
    pub fn transfer_tensor(&self, source: TransferSource) -> &TrifocalTensor {
        match source {
            TransferSource::InitialTarget => &self.tbar_c1_c3,
            TransferSource::InitialCurrent => &self.tbar0,
        }
    }

    /// The virtual target bearing of one point, from the configured source. The bearing is
    /// defined up to sign; `ambiguity` says how well the point was determined.
    pub fn transfer(&self, triplet: &BearingTriplet) -> Result<Transfer, InvalidBearing> {
        self.transfer_with(self.source, triplet)
    }

    /// As [`VirtualTarget::transfer`], from an explicit source (to compare the two). Only the
    /// two views of the source are read.
    pub fn transfer_with(
        &self,
        source: TransferSource,
        triplet: &BearingTriplet,
    ) -> Result<Transfer, InvalidBearing> {
        let initial = unit(triplet.c1).ok_or(InvalidBearing(View::C1))?;
        let other = match source {
            TransferSource::InitialTarget => {
                unit(triplet.target).ok_or(InvalidBearing(View::Target))?
            }
            TransferSource::InitialCurrent => unit(triplet.c2).ok_or(InvalidBearing(View::C2))?,
        };
        // Both transfer tensors have the virtual view first and C1 second, so the C1 bearing
        // goes in the tensor's C1 slot and the source's other view in its C2 slot.
        Ok(self
            .transfer_tensor(source)
            .transfer_to_target(initial, other))
    }

    /// Transfers every triplet (target p'', initial p, current p'(0)) into `out`, which must be
    /// exactly as long. Allocates nothing. Stops at the first invalid bearing (zero or non-finite)
    /// and names it; `out` is then filled only up to that triplet.
    pub fn transfer_all(
        &self,
        triplets: &[BearingTriplet],
        out: &mut [Transfer],
    ) -> Result<(), VirtualTargetError> {
        self.transfer_all_with(self.source, triplets, out)
    }

    /// As [`VirtualTarget::transfer_all`], from an explicit source.
    pub fn transfer_all_with(
        &self,
        source: TransferSource,
        triplets: &[BearingTriplet],
        out: &mut [Transfer],
    ) -> Result<(), VirtualTargetError> {
        if out.len() != triplets.len() {
            return Err(VirtualTargetError::OutputLength {
                got: out.len(),
                need: triplets.len(),
            });
        }
        for (index, (triplet, slot)) in triplets.iter().zip(out.iter_mut()).enumerate() {
            *slot = self
                .transfer_with(source, triplet)
                .map_err(|InvalidBearing(view)| VirtualTargetError::InvalidBearing {
                    index,
                    view,
                })?;
        }
        Ok(())
    }
}

/// The 2-D camera centre `-Rz(phi) t` of a camera with translation `t` and heading `phi`.
fn centre(t: (f64, f64), phi: f64) -> (f64, f64) {
    let (s, c) = phi.sin_cos();
    (-(c * t.0 - s * t.1), -(s * t.0 + c * t.1))
}

/// `v / |v|`, or `None` for zero or non-finite vectors (the transfer's SVD must not see them).
fn unit(v: DVec3) -> Option<DVec3> {
    let len = v.length();
    (v.is_finite() && len > 0.0 && len.is_finite()).then(|| v / len)
}
