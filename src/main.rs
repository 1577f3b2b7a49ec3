//! `radiant`: serve, worker, render, compare.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "radiant",
    version,
    about = "A Monte Carlo rendering server and command-line renderer"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Start the HTTP rendering service.
    Serve(radiant::server::ServeArgs),
    /// Render batches of the jobs of a farm's PostgreSQL database (no HTTP
    /// API): start any number, on any number of machines.
    Worker(radiant::server::WorkerArgs),
    /// Render one image.
    Render(radiant::cli::render::RenderArgs),
    /// Compare strategies × samplers on one scene by efficiency against a
    /// reference: table, CSV, Markdown and an error-against-time plot.
    Compare(radiant::cli::compare::CompareArgs),
    /// Ask a running server's /healthz; exit 0 when it is healthy (for a
    /// container HEALTHCHECK).
    Healthcheck(radiant::server::HealthcheckArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Serve(args) => radiant::server::run(args),
        Command::Worker(args) => radiant::server::run_worker(args),
        Command::Render(args) => radiant::cli::render::command(args),
        Command::Compare(args) => radiant::cli::compare::command(args),
        Command::Healthcheck(args) => radiant::server::healthcheck(args),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
