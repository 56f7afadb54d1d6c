//! The tensor stage: pairs each frame with the current reference views by track id and
//! estimates T(0) (real views, 12 unknowns) or Tbar(t) (virtual views, 20 unknowns, normalised
//! by the run's element), robustly when wrong matches are expected.

use trifocal_geometry::estimate::{BearingTriplet, TensorEstimator};
use trifocal_geometry::robust::{RobustConfig, RobustEstimator};

use crate::frame::{
    FeatureFrame, MAX_FEATURES, ReferenceKind, ReferenceViews, TensorOutput, TensorStageError,
};

/// Estimates a tensor per frame against the latest reference views.
pub struct TensorStage {
    linear: TensorEstimator,
    robust: Option<RobustEstimator>,
    refs: Option<ReferenceViews>,
    triplets: Vec<BearingTriplet>,
}

impl TensorStage {
    /// `robust`: the settings of robust estimation, or `None` for the plain linear estimate.
    pub fn new(robust: Option<RobustConfig>) -> Self {
        Self {
            linear: TensorEstimator::new(),
            robust: robust.map(RobustEstimator::new),
            refs: None,
            triplets: Vec::with_capacity(MAX_FEATURES),
        }
    }

    /// Replaces the reference views (the newest set wins; older ones are obsolete).
    pub fn set_references(&mut self, refs: ReferenceViews) {
        if self.refs.as_ref().is_none_or(|r| refs.seq >= r.seq) {
            self.refs = Some(refs);
        }
    }

    pub fn references(&self) -> Option<&ReferenceViews> {
        self.refs.as_ref()
    }

    /// The estimate for `frame`, or `Ok(None)` while there are no reference views yet (the
    /// initial move). A frame with a [`FeatureFrame::fault`] is refused whole
    /// ([`TensorStageError::InvalidFrame`]: skip it, it is not the end of the run).
    pub fn step(&mut self, frame: &FeatureFrame) -> Result<Option<TensorOutput>, TensorStageError> {
        if let Some(fault) = frame.fault() {
            return Err(TensorStageError::InvalidFrame {
                frame_seq: frame.seq,
                fault,
            });
        }
        let Some(refs) = &self.refs else {
            return Ok(None);
        };
        self.triplets.clear();
        let mut rejected = 0;
        for f in frame.features() {
            if !(f.bearing.is_finite() && f.bearing.length_squared() > 0.0) {
                rejected += 1;
                continue;
            }
            if let (Some(target), Some(initial)) =
                (refs.target.get(f.track_id), refs.initial.get(f.track_id))
            {
                self.triplets
                    .push(BearingTriplet::new(target, initial, f.bearing));
            }
        }
        let set = refs.kind.unknowns();
        let err = |source| TensorStageError::Estimation {
            frame_seq: frame.seq,
            source,
        };
        let (estimate, used) = match &mut self.robust {
            Some(robust) => {
                let r = robust.estimate(&self.triplets, set).map_err(err)?;
                (r.estimate, r.inliers.len())
            }
            None => {
                let e = self.linear.estimate(&self.triplets, set).map_err(err)?;
                (e, e.count)
            }
        };
        let tensor = match (refs.kind, refs.normaliser) {
            (ReferenceKind::Virtual, Some(element)) => estimate
                .tensor
                .normalised_by(element)
                .map_err(|_| TensorStageError::Normalisation {
                    frame_seq: frame.seq,
                    element,
                })?,
            _ => estimate.tensor,
        };
        Ok(Some(TensorOutput {
            frame_seq: frame.seq,
            frame_time_s: frame.time_s,
            refs_seq: refs.seq,
            kind: refs.kind,
            tensor,
            matched: self.triplets.len(),
            used,
            rejected,
            singular_ratio: estimate.singular_ratio,
            rms_residual: estimate.rms_residual,
        }))
    }
}
