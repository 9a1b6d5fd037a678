//! Symmetric positive-definite banded matrices and their in-place Cholesky solve.
//!
//! The rod's Newton system couples each node with its neighbours up to two nodes away (the
//! bending stencil), so with 3 unknowns per node its half-bandwidth is 8 and the solve is
//! O(n · 8²): linear in the number of nodes, like BeamAdapter's block-tridiagonal solve.
//!
//! Storage: row-major lower band. Row i holds columns i − bw ..= i contiguously (entries left
//! of column 0 are zero padding), so every inner product of the factorisation and both
//! triangular solves run over contiguous slices, without index arithmetic per entry.

/// Lower band of a symmetric n×n matrix: row i stores entries (i, i − bw) ..= (i, i).
#[derive(Debug, Clone)]
pub struct BandMatrix {
    n: usize,
    bw: usize,
    data: Vec<f64>,
    /// After a factorisation: 1 / L(i, i) (the solves and the factorisation multiply by it).
    inv_diag: Vec<f64>,
}

impl BandMatrix {
    pub fn new(n: usize, bw: usize) -> Self {
        BandMatrix {
            n,
            bw,
            data: vec![0.0; n * (bw + 1)],
            inv_diag: Vec::new(),
        }
    }

    pub fn size(&self) -> usize {
        self.n
    }

    pub fn bandwidth(&self) -> usize {
        self.bw
    }

    /// Resizes and zeroes, reusing the allocation.
    pub fn reset(&mut self, n: usize) {
        self.n = n;
        self.data.clear();
        self.data.resize(n * (self.bw + 1), 0.0);
    }

    #[inline]
    fn idx(&self, i: usize, j: usize) -> usize {
        debug_assert!(j <= i && i - j <= self.bw && i < self.n);
        i * (self.bw + 1) + (j + self.bw - i)
    }

    /// Adds `v` to entry (i, j) (and, by symmetry, (j, i)); entries outside the band panic in
    /// debug builds.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, v: f64) {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        let k = self.idx(i, j);
        self.data[k] += v;
    }

    /// Adds the 3×3 block `m` at rows i0.., columns j0.. (i0 ≥ j0). For i0 = j0 (a diagonal
    /// block, symmetric) only its lower triangle is used; for i0 > j0 the whole block must lie
    /// in the band (i0 + 2 − j0 ≤ bw).
    #[inline(always)]
    pub fn add_block3(&mut self, i0: usize, j0: usize, m: &nalgebra::Matrix3<f64>) {
        debug_assert!(i0 >= j0 && i0 + 3 <= self.n);
        let w = self.bw + 1;
        let base = i0 * w + j0 + self.bw - i0;
        // Entry (i0 + r, j0 + c) sits at base + r·(w − 1) + c.
        let rows = &mut self.data[base..base + 2 * w + 1];
        if i0 == j0 {
            for r in 0..3 {
                for c in 0..=r {
                    rows[r * (w - 1) + c] += m[(r, c)];
                }
            }
        } else {
            debug_assert!(i0 + 2 - j0 <= self.bw);
            for r in 0..3 {
                let o = r * (w - 1);
                rows[o] += m[(r, 0)];
                rows[o + 1] += m[(r, 1)];
                rows[o + 2] += m[(r, 2)];
            }
        }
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
        let w = self.bw + 1;
        for (row, d) in self.data.chunks_exact_mut(w).zip(v) {
            row[w - 1] += d;
        }
    }

    /// Adds `s · v[i]` to diagonal entry i.
    pub fn add_scaled_diagonal(&mut self, s: f64, v: &[f64]) {
        let w = self.bw + 1;
        for (row, d) in self.data.chunks_exact_mut(w).zip(v) {
            row[w - 1] += s * d;
        }
    }

    /// Diagonal entry i.
    #[inline]
    pub fn diagonal(&self, i: usize) -> f64 {
        self.data[i * (self.bw + 1) + self.bw]
    }

    /// The quadratic form vᵀ A v.
    pub fn quad_form(&self, v: &[f64]) -> f64 {
        let (bw, w) = (self.bw, self.bw + 1);
        let mut s = 0.0;
        for (i, row) in self.data.chunks_exact(w).enumerate().take(self.n) {
            let k0 = i.saturating_sub(bw);
            let o0 = k0 + bw - i;
            s += v[i] * (row[bw] * v[i] + 2.0 * dot(&row[o0..bw], &v[k0..i]));
        }
        s
    }

    /// Factorises in place (A = L Lᵀ). Returns false if the matrix is not positive definite.
    pub fn cholesky(&mut self) -> bool {
        let mut data = std::mem::take(&mut self.data);
        let ok = self.factor_rows(&mut data, |_, _| {});
        self.data = data;
        ok
    }

    /// Factorises `a` + diag(`shift`) into this matrix (A + D = L Lᵀ), without modifying `a`
    /// and without a separate copy pass. Returns false if it is not positive definite.
    pub fn cholesky_shifted_from(&mut self, a: &BandMatrix, shift: &[f64]) -> bool {
        assert!(shift.len() >= a.n);
        self.n = a.n;
        self.bw = a.bw;
        let w = a.bw + 1;
        let mut data = std::mem::take(&mut self.data);
        // Every row is overwritten before it is read: no zeroing needed.
        data.resize(a.n * w, 0.0);
        let src = &a.data[..a.n * w];
        let ok = if w == 9 {
            self.factor_rows(&mut data, |i, row| {
                let dst: &mut [f64; 9] = row.try_into().unwrap();
                *dst = src[i * 9..i * 9 + 9].try_into().unwrap();
                dst[8] += shift[i];
            })
        } else {
            self.factor_rows(&mut data, |i, row| {
                row.copy_from_slice(&src[i * w..(i + 1) * w]);
                row[w - 1] += shift[i];
            })
        };
        self.data = data;
        ok
    }

    /// Row-oriented banded Cholesky: L(i, j) = (A(i, j) − Σ_k L(i, k) L(j, k)) / L(j, j), the
    /// sum over the columns both rows store. `load(i, row)` fills row i of A first (no-op for
    /// an in-place factorisation). The rod's bandwidth (8) runs a fixed-size kernel for every
    /// row past the first 8 (no bounds checks, fully unrolled).
    #[inline(always)]
    fn factor_rows(&mut self, data: &mut [f64], mut load: impl FnMut(usize, &mut [f64])) -> bool {
        let (n, bw) = (self.n, self.bw);
        let w = bw + 1;
        self.inv_diag.clear();
        self.inv_diag.resize(n, 0.0);
        let inv = &mut self.inv_diag[..];
        let data = &mut data[..n * w];
        for i in 0..n {
            load(i, &mut data[i * w..(i + 1) * w]);
            let s = if bw == 8 && i >= 8 {
                let block: &mut [f64; 81] =
                    (&mut data[(i - 8) * 9..(i + 1) * 9]).try_into().unwrap();
                let iv: &[f64; 8] = (&inv[i - 8..i]).try_into().unwrap();
                chol_row8(block, iv)
            } else {
                let (done, rest) = data.split_at_mut(i * w);
                let row_i = &mut rest[..w];
                // Columns j = i − bw + o for o = o0..bw (o0 skips the padding left of column 0).
                let o0 = bw.saturating_sub(i);
                for o in o0..bw {
                    let j = i + o - bw;
                    let row_j = &done[j * w..(j + 1) * w];
                    // Shared columns k = i − bw .. j − 1: row i offsets 0..o, row j bw − o..bw.
                    let s = row_i[o] - dot(&row_i[..o], &row_j[bw - o..bw]);
                    row_i[o] = s * inv[j];
                }
                row_i[bw] - dot(&row_i[..bw], &row_i[..bw])
            };
            if !(s > 0.0 && s.is_finite()) {
                return false;
            }
            let d = s.sqrt();
            data[i * w + bw] = d;
            inv[i] = 1.0 / d;
        }
        true
    }

    /// Solves L Lᵀ x = b in place after [`cholesky`](Self::cholesky): forward substitution by
    /// rows (dot products), back substitution by columns of Lᵀ = rows of L (axpy).
    pub fn solve_in_place(&self, b: &mut [f64]) {
        self.solve_in_place_from(b, 0);
    }

    /// [`Self::solve_in_place`] for a right-hand side that is zero before index `first`: the
    /// forward pass starts there (L⁻¹b is zero before it too), every other row does the same
    /// arithmetic, so the result is the same. For the self-contact columns of the Newton
    /// step, four nodes each (`rod::newton_step`).
    pub fn solve_in_place_from(&self, b: &mut [f64], first: usize) {
        let (n, bw) = (self.n, self.bw);
        let w = bw + 1;
        let data = &self.data[..n * w];
        let inv = &self.inv_diag[..n];
        let b = &mut b[..n];
        // Rows past the bandwidth run fixed-size kernels (bw = 8), the first rows the general
        // loop.
        let head = if bw == 8 { n.min(8) } else { n };
        debug_assert!(b[..first.min(n)].iter().all(|&v| v == 0.0));
        for i in first.min(head)..head {
            let row = &data[i * w..(i + 1) * w];
            let k0 = i.saturating_sub(bw);
            let o0 = k0 + bw - i;
            b[i] = (b[i] - dot(&row[o0..bw], &b[k0..i])) * inv[i];
        }
        for i in head.max(first)..n {
            let r: &[f64; 9] = data[i * 9..i * 9 + 9].try_into().unwrap();
            let x: &[f64; 8] = b[i - 8..i].try_into().unwrap();
            b[i] = (b[i] - dot8(r, x)) * inv[i];
        }
        for i in (head..n).rev() {
            let r: &[f64; 9] = data[i * 9..i * 9 + 9].try_into().unwrap();
            let xi = b[i] * inv[i];
            b[i] = xi;
            let x: &mut [f64; 8] = (&mut b[i - 8..i]).try_into().unwrap();
            for k in 0..8 {
                x[k] -= r[k] * xi;
            }
        }
        for i in (0..head).rev() {
            let row = &data[i * w..(i + 1) * w];
            let xi = b[i] * inv[i];
            b[i] = xi;
            let k0 = i.saturating_sub(bw);
            let o0 = k0 + bw - i;
            for (bk, l) in b[k0..i].iter_mut().zip(&row[o0..bw]) {
                *bk -= l * xi;
            }
        }
    }

    /// [`Self::solve_in_place_from`] for `m` right-hand sides at once, stored interleaved:
    /// `b[i * m + j]` is row i of column j, every column zero before `first`. Each column goes
    /// through exactly the arithmetic of the single solve (bit-identical results); one pass
    /// over the factor serves all columns, and the independent columns vectorise. For the
    /// self-contact columns of the Newton step (`rod::newton_step`).
    pub fn solve_many_in_place_from(&self, b: &mut [f64], m: usize, first: usize) {
        let (n, bw) = (self.n, self.bw);
        if m == 0 || n == 0 {
            return;
        }
        let w = bw + 1;
        let data = &self.data[..n * w];
        let inv = &self.inv_diag[..n];
        let b = &mut b[..n * m];
        let head = if bw == 8 { n.min(8) } else { n };
        debug_assert!(b[..first.min(n) * m].iter().all(|&v| v == 0.0));
        for i in first.min(head)..head {
            let row = &data[i * w..(i + 1) * w];
            let k0 = i.saturating_sub(bw);
            let o0 = k0 + bw - i;
            for j in 0..m {
                // [`dot`]'s sum, in its order, over column j.
                let s: f64 = row[o0..bw]
                    .iter()
                    .zip(k0..i)
                    .map(|(l, k)| l * b[k * m + j])
                    .sum();
                b[i * m + j] = (b[i * m + j] - s) * inv[i];
            }
        }
        if n > head {
            // Rows past the bandwidth: columns in groups of four lanes (then one by one), in a
            // function compiled for the widest vectors the CPU has (IEEE-exact operations
            // only, never contracted into FMA, so every path gives the same bits).
            crate::nn::fastmath::dispatch(|| {
                let (wide, rest) = (m - m % 4, m % 4);
                for i in head.max(first)..n {
                    let r: &[f64; 9] = data[i * 9..i * 9 + 9].try_into().unwrap();
                    let rows = &mut b[(i - 8) * m..(i + 1) * m];
                    for j in (0..wide).step_by(4) {
                        forward_row8::<4>(rows, m, j, r, inv[i]);
                    }
                    for j in wide..wide + rest {
                        forward_row8::<1>(rows, m, j, r, inv[i]);
                    }
                }
                for i in (head..n).rev() {
                    let r: &[f64; 9] = data[i * 9..i * 9 + 9].try_into().unwrap();
                    let rows = &mut b[(i - 8) * m..(i + 1) * m];
                    for j in (0..wide).step_by(4) {
                        backward_row8::<4>(rows, m, j, r, inv[i]);
                    }
                    for j in wide..wide + rest {
                        backward_row8::<1>(rows, m, j, r, inv[i]);
                    }
                }
            });
        }
        for i in (0..head).rev() {
            let row = &data[i * w..(i + 1) * w];
            let k0 = i.saturating_sub(bw);
            let o0 = k0 + bw - i;
            for j in 0..m {
                let xi = b[i * m + j] * inv[i];
                b[i * m + j] = xi;
                for (k, l) in (k0..i).zip(&row[o0..bw]) {
                    b[k * m + j] -= l * xi;
                }
            }
        }
    }
}

/// Forward substitution of one kernel row (bw = 8) for the `L` interleaved columns
/// `j .. j + L`: `rows` holds rows i − 8 ..= i, `m` values each. The arithmetic of
/// [`dot8`] per column.
#[inline(always)]
fn forward_row8<const L: usize>(rows: &mut [f64], m: usize, j: usize, r: &[f64; 9], inv: f64) {
    let (mut a, mut c) = ([0.0; L], [0.0; L]);
    for k in 0..4 {
        let x0: &[f64; L] = rows[2 * k * m + j..2 * k * m + j + L].try_into().unwrap();
        let x1: &[f64; L] = rows[(2 * k + 1) * m + j..(2 * k + 1) * m + j + L]
            .try_into()
            .unwrap();
        for l in 0..L {
            a[l] += r[2 * k] * x0[l];
            c[l] += r[2 * k + 1] * x1[l];
        }
    }
    let cur: &mut [f64; L] = (&mut rows[8 * m + j..8 * m + j + L]).try_into().unwrap();
    for l in 0..L {
        cur[l] = (cur[l] - (a[l] + c[l])) * inv;
    }
}

/// Back substitution of one kernel row for the `L` interleaved columns `j .. j + L` (layout of
/// [`forward_row8`]).
#[inline(always)]
fn backward_row8<const L: usize>(rows: &mut [f64], m: usize, j: usize, r: &[f64; 9], inv: f64) {
    let cur: &mut [f64; L] = (&mut rows[8 * m + j..8 * m + j + L]).try_into().unwrap();
    let mut xi = [0.0; L];
    for l in 0..L {
        xi[l] = cur[l] * inv;
        cur[l] = xi[l];
    }
    for k in 0..8 {
        let x: &mut [f64; L] = (&mut rows[k * m + j..k * m + j + L]).try_into().unwrap();
        for l in 0..L {
            x[l] -= r[k] * xi[l];
        }
    }
}

/// Σ aᵢ bᵢ over the shorter slice.
#[inline(always)]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[inline(always)]
fn dot8(r: &[f64; 9], x: &[f64; 8]) -> f64 {
    // Two partial sums: shorter dependency chains, same result every run.
    let (mut a, mut b) = (0.0, 0.0);
    for k in 0..4 {
        a += r[2 * k] * x[2 * k];
        b += r[2 * k + 1] * x[2 * k + 1];
    }
    a + b
}

/// One row of the bandwidth-8 factorisation. `block` holds rows i − 8 ..= i (9 values each,
/// columns row − 8 ..= row), the first 8 already factorised; `inv` their 1 / L(j, j).
/// Returns A(i, i) − Σ L(i, k)², the square of the new diagonal.
#[inline(always)]
fn chol_row8(block: &mut [f64; 81], inv: &[f64; 8]) -> f64 {
    for o in 0..8 {
        // Row j = i − 8 + o shares columns i − 8 .. j − 1: row i offsets k, row j 8 − o + k.
        let mut acc = 0.0;
        for k in 0..o {
            acc += block[72 + k] * block[o * 9 + 8 - o + k];
        }
        block[72 + o] = (block[72 + o] - acc) * inv[o];
    }
    let (mut a, mut b) = (0.0, 0.0);
    for k in 0..4 {
        a += block[72 + 2 * k] * block[72 + 2 * k];
        b += block[73 + 2 * k] * block[73 + 2 * k];
    }
    block[80] - (a + b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(n: usize, bw: usize) {
        let mut m = BandMatrix::new(n, bw);
        for i in 0..n {
            m.add(i, i, 10.0 + i as f64 * 0.1);
            for k in 1..=bw {
                if i >= k {
                    m.add(i, i - k, 1.0 / (k as f64 + 1.0) + 0.01 * (i as f64).sin());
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
            assert!((b[i] - x[i]).abs() < 1e-12, "n={n} bw={bw} i={i}");
        }
    }

    #[test]
    fn solves_a_banded_spd_system() {
        check(40, 3);
        check(40, 8); // the rod's bandwidth (specialised path)
        check(5, 8); // fewer rows than the bandwidth
    }

    /// A diagonally dominant n×n band matrix of bandwidth `bw`, factorised.
    fn factored_test_matrix(n: usize, bw: usize) -> BandMatrix {
        let mut m = BandMatrix::new(n, bw);
        for i in 0..n {
            m.add(i, i, 10.0 + i as f64 * 0.1);
            for k in 1..=bw.min(i) {
                m.add(i, i - k, 1.0 / (k as f64 + 1.0) - 0.02 * (i as f64).cos());
            }
        }
        assert!(m.cholesky());
        m
    }

    /// A right-hand side zero before `first`: the shortened forward pass gives the full one's
    /// result bit for bit (general rows, kernel rows, and past the end).
    #[test]
    fn solving_from_the_first_non_zero_is_the_full_solve() {
        for (n, bw) in [(40, 8), (5, 8), (40, 3)] {
            let m = factored_test_matrix(n, bw);
            for first in [0, 3, 8, 9, 25, n] {
                let b: Vec<f64> = (0..n)
                    .map(|i| {
                        if i < first {
                            0.0
                        } else {
                            (i as f64 * 0.37).sin() - 0.2
                        }
                    })
                    .collect();
                let (mut full, mut from) = (b.clone(), b.clone());
                m.solve_in_place(&mut full);
                m.solve_in_place_from(&mut from, first);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&full), bits(&from), "n={n} bw={bw} first={first}");
            }
        }
    }

    /// Many interleaved right-hand sides give each column's single solve bit for bit.
    #[test]
    fn many_right_hand_sides_match_single_solves() {
        for (n, bw) in [(40, 8), (5, 8), (12, 8), (40, 3)] {
            let a = factored_test_matrix(n, bw);
            for (m, first) in [(1, 0), (3, 0), (5, 9), (7, 2), (4, n)] {
                // Column j is zero before first + j (the shared first is the smallest).
                let cols: Vec<Vec<f64>> = (0..m)
                    .map(|j| {
                        (0..n)
                            .map(|i| {
                                if i < first + j {
                                    0.0
                                } else {
                                    ((i * (j + 1)) as f64 * 0.37).sin() - 0.1 * j as f64
                                }
                            })
                            .collect()
                    })
                    .collect();
                let mut many = vec![0.0; n * m];
                for (j, c) in cols.iter().enumerate() {
                    for i in 0..n {
                        many[i * m + j] = c[i];
                    }
                }
                a.solve_many_in_place_from(&mut many, m, first);
                for (j, c) in cols.iter().enumerate() {
                    let mut single = c.clone();
                    a.solve_in_place_from(&mut single, (first + j).min(n));
                    for i in 0..n {
                        assert_eq!(
                            single[i].to_bits(),
                            many[i * m + j].to_bits(),
                            "n={n} bw={bw} m={m} first={first} column {j} row {i}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn shifted_factorisation_matches_in_place() {
        for n in [5, 40] {
            let mut a = BandMatrix::new(n, 8);
            for i in 0..n {
                a.add(i, i, 10.0 + i as f64 * 0.1);
                for k in 1..=8.min(i) {
                    a.add(i, i - k, 1.0 / (k as f64 + 1.0) + 0.01 * (i as f64).sin());
                }
            }
            let shift: Vec<f64> = (0..n).map(|i| 0.5 + 0.01 * i as f64).collect();
            let mut b = a.clone();
            b.add_diagonal(&shift);
            assert!(b.cholesky());
            let mut f = BandMatrix::new(0, 8);
            assert!(f.cholesky_shifted_from(&a, &shift));
            let rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).cos()).collect();
            let (mut x1, mut x2) = (rhs.clone(), rhs.clone());
            b.solve_in_place(&mut x1);
            f.solve_in_place(&mut x2);
            assert_eq!(x1, x2);
        }
    }

    #[test]
    fn block_add_matches_entry_add() {
        let m3 = nalgebra::Matrix3::from_fn(|r, c| (1 + r * 3 + c) as f64);
        let sym = m3 + m3.transpose();
        let (mut a, mut b) = (BandMatrix::new(12, 8), BandMatrix::new(12, 8));
        a.add_block3(6, 0, &m3);
        a.add_block3(3, 3, &sym);
        for r in 0..3 {
            for c in 0..3 {
                b.add(6 + r, c, m3[(r, c)]);
                if r >= c {
                    b.add(3 + r, 3 + c, sym[(r, c)]);
                }
            }
        }
        for i in 0..12 {
            for j in 0..12 {
                assert_eq!(a.get(i, j), b.get(i, j));
            }
        }
    }

    #[test]
    fn rejects_an_indefinite_matrix() {
        let mut m = BandMatrix::new(3, 8);
        m.add(0, 0, 1.0);
        m.add(1, 1, 1.0);
        m.add(2, 2, 1.0);
        m.add(1, 0, 2.0);
        assert!(!m.cholesky());
    }
}
