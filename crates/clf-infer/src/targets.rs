//! The force-distribution contract between training and inference (`docs/bundle-format.md`),
//! implemented once: the region grid, the Gaussian targets the CNN–FiLM is trained on, and the
//! readout of a force distribution (argmax and parabola-refined location).
//!
//! `R` equal regions over `L` mm of arc length from the base; region `j` has width `w = L / R`
//! and centre `s_j = (j + 0.5) w`. The target of a frame with force `F` at arc length `s_c` is
//! `tau_j = F exp(-(s_j - s_c)^2 / (2 sigma^2))`. From a distribution `tau`: force
//! `max_j tau_j`, location `s_{j*}` (`j*` the first index of the maximum) and a refined location,
//! the vertex of the parabola through `j*` and its neighbours, its offset clamped to half a
//! region (at either end, or where the three values do not bend down, the centre itself).
//!
//! The cascade reads its estimates out with [`Regions::readout`]; the dataset table
//! ([`dataset_targets`]) and the Python package (`clf_rig.targets`, through the bindings) encode
//! and decode with the same functions, so training and inference cannot drift apart. Every value
//! is computed in `f64` in the order written above.

use thiserror::Error;

/// The region count of the paper.
pub const PAPER_REGIONS: usize = 64;
/// The manipulator length of the paper, mm.
pub const PAPER_LENGTH_MM: f64 = 170.0;

/// Why a grid, a target or a readout was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TargetsError {
    #[error("region count must be >= 1, got {0}")]
    RegionCount(usize),
    #[error("region length must be finite and > 0 mm, got {0}")]
    RegionLength(f64),
    #[error("sigma_mm must be finite and > 0, got {0}")]
    Sigma(f64),
    /// Two inputs that go together differ in length (or a buffer has the wrong size).
    #[error("{what}: {got} values, expected {expected}")]
    Length {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    #[error(
        "force_n and location_mm must be finite (select contact frames first): sample {index} has {force_n} N at {location_mm} mm"
    )]
    NonFiniteSample {
        index: usize,
        force_n: f64,
        location_mm: f64,
    },
    #[error("tau must be finite: row {row}, region {region} is {value}")]
    NonFiniteTau {
        row: usize,
        region: usize,
        value: f64,
    },
}

/// The region grid of a bundle: `count` equal regions over `length_mm` from the base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Regions {
    pub count: usize,
    pub length_mm: f64,
}

impl Default for Regions {
    /// The paper's grid: 64 regions over 170 mm.
    fn default() -> Self {
        Self {
            count: PAPER_REGIONS,
            length_mm: PAPER_LENGTH_MM,
        }
    }
}

/// Force and location read from a force distribution.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Readout {
    /// `max_j tau_j`, N.
    pub force_n: f64,
    /// Index of the maximum (first on ties).
    pub region: usize,
    /// Centre of the argmax region, mm from the base.
    pub location_mm: f64,
    /// Parabola-vertex refinement of the location, mm from the base.
    pub refined_location_mm: f64,
}

impl Regions {
    /// A checked grid (`count >= 1`, `length_mm` finite and > 0).
    pub fn new(count: usize, length_mm: f64) -> Result<Self, TargetsError> {
        if count < 1 {
            return Err(TargetsError::RegionCount(count));
        }
        if !(length_mm.is_finite() && length_mm > 0.0) {
            return Err(TargetsError::RegionLength(length_mm));
        }
        Ok(Self { count, length_mm })
    }

    /// Region width `w = L / R`, mm.
    pub fn width_mm(&self) -> f64 {
        #[allow(clippy::cast_precision_loss)]
        let n = self.count as f64;
        self.length_mm / n
    }

    /// Centre of region `j`, `s_j = (j + 0.5) w`, mm from the base.
    pub fn centre_mm(&self, j: usize) -> f64 {
        #[allow(clippy::cast_precision_loss)]
        let j = j as f64;
        (j + 0.5) * self.width_mm()
    }

    /// Every centre, base first.
    pub fn centres_mm(&self) -> Vec<f64> {
        (0..self.count).map(|j| self.centre_mm(j)).collect()
    }

    /// The Gaussian target of one frame into `out` (one value per region; a shorter or longer
    /// `out` is filled as far as it goes): `tau_j = F exp(-(s_j - s_c)^2 / (2 sigma^2))`.
    /// Unchecked: non-finite inputs give non-finite values.
    pub fn gaussian_into(&self, force_n: f64, location_mm: f64, sigma_mm: f64, out: &mut [f64]) {
        let two_s2 = 2.0 * sigma_mm * sigma_mm;
        for (j, v) in out.iter_mut().enumerate() {
            let d = self.centre_mm(j) - location_mm;
            *v = force_n * (-(d * d) / two_s2).exp();
        }
    }

    /// Gaussian targets `[n, count]` (row-major) of `n` contact frames: forces and locations
    /// must be finite and of equal length, sigma finite and > 0.
    pub fn encode(
        &self,
        force_n: &[f64],
        location_mm: &[f64],
        sigma_mm: f64,
    ) -> Result<Vec<f64>, TargetsError> {
        if location_mm.len() != force_n.len() {
            return Err(TargetsError::Length {
                what: "location_mm (one per force_n)",
                got: location_mm.len(),
                expected: force_n.len(),
            });
        }
        if !(sigma_mm.is_finite() && sigma_mm > 0.0) {
            return Err(TargetsError::Sigma(sigma_mm));
        }
        if let Some((index, (&f, &l))) = force_n
            .iter()
            .zip(location_mm)
            .enumerate()
            .find(|(_, (f, l))| !(f.is_finite() && l.is_finite()))
        {
            return Err(TargetsError::NonFiniteSample {
                index,
                force_n: f,
                location_mm: l,
            });
        }
        let r = self.count.max(1);
        let mut out = vec![0.0f64; force_n.len() * r];
        for ((row, &f), &l) in out.chunks_exact_mut(r).zip(force_n).zip(location_mm) {
            self.gaussian_into(f, l, sigma_mm, row);
        }
        Ok(out)
    }

    /// Force = max, location = centre of the argmax (first on ties), refined location = vertex
    /// of the parabola through the argmax and its neighbours, offset clamped to half a region;
    /// at the ends or with a non-negative curvature denominator the refined location is the
    /// centre. `None` for an empty distribution. NaN values are never the maximum (the
    /// regressor refuses non-finite outputs before this runs; [`Regions::decode`] refuses them).
    pub fn readout<T: Copy + Into<f64>>(&self, tau: &[T]) -> Option<Readout> {
        let (mut j, mut best) = (0usize, (*tau.first()?).into());
        for (i, &v) in tau.iter().enumerate().skip(1) {
            let v: f64 = v.into();
            if v > best {
                best = v;
                j = i;
            }
        }
        let w = self.width_mm();
        let location = self.centre_mm(j);
        let mut refined = location;
        if j > 0 && j + 1 < tau.len() {
            let a: f64 = tau[j - 1].into();
            let c: f64 = tau[j + 1].into();
            let den = a - 2.0 * best + c;
            if den < 0.0 {
                let off = w * 0.5 * (a - c) / den;
                refined = location + off.clamp(-w / 2.0, w / 2.0);
            }
        }
        Some(Readout {
            force_n: best,
            region: j,
            location_mm: location,
            refined_location_mm: refined,
        })
    }

    /// [`Regions::readout`] of each row of `tau` (`[n, count]` row-major, finite).
    pub fn decode(&self, tau: &[f64]) -> Result<Vec<Readout>, TargetsError> {
        let r = self.count.max(1);
        if !tau.len().is_multiple_of(r) {
            return Err(TargetsError::Length {
                what: "tau (a whole number of rows of `count` regions)",
                got: tau.len(),
                expected: tau.len().div_ceil(r) * r,
            });
        }
        if let Some(i) = tau.iter().position(|v| !v.is_finite()) {
            return Err(TargetsError::NonFiniteTau {
                row: i / r,
                region: i % r,
                value: tau[i],
            });
        }
        Ok(tau
            .chunks_exact(r)
            .filter_map(|row| self.readout(row))
            .collect())
    }
}

/// The target columns of a dataset table (`[n, count]` row-major, `f32` as stored): the
/// Gaussian target of each contact sample, zeros without contact, NaN for a contact sample
/// whose location is unknown (filter those out before training). `contact`, `force_n` and
/// `location_mm` are the table's columns.
pub fn dataset_targets(
    regions: &Regions,
    sigma_mm: f64,
    contact: &[bool],
    force_n: &[f64],
    location_mm: &[f64],
) -> Result<Vec<f32>, TargetsError> {
    let n = contact.len();
    for (what, len) in [
        ("force_n", force_n.len()),
        ("location_mm", location_mm.len()),
    ] {
        if len != n {
            return Err(TargetsError::Length {
                what,
                got: len,
                expected: n,
            });
        }
    }
    if !(sigma_mm.is_finite() && sigma_mm > 0.0) {
        return Err(TargetsError::Sigma(sigma_mm));
    }
    let r = regions.count.max(1);
    let mut out = vec![0.0f32; n * r];
    let mut row = vec![0.0f64; r];
    for (i, dst) in out.chunks_exact_mut(r).enumerate() {
        if !contact[i] {
            continue;
        }
        if !location_mm[i].is_finite() {
            dst.fill(f32::NAN);
            continue;
        }
        regions.gaussian_into(force_n[i], location_mm[i], sigma_mm, &mut row);
        #[allow(clippy::cast_possible_truncation)]
        dst.iter_mut().zip(&row).for_each(|(d, &v)| *d = v as f32);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: Regions = Regions {
        count: 64,
        length_mm: 170.0,
    };

    #[test]
    fn grid_matches_the_format() {
        assert_eq!(R.width_mm(), 2.65625);
        assert_eq!(R.centre_mm(0), 1.328125);
        assert_eq!(R.centres_mm()[63], 170.0 - 1.328125);
        assert_eq!(Regions::new(0, 170.0), Err(TargetsError::RegionCount(0)));
        assert!(matches!(
            Regions::new(64, f64::NAN),
            Err(TargetsError::RegionLength(_))
        ));
    }

    #[test]
    fn targets_peak_at_the_force_and_location() {
        let s_c = R.centre_mm(20);
        let tau = R.encode(&[0.05], &[s_c], 2.65).unwrap();
        assert_eq!(tau.len(), 64);
        assert_eq!(tau[20], 0.05);
        let want = 0.05 * (-(2.65625f64 * 2.65625) / (2.0 * 2.65 * 2.65)).exp();
        assert!((tau[21] - want).abs() < 1e-15);
        assert!(matches!(
            R.encode(&[0.05], &[f64::NAN], 2.65),
            Err(TargetsError::NonFiniteSample { index: 0, .. })
        ));
        assert!(matches!(
            R.encode(&[0.05], &[1.0, 2.0], 2.65),
            Err(TargetsError::Length { .. })
        ));
        assert_eq!(
            R.encode(&[0.05], &[1.0], 0.0),
            Err(TargetsError::Sigma(0.0))
        );
    }

    #[test]
    fn dataset_targets_keep_the_table_rules() {
        let t = dataset_targets(
            &R,
            2.65,
            &[true, false, true],
            &[0.05, 0.05, 0.05],
            &[100.0, 100.0, f64::NAN],
        )
        .unwrap();
        let row = |i: usize| &t[i * 64..(i + 1) * 64];
        let mut want = vec![0.0f64; 64];
        R.gaussian_into(0.05, 100.0, 2.65, &mut want);
        #[allow(clippy::cast_possible_truncation)]
        let want: Vec<f32> = want.iter().map(|&v| v as f32).collect();
        assert_eq!(row(0), &want[..]);
        assert!(row(1).iter().all(|&v| v == 0.0));
        assert!(row(2).iter().all(|v| v.is_nan()));
    }

    #[test]
    fn readout_of_a_sampled_parabola_finds_its_vertex() {
        // tau_j = 1 - (j - 10.3)^2 / 100 has its vertex at region 10.3.
        #[allow(clippy::cast_possible_truncation)]
        let tau: Vec<f32> = (0..64)
            .map(|j| (1.0 - (f64::from(j) - 10.3).powi(2) / 100.0) as f32)
            .collect();
        let r = R.readout(&tau).unwrap();
        assert_eq!(r.region, 10);
        assert!((r.location_mm - 10.5 * 170.0 / 64.0).abs() < 1e-12);
        let want = 10.8 * 170.0 / 64.0;
        assert!((r.refined_location_mm - want).abs() < 1e-5, "{r:?}");
        // The same values as f64 read out the same.
        let wide: Vec<f64> = tau.iter().map(|&v| f64::from(v)).collect();
        assert_eq!(R.readout(&wide), Some(r));
    }

    #[test]
    fn readout_edges_ties_and_flat() {
        let mut tau = vec![0.0f32; 64];
        tau[0] = 2.0;
        tau[1] = 1.0;
        let r = R.readout(&tau).unwrap();
        assert_eq!((r.region, r.refined_location_mm), (0, r.location_mm));
        let mut tau = vec![0.5f32; 64];
        tau[20] = 1.0;
        tau[40] = 1.0;
        assert_eq!(R.readout(&tau).unwrap().region, 20);
        // flat neighbourhood: denominator zero, no refinement
        let tau = vec![1.0f32; 64];
        let r = R.readout(&tau).unwrap();
        assert_eq!(r.refined_location_mm, r.location_mm);
        assert!(R.readout::<f32>(&[]).is_none());
    }

    #[test]
    fn decode_refuses_partial_rows_and_non_finite_values() {
        assert!(matches!(
            R.decode(&[0.0; 65]),
            Err(TargetsError::Length { .. })
        ));
        let mut tau = vec![0.0; 128];
        tau[64 + 3] = f64::NAN;
        assert!(matches!(
            R.decode(&tau),
            Err(TargetsError::NonFiniteTau {
                row: 1,
                region: 3,
                ..
            })
        ));
        tau[64 + 3] = 1.0;
        let rows = R.decode(&tau).unwrap();
        assert_eq!((rows.len(), rows[0].region, rows[1].region), (2, 0, 3));
    }
}
