//! The tensor service's logic (`trifocal-tensor`, docs/CONTRACT.md): every `FeatureFrame` is
//! answered with exactly one `TensorEstimate`, from the latest `ReferenceViews`. The failure of
//! an estimate that ends the run (too few triplets, no consensus...) is also sent as a
//! `RunFailure`, once; a frame without a usable feature is answered `INVALID_FRAME`, counted
//! and skipped.
//!
//! Order is the caller's: it hands over every reference view set queued before a frame
//! ([`TensorTask::references`]) before that frame ([`TensorTask::frame`]), as control
//! publishes a set while handling frame n, before frame n + 1 exists.

use trifocal_geometry::camera::Camera;
use trifocal_msgs::{self as msgs, Header, source};
use trifocal_pipeline::frame::{FeatureFrame, ReferenceViews};
use trifocal_pipeline::runner::{Failure, tensor_stage};
use trifocal_pipeline::scenario::Scenario;
use trifocal_pipeline::tensor_stage::TensorStage;

use super::{Outbox, TaskError};
use crate::convert::{estimate_to_msg, failure_to_msg, frame_from_msg, references_from_msg};

/// The target the tensor service logged under before its logic moved here: `TRIFOCAL_LOG`
/// filters and the `target` of `logs/tensor.jsonl` stay as they were.
const LOG_TARGET: &str = "trifocal_tensor";

/// What the tensor task has answered so far (the service logs it when it stops).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TensorCounts {
    /// Frames answered (one estimate each).
    pub answered: u64,
    /// Frames answered `INVALID_FRAME`: skipped, the run goes on.
    pub invalid: u64,
    /// Features the conversion of the frames dropped as unusable, over all frames.
    pub rejected_features: usize,
}

/// The tensor stage between messages: reference views in, one estimate per frame out.
pub struct TensorTask {
    stage: TensorStage,
    /// Conversion buffers, reused: no allocation per frame.
    refs: ReferenceViews,
    frame: FeatureFrame,
    counts: TensorCounts,
    /// The failure that ends the run was sent: later ones are not.
    failed: bool,
}

impl TensorTask {
    /// The camera and the tensor stage of `scenario` (robust or not, as in process).
    pub fn new(scenario: &Scenario) -> Result<Self, TaskError> {
        Ok(Self {
            stage: tensor_stage(scenario, &Camera::new(&scenario.camera)?),
            refs: ReferenceViews::empty(),
            frame: FeatureFrame::new(0, 0.0),
            counts: TensorCounts::default(),
            failed: false,
        })
    }

    /// Reference views, used for every later frame. A malformed set is an error and changes
    /// nothing: the views held before stay in use.
    pub fn references(&mut self, m: &msgs::ReferenceViews) -> Result<(), TaskError> {
        references_from_msg(m, &mut self.refs)
            .map_err(|e| TaskError::BadInput(format!("reference views {}: {e}", m.refs_seq)))?;
        self.stage.set_references(self.refs.clone());
        Ok(())
    }

    /// One frame: exactly one estimate into `estimates`; the first failure that ends the run
    /// also into `failures` (before the estimate). A send that fails is returned after the
    /// other send was tried (the estimate's error when both fail): the frame is answered as
    /// far as it can be.
    pub fn frame(
        &mut self,
        m: &msgs::FeatureFrame,
        estimates: &mut dyn Outbox<msgs::TensorEstimate>,
        failures: &mut dyn Outbox<msgs::RunFailure>,
    ) -> Result<(), TaskError> {
        let seq = m.header.seq;
        let header = Header::new(seq, m.header.capture_ns, source::TENSOR);
        // A broken publisher's frame (len beyond the capacity) converts to an empty, invalid
        // frame, answered as such.
        let features = frame_from_msg(m, &mut self.frame).unwrap_or_else(|e| {
            tracing::debug!(target: LOG_TARGET, seq, "invalid frame: {e}");
            Default::default()
        });
        self.counts.rejected_features += features.skipped();
        let result = self.stage.step(&self.frame);
        let held = self.stage.references().map(|r| (r.seq, r.kind));
        let mut failure_sent = Ok(());
        if let Err(e) = &result {
            match Failure::from_tensor(*e) {
                None => {
                    self.counts.invalid += 1;
                    tracing::debug!(target: LOG_TARGET, seq, "{e}");
                }
                Some(failure) if !self.failed => {
                    self.failed = true;
                    tracing::warn!(target: LOG_TARGET, "the run ends: {failure}");
                    failure_sent = failures.send_with(&mut |f| failure_to_msg(&failure, header, f));
                }
                Some(_) => {}
            }
        }
        let estimate_sent = estimates.send_with(&mut |out| {
            estimate_to_msg(&result, held, header, out);
            out.rejected += features.skipped() as u32;
        });
        self.counts.answered += 1;
        estimate_sent.and(failure_sent)
    }

    pub fn counts(&self) -> TensorCounts {
        self.counts
    }
}
