//! An exponential moving average of the weights under training (beyond the
//! paper; Polyak averaging as in TensorFlow's `ExponentialMovingAverage`).
//!
//! Online rounds on consecutive, near-duplicate frames pull the network
//! towards each stretch of the video in turn, and the test AP of the raw
//! weights swings by 0.1-0.15 between evaluations 25 rounds apart. The
//! average of the last few dozen rounds' weights keeps what they agree on.

use crate::kernels::{self, adam::MomentUpdate};
use candle_core::{Result, Tensor, Var};
use candle_nn::VarMap;
use std::collections::HashMap;

/// The averaged copy of every float variable of a [`VarMap`].
#[derive(Debug)]
pub struct WeightAverage {
    decay: f64,
    updates: u64,
    /// (name, variable under training, its average), in name order.
    slots: Vec<(String, Var, Var)>,
}

impl WeightAverage {
    /// An average of `varmap`'s float variables that starts at their current
    /// values and keeps `decay` of itself per update.
    pub fn new(varmap: &VarMap, decay: f64) -> Result<Self> {
        let data = varmap.data().lock().expect("VarMap lock poisoned");
        let mut slots = data
            .iter()
            .filter(|(_, var)| var.dtype().is_float())
            .map(|(name, var)| {
                Ok((
                    name.clone(),
                    var.clone(),
                    Var::from_tensor(&var.as_tensor().copy()?)?,
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        slots.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(Self {
            decay,
            updates: 0,
            slots,
        })
    }

    /// The share of itself the average keeps per update.
    pub fn decay(&self) -> f64 {
        self.decay
    }

    /// Folds the variables' current values in: `avg = d avg + (1 - d) var`
    /// with `d = min(decay, (1 + n) / (2 + n))` at update `n`: the plain mean
    /// of the starting weights and every update's until that reaches the
    /// decay, so that the first rounds are not damped away.
    pub fn update(&mut self) -> Result<()> {
        let n = self.updates as f64;
        self.updates += 1;
        let decay = self.decay.min((1.0 + n) / (2.0 + n));
        for (_, var, average) in &self.slots {
            if kernels::serve(var.device()) {
                average.inplace_op2(
                    var.as_tensor(),
                    &MomentUpdate {
                        decay,
                        squared: false,
                    },
                )?;
            } else {
                average.set(&((average.as_tensor() * decay)? + (var.as_tensor() * (1.0 - decay))?)?)?;
            }
        }
        Ok(())
    }

    /// A copy of every averaged variable, by name.
    pub fn weights(&self) -> Result<HashMap<String, Tensor>> {
        self.slots
            .iter()
            .map(|(name, _, average)| Ok((name.clone(), average.as_tensor().copy()?)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::Init;

    #[test]
    fn follows_early_updates_then_averages_with_its_decay() -> Result<()> {
        let varmap = VarMap::new();
        varmap.get(2, "w", Init::Const(0.0), DType::F32, &Device::Cpu)?;
        let mut average = WeightAverage::new(&varmap, 0.9)?;
        let var = varmap.data().lock().expect("VarMap lock poisoned")["w"].clone();
        let value = |a: &WeightAverage| -> Result<f32> { a.weights()?["w"].get(0)?.to_scalar::<f32>() };
        assert_eq!(value(&average)?, 0.0);
        // Update 0 is the mean of the start and the new value.
        var.set(&(var.ones_like()? * 10.0)?)?;
        average.update()?;
        assert!((value(&average)? - 5.0).abs() < 1e-5);
        // Later updates keep `decay`: 0.9 * 9 + 0.1 * 10 at most, whatever n.
        for _ in 0..200 {
            average.update()?;
        }
        assert!((value(&average)? - 10.0).abs() < 1e-4);
        var.set(&var.zeros_like()?)?;
        average.update()?;
        assert!((value(&average)? - 9.0).abs() < 1e-3, "{}", value(&average)?);
        Ok(())
    }

    #[test]
    fn the_kernels_and_candles_ops_average_alike() -> Result<()> {
        let run = || -> Result<f32> {
            let varmap = VarMap::new();
            varmap.get(5, "w", Init::Const(1.0), DType::F32, &Device::Cpu)?;
            let mut average = WeightAverage::new(&varmap, 0.95)?;
            let var = varmap.data().lock().expect("VarMap lock poisoned")["w"].clone();
            for k in 0..30 {
                var.set(&(var.as_tensor().ones_like()? * k as f64)?)?;
                average.update()?;
            }
            average.weights()?["w"].get(3)?.to_scalar::<f32>()
        };
        let (ours, theirs) = (run()?, kernels::with_reference_ops(run)?);
        assert!((ours - theirs).abs() < 1e-4, "{ours} vs {theirs}");
        Ok(())
    }
}
