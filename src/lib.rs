//! radiant: a Monte Carlo rendering server.
//!
//! - [`scene`]: the JSON scene format, validation, building a render scene;
//! - [`render`]: the renderer (pure, synchronous, rayon inside);
//! - [`image`]: tone mapping, PNG and EXR;
//! - [`report`]: error metrics against references;
//! - [`server`]: the HTTP service (axum), job queue, store and streams.
//!
//! Data flows one way: JSON → [`scene::SceneDesc`] → [`render::Scene`] →
//! passes into a [`render::Film`] → snapshots → encoders.

pub mod cli;
pub mod image;
pub mod render;
pub mod report;
pub mod scene;
pub mod server;
