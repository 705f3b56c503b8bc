//! `clickbait-ground`: the ground station's command line, a thin layer over
//! the library (one module per subcommand in `cmd/`).

mod cmd;

use clap::{Parser, Subcommand};

/// The ClickBAIT ground station.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Writes a flight's labels, with every trained frame, as COCO, VOC or YOLO.
    Export(cmd::export::Args),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Export(args) => cmd::export::run(args),
    }
}
