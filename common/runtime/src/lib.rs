//! What the services (camera, tensor, control, plant) share around the pipeline's stages. For
//! now: [`convert`], the one place where the stages' plain types meet the message contract of
//! `trifocal_msgs`.

pub mod convert;
