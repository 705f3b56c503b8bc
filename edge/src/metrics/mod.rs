//! The paper's metrics: VOC2007 average precision of the detector
//! ([`ap`]), the detections CSV it is computed from ([`detections`]), and the
//! training-benefit metrics of time-ordered online training ([`benefit`]);
//! and ours: the share of the detector's error due to the target's
//! look-alikes ([`lookalikes`]).
//! IoU in the project's own (continuous) convention is
//! [`BBox::iou`](crate::geometry::BBox::iou).

pub mod ap;
pub mod benefit;
pub mod detections;
pub mod lookalikes;

pub use ap::{ranked_matches, voc07_ap, voc_overlap, AveragePrecision, IOU_THRESHOLD};
pub use benefit::{BenefitError, TrainingCurve};
pub use detections::{
    parse_detections, read_detections, write_detections, Detection, DetectionsError, DETECTIONS_HEADER,
};
pub use lookalikes::{lookalike_confusion, LookalikeConfusion};
