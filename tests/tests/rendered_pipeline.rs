//! The pieces of the offline pipeline working together on a rendered
//! scenario: renderer -> sequence folder -> reader -> AP and tracker replay.

use clickbait_edge::geometry::BBox;
use clickbait_edge::metrics::{
    lookalike_confusion, read_detections, voc07_ap, voc_overlap, write_detections, Detection,
};
use clickbait_edge::scenario::{Phase, Scenario, ScenarioName, ScenarioSpec};
use clickbait_edge::sequence::Sequence;
use clickbait_edge::track::{replay, MedianFlow, MedianFlowParams};

/// A short, small, low-detail render: the timeline is the real one, so the
/// target is present in its first frames.
fn render(name: ScenarioName, dir: &std::path::Path) -> Sequence {
    let spec = ScenarioSpec {
        frames: 24,
        width: 240,
        height: 240,
        detail: 0.25,
        ..ScenarioSpec::new(name, Phase::Train, 3)
    };
    let truth = Scenario::new(spec).unwrap().write(dir, |_, _| {}).unwrap();
    let seq = Sequence::open(dir).unwrap();
    assert_eq!(
        seq.groundtruth(),
        truth.as_slice(),
        "what the renderer wrote is what the reader reads"
    );
    assert_eq!(seq.size(), (240, 240));
    seq
}

#[test]
fn ground_truth_as_detections_scores_ap_one_through_the_csv() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = render(ScenarioName::CarChaser, &tmp.path().join("seq"));
    let positives = seq.groundtruth().iter().flatten().count();
    assert!(
        positives > 0,
        "the first frames of a rendered phase show the target"
    );
    let detections: Vec<Detection> = seq
        .groundtruth()
        .iter()
        .enumerate()
        .filter_map(|(index, b)| {
            b.map(|bbox| Detection {
                index,
                score: 1.0 - index as f64 / 100.0,
                bbox,
            })
        })
        .collect();
    let csv = tmp.path().join("det.csv");
    write_detections(&csv, &detections).unwrap();
    let read = read_detections(&csv, seq.len()).unwrap();
    let ap = voc07_ap(seq.groundtruth(), &read);
    assert_eq!(ap.positives, positives);
    assert!(
        (ap.ap - 1.0).abs() < 1e-9,
        "AP of the ground truth itself: {}",
        ap.ap
    );

    // Shifting every box by half its width leaves IoU 1/3 < 0.5: all false positives.
    let shifted: Vec<Detection> = read
        .iter()
        .map(|d| Detection {
            bbox: BBox {
                x: d.bbox.x + d.bbox.w / 2.0,
                ..d.bbox
            },
            ..*d
        })
        .collect();
    assert_eq!(voc07_ap(seq.groundtruth(), &shifted).ap, 0.0);

    // The renderer marks the look-alikes; firing on them above the target
    // costs AP, all of which their confusion measure gives back. (A car in
    // convoy behind the target starts on top of it, its route clamped at the
    // start: such a box matches the target instead.)
    let lookalikes = seq.lookalikes().expect("rendered folders mark their look-alikes");
    let on_target = |index: usize, b: &BBox| seq.truth(index).is_some_and(|t| voc_overlap(b, &t) > 0.5);
    let fooled: Vec<Detection> = lookalikes
        .iter()
        .enumerate()
        .flat_map(|(index, boxes)| {
            boxes
                .iter()
                .filter(move |b| !on_target(index, b))
                .map(move |&bbox| Detection {
                    index,
                    score: 2.0,
                    bbox,
                })
        })
        .collect();
    let on_lookalikes = fooled.len();
    assert!(on_lookalikes > 0, "the convoy look-alike is in view");
    let fooled = [fooled, read].concat();
    let c = lookalike_confusion(seq.groundtruth(), lookalikes, &fooled);
    assert!(voc07_ap(seq.groundtruth(), &fooled).ap < 1.0);
    assert_eq!(c.on_lookalikes, on_lookalikes);
    assert!((c.ap_without_lookalikes - 1.0).abs() < 1e-9, "{c:?}");
    assert_eq!(c.top_lookalikes, on_lookalikes.min(positives));
}

#[test]
fn tracker_replay_on_a_rendered_sequence_clicks_and_scores() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = render(ScenarioName::CarChaser, tmp.path());
    let mut tracker = MedianFlow::new(MedianFlowParams::default());
    let run = replay(&seq, &mut tracker, |_, truth| {
        Ok::<_, std::convert::Infallible>(truth)
    })
    .unwrap();
    let target_frames = seq.groundtruth().iter().flatten().count();
    assert_eq!(run.records.len(), seq.len());
    assert!(
        target_frames > 0,
        "the first frames of a rendered phase show the target"
    );
    assert!(
        run.clicks() >= 1 && run.clicks() <= target_frames,
        "{} clicks for {target_frames} target frames",
        run.clicks()
    );
    // Every target frame is either a click frame or scored.
    assert_eq!(run.clicks() + run.scored_frames(), target_frames);
    // The rendered car is textured and the camera follows it: the tracker
    // holds it through most frames, where a box left at the start would not.
    let mean = run.mean_iou().expect("frames were scored");
    assert!(
        mean >= 0.6 && run.clicks() * 4 <= target_frames,
        "mean IoU {mean:.3} with {} clicks over {target_frames} target frames",
        run.clicks()
    );
    let standing: f64 = {
        let first = seq.groundtruth().iter().flatten().next().expect("a target frame");
        let scored: Vec<f64> = run
            .records
            .iter()
            .filter(|r| r.iou.is_some())
            .map(|r| seq.truth(r.frame).map_or(0.0, |t| t.iou(first)))
            .collect();
        scored.iter().sum::<f64>() / scored.len() as f64
    };
    assert!(
        mean > standing,
        "tracked {mean:.3} against a box left standing {standing:.3}"
    );
}
