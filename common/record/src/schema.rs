//! How a message of the contract is written in MCAP so that a generic viewer (Foxglove, the
//! `mcap` CLI, rosbag2 tools, Python's `mcap-ros2-support`) decodes it with no code of ours:
//! a ROS 2 message definition (`ros2msg` schema) per type, and CDR message encoding.
//!
//! The trick that keeps a recording bit for bit: a message of the contract is a `#[repr(C)]`
//! struct of little-endian scalars and fixed arrays in which every field sits at a multiple of
//! its own size (no padding, 8-byte alignment). Plain little-endian CDR aligns every primitive
//! to its size from the start of the body and writes fixed arrays with no length, so the CDR
//! body of the ROS 2 definition below *is* the struct's bytes: a recorded message is the 4-byte
//! CDR header followed by the shared-memory sample, unchanged. The definitions are tested
//! against the Rust layout (sizes here; field values with an independent CDR decoder in
//! `tests/recording.rs`).
//!
//! Images are written as the standard `sensor_msgs/msg/Image`, which viewers show as images.

use trifocal_msgs::{
    ControlCheckpoint, FeatureFrame, GroundTruthPose, Message, Odometry, ReferenceViews,
    RunControl, RunFailure, TargetView, Telemetry, TensorEstimate, Topic, VelocityCommand,
};

/// MCAP schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// The CDR encapsulation header of a little-endian plain CDR body (representation id
/// CDR_LE = 0x0001, options 0).
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A channel's schema: its ROS 2 name and definition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schema {
    pub name: &'static str,
    pub text: &'static str,
}

/// The separator between a definition and the definitions it uses (as rosbag2 writes them).
macro_rules! sep {
    () => {
        "================================================================================\n"
    };
}

macro_rules! header_def {
    () => {
        concat!(
            sep!(),
            "MSG: trifocal_servo/Header\n",
            "uint64 seq\n",
            "uint64 capture_ns\n",
            "uint64 publish_ns\n",
            "uint32 source\n",
            "uint32 pad\n",
        )
    };
}

macro_rules! feature_def {
    () => {
        concat!(
            sep!(),
            "MSG: trifocal_servo/Feature\n",
            "uint32 track_id\n",
            "uint32 flags\n",
            "float64[2] pixel\n",
            "float64[3] bearing\n",
        )
    };
}

macro_rules! id_bearing_def {
    () => {
        concat!(
            sep!(),
            "MSG: trifocal_servo/IdBearing\n",
            "uint32 track_id\n",
            "uint32 pad\n",
            "float64[3] bearing\n",
        )
    };
}

/// Field names follow the Rust ones (docs/CONTRACT.md explains them); `_pad` is `pad` (ROS
/// names start with a letter). Fixed arrays carry all `MAX_FEATURES` slots; `len` says how
/// many are in use.
const FEATURE_FRAME: Schema = Schema {
    name: "trifocal_servo/msg/FeatureFrame",
    text: concat!(
        "trifocal_servo/Header header\n",
        "float64 time_s\n",
        "uint32 len\n",
        "uint32 pad\n",
        "trifocal_servo/Feature[256] features\n",
        header_def!(),
        feature_def!(),
    ),
};

const TARGET_VIEW: Schema = Schema {
    name: "trifocal_servo/msg/TargetView",
    text: concat!(
        "trifocal_servo/Header header\n",
        "uint32 len\n",
        "uint32 pad\n",
        "trifocal_servo/Feature[256] features\n",
        header_def!(),
        feature_def!(),
    ),
};

const REFERENCE_VIEWS: Schema = Schema {
    name: "trifocal_servo/msg/ReferenceViews",
    text: concat!(
        "trifocal_servo/Header header\n",
        "uint64 refs_seq\n",
        "uint32 kind\n",
        "uint32 normaliser\n",
        "float64 tz_norm\n",
        "float64 alpha\n",
        "float64 phi1_rad\n",
        "float64 phi2_0_rad\n",
        "uint32 target_len\n",
        "uint32 initial_len\n",
        "trifocal_servo/IdBearing[256] target\n",
        "trifocal_servo/IdBearing[256] initial\n",
        header_def!(),
        id_bearing_def!(),
    ),
};

const TENSOR_ESTIMATE: Schema = Schema {
    name: "trifocal_servo/msg/TensorEstimate",
    text: concat!(
        "trifocal_servo/Header header\n",
        "uint64 refs_seq\n",
        "uint32 kind\n",
        "uint32 status\n",
        "float64[27] tensor\n",
        "uint32 matched\n",
        "uint32 used\n",
        "uint32 rejected\n",
        "uint32 pad\n",
        "float64 singular_ratio\n",
        "float64 rms_residual\n",
        header_def!(),
    ),
};

const VELOCITY_COMMAND: Schema = Schema {
    name: "trifocal_servo/msg/VelocityCommand",
    text: concat!(
        "trifocal_servo/Header header\n",
        "float64 v_mps\n",
        "float64 w_radps\n",
        header_def!(),
    ),
};

const ODOMETRY: Schema = Schema {
    name: "trifocal_servo/msg/Odometry",
    text: concat!(
        "trifocal_servo/Header header\n",
        "float64 distance_m\n",
        "float64 v_mps\n",
        "float64 w_radps\n",
        "float64 heading_rad\n",
        header_def!(),
    ),
};

const GROUND_TRUTH_POSE: Schema = Schema {
    name: "trifocal_servo/msg/GroundTruthPose",
    text: concat!(
        "trifocal_servo/Header header\n",
        "float64 x_m\n",
        "float64 y_m\n",
        "float64 phi_rad\n",
        "float64 v_mps\n",
        "float64 w_radps\n",
        header_def!(),
    ),
};

const TELEMETRY: Schema = Schema {
    name: "trifocal_servo/msg/Telemetry",
    text: concat!(
        "trifocal_servo/Header header\n",
        "float64 t_s\n",
        "float64 xi1\n",
        "float64 xi2\n",
        "float64 xi1d\n",
        "float64 xi2d\n",
        "float64 psi_rad\n",
        "uint32 features_used\n",
        "uint32 phase\n",
        header_def!(),
    ),
};

const RUN_CONTROL: Schema = Schema {
    name: "trifocal_servo/msg/RunControl",
    text: concat!(
        "trifocal_servo/Header header\n",
        "uint32 command\n",
        "uint32 pad\n",
        header_def!(),
    ),
};

const RUN_FAILURE: Schema = Schema {
    name: "trifocal_servo/msg/RunFailure",
    text: concat!(
        "trifocal_servo/Header header\n",
        "uint32 kind\n",
        "uint32 got\n",
        "uint32 need\n",
        "uint32 text_len\n",
        "float64 value\n",
        "uint8[256] text\n",
        header_def!(),
    ),
};

const CONTROL_CHECKPOINT: Schema = Schema {
    name: "trifocal_servo/msg/ControlCheckpoint",
    text: concat!(
        "trifocal_servo/Header header\n",
        "uint64 steps\n",
        "uint64 refs_seq\n",
        "uint64 next_refs_seq\n",
        "uint32 stage\n",
        "uint32 controller_len\n",
        "float64 t0_s\n",
        "float64 last_v_mps\n",
        "float64 last_w_radps\n",
        "float64 t_s\n",
        "float64 xi1\n",
        "float64 xi2\n",
        "float64 xi1d\n",
        "float64 xi2d\n",
        "float64 psi_rad\n",
        "uint32 features_used\n",
        "uint32 phase\n",
        "float64[64] controller\n",
        "uint32 initial_len\n",
        "uint32 pad\n",
        "trifocal_servo/IdBearing[256] initial\n",
        header_def!(),
        id_bearing_def!(),
    ),
};

/// The standard image message (ROS 2 `sensor_msgs/msg/Image` with its dependencies).
pub const IMAGE: Schema = Schema {
    name: "sensor_msgs/msg/Image",
    text: concat!(
        "std_msgs/Header header\n",
        "uint32 height\n",
        "uint32 width\n",
        "string encoding\n",
        "uint8 is_bigendian\n",
        "uint32 step\n",
        "uint8[] data\n",
        sep!(),
        "MSG: std_msgs/Header\n",
        "builtin_interfaces/Time stamp\n",
        "string frame_id\n",
        sep!(),
        "MSG: builtin_interfaces/Time\n",
        "int32 sec\n",
        "uint32 nanosec\n",
    ),
};

/// The schema of a topic of the contract (the image topics' is [`IMAGE`]).
pub fn schema(topic: Topic) -> Schema {
    fn is<M: Message>(topic: Topic) -> bool {
        topic == M::TOPIC
    }
    match topic {
        t if is::<FeatureFrame>(t) => FEATURE_FRAME,
        t if is::<TargetView>(t) => TARGET_VIEW,
        t if is::<ReferenceViews>(t) => REFERENCE_VIEWS,
        t if is::<TensorEstimate>(t) => TENSOR_ESTIMATE,
        t if is::<VelocityCommand>(t) => VELOCITY_COMMAND,
        t if is::<Odometry>(t) => ODOMETRY,
        t if is::<GroundTruthPose>(t) => GROUND_TRUTH_POSE,
        t if is::<Telemetry>(t) => TELEMETRY,
        t if is::<RunControl>(t) => RUN_CONTROL,
        t if is::<RunFailure>(t) => RUN_FAILURE,
        t if is::<ControlCheckpoint>(t) => CONTROL_CHECKPOINT,
        _ => IMAGE,
    }
}

/// The MCAP topic of a contract topic: `/` + its short name (`/feature_frame`, `/image`).
pub fn channel_topic(topic: Topic) -> String {
    format!("/{}", topic.name)
}

/// A message as CDR: the encapsulation header, then its bytes (module docs), into `out`.
pub fn encode<M: Message>(m: &M, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(m.as_bytes());
}

/// Why recorded bytes are not a message of the contract.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("not little-endian plain CDR (encapsulation header {0:02x?})")]
    Encapsulation(Vec<u8>),
    #[error("{got} bytes of CDR body, a {name} has {need}")]
    Size {
        name: &'static str,
        got: usize,
        need: usize,
    },
}

/// The message in CDR bytes written by [`encode`].
pub fn decode<M: Message>(data: &[u8]) -> Result<M, DecodeError> {
    let (head, body) = data.split_at(data.len().min(4));
    if head != CDR_LE {
        return Err(DecodeError::Encapsulation(head.to_vec()));
    }
    M::from_bytes(body).ok_or(DecodeError::Size {
        name: M::TOPIC.name,
        got: body.len(),
        need: size_of::<M>(),
    })
}

/// A `sensor_msgs/msg/Image` in CDR, mono8, rows of `step` bytes (the last one padded to
/// `step`), stamped with `stamp_ns` (ns since the Unix epoch), into `out`.
pub fn encode_image(
    stamp_ns: u64,
    width: u32,
    height: u32,
    step: u32,
    pixels: &[u8],
    out: &mut Vec<u8>,
) {
    /// Pads to a multiple of `n` from the start of the body (after the 4-byte header).
    fn align(out: &mut Vec<u8>, n: usize) {
        while !(out.len() - 4).is_multiple_of(n) {
            out.push(0);
        }
    }
    fn string(out: &mut Vec<u8>, s: &str) {
        align(out, 4);
        out.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
        out.extend_from_slice(s.as_bytes());
        out.push(0);
    }
    let len = step as usize * height as usize;
    out.clear();
    out.reserve(64 + len);
    out.extend_from_slice(&CDR_LE);
    let sec = (stamp_ns / 1_000_000_000).min(i32::MAX as u64) as i32;
    out.extend_from_slice(&sec.to_le_bytes());
    out.extend_from_slice(&((stamp_ns % 1_000_000_000) as u32).to_le_bytes());
    string(out, "camera");
    align(out, 4);
    out.extend_from_slice(&height.to_le_bytes());
    out.extend_from_slice(&width.to_le_bytes());
    string(out, "mono8");
    out.push(0); // is_bigendian
    align(out, 4);
    out.extend_from_slice(&step.to_le_bytes());
    out.extend_from_slice(&(len as u32).to_le_bytes());
    let start = out.len();
    let have = pixels.len().min(len);
    out.extend_from_slice(&pixels[..have]);
    out.resize(start + len, 0);
}

#[cfg(test)]
mod tests {
    use super::*;
    use trifocal_msgs::ALL_TOPICS;

    /// The CDR size of a definition (fixed-size types only), from its text: what a decoder
    /// that reads the schema consumes.
    fn cdr_size(text: &'static str, name: &str) -> usize {
        let sections: Vec<&'static str> = text.split(sep!()).collect();
        let body = |type_name: &str| -> &'static str {
            if type_name == name {
                return sections[0];
            }
            sections
                .iter()
                .find_map(|s| s.strip_prefix(&format!("MSG: {type_name}\n")))
                .unwrap_or_else(|| panic!("{name}: no definition of {type_name}"))
        };
        fn size_of_type(t: &str, body: &dyn Fn(&str) -> &'static str) -> usize {
            match t {
                "uint64" | "float64" | "int64" => 8,
                "uint32" | "int32" | "float32" => 4,
                "uint8" | "int8" | "char" | "byte" => 1,
                nested => body(nested)
                    .lines()
                    .map(|line| {
                        let (ty, field) = line.split_once(' ').expect("type name");
                        assert!(
                            field.chars().next().unwrap().is_ascii_lowercase(),
                            "{field}"
                        );
                        match ty.split_once('[') {
                            Some((elem, n)) => {
                                let n: usize = n.trim_end_matches(']').parse().expect("fixed");
                                n * size_of_type(elem, body)
                            }
                            None => size_of_type(ty, body),
                        }
                    })
                    .sum(),
            }
        }
        size_of_type(name, &body)
    }

    #[test]
    fn every_definition_covers_its_message_byte_for_byte() {
        // A field missing from a definition, or of the wrong width, changes the size.
        let sizes = [
            size_of::<FeatureFrame>(),
            size_of::<TargetView>(),
            size_of::<ReferenceViews>(),
            size_of::<TensorEstimate>(),
            size_of::<VelocityCommand>(),
            size_of::<Odometry>(),
            size_of::<GroundTruthPose>(),
            size_of::<Telemetry>(),
            size_of::<RunControl>(),
            size_of::<RunFailure>(),
            size_of::<ControlCheckpoint>(),
        ];
        for (topic, size) in ALL_TOPICS.into_iter().zip(sizes) {
            let s = schema(topic);
            assert_eq!(cdr_size(s.text, s.name), size, "{}", s.name);
            assert!(
                s.name.ends_with(&topic_type(topic)),
                "{} for {}",
                s.name,
                topic.name
            );
        }
    }

    /// `feature_frame` -> `FeatureFrame`.
    fn topic_type(t: Topic) -> String {
        t.name
            .split('_')
            .map(|w| w[..1].to_uppercase() + &w[1..])
            .collect()
    }

    #[test]
    fn a_message_survives_encoding_bit_for_bit_and_bad_bytes_are_named() {
        let mut m = Telemetry::zeroed();
        m.header.seq = 7;
        m.xi1 = f64::NAN;
        m.xi2 = -0.0;
        m.phase = 3;
        let mut bytes = Vec::new();
        encode(&m, &mut bytes);
        assert_eq!(bytes.len(), 4 + size_of::<Telemetry>());
        let back: Telemetry = decode(&bytes).unwrap();
        assert_eq!(back.as_bytes(), m.as_bytes());
        assert_eq!(
            decode::<Telemetry>(&bytes[..40]),
            Err(DecodeError::Size {
                name: "telemetry",
                got: 36,
                need: size_of::<Telemetry>()
            })
        );
        bytes[1] = 0; // big-endian CDR
        assert!(matches!(
            decode::<Telemetry>(&bytes),
            Err(DecodeError::Encapsulation(_))
        ));
        assert!(decode::<Telemetry>(&[]).is_err());
    }

    #[test]
    fn an_image_is_a_standard_cdr_image() {
        let pixels: Vec<u8> = (0..12).collect();
        let mut out = Vec::new();
        encode_image(1_500_000_000_250, 3, 4, 3, &pixels, &mut out);
        let body = &out[4..];
        let u32_at = |o: usize| u32::from_le_bytes(body[o..o + 4].try_into().unwrap());
        assert_eq!(u32_at(0), 1500); // sec
        assert_eq!(u32_at(4), 250); // nanosec
        assert_eq!(u32_at(8), 7); // "camera\0"
        assert_eq!(&body[12..19], b"camera\0");
        // height at 20 (aligned to 4), width, encoding
        assert_eq!((u32_at(20), u32_at(24)), (4, 3));
        assert_eq!(u32_at(28), 6);
        assert_eq!(&body[32..38], b"mono8\0");
        assert_eq!(body[38], 0); // is_bigendian
        assert_eq!(u32_at(40), 3); // step, aligned to 4
        assert_eq!(u32_at(44), 12);
        assert_eq!(&body[48..], &pixels[..]);
    }
}
