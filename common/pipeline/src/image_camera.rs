//! The image camera (`camera.output = "images"`): the scenario's world (`[world]`) rendered
//! through the camera model (`[camera]`, `[render]`): the teach image at the target, then one
//! image per frame from the robot's pose. With `[images]` the target image comes from a teach
//! directory instead, the frames from a recording, and every frame can be recorded
//! ([`crate::recording`]). What turns the images into features is [`crate::image_tracking`],
//! in the same process (the in-process runner) or in the tracker process (a multi-process
//! run). The ground truth the renderer knows is never used there.

use std::path::PathBuf;

use thiserror::Error;
use trifocal_geometry::camera::{Calibration, Camera};
use trifocal_geometry::tensor::PlanarPose;
use trifocal_vision::image::{Image, ImageError, ImageView, ImageViewMut};
use trifocal_vision::render::{RenderError, Renderer, World};

use crate::recording::{Recorder, Recording, RecordingError};
use crate::scenario::Scenario;
use crate::teach::{Teach, TeachError};

/// The noise frame of the teach image (any number no run frame takes).
const TEACH_FRAME: u64 = u64::MAX;

#[derive(Debug, Error)]
pub enum ImageCameraError {
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("images.teach: {0}")]
    Teach(#[from] TeachError),
    #[error(
        "the teach directory {} was taken with another calibration than the run's [camera] \
         (teach: {teach}; run: {run}): teach again, or run with the teach file's calibration",
        dir.display()
    )]
    OtherCalibration {
        dir: PathBuf,
        teach: String,
        run: String,
    },
    #[error(
        "images.replay = {:?} needs a teach image: set images.teach (a directory written by \
         `trifocal-servo teach`), or put one in the recording's teach/",
        dir.display().to_string()
    )]
    NoTeach { dir: PathBuf },
    #[error("the recording cannot be written: {0}")]
    Record(String),
}

impl From<ImageError> for ImageCameraError {
    fn from(e: ImageError) -> Self {
        Self::Render(e.into())
    }
}

/// Where the frames come from.
enum Frames {
    /// The world, rendered from the robot's pose.
    Rendered {
        world: Box<World>,
        renderer: Box<Renderer>,
        start: PlanarPose,
    },
    /// A recording, frame by frame (the pose is the plant's, which follows the recording).
    Replayed { recording: Recording, buffer: Image },
}

/// Renders the scenario's world, or plays a recording.
pub struct ImageCamera {
    camera: Camera,
    /// The run's calibration as given (the teach directory records it).
    calibration: Calibration,
    frames: Frames,
    /// The teach image, when it is not rendered.
    teach: Option<Image>,
    recorder: Option<Recorder>,
}

impl ImageCamera {
    /// The camera of a (validated) scenario: generating the world's textures takes about a
    /// second (not done when the frames are replayed and the teach image loaded).
    pub fn new(scenario: &Scenario, camera: Camera) -> Result<Self, ImageCameraError> {
        let images = &scenario.images;
        let teach = match images.teach_dir() {
            Some(dir) if images.teach.is_some() || dir.is_dir() => {
                let teach = Teach::load(&dir)?;
                if teach.calibration != scenario.camera.calibration {
                    let show = |c| toml::to_string(c).unwrap_or_default().replace('\n', " ");
                    return Err(ImageCameraError::OtherCalibration {
                        dir,
                        teach: show(&teach.calibration),
                        run: show(&scenario.camera.calibration),
                    });
                }
                Some(teach.image(&dir)?.clone())
            }
            _ => None,
        };
        let frames = match &images.replay {
            Some(dir) => {
                if teach.is_none() {
                    return Err(ImageCameraError::NoTeach { dir: dir.clone() });
                }
                Frames::Replayed {
                    recording: Recording::open(dir)?,
                    buffer: Image::new(camera.width(), camera.height())?,
                }
            }
            None => Frames::Rendered {
                world: Box::new(World::new(&scenario.world.settings(), scenario.seed)?),
                renderer: Box::new(Renderer::new(
                    camera,
                    scenario.render.settings(),
                    scenario.seed,
                )?),
                start: scenario.start_pose(),
            },
        };
        let recorder = match &images.record {
            None => None,
            Some(dir) => {
                // The scenario a replay of this recording runs: `replay` gives it the images (a
                // moved recording must not point at where it was).
                let mut replayed = scenario.clone();
                replayed.images = Default::default();
                let text = replayed
                    .to_toml_string()
                    .map_err(|e| ImageCameraError::Record(e.to_string()))?;
                Some(Recorder::create(dir, &text)?)
            }
        };
        Ok(Self {
            camera,
            calibration: scenario.camera.calibration.clone(),
            frames,
            teach,
            recorder,
        })
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The frames of the recording it replays (`None`: it renders without end).
    pub fn frames(&self) -> Option<u64> {
        match &self.frames {
            Frames::Rendered { .. } => None,
            Frames::Replayed { recording, .. } => Some(recording.frames.len() as u64),
        }
    }

    /// The teach image p'': the view from the target pose (or the teach directory's).
    pub fn render_target(&mut self, image: &mut ImageViewMut<'_>) -> Result<(), ImageCameraError> {
        match (&self.teach, &mut self.frames) {
            (Some(teach), _) => copy_rows(&teach.view(), image),
            (
                None,
                Frames::Rendered {
                    world, renderer, ..
                },
            ) => renderer.render(world, PlanarPose::default(), TEACH_FRAME, image)?,
            (None, Frames::Replayed { .. }) => unreachable!("a replay has a teach image (new)"),
        }
        if let Some(r) = &self.recorder {
            r.teach(&image.as_view(), &self.calibration)?;
        }
        Ok(())
    }

    /// The initial image: frame 0, at the placement.
    pub fn render_initial(&mut self, image: &mut ImageViewMut<'_>) -> Result<(), ImageCameraError> {
        let start = match &self.frames {
            Frames::Rendered { start, .. } => *start,
            Frames::Replayed { .. } => PlanarPose::default(),
        };
        self.produce(start, 0, image)
    }

    /// Frame `seq` at `time_s`, seen from `pose` (its sensor noise is the frame's); recorded
    /// when the run records.
    pub fn render(
        &mut self,
        pose: PlanarPose,
        seq: u64,
        time_s: f64,
        image: &mut ImageViewMut<'_>,
    ) -> Result<(), ImageCameraError> {
        self.produce(pose, seq, image)?;
        if let Some(r) = &mut self.recorder {
            r.frame(seq, time_s, pose, &image.as_view())?;
        }
        Ok(())
    }

    fn produce(
        &mut self,
        pose: PlanarPose,
        seq: u64,
        image: &mut ImageViewMut<'_>,
    ) -> Result<(), ImageCameraError> {
        match &mut self.frames {
            Frames::Rendered {
                world, renderer, ..
            } => renderer.render(world, pose, seq, image)?,
            Frames::Replayed { recording, buffer } => {
                recording.read(seq, buffer)?;
                copy_rows(&buffer.view(), image);
            }
        }
        Ok(())
    }
}

/// `from` into `to` (of the same size), row by row: a loaned or received sample may have a
/// stride of its own.
pub(crate) fn copy_rows(from: &ImageView<'_>, to: &mut ImageViewMut<'_>) {
    for j in 0..from.height().min(to.height()) {
        let row = from.row(j);
        let dst = to.row_mut(j);
        let n = row.len().min(dst.len());
        dst[..n].copy_from_slice(&row[..n]);
    }
}
