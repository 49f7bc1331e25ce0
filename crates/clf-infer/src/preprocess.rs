//! Strain-frame preprocessing, exactly as `docs/bundle-format.md` specifies it.
//!
//! Every function works on plain slices so the Python bindings can call the same code and get
//! bit-identical results. The order of floating-point operations is part of the contract:
//!
//! * NaN fill: `out[i] = (a + (b - a) * t) as f32` with `a`, `b` the finite neighbours widened to
//!   f64 and `t = (i - i0) as f64 / (i1 - i0) as f64`.
//! * Segment mean: the segment's values widened to f64, summed in gauge order, divided by the
//!   segment length.
//! * Normalisation: `((x as f64 - mean) / std) as f32`.
//!
//! Non-finite values (NaN, ±∞) in a window are all treated as missing gauges.

use thiserror::Error;

/// What went wrong turning a frame into model inputs.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PreprocessError {
    /// The frame has fewer gauges than the window needs.
    #[error(
        "frame has {got} gauges; the window needs {needed} (first_gauge {first_gauge} + gauge_count {gauge_count})"
    )]
    FrameTooShort {
        got: usize,
        needed: usize,
        first_gauge: usize,
        gauge_count: usize,
    },
    /// The window is empty (`gauge_count == 0`).
    #[error("the window is empty")]
    EmptyWindow,
    /// More missing gauges than `max_nan_fraction` allows.
    #[error(
        "{nan} of {total} gauges are NaN; at most {allowed} allowed (max_nan_fraction {max_nan_fraction})"
    )]
    TooManyNan {
        nan: usize,
        total: usize,
        allowed: usize,
        max_nan_fraction: f64,
    },
    /// Not a single finite gauge in the window.
    #[error("all {total} gauges of the window are NaN")]
    AllNan { total: usize },
    /// The downsample dimension is outside `1..=gauge_count`.
    #[error("downsample dimension {dim} is outside 1..={gauge_count}")]
    BadDownsampleDim { dim: usize, gauge_count: usize },
    /// Two slices that must have the same length do not.
    #[error("{what}: length {got}, expected {expected}")]
    LengthMismatch {
        what: &'static str,
        got: usize,
        expected: usize,
    },
}

/// The window `data[first_gauge .. first_gauge + gauge_count]` of a channel's measurement.
pub fn window(
    data: &[f32],
    first_gauge: usize,
    gauge_count: usize,
) -> Result<&[f32], PreprocessError> {
    let needed = first_gauge.saturating_add(gauge_count);
    data.get(first_gauge..needed)
        .ok_or(PreprocessError::FrameTooShort {
            got: data.len(),
            needed,
            first_gauge,
            gauge_count,
        })
}

/// Largest number of missing gauges `max_nan_fraction` allows in a window of `total` gauges.
pub fn allowed_nan(total: usize, max_nan_fraction: f64) -> usize {
    // Counts are far below 2^52, so the conversions are exact.
    #[allow(
        clippy::cast_precision_loss,
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss
    )]
    let allowed = (max_nan_fraction * total as f64).floor().max(0.0) as usize;
    allowed.min(total)
}

/// Linear NaN fill of `window` into `out` (same length). Returns the number of filled gauges.
///
/// Each missing gauge takes the linear interpolation, in gauge index, between the nearest finite
/// gauges on either side; missing gauges before the first or after the last finite gauge take
/// that gauge's value. More than [`allowed_nan`] missing gauges, or none finite, is an error.
pub fn fill_nan_linear_into(
    window: &[f32],
    max_nan_fraction: f64,
    out: &mut [f32],
) -> Result<usize, PreprocessError> {
    let n = window.len();
    if out.len() != n {
        return Err(PreprocessError::LengthMismatch {
            what: "fill output",
            got: out.len(),
            expected: n,
        });
    }
    if n == 0 {
        return Err(PreprocessError::EmptyWindow);
    }
    let nan = window.iter().filter(|v| !v.is_finite()).count();
    if nan == n {
        return Err(PreprocessError::AllNan { total: n });
    }
    let allowed = allowed_nan(n, max_nan_fraction);
    if nan > allowed {
        return Err(PreprocessError::TooManyNan {
            nan,
            total: n,
            allowed,
            max_nan_fraction,
        });
    }
    out.copy_from_slice(window);
    if nan == 0 {
        return Ok(0);
    }
    let mut last_finite: Option<usize> = None;
    for i in 0..n {
        if !window[i].is_finite() {
            continue;
        }
        match last_finite {
            None => out[..i].fill(window[i]),
            Some(i0) if i > i0 + 1 => {
                let a = f64::from(window[i0]);
                let b = f64::from(window[i]);
                // Gauge indices are far below 2^52: exact in f64.
                #[allow(clippy::cast_precision_loss)]
                let span = (i - i0) as f64;
                for (k, slot) in out.iter_mut().enumerate().take(i).skip(i0 + 1) {
                    #[allow(clippy::cast_precision_loss)]
                    let t = (k - i0) as f64 / span;
                    #[allow(clippy::cast_possible_truncation)]
                    let v = (a + (b - a) * t) as f32;
                    *slot = v;
                }
            }
            Some(_) => {}
        }
        last_finite = Some(i);
    }
    if let Some(i0) = last_finite {
        let v = window[i0];
        out[i0 + 1..].fill(v);
    }
    Ok(nan)
}

/// Allocating form of [`fill_nan_linear_into`]: returns the filled window and the fill count.
pub fn fill_nan_linear(
    window: &[f32],
    max_nan_fraction: f64,
) -> Result<(Vec<f32>, usize), PreprocessError> {
    let mut out = vec![0.0; window.len()];
    let nan = fill_nan_linear_into(window, max_nan_fraction, &mut out)?;
    Ok((out, nan))
}

/// Segment bounds `(start, end)` (end exclusive) of segment `k` of `dim` over `n` gauges.
pub fn segment_bounds(k: usize, n: usize, dim: usize) -> (usize, usize) {
    (k * n / dim, (k + 1) * n / dim)
}

/// Segment-mean downsample of `filled` into `out` (`out.len()` is the dimension `D`).
///
/// Segment `k` covers gauges `floor(k N / D) .. floor((k + 1) N / D)`; its feature is the sum of
/// its values in f64, in gauge order, divided by its length.
pub fn segment_mean_into(filled: &[f32], out: &mut [f64]) -> Result<(), PreprocessError> {
    let n = filled.len();
    let dim = out.len();
    if dim == 0 || dim > n {
        return Err(PreprocessError::BadDownsampleDim {
            dim,
            gauge_count: n,
        });
    }
    for (k, slot) in out.iter_mut().enumerate() {
        let (lo, hi) = segment_bounds(k, n, dim);
        let mut acc = 0.0f64;
        for &v in &filled[lo..hi] {
            acc += f64::from(v);
        }
        #[allow(clippy::cast_precision_loss)]
        let len = (hi - lo) as f64;
        *slot = acc / len;
    }
    Ok(())
}

/// Allocating form of [`segment_mean_into`].
pub fn segment_mean(filled: &[f32], dim: usize) -> Result<Vec<f64>, PreprocessError> {
    let mut out = vec![0.0; dim];
    segment_mean_into(filled, &mut out)?;
    Ok(out)
}

/// Per-gauge normalisation of the filled window for the CNN: `((x - mean) / std) as f32`.
pub fn normalise_into(
    filled: &[f32],
    mean: &[f64],
    std: &[f64],
    out: &mut [f32],
) -> Result<(), PreprocessError> {
    let n = filled.len();
    for (what, len) in [
        ("strain_mean", mean.len()),
        ("strain_std", std.len()),
        ("normalise output", out.len()),
    ] {
        if len != n {
            return Err(PreprocessError::LengthMismatch {
                what,
                got: len,
                expected: n,
            });
        }
    }
    for (((o, &x), &m), &s) in out.iter_mut().zip(filled).zip(mean).zip(std) {
        #[allow(clippy::cast_possible_truncation)]
        let v = ((f64::from(x) - m) / s) as f32;
        *o = v;
    }
    Ok(())
}

/// Allocating form of [`normalise_into`].
pub fn normalise(filled: &[f32], mean: &[f64], std: &[f64]) -> Result<Vec<f32>, PreprocessError> {
    let mut out = vec![0.0; filled.len()];
    normalise_into(filled, mean, std, &mut out)?;
    Ok(out)
}

/// Motor normalisation: `((motor_mm - mean) / std) as f32`.
pub fn normalise_motor(motor_mm: f64, mean_mm: f64, std_mm: f64) -> f32 {
    #[allow(clippy::cast_possible_truncation)]
    let v = ((motor_mm - mean_mm) / std_mm) as f32;
    v
}

/// The preprocessing parameters of a bundle (`bundle.json` → `preprocessing`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preprocessing {
    pub gauge_count: usize,
    pub gauge_pitch_mm: f64,
    pub first_gauge: usize,
    pub nan_fill: String,
    pub max_nan_fraction: f64,
    pub gb_downsample_dim: usize,
    pub strain_mean: Vec<f64>,
    pub strain_std: Vec<f64>,
    pub motor_mean_mm: f64,
    pub motor_std_mm: f64,
}

/// Reusable buffers holding one preprocessed frame.
#[derive(Debug, Clone, Default)]
pub struct Preprocessed {
    /// The window after NaN fill (µε).
    pub filled: Vec<f32>,
    /// Segment means (µε), the classifier's input.
    pub features: Vec<f64>,
    /// Normalised strain, the regressor's input.
    pub cnn_strain: Vec<f32>,
    /// Number of gauges the fill replaced.
    pub nan_filled: usize,
}

impl Preprocessing {
    /// Window, fill and downsample `data` (a whole channel's measurement) into `out`.
    /// The normalised CNN input is computed too when `with_cnn_input` is set.
    pub fn run_into(
        &self,
        data: &[f32],
        with_cnn_input: bool,
        out: &mut Preprocessed,
    ) -> Result<(), PreprocessError> {
        let win = window(data, self.first_gauge, self.gauge_count)?;
        out.filled.resize(win.len(), 0.0);
        out.nan_filled = fill_nan_linear_into(win, self.max_nan_fraction, &mut out.filled)?;
        out.features.resize(self.gb_downsample_dim, 0.0);
        segment_mean_into(&out.filled, &mut out.features)?;
        if with_cnn_input {
            self.cnn_input_into(out)?;
        }
        Ok(())
    }

    /// Compute the normalised CNN input from an already filled frame.
    pub fn cnn_input_into(&self, out: &mut Preprocessed) -> Result<(), PreprocessError> {
        out.cnn_strain.resize(out.filled.len(), 0.0);
        normalise_into(
            &out.filled,
            &self.strain_mean,
            &self.strain_std,
            &mut out.cnn_strain,
        )
    }

    /// Allocating form of [`Preprocessing::run_into`] with the CNN input.
    pub fn run(&self, data: &[f32]) -> Result<Preprocessed, PreprocessError> {
        let mut out = Preprocessed::default();
        self.run_into(data, true, &mut out)?;
        Ok(out)
    }

    /// The motor input of the regressor.
    pub fn motor_input(&self, motor_mm: f64) -> f32 {
        normalise_motor(motor_mm, self.motor_mean_mm, self.motor_std_mm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_refuses_short_frames() {
        let data = [1.0f32; 10];
        assert_eq!(window(&data, 2, 8).map(<[f32]>::len), Ok(8));
        assert_eq!(
            window(&data, 3, 8),
            Err(PreprocessError::FrameTooShort {
                got: 10,
                needed: 11,
                first_gauge: 3,
                gauge_count: 8
            })
        );
    }

    #[test]
    fn fill_interpolates_and_extends_ends() {
        let nan = f32::NAN;
        let w = [nan, 1.0, nan, nan, 4.0, nan];
        let (out, n) = fill_nan_linear(&w, 1.0).unwrap();
        assert_eq!(n, 4);
        assert_eq!(out, vec![1.0, 1.0, 2.0, 3.0, 4.0, 4.0]);
    }

    #[test]
    fn fill_treats_infinities_as_missing() {
        let w = [0.0, f32::INFINITY, 2.0];
        let (out, n) = fill_nan_linear(&w, 0.5).unwrap();
        assert_eq!((out, n), (vec![0.0, 1.0, 2.0], 1));
    }

    #[test]
    fn fill_limits() {
        let nan = f32::NAN;
        assert_eq!(
            fill_nan_linear(&[nan; 4], 1.0).unwrap_err(),
            PreprocessError::AllNan { total: 4 }
        );
        // 2 of 10 allowed at 0.2, 3 refused
        let mut w = [1.0f32; 10];
        w[0] = nan;
        w[5] = nan;
        assert!(fill_nan_linear(&w, 0.2).is_ok());
        w[7] = nan;
        assert_eq!(
            fill_nan_linear(&w, 0.2).unwrap_err(),
            PreprocessError::TooManyNan {
                nan: 3,
                total: 10,
                allowed: 2,
                max_nan_fraction: 0.2
            }
        );
        assert_eq!(
            fill_nan_linear(&[], 0.2).unwrap_err(),
            PreprocessError::EmptyWindow
        );
    }

    #[test]
    fn segment_means_cover_every_gauge_once() {
        let x: Vec<f32> = (0..263u16).map(f32::from).collect();
        let d = segment_mean(&x, 32).unwrap();
        let mut covered = 0;
        for (k, &dk) in d.iter().enumerate() {
            let (lo, hi) = segment_bounds(k, 263, 32);
            covered += hi - lo;
            let expect = (lo + hi - 1) as f64 / 2.0;
            assert!((dk - expect).abs() < 1e-12, "segment {k}");
        }
        assert_eq!(covered, 263);
        assert_eq!(
            segment_mean(&x, 0).unwrap_err(),
            PreprocessError::BadDownsampleDim {
                dim: 0,
                gauge_count: 263
            }
        );
        assert!(segment_mean(&x, 264).is_err());
        assert_eq!(segment_mean(&x, 263).unwrap()[5], 5.0);
    }

    #[test]
    fn normalise_checks_lengths() {
        let out = normalise(&[3.0, 5.0], &[1.0, 1.0], &[2.0, 4.0]).unwrap();
        assert_eq!(out, vec![1.0, 1.0]);
        assert!(matches!(
            normalise(&[3.0, 5.0], &[1.0], &[2.0, 4.0]),
            Err(PreprocessError::LengthMismatch {
                what: "strain_mean",
                ..
            })
        ));
        assert_eq!(normalise_motor(5.0, 1.0, 2.0), 2.0);
    }
}
