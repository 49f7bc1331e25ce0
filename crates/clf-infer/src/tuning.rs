//! Rewrites of the CNN–FiLM's tract model that tract 0.23 does not make itself. Each computes
//! what tract's own plan computes (tests compare them); they only pick faster code.
//!
//! * [`direct_convs`]: a 1-D convolution with stride 1 (any padding and dilation), with the
//!   ReLU and the residual sum that follow it, as one [`direct_conv::DirectConv1d`]: the taps
//!   are read in place from one zero-padded copy of the input and summed in registers, where
//!   tract copies the input twice (padding, then an eager im2col for a dilated kernel) before a
//!   matrix product over a few dozen columns. The `clf2` LocalNet's seven convolutions take
//!   about 50 µs on one frame where tract's plan of them takes about 120 µs (one profile of
//!   the bench); the values are tract's, bit for bit on x86-64. Made only where the CPU runs
//!   the op's vectorised code (AVX2 and FMA on x86-64; aarch64), else tract's plan stays.
//! * [`lift_convs`]: a 1-D convolution that [`direct_convs`] left alone is stated as a 2-D one
//!   over a single row before tract's code generation, which then may pick its direct spatial
//!   convolution (`conv_w4`), written for 2-D only: the CNN–FiLM's first convolution (one
//!   input channel) drops from about 10 µs through im2col and a matrix product to about 4 µs.
//!   A convolution that gains nothing keeps tract's usual path and two free reshapes.
//! * [`RowMaxPool`]: a one-dimensional max pool over contiguous rows, put in the optimised plan
//!   in place of tract's `OptMaxPool` where the pool is 1-D, unpadded and undilated. tract 0.23
//!   has fast paths for 2-D pools only; a 1-D pool goes through its generic patch walk, about
//!   7 µs for each of the CNN–FiLM's three pools on one frame. `RowMaxPool` computes the same
//!   values (the same fold: the running maximum starts at `f32::MIN` and takes a tap only when
//!   it is greater, so a NaN tap is passed over exactly as tract passes it) in one pass over
//!   each `[frame, channel]` row.
//! * [`ChannelAffine`]: FiLM's `x · γ + β` with one `γ` and one `β` per `[frame, channel]`
//!   row, which tract 0.23 fuses into a chain of broadcast steps taking about 4 µs for the
//!   CNN–FiLM's 64 × 30 values on one frame; this op makes the same two roundings (a product,
//!   then a sum) in one pass over each row. Where a residual sum comes first (the `clf2`
//!   LocalNet's last residual block feeds FiLM, and tract fuses `(x + r) · γ + β` into one
//!   three-step chain), the op takes the residual too and makes the same three roundings.

mod direct_conv;

pub(crate) use direct_conv::direct_convs;
#[cfg(test)]
pub(crate) use direct_conv::fast_on_this_cpu as direct_conv_on_this_cpu;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::{
    EvalContext, EvalOp, Op, StaticName, TypedOp, bail, ensure,
};
use tract_onnx::tract_core::ops::binary::OptBinChain;
use tract_onnx::tract_core::ops::change_axes::AxisOp;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat, OptMaxPool, PaddingSpec};
use tract_onnx::tract_core::ops::nn::DataFormat;

/// Max pool of `kernel` taps every `stride` values along the last axis of an `[N, C, L]` f32
/// tensor, without padding: `L` values in, `out_len` values out per row.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) struct RowMaxPool {
    kernel: usize,
    stride: usize,
    in_len: usize,
    out_len: usize,
}

impl Op for RowMaxPool {
    fn name(&self) -> StaticName {
        "RowMaxPool".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!(
            "kernel {} stride {}: {} -> {}",
            self.kernel, self.stride, self.in_len, self.out_len
        )])
    }

    tract_onnx::tract_core::op_as_typed_op!();
}

impl EvalOp for RowMaxPool {
    tract_onnx::tract_core::op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let [input] = &inputs[..] else {
            bail!("RowMaxPool takes one input, got {}", inputs.len());
        };
        let shape = input.shape();
        let [n, c, len] = shape[..] else {
            bail!("RowMaxPool takes a rank-3 input, got {shape:?}");
        };
        ensure!(
            len == self.in_len,
            "RowMaxPool planned for rows of {}, got {len}",
            self.in_len
        );
        let plain = input.try_as_plain_ram()?;
        let src = plain.as_slice::<f32>()?;
        let mut output = Tensor::zero::<f32>(&[n, c, self.out_len])?;
        self.pool_rows(src, output.try_as_plain_ram_mut()?.as_slice_mut::<f32>()?);
        Ok(tvec!(output.into_tvalue()))
    }
}

impl RowMaxPool {
    fn pool_rows(&self, src: &[f32], dst: &mut [f32]) {
        for (row, out) in src
            .chunks_exact(self.in_len)
            .zip(dst.chunks_exact_mut(self.out_len))
        {
            if self.kernel == 2 && self.stride == 2 {
                for (o, pair) in out.iter_mut().zip(row.chunks_exact(2)) {
                    *o = fold(fold(f32::MIN, pair[0]), pair[1]);
                }
            } else {
                for (o, start) in out.iter_mut().zip((0..).step_by(self.stride)) {
                    *o = row
                        .get(start..start + self.kernel)
                        .map_or(f32::MIN, |taps| taps.iter().copied().fold(f32::MIN, fold));
                }
            }
        }
    }
}

/// tract's fold for max pools: the tap replaces the running value only when greater.
#[inline]
fn fold(acc: f32, v: f32) -> f32 {
    if acc < v { v } else { acc }
}

impl TypedOp for RowMaxPool {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let [input] = inputs else {
            bail!("RowMaxPool takes one input, got {}", inputs.len());
        };
        let mut shape: TVec<TDim> = input.shape.iter().cloned().collect();
        let Some(last) = shape.last_mut() else {
            bail!("RowMaxPool takes a rank-3 input, got a scalar");
        };
        *last = self.out_len.into();
        Ok(tvec!(f32::fact(shape)))
    }

    tract_onnx::tract_core::as_op!();
}

/// The ids of `model`'s nodes whose op is a `T` (taken before a pass rewrites the graph).
fn nodes_with_op<T: Op>(model: &TypedModel) -> Vec<usize> {
    model
        .nodes()
        .iter()
        .filter(|n| n.op_is::<T>())
        .map(|n| n.id)
        .collect()
}

/// State every 1-D f32 convolution of the decluttered `model` (channels first, kernel
/// `[out, in, k]`, not quantized) as a 2-D convolution over one row: its input and kernel get a
/// unit axis before the spatial one, its output loses it again. Run before tract's code
/// generation (`TypedModel::optimize`), which keeps a 2-D convolution 2-D. Returns how many
/// were restated.
pub(crate) fn lift_convs(model: &mut TypedModel) -> TractResult<usize> {
    let candidates = nodes_with_op::<Conv>(model);
    let mut lifted = 0;
    for id in candidates {
        let node = model.node(id);
        let Some(conv) = node.op_as::<Conv>() else {
            continue;
        };
        let spec = &conv.pool_spec;
        let Some(&input) = node.inputs.first() else {
            continue;
        };
        if spec.rank() != 1
            || conv.q_params.is_some()
            || conv.kernel_fmt != KernelFormat::OIHW
            || spec.data_format != DataFormat::NCHW
            || model.outlet_fact(input)?.datum_type != f32::datum_type()
            || node.inputs.len() < 2
            || node.outputs.len() != 1
        {
            continue;
        }
        let padding = match &spec.padding {
            PaddingSpec::Explicit(before, after) => {
                PaddingSpec::Explicit(tvec!(0, before[0]), tvec!(0, after[0]))
            }
            PaddingSpec::ExplicitOnnxPool(before, after, ceil) => {
                PaddingSpec::ExplicitOnnxPool(tvec!(0, before[0]), tvec!(0, after[0]), *ceil)
            }
            PaddingSpec::Valid => PaddingSpec::Valid,
            // SAME padding of a unit axis with a unit kernel is none, but leave it to tract.
            PaddingSpec::SameUpper | PaddingSpec::SameLower => continue,
        };
        let mut spec = spec.clone();
        spec.padding = padding;
        spec.kernel_shape.insert(0, 1);
        if let Some(s) = spec.strides.as_mut() {
            s.insert(0, 1);
        }
        if let Some(d) = spec.dilations.as_mut() {
            d.insert(0, 1);
        }
        let op = Conv {
            pool_spec: spec,
            ..conv.clone()
        };
        let name = node.name.clone();
        let inputs = node.inputs.clone();
        let mut patch = TypedModelPatch::default();
        let mut taps = patch.taps(model, &inputs)?;
        for (slot, what) in [(0, "input"), (1, "kernel")] {
            taps[slot] =
                patch.wire_node(format!("{name}.row_{what}"), AxisOp::Add(2), &[taps[slot]])?[0];
        }
        let wire = patch.wire_node(format!("{name}.row"), op, &taps)?[0];
        let wire = patch.wire_node(format!("{name}.row_output"), AxisOp::Rm(2), &[wire])?[0];
        patch.shunt_outside(model, OutletId::new(id, 0), wire)?;
        patch.apply(model)?;
        lifted += 1;
    }
    Ok(lifted)
}

/// Replace every `OptMaxPool` of `model` that [`RowMaxPool`] computes (f32, channels first,
/// 1-D, no padding, no dilation, no index output, fixed input shape whose output matches
/// tract's own) by a `RowMaxPool`. Returns how many were replaced.
pub(crate) fn replace_max_pools(model: &mut TypedModel) -> TractResult<usize> {
    let candidates = nodes_with_op::<OptMaxPool>(model);
    let mut replaced = 0;
    for id in candidates {
        let node = model.node(id);
        let Some(op) = node.op_as::<OptMaxPool>() else {
            continue;
        };
        let Some(&input) = node.inputs.first() else {
            continue;
        };
        let fact = model.outlet_fact(input)?;
        let Some(&[n, c, in_len]) = fact.shape.as_concrete() else {
            continue;
        };
        let spec = &op.pool_spec;
        if op.with_index_outputs.is_some()
            || fact.datum_type != f32::datum_type()
            || spec.data_format != DataFormat::NCHW
            || spec.rank() != 1
            || spec.dilation(0) != 1
            || node.outputs.len() != 1
        {
            continue;
        }
        let padding = spec.computed_padding(&[in_len]);
        let Some(p) = padding.first() else {
            continue;
        };
        let (kernel, stride, out_len) = (spec.kernel_shape[0], spec.stride(0), p.convoluted);
        if p.pad_before != 0
            || p.pad_after != 0
            || kernel == 0
            || stride == 0
            || out_len == 0
            || (out_len - 1) * stride + kernel > in_len
        {
            continue;
        }
        let out_fact = model.outlet_fact(OutletId::new(id, 0))?;
        if out_fact.shape.as_concrete() != Some(&[n, c, out_len][..]) {
            continue;
        }
        let pool = RowMaxPool {
            kernel,
            stride,
            in_len,
            out_len,
        };
        let inputs = node.inputs.clone();
        TypedModelPatch::replace_single_op(model, node, &inputs, pool)?.apply(model)?;
        replaced += 1;
    }
    Ok(replaced)
}

/// `x · γ + β` over an `[N, C, L]` f32 tensor `x`, with `γ` and `β` of shape `[N, C, 1]`: the
/// product and then the sum, each rounded to f32, as tract's two steps compute them. With
/// `residual`, `(x + r) · γ + β` with `r` of `x`'s shape (inputs `x, r, γ, β`): the sum, the
/// product and the sum, each rounded, as tract's three steps compute them.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) struct ChannelAffine {
    len: usize,
    residual: bool,
}

impl Op for ChannelAffine {
    fn name(&self) -> StaticName {
        "ChannelAffine".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        Ok(vec![format!(
            "rows of {}{}",
            self.len,
            if self.residual { ", residual" } else { "" }
        )])
    }

    tract_onnx::tract_core::op_as_typed_op!();
}

impl EvalOp for ChannelAffine {
    tract_onnx::tract_core::op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let mut inputs = inputs.into_iter();
        let x = inputs.next();
        let residual = if self.residual { inputs.next() } else { None };
        let (Some(x), Some(gamma), Some(beta), None) =
            (x, inputs.next(), inputs.next(), inputs.next())
        else {
            bail!("ChannelAffine takes three inputs, four with a residual");
        };
        ensure!(
            residual.is_some() == self.residual,
            "ChannelAffine planned with a residual, got none"
        );
        let rows = x.len() / self.len.max(1);
        ensure!(
            x.len() == rows * self.len
                && gamma.len() == rows
                && beta.len() == rows
                && residual.as_ref().is_none_or(|r| r.len() == x.len()),
            "ChannelAffine planned for rows of {}, got {:?}, {:?}, {:?}",
            self.len,
            x.shape(),
            gamma.shape(),
            beta.shape()
        );
        // The input's memory when tract holds it nowhere else (the usual case), else a copy.
        let mut out = x.into_tensor();
        let gamma = gamma.try_as_plain_ram()?;
        let beta = beta.try_as_plain_ram()?;
        let (gamma, beta) = (gamma.as_slice::<f32>()?, beta.as_slice::<f32>()?);
        let mut plain = out.try_as_plain_ram_mut()?;
        let values = plain.as_slice_mut::<f32>()?;
        if let Some(r) = residual {
            let r = r.try_as_plain_ram()?;
            let r = r.as_slice::<f32>()?;
            for (((row, res), &g), &b) in values
                .chunks_exact_mut(self.len)
                .zip(r.chunks_exact(self.len))
                .zip(gamma)
                .zip(beta)
            {
                for (v, &q) in row.iter_mut().zip(res) {
                    *v = (*v + q) * g + b;
                }
            }
        } else {
            for ((row, &g), &b) in values.chunks_exact_mut(self.len).zip(gamma).zip(beta) {
                for v in row {
                    *v = *v * g + b;
                }
            }
        }
        Ok(tvec!(out.into_tvalue()))
    }
}

impl TypedOp for ChannelAffine {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let Some(x) = inputs.first() else {
            bail!("ChannelAffine takes three inputs");
        };
        Ok(tvec!(x.without_value()))
    }

    tract_onnx::tract_core::as_op!();
}

/// Replace every `OptBinChain` of `model` that is a multiplication then an addition of an f32
/// `[N, C, L]` tensor (its first input) by `[N, C, 1]` ones, or the same after the addition of
/// a second `[N, C, L]` tensor, by a [`ChannelAffine`]. (Addition and multiplication of two
/// f32 values give the same bits in either order, so which operand tract holds as the chain's
/// accumulator does not matter.) Returns how many were replaced.
pub(crate) fn replace_channel_affines(model: &mut TypedModel) -> TractResult<usize> {
    use tract_onnx::prelude::tract_linalg::BinOp;
    let candidates = nodes_with_op::<OptBinChain>(model);
    let mut replaced = 0;
    for id in candidates {
        let node = model.node(id);
        let Some(chain) = node.op_as::<OptBinChain>() else {
            continue;
        };
        let ops: Vec<BinOp> = chain.steps.iter().map(|s| s.linalg_op).collect();
        let residual = match ops[..] {
            [BinOp::Mul, BinOp::Add] => false,
            [BinOp::Add, BinOp::Mul, BinOp::Add] => true,
            _ => continue,
        };
        if node.inputs.len() != ops.len() + 1 {
            continue;
        }
        let facts = node
            .inputs
            .iter()
            .map(|&i| model.outlet_fact(i))
            .collect::<TractResult<Vec<_>>>()?;
        let shapes: Vec<Option<&[usize]>> = facts.iter().map(|f| f.shape.as_concrete()).collect();
        let (full, rest) = shapes.split_at(usize::from(residual) + 1);
        let (Some(&[n, c, len]), Some(gamma), Some(beta)) = (full[0], rest[0], rest[1]) else {
            continue;
        };
        if facts.iter().any(|f| f.datum_type != f32::datum_type())
            || full.iter().any(|s| *s != Some(&[n, c, len][..]))
            || gamma != [n, c, 1]
            || beta != [n, c, 1]
            || len == 0
            || model.outlet_fact(OutletId::new(id, 0))?.shape.as_concrete()
                != Some(&[n, c, len][..])
        {
            continue;
        }
        let inputs = node.inputs.clone();
        TypedModelPatch::replace_single_op(model, node, &inputs, ChannelAffine { len, residual })?
            .apply(model)?;
        replaced += 1;
    }
    Ok(replaced)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tract_onnx::tract_core::ops::cnn::{MaxPool, PaddingSpec, PoolSpec};

    /// Runs tract's optimised plan and its rewritten copy on the same inputs and asserts the
    /// outputs are equal bit for bit.
    fn assert_same_bits(optimized: TypedModel, rewritten: TypedModel, inputs: TVec<Tensor>) {
        let run = |m: TypedModel| {
            let inputs = inputs.iter().cloned().map(TValue::from).collect();
            m.into_runnable().unwrap().run(inputs).unwrap()
        };
        let (want, got) = (run(optimized), run(rewritten));
        let (want, got) = (
            want[0].to_plain_array_view::<f32>().unwrap(),
            got[0].to_plain_array_view::<f32>().unwrap(),
        );
        assert_eq!(want.shape(), got.shape());
        for (a, b) in want.iter().zip(got.iter()) {
            assert_eq!(a.to_bits(), b.to_bits(), "{a} vs {b}");
        }
    }

    /// A deterministic tensor of `shape`, its values drawn by `seed`.
    fn filled(shape: &[usize], seed: usize) -> Tensor {
        let k = shape.iter().product::<usize>();
        let values: Vec<f32> = (0..k)
            .map(|i| ((i * 7919 + seed) % 97) as f32 * 0.173 - 8.0)
            .collect();
        Tensor::from_shape(shape, &values).unwrap()
    }

    /// tract's own pool and `RowMaxPool` on the same input (NaN taps included) give the same
    /// values, bit for bit.
    #[test]
    fn row_pool_matches_tract_max_pool() {
        for (n, c, len, kernel, stride) in [(1, 16, 257, 2, 2), (3, 4, 61, 2, 2), (2, 3, 20, 3, 2)]
        {
            let values: Vec<f32> = (0..n * c * len)
                .map(|i| match i % 17 {
                    5 => f32::NAN,
                    k => ((i * 7919) % 101) as f32 * 0.37 - 18.0 + k as f32,
                })
                .collect();
            let input = Tensor::from_shape(&[n, c, len], &values).unwrap();
            let mut model = TypedModel::default();
            let source = model.add_source("x", f32::fact([n, c, len])).unwrap();
            let spec = PoolSpec {
                data_format: DataFormat::NCHW,
                kernel_shape: tvec!(kernel),
                padding: PaddingSpec::Valid,
                dilations: None,
                strides: Some(tvec!(stride)),
                input_channels: c,
                output_channels: c,
            };
            let pooled = model
                .wire_node("pool", MaxPool::new(spec, None), &[source])
                .unwrap();
            model.select_output_outlets(&pooled).unwrap();
            let optimized = model.into_optimized().unwrap();
            let mut rewritten = optimized.clone();
            assert_eq!(replace_max_pools(&mut rewritten).unwrap(), 1);
            assert_same_bits(optimized, rewritten, tvec!(input));
        }
    }

    /// tract's own Add-Mul-Add chain (a residual sum then FiLM, as in the `clf2` LocalNet)
    /// and `ChannelAffine` with its residual give the same values, bit for bit.
    #[test]
    fn residual_channel_affine_matches_tract_chain() {
        use tract_onnx::tract_core::ops::math::{add, mul};
        for (n, c, len) in [(1usize, 24usize, 65usize), (4, 24, 65)] {
            let mut model = TypedModel::default();
            let x = model.add_source("x", f32::fact([n, c, len])).unwrap();
            let r = model.add_source("r", f32::fact([n, c, len])).unwrap();
            let g = model.add_source("g", f32::fact([n, c, 1])).unwrap();
            let b = model.add_source("b", f32::fact([n, c, 1])).unwrap();
            let sum = model.wire_node("res", add(), &[x, r]).unwrap();
            let scaled = model.wire_node("mul", mul(), &[g, sum[0]]).unwrap();
            let shifted = model.wire_node("add", add(), &[scaled[0], b]).unwrap();
            model.select_output_outlets(&shifted).unwrap();
            let optimized = model.into_optimized().unwrap();
            let mut rewritten = optimized.clone();
            assert_eq!(replace_channel_affines(&mut rewritten).unwrap(), 1);
            let inputs = tvec!(
                filled(&[n, c, len], 1),
                filled(&[n, c, len], 5),
                filled(&[n, c, 1], 2),
                filled(&[n, c, 1], 3)
            );
            assert_same_bits(optimized, rewritten, inputs);
        }
    }

    /// tract's own Mul-then-Add chain and `ChannelAffine` give the same values, bit for bit
    /// (shapes large enough for tract to fuse the two steps, as it does for the CNN–FiLM).
    #[test]
    fn channel_affine_matches_tract_chain() {
        use tract_onnx::tract_core::ops::math::{add, mul};
        for (n, c, len) in [(1usize, 64usize, 30usize), (3, 16, 40)] {
            let mut model = TypedModel::default();
            let x = model.add_source("x", f32::fact([n, c, len])).unwrap();
            let g = model.add_source("g", f32::fact([n, c, 1])).unwrap();
            let b = model.add_source("b", f32::fact([n, c, 1])).unwrap();
            let scaled = model.wire_node("mul", mul(), &[g, x]).unwrap();
            let shifted = model.wire_node("add", add(), &[scaled[0], b]).unwrap();
            model.select_output_outlets(&shifted).unwrap();
            let optimized = model.into_optimized().unwrap();
            let mut rewritten = optimized.clone();
            assert_eq!(replace_channel_affines(&mut rewritten).unwrap(), 1);
            let inputs = tvec!(
                filled(&[n, c, len], 1),
                filled(&[n, c, 1], 2),
                filled(&[n, c, 1], 3)
            );
            assert_same_bits(optimized, rewritten, inputs);
        }
    }
}
