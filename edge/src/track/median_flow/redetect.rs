//! Re-detection: when every search fails, the template's best match near the
//! last box, so that one frame the flow cannot follow need not end the track
//! ([`MedianFlowParams::redetect`]).

#[cfg(doc)]
use super::MedianFlowParams;
use super::{MedianFlow, REDETECT_REACH};
use crate::geometry::BBox;

impl MedianFlow {
    /// [`MedianFlowParams::redetect`]: the template's best match around
    /// `last`, the box on `self.prev`, if it is good enough and inside the
    /// frame.
    pub(super) fn redetect(&mut self, last: &BBox) -> Option<BBox> {
        let least = self.params.redetect.filter(|_| self.params.reanchor.is_some())?;
        let (score, cells) = self.best_match(last, REDETECT_REACH);
        if score < least {
            return None;
        }
        let found = Self::moved_by_cells(last, cells);
        let (width, height) = self.next.frame_size();
        self.check_box(&found, width as f64, height as f64).ok()?;
        Some(found)
    }
}
