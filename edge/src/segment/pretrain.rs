//! Pretraining the segmenter on the renderer's object scenes
//! ([`crate::scenario::objects`]): many object kinds on varied towns, each
//! with its exact instance mask.
//!
//! An example is one object of a scene: a click on it (half the time the
//! box centre, as the scripted user clicks, else a random pixel of the
//! object), a window around the click from a little smaller than the object
//! (so the network learns to run masks out to the window's edge, which is
//! what makes [`super::Segmenter`] grow the window) to sixteen times its
//! size, and that object's mask as the target; every other object is
//! background. Strong appearance augmentation (colour, lighting, blur,
//! noise, JPEG) and flips keep the network from learning the renderer's
//! look. Real sequence folders can supply a share of the examples
//! ([`super::boxed`]), with their boxes as targets.

use super::boxed::BoxedFrames;
use super::click_map::{self, Window};
use super::net::{self, SegNet, INPUT, OUTPUT};
use super::weights::{self, WeightsError, WeightsInfo};
use crate::geometry::BBox;
use crate::resize;
use crate::scenario::objects::{render_object_scene, ObjectScene};
use crate::train::augment::{photometric, Sample};
use crate::train::{Adam, AdamParams};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use image::{imageops, GrayImage, Luma, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Side of the rendered pretraining scenes.
pub const SCENE_SIDE: u32 = 512;

/// Scenes kept in memory to draw examples from.
pub const POOL: usize = 24;

/// A new scene replaces the oldest every this many steps (rendering is the
/// slow part; each scene holds tens of objects).
pub const REFRESH: u64 = 8;

/// The smallest training window: half the input, since the segmenter's
/// windows are never smaller than the input.
pub const MIN_WINDOW: f64 = (INPUT / 2) as f64;

/// Adam's learning rate for pretraining.
pub const LEARNING_RATE: f64 = 1e-3;

/// One training example: the network's input planes and the target mask.
#[derive(Clone, Debug)]
pub struct Example {
    /// 4 x [`INPUT`] x [`INPUT`] planes ([`click_map::encode`]).
    pub planes: Vec<f32>,
    /// [`OUTPUT`] x [`OUTPUT`] target, the share of each cell on the object.
    pub target: Vec<f32>,
}

/// An example from object `k` of `scene`, or `None` when the scene has no
/// objects.
pub fn example(scene: &ObjectScene, rng: &mut impl Rng) -> Option<Example> {
    if scene.objects.is_empty() {
        return None;
    }
    let k = rng.random_range(0..scene.objects.len());
    let label = k as u16 + 1;
    let bbox = scene.objects[k].bbox;
    let frame = scene.image.dimensions();
    let click = if rng.random_bool(0.5) {
        bbox.center()
    } else {
        let pixels: Vec<(u32, u32)> = scene
            .instances
            .enumerate_pixels()
            .filter(|p| p.2 .0[0] == label)
            .map(|p| (p.0, p.1))
            .collect();
        let (x, y) = pixels[rng.random_range(0..pixels.len())];
        (
            x as f64 + rng.random_range(0.0..1.0),
            y as f64 + rng.random_range(0.0..1.0),
        )
    };
    let window = training_window(&bbox, click, frame, rng);
    let patch = click_map::crop_resized(&scene.image, &window, INPUT);
    let object = GrayImage::from_fn(window.w, window.h, |x, y| {
        Luma([
            if scene.instances.get_pixel(window.x + x, window.y + y).0[0] == label {
                255
            } else {
                0
            },
        ])
    });
    let mask = resize::gray(&object, OUTPUT as u32, OUTPUT as u32);
    Some(finish(patch, mask, window.to_input(click, INPUT), rng))
}

/// The window of an example for an object with box `bbox` clicked at
/// `click` on a `frame` (width, height): from a little smaller than the
/// object (so the network learns to run masks out to the window's edge,
/// which is what makes [`super::Segmenter`] grow the window) to sixteen
/// times its size.
pub(super) fn training_window(
    bbox: &BBox,
    click: (f64, f64),
    frame: (u32, u32),
    rng: &mut impl Rng,
) -> Window {
    let side = bbox.w.max(bbox.h) * rng.random_range(0.8f64.ln()..16f64.ln()).exp();
    Window::around(click, side.max(MIN_WINDOW) as u32, frame)
}

/// An example from a window's `patch` (network input size), its target
/// `mask` ([`OUTPUT`] side) and the click `at` (input coordinates): random
/// flips, appearance augmentation, the network's planes.
pub(super) fn finish(
    mut patch: RgbImage,
    mut mask: GrayImage,
    mut at: (f64, f64),
    rng: &mut impl Rng,
) -> Example {
    if rng.random_bool(0.5) {
        patch = imageops::flip_horizontal(&patch);
        mask = imageops::flip_horizontal(&mask);
        at.0 = INPUT as f64 - at.0;
    }
    if rng.random_bool(0.5) {
        patch = imageops::flip_vertical(&patch);
        mask = imageops::flip_vertical(&mask);
        at.1 = INPUT as f64 - at.1;
    }
    Example {
        planes: click_map::encode(&appearance(patch, rng), at),
        target: mask.pixels().map(|p| p.0[0] as f32 / 255.0).collect(),
    }
}

/// Appearance augmentation: SSD's colour jitter, then with some probability
/// each of a lighting gradient with gamma, blur, sensor noise and JPEG.
pub fn appearance(patch: RgbImage, rng: &mut impl Rng) -> RgbImage {
    let mut p = photometric(
        Sample {
            image: patch,
            boxes: Vec::new(),
        },
        0.0,
        rng,
    )
    .image;
    let (w, h) = p.dimensions();
    if rng.random_bool(0.5) {
        let (gx, gy, gamma) = (
            rng.random_range(-0.6..0.6),
            rng.random_range(-0.6..0.6),
            rng.random_range(0.6f32..1.6),
        );
        for (x, y, px) in p.enumerate_pixels_mut() {
            let light = 1.0 + gx * (x as f32 / w as f32 - 0.5) + gy * (y as f32 / h as f32 - 0.5);
            px.0 =
                px.0.map(|c| (255.0 * (c as f32 / 255.0).powf(gamma) * light).clamp(0.0, 255.0) as u8);
        }
    }
    if rng.random_bool(0.3) {
        p = imageops::blur(&p, rng.random_range(0.4..2.0));
    }
    if rng.random_bool(0.5) {
        let s: f32 = rng.random_range(2.0..14.0);
        for px in p.pixels_mut() {
            px.0 =
                px.0.map(|c| (c as f32 + rng.random_range(-s..s)).clamp(0.0, 255.0) as u8);
        }
    }
    if rng.random_bool(0.4) {
        let mut bytes = Vec::new();
        let quality = rng.random_range(15..90);
        let encoded =
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality).encode_image(&p);
        if let Ok(img) =
            encoded.and_then(|_| image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg))
        {
            p = img.to_rgb8();
        }
    }
    p
}

/// The optimizer file kept next to a checkpoint: `NAME.adam.safetensors`.
pub fn optimizer_path(weights: &Path) -> PathBuf {
    weights.with_extension("adam.safetensors")
}

/// Why pretraining failed.
#[derive(Debug, thiserror::Error)]
pub enum PretrainError {
    /// A checkpoint could not be written or read.
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// A tensor operation failed.
    #[error("pretraining: {0}")]
    Tensor(#[from] candle_core::Error),
    /// A real frame could not be read.
    #[error("real frames: {0}")]
    Sequence(#[from] crate::sequence::SequenceError),
}

/// The network, its optimizer and the example sources.
pub struct Pretrainer {
    varmap: VarMap,
    net: SegNet,
    adam: Adam,
    device: Device,
    seed: u64,
    pool: Vec<ObjectScene>,
    next_scene: u64,
    /// Real frames and the share of examples they give.
    real: Option<(BoxedFrames, f64)>,
    rng: ChaCha8Rng,
}

impl Pretrainer {
    /// A freshly initialised network trained at learning rate `lr`; scenes
    /// and examples from `seed`.
    pub fn new(device: &Device, seed: u64, lr: f64) -> Result<Self, PretrainError> {
        let mut trainer = Self::unfilled(device, seed, lr)?;
        trainer.fill_pool();
        Ok(trainer)
    }

    /// Starts from the weights at `path` with a fresh optimizer (fine-tuning
    /// other weights, such as the shipped ones, which come without their
    /// optimizer state); steps count from 0.
    pub fn from_weights(path: &Path, device: &Device, seed: u64, lr: f64) -> Result<Self, PretrainError> {
        let mut trainer = Self::unfilled(device, seed, lr)?;
        let (tensors, _) = weights::load(path, device)?;
        super::set_weights(&trainer.varmap, &tensors).map_err(|m| WeightsError::invalid(path, m))?;
        trainer.fill_pool();
        Ok(trainer)
    }

    /// A fresh network with an empty scene pool.
    fn unfilled(device: &Device, seed: u64, lr: f64) -> Result<Self, PretrainError> {
        let varmap = VarMap::new();
        let net = SegNet::new(VarBuilder::from_varmap(&varmap, DType::F32, device))?;
        let adam = Adam::new(
            &varmap,
            AdamParams {
                lr,
                ..Default::default()
            },
        )?;
        Ok(Self {
            varmap,
            net,
            adam,
            device: device.clone(),
            seed,
            pool: Vec::new(),
            next_scene: 0,
            real: None,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// Draws the share `share` of each batch from `frames` (real sequence
    /// folders, box targets) instead of the renders.
    pub fn with_real(mut self, mut frames: BoxedFrames, share: f64) -> Result<Self, PretrainError> {
        frames.fill(&mut self.rng)?;
        self.real = Some((frames, share.clamp(0.0, 1.0)));
        Ok(self)
    }

    /// Continues from the checkpoint at `path` (weights and optimizer state),
    /// with fresh scenes after the ones already seen.
    pub fn resume(path: &Path, device: &Device, seed: u64, lr: f64) -> Result<Self, PretrainError> {
        let mut trainer = Self::unfilled(device, seed, lr)?;
        let (tensors, info) = weights::load(path, device)?;
        let opt = optimizer_path(path);
        let (moments, opt_info) = weights::load(&opt, device)?;
        if opt_info.steps != info.steps {
            let message = format!(
                "optimizer state of step {}, weights of step {}",
                opt_info.steps, info.steps
            );
            return Err(WeightsError::invalid(&opt, message).into());
        }
        super::set_weights(&trainer.varmap, &tensors).map_err(|m| WeightsError::invalid(path, m))?;
        trainer
            .adam
            .restore(info.steps, &moments)
            .map_err(|e| WeightsError::invalid(&opt, e.to_string()))?;
        trainer.rng = ChaCha8Rng::seed_from_u64(seed ^ info.steps);
        trainer.next_scene = POOL as u64 + info.steps / REFRESH;
        trainer.fill_pool();
        Ok(trainer)
    }

    /// Renders scenes (in parallel) until the pool is full.
    fn fill_pool(&mut self) {
        let need = POOL.saturating_sub(self.pool.len()) as u64;
        let (seed, first) = (self.seed, self.next_scene);
        let fresh: Vec<ObjectScene> = (first..first + need)
            .into_par_iter()
            .map(|i| render_object_scene(seed, i, SCENE_SIDE, SCENE_SIDE))
            .collect();
        self.pool.extend(fresh);
        self.next_scene += need;
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.adam.steps()
    }

    /// The network being trained.
    pub fn net(&self) -> &SegNet {
        &self.net
    }

    /// One Adam step on a batch of `batch` examples; returns the loss.
    pub fn step(&mut self, batch: usize) -> Result<f32, PretrainError> {
        if self.steps() > 0 && self.steps() % REFRESH == 0 {
            self.pool.remove(0);
            self.fill_pool();
        }
        if let Some((frames, _)) = &mut self.real {
            frames.refresh(&mut self.rng)?;
        }
        let seeds: Vec<u64> = (0..batch).map(|_| self.rng.random()).collect();
        let (pool, real) = (&self.pool, self.real.as_ref());
        let examples: Vec<Example> = seeds
            .into_par_iter()
            .map(|s| {
                let mut rng = ChaCha8Rng::seed_from_u64(s);
                if let Some((frames, share)) = real {
                    if let Some(e) = rng
                        .random_bool(*share)
                        .then(|| frames.example(&mut rng))
                        .flatten()
                    {
                        return e;
                    }
                }
                // Scenes without objects are rare; try others.
                loop {
                    if let Some(e) = example(&pool[rng.random_range(0..pool.len())], &mut rng) {
                        return e;
                    }
                }
            })
            .collect();
        let (x, t) = batch_tensors(&examples, &self.device)?;
        let loss = net::loss(&self.net.forward_t(&x, true)?, &t)?;
        self.adam.backward_step(&loss)?;
        Ok(loss.to_scalar::<f32>()?)
    }

    /// The weights (BatchNorm statistics included) by name.
    pub fn weights(&self) -> HashMap<String, Tensor> {
        let data = self.varmap.data().lock().expect("VarMap lock poisoned");
        data.iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect()
    }

    /// Writes the weights to `path` and the optimizer state next to it, each
    /// atomically; `source` records the command.
    pub fn save(&self, path: &Path, source: &str) -> Result<(), WeightsError> {
        let info = WeightsInfo {
            steps: self.steps(),
            source: source.to_string(),
        };
        // Optimizer first: a crash in between leaves a pair of different
        // steps, which resume refuses, never weights without their state.
        weights::save(&self.adam.moments(), &info, &optimizer_path(path))?;
        weights::save(&self.weights(), &info, path)
    }
}

/// Stacks examples into the input (N, 4, S, S) and target (N, 1, S/2, S/2).
pub fn batch_tensors(examples: &[Example], device: &Device) -> candle_core::Result<(Tensor, Tensor)> {
    let n = examples.len();
    let planes: Vec<f32> = examples.iter().flat_map(|e| e.planes.iter().copied()).collect();
    let target: Vec<f32> = examples.iter().flat_map(|e| e.target.iter().copied()).collect();
    Ok((
        Tensor::from_vec(planes, (n, net::IN_CHANNELS, INPUT, INPUT), device)?,
        Tensor::from_vec(target, (n, 1, OUTPUT, OUTPUT), device)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::BBox;
    use crate::scenario::objects::{ObjectKind, SceneObject};
    use image::{ImageBuffer, Rgb};

    /// A grey 200 x 200 scene with one red 30 x 20 object at (50, 60).
    fn scene() -> ObjectScene {
        let inside = |x: u32, y: u32| (50..80).contains(&x) && (60..80).contains(&y);
        ObjectScene {
            image: RgbImage::from_fn(200, 200, |x, y| {
                if inside(x, y) {
                    Rgb([200, 20, 20])
                } else {
                    Rgb([90, 90, 90])
                }
            }),
            instances: ImageBuffer::from_fn(200, 200, |x, y| Luma([u16::from(inside(x, y))])),
            objects: vec![SceneObject {
                kind: ObjectKind::Container,
                bbox: BBox::new(50.0, 60.0, 30.0, 20.0),
            }],
        }
    }

    #[test]
    fn examples_put_the_click_on_the_target_object() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let s = scene();
        let n = INPUT * INPUT;
        for _ in 0..10 {
            let e = example(&s, &mut rng).unwrap();
            assert_eq!((e.planes.len(), e.target.len()), (4 * n, OUTPUT * OUTPUT));
            // The distance channel's minimum marks the click; the target is on there.
            let (i, _) = e.planes[3 * n..]
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .unwrap();
            let (x, y) = (i % INPUT, i / INPUT);
            let t = e.target[(y / 2) * OUTPUT + x / 2];
            assert!(t > 0.2, "target {t} at the click ({x}, {y})");
            let covered: f32 = e.target.iter().sum();
            assert!(
                covered > 1.0 && covered < (OUTPUT * OUTPUT) as f32 * 0.9,
                "{covered}"
            );
        }
        let empty = ObjectScene {
            objects: Vec::new(),
            ..scene()
        };
        assert!(example(&empty, &mut rng).is_none());
    }

    #[test]
    fn appearance_changes_pixels_but_not_size() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let patch = scene().image;
        let changed = (0..6)
            .filter(|_| appearance(patch.clone(), &mut rng) != patch)
            .count();
        assert!(changed >= 4, "{changed}");
        assert_eq!(
            appearance(patch.clone(), &mut rng).dimensions(),
            patch.dimensions()
        );
    }
}
