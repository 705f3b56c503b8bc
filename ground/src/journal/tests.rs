use super::*;

fn journal() -> (tempfile::TempDir, Journal) {
    let dir = tempfile::tempdir().unwrap();
    let journal = Journal::open(dir.path().join("flight.db")).unwrap();
    (dir, journal)
}

fn click(edge: &str, kind: ClickKind, edge_click: u64) -> NewClick {
    NewClick {
        edge: edge.into(),
        frame_id: 40 + edge_click,
        x: 10.5,
        y: 20.25,
        kind,
        bbox: Some(BBox {
            x: 1.0,
            y: 2.0,
            w: 30.0,
            h: 40.0,
        }),
        edge_click: Some(edge_click),
    }
}

fn frame(edge: &str, kind: FrameKind, edge_click: u64, frame_id: u64) -> TrainedFrame {
    TrainedFrame {
        edge: edge.into(),
        edge_click,
        frame_id,
        kind,
        bbox: BBox {
            x: 5.0,
            y: 6.0,
            w: 7.0,
            h: 8.0,
        },
        width: 64,
        height: 48,
        jpeg: vec![0xff, 0xd8, frame_id as u8],
    }
}

fn kept(journal: &Journal, flight: FlightId) -> Vec<StoredFrame> {
    let mut frames = Vec::new();
    journal
        .kept_frames(flight, |f| {
            frames.push(f);
            Ok::<_, JournalError>(())
        })
        .unwrap();
    frames
}

#[test]
fn a_reopened_journal_has_every_record_and_a_new_flight() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.db");
    let (first, id) = {
        let journal = Journal::open(&path).unwrap();
        let flight = journal.begin_flight().unwrap();
        journal
            .record_edge(&EdgeRecord {
                ground_id: "e1".into(),
                url: "http://127.0.0.1:1".into(),
                ..Default::default()
            })
            .unwrap();
        let id = journal
            .record_click(flight, &click("e1", ClickKind::Click, 1))
            .unwrap();
        journal
            .record_round(
                flight,
                &RoundRecord {
                    edge: "e1".into(),
                    round: 1,
                    loss: Some(2.5),
                    model_version: 1,
                    ap: None,
                    at_ms: 7,
                },
            )
            .unwrap();
        journal.record_model_version(flight, "e1", 1, "round").unwrap();
        (flight, id)
    };
    let journal = Journal::open(&path).unwrap();
    let second = journal.begin_flight().unwrap();
    assert!(second > first);
    assert_eq!(journal.latest_flight().unwrap(), Some(second));
    assert_eq!(journal.flights().unwrap().len(), 2);
    let clicks = journal.clicks(first).unwrap();
    assert_eq!(clicks.len(), 1);
    assert_eq!(clicks[0].id, id);
    assert_eq!(clicks[0].click, click("e1", ClickKind::Click, 1));
    assert!(clicks[0].acknowledged_at_ms.is_some());
    assert!(journal.clicks(second).unwrap().is_empty());
    assert_eq!(journal.rounds(first).unwrap()[0].loss, Some(2.5));
    assert_eq!(journal.model_versions(first).unwrap()[0].cause, "round");
    assert_eq!(journal.edges().unwrap()[0].ground_id, "e1");
}

#[test]
fn an_edge_recorded_again_is_updated_not_doubled() {
    let (_dir, journal) = journal();
    let mut edge = EdgeRecord {
        ground_id: "e1".into(),
        url: "http://127.0.0.1:1".into(),
        ..Default::default()
    };
    journal.record_edge(&edge).unwrap();
    edge.name = "drone-1".into();
    journal.record_edge(&edge).unwrap();
    assert_eq!(journal.edges().unwrap(), vec![edge]);
}

#[test]
fn a_box_acknowledges_a_click_recorded_without_one() {
    let (_dir, journal) = journal();
    let flight = journal.begin_flight().unwrap();
    let pending = NewClick {
        bbox: None,
        edge_click: None,
        ..click("e1", ClickKind::Click, 3)
    };
    let id = journal.record_click(flight, &pending).unwrap();
    assert_eq!(journal.clicks(flight).unwrap()[0].acknowledged_at_ms, None);
    let bbox = BBox {
        x: 3.0,
        y: 4.0,
        w: 5.0,
        h: 6.0,
    };
    journal.record_box(id, bbox, Some(3)).unwrap();
    let stored = &journal.clicks(flight).unwrap()[0];
    assert_eq!(stored.click.bbox, Some(bbox));
    assert_eq!(stored.click.edge_click, Some(3));
    assert!(stored.acknowledged_at_ms.is_some());
    assert!(matches!(
        journal.record_box(ClickId(99), bbox, None),
        Err(JournalError::NoClick(ClickId(99)))
    ));
    assert!(matches!(
        journal.record_undo(ClickId(99)),
        Err(JournalError::NoClick(_))
    ));
}

#[test]
fn trained_frames_tie_to_their_click_and_leave_with_its_undo() {
    let (_dir, journal) = journal();
    let flight = journal.begin_flight().unwrap();
    let first = journal
        .record_click(flight, &click("e1", ClickKind::Click, 1))
        .unwrap();
    let second = journal
        .record_click(flight, &click("e1", ClickKind::Click, 2))
        .unwrap();
    let negative = journal
        .record_click(flight, &click("e1", ClickKind::Negative, 1))
        .unwrap();
    assert_eq!(
        journal
            .record_trained_frame(flight, &frame("e1", FrameKind::Click, 1, 41))
            .unwrap(),
        Some(first)
    );
    journal
        .record_trained_frame(flight, &frame("e1", FrameKind::Track, 1, 42))
        .unwrap();
    journal
        .record_trained_frame(flight, &frame("e1", FrameKind::Click, 2, 50))
        .unwrap();
    journal
        .record_trained_frame(flight, &frame("e1", FrameKind::Track, 2, 51))
        .unwrap();
    assert_eq!(
        journal
            .record_trained_frame(flight, &frame("e1", FrameKind::Negative, 1, 60))
            .unwrap(),
        Some(negative)
    );
    // From a click this station never saw (another edge's numbering).
    assert_eq!(
        journal
            .record_trained_frame(flight, &frame("e2", FrameKind::Track, 1, 70))
            .unwrap(),
        None
    );
    assert_eq!(journal.last_click(flight, "e1").unwrap(), Some(second));
    journal.record_undo(second).unwrap();
    assert_eq!(journal.last_click(flight, "e1").unwrap(), Some(first));
    let ids: Vec<u64> = kept(&journal, flight).iter().map(|f| f.frame.frame_id).collect();
    assert_eq!(ids, [41, 42, 60, 70]);
    let stored = &kept(&journal, flight)[0];
    assert_eq!(stored.click, Some(first));
    assert_eq!(stored.frame, frame("e1", FrameKind::Click, 1, 41));
    assert!(journal.clicks(flight).unwrap()[1].undone);
}

#[test]
fn an_edge_that_restarted_and_counts_again_ties_to_its_newest_click() {
    let (_dir, journal) = journal();
    let flight = journal.begin_flight().unwrap();
    journal
        .record_click(flight, &click("e1", ClickKind::Click, 1))
        .unwrap();
    let again = journal
        .record_click(flight, &click("e1", ClickKind::Click, 1))
        .unwrap();
    assert_eq!(
        journal.find_click(flight, "e1", ClickKind::Click, 1).unwrap(),
        Some(again)
    );
    assert_eq!(
        journal.find_click(flight, "e1", ClickKind::Negative, 1).unwrap(),
        None
    );
}

#[test]
fn a_journal_from_a_newer_build_is_refused_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flight.db");
    {
        let conn = Connection::open(&path).unwrap();
        conn.pragma_update(None, "user_version", schema::current() + 1)
            .unwrap();
    }
    assert!(matches!(
        Journal::open(&path),
        Err(JournalError::Newer { found, .. }) if found == schema::current() + 1
    ));
}

#[test]
fn a_file_that_is_not_a_journal_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("not.db");
    std::fs::write(
        &path,
        b"this is not an SQLite file, it is long enough to have a header",
    )
    .unwrap();
    let error = Journal::open(&path).err().expect("refused");
    assert!(error.to_string().contains("not.db"), "{error}");
}
