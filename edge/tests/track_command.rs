//! `clickbait-edge track --json` on a small folder written here: the
//! contract's keys, and a target the tracker holds with a single click.

use clickbait_edge::geometry::BBox;
use clickbait_edge::sequence::SequenceWriter;
use image::{Rgb, RgbImage};
use std::process::Command;

/// Smooth texture moved right by `dx` pixels.
fn frame(dx: f64) -> RgbImage {
    RgbImage::from_fn(160, 120, |x, y| {
        let (u, v) = (x as f64 - dx, y as f64);
        let value = 128.0 + 50.0 * (0.21 * u + 0.13 * v).sin() + 40.0 * (0.17 * v - 0.09 * u + 1.0).sin();
        Rgb([value as u8; 3])
    })
}

#[test]
fn track_prints_the_contract_json_and_holds_a_moving_target() {
    let tmp = tempfile::tempdir().unwrap();
    let frames = 6;
    let writer = SequenceWriter::create(tmp.path(), frames).unwrap();
    let mut truth = Vec::new();
    for i in 0..frames {
        let dx = 2.0 * i as f64;
        writer.write_frame(i, &frame(dx)).unwrap();
        truth.push(Some(BBox::new(50.0 + dx, 40.0, 40.0, 30.0)));
    }
    writer.finish(&truth, None).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
        .args(["track", "--json", "--seq"])
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut keys: Vec<&str> = json.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "clicks",
            "fps",
            "frames",
            "mean_iou",
            "scored_frames",
            "success_050",
            "target_frames",
            "threads"
        ]
    );
    assert!(json["threads"].as_u64().is_some_and(|n| n >= 1), "{json}");
    assert_eq!(
        (json["frames"].as_u64(), json["target_frames"].as_u64()),
        (Some(6), Some(6))
    );
    assert_eq!(
        (json["clicks"].as_u64(), json["scored_frames"].as_u64()),
        (Some(1), Some(5))
    );
    assert!(json["mean_iou"].as_f64().unwrap() > 0.8, "{json}");
    assert_eq!(json["success_050"].as_f64(), Some(1.0));
}

#[test]
fn track_init_click_and_region_restart_from_the_segmenter() {
    let tmp = tempfile::tempdir().unwrap();
    let frames = 4;
    let writer = SequenceWriter::create(tmp.path(), frames).unwrap();
    let mut truth = Vec::new();
    for i in 0..frames {
        let dx = 2.0 * i as f64;
        writer.write_frame(i, &frame(dx)).unwrap();
        truth.push(Some(BBox::new(50.0 + dx, 40.0, 40.0, 30.0)));
    }
    writer.finish(&truth, None).unwrap();
    let track = |init: &str, weights: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
            .args(["track", "--init", init, "--json", "--weights"])
            .arg(weights)
            .arg("--seq")
            .arg(tmp.path())
            .output()
            .unwrap()
    };
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/segmenter.safetensors");
    for init in ["click", "region"] {
        let out = track(init, &shipped);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        // Every target frame is either a click or scored, whatever box the
        // segmenter gave.
        let (clicks, scored) = (
            json["clicks"].as_u64().unwrap(),
            json["scored_frames"].as_u64().unwrap(),
        );
        assert!(clicks >= 1 && clicks + scored == 4, "{init}: {json}");
    }

    let missing = track("click", &tmp.path().join("none.safetensors"));
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("none.safetensors"));
}

#[test]
fn track_follows_a_box_on_unlabelled_footage_over_part_of_a_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let frames = 6;
    let writer = SequenceWriter::create(tmp.path(), frames).unwrap();
    for i in 0..frames {
        writer.write_frame(i, &frame(2.0 * i as f64)).unwrap();
    }
    writer.finish(&vec![None; frames], None).unwrap();
    std::fs::remove_file(tmp.path().join("groundtruth.txt")).unwrap();
    let track = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
            .arg("track")
            .args(args)
            .arg("--seq")
            .arg(tmp.path())
            .output()
            .unwrap()
    };
    let scored = track(&["--json"]);
    assert!(!scored.status.success());
    assert!(String::from_utf8_lossy(&scored.stderr).contains("--init-box"));

    let records = tmp.path().join("records.csv");
    let out = track(&[
        "--json",
        "--init-box",
        "52,40,40,30",
        "--frames",
        "2..5",
        "--records",
        records.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (json["frames"].as_u64(), json["tracked_frames"].as_u64()),
        (Some(4), Some(4)),
        "{json}"
    );
    assert!(json["lost_at"].is_null(), "{json}");
    let csv = std::fs::read_to_string(&records).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert!(
        rows[0].starts_with("2,1,52.00,40.00,"),
        "the folder's frame numbers: {csv}"
    );
    // The texture moves 2 px a frame: the box follows it to frame 5.
    let last: Vec<f64> = rows[3]
        .split(',')
        .skip(2)
        .take(1)
        .map(|x| x.parse().unwrap())
        .collect();
    assert!((last[0] - 58.0).abs() < 1.0, "{csv}");
}
