//! `clickbait-edge serve [--listen ADDR] [--source SPEC] [--fps F] [--token T]
//! [--name NAME] [--max-viewers N]`: the live edge server (gRPC,
//! `clickbait.v1.Edge`, with WebRTC video signalled through its `Offer`), until
//! Ctrl-C or SIGTERM. Prints `listening on ADDR` on stdout once it accepts
//! calls.

use anyhow::Context;
use clickbait_edge::serve::{self, service, Options, Shutdown};
use clickbait_edge::source::SourceSpec;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use tokio::signal::unix::{signal, SignalKind};

/// Arguments of `serve`.
#[derive(clap::Args)]
pub struct Args {
    /// Address to listen on; without --token it must be a loopback address.
    #[arg(long, default_value = "127.0.0.1:50051")]
    listen: SocketAddr,
    /// The frame source: a sequence folder, scenario:car-chaser or
    /// scenario:person-finder (rendered once, then replayed), or rtsp://URL.
    #[arg(long, default_value = "scenario:person-finder")]
    source: String,
    /// Replay rate of a folder or scenario, frames per second.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Every call must carry `authorization: Bearer T`; allows listening
    /// beyond loopback.
    #[arg(long)]
    token: Option<String>,
    /// The edge's name, reported in Status with a stable id.
    #[arg(long, default_value = "edge")]
    name: String,
    /// Folder with ssd-light-fine.safetensors (+ .json) and
    /// segmenter.safetensors; by default those next to the executable, else
    /// the built-in ones.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Threads of the training pool.
    #[arg(long, default_value_t = 1)]
    train_threads: usize,
    /// Seconds of past frames a click may name.
    #[arg(long, default_value_t = 3.0)]
    ring_seconds: f64,
    /// A sequence folder to evaluate each new model's AP on (reported in
    /// TrainingReports).
    #[arg(long)]
    test: Option<PathBuf>,
    /// With --test: seconds between evaluations at least.
    #[arg(long, default_value_t = 10.0)]
    test_every: f64,
    /// TLS certificate (PEM); with --tls-key, the server speaks TLS.
    #[arg(long, requires = "tls_key")]
    tls_cert: Option<PathBuf>,
    /// TLS private key (PEM).
    #[arg(long, requires = "tls_cert")]
    tls_key: Option<PathBuf>,
    /// Seed of the rounds' augmentation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// WebRTC viewers served at once; more offers are refused.
    #[arg(long, default_value_t = 4)]
    max_viewers: usize,
}

/// Runs the server until Ctrl-C or SIGTERM.
pub fn run(args: Args) -> anyhow::Result<()> {
    serve::auth::check_listen(args.listen, args.token.as_deref())?;
    let source: SourceSpec = args.source.parse()?;
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(cert), Some(key)) => {
            let read = |p: &PathBuf| std::fs::read(p).with_context(|| format!("reading {}", p.display()));
            Some(tonic::transport::Identity::from_pem(read(cert)?, read(key)?))
        }
        _ => None,
    };
    let test_every = Duration::try_from_secs_f64(args.test_every).context("--test-every: seconds")?;
    let options = Options {
        source,
        fps: args.fps,
        name: args.name,
        models: args.models,
        train_threads: args.train_threads,
        ring_seconds: args.ring_seconds,
        test: args.test.map(|dir| (dir, test_every)),
        seed: args.seed,
        max_viewers: args.max_viewers,
    };
    let runtime = network_runtime()?;
    let (trigger, shutdown) = Shutdown::pair();
    eprintln!("serve: loading models and opening {}", options.source);
    let started = serve::start(&options, shutdown).context("starting the edge")?;
    runtime.block_on(async {
        let (listener, local) = service::bind(args.listen)
            .await
            .with_context(|| format!("listening on {}", args.listen))?;
        // Before the line that says it serves: a SIGTERM from then on
        // shuts down gracefully rather than killing the process.
        let mut terminate = signal(SignalKind::terminate()).context("listening for SIGTERM")?;
        println!("listening on {local}");
        let server = service::serve(
            started.state.clone(),
            service::Listen {
                listener,
                token: args.token,
                tls,
            },
        );
        let mut server = std::pin::pin!(server);
        tokio::select! {
            result = &mut server => return result.context("serving"),
            interrupted = tokio::signal::ctrl_c() => interrupted.context("listening for Ctrl-C")?,
            _ = terminate.recv() => {}
        }
        // Graceful: streams end, calls in flight finish, then the threads stop.
        eprintln!("serve: shutting down");
        trigger.fire();
        server.await.context("serving")
    })?;
    drop(started);
    Ok(())
}

/// The async runtime of the edge's network side: one worker is enough,
/// since the CPU work runs on the pipeline's own threads.
pub(crate) fn network_runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting the async runtime")
}
