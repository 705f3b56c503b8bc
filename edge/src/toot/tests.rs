//! The strategies' bookkeeping on a small rendered sequence with the tiny
//! detector, and the timeline's averaging and CSV.

use super::rounds::{self, write_csv, ROUNDS_HEADER};
use super::*;
use crate::detect::SsdConfig;
use crate::engine::{ClickBoxes, ClickSegmenter};
use crate::geometry::BBox;
use crate::scenario::{Phase, Scenario, ScenarioName, ScenarioSpec};
use crate::segment::SegmentError;
use crate::sequence::Sequence;
use crate::track::{replay, MedianFlow, MedianFlowParams};
use crate::train::{AdamParams, Trainer};
use candle_core::Device;
use image::RgbImage;
use std::sync::OnceLock;

/// Frames rendered; the first [`TRAIN`] train, the rest test. Few, since a
/// round of even the tiny detector takes a good part of a second on
/// candle's CPU convolutions in the dev profile.
const FRAMES: usize = 12;
const TRAIN: usize = 8;

/// Boxes a square of [`SQUARE`] pixels around each click: a segmenter whose
/// answers the test can predict.
struct SquareSegmenter;
const SQUARE: f64 = 24.0;

fn square(click: (f64, f64)) -> BBox {
    BBox::from_center(click.0, click.1, SQUARE, SQUARE)
}

impl ClickSegmenter for SquareSegmenter {
    fn click_boxes(&self, _: &RgbImage, click: (f64, f64)) -> Result<ClickBoxes, SegmentError> {
        Ok(ClickBoxes {
            train: square(click),
            track: square(click),
        })
    }
}

/// The small rendered sequence, rendered once for all the tests.
fn rendered() -> Sequence {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    let dir = DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let spec = ScenarioSpec {
            frames: FRAMES,
            width: 128,
            height: 128,
            detail: 0.08,
            ..ScenarioSpec::new(ScenarioName::CarChaser, Phase::Train, 3)
        };
        Scenario::new(spec).unwrap().write(dir.path(), |_, _| {}).unwrap();
        dir
    });
    Sequence::open(dir.path()).unwrap()
}

fn bench(strategy: Strategy, runs: usize) -> Benchmark {
    Benchmark {
        strategy,
        runs,
        seed: 4,
        eval_every: 3,
        p_f: None,
        tight_start: false,
        label_check: None,
        keep_best: false,
    }
}

fn run(seq: &Sequence, bench: &Benchmark) -> Outcome {
    let tiny = Trainer::new(SsdConfig::Tiny, &Device::Cpu, AdamParams::default(), 0).unwrap();
    let start = StartingWeights::of(&tiny, AdamParams::default()).unwrap();
    let train = TrainPhase {
        seq,
        frames: 0..TRAIN,
    };
    let test = TestSet::load(seq, TRAIN..FRAMES, SsdConfig::Tiny.input_size()).unwrap();
    let mut seen = 0;
    let outcome = bench
        .run(&start, &SquareSegmenter, &train, &test, |_, _| seen += 1)
        .unwrap();
    assert_eq!(seen, bench.runs * (TRAIN + 1), "every row is reported");
    outcome
}

/// Frames (1-based) of the rows where `pick` holds.
fn frames(rows: &[Row], pick: impl Fn(&Row) -> bool) -> Vec<usize> {
    rows.iter().filter(|r| pick(r)).map(|r| r.frame).collect()
}

/// What every strategy's timeline satisfies: rounds count the trained rows,
/// annotations train, P is known before the first frame, after every
/// `eval_every`-th frame and after the last, and a model no round changed
/// keeps its P.
fn check_timeline(rows: &[Row], eval_every: usize) {
    assert_eq!(rows.len(), TRAIN + 1);
    assert_eq!((rows[0].round, rows[0].frame, rows[0].p.is_some()), (0, 0, true));
    let mut last_evaluated = (0, rows[0].p);
    for pair in rows.windows(2) {
        let (before, row) = (pair[0], pair[1]);
        assert_eq!(row.frame, before.frame + 1);
        assert_eq!(row.round, before.round + usize::from(row.trained), "{row:?}");
        assert!(!row.u || row.trained, "an annotation trains: {row:?}");
        let due = row.frame % eval_every == 0 || row.frame == TRAIN;
        assert_eq!(row.p.is_some(), due, "{row:?}");
        if row.p.is_some() {
            if row.round == last_evaluated.0 {
                assert_eq!(row.p, last_evaluated.1, "no round, same model: {row:?}");
            }
            last_evaluated = (row.round, row.p);
        }
    }
    assert!(rows.iter().filter_map(|r| r.p).all(|p| (0.0..=1.0).contains(&p)));
}

#[test]
fn bbox_and_click_annotate_and_train_every_target_frame() {
    let seq = rendered();
    let targets: Vec<usize> = (0..TRAIN)
        .filter(|&i| seq.truth(i).is_some())
        .map(|i| i + 1)
        .collect();
    assert!(targets.len() >= 3, "the rendered car is on screen: {targets:?}");
    for (strategy, runs) in [(Strategy::Bbox, 2), (Strategy::Click, 1)] {
        let out = run(&seq, &bench(strategy, runs));
        for rows in out.runs.iter().chain([&out.mean]) {
            check_timeline(rows, 3);
            assert_eq!(frames(rows, |r| r.u), targets, "{strategy:?}");
            assert_eq!(frames(rows, |r| r.trained), targets, "{strategy:?}");
        }
        let s = &out.summary;
        assert_eq!((s.strategy, s.runs, s.p_f), (strategy, runs, None));
        assert_eq!((s.rounds, s.clicks_total), (targets.len(), targets.len()));
        assert_eq!(s.clicks_to_p_f, None);
        assert!(s.mean_itb.is_some() && s.p_max >= s.p0);
        assert_eq!(out.first_model.rounds() as usize, targets.len());
    }
}

#[test]
fn track_clicks_as_the_contracts_scripted_user_and_trains_on_held_frames() {
    let seq = rendered();
    let out = run(&seq, &bench(Strategy::Track, 1));
    let rows = &out.runs[0];
    check_timeline(rows, 3);

    // The `track` command's replay with the same boxes: the same clicks, and
    // a round on each click and on each frame the tracker held. The replay
    // is causal, so its records of the train frames ignore the later ones.
    let mut tracker = MedianFlow::new(MedianFlowParams::default());
    let expected = replay(&seq, &mut tracker, |_, truth| {
        Ok::<_, std::convert::Infallible>(square(truth.center()))
    })
    .unwrap();
    let records = &expected.records[..TRAIN];
    let clicked: Vec<usize> = records
        .iter()
        .filter(|r| r.clicked)
        .map(|r| r.frame + 1)
        .collect();
    let held: Vec<usize> = records
        .iter()
        .filter(|r| r.clicked || matches!(r.tracker, Some(Ok(_))))
        .map(|r| r.frame + 1)
        .collect();
    assert!(!clicked.is_empty());
    assert!(
        held.len() > clicked.len(),
        "the tracker adds rounds: {clicked:?} {held:?}"
    );
    assert_eq!(frames(rows, |r| r.u), clicked);
    assert_eq!(frames(rows, |r| r.trained), held);
    assert_eq!(out.summary.clicks_total, clicked.len());
    assert_eq!(out.summary.rounds, held.len());

    // One label row per round, scored against the ground truth: a click's
    // square is the segmenter's box around the true centre.
    let labels = &out.labels[0];
    assert_eq!(labels.iter().map(|l| l.frame).collect::<Vec<_>>(), held);
    assert_eq!(
        labels.iter().map(|l| l.round).collect::<Vec<_>>(),
        (1..=held.len()).collect::<Vec<_>>()
    );
    for label in labels {
        let truth = seq.truth(label.frame - 1);
        let square_iou = truth.map(|t| square(t.center()).iou(&t));
        if label.u {
            // The tracker starts from the click's box.
            assert_eq!(label.label_iou, square_iou, "{label:?}");
            assert_eq!(label.tracker_iou, square_iou, "{label:?}");
        } else {
            assert!(label.tracker_iou.is_some() || truth.is_none(), "{label:?}");
        }
        assert!(label.loss.is_some_and(f32::is_finite), "{label:?}");
    }
    assert!(out.best.is_none(), "kept only when asked");
}

#[test]
fn the_best_round_is_kept_with_its_test_ap() {
    let seq = rendered();
    let out = run(
        &seq,
        &Benchmark {
            keep_best: true,
            ..bench(Strategy::Bbox, 2)
        },
    );
    let best = out.best.as_ref().expect("asked for");
    let rows = &out.runs[0];
    let p_max = rows.iter().filter_map(|r| r.p).fold(f64::MIN, f64::max);
    assert_eq!(best.p, p_max);
    let first = rows.iter().find(|r| r.p == Some(p_max)).unwrap();
    assert_eq!((best.round, best.frame), (first.round, first.frame));
    // The kept weights are the ones evaluated then: their AP is the same.
    let test = TestSet::load(&seq, TRAIN..FRAMES, SsdConfig::Tiny.input_size()).unwrap();
    let detector =
        crate::detect::Detector::from_tensors(SsdConfig::Tiny, best.weights.clone(), &Device::Cpu).unwrap();
    assert!((test.average_precision(&detector).unwrap() - best.p).abs() < 1e-9);
}

#[test]
fn our_strategies_keep_the_bookkeeping_and_select_only_drops_rounds() {
    let seq = rendered();
    let track = run(&seq, &bench(Strategy::Track, 1));
    // Two runs: strategies that consult the detector average over runs too.
    let select = run(&seq, &bench(Strategy::TrackSelect, 2));
    let reacquire = run(&seq, &bench(Strategy::TrackReacquire, 2));
    for out in [&select, &reacquire] {
        for rows in &out.runs {
            check_timeline(rows, 3);
            let clicked = frames(rows, |r| r.u);
            assert!(clicked.iter().all(|&f| seq.truth(f - 1).is_some()), "{clicked:?}");
        }
        assert_eq!(out.mean.len(), TRAIN + 1);
        assert!(out.summary.p_max >= out.summary.p0);
    }
    // Skipping rounds changes nothing the tracker or the user sees.
    let (t, s) = (&track.runs[0], &select.runs[0]);
    assert_eq!(frames(s, |r| r.u), frames(t, |r| r.u));
    let trained = frames(t, |r| r.trained);
    assert!(frames(s, |r| r.trained).iter().all(|f| trained.contains(f)));
}

#[test]
fn bad_requests_are_refused() {
    let seq = rendered();
    let tiny = Trainer::new(SsdConfig::Tiny, &Device::Cpu, AdamParams::default(), 0).unwrap();
    let start = StartingWeights::of(&tiny, AdamParams::default()).unwrap();
    let test = TestSet::load(&seq, TRAIN..FRAMES, 96).unwrap();
    let train = TrainPhase {
        seq: &seq,
        frames: 0..TRAIN,
    };
    let refuse = |b: Benchmark, train: &TrainPhase| {
        let err = b
            .run(&start, &SquareSegmenter, train, &test, |_, _| {})
            .err()
            .unwrap();
        assert!(matches!(err, TootError::Invalid(_)), "{err}");
    };
    refuse(bench(Strategy::Bbox, 0), &train);
    refuse(
        Benchmark {
            eval_every: 0,
            ..bench(Strategy::Bbox, 1)
        },
        &train,
    );
    let past_the_end = TrainPhase {
        seq: &seq,
        frames: 0..FRAMES + 1,
    };
    refuse(bench(Strategy::Bbox, 1), &past_the_end);
}

fn row(round: usize, frame: usize, u: bool, trained: bool, p: Option<f64>) -> Row {
    Row {
        round,
        frame,
        u,
        trained,
        p,
    }
}

#[test]
fn runs_with_one_schedule_average_into_it_and_the_papers_curve() {
    let a = vec![
        row(0, 0, false, false, Some(0.1)),
        row(1, 1, true, true, None),
        row(1, 2, false, false, None),
        row(2, 3, false, true, Some(0.5)),
    ];
    let mut b = a.clone();
    b[3].p = Some(0.3);
    let mean = rounds::mean(&[a.clone(), b]).unwrap();
    let schedule = |rows: &[Row]| {
        rows.iter()
            .map(|r| (r.round, r.frame, r.u, r.trained))
            .collect::<Vec<_>>()
    };
    assert_eq!(schedule(&mean), schedule(&a));
    assert_eq!(mean[3].p, Some(0.4));
    assert_eq!(mean[1].p, None);
    let curve = rounds::curve(&mean).unwrap();
    assert_eq!(curve.rounds(), 2);
    assert!(curve.clicked(1) && !curve.clicked(2));
    assert_eq!(
        curve.performance(1),
        Some(0.25),
        "interpolated between rounds 0 and 2"
    );

    let mut other_grid = a.clone();
    other_grid[2].p = Some(0.2);
    assert!(matches!(
        rounds::mean(&[a.clone(), other_grid]),
        Err(TootError::RunsDiffer { run: 2 })
    ));
    assert!(matches!(
        rounds::mean(&[a.clone(), a[..3].to_vec()]),
        Err(TootError::RunsDiffer { run: 2 })
    ));
}

#[test]
fn runs_with_other_schedules_average_into_their_rounded_mean_run() {
    // Over frames 1-4, run a clicks on 1 and 3 and trains on all four;
    // run b clicks on 1 only and trains on 1 and 2; run c clicks on 1, 2, 4
    // and trains on 1, 2, 4.
    let a = vec![
        row(0, 0, false, false, Some(0.1)),
        row(1, 1, true, true, None),
        row(2, 2, false, true, Some(0.3)),
        row(3, 3, true, true, None),
        row(4, 4, false, true, Some(0.6)),
    ];
    let b = vec![
        row(0, 0, false, false, Some(0.1)),
        row(1, 1, true, true, None),
        row(2, 2, false, true, Some(0.2)),
        row(2, 3, false, false, None),
        row(2, 4, false, false, Some(0.3)),
    ];
    let c = vec![
        row(0, 0, false, false, Some(0.1)),
        row(1, 1, true, true, None),
        row(2, 2, true, true, Some(0.4)),
        row(2, 3, false, false, None),
        row(3, 4, true, true, Some(0.3)),
    ];
    let mean = rounds::mean(&[a, b, c]).unwrap();
    // Clicks so far: means 1, 4/3, 5/3, 2 -> 1, 1, 2, 2; rounds so far:
    // means 1, 2, 7/3, 3 -> 1, 2, 2, 3, but frame 3's click trains a round.
    let got: Vec<_> = mean.iter().map(|r| (r.round, r.u, r.trained)).collect();
    assert_eq!(
        got,
        [
            (0, false, false),
            (1, true, true),
            (2, false, true),
            (3, true, true),
            (3, false, false)
        ]
    );
    assert!((mean[2].p.unwrap() - 0.3).abs() < 1e-12);
    assert!((mean[4].p.unwrap() - 0.4).abs() < 1e-12);
    assert_eq!(rounds::curve(&mean).unwrap().rounds(), 3);
}

#[test]
fn the_summary_counts_clicks_to_p_f_and_the_itb_up_to_it() {
    // Clicks on rounds 1 and 3 of 4; P evaluated at 0, 2 and 4.
    let mean = vec![
        row(0, 0, false, false, Some(0.1)),
        row(1, 1, true, true, None),
        row(1, 2, false, false, None),
        row(2, 3, false, true, Some(0.3)),
        row(3, 4, true, true, None),
        row(4, 5, false, true, Some(0.6)),
    ];
    let summary = |p_f| Summary::of(Strategy::Track, 5, p_f, &mean).unwrap();
    let all = summary(None);
    assert_eq!(
        (all.p0, all.p_max, all.rounds, all.clicks_total),
        (0.1, 0.6, 4, 2)
    );
    assert_eq!(all.clicks_to_p_f, None);
    assert!((all.mean_itb.unwrap() - 0.5 / 2.0).abs() < 1e-12);
    // P_f = 0.3 is first measured at round 2, after one click.
    let reached = summary(Some(0.3));
    assert_eq!(reached.clicks_to_p_f, Some(1));
    assert!((reached.mean_itb.unwrap() - 0.2).abs() < 1e-12);
    assert_eq!(summary(Some(0.05)).clicks_to_p_f, Some(0), "P_0 reaches it");
    let never = summary(Some(0.7));
    assert_eq!((never.clicks_to_p_f, never.mean_itb), (None, None));
    let json = serde_json::to_value(&reached).unwrap();
    let keys: Vec<&str> = json.as_object().unwrap().keys().map(String::as_str).collect();
    let mut expected = [
        "strategy",
        "runs",
        "p0",
        "p_max",
        "p_f",
        "rounds",
        "clicks_total",
        "clicks_to_p_f",
        "mean_itb",
        "engine", // ours, beyond the contract's
    ];
    expected.sort();
    assert_eq!(keys, expected, "the contract's keys and ours");
    assert_eq!(json["strategy"], "track");
}

#[test]
fn rounds_csv_has_the_contracts_columns() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rounds.csv");
    let run = vec![row(0, 0, false, false, Some(0.25)), row(1, 1, true, true, None)];
    write_csv(&path, &[run.clone(), run]).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(ROUNDS_HEADER, "run,round,frame,u,trained,p");
    assert_eq!(
        text,
        "run,round,frame,u,trained,p\n1,0,0,0,0,0.250000\n1,1,1,1,1,\n2,0,0,0,0,0.250000\n2,1,1,1,1,\n"
    );
}
