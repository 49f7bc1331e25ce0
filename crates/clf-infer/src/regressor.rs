//! The CNN–FiLM force-distribution regressor, run through tract.
//!
//! The ONNX model is decoded, its interface checked against the bundle (input and output names,
//! element types, fixed shapes), then typed with fixed input facts, decluttered, rewritten where
//! the crate's `tuning` knows faster code, optimised and made runnable once. A [`CnnFilm`] keeps
//! one tract state and its two input tensors and reuses them for every frame.

use thiserror::Error;
use tract_onnx::pb;
use tract_onnx::prelude::*;

/// The region grid and the readout live with the rest of the force-distribution contract.
pub use crate::targets::{Readout, Regions};

/// Why the ONNX model was refused or a run failed.
#[derive(Debug, Error)]
pub enum RegressorError {
    /// The file is not a decodable ONNX protobuf.
    #[error("{file}: not a valid ONNX model: {message}")]
    Decode { file: String, message: String },
    /// Weights stored outside the `.onnx` file are not part of the bundle format.
    #[error("{file}: initializer `{tensor}` uses external data; export with external_data=False")]
    ExternalData { file: String, tensor: String },
    /// An input or output named in `bundle.json` is not in the graph.
    #[error("{file}: the graph has no {role} named `{name}` (it has {available:?})")]
    MissingTensor {
        file: String,
        role: &'static str,
        name: String,
        available: Vec<String>,
    },
    /// An input or output has the wrong element type or shape.
    #[error("{file}: {role} `{name}` is {found}, expected {expected}")]
    TensorMismatch {
        file: String,
        role: &'static str,
        name: String,
        expected: String,
        found: String,
    },
    /// tract could not type, optimise or plan the model.
    #[error("{file}: tract could not prepare the model: {message}")]
    Prepare { file: String, message: String },
    /// A run failed inside tract.
    #[error("regressor run failed: {0}")]
    Run(String),
    /// A run produced a non-finite force distribution.
    #[error("regressor output tau[{index}] is {value}")]
    NonFinite { index: usize, value: f32 },
    /// An input slice has the wrong length.
    #[error("regressor input `{what}` has {got} values, expected {expected}")]
    InputLength {
        what: &'static str,
        got: usize,
        expected: usize,
    },
}

/// Names and sizes the model must have.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RegressorSpec {
    pub strain_input: String,
    pub motor_input: String,
    pub output: String,
    pub gauge_count: usize,
    pub regions: usize,
}

/// ONNX element type of `float`.
const ONNX_FLOAT: i32 = 1;

fn describe(v: &pb::ValueInfoProto) -> (Option<i32>, Option<Vec<String>>) {
    use pb::tensor_shape_proto::dimension::Value as Dim;
    use pb::type_proto::Value;
    match v.r#type.as_ref().and_then(|t| t.value.as_ref()) {
        Some(Value::TensorType(t)) => {
            let dims = t.shape.as_ref().map(|s| {
                s.dim
                    .iter()
                    .map(|d| match &d.value {
                        Some(Dim::DimValue(n)) => n.to_string(),
                        Some(Dim::DimParam(p)) => p.clone(),
                        None => "?".to_string(),
                    })
                    .collect()
            });
            (Some(t.elem_type), dims)
        }
        None => (None, None),
    }
}

fn check_value(
    file: &str,
    role: &'static str,
    values: &[&pb::ValueInfoProto],
    name: &str,
    shape: &[usize],
) -> Result<usize, RegressorError> {
    let Some(pos) = values.iter().position(|v| v.name == name) else {
        return Err(RegressorError::MissingTensor {
            file: file.to_string(),
            role,
            name: name.to_string(),
            available: values.iter().map(|v| v.name.clone()).collect(),
        });
    };
    let (elem, dims) = values.get(pos).map(|v| describe(v)).unwrap_or((None, None));
    let want: Vec<String> = shape.iter().map(ToString::to_string).collect();
    let expected = format!("float32 {want:?}");
    let found = format!(
        "{} {}",
        match elem {
            Some(ONNX_FLOAT) => "float32".to_string(),
            Some(t) => format!("ONNX element type {t}"),
            None => "untyped".to_string(),
        },
        dims.as_ref()
            .map_or("with no shape".to_string(), |d| format!("{d:?}"))
    );
    if elem != Some(ONNX_FLOAT) || dims.as_deref() != Some(&want[..]) {
        return Err(RegressorError::TensorMismatch {
            file: file.to_string(),
            role,
            name: name.to_string(),
            expected,
            found,
        });
    }
    Ok(pos)
}

/// A loaded, optimised CNN–FiLM.
#[derive(Debug)]
pub struct CnnFilm {
    plan: Plan,
    gauge_count: usize,
    regions: usize,
    /// Where the model came from, to make plans for batches of frames ([`CnnFilm::batched`]).
    file: String,
    onnx: std::sync::Arc<[u8]>,
    spec: RegressorSpec,
}

/// A prepared plan: the state, its two input tensors (kept between runs and written in place)
/// and the position of the output it reads.
#[derive(Debug)]
struct Plan {
    state: TypedSimpleState,
    /// The input tensors in the model's input order. The state lets go of them when a run
    /// ends, so the next run writes into the same memory instead of allocating.
    inputs: [Arc<Tensor>; 2],
    /// Which of `inputs` is the strain window (the other is the motor position).
    strain_slot: usize,
    output_pos: usize,
    frames: usize,
}

impl Plan {
    fn new(
        state: TypedSimpleState,
        strain_pos: usize,
        output_pos: usize,
        frames: usize,
        gauge_count: usize,
    ) -> TractResult<Self> {
        let strain = Arc::new(Tensor::zero::<f32>(&[frames, 1, gauge_count])?);
        let motor = Arc::new(Tensor::zero::<f32>(&[frames, 1])?);
        let (inputs, strain_slot) = if strain_pos == 0 {
            ([strain, motor], 0)
        } else {
            ([motor, strain], 1)
        };
        Ok(Self {
            state,
            inputs,
            strain_slot,
            output_pos,
            frames,
        })
    }

    /// Write input `slot` in place through `fill` (a fresh tensor of the same shape if tract
    /// still held the old one).
    fn fill(&mut self, slot: usize, fill: impl FnOnce(&mut [f32])) -> TractResult<()> {
        let input = &mut self.inputs[slot];
        if Arc::get_mut(input).is_none() {
            *input = Arc::new(Tensor::zero::<f32>(input.shape())?);
        }
        let tensor = Arc::get_mut(input)
            .ok_or_else(|| TractError::msg(format!("input {slot} is shared")))?;
        let mut plain = tensor.try_as_plain_ram_mut()?;
        fill(plain.as_slice_mut::<f32>()?);
        Ok(())
    }

    /// Copy `strain` and `motor` into the start of the input tensors (the rest zero), run the
    /// plan and copy the first `out.len()` values of its output into `out`. The output must
    /// hold `frames × regions` values, all finite (a non-finite value is named by its region).
    fn run_into(
        &mut self,
        strain: &[f32],
        motor: &[f32],
        regions: usize,
        out: &mut [f32],
    ) -> Result<(), RegressorError> {
        let run = |e: TractError| RegressorError::Run(format!("{e:#}"));
        self.fill(self.strain_slot, |dst| copy_padded(strain, dst))
            .map_err(run)?;
        self.fill(1 - self.strain_slot, |dst| copy_padded(motor, dst))
            .map_err(run)?;
        let inputs: TVec<TValue> = self
            .inputs
            .iter()
            .map(|t| TValue::from_const(Arc::clone(t)))
            .collect();
        let outputs = self.state.run(inputs).map_err(run)?;
        let tau = outputs
            .get(self.output_pos)
            .ok_or_else(|| RegressorError::Run(format!("no output {}", self.output_pos)))?;
        let view = tau.to_plain_array_view::<f32>().map_err(run)?;
        let expected = self.frames * regions;
        if view.len() != expected || out.len() > expected {
            return Err(RegressorError::Run(format!(
                "output has {} values, expected {expected}",
                view.len()
            )));
        }
        for (i, (o, &v)) in out.iter_mut().zip(view.iter()).enumerate() {
            if !v.is_finite() {
                return Err(RegressorError::NonFinite {
                    index: i % regions,
                    value: v,
                });
            }
            *o = v;
        }
        Ok(())
    }
}

/// `src` into the start of `dst`, the rest of `dst` zero (a short batch).
fn copy_padded(src: &[f32], dst: &mut [f32]) {
    let (head, tail) = dst.split_at_mut(src.len().min(dst.len()));
    head.copy_from_slice(&src[..head.len()]);
    tail.fill(0.0);
}

/// ONNX element type of `int64`.
const ONNX_INT64: i32 = 7;

/// Rewrites every `Reshape` whose target shape is an `int64` initializer starting with the
/// batch size the model was exported with (1) to start with -1, so that the graph takes
/// `batch` frames. `false` if a `Reshape` has a shape this cannot rewrite (computed, or a
/// `Constant` node): the batched plan is then not made.
fn free_batch_dimension(graph: &mut pb::GraphProto) -> bool {
    let shapes: Vec<String> = graph
        .node
        .iter()
        .filter(|n| n.op_type == "Reshape")
        .filter_map(|n| n.input.get(1).cloned())
        .collect();
    for name in shapes {
        let Some(init) = graph.initializer.iter_mut().find(|i| i.name == name) else {
            return false;
        };
        if init.data_type != ONNX_INT64 {
            return false;
        }
        if let Some(first) = init.int64_data.first_mut() {
            if *first == 1 {
                *first = -1;
            }
        } else if let Some(first) = init.raw_data.get_mut(..8) {
            if first == 1i64.to_le_bytes() {
                first.copy_from_slice(&(-1i64).to_le_bytes());
            }
        } else {
            return false;
        }
    }
    true
}

impl CnnFilm {
    /// Decode, check and prepare the model from the bytes of `cnn_film.onnx`.
    /// `file` names it in errors.
    pub fn from_bytes(
        file: &str,
        bytes: &[u8],
        spec: &RegressorSpec,
    ) -> Result<Self, RegressorError> {
        let plan = prepare(file, bytes, spec, 1, Tuning::Rewritten)?;
        Ok(Self {
            plan,
            gauge_count: spec.gauge_count,
            regions: spec.regions,
            file: file.to_string(),
            onnx: bytes.into(),
            spec: spec.clone(),
        })
    }

    /// A plan of the same model for `batch` frames at once (replay, offline evaluation): the
    /// batch dimension is freed in the graph ([`free_batch_dimension`]), typed as `batch`,
    /// optimised and planned once. Checked against this single-frame plan by
    /// [`crate::Cascade::enable_batches`] before it is used.
    pub fn batched(&self, batch: usize) -> Result<CnnFilmBatch, RegressorError> {
        let batch = batch.max(1);
        let plan = prepare(&self.file, &self.onnx, &self.spec, batch, Tuning::Rewritten)?;
        Ok(CnnFilmBatch {
            plan,
            gauge_count: self.gauge_count,
            regions: self.regions,
            batch,
        })
    }

    /// The same model planned by tract alone, without the crate's rewrites (the reference
    /// the benches measure the tuned plan against).
    #[doc(hidden)]
    pub fn __tract_plan(&self) -> Result<Self, RegressorError> {
        let plan = prepare(&self.file, &self.onnx, &self.spec, 1, Tuning::Tract)?;
        Ok(Self {
            plan,
            gauge_count: self.gauge_count,
            regions: self.regions,
            file: self.file.clone(),
            onnx: std::sync::Arc::clone(&self.onnx),
            spec: self.spec.clone(),
        })
    }

    /// Time of each node of the plan the cascade runs over `runs` runs on one input, summed:
    /// `(node name, op, nanoseconds)` in plan order (a per-node profile for the benches).
    #[doc(hidden)]
    pub fn __profile_nodes(
        &mut self,
        strain: &[f32],
        motor: f32,
        runs: usize,
    ) -> Result<Vec<(String, String, u128)>, RegressorError> {
        let run = |e: TractError| RegressorError::Run(format!("{e:#}"));
        let plan = &mut self.plan;
        plan.fill(plan.strain_slot, |dst| copy_padded(strain, dst))
            .map_err(run)?;
        plan.fill(1 - plan.strain_slot, |dst| copy_padded(&[motor], dst))
            .map_err(run)?;
        let nodes = plan.state.model().nodes().len();
        let mut times = vec![0u128; nodes];
        for _ in 0..runs {
            let inputs: TVec<TValue> = plan
                .inputs
                .iter()
                .map(|t| TValue::from_const(Arc::clone(t)))
                .collect();
            plan.state
                .run_plan_with_eval(inputs, |ctx, state, node, input| {
                    let t = std::time::Instant::now();
                    let out = tract_onnx::tract_core::plan::eval(ctx, state, node, input);
                    if let Some(slot) = times.get_mut(node.id) {
                        *slot += t.elapsed().as_nanos();
                    }
                    out
                })
                .map_err(run)?;
        }
        let model = plan.state.model();
        Ok(model
            .eval_order()
            .map_err(run)?
            .into_iter()
            .map(|id| {
                let n = model.node(id);
                (n.name.clone(), format!("{}", n.op.name()), times[id])
            })
            .collect())
    }

    /// Number of strain values the model takes.
    pub fn gauge_count(&self) -> usize {
        self.gauge_count
    }

    /// Number of regions of the force distribution.
    pub fn regions(&self) -> usize {
        self.regions
    }

    /// Run on a normalised strain window and normalised motor position; write `tau` into `out`.
    pub fn run_into(
        &mut self,
        strain: &[f32],
        motor: f32,
        out: &mut [f32],
    ) -> Result<(), RegressorError> {
        if strain.len() != self.gauge_count {
            return Err(RegressorError::InputLength {
                what: "strain",
                got: strain.len(),
                expected: self.gauge_count,
            });
        }
        if out.len() != self.regions {
            return Err(RegressorError::InputLength {
                what: "tau output",
                got: out.len(),
                expected: self.regions,
            });
        }
        self.plan.run_into(strain, &[motor], self.regions, out)
    }

    /// Allocating form of [`CnnFilm::run_into`].
    pub fn run(&mut self, strain: &[f32], motor: f32) -> Result<Vec<f32>, RegressorError> {
        let mut out = vec![0.0; self.regions];
        self.run_into(strain, motor, &mut out)?;
        Ok(out)
    }
}

/// Whether the plan is tract's own or rewritten by [`crate::tuning`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tuning {
    /// 1-D convolutions stated in 2-D, 1-D max pools as row pools, FiLM as a channel affine
    /// (what the cascade runs).
    Rewritten,
    /// tract's own plan (the reference the tests and benches compare with).
    Tract,
}

/// Decode, check and plan the model for `batch` frames (the file's interface is checked as
/// exported, batch 1).
fn prepare(
    file: &str,
    bytes: &[u8],
    spec: &RegressorSpec,
    batch: usize,
    tuning: Tuning,
) -> Result<Plan, RegressorError> {
    let onnx = tract_onnx::onnx().with_ignore_value_info(true);
    let mut proto =
        onnx.proto_model_for_read(&mut &bytes[..])
            .map_err(|e| RegressorError::Decode {
                file: file.to_string(),
                message: format!("{e:#}"),
            })?;
    let graph = proto.graph.as_ref().ok_or_else(|| RegressorError::Decode {
        file: file.to_string(),
        message: "no graph".to_string(),
    })?;
    for init in &graph.initializer {
        if init.data_location == Some(pb::tensor_proto::DataLocation::External as i32) {
            return Err(RegressorError::ExternalData {
                file: file.to_string(),
                tensor: init.name.clone(),
            });
        }
    }
    // Older exporters list initializers among the inputs: they are not model inputs.
    let inputs: Vec<&pb::ValueInfoProto> = graph
        .input
        .iter()
        .filter(|v| !graph.initializer.iter().any(|i| i.name == v.name))
        .collect();
    let outputs: Vec<&pb::ValueInfoProto> = graph.output.iter().collect();
    let strain_pos = check_value(
        file,
        "input",
        &inputs,
        &spec.strain_input,
        &[1, 1, spec.gauge_count],
    )?;
    let motor_pos = check_value(file, "input", &inputs, &spec.motor_input, &[1, 1])?;
    let output_pos = check_value(file, "output", &outputs, &spec.output, &[1, spec.regions])?;
    if inputs.len() != 2 {
        return Err(RegressorError::TensorMismatch {
            file: file.to_string(),
            role: "input",
            name: "<all>".to_string(),
            expected: "exactly 2 inputs".to_string(),
            found: format!("{:?}", inputs.iter().map(|v| &v.name).collect::<Vec<_>>()),
        });
    }
    let prepare = |e: TractError| RegressorError::Prepare {
        file: file.to_string(),
        message: format!("{e:#}"),
    };
    if batch > 1 && !proto.graph.as_mut().is_some_and(free_batch_dimension) {
        return Err(RegressorError::Prepare {
            file: file.to_string(),
            message: "a Reshape's target shape is not an int64 initializer: no batch plan"
                .to_string(),
        });
    }
    let parsed = onnx.parse(&proto, None).map_err(prepare)?;
    if !parsed.unresolved_inputs.is_empty() {
        return Err(RegressorError::Prepare {
            file: file.to_string(),
            message: format!("unresolved inputs {:?}", parsed.unresolved_inputs),
        });
    }
    let mut model = parsed.model;
    model = model
        .with_input_fact(
            strain_pos,
            InferenceFact::dt_shape(f32::datum_type(), tvec!(batch, 1, spec.gauge_count)),
        )
        .map_err(prepare)?
        .with_input_fact(
            motor_pos,
            InferenceFact::dt_shape(f32::datum_type(), tvec!(batch, 1)),
        )
        .map_err(prepare)?;
    let mut optimized = model.into_typed().map_err(prepare)?;
    optimized.declutter().map_err(prepare)?;
    if tuning == Tuning::Rewritten {
        crate::tuning::direct_convs(&mut optimized).map_err(prepare)?;
        crate::tuning::lift_convs(&mut optimized).map_err(prepare)?;
    }
    optimized.optimize().map_err(prepare)?;
    if tuning == Tuning::Rewritten {
        crate::tuning::replace_max_pools(&mut optimized).map_err(prepare)?;
        crate::tuning::replace_channel_affines(&mut optimized).map_err(prepare)?;
    }
    let plan = optimized.into_runnable().map_err(prepare)?;
    let out_shape: Vec<TDim> = plan
        .model()
        .output_fact(output_pos)
        .map_err(prepare)?
        .shape
        .iter()
        .cloned()
        .collect();
    if out_shape != [TDim::from(batch), TDim::from(spec.regions)] {
        return Err(RegressorError::TensorMismatch {
            file: file.to_string(),
            role: "output",
            name: spec.output.clone(),
            expected: format!("[{batch}, {}] after typing", spec.regions),
            found: format!("{out_shape:?}"),
        });
    }
    let state = plan.spawn().map_err(prepare)?;
    Plan::new(state, strain_pos, output_pos, batch, spec.gauge_count).map_err(prepare)
}

/// The CNN–FiLM planned for a batch of frames ([`CnnFilm::batched`]).
#[derive(Debug)]
pub struct CnnFilmBatch {
    plan: Plan,
    gauge_count: usize,
    regions: usize,
    batch: usize,
}

impl CnnFilmBatch {
    /// Frames per run.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Run on `n = motor.len()` frames (at most [`CnnFilmBatch::batch`]): `strain` holds their
    /// normalised windows one after the other, `out` receives their `n` force distributions
    /// one after the other. A short batch is padded with zeros (those outputs are dropped).
    pub fn run_into(
        &mut self,
        strain: &[f32],
        motor: &[f32],
        out: &mut [f32],
    ) -> Result<(), RegressorError> {
        let n = motor.len();
        if n > self.batch {
            return Err(RegressorError::InputLength {
                what: "motor (frames in the batch)",
                got: n,
                expected: self.batch,
            });
        }
        for (what, got, expected) in [
            ("strain", strain.len(), n * self.gauge_count),
            ("tau output", out.len(), n * self.regions),
        ] {
            if got != expected {
                return Err(RegressorError::InputLength {
                    what,
                    got,
                    expected,
                });
            }
        }
        self.plan.run_into(strain, motor, self.regions, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture_spec() -> RegressorSpec {
        RegressorSpec {
            strain_input: "strain".into(),
            motor_input: "motor".into(),
            output: "tau".into(),
            gauge_count: 263,
            regions: 64,
        }
    }

    /// The plan the cascade runs (convolutions in 2-D, row pools, inputs written in place; one
    /// frame, and a batch with a short last run) gives tract's own plan's force distribution
    /// within 1e-5 N.
    #[test]
    fn tuned_plan_matches_tract_plan() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/bundle/cnn_film.onnx"
        );
        tuned_matches_tract(path, 3, 1, 3);
    }

    /// The same for the `clf2` recipe's LocalNet (dilated convolutions, residual adds, FiLM,
    /// the fixed region matrix and the softmax): its two pools are row pools, its last
    /// residual add with FiLM's multiply-add (one three-step chain in tract's plan) a channel
    /// affine with a residual, and its force distribution tract's own within 1e-5 N.
    #[test]
    fn tuned_plan_matches_tract_plan_clf2() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/bundle-clf2/cnn_film.onnx"
        );
        tuned_matches_tract(path, 2, 1, 7);
    }

    /// The tuned single-frame and 4-frame plans of the model at `path` against tract's own
    /// plan on seven frames; `pools` row pools, `affines` channel affines and (where the CPU
    /// runs them) `direct` direct convolutions in the tuned plan.
    fn tuned_matches_tract(path: &str, pools: usize, affines: usize, direct: usize) {
        let bytes = std::fs::read(path).unwrap();
        let spec = fixture_spec();
        let mut reference = prepare(path, &bytes, &spec, 1, Tuning::Tract).unwrap();
        let mut single = CnnFilm::from_bytes(path, &bytes, &spec).unwrap();
        let mut batch = single.batched(4).unwrap();
        let plan = single.plan.state.model();
        assert_eq!(
            plan.nodes()
                .iter()
                .filter(|n| n.op.name() == "RowMaxPool")
                .count(),
            pools,
            "the fixture's pools are row pools"
        );
        assert_eq!(
            plan.nodes()
                .iter()
                .filter(|n| n.op.name() == "ChannelAffine")
                .count(),
            affines,
            "the fixture's channel affines (FiLM)"
        );
        assert_eq!(
            plan.nodes()
                .iter()
                .filter(|n| n.op.name() == "DirectConv1d")
                .count(),
            if crate::tuning::direct_conv_on_this_cpu() {
                direct
            } else {
                0
            },
            "the fixture's convolutions are direct convolutions"
        );
        let frames: Vec<(Vec<f32>, f32)> = (0..7usize)
            .map(|k| {
                let strain = (0..263usize)
                    .map(|i| (((i * 31 + k * 97) % 53) as f32 - 26.0) * 0.11)
                    .collect();
                (strain, k as f32 * 0.3 - 1.0)
            })
            .collect();
        let mut want = vec![0.0f32; 64];
        let mut got = vec![0.0f32; 64];
        let mut worst = 0.0f32;
        for (strain, motor) in &frames {
            reference
                .run_into(strain, &[*motor], 64, &mut want)
                .unwrap();
            single.run_into(strain, *motor, &mut got).unwrap();
            for (a, b) in want.iter().zip(&got) {
                worst = worst.max((a - b).abs());
            }
        }
        for chunk in frames.chunks(4) {
            let strain: Vec<f32> = chunk.iter().flat_map(|(s, _)| s.iter().copied()).collect();
            let motor: Vec<f32> = chunk.iter().map(|(_, m)| *m).collect();
            let mut out = vec![0.0f32; 64 * chunk.len()];
            batch.run_into(&strain, &motor, &mut out).unwrap();
            for ((strain, motor), got) in chunk.iter().zip(out.chunks(64)) {
                reference
                    .run_into(strain, &[*motor], 64, &mut want)
                    .unwrap();
                for (a, b) in want.iter().zip(got) {
                    worst = worst.max((a - b).abs());
                }
            }
        }
        assert!(worst <= 1e-5, "tuned plan differs by {worst:e} N");
    }

    #[test]
    fn garbage_is_a_decode_error() {
        let spec = RegressorSpec {
            strain_input: "strain".into(),
            motor_input: "motor".into(),
            output: "tau".into(),
            gauge_count: 263,
            regions: 64,
        };
        let err = CnnFilm::from_bytes("x.onnx", b"\x08\x07\xff\xff\xff", &spec).unwrap_err();
        assert!(matches!(err, RegressorError::Decode { .. }), "{err}");
    }
}
