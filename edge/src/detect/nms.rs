//! Greedy non-maximum suppression.

use crate::geometry::BBox;

/// SSD's suppression overlap: a box is dropped when it overlaps a kept,
/// higher-scoring box by more than this IoU.
pub const NMS_IOU: f64 = 0.45;

/// A scored box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScoredBox {
    /// Confidence in `[0, 1]`.
    pub score: f64,
    /// The box.
    pub bbox: BBox,
}

/// Keeps boxes in descending score order, dropping each one that overlaps an
/// already kept box by more than `iou`, and stops after `top_k` kept boxes.
/// Ties in score keep their input order.
pub fn nms(mut boxes: Vec<ScoredBox>, iou: f64, top_k: usize) -> Vec<ScoredBox> {
    boxes.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<ScoredBox> = Vec::new();
    for b in boxes {
        if kept.len() == top_k {
            break;
        }
        if kept.iter().all(|k| k.bbox.iou(&b.bbox) <= iou) {
            kept.push(b);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sb(score: f64, x: f64) -> ScoredBox {
        ScoredBox {
            score,
            bbox: BBox::new(x, 0.0, 10.0, 10.0),
        }
    }

    #[test]
    fn suppresses_overlaps_above_the_threshold() {
        // x = 1: IoU 9/11 = 0.82 with x = 0, suppressed; x = 4: IoU 6/14 = 0.43, kept.
        let kept = nms(
            vec![sb(0.5, 1.0), sb(0.9, 0.0), sb(0.3, 4.0), sb(0.8, 30.0)],
            NMS_IOU,
            10,
        );
        assert_eq!(kept, [sb(0.9, 0.0), sb(0.8, 30.0), sb(0.3, 4.0)]);
        // A suppressed box does not suppress others: x = 2.5 is dropped by x = 0
        // (IoU 0.6) although x = 5 overlaps only it strongly; x = 5 survives.
        let kept = nms(vec![sb(0.9, 0.0), sb(0.8, 2.5), sb(0.7, 5.0)], NMS_IOU, 10);
        assert_eq!(kept, [sb(0.9, 0.0), sb(0.7, 5.0)]);
    }

    #[test]
    fn stops_at_top_k() {
        let boxes: Vec<ScoredBox> = (0..20).map(|i| sb(i as f64 / 20.0, 20.0 * i as f64)).collect();
        let kept = nms(boxes, NMS_IOU, 5);
        assert_eq!(kept.len(), 5);
        assert_eq!(kept[0].score, 0.95);
        assert_eq!(kept[4].score, 0.75);
        assert!(nms(Vec::new(), NMS_IOU, 5).is_empty());
    }
}
