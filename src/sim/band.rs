//! Symmetric positive-definite banded matrices and their in-place Cholesky solve.
//!
//! The rod's Gauss–Newton system couples each node with its neighbours up to two nodes away
//! (the bending stencil), so with 3 unknowns per node its half-bandwidth is 8 and the solve is
//! O(n · 8²): linear in the number of nodes, like BeamAdapter's block-tridiagonal solve.

/// Lower band of a symmetric n×n matrix: `a[i][k]` holds entry (i, i − k), k = 0..=bw.
#[derive(Debug, Clone)]
pub struct BandMatrix {
    n: usize,
    bw: usize,
    data: Vec<f64>,
}

impl BandMatrix {
    pub fn new(n: usize, bw: usize) -> Self {
        BandMatrix {
            n,
            bw,
            data: vec![0.0; n * (bw + 1)],
        }
    }

    pub fn size(&self) -> usize {
        self.n
    }

    /// Resizes and zeroes, reusing the allocation.
    pub fn reset(&mut self, n: usize) {
        self.n = n;
        self.data.clear();
        self.data.resize(n * (self.bw + 1), 0.0);
    }

    #[inline]
    fn idx(&self, i: usize, j: usize) -> usize {
        debug_assert!(j <= i && i - j <= self.bw);
        i * (self.bw + 1) + (i - j)
    }

    /// Adds `v` to entry (i, j) (and, by symmetry, (j, i)); entries outside the band panic in
    /// debug builds.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        let k = self.idx(i, j);
        self.data[k] += v;
    }

    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        if i - j > self.bw {
            0.0
        } else {
            self.data[self.idx(i, j)]
        }
    }

    /// Overwrites this matrix with `other` (same bandwidth), reusing the allocation.
    pub fn copy_from(&mut self, other: &BandMatrix) {
        self.n = other.n;
        self.bw = other.bw;
        self.data.clear();
        self.data.extend_from_slice(&other.data);
    }

    /// Adds `v` to every diagonal entry.
    pub fn add_diagonal(&mut self, v: &[f64]) {
        for (i, d) in v.iter().enumerate().take(self.n) {
            let k = self.idx(i, i);
            self.data[k] += d;
        }
    }

    /// Factorises in place (A = L Lᵀ). Returns false if the matrix is not positive definite.
    pub fn cholesky(&mut self) -> bool {
        let (n, bw) = (self.n, self.bw);
        for i in 0..n {
            let j0 = i.saturating_sub(bw);
            for j in j0..=i {
                let mut s = self.data[self.idx(i, j)];
                let k0 = j0.max(j.saturating_sub(bw));
                for k in k0..j {
                    s -= self.data[self.idx(i, k)] * self.data[self.idx(j, k)];
                }
                if i == j {
                    if !(s > 0.0 && s.is_finite()) {
                        return false;
                    }
                    let k = self.idx(i, i);
                    self.data[k] = s.sqrt();
                } else {
                    let k = self.idx(i, j);
                    self.data[k] = s / self.data[self.idx(j, j)];
                }
            }
        }
        true
    }

    /// Solves L Lᵀ x = b in place after [`cholesky`](Self::cholesky).
    pub fn solve_in_place(&self, b: &mut [f64]) {
        let (n, bw) = (self.n, self.bw);
        for i in 0..n {
            let mut s = b[i];
            for k in i.saturating_sub(bw)..i {
                s -= self.data[self.idx(i, k)] * b[k];
            }
            b[i] = s / self.data[self.idx(i, i)];
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for k in (i + 1)..(i + bw + 1).min(n) {
                s -= self.data[self.idx(k, i)] * b[k];
            }
            b[i] = s / self.data[self.idx(i, i)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_banded_spd_system() {
        let n = 40;
        let bw = 3;
        let mut m = BandMatrix::new(n, bw);
        for i in 0..n {
            m.add(i, i, 10.0 + i as f64 * 0.1);
            for k in 1..=bw {
                if i >= k {
                    m.add(i, i - k, 1.0 / (k as f64 + 1.0));
                }
            }
        }
        let dense: Vec<Vec<f64>> = (0..n)
            .map(|i| (0..n).map(|j| m.get(i, j)).collect())
            .collect();
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut b: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|j| dense[i][j] * x[j]).sum())
            .collect();
        assert!(m.cholesky());
        m.solve_in_place(&mut b);
        for i in 0..n {
            assert!((b[i] - x[i]).abs() < 1e-12);
        }
    }
}
