//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod process;
pub mod server;
pub mod stats;
