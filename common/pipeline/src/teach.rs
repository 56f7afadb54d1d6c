//! The teach directory (docs/CONTRACT.md section 3): what the robot saw standing at the target
//! pose, written once by `trifocal-servo teach` (or by a recorded simulation) and loaded by
//! every camera that needs a target view through [`Teach::load`]:
//!
//! - `teach.toml`: the contract's teach file: its version, a description, the camera's
//!   calibration (`[camera]`, a scenario's keys), the image and keypoint files, and one
//!   `[[point]]` per feature of the target view (a feature camera publishes them as its
//!   `TargetView`);
//! - `target.png`: the teach image (an image camera publishes it on `target_image`; the
//!   tracker detects its keypoints again, the same ones: the detector is deterministic);
//! - `keypoints.bin`: every SIFT keypoint of the teach image with its descriptor, in the
//!   detector's order: a keypoint's index is its teach id, the `track_id` the tracker gives
//!   the physical point and the `[[point]]`s carry (layout: [`KEYPOINTS_MAGIC`]);
//! - `teach.png`: the teach image with every keypoint (blue) and the target view's points
//!   (red rings), to see what was kept.

use std::collections::HashSet;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use glam::DVec2;
use serde::{Deserialize, Serialize};
use thiserror::Error;
use trifocal_geometry::camera::{Calibration, CalibrationError, Camera};
use trifocal_vision::detect::{DESCRIPTOR_LEN, Detector, Features, Keypoint, Resolution};
use trifocal_vision::image::Image;
use trifocal_vision::png::{Mark, Shape, read_png, write_png, write_png_with_marks};
use trifocal_vision::tracker::TrackerSettings;

use crate::frame::MAX_FEATURES;
use crate::scenario::MIN_POINTS;

/// The version of the teach file this code reads and writes.
pub const CONTRACT_VERSION: u32 = 1;
/// The teach file of a teach directory.
pub const TEACH_FILE: &str = "teach.toml";
/// The teach image of a directory the teach tool writes.
pub const TEACH_IMAGE: &str = "target.png";
/// Every keypoint and descriptor of the teach image.
pub const KEYPOINTS_FILE: &str = "keypoints.bin";
/// What was kept, drawn over the teach image.
pub const PREVIEW_FILE: &str = "teach.png";
/// The detector the built-in tracker runs: SIFT from a doubled first octave.
pub const DETECTOR: &str = "sift-double";

/// The name of the tracker's detector, as the teach file records it.
fn detector_name() -> &'static str {
    match TrackerSettings::default().resolution {
        Resolution::Double => DETECTOR,
        Resolution::Native => "sift-native",
    }
}

/// `keypoints.bin` starts with these 8 bytes, then (little-endian) `u32` count, `u32`
/// descriptor length (128), and per keypoint `f64` u, `f64` v (pixels), `f32` size (px),
/// `f32` angle (deg), `f32` response, `f32` x 128 descriptor.
pub const KEYPOINTS_MAGIC: &[u8; 8] = b"TFSKEYS1";

/// Why a teach directory cannot be written or read. Every message names the file.
#[derive(Debug, Error)]
pub enum TeachError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    #[error("{}: [camera]: {source}", path.display())]
    Camera {
        path: PathBuf,
        source: CalibrationError,
    },
    #[error(transparent)]
    Image(#[from] trifocal_vision::png::PngError),
    #[error(
        "{}: the image is {got:?} px but the calibration is for {want:?} px: teach with the \
         camera that took it, at its calibrated resolution",
        path.display()
    )]
    Size {
        path: PathBuf,
        got: (u32, u32),
        want: (u32, u32),
    },
    #[error(
        "{}: only {got} keypoints in the teach image, at least {need} are needed (a flat, \
         dark, saturated or blurred image? a scene with no texture?)",
        path.display()
    )]
    TooFewFeatures {
        path: PathBuf,
        got: usize,
        need: usize,
    },
    #[error("{}: the detector failed: {message}", path.display())]
    Detect { path: PathBuf, message: String },
}

/// One feature of the target view: `[[point]]` of the teach file.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeachPoint {
    pub track_id: u32,
    pub u: f64,
    pub v: f64,
}

/// `teach.toml` as written.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TeachFile {
    contract_version: u32,
    #[serde(default)]
    description: String,
    /// The teach image, relative to the file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    image: Option<String>,
    /// Every keypoint with its descriptor, relative to the file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    keypoints: Option<String>,
    /// Which detector found them ([`DETECTOR`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    detector: Option<String>,
    camera: Calibration,
    #[serde(default)]
    point: Vec<TeachPoint>,
}

/// A teach directory in memory.
#[derive(Clone, Debug)]
pub struct Teach {
    pub description: String,
    pub calibration: Calibration,
    /// The teach image (a file written by hand for a feature camera may have none).
    pub image: Option<Image>,
    /// Every keypoint of the teach image, when the file names them.
    pub keypoints: Option<Features>,
    /// The target view: the strongest keypoints (at most a frame's capacity), ids = indices.
    pub points: Vec<TeachPoint>,
}

impl Teach {
    /// Runs the tracker's detector on the teach `image` taken with the camera of
    /// `calibration`: the keypoints, and the strongest [`MAX_FEATURES`] as the target view.
    /// `origin` names the image in errors.
    pub fn from_image(
        image: Image,
        calibration: Calibration,
        description: &str,
        origin: &Path,
    ) -> Result<Teach, TeachError> {
        let camera = Camera::new(&calibration).map_err(|source| TeachError::Camera {
            path: origin.to_path_buf(),
            source,
        })?;
        check_size(&image, &camera, origin)?;
        // The tracker's own detector: it detects the same keypoints again on the image.
        let keypoints = Detector::new(TrackerSettings::default().resolution)
            .detect(&image.view())
            .map_err(|e| TeachError::Detect {
                path: origin.to_path_buf(),
                message: e.to_string(),
            })?;
        // A keypoint the model cannot lift (outside a mirror's disc, past a lens's fold) can
        // never be a bearing: it does not count, and is not a point of the view.
        let liftable: Vec<usize> = (0..keypoints.len())
            .filter(|&i| camera.lift(keypoints.keypoints[i].pixel).is_some())
            .collect();
        if liftable.len() < MIN_POINTS {
            return Err(TeachError::TooFewFeatures {
                path: origin.to_path_buf(),
                got: liftable.len(),
                need: MIN_POINTS,
            });
        }
        let mut strongest = liftable;
        strongest.sort_by(|&a, &b| {
            keypoints.keypoints[b]
                .response
                .total_cmp(&keypoints.keypoints[a].response)
                .then(a.cmp(&b))
        });
        strongest.truncate(MAX_FEATURES);
        strongest.sort_unstable();
        let points = strongest
            .iter()
            .map(|&i| {
                let p = keypoints.keypoints[i].pixel;
                TeachPoint {
                    track_id: i as u32,
                    u: p.x,
                    v: p.y,
                }
            })
            .collect();
        Ok(Teach {
            description: description.to_owned(),
            calibration,
            image: Some(image),
            keypoints: Some(keypoints),
            points,
        })
    }

    /// Writes the teach directory `dir` (created if needed): `teach.toml`, `target.png`,
    /// `keypoints.bin` and the preview `teach.png`. Returns the teach file's path.
    pub fn write(&self, dir: &Path) -> Result<PathBuf, TeachError> {
        std::fs::create_dir_all(dir).map_err(|source| TeachError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        if let Some(image) = &self.image {
            write_png(&image.view(), &dir.join(TEACH_IMAGE))?;
            let mut marks: Vec<Mark> = self
                .keypoints
                .iter()
                .flat_map(|k| &k.keypoints)
                .map(|k| Mark {
                    pixel: k.pixel,
                    colour: [40, 90, 255],
                    shape: Shape::Dot,
                })
                .collect();
            marks.extend(self.points.iter().map(|p| Mark {
                pixel: DVec2::new(p.u, p.v),
                colour: [220, 40, 40],
                shape: Shape::Ring,
            }));
            write_png_with_marks(&image.view(), &marks, &dir.join(PREVIEW_FILE))?;
        }
        if let Some(k) = &self.keypoints {
            write_keypoints(k, &dir.join(KEYPOINTS_FILE))?;
        }
        let file = TeachFile {
            contract_version: CONTRACT_VERSION,
            description: self.description.clone(),
            image: self.image.as_ref().map(|_| TEACH_IMAGE.to_owned()),
            keypoints: self.keypoints.as_ref().map(|_| KEYPOINTS_FILE.to_owned()),
            detector: self.keypoints.as_ref().map(|_| detector_name().to_owned()),
            camera: self.calibration.clone(),
            point: self.points.clone(),
        };
        let path = dir.join(TEACH_FILE);
        let text = toml::to_string(&file).map_err(|e| TeachError::File {
            path: path.clone(),
            message: format!("cannot serialise: {e}"),
        })?;
        let header = "# The teach file (docs/CONTRACT.md section 3), written by trifocal-servo.\n";
        std::fs::write(&path, format!("{header}{text}")).map_err(|source| TeachError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }

    /// Reads and checks a teach directory (or its `teach.toml`): the contract's rules, the
    /// image's size against the calibration, the keypoints against the points.
    pub fn load(path: &Path) -> Result<Teach, TeachError> {
        let file = if path.is_dir() {
            path.join(TEACH_FILE)
        } else {
            path.to_path_buf()
        };
        let dir = file.parent().unwrap_or(Path::new("."));
        let bad = |message: String| TeachError::File {
            path: file.clone(),
            message,
        };
        let text = std::fs::read_to_string(&file).map_err(|source| TeachError::Io {
            path: file.clone(),
            source,
        })?;
        let parsed: TeachFile = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if parsed.contract_version != CONTRACT_VERSION {
            return Err(bad(format!(
                "contract_version = {} is not the version this build reads ({CONTRACT_VERSION})",
                parsed.contract_version
            )));
        }
        let camera = Camera::new(&parsed.camera).map_err(|source| TeachError::Camera {
            path: file.clone(),
            source,
        })?;
        let image = match &parsed.image {
            None => None,
            Some(name) => {
                let path = dir.join(name);
                let image = read_png(&path)?;
                check_size(&image, &camera, &path)?;
                Some(image)
            }
        };
        check_points(&parsed.point, &camera).map_err(bad)?;
        let keypoints = match &parsed.keypoints {
            None => None,
            Some(name) => {
                if parsed.detector.as_deref() != Some(detector_name()) {
                    return Err(bad(format!(
                        "detector = {:?}: the keypoints must be the built-in tracker's \
                         ({:?}): teach again",
                        parsed.detector.as_deref().unwrap_or(""),
                        detector_name()
                    )));
                }
                let path = dir.join(name);
                let k = read_keypoints(&path)?;
                for p in &parsed.point {
                    let at = k.keypoints.get(p.track_id as usize).map(|k| k.pixel);
                    if at != Some(DVec2::new(p.u, p.v)) {
                        return Err(bad(format!(
                            "point track_id = {} at ({}, {}) is not keypoint {} of {}",
                            p.track_id,
                            p.u,
                            p.v,
                            p.track_id,
                            path.display()
                        )));
                    }
                }
                Some(k)
            }
        };
        Ok(Teach {
            description: parsed.description,
            calibration: parsed.camera,
            image,
            keypoints,
            points: parsed.point,
        })
    }

    /// The teach image, or why there is none (a file written for a feature camera).
    pub fn image(&self, path: &Path) -> Result<&Image, TeachError> {
        self.image.as_ref().ok_or_else(|| TeachError::File {
            path: path.to_path_buf(),
            message: "the teach file names no image (image = \"target.png\"): an image run \
                      needs one; write it with `trifocal-servo teach IMAGE`"
                .to_owned(),
        })
    }
}

fn check_size(image: &Image, camera: &Camera, path: &Path) -> Result<(), TeachError> {
    let got = (image.width(), image.height());
    let want = (camera.width(), camera.height());
    if got != want {
        return Err(TeachError::Size {
            path: path.to_path_buf(),
            got,
            want,
        });
    }
    Ok(())
}

/// The contract's rules of `[[point]]`.
fn check_points(points: &[TeachPoint], camera: &Camera) -> Result<(), String> {
    if points.is_empty() || points.len() > MAX_FEATURES {
        return Err(format!(
            "{} points: a teach file has 1 to {MAX_FEATURES} [[point]]s",
            points.len()
        ));
    }
    let mut ids = HashSet::new();
    for p in points {
        if !ids.insert(p.track_id) {
            return Err(format!("track_id = {} appears twice", p.track_id));
        }
        let (w, h) = (f64::from(camera.width()), f64::from(camera.height()));
        if !(p.u >= 0.0 && p.u < w && p.v >= 0.0 && p.v < h) {
            return Err(format!(
                "point track_id = {} at ({}, {}) is not inside the {w} x {h} image",
                p.track_id, p.u, p.v
            ));
        }
    }
    Ok(())
}

fn write_keypoints(k: &Features, path: &Path) -> Result<(), TeachError> {
    let io = |source| TeachError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut out = Vec::with_capacity(16 + k.len() * (28 + 4 * DESCRIPTOR_LEN));
    out.extend_from_slice(KEYPOINTS_MAGIC);
    out.extend_from_slice(&(k.len() as u32).to_le_bytes());
    out.extend_from_slice(&(DESCRIPTOR_LEN as u32).to_le_bytes());
    for (kp, d) in k.keypoints.iter().zip(&k.descriptors) {
        out.extend_from_slice(&kp.pixel.x.to_le_bytes());
        out.extend_from_slice(&kp.pixel.y.to_le_bytes());
        for v in [kp.size, kp.angle, kp.response].iter().chain(d) {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    let mut f = std::fs::File::create(path).map_err(io)?;
    f.write_all(&out).map_err(io)
}

fn read_keypoints(path: &Path) -> Result<Features, TeachError> {
    let bad = |message: String| TeachError::File {
        path: path.to_path_buf(),
        message,
    };
    let io = |source| TeachError::Io {
        path: path.to_path_buf(),
        source,
    };
    // A keypoint per 28 + 512 bytes; more than a 4096 x 4096 image could hold is not ours.
    const MAX_BYTES: u64 = 16 + 4096 * 4096 * (28 + 4 * DESCRIPTOR_LEN as u64) / 16;
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > MAX_BYTES {
        return Err(bad(format!(
            "{len} bytes: not a keypoints file of this project"
        )));
    }
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(io)?;
    if bytes.len() < 16 || &bytes[..8] != KEYPOINTS_MAGIC {
        return Err(bad(
            "not a keypoints file (it starts with TFSKEYS1)".to_owned()
        ));
    }
    let word = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
    let (count, len) = (word(8) as usize, word(12) as usize);
    if len != DESCRIPTOR_LEN {
        return Err(bad(format!(
            "descriptors of {len} values, SIFT's are {DESCRIPTOR_LEN}"
        )));
    }
    let each = 16 + 12 + 4 * DESCRIPTOR_LEN;
    if bytes.len() != 16 + count * each {
        return Err(bad(format!(
            "{} bytes for {count} keypoints: {} expected (truncated?)",
            bytes.len(),
            16 + count * each
        )));
    }
    let mut features = Features::default();
    for chunk in bytes[16..].chunks_exact(each) {
        let f64_at = |at: usize| f64::from_le_bytes(chunk[at..at + 8].try_into().expect("8"));
        let f32_at = |at: usize| f32::from_le_bytes(chunk[at..at + 4].try_into().expect("4"));
        let pixel = DVec2::new(f64_at(0), f64_at(8));
        let (size, angle, response) = (f32_at(16), f32_at(20), f32_at(24));
        if !(pixel.is_finite() && size.is_finite() && angle.is_finite() && response.is_finite()) {
            return Err(bad(format!("keypoint {} is not finite", features.len())));
        }
        features.keypoints.push(Keypoint {
            pixel,
            size,
            angle,
            response,
        });
        let mut d = [0f32; DESCRIPTOR_LEN];
        for (i, v) in d.iter_mut().enumerate() {
            *v = f32_at(28 + 4 * i);
        }
        features.descriptors.push(d);
    }
    Ok(features)
}

#[cfg(test)]
mod tests {
    use super::*;
    use trifocal_geometry::tensor::PlanarPose;
    use trifocal_vision::render::{Renderer, World};

    use crate::scenario::Scenario;

    struct TempDir(PathBuf);
    impl TempDir {
        fn new(name: &str) -> Self {
            let d = std::env::temp_dir().join(format!("tfs-teach-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&d);
            std::fs::create_dir_all(&d).unwrap();
            Self(d)
        }
    }
    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn hyper() -> Calibration {
        Calibration::paper_hypercatadioptric()
    }

    /// The default world rendered at the target by the hypercatadioptric camera.
    fn rendered_target() -> Image {
        let scenario = Scenario::from_toml_str(
            "start = [4, -9, 40]\n[camera]\nmodel = \"unified\"\nzeta = 0.9\n\
             f_px = 178.13692828863557\ncx = 400\ncy = 300\nwidth = 800\nheight = 600\n",
            "teach test",
        )
        .unwrap();
        let camera = scenario.camera_model().unwrap();
        let world = World::new(&scenario.world.settings(), 1).unwrap();
        let mut r = Renderer::new(camera, scenario.render.settings(), 1).unwrap();
        let mut image = Image::new(800, 600).unwrap();
        r.render(&world, PlanarPose::default(), 0, &mut image.view_mut())
            .unwrap();
        image
    }

    #[test]
    fn a_teach_directory_reads_back_as_written_and_its_points_are_keypoints() {
        let dir = TempDir::new("roundtrip");
        let teach =
            Teach::from_image(rendered_target(), hyper(), "rendered", Path::new("t")).unwrap();
        let k = teach.keypoints.as_ref().unwrap();
        assert!(k.len() > 1000, "{} keypoints", k.len());
        assert_eq!(teach.points.len(), MAX_FEATURES);
        // The strongest, under their keypoint index.
        let weakest_kept = teach
            .points
            .iter()
            .map(|p| k.keypoints[p.track_id as usize].response)
            .fold(f32::INFINITY, f32::min);
        let stronger_left_out = (0..k.len())
            .filter(|i| !teach.points.iter().any(|p| p.track_id as usize == *i))
            .filter(|&i| k.keypoints[i].response > weakest_kept)
            .count();
        assert_eq!(stronger_left_out, 0);
        teach.write(&dir.0).unwrap();
        for f in [TEACH_FILE, TEACH_IMAGE, KEYPOINTS_FILE, PREVIEW_FILE] {
            assert!(dir.0.join(f).is_file(), "{f}");
        }
        let back = Teach::load(&dir.0).unwrap();
        assert_eq!(back.points, teach.points);
        assert_eq!(back.calibration, teach.calibration);
        assert_eq!(back.keypoints, teach.keypoints);
        assert_eq!(
            back.image.as_ref().unwrap().data(),
            teach.image.as_ref().unwrap().data()
        );
    }

    #[test]
    fn bad_teach_images_and_files_get_clear_errors() {
        let path = Path::new("flat.png");
        let flat = Image::new(800, 600).unwrap();
        let e = Teach::from_image(flat, hyper(), "", path).unwrap_err();
        assert!(e.to_string().contains("only 0 keypoints"), "{e}");
        let small = Image::new(640, 480).unwrap();
        let e = Teach::from_image(small, hyper(), "", path).unwrap_err();
        assert!(e.to_string().contains("(640, 480)"), "{e}");

        let dir = TempDir::new("bad");
        let teach = Teach::from_image(rendered_target(), hyper(), "", path).unwrap();
        teach.write(&dir.0).unwrap();
        let file = dir.0.join(TEACH_FILE);
        let text = std::fs::read_to_string(&file).unwrap();
        let expect = |edited: String, words: &str| {
            std::fs::write(&file, edited).unwrap();
            let e = Teach::load(&dir.0).unwrap_err().to_string();
            assert!(e.contains(words), "{e}");
            assert!(e.contains("teach.toml") || e.contains("target.png"), "{e}");
        };
        expect(
            text.replace("contract_version = 1", "contract_version = 2"),
            "contract_version = 2",
        );
        expect(
            text.replace("width = 800", "width = 640"),
            "(800, 600) px but",
        );
        expect(format!("{text}\nbogus = 1\n"), "bogus");
        let first = teach.points[0];
        expect(
            text.replacen(
                &format!("track_id = {}\n", teach.points[1].track_id),
                &format!("track_id = {}\n", first.track_id),
                1,
            ),
            "appears twice",
        );
        std::fs::write(&file, &text).unwrap();
        let bin = dir.0.join(KEYPOINTS_FILE);
        let bytes = std::fs::read(&bin).unwrap();
        std::fs::write(&bin, &bytes[..bytes.len() - 10]).unwrap();
        let e = Teach::load(&dir.0).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
        std::fs::write(dir.0.join(TEACH_IMAGE), b"not a png").unwrap();
        let e = Teach::load(&dir.0).unwrap_err().to_string();
        assert!(e.contains("target.png"), "{e}");
    }
}
