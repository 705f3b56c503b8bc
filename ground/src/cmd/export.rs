//! `clickbait-ground export`: a flight's labels from the journal as COCO,
//! Pascal VOC or YOLO files in a folder.

use anyhow::{bail, Context, Result};
use clickbait_ground::export::{self, Format};
use clickbait_ground::journal::{FlightId, Journal};
use std::path::PathBuf;

/// The flags of `export`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The ground station's journal (its `--journal` file).
    #[arg(long)]
    journal: PathBuf,
    /// The flight to export (default: the latest).
    #[arg(long)]
    flight: Option<i64>,
    /// The layout: coco, voc or yolo.
    #[arg(long, value_parser = parse_format)]
    format: Format,
    /// The folder to write (created; must be empty).
    #[arg(long)]
    out: PathBuf,
}

fn parse_format(s: &str) -> Result<Format, String> {
    s.parse().map_err(|e: export::ExportError| e.to_string())
}

/// Runs `export`: prints one line saying what it wrote.
pub fn run(args: Args) -> Result<()> {
    if !args.journal.is_file() {
        bail!("no journal at {}", args.journal.display());
    }
    let journal = Journal::open(&args.journal)?;
    let flight = match args.flight {
        Some(id) => {
            let flight = FlightId(id);
            if !journal.flights()?.iter().any(|f| f.id == flight) {
                bail!("the journal {} has no flight {id}", args.journal.display());
            }
            flight
        }
        None => journal
            .latest_flight()?
            .with_context(|| format!("the journal {} has no flight yet", args.journal.display()))?,
    };
    let summary = export::to_dir(&journal, flight, args.format, &args.out)
        .with_context(|| format!("exporting flight {flight} as {}", args.format.as_str()))?;
    println!(
        "flight {flight}: {} images as {} in {} ({} negative frames left out, {} with a box outside the frame)",
        summary.images,
        args.format.as_str(),
        args.out.display(),
        summary.negatives,
        summary.skipped
    );
    Ok(())
}
