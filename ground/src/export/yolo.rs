//! YOLO: `images/`, `labels/` (one `class cx cy w h` line per object,
//! normalised by the frame's size) and `classes.txt`.

use super::{ExportError, Label, Layout, Sink, CLASS};

/// Nothing to remember between images.
pub(super) struct Yolo;

impl Layout for Yolo {
    fn add(&mut self, sink: &mut dyn Sink, label: &Label<'_>) -> Result<(), ExportError> {
        sink.put(&format!("images/{}.jpg", label.name), label.jpeg)?;
        let (w, h) = (label.width as f64, label.height as f64);
        let b = label.bbox;
        let line = format!(
            "0 {:.6} {:.6} {:.6} {:.6}\n",
            (b.x + b.w / 2.0) / w,
            (b.y + b.h / 2.0) / h,
            b.w / w,
            b.h / h
        );
        sink.put(&format!("labels/{}.txt", label.name), line.as_bytes())
    }

    fn finish(&mut self, sink: &mut dyn Sink) -> Result<(), ExportError> {
        sink.put("classes.txt", format!("{CLASS}\n").as_bytes())
    }
}
