//! The click segmenter (paper Section III-B): one click becomes the tight
//! box that trains the detector.
//!
//! A square window around the click ([`click_map`]) goes through an
//! FCN-8s-like network ([`net`]) that sees RGB and the click-distance
//! channel of Xu et al. 2016 (positive clicks only) and outputs the object's
//! mask; while the clicked region reaches an inner edge of the window, the
//! window doubles, so small objects are seen at native resolution and large
//! ones whole. The paper's rules turn the mask into the box
//! ([`postprocess`]); [`overlay`] draws what a click gave. [`pretrain`] trains
//! the network on the renderer's object scenes and, through [`boxed`], on
//! real sequence folders; [`weights`] reads and writes its file.

pub mod boxed;
pub mod click_map;
pub mod net;
pub mod overlay;
pub mod postprocess;
pub mod pretrain;
pub mod weights;

pub use net::SegNet;
pub use postprocess::WindowMask;
pub use weights::{WeightsError, WeightsInfo};

use crate::geometry::BBox;
use crate::resize;
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use click_map::Window;
use image::{GrayImage, RgbImage};
use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

/// The shipped weights, `models/segmenter.safetensors` in the source tree
/// (next to the detector's; the path is fixed at build time, so binaries
/// built from a checkout find them wherever they are run from).
pub const DEFAULT_WEIGHTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/segmenter.safetensors");

/// Why a click could not be segmented.
#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    /// The click is not on the frame.
    #[error("click ({x}, {y}) is outside the {width}x{height} frame")]
    OutsideFrame {
        /// Click column.
        x: f64,
        /// Click row.
        y: f64,
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
    },
    /// The network failed.
    #[error("segmentation network: {0}")]
    Tensor(#[from] candle_core::Error),
}

/// What one click produced.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentResult {
    /// The box after the paper's post-processing, in frame coordinates.
    pub bbox: BBox,
    /// The tight box: the same before the +20 % rule for small boxes
    /// ([`postprocess::tight_box`]).
    pub tight: BBox,
    /// The selected region's box before the fallback and enlargement rules
    /// (`None` when the mask was empty).
    pub region: Option<BBox>,
    /// The mask of the last window the network saw.
    pub mask: WindowMask,
    /// Windows tried (1 unless the object reached the window's edge).
    pub windows: usize,
    /// Wall time of the whole click, in milliseconds.
    pub ms: f64,
}

impl SegmentResult {
    /// The box a tracker starts from on a frame of size `frame` (width,
    /// height; [`postprocess::track_box`]).
    pub fn track_box(&self, frame: (u32, u32)) -> BBox {
        postprocess::track_box(self.region, self.bbox, frame)
    }
}

/// Copies `tensors` into `varmap`'s variables after checking that the names
/// and shapes are exactly the variables'; on a mismatch nothing is changed.
pub fn set_weights(varmap: &VarMap, tensors: &HashMap<String, Tensor>) -> Result<(), String> {
    let data = varmap.data().lock().expect("VarMap lock poisoned");
    if let Some(extra) = tensors.keys().find(|k| !data.contains_key(*k)) {
        return Err(format!("unexpected tensor {extra:?}"));
    }
    for (name, var) in data.iter() {
        match tensors.get(name) {
            None => return Err(format!("missing tensor {name:?}")),
            Some(t) if t.shape() != var.shape() => {
                return Err(format!(
                    "{name}: shape {:?}, expected {:?}",
                    t.shape(),
                    var.shape()
                ))
            }
            Some(_) => {}
        }
    }
    for (name, var) in data.iter() {
        let t = tensors[name]
            .to_device(var.device())
            .and_then(|t| t.to_dtype(var.dtype()));
        t.and_then(|t| var.set(&t)).map_err(|e| format!("{name}: {e}"))?;
    }
    Ok(())
}

/// The logit above which a pixel is in the mask: probability 0.88 rather
/// than 0.5. The paper's rule enlarges a box whose smaller side is under a
/// tenth of the frame by 20 % on both sides, most targets here are that
/// small, and a tight mask then gives the closer box: `segment --seq` mean
/// box IoU on the seed-1 train phases rose from 0.670 / 0.678 (car-chaser /
/// person-finder, logit 0) to 0.704 / 0.694 (logit 2, the best of -1 to 3),
/// and on the ten test phases of seeds 1-5, not used to choose it, by 0.009
/// to 0.064 on every one (measured 2026-12-14, docs/decisions/segmenter-mask.md).
pub const MASK_LOGIT: f32 = 2.0;

/// Windows a click looks at by default ([`Segmenter::with_scales`]).
pub const SCALES: usize = 1;

/// The network with its weights, ready for clicks.
pub struct Segmenter {
    net: SegNet,
    device: Device,
    info: WeightsInfo,
    scales: usize,
}

impl Segmenter {
    /// Loads the weights file at `path` for inference on `device`, refusing a
    /// corrupt file or one that does not fit this build's network.
    pub fn load(path: &Path, device: &Device) -> Result<Self, WeightsError> {
        Self::with_weights(weights::load(path, device)?, path, device)
    }

    /// [`Segmenter::load`] on the bytes of a weights file held in memory
    /// (the shipped weights built into the binary); `path` names it in errors.
    pub fn load_from_memory(bytes: &[u8], path: &Path, device: &Device) -> Result<Self, WeightsError> {
        Self::with_weights(weights::load_from_memory(bytes, path, device)?, path, device)
    }

    fn with_weights(
        (tensors, info): (HashMap<String, Tensor>, WeightsInfo),
        path: &Path,
        device: &Device,
    ) -> Result<Self, WeightsError> {
        let varmap = VarMap::new();
        let net = SegNet::new(VarBuilder::from_varmap(&varmap, DType::F32, device))
            .map_err(WeightsError::tensor(path))?;
        set_weights(&varmap, &tensors).map_err(|message| {
            WeightsError::invalid(path, format!("does not fit the segmentation network: {message}"))
        })?;
        Ok(Self::new(net, device.clone(), info))
    }

    /// A segmenter around an already built network (as training evaluates it).
    pub fn new(net: SegNet, device: Device, info: WeightsInfo) -> Self {
        Self {
            net,
            device,
            info,
            scales: SCALES,
        }
    }

    /// Looks at `scales` windows per click at least (each twice the last's
    /// side, while the frame allows) and keeps the region the network is
    /// surest of among those the window does not cut; 1 keeps the first
    /// uncut one. A window that cuts its region always grows.
    pub fn with_scales(mut self, scales: usize) -> Self {
        self.scales = scales.max(1);
        self
    }

    /// What the weights file said about itself.
    pub fn info(&self) -> &WeightsInfo {
        &self.info
    }

    /// The box for a click at `click` (frame coordinates) on `image`.
    pub fn box_for_click(&self, image: &RgbImage, click: (f64, f64)) -> Result<SegmentResult, SegmentError> {
        let start = Instant::now();
        let frame = image.dimensions();
        if !(0.0..frame.0 as f64).contains(&click.0) || !(0.0..frame.1 as f64).contains(&click.1) {
            return Err(SegmentError::OutsideFrame {
                x: click.0,
                y: click.1,
                width: frame.0,
                height: frame.1,
            });
        }
        let mut window = Window::around(click, click_map::initial_side(frame, net::INPUT), frame);
        let mut windows = 0;
        // The most confident look whose region the window does not cut, or
        // the last one when every region was cut.
        let mut best: Option<Look> = None;
        loop {
            let look = self.look(image, &window, click)?;
            windows += 1;
            let cut = look.region.is_some_and(|r| window.cuts(&r, frame));
            let bigger = window
                .grown(click, frame)
                .filter(|_| cut || windows < self.scales);
            let surer = !cut && best.as_ref().is_none_or(|b| look.confidence > b.confidence);
            if surer || (bigger.is_none() && best.is_none()) {
                best = Some(look);
            }
            match bigger {
                Some(b) => window = b,
                None => break,
            }
        }
        let Look { mask, region, .. } = best.expect("the loop keeps a look before it ends");
        Ok(SegmentResult {
            bbox: postprocess::finish_box(region, click, frame),
            tight: postprocess::tight_box(region, click, frame),
            region,
            mask,
            windows,
            ms: start.elapsed().as_secs_f64() * 1e3,
        })
    }

    /// The mask over `window`, the region it gives for the click and how
    /// sure the network is of that region.
    fn look(&self, image: &RgbImage, window: &Window, click: (f64, f64)) -> Result<Look, SegmentError> {
        let (mask, probability) = self.mask(image, window, click)?;
        let region = postprocess::region_box(&mask, click);
        let confidence = region.map_or(0.0, |r| mean_inside(&mask, &probability, &r));
        Ok(Look {
            mask,
            region,
            confidence,
        })
    }

    /// The network's mask over `window`, at the window's native resolution:
    /// the logits bilinearly upsampled, then thresholded at [`MASK_LOGIT`];
    /// with the logits as probabilities, pixel by pixel.
    fn mask(
        &self,
        image: &RgbImage,
        window: &Window,
        click: (f64, f64),
    ) -> Result<(WindowMask, Vec<f32>), SegmentError> {
        let patch = click_map::crop_resized(image, window, net::INPUT);
        let planes = click_map::encode(&patch, window.to_input(click, net::INPUT));
        let x = Tensor::from_vec(
            planes,
            (1, net::IN_CHANNELS, net::INPUT, net::INPUT),
            &self.device,
        )?;
        let logits =
            crate::kernels::on_pool(|| self.net.forward_t(&x, false)?.flatten_all()?.to_vec1::<f32>())?;
        let side = net::OUTPUT as u32;
        let up = resize::plane(&logits, side, side, window.w, window.h);
        let mask = GrayImage::from_vec(
            window.w,
            window.h,
            up.iter().map(|&l| if l > MASK_LOGIT { 255 } else { 0 }).collect(),
        )
        .expect("the plane is window-sized");
        let probability = up.iter().map(|&l| 1.0 / (1.0 + (-l).exp())).collect();
        let mask = WindowMask {
            origin: (window.x, window.y),
            mask,
        };
        Ok((mask, probability))
    }
}

/// One window's outcome.
struct Look {
    mask: WindowMask,
    region: Option<BBox>,
    /// Mean probability over the mask's pixels in the region's box.
    confidence: f32,
}

/// Mean of `probability` (one value per pixel of `window`'s mask) over the
/// mask's pixels inside `region` (frame coordinates).
fn mean_inside(window: &WindowMask, probability: &[f32], region: &BBox) -> f32 {
    let (ox, oy) = window.origin;
    let w = window.mask.width();
    let (x0, y0) = (region.x as u32 - ox, region.y as u32 - oy);
    let (x1, y1) = (region.right() as u32 - ox, region.bottom() as u32 - oy);
    let (mut sum, mut count) = (0.0, 0u32);
    for y in y0..y1 {
        for x in x0..x1 {
            if window.mask.get_pixel(x, y).0[0] != 0 {
                sum += probability[(y * w + x) as usize];
                count += 1;
            }
        }
    }
    if count == 0 {
        0.0
    } else {
        sum / count as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    fn random_weights(dir: &Path) -> (std::path::PathBuf, HashMap<String, Tensor>) {
        let varmap = VarMap::new();
        SegNet::new(VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu)).unwrap();
        let tensors: HashMap<String, Tensor> = varmap
            .data()
            .lock()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect();
        let path = dir.join("seg.safetensors");
        let info = WeightsInfo {
            steps: 3,
            source: "test".into(),
        };
        weights::save(&tensors, &info, &path).unwrap();
        (path, tensors)
    }

    #[test]
    fn weights_round_trip_and_a_click_gives_a_box_in_the_frame() {
        let dir = tempfile::tempdir().unwrap();
        let (path, _) = random_weights(dir.path());
        let seg = Segmenter::load(&path, &Device::Cpu).unwrap();
        assert_eq!(seg.info().steps, 3);
        let image = RgbImage::from_fn(300, 200, |x, y| Rgb([(x % 256) as u8, (y % 256) as u8, 90]));
        let r = seg.box_for_click(&image, (290.0, 100.0)).unwrap();
        assert!(
            r.bbox.is_valid() && r.bbox.right() <= 300.0 && r.bbox.bottom() <= 200.0,
            "{:?}",
            r.bbox
        );
        assert!(r.windows >= 1 && r.ms > 0.0);
        // Three scales on a 300 x 200 frame: 96, 192, then the whole frame.
        let three = Segmenter::load(&path, &Device::Cpu).unwrap().with_scales(3);
        assert_eq!(three.box_for_click(&image, (150.0, 100.0)).unwrap().windows, 3);
        assert!(matches!(
            seg.box_for_click(&image, (300.0, 10.0)),
            Err(SegmentError::OutsideFrame { .. })
        ));
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "no temporary file left: {names:?}");
    }

    #[test]
    fn confidence_is_the_mean_over_the_regions_mask_pixels() {
        let mut mask = GrayImage::new(4, 3);
        for (x, y) in [(1, 1), (2, 1), (3, 2)] {
            mask.put_pixel(x, y, image::Luma([255]));
        }
        let window = WindowMask {
            origin: (10, 20),
            mask,
        };
        let probability: Vec<f32> = (0..12).map(|i| i as f32 / 10.0).collect();
        // Pixels (1, 1) and (2, 1): 0.5 and 0.6; (3, 2) is outside the box.
        let m = mean_inside(&window, &probability, &BBox::new(11.0, 21.0, 2.0, 1.0));
        assert!((m - 0.55).abs() < 1e-6, "{m}");
        assert_eq!(
            mean_inside(&window, &probability, &BBox::new(10.0, 20.0, 1.0, 1.0)),
            0.0
        );
    }

    #[test]
    fn corrupt_or_mismatched_weights_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (path, tensors) = random_weights(dir.path());
        let good = std::fs::read(&path).unwrap();
        let err = |bytes: &[u8]| {
            std::fs::write(&path, bytes).unwrap();
            Segmenter::load(&path, &Device::Cpu)
                .err()
                .expect("refused")
                .to_string()
        };
        let mut flipped = good.clone();
        let last = flipped.len() - 3;
        flipped[last] ^= 0x40;
        assert!(err(&flipped).contains("CRC-32"), "{}", err(&flipped));
        assert!(err(&good[..good.len() / 2]).contains("not a safetensors file"));

        // A consistent file with a tensor missing.
        let mut fewer = tensors.clone();
        fewer.remove("head.bias");
        let info = WeightsInfo {
            steps: 0,
            source: "test".into(),
        };
        weights::save(&fewer, &info, &path).unwrap();
        let e = Segmenter::load(&path, &Device::Cpu).err().unwrap().to_string();
        assert!(e.contains("missing tensor \"head.bias\""), "{e}");

        // Plain safetensors without the segmenter's metadata.
        candle_core::safetensors::save(&tensors, &path).unwrap();
        let e = Segmenter::load(&path, &Device::Cpu).err().unwrap().to_string();
        assert!(e.contains("not segmenter weights"), "{e}");
        let missing = dir.path().join("absent.safetensors");
        assert!(matches!(
            Segmenter::load(&missing, &Device::Cpu),
            Err(WeightsError::Io { .. })
        ));
    }
}
