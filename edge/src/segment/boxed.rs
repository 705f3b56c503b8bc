//! Training examples from real sequence folders (the contract's layout),
//! whose ground truth is one box per frame rather than a mask: the target is
//! the filled box, so the network learns the object's extent, which is what
//! the tight box is scored on.
//!
//! Decoding a frame costs more than a training step's share of it, so a
//! pool of decoded frames is kept and one is replaced per step.

use super::click_map;
use super::net::{INPUT, OUTPUT};
use super::pretrain::{finish, training_window, Example};
use crate::geometry::BBox;
use crate::sequence::{Sequence, SequenceError};
use image::{GrayImage, Luma, RgbImage};
use rand::Rng;
use std::path::PathBuf;
use std::sync::Arc;

/// Decoded frames kept to draw examples from.
pub const POOL: usize = 48;

/// Why the folders cannot give examples.
#[derive(Debug, thiserror::Error)]
pub enum BoxedError {
    /// A folder or frame could not be read.
    #[error(transparent)]
    Sequence(#[from] SequenceError),
    /// A folder never shows its target.
    #[error("{0}: no frame shows the target")]
    NoTarget(PathBuf),
}

/// Real frames with their target boxes.
pub struct BoxedFrames {
    /// Per sequence, the folder and its frames that show the target.
    sequences: Vec<(Sequence, Vec<(usize, BBox)>)>,
    pool: Vec<(Arc<RgbImage>, BBox)>,
}

impl BoxedFrames {
    /// Opens the folders `dirs`, refusing one that cannot be read or that
    /// never shows its target.
    pub fn open(dirs: &[PathBuf]) -> Result<Self, BoxedError> {
        let mut sequences = Vec::with_capacity(dirs.len());
        for dir in dirs {
            let seq = Sequence::open(dir)?.with_cache(0);
            let targets: Vec<(usize, BBox)> = (seq.groundtruth().iter().enumerate())
                .filter_map(|(i, b)| Some((i, (*b)?)))
                .collect();
            if targets.is_empty() {
                return Err(BoxedError::NoTarget(dir.clone()));
            }
            sequences.push((seq, targets));
        }
        Ok(Self {
            sequences,
            pool: Vec::new(),
        })
    }

    /// Number of folders.
    pub fn sequences(&self) -> usize {
        self.sequences.len()
    }

    /// Decodes a random target frame (a sequence drawn uniformly, so long
    /// ones do not crowd out short ones) into the pool, replacing a random
    /// one once the pool is full.
    pub fn refresh(&mut self, rng: &mut impl Rng) -> Result<(), SequenceError> {
        let (seq, targets) = &self.sequences[rng.random_range(0..self.sequences.len())];
        let (i, bbox) = targets[rng.random_range(0..targets.len())];
        let entry = (seq.frame(i)?, bbox);
        if self.pool.len() < POOL {
            self.pool.push(entry);
        } else {
            let k = rng.random_range(0..POOL);
            self.pool[k] = entry;
        }
        Ok(())
    }

    /// Fills the pool.
    pub fn fill(&mut self, rng: &mut impl Rng) -> Result<(), SequenceError> {
        while self.pool.len() < POOL.min(self.sequences.iter().map(|s| s.1.len()).sum()) {
            self.refresh(rng)?;
        }
        Ok(())
    }

    /// An example from a pooled frame: a click at the box centre half the
    /// time, else anywhere in the box's central half (a box's corners are
    /// often background); `None` while the pool is empty.
    pub fn example(&self, rng: &mut impl Rng) -> Option<Example> {
        if self.pool.is_empty() {
            return None;
        }
        let (image, bbox) = &self.pool[rng.random_range(0..self.pool.len())];
        let (cx, cy) = bbox.center();
        let click = if rng.random_bool(0.5) {
            (cx, cy)
        } else {
            (
                cx + bbox.w * rng.random_range(-0.25..0.25),
                cy + bbox.h * rng.random_range(-0.25..0.25),
            )
        };
        let window = training_window(bbox, click, image.dimensions(), rng);
        let patch = click_map::crop_resized(image, &window, INPUT);
        let mask = box_mask(bbox, &window);
        Some(finish(patch, mask, window.to_input(click, INPUT), rng))
    }
}

/// The target for `bbox` over `window`: each of the [`OUTPUT`] x [`OUTPUT`]
/// cells holds the share of its area inside the box (255 = all).
pub fn box_mask(bbox: &BBox, window: &click_map::Window) -> GrayImage {
    let (sx, sy) = (window.w as f64 / OUTPUT as f64, window.h as f64 / OUTPUT as f64);
    let cover = |lo: f64, len: f64, b0: f64, b1: f64| ((lo + len).min(b1) - lo.max(b0)).max(0.0) / len;
    GrayImage::from_fn(OUTPUT as u32, OUTPUT as u32, |i, j| {
        let x0 = window.x as f64 + i as f64 * sx;
        let y0 = window.y as f64 + j as f64 * sy;
        let share = cover(x0, sx, bbox.x, bbox.right()) * cover(y0, sy, bbox.y, bbox.bottom());
        Luma([(share * 255.0).round() as u8])
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::click_map::Window;
    use crate::sequence::SequenceWriter;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_box_mask_covers_the_box_with_soft_edges() {
        // A 96-pixel window: each of the 48 cells is 2 x 2 frame pixels.
        let window = Window {
            x: 100,
            y: 100,
            w: 96,
            h: 96,
        };
        let m = box_mask(&BBox::new(110.0, 120.0, 21.0, 10.0), &window);
        assert_eq!(m.get_pixel(5, 10).0[0], 255);
        assert_eq!(m.get_pixel(15, 14).0[0], 128, "half a cell inside");
        assert_eq!(m.get_pixel(4, 10).0[0], 0);
        assert_eq!(m.get_pixel(5, 15).0[0], 0);
        let covered: f64 = m.pixels().map(|p| p.0[0] as f64 / 255.0 * 4.0).sum();
        assert!((covered - 210.0).abs() < 2.0, "{covered}");
    }

    #[test]
    fn examples_come_from_the_folders_target_frames() {
        let dir = tempfile::tempdir().unwrap();
        let seq_dir = dir.path().join("s");
        let writer = SequenceWriter::create(&seq_dir, 3).unwrap();
        let bright = BBox::new(40.0, 30.0, 30.0, 20.0);
        for i in 0..3 {
            let frame = RgbImage::from_fn(160, 120, |x, y| {
                let inside = i != 1 && (40..70).contains(&x) && (30..50).contains(&y);
                image::Rgb(if inside { [250, 250, 250] } else { [20, 20, 20] })
            });
            writer.write_frame(i, &frame).unwrap();
        }
        writer.finish(&[Some(bright), None, Some(bright)], None).unwrap();
        let mut frames = BoxedFrames::open(&[seq_dir]).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        assert!(frames.example(&mut rng).is_none());
        frames.fill(&mut rng).unwrap();
        assert_eq!(frames.pool.len(), 2, "only the two target frames");
        for _ in 0..8 {
            let e = frames.example(&mut rng).unwrap();
            let covered: f32 = e.target.iter().sum();
            assert!(covered > 1.0 && covered < (OUTPUT * OUTPUT) as f32, "{covered}");
            assert_eq!(e.planes.len(), 4 * INPUT * INPUT);
        }
        let empty = dir.path().join("empty");
        let writer = SequenceWriter::create(&empty, 1).unwrap();
        writer.write_frame(0, &RgbImage::new(160, 120)).unwrap();
        writer.finish(&[None], None).unwrap();
        assert!(matches!(
            BoxedFrames::open(&[empty]),
            Err(BoxedError::NoTarget(_))
        ));
    }
}
