//! `clickbait-edge`: the edge server and the offline tools, a thin command
//! line over the `clickbait_edge` library. Results go to stdout (exactly one
//! JSON object with `--json`); logs and progress bars go to stderr.

mod cmd;

use clap::{Parser, Subcommand};

/// ClickBAIT edge: train an object detector in flight from single clicks.
#[derive(Parser)]
#[command(name = "clickbait-edge", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// VOC2007 AP of a detections CSV against a sequence folder's ground truth.
    Ap(cmd::ap::Args),
    /// Median times of an online round, inference and tracking (`--json`).
    Bench(cmd::bench::Args),
    /// The live edge measured through its gRPC API: fps, rounds/s, click latency, memory (`--json`).
    BenchServe(cmd::bench_serve::Args),
    /// VP8 encode time and capture -> decoded latency of the WebRTC stream on loopback (`--json`).
    BenchStream(cmd::bench_stream::Args),
    /// Run the detector on every frame of a sequence folder into a detections CSV.
    Detect(cmd::detect::Args),
    /// Inspect a sequence folder: frames, size, target frames.
    Inspect(cmd::inspect::Args),
    /// Pretrain a network on rendered data (`pretrain detector`, `pretrain segmenter`).
    Pretrain(cmd::pretrain::Args),
    /// The ToOT benchmark of one training strategy (`--json`).
    Toot(cmd::toot::Args),
    /// Every strategy on each scenario: the paper's Table I (`--json`).
    TootCompare(cmd::toot_compare::Args),
    /// Track a target through a sequence folder: the scripted user, or one box followed (`--init-box`).
    Track(cmd::track::Args),
    /// Render a built-in scenario (or all four) into sequence folders.
    Scenario(cmd::scenario::Args),
    /// The live edge server: gRPC API over the detector trained in flight.
    Serve(cmd::serve::Args),
    /// The click segmenter on a sequence folder (scored) or on one image.
    Segment(cmd::segment::Args),
}

fn main() -> anyhow::Result<()> {
    keep_freed_memory();
    match Cli::parse().command {
        Command::Ap(args) => cmd::ap::run(args),
        Command::Bench(args) => cmd::bench::run(args),
        Command::BenchServe(args) => cmd::bench_serve::run(args),
        Command::BenchStream(args) => cmd::bench_stream::run(args),
        Command::Detect(args) => cmd::detect::run(args),
        Command::Inspect(args) => cmd::inspect::run(args),
        Command::Pretrain(args) => cmd::pretrain::run(args),
        Command::Toot(args) => cmd::toot::run(args),
        Command::TootCompare(args) => cmd::toot_compare::run(args),
        Command::Track(args) => cmd::track::run(args),
        Command::Scenario(args) => cmd::scenario::run(args),
        Command::Serve(args) => cmd::serve::run(args),
        Command::Segment(args) => cmd::segment::run(args),
    }
}

/// Tells glibc's allocator to keep freed memory for reuse rather than hand
/// it back to the kernel. Every candle op allocates its output, and a
/// training round frees and reallocates tens of megabytes of activations and
/// gradients: with glibc's defaults (large blocks mmapped, the heap trimmed
/// on free) each reuse is a fresh page-faulting mapping, and the kernel's
/// share of a round's CPU time was 15 %; with these settings 3 %.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    // SAFETY: mallopt only changes allocator parameters; it is called before
    // any thread is started. A refusal (return 0) leaves the defaults.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

/// Elsewhere the system allocator keeps its defaults.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}
