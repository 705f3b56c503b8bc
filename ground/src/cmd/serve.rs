//! `clickbait-ground serve [--listen ADDR] [--edge URL]... [--token T]
//! [--journal FILE] [--web DIR]`: the ground station until Ctrl-C or SIGTERM. Prints
//! `open http://ADDR/` on stdout once it accepts connections.

use anyhow::Context;
use clickbait_edge::serve::Shutdown;
use std::net::SocketAddr;
use std::path::PathBuf;

/// Arguments of `serve`.
#[derive(clap::Args)]
pub struct Args {
    /// Address of the page and its API.
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    /// An edge to link to (`http://host:port`), repeated for a fleet; more
    /// can be added from the page.
    #[arg(long = "edge")]
    edges: Vec<String>,
    /// The bearer token of the --edge edges (`serve --token` on the edge).
    #[arg(long)]
    token: Option<String>,
    /// The flight journal (SQLite; created if missing): every acknowledged
    /// click, undo, round and model version of this run, as a new flight.
    #[arg(long)]
    journal: Option<PathBuf>,
    /// Serve the page from this folder instead of the copy built in.
    #[arg(long)]
    web: Option<PathBuf>,
}

/// Runs the station until Ctrl-C or SIGTERM.
pub fn run(args: Args) -> anyhow::Result<()> {
    let flight = super::flight(args.journal)?;
    super::runtime()?.block_on(async {
        let fleet = super::fleet(&flight);
        for url in &args.edges {
            fleet
                .add(url, args.token.as_deref())
                .with_context(|| format!("--edge {url}"))?;
        }
        super::station(args.listen, fleet, super::web(args.web), flight, Shutdown::pair()).await
    })
}
