use super::*;
use crate::journal::{ClickKind, NewClick, TrainedFrame};
use std::collections::BTreeMap;

fn bbox(x: f64, y: f64, w: f64, h: f64) -> BBox {
    BBox { x, y, w, h }
}

/// Files by path, in memory.
#[derive(Default)]
struct Files(BTreeMap<String, Vec<u8>>);

impl Sink for Files {
    fn put(&mut self, path: &str, bytes: &[u8]) -> Result<(), ExportError> {
        assert!(
            self.0.insert(path.into(), bytes.to_vec()).is_none(),
            "{path} written twice"
        );
        Ok(())
    }
}

impl Files {
    fn text(&self, path: &str) -> &str {
        std::str::from_utf8(&self.0[path]).unwrap()
    }
}

/// A flight with a kept click and its tracked frame (the second one's box
/// partly outside the frame), an undone click with its frame, a negative
/// click's frame and a frame whose box misses the frame.
fn flight() -> (tempfile::TempDir, Journal, FlightId) {
    let dir = tempfile::tempdir().unwrap();
    let journal = Journal::open(dir.path().join("j.db")).unwrap();
    let flight = journal.begin_flight().unwrap();
    let new = |kind, edge_click| NewClick {
        edge: "e1".into(),
        frame_id: 0,
        x: 1.0,
        y: 1.0,
        kind,
        bbox: Some(bbox(0.0, 0.0, 1.0, 1.0)),
        edge_click: Some(edge_click),
    };
    journal.record_click(flight, &new(ClickKind::Click, 1)).unwrap();
    let undone = journal.record_click(flight, &new(ClickKind::Click, 2)).unwrap();
    journal
        .record_click(flight, &new(ClickKind::Negative, 1))
        .unwrap();
    journal.record_undo(undone).unwrap();
    let frame = |kind, edge_click, frame_id, b| TrainedFrame {
        edge: "e1".into(),
        edge_click,
        frame_id,
        kind,
        bbox: b,
        width: 100,
        height: 50,
        jpeg: vec![frame_id as u8],
    };
    for f in [
        frame(FrameKind::Click, 1, 10, bbox(10.0, 5.0, 20.0, 10.0)),
        frame(FrameKind::Track, 1, 11, bbox(90.0, -5.0, 20.0, 15.0)),
        frame(FrameKind::Click, 2, 20, bbox(1.0, 1.0, 5.0, 5.0)),
        frame(FrameKind::Negative, 1, 30, bbox(1.0, 1.0, 5.0, 5.0)),
        frame(FrameKind::Track, 1, 40, bbox(200.0, 1.0, 5.0, 5.0)),
    ] {
        journal.record_trained_frame(flight, &f).unwrap();
    }
    (dir, journal, flight)
}

#[test]
fn boxes_are_clipped_to_the_frame_and_dropped_when_nothing_is_left() {
    assert_eq!(
        clip(bbox(-5.0, 2.0, 10.0, 4.0), 8.0, 8.0),
        Some(bbox(0.0, 2.0, 5.0, 4.0))
    );
    assert_eq!(
        clip(bbox(6.0, 6.0, 10.0, 10.0), 8.0, 8.0),
        Some(bbox(6.0, 6.0, 2.0, 2.0))
    );
    assert_eq!(clip(bbox(7.5, 0.0, 4.0, 4.0), 8.0, 8.0), None);
    assert_eq!(clip(bbox(9.0, 0.0, 4.0, 4.0), 8.0, 8.0), None);
}

#[test]
fn formats_have_their_names() {
    for format in Format::ALL {
        assert_eq!(format.as_str().parse::<Format>().unwrap(), format);
    }
    assert!(matches!(
        "csv".parse::<Format>(),
        Err(ExportError::UnknownFormat(_))
    ));
}

#[test]
fn yolo_lines_are_normalised_centres_of_the_kept_frames() {
    let (_dir, journal, flight) = flight();
    let mut files = Files::default();
    let summary = export(&journal, flight, Format::Yolo, &mut files).unwrap();
    assert_eq!(
        summary,
        Summary {
            images: 2,
            negatives: 1,
            skipped: 1
        }
    );
    let labels: Vec<&String> = files.0.keys().filter(|k| k.starts_with("labels/")).collect();
    assert_eq!(
        labels,
        ["labels/e1_000001_frame10.txt", "labels/e1_000002_frame11.txt"]
    );
    assert_eq!(files.text(labels[0]), "0 0.200000 0.200000 0.200000 0.200000\n");
    // Clipped to x 90..100, y 0..10.
    assert_eq!(files.text(labels[1]), "0 0.950000 0.100000 0.100000 0.200000\n");
    assert_eq!(files.0["images/e1_000001_frame10.jpg"], [10]);
    assert_eq!(files.text("classes.txt"), "target\n");
}

#[test]
fn voc_corners_are_one_based_and_inclusive() {
    let (_dir, journal, flight) = flight();
    let mut files = Files::default();
    export(&journal, flight, Format::Voc, &mut files).unwrap();
    let xml = files.text("Annotations/e1_000001_frame10.xml");
    assert!(
        xml.contains("<xmin>11</xmin><ymin>6</ymin><xmax>30</xmax><ymax>15</ymax>"),
        "{xml}"
    );
    assert!(xml.contains("<width>100</width><height>50</height>"), "{xml}");
    assert_eq!(
        files.text("ImageSets/Main/train.txt"),
        "e1_000001_frame10\ne1_000002_frame11\n"
    );
    assert!(files.0.contains_key("JPEGImages/e1_000002_frame11.jpg"));
}

#[test]
fn coco_lists_each_image_with_its_box() {
    let (_dir, journal, flight) = flight();
    let mut files = Files::default();
    export(&journal, flight, Format::Coco, &mut files).unwrap();
    let coco: serde_json::Value = serde_json::from_str(files.text("annotations.json")).unwrap();
    assert_eq!(coco["images"].as_array().unwrap().len(), 2);
    assert_eq!(coco["images"][1]["file_name"], "e1_000002_frame11.jpg");
    assert_eq!(
        coco["annotations"][0]["bbox"],
        serde_json::json!([10.0, 5.0, 20.0, 10.0])
    );
    assert_eq!(coco["annotations"][1]["image_id"], 2);
    assert_eq!(coco["categories"][0]["name"], "target");
}

#[test]
fn the_zip_holds_the_files_the_folder_gets() {
    let (dir, journal, flight) = flight();
    let out = dir.path().join("voc");
    to_dir(&journal, flight, Format::Voc, &out).unwrap();
    let (bytes, _) = to_zip(&journal, flight, Format::Voc).unwrap();
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    let mut names: Vec<String> = zip.file_names().map(|n| n.unwrap().into_owned()).collect();
    names.sort();
    let mut on_disk = Vec::new();
    for entry in ["Annotations", "ImageSets/Main", "JPEGImages"] {
        for file in std::fs::read_dir(out.join(entry)).unwrap() {
            on_disk.push(format!("{entry}/{}", file.unwrap().file_name().to_string_lossy()));
        }
    }
    on_disk.sort();
    assert_eq!(names, on_disk);
    let mut xml = String::new();
    std::io::Read::read_to_string(
        &mut zip.by_name("Annotations/e1_000001_frame10.xml").unwrap(),
        &mut xml,
    )
    .unwrap();
    assert_eq!(
        xml,
        std::fs::read_to_string(out.join("Annotations/e1_000001_frame10.xml")).unwrap()
    );
    assert!(matches!(
        to_dir(&journal, flight, Format::Voc, &out),
        Err(ExportError::NotEmpty(_))
    ));
}
