//! The one small linear solver the fits share (bearing-loss least squares,
//! Levenberg–Marquardt): systems of two to four unknowns, where a
//! linear-algebra crate would bring far more than it saves.
//!
//! Singular means a pivot that is not positive in magnitude (zero, or NaN
//! from a NaN input), or a solution that is not finite. Callers that can
//! say *why* a system is singular (every point at one speed) check that
//! first, so their error names the cause.

/// Solves the k×k system `a·x = b` by Gaussian elimination with partial
/// pivoting; `None` when singular.
pub fn solve(a: &[Vec<f64>], b: &[f64]) -> Option<Vec<f64>> {
    let k = b.len();
    let mut m: Vec<Vec<f64>> = a
        .iter()
        .zip(b)
        .map(|(row, &bi)| {
            let mut r = row.clone();
            r.push(bi);
            r
        })
        .collect();
    for col in 0..k {
        let pivot = (col..k).max_by(|&x, &y| m[x][col].abs().total_cmp(&m[y][col].abs()))?;
        // NaN pivots count as zero: a singular system either way.
        if m[pivot][col].abs().partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        m.swap(col, pivot);
        let (top, rest) = m.split_at_mut(col + 1);
        let pivot_row = &top[col];
        for row in rest.iter_mut() {
            let f = row[col] / pivot_row[col];
            for (x, p) in row.iter_mut().zip(pivot_row).skip(col) {
                *x -= f * p;
            }
        }
    }
    let mut x = vec![0.0; k];
    for i in (0..k).rev() {
        let s: f64 = (i + 1..k).map(|j| m[i][j] * x[j]).sum();
        x[i] = (m[i][k] - s) / m[i][i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The inverse of `a`, one solve per unit vector; `None` when singular.
pub fn invert(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let k = a.len();
    let mut cols = Vec::with_capacity(k);
    for i in 0..k {
        let mut e = vec![0.0; k];
        e[i] = 1.0;
        cols.push(solve(a, &e)?);
    }
    Some(
        (0..k)
            .map(|i| (0..k).map(|j| cols[j][i]).collect())
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_and_inverts_a_hand_worked_system() {
        // 2x + y = 5, x + 3y = 10 → x = 1, y = 3; inverse = [[3, -1], [-1, 2]] / 5.
        let a = vec![vec![2.0, 1.0], vec![1.0, 3.0]];
        let x = solve(&a, &[5.0, 10.0]).unwrap();
        assert!(
            (x[0] - 1.0).abs() < 1e-15 && (x[1] - 3.0).abs() < 1e-15,
            "{x:?}"
        );
        let inv = invert(&a).unwrap();
        for (got, want) in inv.iter().flatten().zip([0.6, -0.2, -0.2, 0.4]) {
            assert!((got - want).abs() < 1e-15, "{inv:?}");
        }
    }

    #[test]
    fn singular_and_nan_systems_are_refused() {
        assert_eq!(solve(&[vec![1.0, 2.0], vec![2.0, 4.0]], &[1.0, 2.0]), None);
        assert_eq!(
            solve(&[vec![f64::NAN, 0.0], vec![0.0, 1.0]], &[1.0, 1.0]),
            None
        );
        assert_eq!(invert(&[vec![0.0]]), None);
        // Pivoting: a zero in the corner is not singular.
        assert_eq!(
            solve(&[vec![0.0, 1.0], vec![1.0, 0.0]], &[2.0, 3.0]),
            Some(vec![3.0, 2.0])
        );
    }
}
