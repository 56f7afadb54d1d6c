//! The message-level logic of the tensor and control services, free of IPC: what a service does
//! with the messages it receives and in which order it sends its answers. A service binary
//! feeds its subscribers' samples to a task and hands it its publishers as [`Outbox`]es; an
//! offline replay feeds recorded messages to the same task and collects the outputs in `Vec`s.
//! One copy of the logic is what lets a replay reproduce a run's outputs bit for bit.
//!
//! What stays in a service: its ports, the latency timing (`Work::begin` / `Work::end`),
//! timers and the process's own log lines (start, stop).
//!
//! - [`tensor::TensorTask`]: reference views, then one `TensorEstimate` per `FeatureFrame`;
//! - [`control::ControlTask`]: the join of frame, estimate and odometry, and the step of
//!   the control stage.

pub mod control;
pub mod tensor;

pub use control::{ControlOutboxes, ControlTask};
pub use tensor::{TensorCounts, TensorTask};

use trifocal_geometry::camera::CalibrationError;
use trifocal_msgs::Message;
use trifocal_pipeline::runner::RunError;

use crate::convert::ConvertError;
use crate::ipc::{IpcError, Publisher};

/// Where a task's outputs go: a publisher in a service (a loaned sample), a list in a replay.
pub trait Outbox<M: Message> {
    /// Fills one message in place (all-zero before `fill`) and sends it.
    fn send_with(&mut self, fill: &mut dyn FnMut(&mut M)) -> Result<(), TaskError>;
}

/// A replay's outbox: every message sent, in order. Nothing stamps `publish_ns` (it stays 0):
/// a wall-clock stamp would differ from run to run, the rest is the service's output to the
/// bit. Each send allocates: a service sends through its [`Publisher`] instead.
impl<M: Message> Outbox<M> for Vec<M> {
    fn send_with(&mut self, fill: &mut dyn FnMut(&mut M)) -> Result<(), TaskError> {
        self.push(M::zeroed());
        fill(self.last_mut().expect("pushed just above"));
        Ok(())
    }
}

/// A service's outbox: a loaned sample, filled in shared memory, stamped and sent
/// ([`Publisher::send`]: no copy, no allocation of ours).
impl<M: Message> Outbox<M> for Publisher<M> {
    fn send_with(&mut self, fill: &mut dyn FnMut(&mut M)) -> Result<(), TaskError> {
        Ok(self.send(|m| fill(m))?)
    }
}

/// Why a task cannot go on. The texts are the ones the services reported before the tasks
/// existed (the wrapped errors are transparent). A service turns it into its `ServiceError`
/// with `?`: std's `From<E: Error + Send + Sync>` for `Box<dyn Error + Send + Sync>` is that
/// conversion (an impl of our own would conflict with it).
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// An outbox could not send (a service's publisher).
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A message no conversion accepts, for an input the task cannot do without (a malformed
    /// target view or reference views; a broken frame is answered, not an error).
    #[error("{0}")]
    BadInput(String),
    /// Control cannot start: the scenario's run is impossible from its first step.
    #[error(transparent)]
    Run(#[from] RunError),
    /// The scenario's camera calibration is invalid (the tensor stage needs the camera).
    #[error(transparent)]
    Camera(#[from] CalibrationError),
    /// An output the contract cannot carry (reference views normalised by an element without
    /// a code).
    #[error(transparent)]
    Convert(#[from] ConvertError),
}

/// What the tasks' tests share: a shipped scenario, its synthetic scene, and messages made of
/// them as the camera and the plant send them.
#[cfg(test)]
pub(crate) mod testing {
    use trifocal_geometry::camera::Camera;
    use trifocal_geometry::tensor::PlanarPose;
    use trifocal_msgs::{self as msgs, Header, Message, source};
    use trifocal_pipeline::camera::SyntheticCamera;
    use trifocal_pipeline::frame::FeatureFrame;
    use trifocal_pipeline::scenario::Scenario;

    use crate::convert::{OdometryReading, frame_to_msg, odometry_to_msg, target_view_to_msg};

    /// `launch/scenarios/l2-hypercatadioptric.toml` (the default run) with `--set` overrides.
    /// L2 with one frame per reference view (the tasks' joins are the subject, not the
    /// averaging), and `sets`.
    pub fn scenario(sets: &[&str]) -> Scenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../launch/scenarios/l2-hypercatadioptric.toml");
        let sets: Vec<String> = std::iter::once("references.still_frames=1")
            .chain(sets.iter().copied())
            .map(str::to_owned)
            .collect();
        Scenario::load_with_overrides(&path, &sets).unwrap_or_else(|e| panic!("{e}"))
    }

    /// The scenario's scene through its camera.
    pub fn synthetic_camera(scenario: &Scenario) -> SyntheticCamera {
        SyntheticCamera::new(scenario, Camera::new(&scenario.camera).unwrap())
    }

    /// A distinct capture stamp per frame, to see it carried through.
    pub fn capture_ns(seq: u64) -> u64 {
        1_000_000 + 7 * seq
    }

    /// The teach image p'' and its `TargetView`.
    pub fn target_view(camera: &mut SyntheticCamera) -> (FeatureFrame, msgs::TargetView) {
        let mut frame = FeatureFrame::new(0, 0.0);
        camera.render_target(&mut frame);
        let mut m = msgs::TargetView::zeroed();
        let header = Header::new(0, capture_ns(0), source::SYNTHETIC_CAMERA);
        target_view_to_msg(frame.features(), header, &mut m).unwrap();
        (frame, m)
    }

    /// Frame `seq` seen from `pose` at `seq * Ts`, and its `FeatureFrame`.
    pub fn frame(
        camera: &mut SyntheticCamera,
        scenario: &Scenario,
        pose: PlanarPose,
        seq: u64,
    ) -> (FeatureFrame, msgs::FeatureFrame) {
        let mut frame = FeatureFrame::new(0, 0.0);
        camera.render(pose, seq, seq as f64 * scenario.timing.period_s, &mut frame);
        let mut m = msgs::FeatureFrame::zeroed();
        frame_to_msg(
            &frame,
            Header::new(seq, capture_ns(seq), source::SYNTHETIC_CAMERA),
            &mut m,
        );
        (frame, m)
    }

    /// The plant's reading `seq`: `distance_m` driven since the placement.
    pub fn odometry(seq: u64, distance_m: f64) -> msgs::Odometry {
        let mut m = msgs::Odometry::zeroed();
        odometry_to_msg(
            &OdometryReading::at(distance_m),
            Header::new(seq, 0, source::PLANT),
            &mut m,
        );
        m
    }

    /// The bits of every element, for exact comparisons (NaN included).
    pub fn bits<const N: usize>(values: [f64; N]) -> [u64; N] {
        values.map(f64::to_bits)
    }
}

#[cfg(test)]
mod tests {
    use trifocal_msgs as msgs;

    use super::*;
    use crate::service::ServiceError;

    #[test]
    fn a_vec_outbox_keeps_every_message_in_order_from_zero() {
        let mut out: Vec<msgs::VelocityCommand> = Vec::new();
        for seq in [3, 4] {
            out.send_with(&mut |m| {
                // All-zero before the fill, as a loaned sample is.
                assert_eq!(*m, msgs::VelocityCommand::zeroed());
                m.header.seq = seq;
            })
            .unwrap();
        }
        let seqs: Vec<u64> = out.iter().map(|m| m.header.seq).collect();
        assert_eq!(seqs, [3, 4]);
    }

    #[test]
    fn a_task_error_is_a_service_error_with_the_same_text() {
        let e = TaskError::BadInput("target view: len = 300 exceeds the capacity".into());
        let text = e.to_string();
        let service: ServiceError = e.into();
        assert_eq!(service.to_string(), text);
    }
}
