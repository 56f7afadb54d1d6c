//! Round trips of every conversion (bit for bit), skipping and counting of unusable features,
//! errors for unknown codes and over-long lists, and no heap allocation in the per-frame
//! conversions.

use glam::{DVec2, DVec3};
use trifocal_geometry::estimate::{EstimationError, View};
use trifocal_geometry::synthetic::SeededRng;
use trifocal_geometry::tensor::{Element, PlanarPose, TrifocalTensor};
use trifocal_msgs::{self as msgs, Header, Message, feature_flags, tensor_status};
use trifocal_pipeline::control_stage::{StepPhase, Telemetry};
use trifocal_pipeline::frame::{
    self as pipeline, Feature, Recovered, ReferenceKind, TensorOutput, TensorStageError,
    VelocityCommand, ViewSet,
};
use trifocal_pipeline::runner::{Failure, RunError};
use trifocal_runtime::convert::*;

// ---- allocation counting (per thread, so parallel tests do not disturb each other) ----------

#[global_allocator]
static GLOBAL: alloc_count::CountingAllocator = alloc_count::CountingAllocator;

use alloc_count::allocations_during;

// ---- helpers ---------------------------------------------------------------------------------

const HEADER: Header = Header {
    seq: 0,
    capture_ns: 123_456_789,
    publish_ns: 0,
    source: msgs::source::TENSOR,
    _pad: 0,
};

fn bits2(v: DVec2) -> [u64; 2] {
    v.to_array().map(f64::to_bits)
}

fn bits3(v: DVec3) -> [u64; 3] {
    v.to_array().map(f64::to_bits)
}

fn tensor_bits(t: &TrifocalTensor) -> [u64; 27] {
    t.to_flat().map(f64::to_bits)
}

/// A value with awkward bits: subnormals, negative zero, huge and tiny magnitudes.
fn any_f64(rng: &mut SeededRng) -> f64 {
    match rng.below(8) {
        0 => f64::MIN_POSITIVE / 3.0,
        1 => -0.0,
        2 => rng.range(-1e300, 1e300),
        3 => rng.range(-1e-300, 1e-300),
        _ => rng.normal(),
    }
}

fn unit(rng: &mut SeededRng) -> DVec3 {
    loop {
        let v = DVec3::new(rng.normal(), rng.normal(), rng.normal());
        if v.length() > 1e-3 {
            return v.normalize();
        }
    }
}

fn random_frame(rng: &mut SeededRng, n: usize) -> pipeline::FeatureFrame {
    let mut frame = pipeline::FeatureFrame::new(rng.below(1 << 40) as u64, rng.range(0.0, 1e4));
    for id in 0..n {
        let f = Feature {
            track_id: (id * 7 + rng.below(5)) as u32,
            pixel: DVec2::new(any_f64(rng), rng.range(-1e3, 1e3)),
            bearing: unit(rng) * rng.range(0.5, 2.0),
        };
        assert!(frame.push(f));
    }
    frame
}

fn assert_frames_bitwise_eq(a: &pipeline::FeatureFrame, b: &pipeline::FeatureFrame) {
    assert_eq!(a.seq, b.seq);
    assert_eq!(a.time_s.to_bits(), b.time_s.to_bits());
    assert_eq!(a.len(), b.len());
    for (x, y) in a.features().iter().zip(b.features()) {
        assert_eq!(x.track_id, y.track_id);
        assert_eq!(bits2(x.pixel), bits2(y.pixel));
        assert_eq!(bits3(x.bearing), bits3(y.bearing));
    }
}

fn assert_views_bitwise_eq(a: &ViewSet, b: &ViewSet) {
    assert_eq!(a.len(), b.len());
    for ((ia, ba), (ib, bb)) in a.iter().zip(b.iter()) {
        assert_eq!(ia, ib);
        assert_eq!(bits3(ba), bits3(bb), "bearing of id {ia}");
    }
}

fn random_view(rng: &mut SeededRng, n: usize) -> ViewSet {
    let pairs: Vec<_> = (0..n)
        .map(|_| (rng.below(10_000) as u32, unit(rng) * rng.range(0.1, 10.0)))
        .collect();
    ViewSet::from_pairs(pairs)
}

fn random_output(rng: &mut SeededRng, kind: ReferenceKind) -> TensorOutput {
    let mut flat = [0.0; 27];
    flat.iter_mut().for_each(|v| *v = any_f64(rng));
    TensorOutput {
        frame_seq: rng.below(1 << 30) as u64,
        frame_time_s: rng.range(0.0, 100.0),
        refs_seq: 1 + rng.below(5) as u64,
        kind,
        tensor: TrifocalTensor::from_flat(&flat),
        matched: rng.below(257),
        used: rng.below(257),
        rejected: rng.below(257),
        singular_ratio: any_f64(rng),
        rms_residual: any_f64(rng),
    }
}

fn boxed<T: Message>() -> Box<T> {
    Box::new(T::zeroed())
}

// ---- FeatureFrame ----------------------------------------------------------------------------

#[test]
fn frame_round_trips_bitwise() {
    let mut rng = SeededRng::new(1);
    let mut msg = boxed::<msgs::FeatureFrame>();
    let mut back = pipeline::FeatureFrame::new(99, 99.0);
    for n in [0, 1, 17, 255, 256] {
        let frame = random_frame(&mut rng, n);
        frame_to_msg(&frame, HEADER, &mut msg);
        assert_eq!(msg.header.seq, frame.seq);
        assert_eq!(msg.header.capture_ns, HEADER.capture_ns);
        assert_eq!(msg.header.source, HEADER.source);
        assert_eq!(msg.len as usize, n);
        assert!(
            msg.features()
                .iter()
                .all(|f| f.flags == feature_flags::VALID)
        );
        assert!(
            msg.features[n..]
                .iter()
                .all(|f| *f == msgs::Feature::default())
        );
        let counts = frame_from_msg(&msg, &mut back).unwrap();
        assert_eq!(
            counts,
            FrameCounts {
                kept: n,
                ..Default::default()
            }
        );
        assert_frames_bitwise_eq(&frame, &back);
        // And message -> plain -> message is byte-identical.
        let mut again = boxed::<msgs::FeatureFrame>();
        frame_to_msg(&back, HEADER, &mut again);
        assert_eq!(msg.as_bytes(), again.as_bytes());
    }
}

#[test]
fn frame_to_msg_zeroes_a_stale_tail() {
    let mut rng = SeededRng::new(2);
    let mut msg = boxed::<msgs::FeatureFrame>();
    frame_to_msg(&random_frame(&mut rng, 200), HEADER, &mut msg);
    frame_to_msg(&random_frame(&mut rng, 3), HEADER, &mut msg);
    assert_eq!(msg.len, 3);
    assert!(
        msg.features[3..]
            .iter()
            .all(|f| *f == msgs::Feature::default())
    );
}

#[test]
fn unusable_features_are_skipped_and_counted() {
    let mut msg = boxed::<msgs::FeatureFrame>();
    msg.header.seq = 7;
    msg.time_s = 0.7;
    let good = |id| msgs::Feature::new(id, [1.0, 2.0], [0.0, 1.0, 0.0]);
    msg.push(good(0));
    msg.push(msgs::Feature::new(1, [1.0, 2.0], [f64::NAN, 1.0, 0.0]));
    msg.push(msgs::Feature::new(2, [1.0, 2.0], [0.0, 0.0, 0.0]));
    msg.push(msgs::Feature::new(3, [1.0, 2.0], [0.0, f64::INFINITY, 0.0]));
    msg.push(msgs::Feature {
        flags: 0,
        ..good(4)
    });
    msg.push(msgs::Feature {
        flags: feature_flags::VALID | 0b100,
        ..good(5)
    });
    // Pixels are informative: a non-finite pixel with a good bearing is kept.
    msg.push(msgs::Feature::new(6, [f64::NAN, 2.0], [0.6, 0.8, 0.0]));
    msg.push(good(7));
    let mut out = pipeline::FeatureFrame::new(0, 0.0);
    let counts = frame_from_msg(&msg, &mut out).unwrap();
    assert_eq!(
        counts,
        FrameCounts {
            kept: 3,
            invalid_flags: 2,
            bad_bearing: 3,
        }
    );
    assert_eq!(counts.skipped(), 5);
    assert_eq!(out.seq, 7);
    assert_eq!(out.time_s, 0.7);
    let ids: Vec<u32> = out.features().iter().map(|f| f.track_id).collect();
    assert_eq!(ids, [0, 6, 7]);

    // The same rules for the target view.
    let mut view = boxed::<msgs::TargetView>();
    for f in msg.features() {
        view.push(*f);
    }
    let mut set = ViewSet::default();
    assert_eq!(target_view_from_msg(&view, &mut set).unwrap(), counts);
    let ids: Vec<u32> = set.iter().map(|(id, _)| id).collect();
    assert_eq!(ids, [0, 6, 7]);
}

#[test]
fn len_above_capacity_is_an_error_and_leaves_an_invalid_frame() {
    let mut rng = SeededRng::new(3);
    let mut msg = boxed::<msgs::FeatureFrame>();
    frame_to_msg(&random_frame(&mut rng, 10), HEADER, &mut msg);
    msg.len = MAX_FEATURES as u32 + 1;
    let mut out = random_frame(&mut rng, 4);
    assert_eq!(
        frame_from_msg(&msg, &mut out),
        Err(ConvertError::LenTooLarge {
            field: "len",
            len: 257
        })
    );
    // Nothing of the previous frame is left: the frame of this seq, empty (invalid).
    assert_eq!((out.seq, out.time_s), (msg.header.seq, msg.time_s));
    assert!(out.features().is_empty());

    let mut view = boxed::<msgs::TargetView>();
    view.len = u32::MAX;
    assert!(matches!(
        target_view_from_msg(&view, &mut ViewSet::default()),
        Err(ConvertError::LenTooLarge { .. })
    ));

    let too_many = vec![Feature::default(); MAX_FEATURES + 1];
    assert_eq!(
        target_view_to_msg(&too_many, HEADER, &mut view),
        Err(ConvertError::TooMany { len: 257 })
    );
}

// ---- TargetView ------------------------------------------------------------------------------

#[test]
fn target_view_matches_the_in_process_view_set() {
    let mut rng = SeededRng::new(4);
    let mut msg = boxed::<msgs::TargetView>();
    for n in [0, 12, 256] {
        let frame = random_frame(&mut rng, n);
        target_view_to_msg(frame.features(), HEADER, &mut msg).unwrap();
        assert_eq!(msg.header, HEADER);
        assert_eq!(msg.len as usize, n);
        let mut set = ViewSet::default();
        let counts = target_view_from_msg(&msg, &mut set).unwrap();
        assert_eq!(counts.kept, n);
        // Control builds its target ViewSet from the camera's frame in process.
        assert_views_bitwise_eq(&ViewSet::from_frame(&frame), &set);
        for (f, m) in frame.features().iter().zip(msg.features()) {
            assert_eq!(bits2(f.pixel), m.pixel.map(f64::to_bits));
            assert_eq!(bits3(f.bearing), m.bearing.map(f64::to_bits));
        }
    }
}

// ---- ReferenceViews --------------------------------------------------------------------------

fn random_refs(rng: &mut SeededRng, kind: ReferenceKind) -> pipeline::ReferenceViews {
    let n = 1 + rng.below(256);
    pipeline::ReferenceViews {
        seq: 1 + rng.below(10) as u64,
        kind,
        target: random_view(rng, n),
        initial: random_view(rng, 256),
        normaliser: match kind {
            ReferenceKind::Real => None,
            ReferenceKind::Virtual if rng.below(2) == 0 => Some(Element::T313),
            ReferenceKind::Virtual => Some(Element::T323),
        },
        tz_norm: any_f64(rng),
        recovered: (kind == ReferenceKind::Virtual).then(|| Recovered {
            // Never 0: 0 marks "none" in the message.
            alpha: 0.01 + rng.uniform(),
            phi1: any_f64(rng),
            phi2_0: any_f64(rng),
        }),
    }
}

#[test]
fn references_round_trip() {
    let mut rng = SeededRng::new(5);
    let mut msg = boxed::<msgs::ReferenceViews>();
    for kind in [
        ReferenceKind::Real,
        ReferenceKind::Virtual,
        ReferenceKind::Virtual,
    ] {
        let refs = random_refs(&mut rng, kind);
        references_to_msg(&refs, HEADER, &mut msg).unwrap();
        assert_eq!(msg.header, HEADER);
        assert_eq!(msg.refs_seq, refs.seq);
        assert_eq!(msg.kind, kind_code(kind));
        assert_eq!(msg.normaliser, normaliser_code(refs.normaliser).unwrap());
        assert_eq!(msg.tz_norm.to_bits(), refs.tz_norm.to_bits());
        // The message carries the view sets' bearings bit for bit.
        assert_eq!(msg.target_len as usize, refs.target.len());
        for ((id, b), m) in refs.target.iter().zip(msg.target()) {
            assert_eq!((id, bits3(b)), (m.track_id, m.bearing.map(f64::to_bits)));
        }
        for ((id, b), m) in refs.initial.iter().zip(msg.initial()) {
            assert_eq!((id, bits3(b)), (m.track_id, m.bearing.map(f64::to_bits)));
        }
        let mut back = random_refs(&mut rng, ReferenceKind::Real);
        references_from_msg(&msg, &mut back).unwrap();
        assert_eq!(back.seq, refs.seq);
        assert_eq!(back.kind, refs.kind);
        assert_eq!(back.normaliser, refs.normaliser);
        assert_eq!(back.tz_norm.to_bits(), refs.tz_norm.to_bits());
        assert_eq!(back.target.len(), refs.target.len());
        assert_eq!(back.initial.len(), refs.initial.len());
        for (a, b) in [(&refs.target, &back.target), (&refs.initial, &back.initial)] {
            for ((ia, ba), (ib, bb)) in a.iter().zip(b.iter()) {
                assert_eq!((ia, bits3(ba)), (ib, bits3(bb)));
            }
        }
    }
}

/// Reference views cross a process boundary bit for bit: normalising an already-unit bearing
/// again would change the last bit of about a third of them, and the multi-process run must
/// reproduce the in-process one exactly.
#[test]
fn renormalisation_is_bit_exact() {
    let mut rng = SeededRng::new(6);
    let mut changed = 0;
    let mut msg = boxed::<msgs::ReferenceViews>();
    let mut back = random_refs(&mut rng, ReferenceKind::Real);
    for _ in 0..20 {
        let refs = random_refs(&mut rng, ReferenceKind::Virtual);
        references_to_msg(&refs, HEADER, &mut msg).unwrap();
        references_from_msg(&msg, &mut back).unwrap();
        for (a, b) in [(&refs.target, &back.target), (&refs.initial, &back.initial)] {
            changed += a
                .iter()
                .zip(b.iter())
                .filter(|((_, x), (_, y))| bits3(*x) != bits3(*y))
                .count();
        }
    }
    assert_eq!(
        changed, 0,
        "{changed} bearings changed bits in a round trip"
    );
}

#[test]
fn unknown_reference_codes_are_errors() {
    let mut rng = SeededRng::new(7);
    let refs = random_refs(&mut rng, ReferenceKind::Virtual);
    let mut msg = boxed::<msgs::ReferenceViews>();
    references_to_msg(&refs, HEADER, &mut msg).unwrap();
    let mut out = random_refs(&mut rng, ReferenceKind::Real);
    let before = out.clone();

    let mut bad = msg.clone();
    bad.kind = 2;
    assert_eq!(
        references_from_msg(&bad, &mut out),
        Err(ConvertError::UnknownKind(2))
    );
    let mut bad = msg.clone();
    bad.normaliser = 333;
    assert_eq!(
        references_from_msg(&bad, &mut out),
        Err(ConvertError::UnknownNormaliser(333))
    );
    let mut bad = msg.clone();
    bad.target_len = 300;
    assert_eq!(
        references_from_msg(&bad, &mut out),
        Err(ConvertError::LenTooLarge {
            field: "target_len",
            len: 300
        })
    );
    let mut bad = msg.clone();
    bad.initial_len = 257;
    assert!(matches!(
        references_from_msg(&bad, &mut out),
        Err(ConvertError::LenTooLarge {
            field: "initial_len",
            ..
        })
    ));
    assert_eq!(out, before, "a failed conversion leaves the output alone");

    let odd = pipeline::ReferenceViews {
        normaliser: Some(Element::paper(3, 3, 2)),
        ..refs
    };
    assert_eq!(
        references_to_msg(&odd, HEADER, &mut msg),
        Err(ConvertError::UnsupportedNormaliser(Element::paper(3, 3, 2)))
    );
    assert_eq!(kind_from_code(7), Err(ConvertError::UnknownKind(7)));
    assert_eq!(
        normaliser_from_code(1),
        Err(ConvertError::UnknownNormaliser(1))
    );
}

// ---- TensorEstimate --------------------------------------------------------------------------

fn assert_outputs_bitwise_eq(a: &TensorOutput, b: &TensorOutput) {
    assert_eq!(a.frame_seq, b.frame_seq);
    assert_eq!(a.frame_time_s.to_bits(), b.frame_time_s.to_bits());
    assert_eq!(a.refs_seq, b.refs_seq);
    assert_eq!(a.kind, b.kind);
    assert_eq!(tensor_bits(&a.tensor), tensor_bits(&b.tensor));
    assert_eq!(
        (a.matched, a.used, a.rejected),
        (b.matched, b.used, b.rejected)
    );
    assert_eq!(a.singular_ratio.to_bits(), b.singular_ratio.to_bits());
    assert_eq!(a.rms_residual.to_bits(), b.rms_residual.to_bits());
}

#[test]
fn estimates_round_trip() {
    let mut rng = SeededRng::new(8);
    let mut msg = boxed::<msgs::TensorEstimate>();
    for kind in [ReferenceKind::Real, ReferenceKind::Virtual] {
        for _ in 0..10 {
            let o = random_output(&mut rng, kind);
            estimate_to_msg(&Ok(Some(o)), None, HEADER, &mut msg);
            assert!(msg.is_ok());
            assert_eq!(msg.header.seq, o.frame_seq);
            assert_eq!(msg.header.capture_ns, HEADER.capture_ns);
            assert_eq!(msg.t(2, 2, 1).to_bits(), o.tensor.t332().to_bits());
            let back = estimate_from_msg(&msg, o.frame_time_s).unwrap().unwrap();
            assert_outputs_bitwise_eq(&o, &back);
        }
    }
    estimate_to_msg(
        &Ok(None),
        Some((3, ReferenceKind::Virtual)),
        HEADER,
        &mut msg,
    );
    assert_eq!(msg.status, tensor_status::NO_REFERENCES);
    assert_eq!((msg.refs_seq, msg.kind), (0, msgs::reference_kind::REAL));
    assert!(msg.tensor.iter().all(|v| v.to_bits() == 0));
    assert_eq!(estimate_from_msg(&msg, 0.0), Ok(None));
}

#[test]
fn stage_errors_map_to_the_documented_status_codes() {
    let est = |source| TensorStageError::Estimation {
        frame_seq: 5,
        source,
    };
    let cases = [
        (
            est(EstimationError::TooFewTriplets {
                got: 2,
                need: 5,
                unknowns: 20,
            }),
            3,
        ),
        (
            est(EstimationError::TooManyTriplets {
                got: 1000,
                capacity: 512,
            }),
            4,
        ),
        (
            est(EstimationError::InvalidBearing {
                index: 3,
                view: View::C2,
            }),
            5,
        ),
        (
            est(EstimationError::NoConsensus {
                inliers: 4,
                need: 5,
            }),
            6,
        ),
        (
            est(EstimationError::Degenerate {
                got: 9,
                distinct: 2,
                need: 5,
            }),
            7,
        ),
        (
            TensorStageError::Normalisation {
                frame_seq: 5,
                element: Element::T313,
            },
            8,
        ),
    ];
    let mut msg = boxed::<msgs::TensorEstimate>();
    for (e, code) in cases {
        assert_eq!(stage_error_status(&e), code);
        let header = Header { seq: 5, ..HEADER };
        estimate_to_msg(&Err(e), Some((2, ReferenceKind::Virtual)), header, &mut msg);
        assert_eq!(msg.status, code);
        assert_eq!(msg.header, header);
        assert_eq!((msg.refs_seq, msg.kind), (2, msgs::reference_kind::VIRTUAL));
        assert!(msg.tensor.iter().all(|v| v.to_bits() == 0));
        assert_eq!(estimate_from_msg(&msg, 0.0), Err(StatusCode(code)));
    }

    estimate_status_to_msg(tensor_status::INVALID_FRAME, None, 4, HEADER, &mut msg);
    assert_eq!(
        (msg.status, msg.rejected),
        (tensor_status::INVALID_FRAME, 4)
    );
    let err = estimate_from_msg(&msg, 0.0).unwrap_err();
    assert_eq!(err, StatusCode(tensor_status::INVALID_FRAME));
    assert_eq!(err.name(), "invalid-frame");
    assert_eq!(err.to_string(), "tensor estimate status 2 (invalid-frame)");

    // An unknown status passes through; an OK estimate of an unknown kind is INTERNAL.
    msg.status = 42;
    assert_eq!(estimate_from_msg(&msg, 0.0), Err(StatusCode(42)));
    msg.status = tensor_status::OK;
    msg.kind = 9;
    assert_eq!(
        estimate_from_msg(&msg, 0.0),
        Err(StatusCode(tensor_status::INTERNAL))
    );
}

// ---- VelocityCommand, Odometry, GroundTruthPose, Telemetry ----------------------------------

#[test]
fn small_messages_round_trip_bitwise() {
    let mut rng = SeededRng::new(9);
    let nan_payload = f64::from_bits(0x7ff8_dead_beef_0001);
    let mut cmd_msg = boxed::<msgs::VelocityCommand>();
    let mut odo_msg = boxed::<msgs::Odometry>();
    let mut pose_msg = boxed::<msgs::GroundTruthPose>();
    let mut tel_msg = boxed::<msgs::Telemetry>();
    for round in 0..50 {
        let x = |rng: &mut SeededRng| {
            if round == 0 {
                nan_payload
            } else {
                any_f64(rng)
            }
        };
        let cmd = VelocityCommand {
            frame_seq: rng.below(1 << 20) as u64,
            v: x(&mut rng),
            w: x(&mut rng),
        };
        command_to_msg(&cmd, HEADER, &mut cmd_msg);
        assert_eq!(cmd_msg.header.seq, cmd.frame_seq);
        let back = command_from_msg(&cmd_msg);
        assert_eq!(back.frame_seq, cmd.frame_seq);
        assert_eq!(
            (back.v.to_bits(), back.w.to_bits()),
            (cmd.v.to_bits(), cmd.w.to_bits())
        );

        let odo = OdometryReading {
            distance_m: x(&mut rng),
            v_mps: x(&mut rng),
            w_radps: x(&mut rng),
            heading_rad: x(&mut rng),
        };
        odometry_to_msg(&odo, HEADER, &mut odo_msg);
        assert_eq!(odo_msg.header, HEADER);
        let back = odometry_from_msg(&odo_msg);
        assert_eq!(
            [back.distance_m, back.v_mps, back.w_radps, back.heading_rad].map(f64::to_bits),
            [odo.distance_m, odo.v_mps, odo.w_radps, odo.heading_rad].map(f64::to_bits)
        );

        let pose = PlanarPose::new(x(&mut rng), x(&mut rng), x(&mut rng));
        pose_to_msg(&pose, &cmd, HEADER, &mut pose_msg);
        assert_eq!(pose_msg.header, HEADER);
        assert_eq!(
            [pose_msg.v_mps, pose_msg.w_radps].map(f64::to_bits),
            [cmd.v, cmd.w].map(f64::to_bits)
        );
        let back = pose_from_msg(&pose_msg);
        assert_eq!(
            [back.x, back.y, back.phi].map(f64::to_bits),
            [pose.x, pose.y, pose.phi].map(f64::to_bits)
        );

        let tel = Telemetry {
            t_s: if round % 3 == 0 {
                f64::NAN
            } else {
                x(&mut rng)
            },
            xi1: x(&mut rng),
            xi2: x(&mut rng),
            xi1d: x(&mut rng),
            xi2d: x(&mut rng),
            psi: x(&mut rng),
            features_used: rng.below(257),
        };
        let phases = [
            StepPhase::InitialMove,
            StepPhase::VirtualTarget,
            StepPhase::Rotate,
            StepPhase::Track,
            StepPhase::Hold,
            StepPhase::Skipped,
            StepPhase::ApproachGo,
            StepPhase::ApproachTurn,
        ];
        let step_phase = phases[round % phases.len()];
        telemetry_to_msg(&tel, step_phase, HEADER, &mut tel_msg);
        assert_eq!(tel_msg.header, HEADER);
        assert_eq!(msgs::phase::label(tel_msg.phase), Some(step_phase.label()));
        let (back, back_phase) = telemetry_from_msg(&tel_msg).unwrap();
        assert_eq!(back_phase, step_phase);
        assert_eq!(back.features_used, tel.features_used);
        let f = |t: &Telemetry| [t.t_s, t.xi1, t.xi2, t.xi1d, t.xi2d, t.psi].map(f64::to_bits);
        assert_eq!(f(&back), f(&tel));

        // Message -> plain -> message is byte-identical too.
        let mut again = boxed::<msgs::Telemetry>();
        telemetry_to_msg(&back, back_phase, HEADER, &mut again);
        assert_eq!(tel_msg.as_bytes(), again.as_bytes());
    }
}

#[test]
fn unknown_phase_is_an_error() {
    let mut msg = boxed::<msgs::Telemetry>();
    msg.phase = 9;
    assert_eq!(telemetry_from_msg(&msg), Err(ConvertError::UnknownPhase(9)));
    assert_eq!(
        phase_from_code(u32::MAX),
        Err(ConvertError::UnknownPhase(u32::MAX))
    );
}

// ---- no heap allocation ----------------------------------------------------------------------

#[test]
fn per_frame_conversions_do_not_allocate() {
    let mut rng = SeededRng::new(10);
    let frame = random_frame(&mut rng, 256);
    let mut frame_back = pipeline::FeatureFrame::new(0, 0.0);
    let output = random_output(&mut rng, ReferenceKind::Virtual);
    let ok = Ok(Some(output));
    let none = Ok(None);
    let err = Err(TensorStageError::Normalisation {
        frame_seq: 1,
        element: Element::T323,
    });
    let cmd = VelocityCommand {
        frame_seq: 3,
        v: 0.1,
        w: -0.2,
    };
    let tel = Telemetry {
        t_s: 1.0,
        xi1: 2.0,
        xi2: 3.0,
        xi1d: 4.0,
        xi2d: 5.0,
        psi: 6.0,
        features_used: 30,
    };
    let pose = PlanarPose::new(1.0, 2.0, 3.0);
    let odo = OdometryReading {
        distance_m: 1.0,
        v_mps: 0.5,
        w_radps: 0.1,
        heading_rad: 0.2,
    };
    let mut frame_msg = boxed::<msgs::FeatureFrame>();
    let mut est_msg = boxed::<msgs::TensorEstimate>();
    let mut cmd_msg = boxed::<msgs::VelocityCommand>();
    let mut tel_msg = boxed::<msgs::Telemetry>();
    let mut pose_msg = boxed::<msgs::GroundTruthPose>();
    let mut odo_msg = boxed::<msgs::Odometry>();

    let n = allocations_during(|| {
        for _ in 0..3 {
            frame_to_msg(&frame, HEADER, &mut frame_msg);
            std::hint::black_box(frame_from_msg(&frame_msg, &mut frame_back).unwrap());
            for r in [&ok, &none, &err] {
                estimate_to_msg(r, Some((1, ReferenceKind::Virtual)), HEADER, &mut est_msg);
                let _ = std::hint::black_box(estimate_from_msg(&est_msg, 0.5));
            }
            command_to_msg(&cmd, HEADER, &mut cmd_msg);
            std::hint::black_box(command_from_msg(&cmd_msg));
            telemetry_to_msg(&tel, StepPhase::Track, HEADER, &mut tel_msg);
            std::hint::black_box(telemetry_from_msg(&tel_msg).unwrap());
            pose_to_msg(&pose, &cmd, HEADER, &mut pose_msg);
            std::hint::black_box(pose_from_msg(&pose_msg));
            odometry_to_msg(&odo, HEADER, &mut odo_msg);
            std::hint::black_box(odometry_from_msg(&odo_msg));
        }
    });
    assert_eq!(n, 0, "{n} heap allocations in the per-frame conversions");
    assert_eq!(frame_back.len(), 256);
}

#[test]
fn allocation_counter_sees_allocations() {
    let n = allocations_during(|| {
        std::hint::black_box(vec![1u8; 16]);
    });
    assert!(n >= 1);
}

// ---- RunFailure -------------------------------------------------------------------------------

#[test]
fn failures_round_trip() {
    let mut msg = boxed::<msgs::RunFailure>();
    let failures = [
        Failure::FeaturesLost {
            frame_seq: 77,
            got: 4,
            need: 5,
        },
        Failure::HeadingLimit {
            frame_seq: 12,
            phi_deg: -90.25,
        },
        Failure::Estimation("frame 3: the estimate cannot be normalised by T313".into()),
        Failure::Control("the initial move did not end after 40 steps".into()),
        Failure::Camera(
            "frame 9: frame of (640, 480), the tracker follows images of (800, 600)".into(),
        ),
        Failure::NonFinite {
            stage: "control".into(),
            frame_seq: 35,
            what: "command (v = NaN m/s, w = NaN rad/s)".into(),
        },
        Failure::NonFinite {
            stage: "plant".into(),
            frame_seq: 36,
            what: "pose (x = inf m, y = 1 m, phi = 0 rad)".into(),
        },
        Failure::OutOfLimits {
            stage: "plant".into(),
            frame_seq: 2,
            what: "v = 3 m/s, w = 0 rad/s; |v| <= 0.5 m/s, |w| <= 0.5 rad/s".into(),
        },
    ];
    for f in failures {
        failure_to_msg(&f, HEADER, &mut msg);
        assert_eq!(failure_from_msg(&msg), ReportedEnd::Failed(f.clone()));
        match &f {
            // The stage travels as the header's source, the value as the text.
            Failure::NonFinite { stage, what, .. } | Failure::OutOfLimits { stage, what, .. } => {
                assert_eq!(&msg.text(), what);
                let expected = if stage == "plant" {
                    msgs::source::PLANT
                } else {
                    msgs::source::CONTROL
                };
                assert_eq!(msg.header.source, expected);
            }
            _ => assert_eq!(msg.text(), f.to_string()),
        }
    }
    too_few_visible_to_msg(7, 12, HEADER, &mut msg);
    assert_eq!(
        failure_from_msg(&msg),
        ReportedEnd::CannotStart(RunError::TooFewVisible { got: 7, need: 12 })
    );
    let reason = "the teach image has 3 keypoints, at least 12 are needed";
    camera_start_to_msg(reason, HEADER, &mut msg);
    assert_eq!(
        failure_from_msg(&msg),
        ReportedEnd::CannotStart(RunError::CameraStart(reason.into()))
    );
    assert_eq!(msg.text(), format!("the camera cannot start: {reason}"));
    stalled_to_msg(41, 2.5, HEADER, &mut msg);
    assert_eq!(
        failure_from_msg(&msg),
        ReportedEnd::Stalled {
            frame_seq: 41,
            timeout_s: 2.5
        }
    );
    assert!(msg.text().contains("frame 41"), "{}", msg.text());
    msg.kind = 99;
    assert!(matches!(
        failure_from_msg(&msg),
        ReportedEnd::Unknown { kind: 99, .. }
    ));
}
