//! Lever analysis of a planetary gear train as one linear system.
//!
//! Kinematics. Every planetary set k and every engaged friction element i is a linear constraint
//! on the shaft speeds w (rad/s, one entry per shaft): `g_k . w = 0` (see
//! [`super::planetary`]), a brake on shaft s `w_s = 0`, a clutch between shafts a and b
//! `w_a - w_b = 0`. Stacked, `K w = 0`. A drivable gear leaves exactly one degree of freedom:
//! rank(K) = n_shafts - 1, the rows of K independent, and the one null vector turning both the
//! input and the output. Speeds are reported per unit input speed, `w / w_in`.
//!
//! Statics (massless members, the static torque split of the paper's lever analysis, Sec. 3.1).
//! Each constraint row carries a reaction whose torques on the shafts are `lambda_r * row_r`, so
//! the torque balance of every shaft is
//!
//! `e_in T_in + e_out T_out + K^T lambda = 0`,
//!
//! n equations in the n - 1 reactions and the output torque `T_out` (torque the load applies to
//! the output shaft). With the kinematic conditions above, `[K^T | e_out]` is square and regular,
//! since e_out is not orthogonal to the null vector. For an element row the reaction is the
//! torque the element applies to its (first) shaft; the virtual-work form makes power balance
//! `T_in w_in + T_out w_out = 0` hold by construction, which the tests check independently.
//!
//! Source: paper Sec. 3.1 (lever analysis, N_i = T_i / T_Input); the matrix form is the
//! standard Lagrange-multiplier statement of the same lever diagrams.

use nalgebra::{DMatrix, DVector};

/// Relative tolerance on singular values (times the largest) below which a direction counts as
/// free. Tooth counts are O(10..100), so rows are well scaled and this is far above round-off.
const RANK_TOLERANCE: f64 = 1.0e-9;

/// Why a set of constraints does not define a drivable gear.
#[derive(Debug, Clone, PartialEq)]
pub enum LeverError {
    /// Fewer independent constraints than needed: more than one degree of freedom remains.
    Underdetermined {
        /// Remaining degrees of freedom (1 is a drivable gear).
        degrees_of_freedom: usize,
    },
    /// More constraints than the single degree of freedom allows: the train is locked, or a
    /// constraint is redundant so the torque split between elements is statically indeterminate.
    OverConstrained {
        /// Remaining degrees of freedom (0 means the train is locked).
        degrees_of_freedom: usize,
        /// Constraint rows given.
        rows: usize,
        /// Independent rows among them.
        rank: usize,
    },
    /// One degree of freedom remains but the input shaft cannot turn in it.
    InputHeld,
    /// The input turns but the output does not: no drive through the train.
    OutputHeld,
    /// The torque system is singular (cannot happen after the checks above unless the input is
    /// degenerate, e.g. non-finite coefficients).
    Singular,
}

/// Result of one lever analysis.
#[derive(Debug, Clone, PartialEq)]
pub struct LeverSolution {
    /// Shaft speed per unit input speed, `w_s / w_in`, one entry per shaft.
    pub speed_ratio: Vec<f64>,
    /// Reaction per constraint row per unit input torque, in row order.
    pub reaction: Vec<f64>,
    /// Torque the load applies to the output shaft per unit input torque, `T_out / T_in`.
    pub output_torque_ratio: f64,
}

/// Solves kinematics and statics for the constraint rows `rows` (each of length `n_shafts`),
/// with the input torque on shaft `input` and the load on shaft `output`.
pub fn solve(
    n_shafts: usize,
    rows: &[Vec<f64>],
    input: usize,
    output: usize,
) -> Result<LeverSolution, LeverError> {
    let m = rows.len();
    debug_assert!(rows.iter().all(|r| r.len() == n_shafts));
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(LeverError::Singular);
    }
    // Pad with zero rows to a square-or-tall matrix so that the SVD yields the full right
    // singular basis, including the null space.
    let padded = m.max(n_shafts);
    let k = DMatrix::from_fn(
        padded,
        n_shafts,
        |r, c| if r < m { rows[r][c] } else { 0.0 },
    );
    let svd = k.svd(false, true);
    let sigma = &svd.singular_values;
    let sigma_max = sigma.iter().cloned().fold(0.0_f64, f64::max);
    let tol = RANK_TOLERANCE * sigma_max.max(1.0);
    let rank = sigma.iter().filter(|&&s| s > tol).count();
    let dof = n_shafts - rank;
    if dof == 0 {
        return Err(LeverError::OverConstrained {
            degrees_of_freedom: 0,
            rows: m,
            rank,
        });
    }
    if dof > 1 {
        return Err(LeverError::Underdetermined {
            degrees_of_freedom: dof,
        });
    }
    if m > rank {
        return Err(LeverError::OverConstrained {
            degrees_of_freedom: dof,
            rows: m,
            rank,
        });
    }
    let Some(v_t) = svd.v_t.as_ref() else {
        return Err(LeverError::Singular);
    };
    // The null vector is the right singular vector of the smallest singular value.
    let (null_idx, _) =
        sigma.iter().enumerate().fold(
            (0, f64::INFINITY),
            |(bi, bs), (i, &s)| if s < bs { (i, s) } else { (bi, bs) },
        );
    let null: Vec<f64> = (0..n_shafts).map(|c| v_t[(null_idx, c)]).collect();
    let scale = null.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    // Rows are finite (checked above), so the SVD yields finite values and `<=` is exact.
    if null[input].abs() <= RANK_TOLERANCE * scale {
        return Err(LeverError::InputHeld);
    }
    let speed_ratio: Vec<f64> = null.iter().map(|v| v / null[input]).collect();
    if speed_ratio[output].abs() <= RANK_TOLERANCE * scale / null[input].abs() {
        return Err(LeverError::OutputHeld);
    }

    // Statics: [K^T | e_out] x = -e_in, x = (lambda, T_out).
    let a = DMatrix::from_fn(n_shafts, n_shafts, |r, c| {
        if c < m {
            rows[c][r]
        } else if r == output {
            1.0
        } else {
            0.0
        }
    });
    let b = DVector::from_fn(n_shafts, |r, _| if r == input { -1.0 } else { 0.0 });
    let x = a.lu().solve(&b).ok_or(LeverError::Singular)?;
    if x.iter().any(|v| !v.is_finite()) {
        return Err(LeverError::Singular);
    }
    Ok(LeverSolution {
        speed_ratio,
        reaction: x.iter().take(m).cloned().collect(),
        output_torque_ratio: x[m],
    })
}
