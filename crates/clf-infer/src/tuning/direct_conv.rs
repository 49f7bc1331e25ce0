//! [`DirectConv1d`]: a 1-D convolution (any padding and dilation, stride 1, one group, f32) with
//! its bias and, where the graph has them, the ReLU and the residual sum that follow it, in one
//! pass over its output.
//!
//! tract 0.23 runs such a convolution as a padding copy, an im2col copy of the padded input
//! (eager, through its generic patch walk, for dilated kernels) and a matrix product: for the
//! `clf2` LocalNet's small convolutions (16 to 24 channels over 65 to 263 positions) the copies
//! cost as much as the product, and the product itself works on a few dozen columns. Here each
//! output block of 4 channels by 16 positions is held in registers while the taps of every
//! input channel are added to it straight from one zero-padded copy of the input rows: the
//! shifted views of the input are the im2col matrix's rows, read in place.
//!
//! The sums are tract's own: for each output value, the taps of input channel 0 first, each
//! tap in order, then channel 1, ..., each a fused multiply-add starting from zero, then the
//! bias, the ReLU and the residual. That is the order of tract's im2col matrix product, so on
//! x86-64 (where the op is used only with AVX2 and FMA, as tract's product kernels are) the
//! values are tract's bit for bit; the tests check it.

use std::sync::Arc;

use tract_onnx::prelude::*;
use tract_onnx::tract_core::internal::{
    EvalContext, EvalOp, Op, StaticName, TypedOp, bail, ensure,
};
use tract_onnx::tract_core::ops::binary::TypedBinOp;
use tract_onnx::tract_core::ops::cnn::{Conv, KernelFormat};
use tract_onnx::tract_core::ops::math::{Add, Max};
use tract_onnx::tract_core::ops::nn::DataFormat;

/// Output channels per register block.
const OB: usize = 4;
/// Output positions per register block (two 8-lane vectors).
const TB: usize = 16;

/// f32 values compared by their bits (the op's weights: tract compares ops for equality).
#[derive(Debug, Clone)]
struct Values(Arc<[f32]>);

impl PartialEq for Values {
    fn eq(&self, other: &Self) -> bool {
        self.0.len() == other.0.len()
            && self
                .0
                .iter()
                .zip(other.0.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
    }
}

impl Eq for Values {}

/// The shape of one convolution: `[N, c_in, in_len]` in, `[N, c_out, out_len]` out, `kernel`
/// taps `dilation` apart, `pad_before` and `pad_after` zeros around each input row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ConvShape {
    pub(crate) c_in: usize,
    pub(crate) c_out: usize,
    pub(crate) kernel: usize,
    pub(crate) dilation: usize,
    pub(crate) pad_before: usize,
    pub(crate) pad_after: usize,
    pub(crate) in_len: usize,
}

impl ConvShape {
    fn out_len(&self) -> Option<usize> {
        (self.in_len + self.pad_before + self.pad_after)
            .checked_sub(self.dilation * (self.kernel - 1))
            .filter(|&n| n > 0)
    }
}

/// A 1-D convolution with its bias, then optionally `max(·, 0)`, then optionally the sum with
/// a second input of the output's shape (inputs `x`, or `x, r`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct DirectConv1d {
    shape: ConvShape,
    out_len: usize,
    relu: bool,
    residual: bool,
    /// Kernel `[c_out, c_in, kernel]` regrouped as `[c_out / OB][c_in][kernel][OB]` (output
    /// channels past `c_out` zero), so one block's taps are read in order.
    packed: Values,
    /// Bias per output channel.
    bias: Values,
}

impl DirectConv1d {
    /// The op for a convolution of `shape` with `kernel` (`[c_out, c_in, k]`, row major) and
    /// `bias` (`c_out` values, or one for all). `None` if the sizes do not agree.
    pub(crate) fn new(
        shape: ConvShape,
        kernel: &[f32],
        bias: &[f32],
        relu: bool,
        residual: bool,
    ) -> Option<Self> {
        let ConvShape {
            c_in,
            c_out,
            kernel: k,
            ..
        } = shape;
        if c_in == 0 || c_out == 0 || k == 0 || shape.dilation == 0 {
            return None;
        }
        let out_len = shape.out_len()?;
        if kernel.len() != c_out * c_in * k || (bias.len() != c_out && bias.len() != 1) {
            return None;
        }
        let blocks = c_out.div_ceil(OB);
        let mut packed = vec![0.0f32; blocks * c_in * k * OB];
        for o in 0..c_out {
            for i in 0..c_in {
                for t in 0..k {
                    packed[(((o / OB) * c_in + i) * k + t) * OB + o % OB] =
                        kernel[(o * c_in + i) * k + t];
                }
            }
        }
        let bias: Vec<f32> = (0..blocks * OB)
            .map(|o| match bias {
                [b] => *b,
                _ => bias.get(o).copied().unwrap_or(0.0),
            })
            .collect();
        Some(Self {
            shape,
            out_len,
            relu,
            residual,
            packed: Values(packed.into()),
            bias: Values(bias.into()),
        })
    }

    /// Length of each zero-padded input row: every block reads `TB` positions, the last block
    /// past the output's end included.
    fn width(&self) -> usize {
        self.out_len.div_ceil(TB) * TB + self.shape.dilation * (self.shape.kernel - 1)
    }

    /// One frame: `x` is `[c_in, in_len]`, `out` and `res` are `[c_out, out_len]`; `padded`
    /// is scratch of `c_in × width()` values.
    fn frame(&self, x: &[f32], res: Option<&[f32]>, padded: &mut [f32], out: &mut [f32]) {
        let width = self.width();
        let s = self.shape;
        padded.fill(0.0);
        for (row, src) in padded.chunks_exact_mut(width).zip(x.chunks_exact(s.in_len)) {
            row[s.pad_before..s.pad_before + s.in_len].copy_from_slice(src);
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            #[allow(unsafe_code)]
            // SAFETY: `frame_avx2` only needs the CPU to have AVX2 and FMA, detected just above.
            unsafe {
                self.frame_avx2(padded, res, out);
            }
            return;
        }
        self.blocks(padded, res, out, f32::mul_add);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn frame_avx2(&self, padded: &[f32], res: Option<&[f32]>, out: &mut [f32]) {
        self.blocks(padded, res, out, f32::mul_add);
    }

    /// Every output block, `madd(w, x, acc)` adding one tap (inlined into the caller so that it
    /// is compiled with the caller's target features).
    #[inline(always)]
    fn blocks(
        &self,
        padded: &[f32],
        res: Option<&[f32]>,
        out: &mut [f32],
        madd: impl Fn(f32, f32, f32) -> f32 + Copy,
    ) {
        let s = self.shape;
        let (width, out_len) = (self.width(), self.out_len);
        let per_block = s.c_in * s.kernel * OB;
        for (ob, (weights, bias)) in self
            .packed
            .0
            .chunks_exact(per_block)
            .zip(self.bias.0.chunks_exact(OB))
            .enumerate()
        {
            for t0 in (0..out_len).step_by(TB) {
                let mut acc = [[0.0f32; TB]; OB];
                for (row, taps) in padded
                    .chunks_exact(width)
                    .zip(weights.chunks_exact(s.kernel * OB))
                {
                    for (k, w) in taps.chunks_exact(OB).enumerate() {
                        let Some(x) = row
                            .get(t0 + k * s.dilation..)
                            .and_then(<[f32]>::first_chunk::<TB>)
                        else {
                            continue;
                        };
                        for (a, &w) in acc.iter_mut().zip(w) {
                            for (a, &x) in a.iter_mut().zip(x) {
                                *a = madd(w, x, *a);
                            }
                        }
                    }
                }
                let valid = TB.min(out_len - t0);
                for (o, (a, &b)) in acc.iter().zip(bias).enumerate() {
                    let channel = ob * OB + o;
                    if channel >= s.c_out {
                        break;
                    }
                    let at = channel * out_len + t0;
                    let dst = &mut out[at..at + valid];
                    for (d, &a) in dst.iter_mut().zip(a) {
                        let v = a + b;
                        *d = if self.relu { v.max(0.0) } else { v };
                    }
                    if let Some(r) = res {
                        for (d, &r) in dst.iter_mut().zip(&r[at..at + valid]) {
                            *d += r;
                        }
                    }
                }
            }
        }
    }
}

impl Op for DirectConv1d {
    fn name(&self) -> StaticName {
        "DirectConv1d".into()
    }

    fn info(&self) -> TractResult<Vec<String>> {
        let s = self.shape;
        Ok(vec![format!(
            "{} -> {} channels, kernel {} dilation {} padding {}+{}: {} -> {}{}{}",
            s.c_in,
            s.c_out,
            s.kernel,
            s.dilation,
            s.pad_before,
            s.pad_after,
            s.in_len,
            self.out_len,
            if self.relu { ", relu" } else { "" },
            if self.residual { ", residual" } else { "" },
        )])
    }

    tract_onnx::tract_core::op_as_typed_op!();
}

impl EvalOp for DirectConv1d {
    tract_onnx::tract_core::op_out_of_plan!();

    fn eval(&self, _ctx: &EvalContext, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        let s = self.shape;
        let (x, res) = match (&inputs[..], self.residual) {
            ([x], false) => (x, None),
            ([x, r], true) => (x, Some(r)),
            _ => bail!(
                "DirectConv1d takes {} input(s), got {}",
                1 + usize::from(self.residual),
                inputs.len()
            ),
        };
        let shape = x.shape();
        let [n, c, len] = shape[..] else {
            bail!("DirectConv1d takes a rank-3 input, got {shape:?}");
        };
        ensure!(
            c == s.c_in && len == s.in_len,
            "DirectConv1d planned for [N, {}, {}], got {shape:?}",
            s.c_in,
            s.in_len
        );
        let out_shape = [n, s.c_out, self.out_len];
        if let Some(r) = res {
            ensure!(
                r.shape() == out_shape,
                "DirectConv1d residual is {:?}, expected {out_shape:?}",
                r.shape()
            );
        }
        let x = x.try_as_plain_ram()?;
        let x = x.as_slice::<f32>()?;
        let res = res.map(|r| r.try_as_plain_ram()).transpose()?;
        let res = res.as_ref().map(|r| r.as_slice::<f32>()).transpose()?;
        let mut output = Tensor::zero::<f32>(&out_shape)?;
        let mut plain = output.try_as_plain_ram_mut()?;
        let out = plain.as_slice_mut::<f32>()?;
        let mut padded = vec![0.0f32; s.c_in * self.width()];
        let out_frame = s.c_out * self.out_len;
        for (f, (x, o)) in x
            .chunks_exact(s.c_in * s.in_len)
            .zip(out.chunks_exact_mut(out_frame))
            .enumerate()
        {
            let r = res.map(|r| &r[f * out_frame..(f + 1) * out_frame]);
            self.frame(x, r, &mut padded, o);
        }
        Ok(tvec!(output.into_tvalue()))
    }
}

impl TypedOp for DirectConv1d {
    fn output_facts(&self, inputs: &[&TypedFact]) -> TractResult<TVec<TypedFact>> {
        let Some(x) = inputs.first() else {
            bail!("DirectConv1d takes one input");
        };
        let Some(n) = x.shape.iter().next() else {
            bail!("DirectConv1d takes a rank-3 input, got a scalar");
        };
        Ok(tvec!(f32::fact([
            n.clone(),
            self.shape.c_out.into(),
            self.out_len.into()
        ])))
    }

    tract_onnx::tract_core::as_op!();
}

/// Whether [`DirectConv1d`] runs its vectorised fused multiply-adds on this CPU (AVX2 and FMA
/// on x86-64; always on aarch64). Elsewhere the rewrite is not made and tract's plan stays.
pub(crate) fn fast_on_this_cpu() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(target_arch = "aarch64")]
    {
        true
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        false
    }
}

/// The only node reading output 0 of node `id`, if that output is read once and is not a model
/// output.
fn sole_successor(model: &TypedModel, id: usize) -> Option<(usize, usize)> {
    let outlet = OutletId::new(id, 0);
    if model.outputs.contains(&outlet) {
        return None;
    }
    match &model.node(id).outputs.first()?.successors[..] {
        [inlet] => Some((inlet.node, inlet.slot)),
        _ => None,
    }
}

/// The const f32 values of `outlet`, if it has them.
fn konst(model: &TypedModel, outlet: OutletId) -> TractResult<Option<Vec<f32>>> {
    let fact = model.outlet_fact(outlet)?;
    let Some(k) = fact.konst.as_ref() else {
        return Ok(None);
    };
    if k.datum_type() != f32::datum_type() {
        return Ok(None);
    }
    let plain = k.try_as_plain_ram()?;
    Ok(Some(plain.as_slice::<f32>()?.to_vec()))
}

/// Replace every 1-D f32 convolution of the decluttered `model` with a constant kernel and
/// bias (channels first, kernel `[out, in, k]`, stride 1, one group, explicit padding, fixed
/// input shape) by a [`DirectConv1d`], together with the `max(·, 0)` that is its only reader,
/// and the sum that is that ReLU's only reader. Run before tract's code generation. Returns
/// how many were replaced (none where [`fast_on_this_cpu`] is false).
pub(crate) fn direct_convs(model: &mut TypedModel) -> TractResult<usize> {
    use tract_onnx::tract_core::ops::cnn::PaddingSpec;
    if !fast_on_this_cpu() {
        return Ok(0);
    }
    let candidates = super::nodes_with_op::<Conv>(model);
    let mut replaced = 0;
    for id in candidates {
        let node = model.node(id);
        let Some(conv) = node.op_as::<Conv>() else {
            continue;
        };
        let spec = &conv.pool_spec;
        let [x, w, b] = node.inputs[..] else {
            continue;
        };
        let fact = model.outlet_fact(x)?;
        let Some(&[n, c_in, in_len]) = fact.shape.as_concrete() else {
            continue;
        };
        let (PaddingSpec::Explicit(before, after)
        | PaddingSpec::ExplicitOnnxPool(before, after, _)) = &spec.padding
        else {
            continue;
        };
        if spec.rank() != 1
            || conv.q_params.is_some()
            || conv.group != 1
            || conv.kernel_fmt != KernelFormat::OIHW
            || spec.data_format != DataFormat::NCHW
            || spec.stride(0) != 1
            || fact.datum_type != f32::datum_type()
            || node.outputs.len() != 1
        {
            continue;
        }
        let (Some(kernel), Some(bias)) = (konst(model, w)?, konst(model, b)?) else {
            continue;
        };
        let shape = ConvShape {
            c_in,
            c_out: spec.output_channels,
            kernel: spec.kernel_shape[0],
            dilation: spec.dilation(0),
            pad_before: before[0],
            pad_after: after[0],
            in_len,
        };
        // The ReLU reading the convolution alone, then the sum reading the ReLU alone.
        let is_bin = |id: usize, f: fn(&TypedBinOp) -> bool| {
            model.node(id).op_as::<TypedBinOp>().is_some_and(f)
        };
        let relu = sole_successor(model, id).filter(|&(r, _)| {
            is_bin(r, |op| op.0.is::<Max>())
                && model.node(r).inputs.len() == 2
                && model.node(r).inputs.iter().any(|&i| {
                    i.node != id && {
                        matches!(konst(model, i), Ok(Some(v)) if v.iter().all(|&z| z == 0.0))
                    }
                })
        });
        let mut last = id;
        let mut inputs = tvec!(x);
        if let Some((r, _)) = relu {
            last = r;
            let add = sole_successor(model, r).filter(|&(a, _)| is_bin(a, |op| op.0.is::<Add>()));
            if let Some((a, slot)) = add {
                let other = model.node(a).inputs[1 - slot.min(1)];
                let out_fact = model.outlet_fact(OutletId::new(a, 0))?;
                let conv_fact = model.outlet_fact(OutletId::new(id, 0))?;
                if model.node(a).inputs.len() == 2
                    && model.outlet_fact(other)?.shape == conv_fact.shape
                    && out_fact.shape == conv_fact.shape
                    && model.outlet_fact(other)?.datum_type == f32::datum_type()
                {
                    last = a;
                    inputs.push(other);
                }
            }
        }
        let Some(op) = DirectConv1d::new(shape, &kernel, &bias, relu.is_some(), inputs.len() == 2)
        else {
            continue;
        };
        if model
            .outlet_fact(OutletId::new(last, 0))?
            .shape
            .as_concrete()
            != Some(&[n, op.shape.c_out, op.out_len][..])
        {
            continue;
        }
        let name = model.node(last).name.clone();
        let mut patch = TypedModelPatch::default();
        let taps = patch.taps(model, &inputs)?;
        let wire = patch.wire_node(format!("{name}.direct"), op, &taps)?[0];
        patch.shunt_outside(model, OutletId::new(last, 0), wire)?;
        patch.apply(model)?;
        replaced += 1;
    }
    Ok(replaced)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tract_onnx::tract_core::ops::cnn::{PaddingSpec, PoolSpec};
    use tract_onnx::tract_core::ops::math::{add, max};

    /// A deterministic tensor of `shape`, values in about `[-scale, scale]`.
    fn filled(shape: &[usize], seed: usize, scale: f32) -> Tensor {
        let k = shape.iter().product::<usize>();
        let values: Vec<f32> = (0..k)
            .map(|i| (((i * 7919 + seed * 104_729) % 97) as f32 / 48.0 - 1.0) * scale)
            .collect();
        Tensor::from_shape(shape, &values).unwrap()
    }

    /// What follows the convolution in the test graph.
    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Tail {
        Bias,
        Relu,
        ReluResidual,
    }

    /// A graph of one convolution of `shape` (and its tail) over `n` frames, decluttered.
    fn conv_model(n: usize, s: ConvShape, tail: Tail, scalar_bias: bool) -> TypedModel {
        let mut model = TypedModel::default();
        let x = model
            .add_source("x", f32::fact([n, s.c_in, s.in_len]))
            .unwrap();
        let w = model
            .add_const("w", filled(&[s.c_out, s.c_in, s.kernel], 3, 0.3))
            .unwrap();
        let b = if scalar_bias {
            model.add_const("b", tensor0(0.25f32)).unwrap()
        } else {
            model.add_const("b", filled(&[s.c_out], 5, 1.0)).unwrap()
        };
        let spec = PoolSpec {
            data_format: DataFormat::NCHW,
            kernel_shape: tvec!(s.kernel),
            padding: PaddingSpec::Explicit(tvec!(s.pad_before), tvec!(s.pad_after)),
            dilations: Some(tvec!(s.dilation)),
            strides: Some(tvec!(1)),
            input_channels: s.c_in,
            output_channels: s.c_out,
        };
        let conv = Conv {
            pool_spec: spec,
            kernel_fmt: KernelFormat::OIHW,
            group: 1,
            q_params: None,
        };
        let mut y = model.wire_node("conv", conv, &[x, w, b]).unwrap()[0];
        if tail != Tail::Bias {
            let zero = model
                .add_const("zero", Tensor::zero::<f32>(&[1, 1, 1]).unwrap())
                .unwrap();
            y = model.wire_node("relu", max(), &[y, zero]).unwrap()[0];
        }
        if tail == Tail::ReluResidual {
            y = model.wire_node("res", add(), &[x, y]).unwrap()[0];
        }
        model.select_output_outlets(&[y]).unwrap();
        model.into_decluttered().unwrap()
    }

    /// tract's own plan of a convolution (with a ReLU, with a residual sum; several shapes,
    /// dilations, paddings, channel counts that are not a multiple of the block, one frame and
    /// several) and the plan with `DirectConv1d` in its place give the same values: bit for
    /// bit on x86-64, within f32 rounding elsewhere.
    #[test]
    fn direct_conv_matches_tract_conv() {
        if !fast_on_this_cpu() {
            return;
        }
        let shape = |c_in, c_out, kernel, dilation, pad, in_len| ConvShape {
            c_in,
            c_out,
            kernel,
            dilation,
            pad_before: pad,
            pad_after: pad,
            in_len,
        };
        let cases = [
            (1, shape(1, 3, 3, 1, 1, 263), Tail::Bias, true),
            (1, shape(3, 16, 7, 1, 3, 263), Tail::Relu, false),
            (2, shape(16, 24, 5, 2, 4, 131), Tail::Relu, false),
            (1, shape(24, 24, 5, 8, 16, 65), Tail::ReluResidual, false),
            (3, shape(24, 24, 5, 4, 8, 65), Tail::ReluResidual, false),
            (1, shape(1, 16, 7, 2, 3, 263), Tail::Relu, false),
            (2, shape(5, 7, 3, 3, 0, 20), Tail::Relu, false),
            (1, shape(2, 6, 4, 1, 2, 9), Tail::Bias, false),
        ];
        for (n, s, tail, scalar_bias) in cases {
            let model = conv_model(n, s, tail, scalar_bias);
            let mut rewritten = model.clone();
            assert_eq!(direct_convs(&mut rewritten).unwrap(), 1, "{s:?} {tail:?}");
            let direct = rewritten
                .nodes()
                .iter()
                .filter_map(|n| n.op_as::<DirectConv1d>())
                .next()
                .unwrap();
            assert_eq!(
                (direct.relu, direct.residual),
                (tail != Tail::Bias, tail == Tail::ReluResidual)
            );
            rewritten.optimize().unwrap();
            let reference = model.into_optimized().unwrap();
            let input = filled(&[n, s.c_in, s.in_len], 1, 4.0);
            let run = |m: TypedModel| {
                m.into_runnable()
                    .unwrap()
                    .run(tvec!(input.clone().into_tvalue()))
                    .unwrap()
                    .remove(0)
            };
            let (want, got) = (run(reference), run(rewritten));
            assert_eq!(want.shape(), got.shape());
            let want = want.to_plain_array_view::<f32>().unwrap();
            let got = got.to_plain_array_view::<f32>().unwrap();
            let mut nonzero = 0;
            for (a, b) in want.iter().zip(got.iter()) {
                if cfg!(target_arch = "x86_64") {
                    assert_eq!(a.to_bits(), b.to_bits(), "{s:?}: {a} vs {b}");
                } else {
                    assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "{s:?}: {a} vs {b}");
                }
                nonzero += usize::from(*a != 0.0);
            }
            assert!(
                nonzero > want.len() / 4,
                "{s:?}: the test input exercises the sums"
            );
        }
    }

    /// A convolution whose output is read twice keeps its ReLU apart; one with a stride or
    /// several groups is left to tract.
    #[test]
    fn direct_conv_fuses_only_what_it_may() {
        if !fast_on_this_cpu() {
            return;
        }
        let s = ConvShape {
            c_in: 4,
            c_out: 8,
            kernel: 3,
            dilation: 1,
            pad_before: 1,
            pad_after: 1,
            in_len: 30,
        };
        let mut model = conv_model(1, s, Tail::Relu, false);
        let conv = model.node_id_by_name("conv").unwrap();
        let extra = model
            .wire_node(
                "abs",
                tract_onnx::tract_core::ops::math::abs(),
                &[OutletId::new(conv, 0)],
            )
            .unwrap()[0];
        let mut outputs = model.output_outlets().unwrap().to_vec();
        outputs.push(extra);
        model.select_output_outlets(&outputs).unwrap();
        let mut rewritten = model.clone();
        assert_eq!(direct_convs(&mut rewritten).unwrap(), 1);
        let direct = rewritten
            .nodes()
            .iter()
            .find_map(|n| n.op_as::<DirectConv1d>())
            .unwrap();
        assert!(
            !direct.relu,
            "the ReLU stays apart when the convolution has two readers"
        );

        let mut strided = conv_model(1, s, Tail::Relu, false);
        let conv = strided.node_id_by_name("conv").unwrap();
        if let Some(op) = strided.node_mut(conv).op_as_mut::<Conv>() {
            op.pool_spec.strides = Some(tvec!(2));
        }
        assert_eq!(direct_convs(&mut strided).unwrap(), 0);
    }
}
