//! `clickbait-edge detect` end to end: a checkpoint and a sequence folder in,
//! a detections CSV the metrics reader accepts out.

use clickbait_edge::detect::SsdConfig;
use clickbait_edge::geometry::BBox;
use clickbait_edge::metrics::detections::read_detections;
use clickbait_edge::sequence::SequenceWriter;
use clickbait_edge::train::{checkpoint, AdamParams, Trainer};
use image::{Rgb, RgbImage};
use std::process::Command;

#[test]
fn detect_writes_a_readable_csv_for_every_frame() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    let frames = 2;
    let writer = SequenceWriter::create(&seq, frames).unwrap();
    for i in 0..frames {
        let frame = RgbImage::from_fn(96, 80, |x, y| Rgb([(x * 2) as u8, (y * 3) as u8, (i * 90) as u8]));
        writer.write_frame(i, &frame).unwrap();
    }
    writer
        .finish(&[Some(BBox::new(10.0, 10.0, 20.0, 20.0)), None], None)
        .unwrap();

    let weights = dir.path().join("model.safetensors");
    let trainer = Trainer::new(
        SsdConfig::Light,
        &candle_core::Device::Cpu,
        AdamParams::default(),
        0,
    )
    .unwrap();
    checkpoint::save(&trainer, &weights, "untrained, for the test", false).unwrap();

    let detect = |args: &[&str], weights: &std::path::Path, csv: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
            .arg("detect")
            .args(args)
            .arg("--seq")
            .arg(&seq)
            .arg("--weights")
            .arg(weights)
            .arg("--out")
            .arg(csv)
            .output()
            .unwrap()
    };
    let csv = dir.path().join("det.csv");
    let out = detect(&[], &weights, &csv);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let detections = read_detections(&csv, frames).unwrap();
    // An untrained head scores every prior near 0.5: each frame gets boxes.
    for index in 0..frames {
        let here: Vec<_> = detections.iter().filter(|d| d.index == index).collect();
        assert!(
            !here.is_empty() && here.len() <= 200,
            "frame {index}: {}",
            here.len()
        );
        for d in here {
            assert!(d.score >= 0.01 && d.bbox.is_valid());
            assert!(d.bbox.x >= 0.0 && d.bbox.right() <= 96.0 + 1e-9 && d.bbox.bottom() <= 80.0 + 1e-9);
        }
    }

    let missing = detect(&[], &dir.path().join("none.safetensors"), &csv);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("none"));

    // Unlabelled footage, part of it, and a threshold: only frame 2's
    // confident boxes, numbered in the folder.
    std::fs::remove_file(seq.join("groundtruth.txt")).unwrap();
    let part = dir.path().join("part.csv");
    let out = detect(&["--frames", "2..2", "--min-score", "0.3"], &weights, &part);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let part = read_detections(&part, frames).unwrap();
    assert!(!part.is_empty() && part.len() < detections.len());
    assert!(part.iter().all(|d| d.index == 1 && d.score >= 0.3));
}
