//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod http;
pub mod meshes;
pub mod process;
pub mod proxy;
pub mod server;
pub mod stats;
