//! `clickbait-edge bench-serve [--seconds S] [--source SPEC] --json`: the
//! live edge measured through its own gRPC API on 127.0.0.1, in this
//! process: frames delivered to a subscriber per second while rounds run,
//! rounds per second, click -> box latency (a click on the newest frame
//! every `--click-every` seconds, at its centre, which keeps the user's
//! slot of the trainer busy) and the resident memory at the start and end.

use anyhow::Context;
use clickbait_edge::serve::{self, service, Options, Shutdown};
use clickbait_proto::v1 as pb;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tokio_stream::StreamExt;

/// Arguments of `bench-serve`.
#[derive(clap::Args)]
pub struct Args {
    /// Seconds measured (after the first frame arrives).
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// The frame source, as for `serve`.
    #[arg(long, default_value = "scenario:person-finder")]
    source: String,
    /// Replay rate, frames per second.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Seconds between clicks.
    #[arg(long, default_value_t = 1.0)]
    click_every: f64,
    /// Threads of the training pool.
    #[arg(long, default_value_t = 1)]
    train_threads: usize,
    /// Weights folder, as for `serve`.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// The resident set size of this process, MiB.
fn rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The `q`-quantile of sorted `values` (nearest rank).
fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    Some(sorted[((q * last as f64).round() as usize).min(last)])
}

/// Runs the benchmark.
pub fn run(args: Args) -> anyhow::Result<()> {
    let options = Options {
        source: args.source.parse()?,
        fps: args.fps,
        name: "bench".into(),
        models: args.models.clone(),
        train_threads: args.train_threads,
        ring_seconds: 3.0,
        test: None,
        seed: 1,
        // No WebRTC viewer here: the hub encodes nothing unwatched.
        max_viewers: 1,
    };
    let runtime = super::serve::network_runtime()?;
    let (trigger, shutdown) = Shutdown::pair();
    let started = serve::start(&options, shutdown).context("starting the edge")?;
    let measured = runtime.block_on(async {
        let (listener, local) = service::bind("127.0.0.1:0".parse()?).await?;
        let listen = service::Listen {
            listener,
            token: None,
            tls: None,
        };
        let server = tokio::spawn(service::serve(started.state.clone(), listen));
        let result = measure(&format!("http://{local}"), &args).await;
        trigger.fire();
        server.await??;
        result
    })?;
    drop(started);
    let json = serde_json::json!({
        "source": args.source,
        "seconds": measured.seconds,
        "frames_per_s": measured.frames as f64 / measured.seconds,
        "rounds_per_s": measured.rounds as f64 / measured.seconds,
        "clicks": measured.latencies_ms.len(),
        "click_ms_median": quantile(&measured.latencies_ms, 0.5),
        "click_ms_p95": quantile(&measured.latencies_ms, 0.95),
        "rss_mib_start": measured.rss_start,
        "rss_mib_end": rss_mib(),
        "train_threads": args.train_threads,
        "counters": measured.counters,
    });
    if args.json {
        super::print_json(&json)
    } else {
        println!("{}", serde_json::to_string_pretty(&json)?);
        Ok(())
    }
}

/// What one run saw.
struct Measured {
    seconds: f64,
    frames: u64,
    rounds: u64,
    latencies_ms: Vec<f64>,
    rss_start: Option<f64>,
    counters: Option<pb::Counters>,
}

async fn measure(url: &str, args: &Args) -> anyhow::Result<Measured> {
    let mut client = pb::edge_client::EdgeClient::connect(url.to_string()).await?;
    let mut updates = client.subscribe(pb::SubscribeRequest {}).await?.into_inner();
    let mut reports = client
        .training_reports(pb::TrainingReportsRequest {})
        .await?
        .into_inner();
    // The first frame may wait for the scenario's first render.
    let first = tokio::time::timeout(Duration::from_secs(120), updates.next())
        .await
        .context("no frame within 2 minutes")?
        .context("the update stream ended")??;
    let (w, h) = {
        let status = client.status(pb::StatusRequest {}).await?.into_inner();
        (status.frame_width as f64, status.frame_height as f64)
    };
    let rss_start = rss_mib();
    let began = Instant::now();
    let length = Duration::from_secs_f64(args.seconds);
    let click_every = Duration::from_secs_f64(args.click_every);
    let (mut frames, mut rounds, mut latencies_ms) = (0u64, 0u64, Vec::new());
    let mut newest = first.frame_id;
    let mut next_click = began;
    while began.elapsed() < length {
        if Instant::now() >= next_click {
            let sent = Instant::now();
            let request = pb::ClickRequest {
                frame_id: newest,
                x: w / 2.0,
                y: h / 2.0,
            };
            // A frame that just left the ring is not a measurement.
            if client.click(request).await.is_ok() {
                latencies_ms.push(sent.elapsed().as_secs_f64() * 1e3);
            }
            next_click += click_every;
        }
        let tick = tokio::time::sleep(Duration::from_millis(20));
        tokio::select! {
            update = updates.next() => {
                newest = update.context("the update stream ended")??.frame_id;
                frames += 1;
            }
            report = reports.next() => {
                if report.context("the report stream ended")??.ap.is_none() {
                    rounds += 1;
                }
            }
            _ = tick => {}
        }
    }
    let seconds = began.elapsed().as_secs_f64();
    let counters = client.status(pb::StatusRequest {}).await?.into_inner().counters;
    latencies_ms.sort_by(f64::total_cmp);
    Ok(Measured {
        seconds,
        frames,
        rounds,
        latencies_ms,
        rss_start,
        counters,
    })
}
