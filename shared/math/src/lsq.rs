//! A small dense Levenberg-Marquardt engine for problems of up to a few
//! hundred parameters whose residuals come in blocks that each touch few
//! parameters (extrinsics with nuisance robot poses, stereo calibration).
//!
//! The intrinsics bundle adjustment ([`crate::calibrate`]) has its own
//! solver with analytic Jacobians and a Schur complement because it must be
//! fast for hundreds of views; this engine trades speed for generality:
//! each block's Jacobian is taken by central differences over the block's
//! own parameters, through the problem's own update rule (so manifold
//! parameters such as poses are differentiated in their tangent space).
//! Normal equations are dense (`n x n`).
//!
//! Residuals must be whitened by the problem (divided by their standard
//! deviation), so `(J^T J)^-1` at the solution is the covariance of the
//! parameters. A robust loss ([`RobustLoss`], the same one the intrinsics
//! solver uses) is applied per block on the block's whitened residual norm
//! (IRLS), for blocks the problem marks robust: its parameter is therefore
//! in standard deviations, not pixels.

use nalgebra::{DMatrix, DVector};

use crate::loss::RobustLoss;

/// What a problem provides.
pub trait BlockProblem {
    /// The parameter state (e.g. poses and vectors).
    type State: Clone;
    /// Number of tangent-space parameters.
    fn dimension(&self) -> usize;
    /// Number of residual blocks.
    fn block_count(&self) -> usize;
    /// Tangent indices a block depends on.
    fn block_parameters(&self, block: usize) -> &[usize];
    /// Whether the robust loss applies to this block.
    fn block_is_robust(&self, _block: usize) -> bool {
        false
    }
    /// Whitened residuals of a block at a state, appended to `out`.
    /// Returns false when the block cannot be evaluated there (e.g. a point
    /// behind the camera), which rejects the state.
    fn residuals(&self, state: &Self::State, block: usize, out: &mut Vec<f64>) -> bool;
    /// `state (+) delta`, `delta` a full tangent vector.
    fn retract(&self, state: &Self::State, delta: &DVector<f64>) -> Self::State;
    /// `state (+) step * e_index`: one tangent coordinate. The default
    /// builds a full delta; problems may override for speed.
    fn retract_one(&self, state: &Self::State, index: usize, step: f64) -> Self::State {
        let mut d = DVector::zeros(self.dimension());
        d[index] = step;
        self.retract(state, &d)
    }
    /// Finite-difference step of a tangent coordinate.
    fn step(&self, _index: usize) -> f64 {
        1e-6
    }
}

/// The outcome of [`solve`].
#[derive(Debug, Clone)]
pub struct Solution<S> {
    /// The state at the minimum (the last accepted step).
    pub state: S,
    /// `(J^T W J)^-1` at the solution (whitened residuals: the covariance).
    /// `None` when the information matrix is singular.
    pub covariance: Option<DMatrix<f64>>,
    /// The information matrix `J^T W J` itself, for observability analysis.
    pub information: DMatrix<f64>,
    /// Final cost (sum of the loss over blocks).
    pub cost: f64,
    /// Number of residual components, over every block.
    pub residual_count: usize,
    /// Sum of squares of every whitened residual component (no loss applied).
    pub sum_squares: f64,
    /// Iterations run (each one linearization).
    pub iterations: usize,
    /// False when the iteration limit stopped the solve.
    pub converged: bool,
}

/// The loss of one block: `loss` where the problem marks the block robust,
/// plain least squares elsewhere.
fn block_loss<P: BlockProblem>(p: &P, block: usize, loss: RobustLoss) -> RobustLoss {
    if p.block_is_robust(block) {
        loss
    } else {
        RobustLoss::None
    }
}

fn total_cost<P: BlockProblem>(
    p: &P,
    s: &P::State,
    loss: RobustLoss,
    buf: &mut Vec<f64>,
) -> Option<(f64, f64, usize)> {
    let mut cost = 0.0;
    let mut sq_total = 0.0;
    let mut count = 0;
    for b in 0..p.block_count() {
        buf.clear();
        if !p.residuals(s, b, buf) {
            return None;
        }
        let sq: f64 = buf.iter().map(|r| r * r).sum();
        if !sq.is_finite() {
            return None;
        }
        sq_total += sq;
        count += buf.len();
        cost += block_loss(p, b, loss).cost(sq);
    }
    Some((cost, sq_total, count))
}

fn normal_equations<P: BlockProblem>(
    p: &P,
    s: &P::State,
    loss: RobustLoss,
) -> Option<(DMatrix<f64>, DVector<f64>)> {
    let n = p.dimension();
    let mut h = DMatrix::zeros(n, n);
    let mut g = DVector::zeros(n);
    let mut r0 = Vec::new();
    let mut rp = Vec::new();
    let mut rm = Vec::new();
    for b in 0..p.block_count() {
        r0.clear();
        if !p.residuals(s, b, &mut r0) {
            return None;
        }
        let params = p.block_parameters(b);
        let m = r0.len();
        let mut jac = DMatrix::zeros(m, params.len());
        for (col, &idx) in params.iter().enumerate() {
            let step = p.step(idx);
            rp.clear();
            rm.clear();
            let sp = p.retract_one(s, idx, step);
            let sm = p.retract_one(s, idx, -step);
            if !p.residuals(&sp, b, &mut rp) || !p.residuals(&sm, b, &mut rm) {
                return None;
            }
            for row in 0..m {
                jac[(row, col)] = (rp[row] - rm[row]) / (2.0 * step);
            }
        }
        let w = block_loss(p, b, loss).weight(r0.iter().map(|r| r * r).sum::<f64>());
        for (ci, &i) in params.iter().enumerate() {
            let mut gi = 0.0;
            for row in 0..m {
                gi += jac[(row, ci)] * r0[row];
            }
            // Residual r(x): the descent direction is -J^T r.
            g[i] -= w * gi;
            for (cj, &j) in params.iter().enumerate() {
                let mut hij = 0.0;
                for row in 0..m {
                    hij += jac[(row, ci)] * jac[(row, cj)];
                }
                h[(i, j)] += w * hij;
            }
        }
    }
    Some((h, g))
}

/// Symmetric inverse by eigen-decomposition with Jacobi scaling; `None` if
/// any direction has (relatively) no information.
pub fn information_inverse(h: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = h.nrows();
    let d: Vec<f64> = (0..n)
        .map(|i| {
            if h[(i, i)] > 0.0 {
                1.0 / h[(i, i)].sqrt()
            } else {
                1.0
            }
        })
        .collect();
    let scaled = DMatrix::from_fn(n, n, |i, j| h[(i, j)] * d[i] * d[j]);
    let eig = scaled.symmetric_eigen();
    let max = eig.eigenvalues.max();
    if !(max > 0.0) || eig.eigenvalues.iter().any(|&e| e <= max * 1e-14) {
        return None;
    }
    let mut inv = DMatrix::zeros(n, n);
    for k in 0..n {
        let q = eig.eigenvectors.column(k);
        inv += q * q.transpose() / eig.eigenvalues[k];
    }
    Some(DMatrix::from_fn(n, n, |i, j| inv[(i, j)] * d[i] * d[j]))
}

/// Minimize the problem from `initial` with `loss` on the robust blocks
/// (its parameter in standard deviations: the residuals are whitened).
/// `None` when the initial state has no finite cost or the normal equations
/// cannot be formed at a state (a block that cannot be evaluated).
pub fn solve<P: BlockProblem>(
    p: &P,
    initial: P::State,
    loss: RobustLoss,
    max_iterations: usize,
) -> Option<Solution<P::State>> {
    let mut buf = Vec::new();
    let mut state = initial;
    let (mut cost, _, _) = total_cost(p, &state, loss, &mut buf)?;
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < max_iterations {
        iterations += 1;
        let (h, g) = normal_equations(p, &state, loss)?;
        let mut accepted = false;
        for _ in 0..15 {
            let mut a = h.clone();
            for i in 0..a.nrows() {
                a[(i, i)] += lambda * a[(i, i)].max(1e-12);
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = chol.solve(&g);
            let cand = p.retract(&state, &delta);
            match total_cost(p, &cand, loss, &mut buf) {
                Some((c, _, _)) if c <= cost => {
                    let decrease = cost - c;
                    state = cand;
                    cost = c;
                    lambda = (lambda / 3.0).max(1e-12);
                    accepted = true;
                    if decrease <= 1e-14 * cost.max(1e-300) || delta.norm() < 1e-13 {
                        converged = true;
                    }
                    break;
                }
                _ => lambda *= 4.0,
            }
        }
        if !accepted {
            converged = true;
        }
        if converged {
            break;
        }
    }
    let (information, _) = normal_equations(p, &state, loss)?;
    let (cost, sum_squares, residual_count) = total_cost(p, &state, loss, &mut buf)?;
    Some(Solution {
        covariance: information_inverse(&information),
        information,
        state,
        cost,
        residual_count,
        sum_squares,
        iterations,
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fit y = a exp(b x) with a prior on a.
    struct Exp {
        xs: Vec<f64>,
        ys: Vec<f64>,
        sigma: f64,
    }

    impl BlockProblem for Exp {
        type State = DVector<f64>;
        fn dimension(&self) -> usize {
            2
        }
        fn block_count(&self) -> usize {
            self.xs.len()
        }
        fn block_parameters(&self, _: usize) -> &[usize] {
            &[0, 1]
        }
        fn residuals(&self, s: &DVector<f64>, b: usize, out: &mut Vec<f64>) -> bool {
            out.push((s[0] * (s[1] * self.xs[b]).exp() - self.ys[b]) / self.sigma);
            true
        }
        fn retract(&self, s: &DVector<f64>, d: &DVector<f64>) -> DVector<f64> {
            s + d
        }
    }

    #[test]
    fn fits_and_reports_the_linearized_covariance() {
        let xs: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
        let ys: Vec<f64> = xs.iter().map(|x| 2.0 * (0.7 * x).exp()).collect();
        let p = Exp {
            xs,
            ys,
            sigma: 0.01,
        };
        let sol = solve(&p, DVector::from_vec(vec![1.0, 0.1]), RobustLoss::None, 100).unwrap();
        assert!((sol.state[0] - 2.0).abs() < 1e-9 && (sol.state[1] - 0.7).abs() < 1e-9);
        let cov = sol.covariance.unwrap();
        assert!(cov[(0, 0)] > 0.0 && cov[(0, 0)].sqrt() < 0.01);
    }
}
