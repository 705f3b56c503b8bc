//! Pascal VOC: `JPEGImages/`, `Annotations/` (one XML per image) and
//! `ImageSets/Main/train.txt`.

use super::{ExportError, Label, Layout, Sink, CLASS};
use std::fmt::Write;

/// The image names seen so far, for the image set.
#[derive(Default)]
pub(super) struct Voc {
    names: String,
}

impl Layout for Voc {
    fn add(&mut self, sink: &mut dyn Sink, label: &Label<'_>) -> Result<(), ExportError> {
        let file = format!("{}.jpg", label.name);
        sink.put(&format!("JPEGImages/{file}"), label.jpeg)?;
        sink.put(
            &format!("Annotations/{}.xml", label.name),
            annotation(&file, label).as_bytes(),
        )?;
        self.names.push_str(&label.name);
        self.names.push('\n');
        Ok(())
    }

    fn finish(&mut self, sink: &mut dyn Sink) -> Result<(), ExportError> {
        sink.put("ImageSets/Main/train.txt", self.names.as_bytes())
    }
}

/// The image's XML. VOC's corners are 1-based inclusive pixels: the box
/// x, y, w, h covers columns x+1 ..= x+w.
fn annotation(file: &str, label: &Label<'_>) -> String {
    let b = label.bbox;
    let corner = |v: f64, size: u32| (v.round() as i64).clamp(1, size as i64);
    let (xmin, ymin) = (corner(b.x + 1.0, label.width), corner(b.y + 1.0, label.height));
    let (xmax, ymax) = (corner(b.x + b.w, label.width), corner(b.y + b.h, label.height));
    let mut xml = String::new();
    // Writing into a String cannot fail.
    let _ = write!(
        xml,
        "<annotation>\n\
         \t<folder>JPEGImages</folder>\n\
         \t<filename>{file}</filename>\n\
         \t<size><width>{w}</width><height>{h}</height><depth>3</depth></size>\n\
         \t<segmented>0</segmented>\n\
         \t<object>\n\
         \t\t<name>{class}</name>\n\
         \t\t<pose>Unspecified</pose>\n\
         \t\t<truncated>0</truncated>\n\
         \t\t<difficult>0</difficult>\n\
         \t\t<bndbox><xmin>{xmin}</xmin><ymin>{ymin}</ymin><xmax>{xmax}</xmax><ymax>{ymax}</ymax></bndbox>\n\
         \t</object>\n\
         </annotation>\n",
        file = escape(file),
        w = label.width,
        h = label.height,
        class = escape(CLASS),
    );
    xml
}

/// `text` with XML's five special characters escaped.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn xml_special_characters_are_escaped() {
        assert_eq!(super::escape(r#"a<b>&"c'"#), "a&lt;b&gt;&amp;&quot;c&apos;");
    }
}
