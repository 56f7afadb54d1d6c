//! The pipeline of trifocal visual servoing as library stages, with no IPC: the synthetic
//! camera (ideal features, or rendered images and the tracker), the tensor estimation, the virtual target + control, and the plant, each a plain
//! `step(input) -> output`; the in-process lockstep runner that chains them; and the writers of
//! a run's outputs. The services wrap these same stages, so in-process and multi-process runs
//! share every line of logic.

pub mod accuracy;
pub mod camera;
pub mod control_stage;
pub mod frame;
pub mod guard;
pub mod image_camera;
pub mod image_tracking;
pub mod output;
pub mod plant;
pub mod recording;
pub mod replay_report;
pub mod report;
pub mod runner;
pub mod scenario;
pub mod steps;
pub mod still;
pub mod sweep;
pub mod teach;
pub mod tensor_stage;
