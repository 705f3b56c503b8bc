//! COCO: `annotations.json` and `images/`.

use super::{ExportError, Label, Layout, Sink, CLASS};
use crate::journal::FlightId;
use serde_json::{json, Value};

/// The images and annotations seen so far (ids from 1, as COCO's own).
pub(super) struct Coco {
    flight: FlightId,
    images: Vec<Value>,
    annotations: Vec<Value>,
}

impl Coco {
    pub(super) fn new(flight: FlightId) -> Self {
        Self {
            flight,
            images: Vec::new(),
            annotations: Vec::new(),
        }
    }
}

impl Layout for Coco {
    fn add(&mut self, sink: &mut dyn Sink, label: &Label<'_>) -> Result<(), ExportError> {
        let file = format!("{}.jpg", label.name);
        sink.put(&format!("images/{file}"), label.jpeg)?;
        let id = self.images.len() + 1;
        self.images.push(json!({
            "id": id,
            "file_name": file,
            "width": label.width,
            "height": label.height,
        }));
        let b = label.bbox;
        self.annotations.push(json!({
            "id": id,
            "image_id": id,
            "category_id": 1,
            "bbox": [b.x, b.y, b.w, b.h],
            "area": b.w * b.h,
            // The box as a polygon, so tools that want a segmentation have one.
            "segmentation": [[b.x, b.y, b.x + b.w, b.y, b.x + b.w, b.y + b.h, b.x, b.y + b.h]],
            "iscrowd": 0,
        }));
        Ok(())
    }

    fn finish(&mut self, sink: &mut dyn Sink) -> Result<(), ExportError> {
        let document = json!({
            "info": {"description": format!("ClickBAIT flight {}", self.flight)},
            "licenses": [],
            "images": std::mem::take(&mut self.images),
            "annotations": std::mem::take(&mut self.annotations),
            "categories": [{"id": 1, "name": CLASS, "supercategory": "object"}],
        });
        let text = serde_json::to_vec_pretty(&document).expect("JSON values always serialise");
        sink.put("annotations.json", &text)
    }
}
