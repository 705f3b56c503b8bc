//! The CUDA path against the CPU's (issue 48): from the same weights, one
//! inference and the first online rounds agree within float tolerance. The
//! CPU runs its kernels and hand-written backward pass, CUDA candle's ops
//! and autograd, so this checks the one against the other. It runs where
//! `Device::new_cuda(0)` works (a `--features cuda` build on a machine with
//! a GPU) and prints why it skipped elsewhere.

use super::{AdamParams, RoundNorm, Trainer};
use crate::detect::detector::input_tensor;
use crate::detect::{Ssd, SsdConfig};
use crate::geometry::BBox;
use candle_core::{DType, Device, Result, Tensor};
use candle_nn::VarBuilder;
use image::{Rgb, RgbImage};
use std::collections::HashMap;

const CONFIG: SsdConfig = SsdConfig::Tiny;

/// A 96 x 96 frame with structure: a bright box on a diagonal gradient.
fn frame() -> RgbImage {
    RgbImage::from_fn(96, 96, |x, y| {
        if (30..50).contains(&x) && (24..40).contains(&y) {
            Rgb([230, 60, 40])
        } else {
            let v = ((x + 2 * y) % 256) as u8;
            Rgb([v, v / 2, 255 - v])
        }
    })
}

/// The largest absolute difference between two tensors of one shape.
fn max_difference(a: &Tensor, b: &Tensor) -> Result<f32> {
    let b = b.to_device(a.device())?;
    (a - b)?.abs()?.flatten_all()?.max(0)?.to_scalar()
}

/// The network's raw outputs (offsets, logits) on `image` with `weights`,
/// run on `device`.
fn infer(weights: &HashMap<String, Tensor>, image: &RgbImage, device: &Device) -> Result<(Tensor, Tensor)> {
    let on_device = weights
        .iter()
        .map(|(name, t)| Ok((name.clone(), t.to_device(device)?)))
        .collect::<Result<HashMap<_, _>>>()?;
    let ssd = Ssd::new(VarBuilder::from_tensors(on_device, DType::F32, device), CONFIG)?;
    let (loc, conf) = ssd.infer(&input_tensor(&[image], CONFIG.input_size(), device)?)?;
    Ok((loc.to_device(&Device::Cpu)?, conf.to_device(&Device::Cpu)?))
}

#[test]
fn a_round_and_an_inference_on_cuda_match_the_cpu() -> Result<()> {
    let cuda = match Device::new_cuda(0) {
        Ok(device) => device,
        Err(e) => {
            eprintln!("skipped: no CUDA device ({e})");
            return Ok(());
        }
    };
    let (image, target) = (frame(), BBox::new(30.0, 24.0, 20.0, 16.0));
    let lr = AdamParams::default().lr as f32;
    for norm in [RoundNorm::Frozen, RoundNorm::Batch] {
        let new = |device: &Device| -> Result<Trainer> {
            Ok(Trainer::new(CONFIG, device, AdamParams::default(), 1)?.with_round_norm(norm))
        };
        let mut cpu = new(&Device::Cpu)?;
        let mut gpu = new(&cuda)?;
        gpu.set_weights(&cpu.weights()?)
            .map_err(candle_core::Error::wrap)?;

        let (loc, conf) = infer(&cpu.weights()?, &image, &Device::Cpu)?;
        let (gpu_loc, gpu_conf) = infer(&gpu.weights()?, &image, &cuda)?;
        let (dloc, dconf) = (max_difference(&loc, &gpu_loc)?, max_difference(&conf, &gpu_conf)?);
        assert!(
            dloc < 1e-3 && dconf < 1e-3,
            "{norm:?}: inference differs by {dloc} / {dconf}"
        );
        let top_score = |trainer: &Trainer| -> Result<f64> {
            let boxes = trainer.snapshot()?.detect(&image)?;
            Ok(boxes.first().map_or(0.0, |b| b.score))
        };
        let (a, b) = (top_score(&cpu)?, top_score(&gpu)?);
        assert!(
            (a - b).abs() < 1e-3,
            "{norm:?}: best detection {a} on the CPU, {b} on CUDA"
        );

        // The first loss is the same forward pass; the next ones follow the
        // updates, so they also compare the gradients.
        for (round, tolerance) in [(1, 1e-3), (2, 1e-2), (3, 1e-2)] {
            let (a, b) = (cpu.round(&image, target)?, gpu.round(&image, target)?);
            assert!(
                (a - b).abs() <= tolerance * a.abs().max(1.0),
                "{norm:?} round {round}: loss {a} on the CPU, {b} on CUDA"
            );
        }
        // Adam's first steps move each weight by about the learning rate, in
        // its gradient's sign: a sign that differs moves it the other way.
        let gpu_weights = gpu.weights()?;
        let (mut apart, mut values) = (0usize, 0usize);
        for (name, w) in cpu.weights()? {
            let d = (w - gpu_weights[&name].to_device(&Device::Cpu)?)?.abs()?;
            apart += d
                .ge(lr / 2.0)?
                .to_dtype(DType::F32)?
                .sum_all()?
                .to_scalar::<f32>()? as usize;
            values += d.elem_count();
        }
        assert!(
            apart * 100 < values,
            "{norm:?}: {apart} of {values} weights apart by half a step or more"
        );
    }
    Ok(())
}
