//! `clickbait-edge bench-stream [--json]`: the WebRTC video path measured on
//! rendered scenario frames: libvpx's encode time per frame, and the latency
//! from a frame's capture to its decoding by a Rust viewer on loopback.

use anyhow::Context;
use clickbait_edge::scenario::{Phase, Scenario, ScenarioName, ScenarioSpec, DEFAULT_SEED};
use clickbait_edge::stream::vp8::{Encoder, EncoderConfig};
use clickbait_edge::stream::{rtp_timestamp, Overlay, StreamConfig, VideoHub, Viewer, ViewerEvent};
use image::RgbImage;
use serde_json::json;
use std::collections::HashMap;
use std::net::{Ipv4Addr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};

/// Arguments of `bench-stream`.
#[derive(clap::Args)]
pub struct Args {
    /// Frames streamed to the viewer (published at `--fps`).
    #[arg(long, default_value_t = 300)]
    frames: u64,
    /// Distinct frames rendered from car-chaser's train phase and cycled.
    #[arg(long, default_value_t = 60)]
    rendered: usize,
    /// Frame rate of the stream.
    #[arg(long, default_value_t = 30)]
    fps: u32,
    /// Target bit rate in kbit/s.
    #[arg(long, default_value_t = 2000)]
    bitrate_kbps: u32,
    /// libvpx encoder threads.
    #[arg(long, default_value_t = 1)]
    encoder_threads: u32,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Frames at the start of the stream left out of the latency figures: the
/// connection and the encoder's rate control settle there.
const WARMUP_FRAMES: u64 = 30;

/// Renders the frames, times the encoder on them alone, then streams them
/// through a [`VideoHub`] to one [`Viewer`] and times capture -> decoded.
/// A frame's capture time is the instant it is published (the frames are
/// rendered beforehand, so rendering is not counted); its decode time is
/// when the viewer's libvpx returned the picture.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.frames > WARMUP_FRAMES,
        "--frames must exceed {WARMUP_FRAMES}"
    );
    anyhow::ensure!(
        args.fps > 0 && args.rendered > 0,
        "--fps and --rendered must be positive"
    );
    let frames = render(args.rendered)?;
    let (width, height) = frames[0].dimensions();
    let config = EncoderConfig {
        width,
        height,
        fps: args.fps,
        bitrate_kbps: args.bitrate_kbps,
        threads: args.encoder_threads,
        keyframe_interval: 2 * args.fps,
    };
    let encode = time_encoder(&config, &frames)?;
    let stream = StreamConfig {
        bitrate_kbps: args.bitrate_kbps,
        encoder_threads: args.encoder_threads,
        ..StreamConfig::new(width, height, args.fps)
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("starting tokio")?;
    let (mut latency_ms, hub_stats, decoded) = runtime.block_on(stream_latency(stream, &args, &frames))?;
    latency_ms.sort_by(f64::total_cmp);
    let report = json!({
        "width": width,
        "height": height,
        "fps": args.fps,
        "bitrate_kbps": args.bitrate_kbps,
        "encoder_threads": args.encoder_threads,
        "encode_ms_median": percentile(&encode.wall_ms, 0.5),
        "encode_ms_p95": percentile(&encode.wall_ms, 0.95),
        "encode_cpu_ms_median": percentile(&encode.cpu_ms, 0.5),
        "encode_cpu_ms_p95": percentile(&encode.cpu_ms, 0.95),
        "encoded_kbit_per_s": encode.bytes as f64 * 8.0 / 1000.0 / encode.wall_ms.len() as f64 * args.fps as f64,
        "frames_published": args.frames,
        "frames_decoded": decoded,
        "latency_frames": latency_ms.len(),
        "latency_ms_median": percentile(&latency_ms, 0.5),
        "latency_ms_p95": percentile(&latency_ms, 0.95),
        "latency_ms_max": latency_ms.last().copied(),
        "hub": hub_stats,
    });
    if args.json {
        super::print_json(&report)
    } else {
        println!("{}", serde_json::to_string_pretty(&report)?);
        Ok(())
    }
}

/// The first `count` frames of car-chaser's train phase, 720x720.
fn render(count: usize) -> anyhow::Result<Vec<Arc<RgbImage>>> {
    let spec = ScenarioSpec {
        frames: count,
        ..ScenarioSpec::new(ScenarioName::CarChaser, Phase::Train, DEFAULT_SEED)
    };
    let scenario = Scenario::new(spec).context("planning car-chaser")?;
    Ok((0..count).map(|i| Arc::new(scenario.render(i).image)).collect())
}

/// Per-frame encoder times in milliseconds: wall clock, and the CPU time of
/// the encoding thread (what the encoder costs on a machine it shares).
struct EncodeTimes {
    wall_ms: Vec<f64>,
    cpu_ms: Vec<f64>,
    bytes: usize,
}

/// Encodes every frame twice over (the second pass is timed, so the rate
/// control has settled), RGB conversion included.
fn time_encoder(config: &EncoderConfig, frames: &[Arc<RgbImage>]) -> anyhow::Result<EncodeTimes> {
    let mut encoder = Encoder::new(config)?;
    let mut times = EncodeTimes {
        wall_ms: Vec::with_capacity(frames.len()),
        cpu_ms: Vec::with_capacity(frames.len()),
        bytes: 0,
    };
    for (pts, frame) in frames.iter().chain(frames).enumerate() {
        let (start, cpu_start) = (Instant::now(), thread_cpu_ms());
        let encoded = encoder.encode(frame, pts as i64, false)?;
        if pts >= frames.len() {
            times.wall_ms.push(start.elapsed().as_secs_f64() * 1e3);
            if let (Some(end), Some(start)) = (thread_cpu_ms(), cpu_start) {
                times.cpu_ms.push(end - start);
            }
            times.bytes += encoded.data.len();
        }
    }
    times.wall_ms.sort_by(f64::total_cmp);
    times.cpu_ms.sort_by(f64::total_cmp);
    Ok(times)
}

/// CPU time of the calling thread in milliseconds.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn thread_cpu_ms() -> Option<f64> {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid timespec to write to.
    let ok = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) } == 0;
    ok.then(|| t.tv_sec as f64 * 1e3 + t.tv_nsec as f64 / 1e6)
}

/// Not measured elsewhere.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn thread_cpu_ms() -> Option<f64> {
    None
}

/// Streams `args.frames` frames at `args.fps` to one viewer; the latencies
/// of the frames after the warm-up, the hub's counters, and how many frames
/// the viewer decoded.
async fn stream_latency(
    config: StreamConfig,
    args: &Args,
    frames: &[Arc<RgbImage>],
) -> anyhow::Result<(Vec<f64>, serde_json::Value, u64)> {
    let hub = VideoHub::new(config)?;
    let (mut viewer, offer) = Viewer::offer(SocketAddr::from((Ipv4Addr::LOCALHOST, 0))).await?;
    let answer = tokio::time::timeout(Duration::from_secs(10), hub.connect(offer))
        .await
        .context("signalling timed out")??;
    viewer.accept(answer).await?;
    // Wait for the viewer to connect before the clock starts.
    let waited = Instant::now();
    while hub.stats().viewers == 0 {
        anyhow::ensure!(
            waited.elapsed() < Duration::from_secs(10),
            "the viewer did not connect in 10 s"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }

    let published: Arc<Mutex<HashMap<u32, (u64, Instant)>>> = Arc::default();
    let publisher = {
        let (hub, published, frames) = (hub.clone(), Arc::clone(&published), frames.to_vec());
        let (count, fps) = (args.frames, args.fps);
        std::thread::spawn(move || {
            let period = Duration::from_secs(1) / fps;
            let start = Instant::now();
            for frame_id in 0..count {
                std::thread::sleep(
                    (start + period * frame_id as u32).saturating_duration_since(Instant::now()),
                );
                let image = Arc::clone(&frames[frame_id as usize % frames.len()]);
                let (now, captured) = (Instant::now(), SystemTime::now());
                published
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .insert(rtp_timestamp(captured), (frame_id, now));
                hub.publish(frame_id, captured, image, Overlay::default());
            }
        })
    };

    let mut latency_ms = Vec::new();
    let mut decoded = 0u64;
    let deadline = Duration::from_secs(args.frames / args.fps as u64 + 10);
    let watched = tokio::time::timeout(deadline, async {
        while let Some(event) = viewer.next().await {
            let ViewerEvent::Frame(frame) = event else {
                continue;
            };
            decoded += 1;
            let sent = published
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .get(&frame.rtp_timestamp)
                .copied();
            if let Some((frame_id, at)) = sent {
                if frame_id >= WARMUP_FRAMES {
                    latency_ms.push(frame.decoded.duration_since(at).as_secs_f64() * 1e3);
                }
                if frame_id == args.frames - 1 {
                    break;
                }
            }
        }
    })
    .await;
    publisher
        .join()
        .map_err(|_| anyhow::anyhow!("the publisher thread panicked"))?;
    if watched.is_err() {
        eprintln!("the last frame did not arrive within {deadline:?}; reporting what did");
    }
    let stats = serde_json::to_value(hub.stats())?;
    viewer.close().await?;
    anyhow::ensure!(
        !latency_ms.is_empty(),
        "the viewer decoded no frame after the warm-up"
    );
    Ok((latency_ms, stats, decoded))
}

/// The `q` quantile of sorted values (nearest rank).
fn percentile(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    Some(sorted[((last as f64 * q).round() as usize).min(last)])
}
