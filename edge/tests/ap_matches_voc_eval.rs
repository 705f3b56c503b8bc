//! `clickbait-edge ap` end to end: it agrees with the classic `voc_eval`
//! (tests/voc_eval.py) to 1e-6 on random sequences without score ties, and
//! refuses a bad detections CSV naming the file and line.
//!
//! The Python interpreter is `$CLICKBAIT_PYTHON` (scripts/test points it to a
//! venv with numpy), else `python3`; without numpy the test fails, it does
//! not skip.

use clickbait_edge::geometry::BBox;
use clickbait_edge::metrics::{write_detections, Detection};
use clickbait_edge::sequence::SequenceWriter;
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::process::Command;

/// Frames are tiny: only the ground truth and the frame count matter here.
const FRAME_SIZE: u32 = 16;

/// Random cases, from a hopeless detector to a good one.
const CASES: usize = 8;

fn python() -> String {
    std::env::var("CLICKBAIT_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

/// Fails with the way out when the interpreter or numpy is missing.
fn require_numpy(python: &str) {
    let ok = Command::new(python)
        .args(["-c", "import numpy"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "{python} cannot import numpy, which the voc_eval reference needs: run scripts/test \
         (it installs numpy in .venv-test and sets CLICKBAIT_PYTHON)"
    );
}

/// A random sequence of `frames` frames (about a fifth without the target)
/// and the detections of a detector of the given `skill` in `[0, 1]`:
/// jittered copies of the target (from near-perfect to missing it, so that
/// overlaps straddle 0.5), duplicates, boxes elsewhere and boxes on frames
/// without the target. The more skilled, the more boxes on the target, the
/// smaller their jitter and the better their score follows their accuracy.
fn random_case(rng: &mut ChaCha8Rng, frames: usize, skill: f64) -> (Vec<Option<BBox>>, Vec<Detection>) {
    // Two decimals, as groundtruth.txt stores them.
    let round = |v: f64| (v * 100.0).round() / 100.0;
    let groundtruth: Vec<Option<BBox>> = (0..frames)
        .map(|_| {
            rng.random_bool(0.8).then(|| {
                let (x, y) = (rng.random_range(0.0..600.0), rng.random_range(0.0..600.0));
                let (w, h) = (rng.random_range(4.0..120.0), rng.random_range(4.0..120.0));
                BBox::new(round(x), round(y), round(w), round(h))
            })
        })
        .collect();
    let max_jitter = 0.5 - 0.4 * skill;
    let mut detections = Vec::new();
    for (index, truth) in groundtruth.iter().enumerate() {
        for _ in 0..rng.random_range(0..4) {
            let (bbox, accuracy) = match truth {
                Some(t) if rng.random_bool(0.5 + 0.45 * skill) => {
                    let jitter = rng.random_range(0.0..max_jitter);
                    let mut spread = |v: f64| v * (1.0 + rng.random_range(-jitter..=jitter));
                    let (dx, dy) = (spread(t.w) - t.w, spread(t.h) - t.h);
                    let bbox = BBox::new(t.x + dx, t.y + dy, spread(t.w).max(1.0), spread(t.h).max(1.0));
                    (bbox, 1.0 - jitter / max_jitter)
                }
                _ => {
                    let (x, y) = (rng.random_range(0.0..600.0), rng.random_range(0.0..600.0));
                    let (w, h) = (rng.random_range(1.0..120.0), rng.random_range(1.0..120.0));
                    (BBox::new(x, y, w, h), 0.0)
                }
            };
            let score = skill * accuracy + (1.0 - skill) * rng.random_range(0.0..1.0);
            detections.push(Detection { index, score, bbox });
        }
    }
    (groundtruth, detections)
}

/// `voc_eval` sorts with numpy's unstable argsort, so only tie-free inputs
/// have one answer.
fn assert_no_score_ties(detections: &[Detection]) {
    let mut scores: Vec<f64> = detections.iter().map(|d| d.score).collect();
    scores.sort_by(f64::total_cmp);
    assert!(
        scores.windows(2).all(|w| w[0] < w[1]),
        "tied scores: draw another case"
    );
}

fn write_case(dir: &Path, groundtruth: &[Option<BBox>], detections: &[Detection]) {
    let writer = SequenceWriter::create(dir, groundtruth.len()).unwrap();
    let frame = RgbImage::new(FRAME_SIZE, FRAME_SIZE);
    for index in 0..groundtruth.len() {
        writer.write_frame(index, &frame).unwrap();
    }
    writer.finish(groundtruth, None).unwrap();
    write_detections(&dir.join("detections.csv"), detections).unwrap();
}

fn json_of(command: &mut Command) -> serde_json::Value {
    let output = command.output().expect("command runs");
    assert!(
        output.status.success(),
        "{command:?} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).expect("one JSON object on stdout")
}

#[test]
fn ap_matches_classic_voc_eval_on_random_cases() {
    let python = python();
    require_numpy(&python);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/voc_eval.py");
    let mut rng = ChaCha8Rng::seed_from_u64(2007);
    let mut aps = Vec::new();
    for case in 0..CASES {
        let dir = tempfile::tempdir().unwrap();
        // Below 1, so that the random part of the scores keeps them apart.
        let skill = 0.9 * case as f64 / (CASES - 1) as f64;
        let (groundtruth, detections) = random_case(&mut rng, 30 + 5 * case, skill);
        assert_no_score_ties(&detections);
        write_case(dir.path(), &groundtruth, &detections);
        let csv = dir.path().join("detections.csv");

        let ours = json_of(
            Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
                .arg("ap")
                .arg("--detections")
                .arg(&csv)
                .arg("--seq")
                .arg(dir.path())
                .arg("--json"),
        );
        let classic = json_of(Command::new(&python).arg(&script).arg(dir.path()).arg(&csv));

        let mut keys: Vec<&String> = ours.as_object().unwrap().keys().collect();
        keys.sort();
        assert_eq!(
            keys,
            ["ap", "detections", "positives"],
            "the contract's keys, no others"
        );
        assert_eq!(ours["positives"], classic["positives"], "case {case}");
        assert_eq!(ours["detections"], classic["detections"], "case {case}");
        let (a, b) = (ours["ap"].as_f64().unwrap(), classic["ap"].as_f64().unwrap());
        assert!((a - b).abs() <= 1e-6, "case {case}: ap {a} vs voc_eval {b}");
        aps.push(a);
    }
    // The cases must exercise partial matching, and a range of detectors.
    assert!(
        aps.iter().all(|&ap| ap > 0.0 && ap < 1.0),
        "trivial cases: {aps:?}"
    );
    let spread = aps.iter().copied().fold(0.0, f64::max) - aps.iter().copied().fold(1.0, f64::min);
    assert!(spread > 0.3, "cases too alike: {aps:?}");
}

#[test]
fn ap_refuses_a_bad_csv_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let groundtruth = vec![Some(BBox::new(1.0, 2.0, 10.0, 10.0)), None];
    write_case(dir.path(), &groundtruth, &[]);
    let csv = dir.path().join("detections.csv");
    std::fs::write(&csv, "frame,score,x,y,w,h\n1,0.9,1,2,10,10\n3,0.8,1,2,10,10\n").unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_clickbait-edge"))
        .arg("ap")
        .arg("--detections")
        .arg(&csv)
        .arg("--seq")
        .arg(dir.path())
        .arg("--json")
        .output()
        .unwrap();
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    let expected = format!(
        "{}:3: frame 3 is outside the sequence's frames 1..=2",
        csv.display()
    );
    assert!(stderr.contains(&expected), "{stderr}");
    assert!(output.stdout.is_empty());
}
