//! Every integration test, as one test binary: one link of the library,
//! tokio, axum and sqlx instead of one per file. Each module is one subject;
//! `common/` holds what they share.

mod common;

mod adaptive;
mod agreement;
mod cli;
mod control_variates;
mod convergence;
mod dashboard_browser;
mod envmap;
mod estimators;
mod farm;
mod gltf;
mod gltf_channels;
mod hard_cases;
mod materials;
mod references;
mod report;
mod serve_cli;
mod server_api;
mod server_auth;
mod server_contract;
mod server_door;
mod server_faults;
mod server_gltf;
mod server_reports;
mod server_restart;
mod server_socket;
