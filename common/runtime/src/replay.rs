//! A recorded run (`run.mcap`) played again offline: the recorded frames, target view and
//! odometry go through the same tensor and control tasks the services run
//! ([`crate::task`]), in the order the recording stamps them, and what the tasks produce is
//! compared with what the services sent, message by message. A lockstep recording is
//! reproduced bit for bit; a realtime one given the same inputs in the same order (the
//! differences, if any, are counted per topic). The run's record (steps, final pose, images)
//! is assembled from the recorded messages, as the launcher assembled it live.
//!
//! No IPC here: only the tasks, the assembler and the file.

use std::collections::BTreeMap;

use hdrhistogram::Histogram;
use trifocal_msgs::{self as msgs, Message};
use trifocal_pipeline::runner::{Failure, Latency, latency_histogram, record_ns};
use trifocal_pipeline::scenario::Scenario;
use trifocal_record::{Payload, Recorded, RunLog};

use crate::assemble::{Assembled, Outcome, RunAssembler};
use crate::task::{ControlOutboxes, ControlTask, TaskError, TensorTask};

/// Where the replay starts: which recorded messages are inputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FromStage {
    /// Recorded frames (and target view, odometry) into the tensor task, its estimates into
    /// control: estimates, reference views, commands and telemetry are compared.
    #[default]
    Tensor,
    /// Recorded estimates (and frames, target view, odometry) into control: reference views,
    /// commands and telemetry are compared.
    Control,
}

/// One topic's comparison.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TopicComparison {
    pub topic: &'static str,
    /// Recorded messages of the topic that the replay could produce (those of the frames
    /// it played).
    pub recorded: u64,
    pub replayed: u64,
    /// Equal to the bit, the publish stamp aside (a wall-clock time).
    pub identical: u64,
    /// Present on both sides, different.
    pub differing: u64,
    /// Recorded, not replayed / replayed, not recorded.
    pub only_recorded: u64,
    pub only_replayed: u64,
    /// The first frame (or reference-view set) that differs, and how.
    pub first_difference: Option<String>,
}

impl TopicComparison {
    /// Every message on both sides, equal.
    pub fn is_identical(&self) -> bool {
        self.differing == 0 && self.only_recorded == 0 && self.only_replayed == 0
    }
}

/// What a replay found.
pub struct Replayed {
    /// The recorded run's latency, rebuilt from the publish stamps (see [`stamped_latency`]).
    pub latency: Latency,
    /// The run as the recorded messages tell it (steps.csv, plots, summary).
    pub assembled: Assembled,
    /// How the recorded run ended (`None`: it ran to its end, or the recording stops first).
    pub failure: Option<Failure>,
    /// The recording ends before the run did (cut short, or a run that was stopped).
    pub ended_early: bool,
    /// Per compared topic, in contract order.
    pub comparison: Vec<TopicComparison>,
    /// Frames played.
    pub frames: u64,
}

/// Why a recording cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(
        "the recording holds no {0}: nothing to replay from (was the run recorded with --record?)"
    )]
    Missing(&'static str),
    #[error("a stage of the replay: {0}")]
    Task(#[from] TaskError),
}

/// The outputs of the replayed tasks.
#[derive(Default)]
struct Outputs {
    estimates: Vec<msgs::TensorEstimate>,
    references: Vec<msgs::ReferenceViews>,
    commands: Vec<msgs::VelocityCommand>,
    telemetry: Vec<msgs::Telemetry>,
    failures: Vec<msgs::RunFailure>,
    checkpoints: Vec<msgs::ControlCheckpoint>,
}

/// Plays `log` (recorded with `scenario`) from `from`.
pub fn replay(log: &RunLog, scenario: &Scenario, from: FromStage) -> Result<Replayed, ReplayError> {
    // The order the services saw: by publish stamp; ties keep the file's order.
    let mut order: Vec<&Recorded> = log.messages.iter().collect();
    order.sort_by_key(|r| r.log_time_ns);
    let has = |topic: msgs::Topic| order.iter().any(|r| r.payload.topic() == topic);
    if !has(msgs::FeatureFrame::TOPIC) {
        return Err(ReplayError::Missing("feature frames"));
    }
    if from == FromStage::Control && !has(msgs::TensorEstimate::TOPIC) {
        return Err(ReplayError::Missing("tensor estimates"));
    }

    let mut tensor = match from {
        FromStage::Tensor => Some(TensorTask::new(scenario)?),
        FromStage::Control => None,
    };
    let mut control = ControlTask::new(scenario);
    let mut out = Outputs::default();
    // Frames by seq, until the tensor has estimated them.
    let mut frames: BTreeMap<u64, &msgs::FeatureFrame> = BTreeMap::new();
    // Reference views the replayed control announced, not yet given to the tensor task: the
    // tensor gets a set just before the first frame the recording shows it estimated with it
    // (in lockstep: the next frame; in realtime possibly later).
    let mut refs_given = 0;
    let mut played = 0;
    // The last frame whose estimate reached control: a cut recording holds some topics
    // further than others (the recorder drains topic by topic), and what lies past this
    // frame cannot have been replayed.
    let mut reached = None;
    for r in &order {
        match &r.payload {
            Payload::TargetView(m) => control.target_view(m)?,
            Payload::FeatureFrame(m) => {
                control.frame(m);
                frames.insert(m.header.seq, m);
                played += 1;
            }
            Payload::Odometry(m) => control.odometry(m),
            Payload::TensorEstimate(recorded) => {
                let estimate = match tensor.as_mut() {
                    None => **recorded,
                    Some(t) => {
                        let Some(frame) = frames.remove(&recorded.header.seq) else {
                            continue; // its frame is not in the recording (a cut start)
                        };
                        for refs in out.references[refs_given..]
                            .iter()
                            .filter(|v| v.refs_seq <= recorded.refs_seq)
                        {
                            t.references(refs)?;
                            refs_given += 1;
                        }
                        let before = out.estimates.len();
                        t.frame(frame, &mut out.estimates, &mut out.failures)?;
                        frames.retain(|&s, _| s > recorded.header.seq);
                        match out.estimates.get(before) {
                            Some(e) => *e,
                            None => continue,
                        }
                    }
                };
                reached = Some(estimate.header.seq);
                control.estimate(&estimate);
                while control.ready().is_some() {
                    let mut outboxes = ControlOutboxes {
                        references: &mut out.references,
                        commands: &mut out.commands,
                        telemetry: &mut out.telemetry,
                        failures: &mut out.failures,
                        checkpoints: &mut out.checkpoints,
                    };
                    if control.step(&mut outboxes)?.is_none() {
                        break;
                    }
                }
            }
            _ => {}
        }
    }

    let (mut assembled, failure, ended_early) = assemble(&order, scenario);
    let mut comparison = Vec::new();
    let cut = log.damage.is_some();
    // The frames the recorded run used: the launcher stops the services once the run has
    // ended, and a stage may have handled one frame more by then (its answer cut off).
    let last_used = assembled
        .steps
        .last()
        .map(|s| s.seq + u64::from(failure.is_some()));
    let reached = match (reached, last_used, ended_early) {
        (Some(r), Some(u), false) => r.min(u),
        (r, _, _) => r.unwrap_or(0),
    };
    let recorded_of = |topic: msgs::Topic| -> Vec<&Payload> {
        order
            .iter()
            .map(|r| &r.payload)
            .filter(|p| p.topic() == topic && p.header().seq <= reached)
            .collect()
    };
    if from == FromStage::Tensor {
        comparison.push(compare(
            recorded_of(msgs::TensorEstimate::TOPIC),
            &out.estimates,
            |m| m.header.seq,
            reached,
            cut,
        ));
    }
    comparison.push(compare(
        recorded_of(msgs::ReferenceViews::TOPIC),
        &out.references,
        |m| m.refs_seq,
        reached,
        cut,
    ));
    comparison.push(compare(
        recorded_of(msgs::VelocityCommand::TOPIC),
        &out.commands,
        |m| m.header.seq,
        reached,
        cut,
    ));
    comparison.push(compare(
        recorded_of(msgs::Telemetry::TOPIC),
        &out.telemetry,
        |m| m.header.seq,
        reached,
        cut,
    ));
    // Failures of the stages the replay ran (the camera's and the plant's are inputs).
    let replayed_sources = match from {
        FromStage::Tensor => [msgs::source::TENSOR, msgs::source::CONTROL].as_slice(),
        FromStage::Control => [msgs::source::CONTROL].as_slice(),
    };
    let recorded_failures: Vec<&Payload> = recorded_of(msgs::RunFailure::TOPIC)
        .into_iter()
        .filter(|p| replayed_sources.contains(&p.header().source))
        .collect();
    comparison.push(compare(
        recorded_failures,
        &out.failures,
        |m| m.header.seq,
        reached,
        cut,
    ));

    if ended_early {
        // No end in the recording: the robot was last seen where its last pose says.
        let last_pose = order.iter().rev().find_map(|r| match &r.payload {
            Payload::GroundTruthPose(m) => Some(crate::convert::pose_from_msg(m)),
            _ => None,
        });
        if let Some(p) = last_pose {
            assembled.final_pose = p;
        }
    }
    Ok(Replayed {
        latency: stamped_latency(&order),
        assembled,
        failure,
        ended_early,
        comparison,
        frames: played,
    })
}

/// The recorded messages of one topic against the replayed ones, matched by `key` (the frame,
/// or the reference-view set). Recorded messages of frames the replay never reached (after
/// the last estimate it played) are not counted against it.
fn compare<M: Message>(
    recorded: Vec<&Payload>,
    replayed: &[M],
    key: impl Fn(&M) -> u64,
    reached: u64,
    cut: bool,
) -> TopicComparison {
    let mut c = TopicComparison {
        topic: M::TOPIC.name,
        ..Default::default()
    };
    let decoded: Vec<M> = recorded
        .iter()
        .filter_map(|p| M::from_bytes(p.as_bytes()))
        .collect();
    let mut by_key: BTreeMap<u64, &M> = decoded.iter().map(|m| (key(m), m)).collect();
    // A cut file stops each topic at its own place: what the replay produced past the
    // topic's last recorded message was never in the file.
    let last = by_key.keys().next_back().copied();
    let replayed: Vec<&M> = replayed
        .iter()
        .filter(|m| m.header().seq <= reached)
        .filter(|m| !cut || last.is_some_and(|l| key(m) <= l))
        .collect();
    c.recorded = by_key.len() as u64;
    c.replayed = replayed.len() as u64;
    for m in replayed {
        let k = key(m);
        match by_key.remove(&k) {
            None => {
                c.only_replayed += 1;
                c.first_difference
                    .get_or_insert_with(|| format!("{k}: replayed, not in the recording"));
            }
            Some(rec) => {
                let mut rec = *rec;
                rec.header_mut().publish_ns = m.header().publish_ns;
                if rec.as_bytes() == m.as_bytes() {
                    c.identical += 1;
                } else {
                    c.differing += 1;
                    c.first_difference
                        .get_or_insert_with(|| format!("{k}: {}", differing_bytes(&rec, m)));
                }
            }
        }
    }
    c.only_recorded = by_key.len() as u64;
    if let Some(k) = by_key.keys().next() {
        c.first_difference
            .get_or_insert_with(|| format!("{k}: recorded, not replayed"));
    }
    c
}

/// Where two messages differ, in words (the byte range; CONTRACT.md's offsets name the field).
fn differing_bytes<M: Message>(a: &M, b: &M) -> String {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    let first = a.iter().zip(b).position(|(x, y)| x != y).unwrap_or(0);
    let last = a.iter().zip(b).rposition(|(x, y)| x != y).unwrap_or(first);
    format!("bytes {first}..={last} of {} differ", a.len())
}

/// The recorded run's latency from its stamps alone: per frame, the camera from the exposure
/// to the frame sent, the tensor from the frame sent to its estimate sent, control from the
/// estimate sent to the command sent (each stage's span includes the hop to it), and end to end
/// from the exposure to the command sent (the plant's receive, which the live figure ends at, is
/// not recorded: one hop less).
pub fn stamped_latency(order: &[&Recorded]) -> Latency {
    let mut frames: BTreeMap<u64, u64> = BTreeMap::new();
    let mut estimates: BTreeMap<u64, u64> = BTreeMap::new();
    let mut latency = Latency::new();
    let mut stages: [(&str, Histogram<u64>); 3] =
        ["camera", "tensor", "control"].map(|n| (n, latency_histogram()));
    let span = |h: &mut Histogram<u64>, from: u64, to: u64| {
        if from != 0 && to >= from {
            record_ns(h, to - from);
        }
    };
    for r in order {
        let h = r.payload.header();
        match &r.payload {
            Payload::FeatureFrame(_) => {
                span(&mut stages[0].1, h.capture_ns, h.publish_ns);
                frames.insert(h.seq, h.publish_ns);
            }
            Payload::TensorEstimate(_) => {
                if let Some(&sent) = frames.get(&h.seq) {
                    span(&mut stages[1].1, sent, h.publish_ns);
                }
                estimates.insert(h.seq, h.publish_ns);
            }
            Payload::VelocityCommand(_) => {
                if let Some(&sent) = estimates.get(&h.seq) {
                    span(&mut stages[2].1, sent, h.publish_ns);
                }
                span(&mut latency.end_to_end, h.capture_ns, h.publish_ns);
            }
            _ => {}
        }
    }
    latency.stages = stages
        .into_iter()
        .filter(|(_, h)| !h.is_empty())
        .map(|(n, h)| (n.to_owned(), h))
        .collect();
    latency
}

/// The run as the recorded messages tell it, as the launcher assembled it live.
fn assemble(order: &[&Recorded], scenario: &Scenario) -> (Assembled, Option<Failure>, bool) {
    let mut run = RunAssembler::new(scenario);
    let mut outcome = None;
    for r in order {
        match &r.payload {
            Payload::RunFailure(m) => run.failure(m),
            Payload::Telemetry(m) => run.telemetry(m),
            Payload::VelocityCommand(m) => run.command(m),
            Payload::GroundTruthPose(m) => run.pose(m),
            Payload::ReferenceViews(m) => run.reference_views(m),
            Payload::TargetView(m) => run.target_view(m),
            Payload::FeatureFrame(m) => run.frame(m),
            Payload::TensorEstimate(m) => run.estimate(m),
            Payload::Odometry(_) | Payload::RunControl(_) | Payload::ControlCheckpoint(_) => {
                continue;
            }
        }
        if let Some(o) = run.advance() {
            outcome = Some(o);
            break;
        }
    }
    let (failure, ended_early) = match outcome {
        None => (None, true),
        Some(Outcome::Finished(f)) => (f, false),
        Some(Outcome::CannotStart(e)) => (Some(Failure::Control(e.to_string())), false),
        Some(Outcome::Stalled { detail, .. }) => (Some(Failure::Control(detail)), false),
        Some(Outcome::Malformed(m)) => (
            Some(Failure::Control(format!("a malformed message: {m}"))),
            false,
        ),
    };
    (run.finish(), failure, ended_early)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(seq: u64, capture_ns: u64, publish_ns: u64) -> msgs::Header {
        let mut h = msgs::Header::new(seq, capture_ns, 0);
        h.publish_ns = publish_ns;
        h
    }

    #[test]
    fn the_latency_is_rebuilt_from_the_recorded_stamps() {
        // Frame n exposed at 1 ms n, sent 40 us later; its estimate 100 us after that, its
        // command 60 us after the estimate: end to end 200 us.
        let mut recorded = Vec::new();
        for n in 0..10u64 {
            let capture = 1_000_000 * (n + 1);
            let mut f = msgs::FeatureFrame::zeroed();
            f.header = header(n, capture, capture + 40_000);
            let mut e = msgs::TensorEstimate::zeroed();
            e.header = header(n, capture, capture + 140_000);
            let mut c = msgs::VelocityCommand::zeroed();
            c.header = header(n, capture, capture + 200_000);
            for payload in [
                Payload::FeatureFrame(Box::new(f)),
                Payload::TensorEstimate(Box::new(e)),
                Payload::VelocityCommand(c),
            ] {
                recorded.push(Recorded {
                    log_time_ns: payload.header().publish_ns,
                    payload,
                });
            }
        }
        let order: Vec<&Recorded> = recorded.iter().collect();
        let l = stamped_latency(&order);
        let near = |h: &Histogram<u64>, us: u64| {
            assert_eq!(h.len(), 10);
            let p50 = h.value_at_quantile(0.5);
            assert!(p50.abs_diff(us * 1000) <= us, "{p50} ns for {us} us");
        };
        near(&l.end_to_end, 200);
        let stage = |name: &str| &l.stages.iter().find(|(n, _)| n == name).unwrap().1;
        near(stage("camera"), 40);
        near(stage("tensor"), 100);
        near(stage("control"), 60);
    }
}
