//! Adam (Kingma & Ba 2015) over a [`VarMap`], with its moments open for
//! checkpoints (candle's `AdamW` keeps them private). The update is candle's
//! `AdamW` with no weight decay; on the CPU it runs as in-place kernels
//! ([`crate::kernels::adam`]), elsewhere as candle's ops.

use super::StateError;
use crate::kernels::{self, adam::MomentUpdate, adam::ParamUpdate};
use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use candle_nn::VarMap;
use std::collections::HashMap;

/// Adam's hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamParams {
    /// Learning rate.
    pub lr: f64,
    /// Decay of the first moment.
    pub beta1: f64,
    /// Decay of the second moment.
    pub beta2: f64,
    /// Added to the second moment's root.
    pub eps: f64,
}

impl Default for AdamParams {
    /// The paper's online rounds: lr 5e-4, betas 0.9 / 0.999, eps 1e-8.
    fn default() -> Self {
        Self {
            lr: 5e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// One trained variable and its moments.
#[derive(Debug)]
struct Slot {
    name: String,
    var: Var,
    m: Var,
    v: Var,
}

/// The optimizer: its hyper-parameters, step count and per-variable moments.
#[derive(Debug)]
pub struct Adam {
    params: AdamParams,
    step: u64,
    slots: Vec<Slot>,
}

impl Adam {
    /// Zero moments for every float variable of `varmap`, in name order.
    pub fn new(varmap: &VarMap, params: AdamParams) -> Result<Self> {
        let data = varmap.data().lock().expect("VarMap lock poisoned");
        let mut names: Vec<&String> = data.keys().filter(|n| data[*n].dtype().is_float()).collect();
        names.sort();
        let slots = names
            .into_iter()
            .map(|name| {
                let var = data[name].clone();
                let zeros = || Var::zeros(var.shape(), var.dtype(), var.device());
                Ok(Slot {
                    name: name.clone(),
                    m: zeros()?,
                    v: zeros()?,
                    var,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            params,
            step: 0,
            slots,
        })
    }

    /// Hyper-parameters.
    pub fn params(&self) -> AdamParams {
        self.params
    }

    /// Steps taken so far (sets the bias correction).
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One update of every variable that has a gradient in `grads`.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let AdamParams {
            lr,
            beta1,
            beta2,
            eps,
        } = self.params;
        let t = i32::try_from(self.step).unwrap_or(i32::MAX);
        let (scale_m, scale_v) = (1.0 / (1.0 - beta1.powi(t)), 1.0 / (1.0 - beta2.powi(t)));
        for slot in &self.slots {
            let Some(g) = grads.get(&slot.var) else { continue };
            if kernels::serve(slot.var.device()) {
                let g = g.contiguous()?;
                slot.m.inplace_op2(
                    &g,
                    &MomentUpdate {
                        decay: beta1,
                        squared: false,
                    },
                )?;
                slot.v.inplace_op2(
                    &g,
                    &MomentUpdate {
                        decay: beta2,
                        squared: true,
                    },
                )?;
                let update = ParamUpdate {
                    lr: lr as f32,
                    scale_m: scale_m as f32,
                    scale_v: scale_v as f32,
                    eps: eps as f32,
                };
                slot.var.inplace_op3(&slot.m, &slot.v, &update)?;
            } else {
                let m = ((slot.m.as_tensor() * beta1)? + (g * (1.0 - beta1))?)?;
                let v = ((slot.v.as_tensor() * beta2)? + (g.sqr()? * (1.0 - beta2))?)?;
                let update = ((&m * scale_m)? / ((&v * scale_v)?.sqrt()? + eps)?)?;
                slot.var.set(&(slot.var.as_tensor() - (update * lr)?)?)?;
                slot.m.set(&m)?;
                slot.v.set(&v)?;
            }
        }
        Ok(())
    }

    /// Backward pass of `loss`, then [`Adam::step`].
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        self.step(&loss.backward()?)
    }

    /// The moments as named tensors (`m.NAME`, `v.NAME`), for a checkpoint.
    pub fn moments(&self) -> HashMap<String, Tensor> {
        self.slots
            .iter()
            .flat_map(|s| {
                [
                    (format!("m.{}", s.name), s.m.as_tensor().clone()),
                    (format!("v.{}", s.name), s.v.as_tensor().clone()),
                ]
            })
            .collect()
    }

    /// Restores the state [`Adam::moments`] and [`Adam::steps`] described.
    /// Every moment must be present with its variable's shape, and nothing
    /// else; on any mismatch nothing is changed.
    pub fn restore(
        &mut self,
        steps: u64,
        moments: &HashMap<String, Tensor>,
    ) -> std::result::Result<(), StateError> {
        const WHAT: &str = "optimizer moments";
        if moments.len() != 2 * self.slots.len() {
            return Err(StateError::Count {
                what: WHAT.into(),
                got: moments.len(),
                expected: 2 * self.slots.len(),
            });
        }
        let mut pairs = Vec::with_capacity(self.slots.len());
        for s in &self.slots {
            let get = |kind: &str| {
                let name = format!("{kind}.{}", s.name);
                match moments.get(&name) {
                    Some(t) if t.shape() == s.var.shape() => Ok(t),
                    Some(t) => Err(StateError::Shape {
                        got: t.dims().to_vec(),
                        expected: s.var.dims().to_vec(),
                        name,
                    }),
                    None => Err(StateError::Missing {
                        name,
                        what: WHAT.into(),
                    }),
                }
            };
            pairs.push((get("m")?, get("v")?));
        }
        for (s, (m, v)) in self.slots.iter().zip(pairs) {
            s.m.set(&m.to_device(s.var.device())?.to_dtype(s.var.dtype())?)?;
            s.v.set(&v.to_device(s.var.device())?.to_dtype(s.var.dtype())?)?;
        }
        self.step = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::{AdamW, Optimizer, ParamsAdamW};

    fn quadratic(varmap: &VarMap) -> Result<Tensor> {
        let dev = Device::Cpu;
        let w = varmap.get((3,), "w", candle_nn::Init::Const(1.0), DType::F32, &dev)?;
        let target = Tensor::new(&[0.5f32, -2.0, 3.0], &dev)?;
        (w - target)?.sqr()?.sum_all()
    }

    /// Five steps of `adam` on the quadratic over `varmap`; the variable after.
    fn five_steps(varmap: &VarMap, adam: &mut Adam) -> Result<Vec<f32>> {
        for _ in 0..5 {
            adam.backward_step(&quadratic(varmap)?)?;
        }
        varmap.all_vars()[0].to_vec1()
    }

    #[test]
    fn kernels_match_the_reference_ops() -> Result<()> {
        let (ours, theirs) = (VarMap::new(), VarMap::new());
        quadratic(&ours)?;
        quadratic(&theirs)?;
        let params = AdamParams {
            lr: 0.1,
            ..Default::default()
        };
        let a = five_steps(&ours, &mut Adam::new(&ours, params)?)?;
        let b = kernels::with_reference_ops(|| five_steps(&theirs, &mut Adam::new(&theirs, params)?))?;
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-6, "{a:?} vs {b:?}");
        }
        assert_ne!(a, [1.0; 3]);
        Ok(())
    }

    #[test]
    fn reference_ops_match_candles_adamw_without_decay() -> Result<()> {
        let (ours, theirs) = (VarMap::new(), VarMap::new());
        quadratic(&ours)?;
        quadratic(&theirs)?;
        let params = AdamParams {
            lr: 0.1,
            ..Default::default()
        };
        let mut adam = Adam::new(&ours, params)?;
        let reference = ParamsAdamW {
            lr: 0.1,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        };
        let mut adamw = AdamW::new(theirs.all_vars(), reference)?;
        kernels::with_reference_ops(|| -> Result<()> {
            for _ in 0..5 {
                adam.backward_step(&quadratic(&ours)?)?;
                adamw.backward_step(&quadratic(&theirs)?)?;
            }
            Ok(())
        })?;
        let a: Vec<f32> = ours.all_vars()[0].to_vec1()?;
        let b: Vec<f32> = theirs.all_vars()[0].to_vec1()?;
        assert_eq!(a, b);
        assert_ne!(a, [1.0; 3]);
        assert_eq!(adam.steps(), 5);
        Ok(())
    }

    #[test]
    fn restored_state_continues_identically() -> Result<()> {
        let (a, b) = (VarMap::new(), VarMap::new());
        quadratic(&a)?;
        quadratic(&b)?;
        let mut first = Adam::new(
            &a,
            AdamParams {
                lr: 0.1,
                ..Default::default()
            },
        )?;
        let mut second = Adam::new(&b, first.params())?;
        for _ in 0..3 {
            first.backward_step(&quadratic(&a)?)?;
        }
        b.all_vars()[0].set(&a.all_vars()[0].as_tensor().copy()?)?;
        let moments: HashMap<String, Tensor> = first
            .moments()
            .into_iter()
            .map(|(k, t)| Ok((k, t.copy()?)))
            .collect::<Result<_>>()?;
        second
            .restore(first.steps(), &moments)
            .map_err(candle_core::Error::wrap)?;
        first.backward_step(&quadratic(&a)?)?;
        second.backward_step(&quadratic(&b)?)?;
        assert_eq!(
            a.all_vars()[0].to_vec1::<f32>()?,
            b.all_vars()[0].to_vec1::<f32>()?
        );

        let mut partial = moments.clone();
        partial.remove("v.w");
        assert!(second.restore(0, &partial).is_err());
        assert_eq!(second.steps(), 4, "a refused restore changes nothing");
        Ok(())
    }
}
