//! `ControlCheckpoint`: control's state after a step, and back.

use glam::DVec3;
use trifocal_msgs::{self as msgs, CONTROLLER_WORDS, Header, Message, checkpoint_stage};
use trifocal_pipeline::control_stage::{
    CONTROLLER_STATE_WORDS, CheckpointStage, StageCheckpoint, StepPhase, Telemetry,
};
use trifocal_pipeline::frame::ViewSet;

use super::tensor::write_view;
use super::{ConvertError, check_len, count_u32, phase_code};

const _: () = assert!(CONTROLLER_STATE_WORDS <= CONTROLLER_WORDS);

/// A control stage's checkpoint after `steps` steps, the last one's telemetry and phase
/// with it, into a message.
pub fn checkpoint_to_msg(
    cp: &StageCheckpoint<'_>,
    steps: u64,
    (telemetry, phase): (&Telemetry, StepPhase),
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
    out.t_s = telemetry.t_s;
    out.xi1 = telemetry.xi1;
    out.xi2 = telemetry.xi2;
    out.xi1d = telemetry.xi1d;
    out.xi2d = telemetry.xi2d;
    out.psi_rad = telemetry.psi;
    out.features_used = count_u32(telemetry.features_used);
    out.phase = phase_code(phase);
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
    /// The frame of the last step taken, and its capture stamp.
    pub seq: u64,
    pub capture_ns: u64,
    pub steps: u64,
    pub stage: CheckpointStage,
    pub next_refs_seq: u64,
    pub last: (f64, f64),
    pub initial: Option<ViewSet>,
    pub controller: Option<[f64; CONTROLLER_STATE_WORDS]>,
    /// The checkpointed step's telemetry, as sent.
    pub telemetry: msgs::Telemetry,
}

impl RestoredCheckpoint {
    /// The checkpointed step's command (`seq`, `capture_ns` and source of `header`).
    pub fn command(&self, header: Header, out: &mut msgs::VelocityCommand) {
        out.header = header;
        (out.v_mps, out.w_radps) = self.last;
    }

    /// The checkpointed step's telemetry, under `header`.
    pub fn telemetry(&self, header: Header, out: &mut msgs::Telemetry) {
        *out = self.telemetry;
        out.header = header;
    }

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
    let mut telemetry = msgs::Telemetry::zeroed();
    telemetry.t_s = msg.t_s;
    telemetry.xi1 = msg.xi1;
    telemetry.xi2 = msg.xi2;
    telemetry.xi1d = msg.xi1d;
    telemetry.xi2d = msg.xi2d;
    telemetry.psi_rad = msg.psi_rad;
    telemetry.features_used = msg.features_used;
    telemetry.phase = msg.phase;
    // Checked as the launcher will read it.
    super::telemetry_from_msg(&telemetry)?;
    Ok(RestoredCheckpoint {
        telemetry,
        seq: msg.header.seq,
        capture_ns: msg.header.capture_ns,
        steps: msg.steps,
        stage,
        next_refs_seq: msg.next_refs_seq,
        last: (msg.last_v_mps, msg.last_w_radps),
        initial,
        controller,
    })
}
