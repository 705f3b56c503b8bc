//! `clickbait-edge toot` end to end with the tiny detector: a sequence
//! folder split in time, the contract's JSON keys, `rounds.csv` and the
//! final model; `toot-compare`'s table and figures.

use clickbait_edge::detect::SsdConfig;
use clickbait_edge::geometry::BBox;
use clickbait_edge::sequence::SequenceWriter;
use clickbait_edge::toot::plot;
use clickbait_edge::train::{checkpoint, AdamParams, Trainer};
use image::{Rgb, RgbImage};
use std::path::{Path, PathBuf};
use std::process::Command;

const FRAMES: usize = 10;

/// A bright square drifting over a gradient, present on every frame.
fn write_sequence(dir: &Path) {
    let writer = SequenceWriter::create(dir, FRAMES).unwrap();
    let mut truth = Vec::new();
    for i in 0..FRAMES {
        let square = BBox::new(20.0 + 3.0 * i as f64, 30.0, 24.0, 20.0);
        let frame = RgbImage::from_fn(96, 96, |x, y| {
            let (x, y) = (x as f64, y as f64);
            let inside = x >= square.x && x < square.right() && y >= square.y && y < square.bottom();
            if inside {
                Rgb([250, 240, 30])
            } else {
                Rgb([(x * 2.0) as u8, (y * 2.0) as u8, 60])
            }
        });
        writer.write_frame(i, &frame).unwrap();
        truth.push(Some(square));
    }
    writer.finish(&truth, None).unwrap();
}

/// A folder with the sequence (`seq`) and an untrained tiny detector.
fn setup() -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    write_sequence(&seq);
    let weights = dir.path().join("tiny.safetensors");
    let trainer = Trainer::new(
        SsdConfig::Tiny,
        &candle_core::Device::Cpu,
        AdamParams::default(),
        0,
    )
    .unwrap();
    checkpoint::save(&trainer, &weights, "untrained, for the test", false).unwrap();
    (dir, seq, weights)
}

/// The JSON that `command`, run with `--weights WEIGHTS`, prints on success.
fn json_of(mut command: Command, weights: &Path) -> serde_json::Value {
    let run = command.arg("--weights").arg(weights).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    serde_json::from_slice(&run.stdout).unwrap()
}

/// `clickbait-edge ARGS --seq SEQ --out OUT`, to be completed and run.
fn edge(args: &[&str], seq: &Path, out: &Path) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_clickbait-edge"));
    command.args(args).arg("--seq").arg(seq).arg("--out").arg(out);
    command
}

#[test]
fn toot_prints_the_contracts_summary_and_writes_rounds_and_model() {
    let (dir, seq, weights) = setup();
    let out = dir.path().join("out");

    let json = json_of(
        edge(
            &[
                "toot",
                "--strategy",
                "bbox",
                "--split",
                "0.6",
                "--runs",
                "2",
                "--quick",
                "--json",
            ],
            &seq,
            &out,
        ),
        &weights,
    );
    let mut keys: Vec<&str> = json.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "clicks_to_p_f",
            "clicks_total",
            "engine", // ours, beyond the contract's
            "mean_itb",
            "p0",
            "p_f",
            "p_max",
            "rounds",
            "runs",
            "strategy",
            "test_coverage", // ours
        ]
    );
    // The tiny detector's 19 px boxes on a 10x10 map fit the 24x20 square
    // where it sits near a cell's centre: in some test frames, not all.
    let coverage = json["test_coverage"].as_f64().unwrap();
    assert!(coverage > 0.0 && coverage < 1.0, "{coverage}");
    // The first 6 frames train, each with the target: 6 rounds, 6 clicks.
    assert_eq!(json["strategy"], "bbox");
    assert_eq!(
        (json["runs"].as_u64(), json["rounds"].as_u64()),
        (Some(2), Some(6))
    );
    assert_eq!(json["clicks_total"].as_u64(), Some(6));
    assert!(json["p_f"].is_null() && json["clicks_to_p_f"].is_null());

    let csv = std::fs::read_to_string(out.join("rounds.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "run,round,frame,u,trained,p");
    assert_eq!(lines.len(), 1 + 2 * (6 + 1));
    assert!(lines[1].starts_with("1,0,0,0,0,") && lines[1].len() > "1,0,0,0,0,".len());
    assert_eq!(
        lines[2], "1,1,1,1,1,",
        "no evaluation after round 1 on a grid of 4"
    );
    assert!(
        lines[7].starts_with("1,6,6,1,1,") && !lines[7].ends_with(','),
        "P_n"
    );
    assert!(lines[8].starts_with("2,0,0,"));
    let model = checkpoint::load_trainer(
        &out.join("model.safetensors"),
        &candle_core::Device::Cpu,
        AdamParams::default(),
        0,
    )
    .unwrap();
    assert_eq!((model.config(), model.rounds()), (SsdConfig::Tiny, 6));

    let missing = edge(
        &["toot", "--strategy", "bbox", "--split", "0.6", "--quick"],
        &seq,
        &out,
    )
    .arg("--weights")
    .arg(dir.path().join("none.safetensors"))
    .output()
    .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("none.safetensors"));

    let bad_average = edge(
        &[
            "toot",
            "--strategy",
            "bbox",
            "--split",
            "0.6",
            "--quick",
            "--average",
            "1.5",
        ],
        &seq,
        &out,
    )
    .output()
    .unwrap();
    assert!(!bad_average.status.success());
    let err = String::from_utf8_lossy(&bad_average.stderr);
    assert!(err.contains("1.5 is outside [0, 1)"), "{err}");
}

#[test]
fn toot_compare_sets_p_f_to_the_lowest_p_max_and_writes_the_table() {
    let (dir, seq, weights) = setup();
    let out = dir.path().join("out");

    let json = json_of(
        edge(
            &[
                "toot-compare",
                "--split",
                "0.6",
                "--runs",
                "1",
                "--replay",
                "4",
                "--average",
                "0.9",
                "--quick",
                "--json",
            ],
            &seq,
            &out,
        ),
        &weights,
    );
    assert_eq!(json["eval_every"].as_u64(), Some(4));
    let scenario = &json["scenarios"][0];
    assert_eq!(scenario["scenario"], "seq");
    let strategies = scenario["strategies"].as_array().unwrap();
    let names: Vec<&str> = strategies
        .iter()
        .map(|s| s["strategy"].as_str().unwrap())
        .collect();
    // track+reacquire is opt-in: it never fires on the built-in scenarios.
    assert_eq!(names, ["bbox", "click", "track", "track+select"]);
    let paper = &strategies[..3];
    let p_f = scenario["p_f"].as_f64().unwrap();
    let lowest = paper
        .iter()
        .map(|s| s["p_max"].as_f64().unwrap())
        .fold(f64::INFINITY, f64::min);
    assert_eq!(p_f, lowest, "P_f is the lowest P_max of the paper's strategies");
    for s in paper {
        assert!(
            s["clicks_to_p_f"].is_u64(),
            "every paper strategy reaches P_f: {s}"
        );
    }
    for s in strategies {
        assert_eq!(s["p_f"].as_f64(), Some(p_f));
        let dir = out.join("seq").join(s["strategy"].as_str().unwrap());
        assert!(dir.join("rounds.csv").is_file() && dir.join("model.safetensors").is_file());
    }
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    // Header, four strategies, a blank line and the coverage line.
    assert_eq!(table.lines().count(), 2 + 4 + 2);
    let coverage = scenario["test_coverage"].as_f64().unwrap();
    let line = format!(": seq {:.0} %.\n", 100.0 * coverage);
    assert!(coverage > 0.0 && table.ends_with(&line), "{table}");
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).unwrap()).unwrap();
    assert_eq!(saved, json);
    for figure in ["seq-ctb.png", "seq-itb.png", "p-max.png"] {
        let image = image::open(out.join(figure)).unwrap_or_else(|e| panic!("{figure}: {e}"));
        assert_eq!((image.width(), image.height()), plot::SIZE, "{figure}");
    }
}

#[test]
fn a_quick_toot_runs_once_unless_told_and_reads_part_of_a_folder() {
    let (dir, seq, weights) = setup();
    let out = dir.path().join("out");
    let args = [
        "toot",
        "--strategy",
        "bbox",
        "--split",
        "0.5",
        "--frames",
        "3..10",
        "--quick",
        "--json",
    ];
    let json = json_of(edge(&args, &seq, &out), &weights);
    assert_eq!(json["runs"], 1, "{json}");
    // Frames 3..10 split in half: frames 3-6 train, 7-10 test.
    let rounds = std::fs::read_to_string(out.join("rounds.csv")).unwrap();
    let trained: Vec<&str> = rounds
        .lines()
        .skip(2)
        .map(|l| l.split(',').nth(2).unwrap())
        .collect();
    assert_eq!(trained, ["3", "4", "5", "6"], "{rounds}");
}
