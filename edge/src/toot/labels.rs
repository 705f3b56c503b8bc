//! How good each round's label was: for every round of a run, the IoU of
//! the box it trained on and of the tracker's box with the ground truth,
//! and the round's loss, written as `labels.csv`. A run whose AP falls is
//! read from here: a tracker holding part of the target, labels drifting
//! off it, a loss that climbs.

use super::TootError;
use std::fmt::Write as _;
use std::path::Path;

/// The header of `labels.csv`.
pub const LABELS_HEADER: &str = "run,round,frame,u,label_iou,tracker_iou,loss";

/// One round's label against the ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabelRow {
    /// The round, 1-based within its run.
    pub round: usize,
    /// Its train frame, 1-based in its folder.
    pub frame: usize,
    /// The user annotated the frame (the label is the click's or the box's).
    pub u: bool,
    /// IoU of the trained box with the ground truth (`None`: the frame has
    /// no target, so the label is wrong whatever it is).
    pub label_iou: Option<f64>,
    /// IoU of the tracker's box on the frame with the ground truth (`None`
    /// without a tracker box or without a target).
    pub tracker_iou: Option<f64>,
    /// The round's MultiBox loss before its step.
    pub loss: Option<f32>,
}

/// Writes `labels.csv` (columns [`LABELS_HEADER`], `run` 1-based, empty
/// fields where a value is `None`) for `runs` to `path`.
pub fn write_csv(path: &Path, runs: &[Vec<LabelRow>]) -> Result<(), TootError> {
    let mut text = String::from(LABELS_HEADER);
    text.push('\n');
    let field = |v: Option<f64>| v.map(|v| format!("{v:.4}")).unwrap_or_default();
    for (k, run) in runs.iter().enumerate() {
        for row in run {
            writeln!(
                text,
                "{},{},{},{},{},{},{}",
                k + 1,
                row.round,
                row.frame,
                u8::from(row.u),
                field(row.label_iou),
                field(row.tracker_iou),
                field(row.loss.map(f64::from)),
            )
            .expect("writing to a String");
        }
    }
    std::fs::write(path, text).map_err(|source| TootError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_csv_has_a_line_per_round_and_empty_fields_for_none() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("labels.csv");
        let row = LabelRow {
            round: 1,
            frame: 7,
            u: true,
            label_iou: Some(0.5),
            tracker_iou: None,
            loss: Some(2.25),
        };
        let hidden = LabelRow {
            round: 2,
            frame: 8,
            u: false,
            label_iou: None,
            ..row
        };
        write_csv(&path, &[vec![row, hidden], vec![row]]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            text,
            format!("{LABELS_HEADER}\n1,1,7,1,0.5000,,2.2500\n1,2,8,0,,,2.2500\n2,1,7,1,0.5000,,2.2500\n")
        );
    }
}
