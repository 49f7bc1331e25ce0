//! A small dense Levenberg–Marquardt solver with a forward-difference Jacobian.

use nalgebra::{DMatrix, DVector};

pub(crate) struct LmResult {
    pub params: Vec<f64>,
    pub iterations: usize,
    pub converged: bool,
}

fn cost_of(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

/// Minimise Σ rᵢ(x)² starting at `x0` (finite-difference Jacobian; used by the tests of the
/// solver itself). `residuals` writes the residual vector (fixed length)
/// for a parameter vector; `fd_step` is the finite-difference step of each parameter.
#[cfg(test)]
pub(crate) fn minimise<F>(
    mut residuals: F,
    x0: Vec<f64>,
    fd_step: &[f64],
    max_iterations: usize,
) -> LmResult
where
    F: FnMut(&[f64], &mut Vec<f64>),
{
    let steps = fd_step.to_vec();
    minimise_with_jacobian(
        |x, r, jac| {
            residuals(x, r);
            if let Some(jac) = jac {
                let base = r.clone();
                let mut rp = Vec::new();
                let mut xp = x.to_vec();
                *jac = DMatrix::zeros(base.len(), x.len());
                for j in 0..x.len() {
                    let h = steps.get(j).copied().unwrap_or(1e-6);
                    xp[j] = x[j] + h;
                    residuals(&xp, &mut rp);
                    xp[j] = x[j];
                    for i in 0..base.len() {
                        jac[(i, j)] = (rp.get(i).copied().unwrap_or(0.0) - base[i]) / h;
                    }
                }
            }
        },
        x0,
        fd_step,
        max_iterations,
    )
}

/// As [`minimise`], with `eval(x, r, Some(J))` also filling the Jacobian (m × n).
/// `scale` is the typical size of a parameter step, used only for the convergence test.
pub(crate) fn minimise_with_jacobian<F>(
    mut eval: F,
    x0: Vec<f64>,
    scale: &[f64],
    max_iterations: usize,
) -> LmResult
where
    F: FnMut(&[f64], &mut Vec<f64>, Option<&mut DMatrix<f64>>),
{
    let n = x0.len();
    let mut x = x0;
    let mut r = Vec::new();
    let mut jac = DMatrix::<f64>::zeros(0, n);
    eval(&x, &mut r, Some(&mut jac));
    let mut cost = cost_of(&r);
    let mut mu = 1e-3;
    let mut rp = Vec::new();
    let mut trial = Vec::new();
    let mut converged = false;
    let mut iterations = 0;
    while iterations < max_iterations {
        iterations += 1;
        if iterations > 1 {
            eval(&x, &mut r, Some(&mut jac));
        }
        let jtj = jac.transpose() * &jac;
        let g = jac.transpose() * DVector::from_column_slice(&r);
        let mut improved = false;
        for _ in 0..30 {
            let mut a = jtj.clone();
            for j in 0..n {
                a[(j, j)] += mu * jtj[(j, j)].max(1e-12);
            }
            let Some(chol) = a.cholesky() else {
                mu *= 10.0;
                continue;
            };
            let delta = chol.solve(&(-&g));
            trial.clear();
            trial.extend(x.iter().zip(delta.iter()).map(|(a, b)| a + b));
            eval(&trial, &mut rp, None);
            let c = cost_of(&rp);
            if c.is_finite() && c <= cost {
                let small = delta
                    .iter()
                    .zip(scale)
                    .all(|(d, h)| d.abs() < 1e-3 * h.abs().max(1e-300));
                let rel = (cost - c) / cost.max(1e-300);
                std::mem::swap(&mut x, &mut trial);
                std::mem::swap(&mut r, &mut rp);
                cost = c;
                mu = (mu / 3.0).max(1e-9);
                improved = true;
                if small || rel < 1e-10 {
                    converged = true;
                }
                break;
            }
            mu *= 4.0;
        }
        if !improved {
            // No downhill step at any damping: a (local) minimum to working precision.
            converged = true;
        }
        if converged {
            break;
        }
    }
    LmResult {
        params: x,
        iterations,
        converged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_an_exponential() {
        // y = 2 exp(-0.3 t)
        let t: Vec<f64> = (0..20).map(|i| i as f64 * 0.5).collect();
        let y: Vec<f64> = t.iter().map(|t| 2.0 * (-0.3 * t).exp()).collect();
        let res = minimise(
            |p, r| {
                r.clear();
                r.extend(t.iter().zip(&y).map(|(t, y)| p[0] * (-p[1] * t).exp() - y));
            },
            vec![1.0, 1.0],
            &[1e-7, 1e-7],
            100,
        );
        assert!(res.converged);
        assert!((res.params[0] - 2.0).abs() < 1e-6, "{:?}", res.params);
        assert!((res.params[1] - 0.3).abs() < 1e-6);
    }
}
