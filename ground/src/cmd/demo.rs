//! `clickbait-ground demo [--listen ADDR] [--scenario person-finder|car-chaser]
//! [--test] [--journal FILE]`: an edge in this process on the built-in scenario (its CPU
//! work on its own threads, its gRPC on a loopback port) and a ground
//! station linked to it. Prints `open http://ADDR/` once it accepts
//! connections.

use anyhow::Context;
use clickbait_edge::scenario::{Phase, Scenario, ScenarioName, ScenarioSpec, DEFAULT_SEED};
use clickbait_edge::serve::{self, service, Options, Shutdown};
use clickbait_edge::source::SourceSpec;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Address of the page and its API (port 0: any free port, printed).
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    /// The built-in scenario the edge replays (its train phase).
    #[arg(long, default_value = "person-finder", value_parser = ["person-finder", "car-chaser"])]
    scenario: String,
    /// Replay a sequence folder instead of the scenario.
    #[arg(long)]
    source: Option<PathBuf>,
    /// Replay rate, frames per second.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Render the scenario's test phase and report each new model's AP on it.
    #[arg(long)]
    test: bool,
    /// With --test: seconds between evaluations at least.
    #[arg(long, default_value_t = 10.0)]
    test_every: f64,
    /// The flight journal, as for `serve`; the demo always keeps one, so
    /// that its page's exports have a flight to export.
    #[arg(long, default_value = "out/demo-journal.sqlite")]
    journal: PathBuf,
    /// Serve the page from this folder instead of the copy built in.
    #[arg(long)]
    web: Option<PathBuf>,
}

/// Runs the edge and the station until Ctrl-C or SIGTERM.
pub fn run(args: Args) -> anyhow::Result<()> {
    let name = ScenarioName::ALL
        .into_iter()
        .find(|n| n.as_str() == args.scenario)
        .with_context(|| format!("no scenario {:?}", args.scenario))?;
    let test_every = Duration::try_from_secs_f64(args.test_every).context("--test-every: seconds")?;
    // Kept until the end: the edge reads it at every evaluation.
    let test_dir = args
        .test
        .then(tempfile::tempdir)
        .transpose()
        .context("a temporary folder")?;
    if let Some(dir) = &test_dir {
        eprintln!("demo: rendering the {} test phase", name.as_str());
        Scenario::new(ScenarioSpec::new(name, Phase::Test, DEFAULT_SEED))?
            .write(dir.path(), |_, _| {})
            .context("rendering the test phase")?;
    }
    let options = Options {
        source: args.source.map_or(SourceSpec::Scenario(name), SourceSpec::Folder),
        fps: args.fps,
        name: format!("demo-{}", name.as_str()),
        models: None,
        train_threads: 1,
        ring_seconds: 3.0,
        test: test_dir.as_ref().map(|d| (d.path().to_path_buf(), test_every)),
        seed: 1,
        max_viewers: 4,
    };
    if let Some(folder) = args.journal.parent().filter(|f| !f.as_os_str().is_empty()) {
        std::fs::create_dir_all(folder).with_context(|| format!("creating {}", folder.display()))?;
    }
    let flight = super::flight(Some(args.journal))?;
    let runtime = super::runtime()?;
    let (trigger, shutdown) = Shutdown::pair();
    eprintln!("demo: loading models and opening {}", options.source);
    let started = serve::start(&options, shutdown.clone()).context("starting the edge")?;
    runtime.block_on(async {
        let (listener, local) = service::bind(SocketAddr::from(([127, 0, 0, 1], 0)))
            .await
            .context("the edge's port")?;
        let edge = tokio::spawn(service::serve(
            started.state.clone(),
            service::Listen {
                listener,
                token: None,
                tls: None,
            },
        ));
        let fleet = super::fleet(&flight);
        fleet.add(&format!("http://{local}"), None)?;
        super::station(
            args.listen,
            fleet,
            super::web(args.web),
            flight,
            (trigger, shutdown),
        )
        .await?;
        edge.await
            .context("the edge's server")?
            .context("the edge's server")
    })?;
    drop(started);
    Ok(())
}
