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

#[cfg(test)]
mod tests {
    use trifocal_geometry::tensor::{PlanarPose, TrifocalTensor};
    use trifocal_msgs::{Message, failure_kind, tensor_status};
    use trifocal_pipeline::frame::{ReferenceKind, ViewSet};

    use super::*;
    use crate::convert::{MAX_FEATURES, references_to_msg};
    use crate::task::testing::{bits, capture_ns, frame, scenario, synthetic_camera, target_view};

    /// The real reference views control announces after the initial move: the teach view and
    /// the view from `initial`.
    fn real_references(target: &FeatureFrame, initial: &FeatureFrame, seq: u64) -> ReferenceViews {
        ReferenceViews {
            seq,
            kind: ReferenceKind::Real,
            target: ViewSet::from_frame(target),
            initial: ViewSet::from_frame(initial),
            normaliser: None,
            tz_norm: 1.0,
            recovered: None,
        }
    }

    fn references_msg(refs: &ReferenceViews) -> msgs::ReferenceViews {
        let mut m = msgs::ReferenceViews::zeroed();
        references_to_msg(refs, Header::new(0, 0, source::CONTROL), &mut m).unwrap();
        m
    }

    /// A task holding the real reference views of a start at `start`, as in a run.
    fn task_with_references(
        scenario: &Scenario,
        start: PlanarPose,
    ) -> (
        TensorTask,
        ReferenceViews,
        trifocal_pipeline::camera::SyntheticCamera,
    ) {
        let mut camera = synthetic_camera(scenario);
        let (target, _) = target_view(&mut camera);
        let (initial, _) = frame(&mut camera, scenario, start, 0);
        let refs = real_references(&target, &initial, 1);
        let mut task = TensorTask::new(scenario).unwrap();
        task.references(&references_msg(&refs)).unwrap();
        (task, refs, camera)
    }

    /// `t` equals `truth` up to scale and sign, within `tol` (unit Frobenius norm both).
    fn assert_same_tensor(t: &[f64; 27], truth: &TrifocalTensor, tol: f64) {
        let truth = truth.scaled(1.0 / truth.frobenius_norm()).to_flat();
        let norm = t.iter().map(|v| v * v).sum::<f64>().sqrt();
        let sign = t
            .iter()
            .zip(&truth)
            .map(|(a, b)| a * b)
            .sum::<f64>()
            .signum();
        for (a, b) in t.iter().zip(&truth) {
            assert!(
                (a / norm - sign * b).abs() < tol,
                "{t:?}\nvs the truth {truth:?}"
            );
        }
    }

    #[test]
    fn each_frame_is_answered_with_the_in_process_stages_tensor_which_is_the_scenes() {
        // Without pixel noise the linear estimate is the scene's tensor to rounding.
        let scenario = scenario(&["noise_px=0"]);
        let start = scenario.start_pose();
        let (mut task, refs, mut camera) = task_with_references(&scenario, start);
        let mut in_process = tensor_stage(&scenario, camera.camera());
        in_process.set_references(refs);
        let (mut estimates, mut failures) = (Vec::new(), Vec::new());
        for seq in 1..=4 {
            let pose = start.ahead(0.25 * seq as f64);
            let (plain, m) = frame(&mut camera, &scenario, pose, seq);
            task.frame(&m, &mut estimates, &mut failures).unwrap();
            assert_eq!(
                estimates.len(),
                seq as usize,
                "exactly one estimate per frame"
            );
            let e = estimates.last().unwrap();
            let h = e.header;
            assert_eq!(
                (h.seq, h.capture_ns, h.source),
                (seq, capture_ns(seq), source::TENSOR)
            );
            assert_eq!((e.status, e.refs_seq), (tensor_status::OK, 1));
            let expected = in_process.step(&plain).unwrap().unwrap();
            assert_eq!(bits(e.tensor), bits(expected.tensor.to_flat()));
            assert_eq!(e.used as usize, expected.used);
            // Views (target, initial C1, current C2), all at the same height.
            assert_same_tensor(
                &e.tensor,
                &TrifocalTensor::from_planar_poses(start, pose, 0.0),
                1e-7,
            );
        }
        assert!(failures.is_empty());
        let counts = task.counts();
        assert_eq!(
            (counts.answered, counts.invalid, counts.rejected_features),
            (4, 0, 0)
        );
    }

    #[test]
    fn an_empty_or_broken_frame_is_answered_invalid_and_the_run_goes_on() {
        let scenario = scenario(&[]);
        let (mut task, _, _) = task_with_references(&scenario, scenario.start_pose());
        let (mut estimates, mut failures) = (Vec::new(), Vec::new());
        let mut empty = msgs::FeatureFrame::zeroed();
        empty.header = Header::new(3, capture_ns(3), source::SYNTHETIC_CAMERA);
        let mut broken = empty;
        broken.header.seq = 4;
        broken.len = MAX_FEATURES as u32 + 1;
        for m in [&empty, &broken] {
            task.frame(m, &mut estimates, &mut failures).unwrap();
        }
        let answers: Vec<_> = estimates
            .iter()
            .map(|e| (e.header.seq, e.status, e.refs_seq))
            .collect();
        // The reference views held are named all the same.
        assert_eq!(
            answers,
            [
                (3, tensor_status::INVALID_FRAME, 1),
                (4, tensor_status::INVALID_FRAME, 1)
            ]
        );
        assert!(failures.is_empty(), "an invalid frame does not end the run");
        assert_eq!((task.counts().answered, task.counts().invalid), (2, 2));
    }

    #[test]
    fn the_failure_that_ends_the_run_is_sent_once_and_every_frame_still_answered() {
        let scenario = scenario(&[]);
        let start = scenario.start_pose();
        let (mut task, _, mut camera) = task_with_references(&scenario, start);
        let (mut estimates, mut failures) = (Vec::new(), Vec::new());
        let few = ReferenceKind::Real.unknowns().minimal_triplets() - 1;
        for seq in [5, 6] {
            // Fewer tracks left than the smallest estimate needs.
            let (_, mut m) = frame(&mut camera, &scenario, start, seq);
            m.len = few as u32;
            task.frame(&m, &mut estimates, &mut failures).unwrap();
        }
        let statuses: Vec<_> = estimates.iter().map(|e| (e.header.seq, e.status)).collect();
        let too_few = tensor_status::TOO_FEW_TRIPLETS;
        assert_eq!(statuses, [(5, too_few), (6, too_few)]);
        assert_eq!(failures.len(), 1, "{failures:?}");
        let f = &failures[0];
        assert_eq!(
            (f.header.seq, f.kind, f.got),
            (5, failure_kind::FEATURES_LOST, few as u32)
        );
        assert_eq!(f.header.source, source::TENSOR);
        assert_eq!(task.counts().invalid, 0, "an ended run is no skipped frame");
    }

    #[test]
    fn frames_before_any_reference_views_are_answered_no_references() {
        let scenario = scenario(&[]);
        let mut camera = synthetic_camera(&scenario);
        let mut task = TensorTask::new(&scenario).unwrap();
        let (_, m) = frame(&mut camera, &scenario, scenario.start_pose(), 0);
        let (mut estimates, mut failures) = (Vec::new(), Vec::new());
        task.frame(&m, &mut estimates, &mut failures).unwrap();
        assert_eq!(
            (estimates[0].status, estimates[0].refs_seq),
            (tensor_status::NO_REFERENCES, 0)
        );
        assert!(failures.is_empty());
    }

    #[test]
    fn malformed_reference_views_are_an_error_and_the_views_held_stay() {
        let scenario = scenario(&[]);
        let start = scenario.start_pose();
        let (mut task, refs, mut camera) = task_with_references(&scenario, start);
        let mut bad = references_msg(&ReferenceViews { seq: 2, ..refs });
        bad.target_len = MAX_FEATURES as u32 + 1;
        let e = task.references(&bad).unwrap_err();
        assert!(matches!(e, TaskError::BadInput(_)), "{e:?}");
        assert_eq!(
            e.to_string(),
            format!(
                "reference views 2: target_len = {} exceeds the capacity of {MAX_FEATURES}",
                MAX_FEATURES + 1
            )
        );
        let (_, m) = frame(&mut camera, &scenario, start.ahead(0.5), 1);
        let (mut estimates, mut failures) = (Vec::new(), Vec::new());
        task.frame(&m, &mut estimates, &mut failures).unwrap();
        assert_eq!(
            (estimates[0].status, estimates[0].refs_seq),
            (tensor_status::OK, 1)
        );
    }

    #[test]
    fn unusable_features_are_dropped_counted_and_reported_as_rejected() {
        let scenario = scenario(&[]);
        let start = scenario.start_pose();
        let (mut task, _, mut camera) = task_with_references(&scenario, start);
        let (_, mut m) = frame(&mut camera, &scenario, start.ahead(0.5), 1);
        // No VALID flag on two features: the camera says they are not to be used.
        m.features[0].flags = 0;
        m.features[1].flags = 0;
        let (mut estimates, mut failures) = (Vec::new(), Vec::new());
        task.frame(&m, &mut estimates, &mut failures).unwrap();
        assert_eq!(
            (estimates[0].status, estimates[0].rejected),
            (tensor_status::OK, 2)
        );
        assert_eq!(task.counts().rejected_features, 2);
    }
}
