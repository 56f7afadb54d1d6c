//! `ControlCheckpoint`: control's state after a step, and back.

use glam::DVec3;
use trifocal_msgs::{self as msgs, CONTROLLER_WORDS, Header, checkpoint_stage};
use trifocal_pipeline::control_stage::{CONTROLLER_STATE_WORDS, CheckpointStage, StageCheckpoint};
use trifocal_pipeline::frame::ViewSet;

use super::tensor::write_view;
use super::{ConvertError, check_len};

const _: () = assert!(CONTROLLER_STATE_WORDS <= CONTROLLER_WORDS);

/// A control stage's checkpoint, after `steps` steps, into a message.
pub fn checkpoint_to_msg(
    cp: &StageCheckpoint<'_>,
    steps: u64,
    header: Header,
    out: &mut msgs::ControlCheckpoint,
) {
    out.header = header;
    out.steps = steps;
    out.next_refs_seq = cp.next_refs_seq;
    (out.stage, out.refs_seq, out.t0_s) = match cp.stage {
        CheckpointStage::InitialMove => (checkpoint_stage::INITIAL_MOVE, 0, 0.0),
        CheckpointStage::AwaitT0 { refs_seq } => (checkpoint_stage::AWAIT_T0, refs_seq, 0.0),
        CheckpointStage::Tracking { refs_seq, t0_s } => {
            (checkpoint_stage::TRACKING, refs_seq, t0_s)
        }
    };
    (out.last_v_mps, out.last_w_radps) = cp.last;
    out.controller = [0.0; CONTROLLER_WORDS];
    out.controller_len = match &cp.controller {
        Some(words) => {
            out.controller[..words.len()].copy_from_slice(words);
            words.len() as u32
        }
        None => 0,
    };
    out.initial_len = match cp.initial {
        Some(view) => write_view(view, &mut out.initial),
        None => {
            out.initial.fill(msgs::IdBearing::default());
            0
        }
    };
}

/// A checkpoint read back from its message, owning what the stage borrows.
#[derive(Clone, Debug, PartialEq)]
pub struct RestoredCheckpoint {
    /// The frame of the last step taken.
    pub seq: u64,
    pub steps: u64,
    pub stage: CheckpointStage,
    pub next_refs_seq: u64,
    pub last: (f64, f64),
    pub initial: Option<ViewSet>,
    pub controller: Option<[f64; CONTROLLER_STATE_WORDS]>,
}

impl RestoredCheckpoint {
    /// As the stage restores it.
    pub fn as_stage(&self) -> StageCheckpoint<'_> {
        StageCheckpoint {
            stage: self.stage,
            next_refs_seq: self.next_refs_seq,
            last: self.last,
            initial: self.initial.as_ref(),
            controller: self.controller,
        }
    }
}

/// A `ControlCheckpoint` message, checked: an unknown stage code, a controller state of
/// another length than this version's, or a view longer than the capacity is an error.
/// Bearings are kept bit for bit (they were unit when sent).
pub fn checkpoint_from_msg(
    msg: &msgs::ControlCheckpoint,
) -> Result<RestoredCheckpoint, ConvertError> {
    let stage = match msg.stage {
        checkpoint_stage::INITIAL_MOVE => CheckpointStage::InitialMove,
        checkpoint_stage::AWAIT_T0 => CheckpointStage::AwaitT0 {
            refs_seq: msg.refs_seq,
        },
        checkpoint_stage::TRACKING => CheckpointStage::Tracking {
            refs_seq: msg.refs_seq,
            t0_s: msg.t0_s,
        },
        code => return Err(ConvertError::UnknownCheckpointStage(code)),
    };
    let controller = match msg.controller_len as usize {
        0 => None,
        CONTROLLER_STATE_WORDS => {
            let mut words = [0.0; CONTROLLER_STATE_WORDS];
            words.copy_from_slice(&msg.controller[..CONTROLLER_STATE_WORDS]);
            Some(words)
        }
        len => {
            return Err(ConvertError::ControllerState {
                len,
                expected: CONTROLLER_STATE_WORDS,
            });
        }
    };
    let initial_len = check_len("initial_len", msg.initial_len)?;
    let initial = (initial_len > 0).then(|| {
        ViewSet::from_unit_pairs(
            msg.initial[..initial_len]
                .iter()
                .map(|b| (b.track_id, DVec3::from_array(b.bearing))),
        )
    });
    Ok(RestoredCheckpoint {
        seq: msg.header.seq,
        steps: msg.steps,
        stage,
        next_refs_seq: msg.next_refs_seq,
        last: (msg.last_v_mps, msg.last_w_radps),
        initial,
        controller,
    })
}
