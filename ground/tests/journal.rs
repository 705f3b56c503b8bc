//! The flight journal on disk and its exports, read back by other tools:
//!
//! - a process writing clicks is killed (SIGKILL) mid-way: reopening the
//!   journal finds every click whose `record_click` had returned;
//! - `clickbait-ground export` of a small journal (synthetic frames, real
//!   JPEG encoding) parses with standard readers: COCO with pycocotools,
//!   VOC with Python's `xml.etree`, YOLO lines checked against the images'
//!   decoded sizes.
//!
//! The Python interpreter is `$CLICKBAIT_PYTHON` (scripts/test points it to
//! a venv with pycocotools), else `python3`; without pycocotools the COCO
//! test fails, it does not skip.

use clickbait_ground::journal::{BBox, ClickKind, FrameKind, Journal, NewClick, TrainedFrame};
use image::{ImageEncoder, RgbImage};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// Set in the writer child's environment: its journal's path.
const CHILD_JOURNAL: &str = "CLICKBAIT_JOURNAL_CHILD";
/// Clicks the parent waits for before it kills the child.
const BEFORE_KILL: usize = 25;
/// Any one wait.
const WAIT: Duration = Duration::from_secs(60);

fn click(i: u64) -> NewClick {
    NewClick {
        edge: "e1".into(),
        frame_id: i,
        x: i as f64 + 0.5,
        y: 2.0 * i as f64,
        kind: if i % 3 == 2 {
            ClickKind::Negative
        } else {
            ClickKind::Click
        },
        bbox: Some(BBox {
            x: i as f64,
            y: 1.0,
            w: 10.0,
            h: 20.0,
        }),
        edge_click: Some(i + 1),
    }
}

/// The child's side of the kill test (run by the parent only): records
/// clicks one after another until it is killed, printing each id after
/// `record_click` returned.
#[test]
#[ignore = "the child process of a_killed_writer_loses_no_click_it_recorded"]
fn child_writes_clicks_until_killed() {
    let path = std::env::var(CHILD_JOURNAL).expect("run by the kill test, which sets the journal");
    let journal = Journal::open(path).unwrap();
    let flight = journal.begin_flight().unwrap();
    for i in 0.. {
        let id = journal.record_click(flight, &click(i)).unwrap();
        // Rust's stdout is line-buffered: the line leaves at its newline.
        println!("recorded {} {i}", id.0);
    }
}

#[test]
fn a_killed_writer_loses_no_click_it_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.db");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "child_writes_clicks_until_killed",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_JOURNAL, &path)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("starting the writer child");
    let (tx, rx) = mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if let Some(rest) = line.strip_prefix("recorded ") {
                let (id, i) = rest.split_once(' ').expect("`recorded ID I`");
                if tx
                    .send((id.parse::<i64>().unwrap(), i.parse::<u64>().unwrap()))
                    .is_err()
                {
                    break;
                }
            }
        }
    });
    let mut recorded = Vec::new();
    while recorded.len() < BEFORE_KILL {
        recorded.push(rx.recv_timeout(WAIT).expect("the child stopped recording"));
    }
    // SIGKILL, while it is still writing.
    child.kill().unwrap();
    child.wait().unwrap();
    // Lines printed before the kill landed are acknowledged clicks too.
    reader.join().unwrap();
    recorded.extend(rx.try_iter());

    let journal = Journal::open(&path).unwrap();
    let flight = journal.latest_flight().unwrap().expect("the child's flight");
    let clicks = journal.clicks(flight).unwrap();
    assert!(
        clicks.len() >= recorded.len(),
        "{} < {}",
        clicks.len(),
        recorded.len()
    );
    for (id, i) in recorded {
        let found = clicks
            .iter()
            .find(|c| c.id.0 == id)
            .unwrap_or_else(|| panic!("click {id} was recorded, then lost"));
        assert_eq!(found.click, click(i));
        assert!(found.acknowledged_at_ms.is_some());
    }
    // The reopened journal takes writes again.
    journal.record_click(flight, &click(1000)).unwrap();
}

/// A `width` x `height` frame with a bright block at `b`, as JPEG.
fn jpeg(width: u32, height: u32, b: BBox) -> Vec<u8> {
    let image = RgbImage::from_fn(width, height, |x, y| {
        let inside = (b.x..b.x + b.w).contains(&(x as f64)) && (b.y..b.y + b.h).contains(&(y as f64));
        if inside {
            image::Rgb([240, 200, 40])
        } else {
            image::Rgb([(x * 255 / width) as u8, (y * 255 / height) as u8, 90])
        }
    });
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 85)
        .write_image(image.as_raw(), width, height, image::ExtendedColorType::Rgb8)
        .unwrap();
    bytes
}

/// A journal of one flight on two edges with different frame sizes: clicks
/// and tracked frames, one undone click with its frames, a negative click.
fn small_journal(path: &Path) -> usize {
    let journal = Journal::open(path).unwrap();
    // An older flight, which the default export must not pick.
    let old = journal.begin_flight().unwrap();
    let flight = journal.begin_flight().unwrap();
    assert!(flight > old);
    let mut kept = 0;
    for (edge, (width, height)) in [("e1", (96, 64)), ("e2", (80, 120))] {
        for n in 1..=3u64 {
            let b = BBox {
                x: 8.0 * n as f64,
                y: 4.0 * n as f64,
                w: 20.0,
                h: 16.0,
            };
            let id = journal
                .record_click(
                    flight,
                    &NewClick {
                        edge: edge.into(),
                        frame_id: 10 * n,
                        x: b.x + 10.0,
                        y: b.y + 8.0,
                        kind: ClickKind::Click,
                        bbox: Some(b),
                        edge_click: Some(n),
                    },
                )
                .unwrap();
            for (k, kind) in [FrameKind::Click, FrameKind::Track, FrameKind::Track]
                .into_iter()
                .enumerate()
            {
                let moved = BBox {
                    x: b.x + 3.0 * k as f64,
                    ..b
                };
                journal
                    .record_trained_frame(
                        flight,
                        &TrainedFrame {
                            edge: edge.into(),
                            edge_click: n,
                            frame_id: 10 * n + k as u64,
                            kind,
                            bbox: moved,
                            width,
                            height,
                            jpeg: jpeg(width, height, moved),
                        },
                    )
                    .unwrap();
            }
            if n == 2 {
                journal.record_undo(id).unwrap();
            } else {
                kept += 3;
            }
        }
    }
    let region = BBox {
        x: 1.0,
        y: 1.0,
        w: 9.0,
        h: 9.0,
    };
    journal
        .record_click(
            flight,
            &NewClick {
                edge: "e1".into(),
                frame_id: 70,
                x: 5.0,
                y: 5.0,
                kind: ClickKind::Negative,
                bbox: Some(region),
                edge_click: Some(1),
            },
        )
        .unwrap();
    journal
        .record_trained_frame(
            flight,
            &TrainedFrame {
                edge: "e1".into(),
                edge_click: 1,
                frame_id: 70,
                kind: FrameKind::Negative,
                bbox: region,
                width: 96,
                height: 64,
                jpeg: jpeg(96, 64, region),
            },
        )
        .unwrap();
    kept
}

/// Runs `clickbait-ground export` of the latest flight.
fn export(journal: &Path, format: &str, out: &Path) {
    let output = Command::new(env!("CARGO_BIN_EXE_clickbait-ground"))
        .args(["export", "--format", format, "--journal"])
        .arg(journal)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "export --format {format}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
}

fn python() -> String {
    std::env::var("CLICKBAIT_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

/// Runs the Python `script` with `args`; its stdout lines `image FILE W H`
/// (pycocotools prints its own progress lines too).
fn run_python(script: &str, args: &[&Path]) -> Vec<String> {
    let output = Command::new(python())
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("running Python");
    assert!(
        output.status.success(),
        "{}\n(COCO needs pycocotools: run scripts/test, which installs it in .venv-test and sets \
         CLICKBAIT_PYTHON)",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout)
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("image ").map(String::from))
        .collect()
}

/// The decoded size of a JPEG file.
fn decoded_size(path: &Path) -> (u32, u32) {
    let image = image::ImageReader::open(path)
        .unwrap()
        .with_guessed_format()
        .unwrap()
        .decode()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (image.width(), image.height())
}

const COCO_CHECK: &str = r#"
import os, sys
from pycocotools.coco import COCO
root = sys.argv[1]
coco = COCO(os.path.join(root, "annotations.json"))
assert [c["name"] for c in coco.loadCats(coco.getCatIds())] == ["target"]
for image_id, image in coco.imgs.items():
    assert os.path.isfile(os.path.join(root, "images", image["file_name"])), image
    annotations = coco.loadAnns(coco.getAnnIds(imgIds=[image_id]))
    assert len(annotations) == 1, annotations
    x, y, w, h = annotations[0]["bbox"]
    assert 0 <= x and 0 <= y and w > 0 and h > 0, annotations
    assert x + w <= image["width"] and y + h <= image["height"], (annotations, image)
    assert coco.annToMask(annotations[0]).sum() > 0
    print("image", image["file_name"], image["width"], image["height"])
"#;

#[test]
fn the_coco_export_reads_with_pycocotools() {
    let dir = tempfile::tempdir().unwrap();
    let journal = dir.path().join("flight.db");
    let kept = small_journal(&journal);
    let out = dir.path().join("coco");
    export(&journal, "coco", &out);
    let listed = run_python(COCO_CHECK, &[&out]);
    assert_eq!(listed.len(), kept, "{listed:?}");
    for line in listed {
        let mut words = line.split(' ');
        let file = words.next().unwrap();
        let size: Vec<u32> = words.map(|w| w.parse().unwrap()).collect();
        assert_eq!(
            decoded_size(&out.join("images").join(file)),
            (size[0], size[1]),
            "{file}"
        );
    }
}

const VOC_CHECK: &str = r#"
import os, sys
import xml.etree.ElementTree as ET
root = sys.argv[1]
names = open(os.path.join(root, "ImageSets", "Main", "train.txt")).read().split()
assert names and len(set(names)) == len(names), names
for name in names:
    annotation = ET.parse(os.path.join(root, "Annotations", name + ".xml")).getroot()
    file = annotation.find("filename").text
    assert os.path.isfile(os.path.join(root, "JPEGImages", file)), file
    width = int(annotation.find("size/width").text)
    height = int(annotation.find("size/height").text)
    objects = annotation.findall("object")
    assert len(objects) == 1 and objects[0].find("name").text == "target"
    box = objects[0].find("bndbox")
    xmin, ymin, xmax, ymax = (int(box.find(k).text) for k in ("xmin", "ymin", "xmax", "ymax"))
    assert 1 <= xmin <= xmax <= width and 1 <= ymin <= ymax <= height, (name, xmin, ymin, xmax, ymax)
    print("image", file, width, height)
"#;

#[test]
fn the_voc_export_parses_as_xml() {
    let dir = tempfile::tempdir().unwrap();
    let journal = dir.path().join("flight.db");
    let kept = small_journal(&journal);
    let out = dir.path().join("voc");
    export(&journal, "voc", &out);
    let listed = run_python(VOC_CHECK, &[&out]);
    assert_eq!(listed.len(), kept, "{listed:?}");
    for line in listed {
        let mut words = line.split(' ');
        let file = words.next().unwrap();
        let size: Vec<u32> = words.map(|w| w.parse().unwrap()).collect();
        assert_eq!(
            decoded_size(&out.join("JPEGImages").join(file)),
            (size[0], size[1]),
            "{file}"
        );
    }
}

#[test]
fn the_yolo_export_fits_the_images_sizes() {
    let dir = tempfile::tempdir().unwrap();
    let journal = dir.path().join("flight.db");
    let kept = small_journal(&journal);
    let out = dir.path().join("yolo");
    export(&journal, "yolo", &out);
    assert_eq!(
        std::fs::read_to_string(out.join("classes.txt")).unwrap(),
        "target\n"
    );
    let mut images = 0;
    for entry in std::fs::read_dir(out.join("images")).unwrap() {
        let path = entry.unwrap().path();
        let (width, height) = decoded_size(&path);
        let stem = path.file_stem().unwrap().to_str().unwrap();
        let text = std::fs::read_to_string(out.join("labels").join(format!("{stem}.txt"))).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1, "{stem}: {text}");
        let values: Vec<f64> = lines[0].split(' ').map(|v| v.parse().unwrap()).collect();
        assert_eq!(values.len(), 5, "{stem}: {text}");
        assert_eq!(values[0], 0.0);
        assert!(values[1..].iter().all(|&v| 0.0 < v && v <= 1.0), "{stem}: {text}");
        // Back to pixels: the box lies inside this image.
        let (cx, cy, w, h) = (
            values[1] * width as f64,
            values[2] * height as f64,
            values[3] * width as f64,
            values[4] * height as f64,
        );
        let eps = 1e-3;
        assert!(
            cx - w / 2.0 >= -eps && cx + w / 2.0 <= width as f64 + eps,
            "{stem}: {text}"
        );
        assert!(
            cy - h / 2.0 >= -eps && cy + h / 2.0 <= height as f64 + eps,
            "{stem}: {text}"
        );
        images += 1;
    }
    assert_eq!(images, kept);
}

#[test]
fn export_refuses_a_missing_journal_and_an_unknown_flight() {
    let dir = tempfile::tempdir().unwrap();
    let journal = dir.path().join("flight.db");
    small_journal(&journal);
    let missing = dir.path().join("missing.db");
    for (path, flight, expected) in [(&missing, "1", "no journal"), (&journal, "99", "no flight 99")] {
        let output = Command::new(env!("CARGO_BIN_EXE_clickbait-ground"))
            .args(["export", "--format", "coco", "--flight", flight, "--out"])
            .arg(dir.path().join("out"))
            .arg("--journal")
            .arg(path)
            .output()
            .unwrap();
        assert!(!output.status.success());
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(expected), "{stderr}");
    }
    assert!(!missing.exists(), "a refused export created the journal");
    assert!(!dir.path().join("out").exists(), "a refused export wrote files");
}
