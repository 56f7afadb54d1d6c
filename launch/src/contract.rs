//! `trifocal-servo contract`: the message contract as JSON, printed from the Rust types
//! themselves (sizes, alignments, `offset_of!` of every field, the topic table of
//! `trifocal_msgs::topics`, the domain rule of `trifocal_runtime::domain`), so that a binding in
//! another language (apis/python) is checked against the code rather than against a copy of
//! docs/CONTRACT.md. `--scene SCENARIO` prints instead what a simulated feature camera needs to
//! render that scenario as the synthetic camera does: its seeded points (PCG-64 draws that
//! another language cannot reproduce), its calibration and its noise and faults, plus a
//! noise-free reference view to check a renderer against.

use std::mem::{align_of, offset_of, size_of, size_of_val};
use std::path::Path;

use serde_json::{Value, json};
use trifocal_msgs::{
    self as msgs, CONTRACT_VERSION, ControlCheckpoint, Feature, FeatureFrame, GroundTruthPose,
    Header, IdBearing, ImageHeader, MAX_FEATURES, Message, Odometry, ReferenceViews, RunControl,
    RunFailure, TargetView, Telemetry, TensorEstimate, Topic, VelocityCommand,
};
use trifocal_pipeline::camera::SyntheticCamera;
use trifocal_pipeline::frame::FeatureFrame as Frame;
use trifocal_runtime::domain::{DEFAULT_DOMAIN, Domain};

/// The layout of one `#[repr(C)]` struct: `layout!(Type, value, [field, ...])` with the fields
/// in declaration order. Sizes come from a value of the type (`size_of_val` of each field), so
/// nothing here is typed twice; [`check_no_gaps`] catches a field missing from the list.
macro_rules! layout {
    ($ty:ident, $value:expr, [$($field:ident),* $(,)?]) => {{
        let value: $ty = $value;
        Layout {
            name: stringify!($ty),
            size: size_of::<$ty>(),
            align: align_of::<$ty>(),
            fields: vec![$(Field {
                name: stringify!($field),
                offset: offset_of!($ty, $field),
                size: size_of_val(&value.$field),
            }),*],
        }
    }};
}

struct Field {
    name: &'static str,
    offset: usize,
    size: usize,
}

struct Layout {
    name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

impl Layout {
    /// Every byte is some field's (the contract has no implicit padding): a field left out of
    /// a `layout!` list, or listed out of order, shows as a gap or an overlap.
    fn check_no_gaps(&self) -> Result<(), String> {
        let mut at = 0;
        for f in &self.fields {
            if f.offset != at {
                return Err(format!(
                    "{}: field {} at offset {}, expected {at} (a field missing from contract.rs?)",
                    self.name, f.name, f.offset
                ));
            }
            at += f.size;
        }
        if at != self.size {
            return Err(format!(
                "{}: fields cover {at} of {} bytes (a field missing from contract.rs?)",
                self.name, self.size
            ));
        }
        Ok(())
    }

    fn json(&self) -> Value {
        json!({
            "name": self.name,
            "size": self.size,
            "align": self.align,
            "fields": self.fields.iter().map(|f| json!({
                "name": f.name, "offset": f.offset, "size": f.size,
            })).collect::<Vec<_>>(),
        })
    }
}

/// The type name iceoryx2 compares when a port opens a service (the derive's `#[type_name]`).
fn iceoryx2_type_name<T: msgs::ZeroCopySend>() -> &'static str {
    // SAFETY: the unsafe part of `type_name` is the promise an implementor makes about the
    // layout; calling it only reads the name.
    unsafe { <T as msgs::ZeroCopySend>::type_name() }
}

/// The elements messages are made of (no topic of their own), with their type names.
fn elements() -> Vec<(Layout, &'static str)> {
    vec![
        (
            layout!(
                Header,
                Header::default(),
                [seq, capture_ns, publish_ns, source, _pad]
            ),
            iceoryx2_type_name::<Header>(),
        ),
        (
            layout!(
                Feature,
                Feature::default(),
                [track_id, flags, pixel, bearing]
            ),
            iceoryx2_type_name::<Feature>(),
        ),
        (
            layout!(IdBearing, IdBearing::default(), [track_id, _pad, bearing]),
            iceoryx2_type_name::<IdBearing>(),
        ),
    ]
}

/// Every message with its topic, in the order of `trifocal_msgs::ALL_TOPICS`.
fn messages() -> Vec<(Layout, &'static str, Topic)> {
    fn m<M: Message>(layout: Layout) -> (Layout, &'static str, Topic) {
        // Message::TYPE_NAME is a second spelling of the derive's name: the one iceoryx2 uses
        // is printed, and the two must agree.
        assert_eq!(iceoryx2_type_name::<M>(), M::TYPE_NAME);
        (layout, iceoryx2_type_name::<M>(), M::TOPIC)
    }
    vec![
        m::<FeatureFrame>(layout!(
            FeatureFrame,
            FeatureFrame::zeroed(),
            [header, time_s, len, _pad, features]
        )),
        m::<TargetView>(layout!(
            TargetView,
            TargetView::zeroed(),
            [header, len, _pad, features]
        )),
        m::<ReferenceViews>(layout!(
            ReferenceViews,
            ReferenceViews::zeroed(),
            [
                header,
                refs_seq,
                kind,
                normaliser,
                tz_norm,
                alpha,
                phi1_rad,
                phi2_0_rad,
                target_len,
                initial_len,
                target,
                initial
            ]
        )),
        m::<TensorEstimate>(layout!(
            TensorEstimate,
            TensorEstimate::zeroed(),
            [
                header,
                refs_seq,
                kind,
                status,
                tensor,
                matched,
                used,
                rejected,
                _pad,
                singular_ratio,
                rms_residual
            ]
        )),
        m::<VelocityCommand>(layout!(
            VelocityCommand,
            VelocityCommand::zeroed(),
            [header, v_mps, w_radps]
        )),
        m::<Odometry>(layout!(
            Odometry,
            Odometry::zeroed(),
            [header, distance_m, v_mps, w_radps, heading_rad]
        )),
        m::<GroundTruthPose>(layout!(
            GroundTruthPose,
            GroundTruthPose::zeroed(),
            [header, x_m, y_m, phi_rad, v_mps, w_radps]
        )),
        m::<Telemetry>(layout!(
            Telemetry,
            Telemetry::zeroed(),
            [
                header,
                t_s,
                xi1,
                xi2,
                xi1d,
                xi2d,
                psi_rad,
                features_used,
                phase
            ]
        )),
        m::<RunControl>(layout!(
            RunControl,
            RunControl::zeroed(),
            [header, command, _pad]
        )),
        m::<RunFailure>(layout!(
            RunFailure,
            RunFailure::zeroed(),
            [header, kind, got, need, text_len, value, text]
        )),
        m::<ControlCheckpoint>(layout!(
            ControlCheckpoint,
            ControlCheckpoint::zeroed(),
            [
                header,
                steps,
                refs_seq,
                next_refs_seq,
                stage,
                controller_len,
                t0_s,
                last_v_mps,
                last_w_radps,
                t_s,
                xi1,
                xi2,
                xi1d,
                xi2d,
                psi_rad,
                features_used,
                phase,
                controller,
                initial_len,
                _pad,
                initial
            ]
        )),
    ]
}

fn image_header() -> Layout {
    layout!(
        ImageHeader,
        ImageHeader::default(),
        [header, time_s, width, height, stride, format]
    )
}

fn topic_json(t: &Topic) -> Value {
    json!({
        "name": t.name,
        "service": t.service,
        "event": t.event,
        "history": t.history,
        "buffer": t.buffer,
        "max_publishers": t.max_publishers,
        "max_subscribers": t.max_subscribers,
    })
}

/// The whole contract; an error if a layout list of this file misses a field.
pub fn contract() -> Result<Value, String> {
    let elements = elements();
    let messages = messages();
    let image = image_header();
    for l in elements
        .iter()
        .map(|(l, _)| l)
        .chain(messages.iter().map(|(l, _, _)| l))
        .chain([&image])
    {
        l.check_no_gaps()?;
    }
    // Both topic tables must be covered: a topic added to msgs but not here is an error.
    if messages.len() != msgs::ALL_TOPICS.len()
        || messages
            .iter()
            .zip(msgs::ALL_TOPICS)
            .any(|((_, _, t), all)| *t != all)
    {
        return Err("contract.rs lists other messages than trifocal_msgs::ALL_TOPICS".into());
    }
    let mut image_json = image.json();
    image_json["type_name"] = json!(iceoryx2_type_name::<ImageHeader>());
    // A named domain's prefix, shown as the rule with NAME in place (the code builds it).
    let sample = Domain::new("NAME").map_err(|e| e.to_string())?;
    let default = Domain::new(DEFAULT_DOMAIN).map_err(|e| e.to_string())?;
    Ok(json!({
        "contract_version": CONTRACT_VERSION,
        "max_features": MAX_FEATURES,
        "elements": elements.iter().map(|(l, type_name)| {
            let mut v = l.json();
            v["type_name"] = json!(type_name);
            v
        }).collect::<Vec<_>>(),
        "messages": messages.iter().map(|(l, type_name, topic)| {
            let mut v = l.json();
            v["type_name"] = json!(type_name);
            v["topic"] = topic_json(topic);
            v
        }).collect::<Vec<_>>(),
        "images": {
            // A dynamic slice: iceoryx2 compares the element's type name, size and alignment.
            "payload_element_type_name": iceoryx2_type_name::<u8>(),
            "user_header": image_json,
            "topics": msgs::IMAGE_TOPICS.iter().map(topic_json).collect::<Vec<_>>(),
            "pixel_format_mono8": msgs::image::pixel_format::MONO8,
            "max_width": msgs::image::MAX_IMAGE_WIDTH,
            "max_height": msgs::image::MAX_IMAGE_HEIGHT,
            "max_stride": msgs::image::MAX_IMAGE_STRIDE,
        },
        "event_ids": {
            "sent": msgs::event_id::SENT,
            "notifier_dead": msgs::event_id::NOTIFIER_DEAD,
            "max": msgs::event_id::MAX,
        },
        "source": {
            "unknown": msgs::source::UNKNOWN,
            "synthetic_camera": msgs::source::SYNTHETIC_CAMERA,
            "tensor": msgs::source::TENSOR,
            "control": msgs::source::CONTROL,
            "plant": msgs::source::PLANT,
            "launcher": msgs::source::LAUNCHER,
            "tracker": msgs::source::TRACKER,
            "camera_base": msgs::source::CAMERA_BASE,
        },
        "feature_flags": { "valid": msgs::feature_flags::VALID },
        "domain": {
            "default_domain": DEFAULT_DOMAIN,
            "default_prefix": default.prefix(),
            "prefix_of_NAME": sample.prefix(),
            "config_file": "RUN_DIR/config/iceoryx2.toml",
            "config_file_text_of_NAME": sample.iox2_config(),
        },
        "launcher_args": ["--domain", "NAME", "--scenario", "RUN_DIR/scenario.toml", "--run-dir", "RUN_DIR"],
        "service_name_env": trifocal_runtime::service::SERVICE_NAME_ENV,
    }))
}

/// What a simulated feature camera needs to render `scenario` as the synthetic camera does.
pub fn scene(path: &Path, overrides: &[String]) -> anyhow::Result<Value> {
    let scenario = crate::run::load_scenario(path, overrides)?;
    let camera = scenario.camera_model()?;
    let mut synthetic = SyntheticCamera::new(&scenario, camera);
    let points: Vec<[f64; 3]> = synthetic.points().iter().map(|p| p.to_array()).collect();
    // The noise-free views at the target and at the start, for a renderer to check itself
    // against (the same points and camera, no noise, no faults).
    let mut exact = scenario.clone();
    exact.noise_px = 0.0;
    exact.tracking.dropout = 0.0;
    exact.tracking.wrong_match_rate = 0.0;
    let mut clean = SyntheticCamera::new(&exact, camera);
    let mut frame = Frame::new(0, 0.0);
    let mut view_at = |pose| {
        clean.render(pose, 0, 0.0, &mut frame);
        frame
            .features()
            .iter()
            .map(|f| json!([f.track_id, f.pixel.to_array(), f.bearing.to_array()]))
            .collect::<Vec<_>>()
    };
    let start = scenario.start_pose();
    let reference = json!({
        "target": { "pose": [0.0, 0.0, 0.0], "features": view_at(Default::default()) },
        "start": { "pose": [start.x, start.y, start.phi], "features": view_at(start) },
    });
    // The synthetic camera's target view of this scenario (with its noise), drawn as it does.
    let mut target = Frame::new(0, 0.0);
    synthetic.render_target(&mut target);
    Ok(json!({
        "contract_version": CONTRACT_VERSION,
        "camera": scenario.camera.calibration,
        "camera_output": scenario.camera.output,
        "points": points,
        "seed": scenario.seed,
        "noise_px": scenario.noise_px,
        "dropout": scenario.tracking.dropout,
        "wrong_match_rate": scenario.tracking.wrong_match_rate,
        "faults": scenario.faults,
        "start": [start.x, start.y, start.phi],
        "timing": scenario.timing,
        "reference": reference,
    }))
}

/// `trifocal-servo contract [--scene SCENARIO]`: prints the JSON.
pub fn print(scene_of: Option<&Path>, overrides: &[String]) -> anyhow::Result<()> {
    let value = match scene_of {
        Some(path) => scene(path, overrides)?,
        None => contract().map_err(anyhow::Error::msg)?,
    };
    println!("{}", serde_json::to_string_pretty(&value)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layouts_cover_every_byte() {
        contract().unwrap();
    }
}
