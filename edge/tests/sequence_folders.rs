//! Sequence folders: real-world layouts load as they are; bad folders are
//! refused with an error naming the file (and line).

use clickbait_edge::geometry::BBox;
use clickbait_edge::sequence::{Metadata, Sequence, SequenceWriter};
use image::{Rgb, RgbImage};
use std::fs;
use std::path::Path;
use std::process::Command;

fn frame(w: u32, h: u32, shade: u8) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| Rgb([shade, (x % 256) as u8, (y % 256) as u8]))
}

/// An OTB-style folder written by hand: `img/0001.jpg`..., `groundtruth_rect.txt`.
fn otb_folder(dir: &Path, frames: usize, gt: &str) {
    fs::create_dir_all(dir.join("img")).unwrap();
    for i in 0..frames {
        frame(1280, 720, i as u8)
            .save(dir.join(format!("img/{:04}.jpg", i + 1)))
            .unwrap();
    }
    fs::write(dir.join("groundtruth_rect.txt"), gt).unwrap();
}

fn open_err(dir: &Path) -> String {
    Sequence::open(dir).unwrap_err().to_string()
}

#[test]
fn otb_layout_with_tabs_nan_and_rect_name_loads() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 3, "10\t20\t30\t40\nNaN\tNaN\tNaN\tNaN\n11,21,31,41\n");
    let seq = Sequence::open(tmp.path()).unwrap();
    assert_eq!(seq.len(), 3);
    assert_eq!(seq.size(), (1280, 720));
    assert_eq!(seq.truth(0), Some(BBox::new(10.0, 20.0, 30.0, 40.0)));
    assert_eq!(seq.truth(1), None);
    let f = seq.frame(2).unwrap();
    assert_eq!(f.dimensions(), (1280, 720));
    // A second read of the same frame comes from the cache.
    assert!(std::sync::Arc::ptr_eq(&f, &seq.frame(2).unwrap()));
    assert!(seq.frame(3).unwrap_err().to_string().contains("out of range"));
}

#[test]
fn writer_round_trips_frames_truth_and_metadata() {
    let tmp = tempfile::tempdir().unwrap();
    let writer = SequenceWriter::create(tmp.path(), 2).unwrap();
    writer.write_frame(0, &frame(64, 48, 10)).unwrap();
    writer.write_frame(1, &frame(64, 48, 20)).unwrap();
    let gt = [Some(BBox::new(1.5, 2.0, 10.0, 12.25)), None];
    let meta = Metadata {
        name: "test".into(),
        seed: 7,
        phase: "train".into(),
        width: 64,
        height: 48,
        frames: 2,
    };
    let lookalikes = [
        vec![BBox::new(30.0, 4.0, 8.0, 6.5), BBox::new(2.0, 30.0, 9.0, 7.0)],
        vec![],
    ];
    writer.write_lookalikes(&lookalikes).unwrap();
    writer.finish(&gt, Some(&meta)).unwrap();
    let seq = Sequence::open(tmp.path()).unwrap();
    assert_eq!(seq.groundtruth(), &gt);
    assert_eq!(seq.lookalikes(), Some(&lookalikes[..]));
    assert_eq!(seq.metadata(), Some(&meta));
    assert_eq!(seq.frame(1).unwrap().dimensions(), (64, 48));
}

#[test]
fn writer_refuses_missing_frames_and_wrong_truth_length() {
    let tmp = tempfile::tempdir().unwrap();
    let writer = SequenceWriter::create(tmp.path(), 2).unwrap();
    writer.write_frame(0, &frame(8, 8, 1)).unwrap();
    let err = writer.finish(&[None, None], None).unwrap_err().to_string();
    assert!(
        err.contains("000002.jpg") && err.contains("never written"),
        "{err}"
    );
    let writer = SequenceWriter::create(tmp.path(), 1).unwrap();
    writer.write_frame(0, &frame(8, 8, 1)).unwrap();
    assert!(writer
        .finish(&[None, None], None)
        .unwrap_err()
        .to_string()
        .contains("2 ground-truth lines for 1 frames"));
}

#[test]
fn look_alikes_are_optional_but_must_cover_every_frame() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 3, "1,2,3,4\n1,2,3,4\n1,2,3,4\n");
    assert_eq!(Sequence::open(tmp.path()).unwrap().lookalikes(), None);
    std::fs::write(tmp.path().join("lookalikes.txt"), "1,2,3,4\n\n").unwrap();
    let err = open_err(tmp.path());
    assert!(
        err.contains("lookalikes.txt") && err.contains("2 ground-truth lines for 3 frames"),
        "{err}"
    );
    std::fs::write(tmp.path().join("lookalikes.txt"), "1,2,3,4;5,6,7\n\n\n").unwrap();
    assert!(open_err(tmp.path()).contains("lookalikes.txt:1: expected 4 fields"));
}

#[test]
fn wrong_line_count_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 3, "1,2,3,4\n1,2,3,4\n");
    let err = open_err(tmp.path());
    assert!(
        err.contains("groundtruth_rect.txt") && err.contains("2 ground-truth lines for 3 frames"),
        "{err}"
    );
}

#[test]
fn non_numeric_and_negative_fields_name_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 2, "1,2,3,4\n1,2,abc,4\n");
    let err = open_err(tmp.path());
    assert!(
        err.contains("groundtruth_rect.txt:2:") && err.contains("abc"),
        "{err}"
    );
    fs::write(tmp.path().join("groundtruth_rect.txt"), "1,2,-3,4\n1,2,3,4\n").unwrap();
    let err = open_err(tmp.path());
    assert!(err.contains("groundtruth_rect.txt:1: negative size"), "{err}");
}

#[test]
fn missing_frame_in_numbering_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 3, "1,2,3,4\n1,2,3,4\n1,2,3,4\n");
    fs::remove_file(tmp.path().join("img/0002.jpg")).unwrap();
    let err = open_err(tmp.path());
    assert!(
        err.contains("0001.jpg") && err.contains("jumps from 1 to 3"),
        "{err}"
    );
}

#[test]
fn unreadable_and_truncated_frames_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 2, "1,2,3,4\n1,2,3,4\n");
    let second = tmp.path().join("img/0002.jpg");
    fs::write(&second, b"this is not a jpeg").unwrap();
    let err = open_err(tmp.path());
    assert!(err.contains("0002.jpg"), "{err}");

    let bytes = fs::read(tmp.path().join("img/0001.jpg")).unwrap();
    fs::write(&second, &bytes[..bytes.len() / 2]).unwrap();
    let err = open_err(tmp.path());
    assert!(err.contains("0002.jpg") && err.contains("truncated"), "{err}");
}

#[test]
fn missing_groundtruth_or_frames_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 1, "1,2,3,4\n");
    fs::remove_file(tmp.path().join("groundtruth_rect.txt")).unwrap();
    assert!(open_err(tmp.path()).contains("no groundtruth.txt"));
    let empty = tempfile::tempdir().unwrap();
    assert!(open_err(empty.path()).contains("img"));
    fs::create_dir(empty.path().join("img")).unwrap();
    assert!(open_err(empty.path()).contains("no frames"));
}

#[test]
fn frames_of_different_sizes_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 2, "1,2,3,4\n1,2,3,4\n");
    frame(640, 360, 0).save(tmp.path().join("img/0002.jpg")).unwrap();
    let err = open_err(tmp.path());
    assert!(err.contains("0002.jpg") && err.contains("640x360"), "{err}");
}

#[test]
fn inspect_reports_errors_on_stderr_with_nonzero_exit() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 2, "1,2,3,4\n1,2,x,4\n");
    let out = Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
        .args(["inspect", "--json", "--seq"])
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("groundtruth_rect.txt:2:"), "{stderr}");

    fs::write(
        tmp.path().join("groundtruth_rect.txt"),
        "1,2,3,4\nNaN,NaN,NaN,NaN\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
        .args(["inspect", "--json", "--seq"])
        .arg(tmp.path())
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["frames"], 2);
    assert_eq!(v["target_frames"], 1);
    assert_eq!(v["width"], 1280);
    // A 3x4 px target in a 1280x720 frame: no default box of SSD300 fits it.
    assert_eq!(v["prior_coverage"], 0.0);
}

#[test]
fn unlabelled_folders_open_for_reading_but_not_for_scoring() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 3, "1,2,3,4\n1,2,3,4\n1,2,3,4\n");
    fs::remove_file(tmp.path().join("groundtruth_rect.txt")).unwrap();
    let seq = Sequence::open_unlabelled(tmp.path()).unwrap();
    assert!(!seq.is_labelled());
    assert_eq!(seq.len(), 3);
    assert!(seq.groundtruth().iter().all(Option::is_none));
    assert!(open_err(tmp.path()).contains("no groundtruth.txt"));
}

#[test]
fn a_frame_range_keeps_those_frames_and_counts_in_the_folder() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(
        tmp.path(),
        5,
        "1,1,9,9\n2,2,9,9\n3,3,9,9\nNaN,NaN,NaN,NaN\n5,5,9,9\n",
    );
    let seq = Sequence::open(tmp.path()).unwrap();
    let part = seq.select("2..4".parse().unwrap()).unwrap();
    assert_eq!((part.len(), part.first_frame()), (3, 1));
    assert_eq!(part.truth(0), Some(BBox::new(2.0, 2.0, 9.0, 9.0)));
    assert_eq!(part.truth(2), None);
    assert_eq!(
        part.frame(0).unwrap().get_pixel(0, 0)[0],
        frame(1280, 720, 1).get_pixel(0, 0)[0]
    );
    let tail = Sequence::open(tmp.path())
        .unwrap()
        .select("4..".parse().unwrap())
        .unwrap();
    assert_eq!((tail.len(), tail.first_frame()), (2, 3));
    let err = Sequence::open(tmp.path())
        .unwrap()
        .select("3..9".parse().unwrap())
        .unwrap_err()
        .to_string();
    assert!(err.contains("3..9") && err.contains("1..5"), "{err}");
}

#[test]
fn a_folder_of_frames_is_refused_naming_the_sequence_folder() {
    let tmp = tempfile::tempdir().unwrap();
    otb_folder(tmp.path(), 1, "1,2,3,4\n");
    let err = Sequence::open_unlabelled(tmp.path().join("img"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("holds the frames themselves") && err.ends_with(&tmp.path().display().to_string()),
        "{err}"
    );
}
