//! Reads an RTSP/H.264 camera for a while and reports, as JSON, what came:
//! the frame size, frames per second sustained, the decoder's and the RGB
//! conversion's milliseconds per frame, and the frames skipped or dropped.
//!
//! ```sh
//! /usr/bin/python3 scripts/rtsp_server.py --seq DIR --loop --fps 30 &   # prints its URL
//! cargo run --release -p clickbait-edge --example rtsp_probe -- URL --seconds 20
//! ```

use anyhow::{Context, Result};
use clap::Parser;
use clickbait_edge::source::rtsp::RtspSource;
use std::time::{Duration, Instant};

/// Measure an RTSP camera as the edge reads it.
#[derive(Parser)]
struct Args {
    /// The camera, `rtsp://[USER:PASSWORD@]host[:port]/path`.
    url: String,
    /// How long to read, from the first frame on.
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mut camera = RtspSource::open(&args.url).with_context(|| format!("opening {}", args.url))?;
    let first = camera
        .next_image()?
        .context("the stream ended before its first frame")?;
    let start = Instant::now();
    let mut frames = 0u64;
    while start.elapsed().as_secs_f64() < args.seconds {
        match camera.next_image()? {
            Some(_) => frames += 1,
            None => break,
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let stats = camera.stats();
    let per_frame = |total: Duration| 1e3 * total.as_secs_f64() / stats.decoded.max(1) as f64;
    let report = serde_json::json!({
        "url": camera.url(),
        "frame_size": first.dimensions(),
        "seconds": seconds,
        "frames_after_first": frames,
        "fps": frames as f64 / seconds,
        "decode_ms": per_frame(stats.decode_time),
        "convert_ms": per_frame(stats.convert_time),
        "received": stats.received,
        "decoded": stats.decoded,
        "skipped": stats.skipped,
        "dropped": stats.dropped,
    });
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
