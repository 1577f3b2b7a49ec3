//! The HTTP service (placeholder until the server lands).

/// Options of `radiant serve`.
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: String,
    /// Where jobs and images are stored.
    #[arg(long, default_value = "data")]
    pub data_dir: std::path::PathBuf,
}

/// Runs the server until SIGINT/SIGTERM.
pub fn run(_args: ServeArgs) -> anyhow::Result<()> {
    anyhow::bail!("the server is not built yet")
}
