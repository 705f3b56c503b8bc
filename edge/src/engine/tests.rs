//! Every transition of the state machine, on fakes: a segmenter that boxes
//! a fixed square around each click, a tracker that plays a script, and a
//! runner that records its rounds and can be made busy.

use super::*;
use crate::detect::ScoredBox;
use std::cell::RefCell;
use std::collections::VecDeque;

const SIDE: u32 = 64;

/// Boxes a 10 x 10 square around each click and remembers the clicks.
#[derive(Default)]
struct SquareSegmenter {
    clicks: RefCell<Vec<(f64, f64)>>,
}

impl ClickSegmenter for SquareSegmenter {
    fn click_boxes(&self, frame: &RgbImage, click: (f64, f64)) -> Result<ClickBoxes, SegmentError> {
        let (width, height) = frame.dimensions();
        if !(0.0..width as f64).contains(&click.0) || !(0.0..height as f64).contains(&click.1) {
            return Err(SegmentError::OutsideFrame {
                x: click.0,
                y: click.1,
                width,
                height,
            });
        }
        self.clicks.borrow_mut().push(click);
        Ok(ClickBoxes {
            train: BBox::from_center(click.0, click.1, 10.0, 10.0),
            track: BBox::from_center(click.0, click.1, 8.0, 8.0),
        })
    }
}

/// Accepts or refuses inits as told and plays back scripted updates.
#[derive(Default)]
struct ScriptedTracker {
    refuse_init: bool,
    inits: Vec<BBox>,
    updates: VecDeque<Result<BBox, TrackFailure>>,
}

impl Tracker for ScriptedTracker {
    fn init(&mut self, _: &RgbImage, target: BBox) -> Result<(), TrackFailure> {
        self.inits.push(target);
        if self.refuse_init {
            Err(TrackFailure::Degenerate)
        } else {
            Ok(())
        }
    }

    fn update(&mut self, _: &RgbImage) -> Result<BBox, TrackFailure> {
        self.updates.pop_front().expect("update past the script")
    }
}

/// Records the target of every round (and the click it belongs to),
/// every negative round and every forgotten click; refuses new rounds
/// while `busy`; "detects" `detections` on every frame.
#[derive(Default)]
struct RecordingRunner {
    busy: bool,
    fail: bool,
    rounds: Vec<BBox>,
    owners: Vec<u64>,
    negatives: Vec<(BBox, u64)>,
    forgotten: Vec<u64>,
    detections: Vec<ScoredBox>,
    detect_calls: std::cell::Cell<usize>,
}

impl RoundRunner for RecordingRunner {
    fn is_idle(&self) -> bool {
        !self.busy
    }

    fn start_round(&mut self, _: &Arc<RgbImage>, target: BBox, click: u64) -> candle_core::Result<()> {
        if self.fail {
            candle_core::bail!("out of memory");
        }
        self.rounds.push(target);
        self.owners.push(click);
        Ok(())
    }

    fn unlearn(&mut self, _: &Arc<RgbImage>, region: BBox, click: u64) -> candle_core::Result<()> {
        if self.fail {
            candle_core::bail!("out of memory");
        }
        self.negatives.push((region, click));
        Ok(())
    }

    fn forget(&mut self, click: u64) {
        self.forgotten.push(click);
    }

    fn detect(&self, _: &RgbImage) -> candle_core::Result<Vec<ScoredBox>> {
        self.detect_calls.set(self.detect_calls.get() + 1);
        Ok(self.detections.clone())
    }
}

type TestEngine<'a> = Engine<&'a SquareSegmenter, ScriptedTracker, RecordingRunner>;

fn frame() -> Arc<RgbImage> {
    Arc::new(RgbImage::new(SIDE, SIDE))
}

fn engine<'a>(segmenter: &'a SquareSegmenter, updates: &[Result<BBox, TrackFailure>]) -> TestEngine<'a> {
    let tracker = ScriptedTracker {
        updates: updates.iter().copied().collect(),
        ..Default::default()
    };
    Engine::new(segmenter, Some(tracker), RecordingRunner::default())
}

fn tracker<'e>(engine: &'e TestEngine) -> &'e ScriptedTracker {
    engine.tracker.as_ref().expect("a tracker")
}

const CLICK: Annotation = Annotation::Click { x: 20.0, y: 30.0 };

#[test]
fn waiting_frames_do_nothing() {
    let seg = SquareSegmenter::default();
    let mut e = engine(&seg, &[]);
    let step = e.advance(&frame()).unwrap();
    assert_eq!(step.tracker, None);
    assert_eq!(step.round, RoundOutcome::NoEvent);
    assert!(!step.trained());
    assert_eq!(e.state(), State::Waiting);
    assert_eq!(
        e.counters(),
        Counters {
            frames: 1,
            ..Counters::default()
        }
    );
}

#[test]
fn a_click_is_segmented_starts_the_tracker_and_trains() {
    let seg = SquareSegmenter::default();
    let mut e = engine(&seg, &[]);
    let step = e.annotate(&frame(), CLICK).unwrap();
    let target = BBox::from_center(20.0, 30.0, 10.0, 10.0);
    assert_eq!(*seg.clicks.borrow(), [(20.0, 30.0)]);
    assert_eq!(tracker(&e).inits, [target]);
    assert_eq!(step.tracker, Some(Ok(target)));
    assert_eq!(step.round, RoundOutcome::Started(target));
    assert_eq!(e.runner().rounds, [target]);
    assert_eq!(e.state(), State::Tracking);
    assert_eq!(
        e.counters(),
        Counters {
            frames: 1,
            annotations: 1,
            rounds: 1,
            ..Counters::default()
        }
    );
}

#[test]
fn a_drawn_box_skips_the_segmenter() {
    let seg = SquareSegmenter::default();
    let mut e = engine(&seg, &[]);
    let drawn = BBox::new(5.0, 6.0, 20.0, 12.0);
    let step = e.annotate(&frame(), Annotation::Box(drawn)).unwrap();
    assert!(seg.clicks.borrow().is_empty());
    assert_eq!(step.round, RoundOutcome::Started(drawn));
    assert_eq!(tracker(&e).inits, [drawn]);
}

#[test]
fn a_refused_init_still_trains_but_waits() {
    let seg = SquareSegmenter::default();
    let mut e = engine(&seg, &[]);
    e.tracker.as_mut().unwrap().refuse_init = true;
    let step = e.annotate(&frame(), CLICK).unwrap();
    assert_eq!(step.tracker, Some(Err(TrackFailure::Degenerate)));
    assert!(step.trained());
    assert_eq!(e.state(), State::Waiting);
    // Waiting: the next frame does not touch the tracker.
    assert_eq!(e.advance(&frame()).unwrap().tracker, None);
}

#[test]
fn a_held_target_becomes_a_new_click_at_the_tracked_centre() {
    let seg = SquareSegmenter::default();
    let tracked = BBox::new(30.0, 20.0, 16.0, 8.0);
    let mut e = engine(&seg, &[Ok(tracked)]);
    e.annotate(&frame(), CLICK).unwrap();
    let step = e.advance(&frame()).unwrap();
    assert_eq!(step.tracker, Some(Ok(tracked)));
    assert_eq!(seg.clicks.borrow()[1], (38.0, 24.0));
    let segmented = BBox::from_center(38.0, 24.0, 10.0, 10.0);
    assert_eq!(step.round, RoundOutcome::Started(segmented));
    assert_eq!(e.runner().rounds[1], segmented);
    assert_eq!(e.state(), State::Tracking);
    assert_eq!((e.counters().annotations, e.counters().rounds), (1, 2));
}

#[test]
fn a_box_partly_off_the_frame_clicks_its_visible_centre() {
    let seg = SquareSegmenter::default();
    let tracked = BBox::new(54.0, 10.0, 20.0, 10.0); // 10 of 20 columns inside
    let mut e = engine(&seg, &[Ok(tracked)]);
    e.annotate(&frame(), CLICK).unwrap();
    e.advance(&frame()).unwrap();
    assert_eq!(seg.clicks.borrow()[1], (59.0, 15.0));
}

#[test]
fn a_lost_target_waits_for_the_user() {
    let seg = SquareSegmenter::default();
    let outside = BBox::new(70.0, 10.0, 10.0, 10.0);
    let mut e = engine(&seg, &[Err(TrackFailure::NoPoints), Ok(outside)]);
    e.annotate(&frame(), CLICK).unwrap();
    let step = e.advance(&frame()).unwrap();
    assert_eq!(step.tracker, Some(Err(TrackFailure::NoPoints)));
    assert_eq!(step.round, RoundOutcome::NoEvent);
    assert_eq!(e.state(), State::Waiting);
    assert_eq!(
        e.advance(&frame()).unwrap().tracker,
        None,
        "no update while waiting"
    );

    // A box with no pixel in the frame is a failure too.
    e.annotate(&frame(), CLICK).unwrap();
    let step = e.advance(&frame()).unwrap();
    assert_eq!(step.tracker, Some(Err(TrackFailure::LeftFrame)));
    assert_eq!(e.state(), State::Waiting);
    assert_eq!(e.runner().rounds.len(), 2, "only the two clicks trained");
}

#[test]
fn the_user_can_stop_a_wrong_track() {
    let seg = SquareSegmenter::default();
    let mut e = engine(&seg, &[]);
    e.annotate(&frame(), CLICK).unwrap();
    e.stop_tracking();
    assert_eq!(e.state(), State::Waiting);
    assert_eq!(e.advance(&frame()).unwrap().tracker, None);
}

#[test]
fn a_busy_runner_drops_events_but_the_tracker_sees_every_frame() {
    let seg = SquareSegmenter::default();
    let tracked = BBox::new(30.0, 20.0, 16.0, 8.0);
    let mut e = engine(&seg, &[Ok(tracked), Ok(tracked)]);
    e.annotate(&frame(), CLICK).unwrap();
    e.runner.busy = true;
    let step = e.advance(&frame()).unwrap();
    assert_eq!(step.tracker, Some(Ok(tracked)));
    assert_eq!(step.round, RoundOutcome::Dropped);
    assert_eq!(seg.clicks.borrow().len(), 1, "a dropped frame is not segmented");
    // A click while busy still restarts the tracker; its round is dropped.
    let step = e.annotate(&frame(), CLICK).unwrap();
    assert_eq!(step.round, RoundOutcome::Dropped);
    assert_eq!(tracker(&e).inits.len(), 2);
    assert_eq!(e.state(), State::Tracking);
    e.runner.busy = false;
    assert!(e.advance(&frame()).unwrap().trained());
    assert_eq!(
        e.counters(),
        Counters {
            frames: 4,
            annotations: 2,
            rounds: 2,
            dropped: 2,
            ..Counters::default()
        }
    );
}

#[test]
fn without_a_tracker_only_the_user_trains() {
    let seg = SquareSegmenter::default();
    let mut e: TestEngine = Engine::new(&seg, None, RecordingRunner::default());
    let step = e.annotate(&frame(), CLICK).unwrap();
    assert_eq!(step.tracker, None);
    assert!(step.trained());
    assert_eq!(e.state(), State::Waiting);
    assert_eq!(e.advance(&frame()).unwrap().round, RoundOutcome::NoEvent);
    assert_eq!(e.runner().rounds.len(), 1);
}

#[test]
fn a_refused_click_changes_nothing_and_round_errors_surface() {
    let seg = SquareSegmenter::default();
    let mut e = engine(&seg, &[]);
    let err = e
        .annotate(&frame(), Annotation::Click { x: 64.0, y: 3.0 })
        .unwrap_err();
    assert!(
        matches!(err, EngineError::Segment { x, .. } if x == 64.0),
        "{err}"
    );
    assert_eq!((e.state(), e.counters()), (State::Waiting, Counters::default()));
    assert!(tracker(&e).inits.is_empty());

    e.runner.fail = true;
    let err = e.annotate(&frame(), CLICK).unwrap_err();
    assert!(err.to_string().contains("training round: out of memory"), "{err}");
    assert_eq!(e.counters().rounds, 0);
}

#[test]
fn the_paper_engine_never_asks_the_detector() {
    let seg = SquareSegmenter::default();
    let tracked = BBox::new(30.0, 20.0, 16.0, 8.0);
    let mut e = engine(&seg, &[Ok(tracked), Err(TrackFailure::NoPoints)]);
    e.annotate(&frame(), CLICK).unwrap();
    e.advance(&frame()).unwrap();
    e.advance(&frame()).unwrap();
    assert_eq!(e.runner().detect_calls.get(), 0);
}

/// An engine with `extensions` whose runner detects `detections`.
fn extended<'a>(
    segmenter: &'a SquareSegmenter,
    updates: &[Result<BBox, TrackFailure>],
    extensions: Extensions,
    detections: &[ScoredBox],
) -> TestEngine<'a> {
    let tracker = ScriptedTracker {
        updates: updates.iter().copied().collect(),
        ..Default::default()
    };
    let runner = RecordingRunner {
        detections: detections.to_vec(),
        ..Default::default()
    };
    Engine::with_extensions(segmenter, Some(tracker), runner, extensions)
}

#[test]
fn a_lost_target_the_detector_finds_restarts_the_tracker_without_a_click() {
    let seg = SquareSegmenter::default();
    let found = BBox::new(22.0, 26.0, 10.0, 10.0);
    let far = BBox::new(50.0, 50.0, 10.0, 10.0);
    let reacquire = Extensions {
        reacquire: Some(Reacquire::default()),
        ..Extensions::default()
    };
    let detections = [
        ScoredBox {
            score: 0.9,
            bbox: far,
        },
        ScoredBox {
            score: 0.8,
            bbox: found,
        },
    ];
    let mut e = extended(&seg, &[Err(TrackFailure::NoPoints)], reacquire, &detections);
    e.annotate(&frame(), CLICK).unwrap();
    let step = e.advance(&frame()).unwrap();
    assert!(step.reacquired);
    assert_eq!(step.tracker, Some(Ok(found)));
    assert_eq!(tracker(&e).inits[1], found, "restarted on the near box");
    assert_eq!(
        seg.clicks.borrow()[1],
        found.center(),
        "segmented as a tracked frame"
    );
    assert!(step.trained());
    assert_eq!(e.state(), State::Tracking);
    let c = e.counters();
    assert_eq!((c.annotations, c.rounds, c.reacquired), (1, 2, 1));

    // Nothing confident nearby: wait for the user as the paper does.
    let mut e = extended(&seg, &[Err(TrackFailure::NoPoints)], reacquire, &detections[..1]);
    e.annotate(&frame(), CLICK).unwrap();
    let step = e.advance(&frame()).unwrap();
    assert!(!step.reacquired);
    assert_eq!(step.tracker, Some(Err(TrackFailure::NoPoints)));
    assert_eq!(e.state(), State::Waiting);
}

#[test]
fn a_tracked_frame_the_detector_already_gets_right_skips_its_round() {
    let seg = SquareSegmenter::default();
    let tracked = BBox::new(30.0, 20.0, 16.0, 8.0);
    let segmented = BBox::from_center(38.0, 24.0, 10.0, 10.0);
    let skip = Extensions {
        skip_known: Some(SkipKnown::default()),
        ..Extensions::default()
    };
    let detections = [ScoredBox {
        score: 0.9,
        bbox: segmented,
    }];
    let mut e = extended(&seg, &[Ok(tracked)], skip, &detections);
    // The user's own click always trains.
    e.annotate(&frame(), Annotation::Box(segmented)).unwrap();
    let step = e.advance(&frame()).unwrap();
    assert_eq!(step.round, RoundOutcome::Skipped);
    assert!(!step.trained());
    assert_eq!(e.state(), State::Tracking);
    let c = e.counters();
    assert_eq!((c.rounds, c.skipped), (1, 1));

    // A target it misses trains.
    let mut e = extended(&seg, &[Ok(tracked)], skip, &[]);
    e.annotate(&frame(), CLICK).unwrap();
    assert!(e.advance(&frame()).unwrap().trained());
}

#[test]
fn a_tight_start_tracks_from_the_tight_box_and_trains_on_the_paper_box() {
    let seg = SquareSegmenter::default();
    let tracked = BBox::new(30.0, 20.0, 16.0, 8.0);
    let tight = Extensions {
        tight_start: true,
        ..Extensions::default()
    };
    let mut e = extended(&seg, &[Ok(tracked)], tight, &[]);
    let step = e.annotate(&frame(), CLICK).unwrap();
    let (train, start) = (
        BBox::from_center(20.0, 30.0, 10.0, 10.0),
        BBox::from_center(20.0, 30.0, 8.0, 8.0),
    );
    assert_eq!(tracker(&e).inits, [start]);
    assert_eq!(step.tracker, Some(Ok(start)));
    assert_eq!(step.round, RoundOutcome::Started(train));
    // A tracked frame trains on the paper's box at the tracked centre too.
    e.advance(&frame()).unwrap();
    let (cx, cy) = tracked.center();
    assert_eq!(e.runner().rounds, [train, BBox::from_center(cx, cy, 10.0, 10.0)]);
    // A drawn box is both.
    let drawn = BBox::new(5.0, 6.0, 12.0, 9.0);
    e.annotate(&frame(), Annotation::Box(drawn)).unwrap();
    assert_eq!(tracker(&e).inits[1], drawn);
}

#[test]
fn clicks_of_both_kinds_share_one_numbering_and_rounds_belong_to_their_click() {
    let seg = SquareSegmenter::default();
    let tracked = BBox::new(30.0, 20.0, 16.0, 8.0);
    let mut e = engine(&seg, &[Ok(tracked), Ok(tracked)]);
    e.annotate(&frame(), CLICK).unwrap();
    e.advance(&frame()).unwrap();
    let wrong = BBox::new(1.0, 2.0, 5.0, 5.0);
    let negative = e.reject(&frame(), wrong).unwrap();
    assert_eq!(
        negative,
        UserClick {
            number: 2,
            negative: true
        }
    );
    // The track of click 1 goes on after the negative click 2.
    e.advance(&frame()).unwrap();
    assert_eq!(e.runner().owners, [1, 1, 1]);
    assert_eq!(e.runner().negatives, [(wrong, 2)]);
    assert_eq!(e.clicks(), 2);
    let c = e.counters();
    assert_eq!((c.annotations, c.negatives, c.rounds), (1, 1, 3));
}

#[test]
fn undo_takes_back_the_newest_click_and_stops_its_track() {
    let seg = SquareSegmenter::default();
    let tracked = BBox::new(30.0, 20.0, 16.0, 8.0);
    let mut e = engine(&seg, &[Ok(tracked)]);
    assert_eq!(e.undo(), Err(NothingToUndo), "no click yet");
    e.annotate(&frame(), CLICK).unwrap();
    e.reject(&frame(), BBox::new(1.0, 2.0, 5.0, 5.0)).unwrap();
    // The negative click goes first; the track of click 1 keeps running.
    let undone = e.undo().unwrap();
    assert_eq!(
        undone,
        Undone {
            click: UserClick {
                number: 2,
                negative: true
            },
            stopped: false
        }
    );
    assert_eq!(e.state(), State::Tracking);
    assert!(e.advance(&frame()).unwrap().trained());
    // Then click 1, whose track stops: no more rounds until a new click.
    let undone = e.undo().unwrap();
    assert_eq!(undone.click.number, 1);
    assert!(undone.stopped);
    assert_eq!(e.state(), State::Waiting);
    assert_eq!(e.advance(&frame()).unwrap().round, RoundOutcome::NoEvent);
    assert_eq!(e.runner().forgotten, [2, 1]);
    assert_eq!(e.undo(), Err(NothingToUndo), "each click is undone once");
    assert_eq!(e.counters().undone, 2);

    // Numbers go on counting after an undo.
    e.annotate(&frame(), CLICK).unwrap();
    assert_eq!(e.clicks(), 3);
    assert_eq!(*e.runner().owners.last().unwrap(), 3);
}

#[test]
fn undo_reaches_back_the_last_few_clicks_only() {
    let seg = SquareSegmenter::default();
    let mut e: TestEngine = Engine::new(&seg, None, RecordingRunner::default());
    for _ in 0..UNDO_DEPTH + 2 {
        e.annotate(&frame(), CLICK).unwrap();
    }
    let undone: Vec<u64> = std::iter::from_fn(|| e.undo().ok().map(|u| u.click.number)).collect();
    let newest = (UNDO_DEPTH + 2) as u64;
    assert_eq!(undone, (3..=newest).rev().collect::<Vec<_>>());
}

#[test]
fn a_refused_negative_click_is_not_numbered() {
    let seg = SquareSegmenter::default();
    let mut e = engine(&seg, &[]);
    e.runner.fail = true;
    assert!(e.reject(&frame(), BBox::new(1.0, 2.0, 5.0, 5.0)).is_err());
    assert_eq!((e.clicks(), e.counters().negatives), (0, 0));
    assert_eq!(e.undo(), Err(NothingToUndo));
}
