//! Image I/O: [`read`] for inputs, [`write`] for layers, views and reports.

pub mod read;
pub mod write;

pub use read::{read_image, InputImage, InputInfo, ReadOptions, SampleRule};
