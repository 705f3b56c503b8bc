//! `clickbait-ground`: the ground station (`serve`) and the one-command demo
//! with an edge in the same process (`demo`), and the export of a flight's
//! labels from the journal (`export`).

mod cmd;

use clap::Parser;

#[derive(Parser)]
#[command(name = "clickbait-ground", version, about = "ClickBAIT ground station")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// The ground station: the operator's page and its API, linked to edges.
    Serve(cmd::serve::Args),
    /// A ground station with an edge in the same process on a built-in
    /// scenario; prints the URL to open.
    Demo(cmd::demo::Args),
    /// Writes a flight's labels, with every trained frame, as COCO, VOC or YOLO.
    Export(cmd::export::Args),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Serve(args) => cmd::serve::run(args),
        Command::Demo(args) => cmd::demo::run(args),
        Command::Export(args) => cmd::export::run(args),
    }
}
