//! PASCAL VOC as pretraining data, every class as the one object class (as
//! the paper fine-tunes SSD): `DIR/ImageSets/Main/trainval.txt` lists the
//! images, `DIR/Annotations/ID.xml` holds their boxes and
//! `DIR/JPEGImages/ID.jpg` the pixels. Objects marked difficult are left
//! out, as SSD's training does.

use super::augment::Sample;
use crate::file_error::FileError;
use crate::geometry::BBox;
use std::fs;
use std::path::{Path, PathBuf};

/// Why a VOC folder or one of its files could not be read.
pub type VocError = FileError;

/// A VOC folder's training images.
#[derive(Clone, Debug)]
pub struct VocSet {
    dir: PathBuf,
    ids: Vec<String>,
}

impl VocSet {
    /// Opens `dir` (e.g. `VOC2007/`) with the images of its `trainval` list.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, VocError> {
        let dir = dir.as_ref().to_path_buf();
        let list = dir.join("ImageSets/Main/trainval.txt");
        let text = fs::read_to_string(&list).map_err(FileError::io(&list))?;
        let ids: Vec<String> = text.split_whitespace().map(str::to_string).collect();
        if ids.is_empty() {
            return Err(FileError::invalid(&list, "lists no images"));
        }
        Ok(Self { dir, ids })
    }

    /// Number of images.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// True when the list is empty (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Image `index` (modulo the length) with its non-difficult boxes.
    pub fn sample(&self, index: usize) -> Result<Sample, VocError> {
        let id = &self.ids[index % self.ids.len()];
        let xml = self.dir.join("Annotations").join(format!("{id}.xml"));
        let text = fs::read_to_string(&xml).map_err(FileError::io(&xml))?;
        let boxes = parse_annotation(&text).map_err(|message| FileError::invalid(&xml, message))?;
        let jpg = self.dir.join("JPEGImages").join(format!("{id}.jpg"));
        let image = image::open(&jpg)
            .map_err(|e| FileError::invalid(&jpg, e.to_string()))?
            .to_rgb8();
        Ok(Sample { image, boxes })
    }
}

/// The text of the first `<tag>...</tag>` in `text`.
fn element<'a>(text: &'a str, tag: &str) -> Option<&'a str> {
    let start = text.find(&format!("<{tag}>"))? + tag.len() + 2;
    let end = start + text[start..].find(&format!("</{tag}>"))?;
    Some(text[start..end].trim())
}

/// The non-difficult object boxes of a VOC annotation. VOC corners are
/// 1-based inclusive pixels: `xmin..=xmax` covers `x = xmin - 1, w = xmax -
/// xmin + 1` in this crate's continuous coordinates.
pub fn parse_annotation(text: &str) -> Result<Vec<BBox>, String> {
    let mut boxes = Vec::new();
    for object in text.split("<object>").skip(1) {
        let object = &object[..object.find("</object>").ok_or("unclosed <object>")?];
        if element(object, "difficult") == Some("1") {
            continue;
        }
        let bndbox = element(object, "bndbox").ok_or("an object without <bndbox>")?;
        let coord = |tag: &str| -> Result<f64, String> {
            let v = element(bndbox, tag).ok_or(format!("a <bndbox> without <{tag}>"))?;
            v.parse::<f64>()
                .map_err(|_| format!("<{tag}> is not a number: {v:?}"))
        };
        let (x0, y0, x1, y1) = (coord("xmin")?, coord("ymin")?, coord("xmax")?, coord("ymax")?);
        if x1 < x0 || y1 < y0 {
            return Err(format!("empty box {x0},{y0},{x1},{y1}"));
        }
        boxes.push(BBox::new(x0 - 1.0, y0 - 1.0, x1 - x0 + 1.0, y1 - y0 + 1.0));
    }
    Ok(boxes)
}

#[cfg(test)]
mod tests {
    use super::*;

    const XML: &str = "<annotation><size><width>50</width></size>
        <object><name>dog</name><difficult>0</difficult>
          <bndbox><xmin>11</xmin><ymin>21</ymin><xmax>30</xmax><ymax>25</ymax></bndbox></object>
        <object><name>cat</name><difficult>1</difficult>
          <bndbox><xmin>1</xmin><ymin>1</ymin><xmax>5</xmax><ymax>5</ymax></bndbox></object>
        <object><name>car</name>
          <bndbox><xmin>1</xmin><ymin>2</ymin><xmax>1</xmax><ymax>2</ymax></bndbox></object>
        </annotation>";

    #[test]
    fn annotations_become_continuous_boxes_without_difficult_ones() {
        let boxes = parse_annotation(XML).unwrap();
        assert_eq!(
            boxes,
            [BBox::new(10.0, 20.0, 20.0, 5.0), BBox::new(0.0, 1.0, 1.0, 1.0)]
        );
        assert!(parse_annotation("<object><bndbox><xmin>a</xmin></bndbox></object>").is_err());
        assert!(parse_annotation("<object><name>x</name></object>")
            .unwrap_err()
            .contains("bndbox"));
    }

    #[test]
    fn a_folder_is_read_through_its_trainval_list() {
        let dir = tempfile::tempdir().unwrap();
        for sub in ["ImageSets/Main", "Annotations", "JPEGImages"] {
            fs::create_dir_all(dir.path().join(sub)).unwrap();
        }
        fs::write(dir.path().join("ImageSets/Main/trainval.txt"), "000001\n").unwrap();
        fs::write(dir.path().join("Annotations/000001.xml"), XML).unwrap();
        image::RgbImage::new(50, 40)
            .save(dir.path().join("JPEGImages/000001.jpg"))
            .unwrap();
        let voc = VocSet::open(dir.path()).unwrap();
        assert_eq!(voc.len(), 1);
        let s = voc.sample(3).unwrap();
        assert_eq!((s.image.dimensions(), s.boxes.len()), ((50, 40), 2));
        fs::remove_file(dir.path().join("JPEGImages/000001.jpg")).unwrap();
        assert!(voc.sample(0).unwrap_err().to_string().contains("000001.jpg"));
        assert!(VocSet::open(dir.path().join("none")).is_err());
    }
}
