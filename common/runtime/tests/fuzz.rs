//! Fuzz tests of what a process receives from others: arbitrary message bytes (any length,
//! NaN, infinities, huge values, random counts and codes) through `Message::from_bytes` and
//! every converter from a message. Never a panic; every rejection is an error that says what
//! is wrong.
//!
//! In CI at a small case count (proptest's `PROPTEST_CASES` overrides it, tests/README.md):
//! `PROPTEST_CASES=10000 cargo test --release -p trifocal-runtime --test fuzz`.

use proptest::prelude::*;
use trifocal_msgs::{self as msgs, ImageHeader, Message};
use trifocal_pipeline::frame::{self as pipeline, ViewSet};
use trifocal_runtime::convert::*;

/// Cases per property unless `PROPTEST_CASES` says otherwise: seconds in a debug build.
fn config() -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(128);
    ProptestConfig {
        cases,
        // No regression files written from CI's working copy.
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Values that break arithmetic, for 8-byte words.
const NASTY_F64: [f64; 8] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::MAX,
    -1e300,
    0.0,
    -0.0,
    f64::MIN_POSITIVE / 2.0,
];

/// A message's bytes: random, with some 8-byte words replaced by nasty floats and some 4-byte
/// words by small or boundary integers (counts, lengths, codes), so that the interesting
/// cases are not left to chance.
fn message_bytes(size: usize) -> impl Strategy<Value = Vec<u8>> {
    (
        proptest::collection::vec(any::<u8>(), size),
        proptest::collection::vec((any::<usize>(), 0..NASTY_F64.len()), 0..8),
        proptest::collection::vec(
            (
                any::<usize>(),
                prop_oneof![0u32..=300, Just(u32::MAX), Just(u32::MAX / 2), 250u32..=260],
            ),
            0..8,
        ),
    )
        .prop_map(move |(mut bytes, floats, ints)| {
            for (at, which) in floats {
                if size >= 8 {
                    let i = (at % (size / 8)) * 8;
                    bytes[i..i + 8].copy_from_slice(&NASTY_F64[which].to_ne_bytes());
                }
            }
            for (at, value) in ints {
                if size >= 4 {
                    let i = (at % (size / 4)) * 4;
                    bytes[i..i + 4].copy_from_slice(&value.to_ne_bytes());
                }
            }
            bytes
        })
}

fn decoded<M: Message>(bytes: &[u8]) -> M {
    M::from_bytes(bytes).expect("bytes of the message's size decode")
}

/// An error's message names what is wrong: not empty, not a bare debug dump.
fn clear(e: &impl std::fmt::Display) -> Result<(), TestCaseError> {
    let text = e.to_string();
    prop_assert!(text.trim().len() >= 8, "unclear error: {text:?}");
    Ok(())
}

proptest! {
    #![proptest_config(config())]

    /// Any length: the message's size decodes, any other is refused.
    #[test]
    fn from_bytes_takes_exactly_the_size(bytes in proptest::collection::vec(any::<u8>(), 0..20_000)) {
        fn check<M: Message>(bytes: &[u8]) -> Result<(), TestCaseError> {
            let m = M::from_bytes(bytes);
            prop_assert_eq!(m.is_some(), bytes.len() == size_of::<M>());
            if let Some(m) = m {
                prop_assert_eq!(m.as_bytes(), bytes);
            }
            Ok(())
        }
        check::<msgs::FeatureFrame>(&bytes)?;
        check::<msgs::TargetView>(&bytes)?;
        check::<msgs::ReferenceViews>(&bytes)?;
        check::<msgs::TensorEstimate>(&bytes)?;
        check::<msgs::VelocityCommand>(&bytes)?;
        check::<msgs::Odometry>(&bytes)?;
        check::<msgs::GroundTruthPose>(&bytes)?;
        check::<msgs::Telemetry>(&bytes)?;
        check::<msgs::RunControl>(&bytes)?;
        check::<msgs::RunFailure>(&bytes)?;
        // Exactly one message's size, too (the lengths above rarely hit it).
        for size in [size_of::<msgs::VelocityCommand>(), size_of::<msgs::Telemetry>()] {
            let exact: Vec<u8> = bytes.iter().copied().cycle().take(size).collect();
            if exact.len() == size {
                check::<msgs::VelocityCommand>(&exact)?;
                check::<msgs::Telemetry>(&exact)?;
            }
        }
    }

    #[test]
    fn feature_frames(bytes in message_bytes(size_of::<msgs::FeatureFrame>())) {
        let m: msgs::FeatureFrame = decoded(&bytes);
        let mut out = pipeline::FeatureFrame::new(0, 0.0);
        match frame_from_msg(&m, &mut out) {
            Ok(counts) => {
                prop_assert!(counts.kept <= pipeline::MAX_FEATURES);
                // What was kept is usable: finite, non-zero bearings.
                for f in out.features() {
                    prop_assert!(f.bearing.is_finite() && f.bearing.length() > 0.0, "{f:?}");
                }
            }
            Err(e) => clear(&e)?,
        }
    }

    #[test]
    fn target_views(bytes in message_bytes(size_of::<msgs::TargetView>())) {
        let m: msgs::TargetView = decoded(&bytes);
        let mut out = ViewSet::default();
        match target_view_from_msg(&m, &mut out) {
            Ok(counts) => prop_assert!(counts.kept <= pipeline::MAX_FEATURES),
            Err(e) => clear(&e)?,
        }
    }

    #[test]
    fn reference_views(bytes in message_bytes(size_of::<msgs::ReferenceViews>())) {
        let m: msgs::ReferenceViews = decoded(&bytes);
        let mut out = pipeline::ReferenceViews::empty();
        if let Err(e) = references_from_msg(&m, &mut out) {
            clear(&e)?;
        }
    }

    #[test]
    fn tensor_estimates(
        bytes in message_bytes(size_of::<msgs::TensorEstimate>()),
        frame_time in prop_oneof![any::<f64>(), Just(f64::NAN), -1e9f64..1e9],
    ) {
        let m: msgs::TensorEstimate = decoded(&bytes);
        if let Err(e) = estimate_from_msg(&m, frame_time) {
            clear(&e)?;
        }
    }

    #[test]
    fn telemetry(bytes in message_bytes(size_of::<msgs::Telemetry>())) {
        let m: msgs::Telemetry = decoded(&bytes);
        if let Err(e) = telemetry_from_msg(&m) {
            clear(&e)?;
        }
    }

    #[test]
    fn failures_commands_and_poses(
        failure in message_bytes(size_of::<msgs::RunFailure>()),
        command in message_bytes(size_of::<msgs::VelocityCommand>()),
        odometry in message_bytes(size_of::<msgs::Odometry>()),
        pose in message_bytes(size_of::<msgs::GroundTruthPose>()),
        at_ns in any::<u64>(),
    ) {
        // A failure of an unknown kind is still reported (as such), never a panic.
        let end = failure_from_msg(&decoded::<msgs::RunFailure>(&failure));
        let described = format!("{end:?}");
        prop_assert!(!described.is_empty());
        let _ = command_from_msg(&decoded::<msgs::VelocityCommand>(&command));
        let _ = odometry_from_msg(&decoded::<msgs::Odometry>(&odometry));
        let pose: msgs::GroundTruthPose = decoded(&pose);
        let _ = pose_from_msg(&pose);
        let _ = pose_at(&pose, at_ns);
    }

    /// An image's header against the pixels that came with it: any width, height, step and
    /// length is either a consistent view or a clear error.
    #[test]
    fn images(
        header in message_bytes(size_of::<ImageHeader>()),
        len in prop_oneof![0usize..5_000, Just(800 * 600)],
    ) {
        let header: ImageHeader = bytemuck_free_header(&header);
        let pixels = vec![0u8; len];
        match image_from_msg(&header, &pixels) {
            Ok(view) => prop_assert!(view.width() as usize * view.height() as usize <= len),
            Err(e) => clear(&e)?,
        }
    }
}

/// An image header from raw bytes (it is not a [`Message`]: it travels in front of the pixels).
fn bytemuck_free_header(bytes: &[u8]) -> ImageHeader {
    assert_eq!(bytes.len(), size_of::<ImageHeader>());
    let mut h = ImageHeader::default();
    // SAFETY: the sizes are equal and every bit pattern is a valid header (integers only).
    unsafe {
        std::ptr::copy_nonoverlapping(
            bytes.as_ptr(),
            (&mut h as *mut ImageHeader).cast::<u8>(),
            bytes.len(),
        );
    }
    h
}
