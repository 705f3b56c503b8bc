//! `clickbait-edge bench --ops`: each operation the detector trains through,
//! alone at the light SSD's shapes (batch 4), with the CPU kernels and with
//! candle's own ops in one run: the forward pass, and forward + backward
//! (the gradient of the output's sum). `bench/ssd_torch.py --ops` times the
//! same cases in PyTorch next to these.

use super::bench::median_ms;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use clickbait_edge::detect::ops::{self, ConvGeometry};
use clickbait_edge::detect::{Ssd, SsdConfig};
use clickbait_edge::kernels;
use clickbait_edge::train::{Adam, AdamParams};
use serde_json::{json, Value};

/// What a case runs.
#[derive(Clone, Copy)]
enum Op {
    /// Dense convolution without bias.
    Conv { out: usize, geometry: ConvGeometry },
    /// One filter per channel.
    Depthwise { geometry: ConvGeometry },
    /// Max pooling.
    Pool {
        kernel: usize,
        stride: usize,
        padding: usize,
    },
    /// BatchNorm on the batch's statistics, then ReLU.
    BatchNormRelu,
}

/// One timed operation on an input of `input` dimensions (N, C, H, W).
struct Case {
    name: &'static str,
    input: [usize; 4],
    op: Op,
}

fn geometry(kernel: usize, stride: usize, padding: usize) -> ConvGeometry {
    ConvGeometry {
        kernel,
        stride,
        padding,
        dilation: 1,
    }
}

/// The light SSD's layer shapes that dominate a training step (its first
/// layers, its widest 3x3 layers at each map, a 1x1 layer and the 38x38
/// heads stacked), and the other kernels at shapes of the same size.
fn cases() -> Vec<Case> {
    let conv = |name, input, out, g| Case {
        name,
        input,
        op: Op::Conv { out, geometry: g },
    };
    vec![
        conv("conv 3x3/2 3->16", [4, 3, 300, 300], 16, geometry(3, 2, 1)),
        conv("conv 3x3/2 16->32", [4, 16, 150, 150], 32, geometry(3, 2, 1)),
        conv("conv 3x3 64->64", [4, 64, 38, 38], 64, geometry(3, 1, 1)),
        conv("conv 3x3 64->24 (heads)", [4, 64, 38, 38], 24, geometry(3, 1, 1)),
        conv("conv 3x3 128->128", [4, 128, 19, 19], 128, geometry(3, 1, 1)),
        conv("conv 3x3 256->256", [4, 256, 10, 10], 256, geometry(3, 1, 1)),
        conv("conv 1x1 256->64", [4, 256, 10, 10], 64, geometry(1, 1, 0)),
        Case {
            name: "depthwise 3x3 64",
            input: [4, 64, 38, 38],
            op: Op::Depthwise {
                geometry: geometry(3, 1, 1),
            },
        },
        Case {
            name: "max-pool 2x2/2 64",
            input: [4, 64, 76, 76],
            op: Op::Pool {
                kernel: 2,
                stride: 2,
                padding: 0,
            },
        },
        Case {
            name: "max-pool 3x3/1 256",
            input: [4, 256, 19, 19],
            op: Op::Pool {
                kernel: 3,
                stride: 1,
                padding: 1,
            },
        },
        Case {
            name: "batch-norm + relu 64",
            input: [4, 64, 38, 38],
            op: Op::BatchNormRelu,
        },
    ]
}

/// Median forward and forward + backward times of `case`, in milliseconds.
fn time_case(case: &Case, iters: usize) -> anyhow::Result<(f64, f64)> {
    let dev = Device::Cpu;
    let [_, c, _, _] = case.input;
    let x = Var::randn(0f32, 1.0, case.input.as_slice(), &dev)?;
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
    let forward: Box<dyn Fn() -> candle_core::Result<Tensor>> = match case.op {
        Op::Conv { out, geometry } => {
            let k = geometry.kernel;
            let w = Var::randn(0f32, 0.1, (out, c, k, k), &dev)?;
            Box::new(move || ops::conv2d(x.as_tensor(), w.as_tensor(), None, geometry))
        }
        Op::Depthwise { geometry } => {
            let k = geometry.kernel;
            let w = Var::randn(0f32, 0.1, (c, 1, k, k), &dev)?;
            Box::new(move || ops::depthwise_conv2d(x.as_tensor(), w.as_tensor(), None, geometry))
        }
        Op::Pool {
            kernel,
            stride,
            padding,
        } => Box::new(move || ops::max_pool2d(x.as_tensor(), kernel, stride, padding, false)),
        Op::BatchNormRelu => {
            let bn = candle_nn::batch_norm(c, 1e-5, vb)?;
            Box::new(move || ops::batch_norm(x.as_tensor(), &bn, true, true))
        }
    };
    let forward_ms = median_ms(iters, || Ok(forward().map(drop)?))?;
    let train_ms = median_ms(iters, || Ok(forward()?.sum_all()?.backward().map(drop)?))?;
    Ok((forward_ms, train_ms))
}

/// Median time of one Adam step over the light SSD's parameters, in
/// milliseconds, and how many values it updates.
fn time_adam(iters: usize) -> anyhow::Result<(f64, usize)> {
    let dev = Device::Cpu;
    let varmap = VarMap::new();
    let ssd = Ssd::new(
        VarBuilder::from_varmap(&varmap, DType::F32, &dev),
        SsdConfig::Light,
    )?;
    let x = Tensor::randn(0f32, 1.0, (2, 3, 300, 300), &dev)?;
    let (loc, conf) = ssd.forward_t(&x, true)?;
    let grads = (loc.sum_all()? + conf.sum_all()?)?.backward()?;
    let values = varmap
        .all_vars()
        .iter()
        .filter(|v| grads.get(v.as_tensor()).is_some())
        .map(|v| v.elem_count())
        .sum();
    let mut adam = Adam::new(&varmap, AdamParams::default())?;
    Ok((median_ms(iters, || Ok(adam.step(&grads)?))?, values))
}

/// Times every case with the kernels and with candle's ops; prints a table,
/// or one JSON object with `--json`.
pub fn run(iters: usize, json_out: bool) -> anyhow::Result<()> {
    let mut rows: Vec<Value> = Vec::new();
    for case in cases() {
        let (forward, train) = time_case(&case, iters)?;
        let (candle_forward, candle_train) = kernels::with_reference_ops(|| time_case(&case, iters))?;
        rows.push(json!({
            "op": case.name,
            "input": case.input,
            "forward_ms": forward,
            "train_ms": train,
            "candle_forward_ms": candle_forward,
            "candle_train_ms": candle_train,
        }));
    }
    let (adam, values) = time_adam(iters)?;
    let (candle_adam, _) = kernels::with_reference_ops(|| time_adam(iters))?;
    rows.push(json!({
        "op": "adam step (light SSD)",
        "input": [values],
        "forward_ms": adam,
        "train_ms": null,
        "candle_forward_ms": candle_adam,
        "candle_train_ms": null,
    }));
    let summary = json!({
        "threads": candle_core::utils::get_num_threads(),
        "iters": iters,
        "ops": rows,
    });
    if json_out {
        return super::print_json(&summary);
    }
    println!("| op | input | forward ms (candle) | forward + backward ms (candle) |");
    println!("|---|---|---|---|");
    let ms = |v: &Value| v.as_f64().map_or("-".into(), |v| format!("{v:.2}"));
    for row in &rows {
        println!(
            "| {} | {} | {} ({}) | {} ({}) |",
            row["op"].as_str().unwrap_or_default(),
            row["input"],
            ms(&row["forward_ms"]),
            ms(&row["candle_forward_ms"]),
            ms(&row["train_ms"]),
            ms(&row["candle_train_ms"]),
        );
    }
    Ok(())
}
