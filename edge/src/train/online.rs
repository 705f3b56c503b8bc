//! Training steps and the paper's online round, and the hand-over of new
//! weights to inference.
//!
//! The [`Trainer`] owns the variables and the optimizer state. After a round
//! it can [`Trainer::snapshot`] an immutable [`Detector`] that a
//! [`Published`] slot hands to the video path: inference never waits for a
//! round, it keeps using the previous snapshot until the new one is swapped in.

use super::adam::{Adam, AdamParams};
use super::augment::{self, BatchAugment, Sample};
use super::average::WeightAverage;
use super::reservoir::{ReplayMode, Reservoir};
use super::StateError;
use crate::detect::detector::input_tensor;
use crate::detect::encoding::{match_priors, Targets, MATCH_IOU};
use crate::detect::priors::Prior;
use crate::detect::{Detector, Ssd, SsdConfig};
use crate::geometry::BBox;
use crate::kernels;
use candle_core::{DType, Device, Result, Tensor};
use candle_nn::{VarBuilder, VarMap};
use image::RgbImage;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;
use std::sync::{Arc, RwLock};

/// The factor of Equation (7) the online batch shrinks its second frame by:
/// `min(1, 1 / S)` with `S = 10 max(h_b, w_b) / w_i`, so that the object
/// becomes at most a tenth of the frame width.
pub fn dynamic_shrink(frame_width: u32, bbox: &BBox) -> f64 {
    let s = 10.0 * bbox.w.max(bbox.h) / frame_width as f64;
    (1.0 / s).min(1.0)
}

/// The online batch of Section III-A: the raw frame, the frame shrunk by
/// [`dynamic_shrink`] onto a mean-coloured canvas at a random spot, and one
/// augmented ([`augment::online`]) duplicate of each, all at `side` x `side`
/// (the detector's input), the duplicates augmented as `augment` says and
/// the shrunk copy carrying its decoys ([`augment::paste_decoys`]) before
/// its duplicate is made.
/// Cropped duplicates are cut from the full resolution before they are
/// scaled, so they keep its detail. With `past` (replay, see
/// [`super::reservoir`]) the duplicates are augmented from those two earlier
/// events instead.
pub fn online_batch(
    frame: &RgbImage,
    bbox: BBox,
    side: u32,
    augment: BatchAugment,
    past: Option<[&Sample; 2]>,
    rng: &mut impl rand::Rng,
) -> [Sample; 4] {
    let raw = Sample {
        image: frame.clone(),
        boxes: vec![bbox],
    };
    let mut shrunk = augment::shrink_onto_canvas(&raw, dynamic_shrink(frame.width(), &bbox), rng);
    augment::paste_decoys(&mut shrunk, frame, bbox, augment.decoys, rng);
    let [a, b] = past.unwrap_or([&raw, &shrunk]);
    let (a_aug, b_aug) = (
        augment::online(a, side, augment, rng),
        augment::online(b, side, augment, rng),
    );
    [
        augment::resized(&raw, side),
        augment::resized(&shrunk, side),
        a_aug,
        b_aug,
    ]
}

/// An SSD under training: its variables, network, default boxes, optimizer.
pub struct Trainer {
    config: SsdConfig,
    device: Device,
    varmap: VarMap,
    ssd: Ssd,
    priors: Vec<Prior>,
    /// Inference on the same variables (see [`Trainer::live_detector`]).
    live: Detector,
    adam: Adam,
    rounds: u64,
    rng: ChaCha8Rng,
    /// Past events the online batch replays (capacity 0: the paper's batch).
    replay: Reservoir,
    /// Which of the batch's views replay them.
    replay_mode: ReplayMode,
    /// How BatchNorm normalises in online rounds.
    round_norm: RoundNorm,
    /// How the online batch is augmented beyond its raw frame.
    batch_augment: BatchAugment,
    /// The average of the rounds' weights that snapshots publish, if kept.
    average: Option<WeightAverage>,
}

/// The trainer's state at one moment ([`Trainer::rewind_point`]).
pub struct Rewind {
    weights: HashMap<String, Tensor>,
    moments: HashMap<String, Tensor>,
    steps: u64,
}

/// How BatchNorm layers normalise during an online round.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RoundNorm {
    /// With the running statistics of pretraining, fixed: each layer is an
    /// affine map whose scale and shift still train. The paper's detector
    /// (VGG16 SSD) has no BatchNorm at all, and the batch of one frame's
    /// four views is a poor sample of the statistics; on person-finder
    /// (`toot --strategy bbox --runs 1`, seeds 1-3) P_max was 0.355, 0.465
    /// and 0.424 this way, 0.144, 0.010 and 0.168 with batch statistics.
    #[default]
    Frozen,
    /// With the statistics of each round's batch, updating the running ones
    /// (BatchNorm's training mode, as in pretraining).
    Batch,
}

impl Trainer {
    /// A freshly initialised `config` network on `device`; `seed` drives the
    /// augmentation.
    pub fn new(config: SsdConfig, device: &Device, params: AdamParams, seed: u64) -> Result<Self> {
        let varmap = VarMap::new();
        let ssd = Ssd::new(VarBuilder::from_varmap(&varmap, DType::F32, device), config)?;
        let adam = Adam::new(&varmap, params)?;
        Ok(Self {
            config,
            device: device.clone(),
            priors: config.priors().generate(),
            live: Detector::new(ssd.clone(), device.clone()),
            varmap,
            ssd,
            adam,
            rounds: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            replay: Reservoir::new(0),
            replay_mode: ReplayMode::default(),
            round_norm: RoundNorm::default(),
            batch_augment: BatchAugment::default(),
            average: None,
        })
    }

    /// The trainer with online rounds that normalise as `norm` says.
    pub fn with_round_norm(mut self, norm: RoundNorm) -> Self {
        self.round_norm = norm;
        self
    }

    /// The trainer with online batches augmented beyond the raw frame as
    /// `augment` says ([`online_batch`]).
    pub fn with_batch_augment(mut self, augment: BatchAugment) -> Self {
        self.batch_augment = augment;
        self
    }

    /// The trainer with rounds that replay past events (see
    /// [`super::reservoir`]) from a reservoir of `capacity` full-resolution
    /// frames into the views `mode` says; capacity 0 is the paper's batch.
    pub fn with_replay(mut self, capacity: usize, mode: ReplayMode) -> Self {
        self.replay = Reservoir::new(capacity);
        self.replay_mode = mode;
        self
    }

    /// The trainer with an exponential moving average of the weights,
    /// keeping `decay` of itself per round ([`WeightAverage`]), that
    /// [`Trainer::snapshot`] publishes instead of the raw weights; it starts
    /// from the weights at this call. `None` publishes the raw weights.
    pub fn with_weight_average(mut self, decay: Option<f64>) -> Result<Self> {
        self.average = decay.map(|d| WeightAverage::new(&self.varmap, d)).transpose()?;
        Ok(self)
    }

    /// The network's configuration.
    pub fn config(&self) -> SsdConfig {
        self.config
    }

    /// The device it trains on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Online rounds trained so far (including those of a loaded checkpoint).
    pub fn rounds(&self) -> u64 {
        self.rounds
    }

    /// The optimizer.
    pub fn adam(&self) -> &Adam {
        &self.adam
    }

    /// The optimizer, for restoring its state.
    pub fn adam_mut(&mut self) -> &mut Adam {
        &mut self.adam
    }

    /// Sets the round counter (when resuming from a checkpoint).
    pub fn set_rounds(&mut self, rounds: u64) {
        self.rounds = rounds;
    }

    /// Names and shapes of every variable (BatchNorm's running statistics
    /// included), sorted by name.
    pub fn shapes(&self) -> Vec<(String, Vec<usize>)> {
        let data = self.varmap.data().lock().expect("VarMap lock poisoned");
        let mut shapes: Vec<_> = data.iter().map(|(n, v)| (n.clone(), v.dims().to_vec())).collect();
        shapes.sort();
        shapes
    }

    /// A copy of every variable, detached from training.
    pub fn weights(&self) -> Result<HashMap<String, Tensor>> {
        let data = self.varmap.data().lock().expect("VarMap lock poisoned");
        data.iter()
            .map(|(n, v)| Ok((n.clone(), v.as_tensor().copy()?.detach())))
            .collect()
    }

    /// Replaces every variable with `weights`, which must hold exactly the
    /// trainer's names and shapes ([`Trainer::shapes`]); on a mismatch nothing
    /// is changed.
    pub fn set_weights(&mut self, weights: &HashMap<String, Tensor>) -> std::result::Result<(), StateError> {
        let data = self.varmap.data().lock().expect("VarMap lock poisoned");
        let what = || format!("variables of {}", self.config);
        if weights.len() != data.len() {
            return Err(StateError::Count {
                what: what(),
                got: weights.len(),
                expected: data.len(),
            });
        }
        for (name, var) in data.iter() {
            match weights.get(name) {
                Some(t) if t.dims() == var.dims() => {}
                Some(t) => {
                    return Err(StateError::Shape {
                        name: name.clone(),
                        got: t.dims().to_vec(),
                        expected: var.dims().to_vec(),
                    })
                }
                None => {
                    return Err(StateError::Missing {
                        name: name.clone(),
                        what: what(),
                    })
                }
            }
        }
        for (name, var) in data.iter() {
            var.set(&weights[name].to_device(&self.device)?.to_dtype(var.dtype())?)?;
        }
        Ok(())
    }

    /// One optimizer step on `batch` (boxes in each image's pixels), with
    /// BatchNorm on batch statistics; returns the MultiBox loss before it.
    pub fn step(&mut self, batch: &[Sample]) -> Result<f32> {
        self.step_with(batch, RoundNorm::Batch)
    }

    /// [`Trainer::step`] with BatchNorm normalising as `norm` says.
    fn step_with(&mut self, batch: &[Sample], norm: RoundNorm) -> Result<f32> {
        let images: Vec<&RgbImage> = batch.iter().map(|s| &s.image).collect();
        let targets: Vec<_> = batch
            .iter()
            .map(|s| {
                let (w, h) = (s.image.width() as f64, s.image.height() as f64);
                let boxes: Vec<BBox> = s.boxes.iter().map(|b| b.relative_to(w, h)).collect();
                match_priors(&self.priors, &boxes, MATCH_IOU)
            })
            .collect();
        self.step_on(&images, &targets, norm)
    }

    /// One optimizer step on `images` with their `targets`.
    fn step_on(&mut self, images: &[&RgbImage], targets: &[Targets], norm: RoundNorm) -> Result<f32> {
        let x = input_tensor(images, self.config.input_size(), &self.device)?;
        let ssd = &self.ssd;
        let (loss, grads) =
            kernels::on_pool(|| ssd.loss_and_gradients(&x, norm == RoundNorm::Batch, targets))?;
        self.adam.step(&grads)?;
        loss.to_scalar::<f32>()
    }

    /// One online round: a step on [`online_batch`] of `frame` and its box,
    /// replaying past events as [`Trainer::with_replay`] set, with BatchNorm
    /// as [`Trainer::with_round_norm`] set.
    pub fn round(&mut self, frame: &RgbImage, bbox: BBox) -> Result<f32> {
        let batch = self.next_batch(frame, bbox);
        let loss = self.step_with(&batch, self.round_norm)?;
        if let Some(average) = &mut self.average {
            average.update()?;
        }
        self.rounds += 1;
        Ok(loss)
    }

    /// A round that unlearns a wrong detection: a step on `frame` at the
    /// input size where the priors overlapping `region` (frame pixels) by
    /// [`MATCH_IOU`] are trained as background whatever the mining picks,
    /// with `target`, if known, as the frame's object. Returns the loss
    /// before the step.
    pub fn negative_round(&mut self, frame: &RgbImage, region: BBox, target: Option<BBox>) -> Result<f32> {
        let side = self.config.input_size() as u32;
        let sample = augment::resized(
            &Sample {
                image: frame.clone(),
                boxes: std::iter::once(region).chain(target).collect(),
            },
            side,
        );
        let relative = |b: &BBox| b.relative_to(side as f64, side as f64);
        let objects: Vec<BBox> = sample.boxes[1..].iter().map(relative).collect();
        let mut targets = match_priors(&self.priors, &objects, MATCH_IOU);
        targets.force_background(&self.priors, &relative(&sample.boxes[0]), MATCH_IOU);
        let loss = self.step_on(&[&sample.image], &[targets], self.round_norm)?;
        if let Some(average) = &mut self.average {
            average.update()?;
        }
        self.rounds += 1;
        Ok(loss)
    }

    /// The batch of the round on `frame` and its box, which is offered to
    /// the reservoir.
    fn next_batch(&mut self, frame: &RgbImage, bbox: BBox) -> [Sample; 4] {
        let side = self.config.input_size() as u32;
        let event = || Sample {
            image: frame.clone(),
            boxes: vec![bbox],
        };
        match self.replay_mode {
            ReplayMode::Duplicates => {
                let rng = &mut self.rng;
                let past = match (self.replay.draw(rng), self.replay.draw(rng)) {
                    (Some(a), Some(b)) => Some([a, b]),
                    _ => None,
                };
                let batch = online_batch(frame, bbox, side, self.batch_augment, past, rng);
                self.replay.offer(event, &mut self.rng);
                batch
            }
            ReplayMode::Batch => {
                self.replay.offer(event, &mut self.rng);
                let (frame, bbox) = match self.replay.draw(&mut self.rng) {
                    // Events are made above, with the one box each.
                    Some(past) => (&past.image, past.boxes[0]),
                    None => (frame, bbox),
                };
                online_batch(frame, bbox, side, self.batch_augment, None, &mut self.rng)
            }
        }
    }

    /// A copy of the trainer's state now (weights, optimizer moments and
    /// steps) to go back to with [`Trainer::rewind`]: what undoing a click
    /// restores.
    pub fn rewind_point(&self) -> Result<Rewind> {
        let copy = |m: HashMap<String, Tensor>| -> Result<HashMap<String, Tensor>> {
            m.into_iter().map(|(n, t)| Ok((n, t.copy()?))).collect()
        };
        Ok(Rewind {
            weights: self.weights()?,
            moments: copy(self.adam.moments())?,
            steps: self.adam.steps(),
        })
    }

    /// Goes back to the state of `point` (taken from this trainer). The
    /// round counter keeps counting the rounds run since, and a weight
    /// average restarts at the restored weights.
    pub fn rewind(&mut self, point: &Rewind) -> Result<()> {
        self.set_weights(&point.weights)
            .map_err(candle_core::Error::wrap)?;
        self.adam
            .restore(point.steps, &point.moments)
            .map_err(candle_core::Error::wrap)?;
        if let Some(average) = &self.average {
            self.average = Some(WeightAverage::new(&self.varmap, average.decay())?);
        }
        Ok(())
    }

    /// A detector on the trainer's own variables: it sees every later round
    /// (nothing is copied; use [`Trainer::snapshot`] for a fixed model).
    pub fn live_detector(&self) -> &Detector {
        &self.live
    }

    /// An inference copy of the current weights (their average, with
    /// [`Trainer::with_weight_average`]), unaffected by later steps.
    pub fn snapshot(&self) -> Result<Detector> {
        Detector::from_tensors(self.config, self.published_weights()?, &self.device)
    }

    /// A copy of the weights [`Trainer::snapshot`] publishes: their average
    /// with [`Trainer::with_weight_average`], else the current ones.
    pub fn published_weights(&self) -> Result<HashMap<String, Tensor>> {
        match &self.average {
            Some(average) => average.weights(),
            None => self.weights(),
        }
    }
}

/// The detector the video path currently uses: it takes the latest
/// snapshot for each frame and training swaps in a new one after a round.
/// The lock is held only to clone or replace the pointer, never across a
/// frame or a round. Each publication numbers the model ([`Published::version`]).
pub struct Published {
    current: RwLock<(u64, Arc<Detector>)>,
}

impl Published {
    /// A slot holding `detector`, version 0.
    pub fn new(detector: Detector) -> Self {
        Self {
            current: RwLock::new((0, Arc::new(detector))),
        }
    }

    /// The latest published detector.
    pub fn latest(&self) -> Arc<Detector> {
        self.latest_versioned().1
    }

    /// The latest published detector and its version.
    pub fn latest_versioned(&self) -> (u64, Arc<Detector>) {
        self.current.read().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// The version of the latest detector: 0 as created, one more per
    /// [`Published::publish`].
    pub fn version(&self) -> u64 {
        self.current.read().unwrap_or_else(|e| e.into_inner()).0
    }

    /// Makes `detector` the one later frames use; frames in flight finish on
    /// the one they took. Returns its version.
    pub fn publish(&self, detector: Detector) -> u64 {
        let mut current = self.current.write().unwrap_or_else(|e| e.into_inner());
        *current = (current.0 + 1, Arc::new(detector));
        current.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dynamic_shrink_is_equation_7_shrinking_only() {
        // A 144 px box in a 720 px frame: S = 2, scale 1/2.
        assert_eq!(dynamic_shrink(720, &BBox::new(0.0, 0.0, 100.0, 144.0)), 0.5);
        // A box already under a tenth of the width is left as it is.
        assert_eq!(dynamic_shrink(720, &BBox::new(0.0, 0.0, 30.0, 20.0)), 1.0);
    }

    #[test]
    fn online_batch_holds_raw_shrunk_and_duplicates() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let frame = RgbImage::from_pixel(120, 120, image::Rgb([10, 200, 30]));
        let bbox = BBox::new(30.0, 40.0, 48.0, 24.0);
        // At the frame's own size the raw sample is the frame itself.
        let batch = online_batch(&frame, bbox, 120, BatchAugment::default(), None, &mut rng);
        assert_eq!(
            batch[0],
            Sample {
                image: frame.clone(),
                boxes: vec![bbox]
            }
        );
        // S = 10 * 48 / 120 = 4: the box shrinks to 12 x 6.
        assert_eq!((batch[1].boxes[0].w, batch[1].boxes[0].h), (12.0, 6.0));
        // At half the size every sample is scaled, boxes with it.
        let batch = online_batch(&frame, bbox, 60, BatchAugment::default(), None, &mut rng);
        assert_eq!(batch[0].boxes, [BBox::new(15.0, 20.0, 24.0, 12.0)]);
        assert_eq!((batch[1].boxes[0].w, batch[1].boxes[0].h), (6.0, 3.0));
        for s in &batch {
            assert_eq!(s.image.dimensions(), (60, 60));
            assert_eq!(s.boxes.len(), 1);
        }
    }

    #[test]
    fn decoys_go_onto_the_shrunk_copy_only() {
        let frame = RgbImage::from_fn(120, 120, |x, y| {
            let target = (30..78).contains(&x) && (40..64).contains(&y);
            image::Rgb(if target { [230, 120, 20] } else { [90, 90, 90] })
        });
        let bbox = BBox::new(30.0, 40.0, 48.0, 24.0);
        let batch = |decoys| {
            let augment = BatchAugment {
                decoys,
                ..BatchAugment::default()
            };
            online_batch(
                &frame,
                bbox,
                120,
                augment,
                None,
                &mut ChaCha8Rng::seed_from_u64(5),
            )
        };
        let (plain, decoyed) = (batch(0), batch(2));
        assert_eq!(plain[0], decoyed[0], "the raw frame stays the paper's");
        for (p, d) in plain.iter().zip(&decoyed) {
            assert_eq!(p.boxes.len(), d.boxes.len(), "decoys add no box");
        }
        assert_eq!(plain[1].boxes, decoyed[1].boxes);
        assert_ne!(plain[1].image, decoyed[1].image, "the shrunk copy carries them");
    }

    #[test]
    fn replayed_duplicates_come_from_the_past_events() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let frame = RgbImage::from_pixel(120, 120, image::Rgb([10, 200, 30]));
        let past = |colour: u8, bbox: BBox| Sample {
            image: RgbImage::from_pixel(120, 120, image::Rgb([colour; 3])),
            boxes: vec![bbox],
        };
        let (a, b) = (
            past(0, BBox::new(0.0, 0.0, 60.0, 60.0)),
            past(255, BBox::new(60.0, 60.0, 60.0, 60.0)),
        );
        let batch = online_batch(
            &frame,
            BBox::new(30.0, 40.0, 48.0, 24.0),
            60,
            BatchAugment::default(),
            Some([&a, &b]),
            &mut rng,
        );
        assert_eq!(batch[0].image.get_pixel(0, 0).0, [10, 200, 30]);
        // Photometric jitter moves the flat colours, but not from black to
        // white; the boxes stay in their quarters (crops keep most of a box).
        let (dark, bright) = (
            batch[2].image.get_pixel(30, 30).0,
            batch[3].image.get_pixel(30, 30).0,
        );
        assert!(
            dark.iter().all(|&c| c < 128) && bright.iter().all(|&c| c > 128),
            "{dark:?} {bright:?}"
        );
        assert_eq!((batch[2].boxes.len(), batch[3].boxes.len()), (1, 1));
    }

    #[test]
    fn frozen_rounds_keep_the_running_statistics_and_train_the_rest() -> Result<()> {
        let dev = Device::Cpu;
        let frame = RgbImage::from_fn(96, 96, |x, y| image::Rgb([(x * 2) as u8, (y * 2) as u8, 90]));
        let target = BBox::new(20.0, 20.0, 30.0, 30.0);
        for norm in [RoundNorm::Frozen, RoundNorm::Batch] {
            let mut trainer =
                Trainer::new(SsdConfig::Tiny, &dev, AdamParams::default(), 1)?.with_round_norm(norm);
            let before = trainer.weights()?;
            trainer.round(&frame, target)?;
            let after = trainer.weights()?;
            let moved = |part: &str| -> Result<bool> {
                let mut any = false;
                for (name, t) in before.iter().filter(|(n, _)| n.contains(part)) {
                    any |= (t - &after[name])?.abs()?.max_all()?.to_scalar::<f32>()? > 0.0;
                }
                Ok(any)
            };
            assert_eq!(
                moved("running_")?,
                norm == RoundNorm::Batch,
                "{norm:?}: running statistics"
            );
            assert!(moved(".weight")?, "{norm:?}: the weights train");
        }
        Ok(())
    }

    #[test]
    fn rounds_follow_the_reference_ops() -> Result<()> {
        let frame = RgbImage::from_fn(96, 96, |x, y| image::Rgb([(x * 2) as u8, (y * 2) as u8, 90]));
        let target = BBox::new(20.0, 20.0, 30.0, 30.0);
        let new = || Trainer::new(SsdConfig::Tiny, &Device::Cpu, AdamParams::default(), 1);
        // Initial weights are drawn unseeded: both trainers start from these.
        let start = new()?.weights()?;
        for norm in [RoundNorm::Frozen, RoundNorm::Batch] {
            // Each round draws its own augmentation, so losses go up and down.
            let train = || -> Result<Vec<f32>> {
                let mut trainer = new()?.with_round_norm(norm);
                trainer.set_weights(&start).map_err(candle_core::Error::wrap)?;
                (0..6).map(|_| trainer.round(&frame, target)).collect()
            };
            let (ours, reference) = (train()?, crate::kernels::with_reference_ops(train)?);
            for (a, b) in ours.iter().zip(&reference) {
                assert!(
                    (a - b).abs() <= 1e-3 * b.abs(),
                    "{norm:?}: {ours:?} vs {reference:?}"
                );
            }
        }
        Ok(())
    }

    #[test]
    fn a_trainer_with_replay_fills_its_reservoir() -> Result<()> {
        let dev = Device::Cpu;
        let mut trainer = Trainer::new(SsdConfig::Tiny, &dev, AdamParams::default(), 1)?
            .with_replay(2, ReplayMode::Duplicates);
        let frame = RgbImage::from_pixel(96, 96, image::Rgb([90, 90, 90]));
        for _ in 0..3 {
            assert!(trainer
                .round(&frame, BBox::new(20.0, 20.0, 30.0, 30.0))?
                .is_finite());
        }
        assert_eq!((trainer.replay.len(), trainer.rounds()), (2, 3));
        Ok(())
    }

    #[test]
    fn batch_replay_builds_every_view_from_one_event_so_far() -> Result<()> {
        let side = SsdConfig::Tiny.input_size() as u32;
        let frame = |k: usize| RgbImage::from_pixel(side, side, image::Rgb([40 * k as u8; 3]));
        let bbox = |k: usize| BBox::new(4.0 * k as f64, 8.0, 24.0, 24.0);
        for mode in [ReplayMode::Duplicates, ReplayMode::Batch] {
            let mut trainer =
                Trainer::new(SsdConfig::Tiny, &Device::Cpu, AdamParams::default(), 1)?.with_replay(8, mode);
            let mut from_the_past = 0;
            for k in 0..6 {
                let batch = trainer.next_batch(&frame(k), bbox(k));
                // The raw view is an event's frame at the input size, as it is.
                let event = (0..=k)
                    .find(|&j| batch[0].boxes == [bbox(j)])
                    .expect("the raw view is an event so far");
                assert_eq!(batch[0].image, frame(event), "{mode:?}, round {k}");
                from_the_past += usize::from(event < k);
                // The shrunk copy is the same flat frame, inside the canvas.
                let b = batch[1].boxes[0];
                let inside = batch[1]
                    .image
                    .get_pixel((b.x + b.w / 2.0) as u32, (b.y + b.h / 2.0) as u32);
                assert_eq!(inside, frame(event).get_pixel(0, 0), "{mode:?}: the shrunk copy");
            }
            match mode {
                ReplayMode::Duplicates => assert_eq!(from_the_past, 0, "the raw view is the new frame"),
                ReplayMode::Batch => assert!(from_the_past > 0, "no round replayed the past"),
            }
        }
        Ok(())
    }

    #[test]
    fn a_trainer_with_an_average_publishes_it() -> Result<()> {
        let dev = Device::Cpu;
        let mut trainer =
            Trainer::new(SsdConfig::Tiny, &dev, AdamParams::default(), 1)?.with_weight_average(Some(0.9))?;
        let start = trainer.weights()?;
        let frame = RgbImage::from_fn(96, 96, |x, y| image::Rgb([(x * 2) as u8, (y * 2) as u8, 90]));
        trainer.round(&frame, BBox::new(30.0, 40.0, 20.0, 16.0))?;
        let (raw, published) = (trainer.weights()?, trainer.published_weights()?);
        let mut moved = 0;
        for (name, start) in &start {
            // The first update is the mean of the start and the round's weights.
            let mean = ((start + &raw[name])? * 0.5)?;
            let gap = (&published[name] - &mean)?.abs()?.max_all()?.to_scalar::<f32>()?;
            assert!(gap < 1e-6, "{name}: {gap}");
            moved += usize::from((&raw[name] - start)?.abs()?.max_all()?.to_scalar::<f32>()? > 0.0);
        }
        assert!(moved > 0, "the round trained something");
        Ok(())
    }

    #[test]
    fn negative_rounds_push_the_detections_in_the_region_to_background() -> Result<()> {
        let dev = Device::Cpu;
        let mut trainer = Trainer::new(SsdConfig::Tiny, &dev, AdamParams::default(), 1)?;
        let side = SsdConfig::Tiny.input_size() as u32;
        let frame = RgbImage::from_fn(side, side, |x, y| {
            image::Rgb([(x * 3 % 256) as u8, (y * 5 % 256) as u8, 90])
        });
        let region = BBox::new(10.0, 12.0, 30.0, 30.0);
        // No object on the frame: without the forced negatives nothing
        // would be mined and the loss would be 0.
        let losses: Vec<f32> = (0..5)
            .map(|_| trainer.negative_round(&frame, region, None))
            .collect::<Result<_>>()?;
        assert!(losses[0] > 0.0, "the region's priors count: {losses:?}");
        assert!(losses[4] < losses[0], "they learn background: {losses:?}");
        assert_eq!(trainer.rounds(), 5);
        Ok(())
    }

    #[test]
    fn a_rewind_restores_the_weights_and_the_optimizer_to_the_bit() -> Result<()> {
        let dev = Device::Cpu;
        let side = SsdConfig::Tiny.input_size() as u32;
        let frame = RgbImage::from_fn(side, side, |x, y| {
            image::Rgb([(x * 7 % 256) as u8, (y * 3 % 256) as u8, 40])
        });
        let target = BBox::new(8.0, 10.0, 24.0, 20.0);
        let values = |t: &HashMap<String, Tensor>| -> Result<Vec<(String, Vec<f32>)>> {
            let mut v: Vec<_> = t
                .iter()
                .map(|(n, t)| {
                    Ok((
                        n.clone(),
                        t.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()?,
                    ))
                })
                .collect::<Result<_>>()?;
            v.sort_by(|a, b| a.0.cmp(&b.0));
            Ok(v)
        };
        let mut trainer = Trainer::new(SsdConfig::Tiny, &dev, AdamParams::default(), 1)?;
        trainer.round(&frame, target)?;
        let point = trainer.rewind_point()?;
        let (weights, moments) = (values(&trainer.weights()?)?, values(&trainer.adam().moments())?);
        trainer.round(&frame, target)?;
        trainer.negative_round(&frame, target, None)?;
        assert_ne!(values(&trainer.weights()?)?, weights, "the rounds trained");
        trainer.rewind(&point)?;
        assert_eq!(values(&trainer.weights()?)?, weights);
        assert_eq!(values(&trainer.adam().moments())?, moments);
        assert_eq!(trainer.adam().steps(), 1);
        assert_eq!(trainer.rounds(), 3, "rounds run still count");
        Ok(())
    }

    #[test]
    fn a_published_snapshot_is_not_changed_by_later_rounds() -> Result<()> {
        // The video path and the trainer run on different threads.
        fn shareable<T: Send + Sync>() {}
        shareable::<Published>();

        let dev = Device::Cpu;
        let mut trainer = Trainer::new(SsdConfig::Light, &dev, AdamParams::default(), 1)?;
        let published = Published::new(trainer.snapshot()?);
        let frame = RgbImage::from_fn(300, 300, |x, y| {
            image::Rgb([(x % 256) as u8, (y % 256) as u8, 90])
        });
        let before = published.latest();
        let scores_before = before.detect(&frame)?;
        trainer.round(&frame, BBox::new(100.0, 120.0, 60.0, 40.0))?;
        assert_eq!(trainer.rounds(), 1);
        assert_eq!(
            before.detect(&frame)?,
            scores_before,
            "the old snapshot is immutable"
        );
        published.publish(trainer.snapshot()?);
        assert_ne!(
            published.latest().detect(&frame)?,
            scores_before,
            "the new one has learned"
        );
        Ok(())
    }
}
