//! `Telemetry`: control's record of every step.

use trifocal_msgs::{self as msgs, Header, phase};
use trifocal_pipeline::control_stage::{StepPhase, Telemetry};

use super::{ConvertError, count_u32, wire_codes};

wire_codes!(
    /// The [`phase`] code of a step phase.
    phase_code,
    /// The step phase of a [`phase`] code.
    phase_from_code,
    StepPhase,
    ConvertError::UnknownPhase,
    {
        StepPhase::Still = phase::STILL,
        StepPhase::InitialMove = phase::INITIAL_MOVE,
        StepPhase::VirtualTarget = phase::VIRTUAL_TARGET,
        StepPhase::Rotate = phase::ROTATE,
        StepPhase::Track = phase::TRACK,
        StepPhase::Hold = phase::HOLD,
        StepPhase::Skipped = phase::SKIPPED,
        StepPhase::ApproachGo = phase::APPROACH_GO,
        StepPhase::ApproachTurn = phase::APPROACH_TURN,
    }
);

/// Control's telemetry and phase of one step into a `Telemetry` message.
pub fn telemetry_to_msg(
    telemetry: &Telemetry,
    step_phase: StepPhase,
    header: Header,
    out: &mut msgs::Telemetry,
) {
    out.header = header;
    out.t_s = telemetry.t_s;
    out.xi1 = telemetry.xi1;
    out.xi2 = telemetry.xi2;
    out.xi1d = telemetry.xi1d;
    out.xi2d = telemetry.xi2d;
    out.psi_rad = telemetry.psi;
    out.features_used = count_u32(telemetry.features_used);
    out.phase = phase_code(step_phase);
}

/// A `Telemetry` message back into control's telemetry and phase; an unknown phase code is an
/// error.
pub fn telemetry_from_msg(msg: &msgs::Telemetry) -> Result<(Telemetry, StepPhase), ConvertError> {
    let step_phase = phase_from_code(msg.phase)?;
    Ok((
        Telemetry {
            t_s: msg.t_s,
            xi1: msg.xi1,
            xi2: msg.xi2,
            xi1d: msg.xi1d,
            xi2d: msg.xi2d,
            psi: msg.psi_rad,
            features_used: msg.features_used as usize,
        },
        step_phase,
    ))
}
