//! The subcommands, each a thin layer over the library; errors get their
//! context here (anyhow), the library's stay typed.

pub mod demo;
pub mod export;
pub mod serve;

use anyhow::Context;
use clickbait_edge::serve::{Shutdown, ShutdownTrigger};
use clickbait_ground::fleet::Fleet;
use clickbait_ground::flight::FlightLog;
use clickbait_ground::http::{self, AppState, Web};
use clickbait_ground::journal::Journal;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

/// The async runtime: two workers (the edge's CPU work, in `demo`, runs on
/// its own threads).
fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")
}

/// Where the page comes from: `--web DIR`, else the embedded copy.
fn web(dir: Option<PathBuf>) -> Web {
    dir.map_or(Web::Embedded, Web::Dir)
}

/// The fleet, with `flight` (if any) recording its reports and trained
/// frames; before any edge is added, so every link follows them.
fn fleet(flight: &Option<Arc<FlightLog>>) -> Arc<Fleet> {
    let fleet = Fleet::new();
    if let Some(log) = flight {
        log.attach(&fleet);
    }
    fleet
}

/// A new flight in the journal at `path`, if one is given.
fn flight(path: Option<PathBuf>) -> anyhow::Result<Option<Arc<FlightLog>>> {
    let Some(path) = path else { return Ok(None) };
    let journal = Journal::open(&path).with_context(|| format!("opening the journal {}", path.display()))?;
    let log = FlightLog::begin(Arc::new(journal)).context("beginning a flight")?;
    eprintln!("ground: flight {} in {}", log.flight(), path.display());
    Ok(Some(Arc::new(log)))
}

/// Serves the station over `fleet` on `listen`, printing `open URL` on
/// stdout once it accepts connections, until Ctrl-C or SIGTERM fires
/// `trigger`; then waits for the requests in flight and ends the links.
async fn station(
    listen: SocketAddr,
    fleet: Arc<Fleet>,
    web: Web,
    flight: Option<Arc<FlightLog>>,
    (trigger, shutdown): (ShutdownTrigger, Shutdown),
) -> anyhow::Result<()> {
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .with_context(|| format!("listening on {listen}"))?;
    let local = listener.local_addr().context("the listening address")?;
    println!("open http://{local}/");
    let state = AppState::new(fleet.clone(), web, flight, shutdown);
    let server = http::serve(listener, state);
    let mut server = std::pin::pin!(server);
    tokio::select! {
        result = &mut server => result.context("serving")?,
        result = stop_signal() => {
            result?;
            eprintln!("ground: shutting down");
            trigger.fire();
            server.await.context("serving")?;
        }
    }
    fleet.clear();
    Ok(())
}

/// Resolves on Ctrl-C or SIGTERM.
async fn stop_signal() -> anyhow::Result<()> {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("listening for SIGTERM")?;
    tokio::select! {
        result = tokio::signal::ctrl_c() => result.context("listening for Ctrl-C"),
        _ = term.recv() => Ok(()),
    }
}
