//! trifocal-servo: image-based pose regulation of a wheeled robot with the trifocal tensor and a
//! virtual target. This umbrella crate re-exports the workspace libraries.

pub use trifocal_control as control;
pub use trifocal_geometry as geometry;
pub use trifocal_pipeline as pipeline;
