//! The edge's training events (`TrainingEvents` RPC) as the journal's
//! trained frames.

use super::{BBox, FrameKind, TrainedFrame};
use clickbait_proto::v1 as pb;

impl TrainedFrame {
    /// The frame of `event`, from the edge the ground station calls `edge`;
    /// `None` for an event without a known kind or a box (a newer or
    /// broken edge), which the journal cannot label.
    pub fn from_event(edge: &str, event: pb::TrainingEvent) -> Option<Self> {
        let kind = match pb::TrainingEventKind::try_from(event.kind).ok()? {
            pb::TrainingEventKind::Click => FrameKind::Click,
            pb::TrainingEventKind::Track => FrameKind::Track,
            pb::TrainingEventKind::Negative => FrameKind::Negative,
            pb::TrainingEventKind::Unspecified => return None,
        };
        let b = event.bbox?;
        Some(TrainedFrame {
            edge: edge.to_string(),
            edge_click: event.click,
            frame_id: event.frame_id,
            kind,
            bbox: BBox {
                x: b.x,
                y: b.y,
                w: b.w,
                h: b.h,
            },
            width: event.width,
            height: event.height,
            jpeg: event.jpeg,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(kind: pb::TrainingEventKind) -> pb::TrainingEvent {
        pb::TrainingEvent {
            frame_id: 812,
            timestamp_us: 1,
            kind: kind.into(),
            bbox: Some(pb::BoundingBox {
                x: 1.0,
                y: 2.0,
                w: 3.0,
                h: 4.0,
            }),
            click: 5,
            width: 720,
            height: 480,
            jpeg: vec![0xff, 0xd8],
        }
    }

    #[test]
    fn an_event_becomes_the_frame_it_names() {
        let frame = TrainedFrame::from_event("e1", event(pb::TrainingEventKind::Track)).unwrap();
        assert_eq!(
            frame,
            TrainedFrame {
                edge: "e1".into(),
                edge_click: 5,
                frame_id: 812,
                kind: FrameKind::Track,
                bbox: BBox {
                    x: 1.0,
                    y: 2.0,
                    w: 3.0,
                    h: 4.0
                },
                width: 720,
                height: 480,
                jpeg: vec![0xff, 0xd8],
            }
        );
        let negative = TrainedFrame::from_event("e1", event(pb::TrainingEventKind::Negative)).unwrap();
        assert_eq!(negative.kind, FrameKind::Negative);
    }

    #[test]
    fn an_event_without_a_kind_or_a_box_is_refused() {
        assert_eq!(
            TrainedFrame::from_event("e1", event(pb::TrainingEventKind::Unspecified)),
            None
        );
        let unknown = pb::TrainingEvent {
            kind: 42,
            ..event(pb::TrainingEventKind::Click)
        };
        assert_eq!(TrainedFrame::from_event("e1", unknown), None);
        let boxless = pb::TrainingEvent {
            bbox: None,
            ..event(pb::TrainingEventKind::Click)
        };
        assert_eq!(TrainedFrame::from_event("e1", boxless), None);
    }
}
