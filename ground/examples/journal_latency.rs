//! How long the journal's durable writes take on this disk: 200
//! `record_click` calls and 100 `record_trained_frame` calls with a 60 kB
//! frame, each one committed and fsync'd, into a new journal in DIR.
//!
//! `cargo run -p clickbait-ground --example journal_latency -- DIR` (the
//! time is SQLite's and the disk's: SQLite is built optimised either way)

use clickbait_ground::journal::{BBox, ClickKind, FrameKind, Journal, NewClick, TrainedFrame};
use std::time::Instant;

const CLICKS: u64 = 200;
const FRAMES: u64 = 100;

/// The median, 95th percentile and largest of `ms`.
fn summary(mut ms: Vec<f64>) -> String {
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    format!(
        "median {:.2} ms, p95 {:.2} ms, max {:.2} ms",
        at(0.5),
        at(0.95),
        at(1.0)
    )
}

fn main() -> anyhow::Result<()> {
    let dir = std::env::args()
        .nth(1)
        .ok_or_else(|| anyhow::anyhow!("usage: journal_latency DIR"))?;
    let journal = Journal::open(std::path::Path::new(&dir).join("latency.db"))?;
    let flight = journal.begin_flight()?;
    let bbox = BBox {
        x: 1.0,
        y: 2.0,
        w: 30.0,
        h: 40.0,
    };
    let mut clicks = Vec::new();
    for i in 0..CLICKS {
        let click = NewClick {
            edge: "e1".into(),
            frame_id: i,
            x: 10.0,
            y: 20.0,
            kind: ClickKind::Click,
            bbox: Some(bbox),
            edge_click: Some(i + 1),
        };
        let start = Instant::now();
        journal.record_click(flight, &click)?;
        clicks.push(start.elapsed().as_secs_f64() * 1e3);
    }
    let mut frames = Vec::new();
    for i in 0..FRAMES {
        let frame = TrainedFrame {
            edge: "e1".into(),
            edge_click: 1,
            frame_id: i,
            kind: FrameKind::Track,
            bbox,
            width: 720,
            height: 720,
            jpeg: vec![0x55; 60_000],
        };
        let start = Instant::now();
        journal.record_trained_frame(flight, &frame)?;
        frames.push(start.elapsed().as_secs_f64() * 1e3);
    }
    println!("record_click ({CLICKS}): {}", summary(clicks));
    println!("record_trained_frame, 60 kB ({FRAMES}): {}", summary(frames));
    Ok(())
}
