//! The tensor service's input and output: the [`ReferenceViews`] control announces and the
//! [`TensorEstimate`] answering every frame, with their codes.

use crate::{Header, IdBearing, MAX_FEATURES};
use crate::{PlainOldDataWithoutPadding, ZeroCopySend, Zeroable};

/// Values of [`ReferenceViews::kind`] and [`TensorEstimate::kind`].
pub mod reference_kind {
    /// (real target p'', initial p): T(0), 12 planar unknowns, returned with unit norm.
    pub const REAL: u32 = 0;
    /// (virtual target pbar'', initial p): Tbar(t), 20 unknowns, normalised by the announced
    /// element.
    pub const VIRTUAL: u32 = 1;
}

/// Values of [`ReferenceViews::normaliser`]: the paper's 1-based digits of the element the
/// virtual tensor is normalised by.
pub mod normaliser {
    /// No normalisation (real reference views).
    pub const NONE: u32 = 0;
    /// T_313 = `tensor[20]`.
    pub const T313: u32 = 313;
    /// T_323 = `tensor[23]`.
    pub const T323: u32 = 323;

    /// The index into [`crate::TensorEstimate::tensor`] of a normaliser code, `None` for
    /// [`NONE`] or an unknown code.
    pub const fn index(code: u32) -> Option<usize> {
        match code {
            T313 => Some(crate::tensor_index(2, 0, 2)),
            T323 => Some(crate::tensor_index(2, 1, 2)),
            _ => None,
        }
    }
}

/// Index of `T[i][j][k]` (0-based) in a row-major `[f64; 27]`: 9 i + 3 j + k. The paper's
/// T_332 (1-based) is `tensor_index(2, 2, 1)`.
pub const fn tensor_index(i: usize, j: usize, k: usize) -> usize {
    9 * i + 3 * j + k
}

/// The views the tensor service pairs every frame with. Topic [`crate::topic::REFERENCE_VIEWS`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/ReferenceViews/v2")]
pub struct ReferenceViews {
    /// `seq` = the frame whose processing produced this set; `capture_ns` = that frame's.
    pub header: Header,
    /// Number of this set: 1 for the first, +1 for each new one (0 never appears here; it means
    /// "none" in [`TensorEstimate::refs_seq`]).
    pub refs_seq: u64,
    /// [`reference_kind`].
    pub kind: u32,
    /// [`normaliser`] code: NONE for real views, T313 or T323 for virtual ones.
    pub normaliser: u32,
    /// Value of the tz-elements in the normalised virtual tensor (virtual only; 0 for real).
    pub tz_norm: f64,
    /// What the virtual target recovered from T(0) (virtual only; 0 for real): `1 / T_N`, 1/m
    /// (T_N the metric value of the normaliser element; the virtual camera's height is
    /// `tz_norm / alpha`).
    pub alpha: f64,
    /// Heading of the placement C1, rad (virtual only).
    pub phi1_rad: f64,
    /// Heading at the end of the initial move, C2(0), rad (virtual only).
    pub phi2_0_rad: f64,
    pub target_len: u32,
    pub initial_len: u32,
    /// p'' (real) or pbar'' (virtual), `[..target_len]`.
    pub target: [IdBearing; MAX_FEATURES],
    /// p, the image at the placement C1, `[..initial_len]`.
    pub initial: [IdBearing; MAX_FEATURES],
}

impl ReferenceViews {
    pub fn target(&self) -> &[IdBearing] {
        &self.target[..(self.target_len as usize).min(MAX_FEATURES)]
    }

    pub fn initial(&self) -> &[IdBearing] {
        &self.initial[..(self.initial_len as usize).min(MAX_FEATURES)]
    }

    pub fn push_target(&mut self, b: IdBearing) -> bool {
        let n = self.target_len as usize;
        if n >= MAX_FEATURES {
            return false;
        }
        self.target[n] = b;
        self.target_len += 1;
        true
    }

    pub fn push_initial(&mut self, b: IdBearing) -> bool {
        let n = self.initial_len as usize;
        if n >= MAX_FEATURES {
            return false;
        }
        self.initial[n] = b;
        self.initial_len += 1;
        true
    }
}

/// Values of [`TensorEstimate::status`].
pub mod tensor_status {
    /// `tensor` is valid.
    pub const OK: u32 = 0;
    /// No reference views received yet (the initial move). Not an error; `tensor` is zero.
    pub const NO_REFERENCES: u32 = 1;
    /// The frame was not usable (len > 256, empty, or a feature not finite / zero / invalid):
    /// skipped and counted, `tensor` is zero.
    pub const INVALID_FRAME: u32 = 2;
    /// Fewer matched triplets than the unknowns need (3 for 12, 5 for 20).
    pub const TOO_FEW_TRIPLETS: u32 = 3;
    /// More triplets than the estimator holds.
    pub const TOO_MANY_TRIPLETS: u32 = 4;
    /// A matched bearing is zero-length or not finite.
    pub const INVALID_BEARING: u32 = 5;
    /// The robust estimator found no consensus.
    pub const NO_CONSENSUS: u32 = 6;
    /// Degenerate configuration: the triplets do not determine the tensor.
    pub const DEGENERATE: u32 = 7;
    /// The estimate cannot be normalised by the announced element (it is ~0).
    pub const NORMALISATION: u32 = 8;
    /// Anything else.
    pub const INTERNAL: u32 = 255;

    /// A short name of a status code, for logs.
    pub const fn name(code: u32) -> &'static str {
        match code {
            OK => "ok",
            NO_REFERENCES => "no-references",
            INVALID_FRAME => "invalid-frame",
            TOO_FEW_TRIPLETS => "too-few-triplets",
            TOO_MANY_TRIPLETS => "too-many-triplets",
            INVALID_BEARING => "invalid-bearing",
            NO_CONSENSUS => "no-consensus",
            DEGENERATE => "degenerate",
            NORMALISATION => "normalisation",
            _ => "internal",
        }
    }
}

/// The tensor service's answer to one frame. Topic [`crate::topic::TENSOR_ESTIMATE`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend, Zeroable, PlainOldDataWithoutPadding)]
#[type_name("trifocal_servo/TensorEstimate/v2")]
pub struct TensorEstimate {
    /// `seq` and `capture_ns` = those of the frame estimated from.
    pub header: Header,
    /// `refs_seq` of the reference views used; 0 when none.
    pub refs_seq: u64,
    /// [`reference_kind`] of the views used (REAL when none).
    pub kind: u32,
    /// [`tensor_status`].
    pub status: u32,
    /// `T[i][j][k]` row-major at `9 i + 3 j + k`, views (target, initial C1, current C2). Unit
    /// Frobenius norm for REAL, normalised by the announced element for VIRTUAL.
    pub tensor: [f64; 27],
    /// Triplets matched between the frame and both reference views (by track id).
    pub matched: u32,
    /// Triplets the estimate used (the inliers when robust).
    pub used: u32,
    /// Features of the frame skipped as invalid, non-finite or zero.
    pub rejected: u32,
    /// Zero.
    pub _pad: u32,
    /// Smallest over second-smallest singular value of the linear system (small = well
    /// determined).
    pub singular_ratio: f64,
    /// RMS algebraic residual of the used triplets.
    pub rms_residual: f64,
}

impl TensorEstimate {
    /// `T[i][j][k]`, 0-based.
    pub const fn t(&self, i: usize, j: usize, k: usize) -> f64 {
        self.tensor[tensor_index(i, j, k)]
    }

    pub const fn is_ok(&self) -> bool {
        self.status == tensor_status::OK
    }
}
