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
