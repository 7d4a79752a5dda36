//! The entry patterns of the paper's discrete models, for the kernels that are compiled with
//! them ([`super::masked`] for batches, the one-run kernel in [`super::columns`]): which
//! entries of [Φ Γ] are nonzero. Each was read off `model_6dof` / `model_3dof` discretized by
//! ZOH and by Tustin for every preset (the tests check that each model still maps to its
//! pattern); a model whose entries differ in any place simply runs the kernels that read them.

/// A structure of [Φ Γ]: bit j of row i is entry (i, j), the columns of Γ after those of Φ.
pub(super) struct Pattern {
    pub n: usize,
    pub m: usize,
    rows: [u16; 12],
}

impl Pattern {
    /// Whether entry (i, j) is in the pattern.
    #[inline(always)]
    pub(super) const fn has(&self, i: usize, j: usize) -> bool {
        (self.rows[i] >> j) & 1 == 1
    }
}

/// The 6DOF model with wrench inputs, discretized by ZOH or Tustin (every preset).
pub(super) const SIX_DOF_WRENCH: usize = 0;
/// The 6DOF model with rotor-force inputs, discretized by ZOH or Tustin.
pub(super) const SIX_DOF_ROTOR: usize = 1;
/// The 6DOF model's Φ alone (no inputs).
pub(super) const SIX_DOF_FREE: usize = 2;
/// The 3DOF model, discretized by ZOH or Tustin.
pub(super) const THREE_DOF: usize = 3;

const SIX_DOF_PHI: [u16; 12] = [
    0x489, 0x252, 0x024, 0x488, 0x250, 0x020, 0x240, 0x480, 0x900, 0x200, 0x400, 0x800,
];

const fn with_gamma(phi: [u16; 12], gamma: [u16; 12]) -> [u16; 12] {
    let mut rows = phi;
    let mut i = 0;
    while i < 12 {
        rows[i] |= gamma[i] << 12;
        i += 1;
    }
    rows
}

pub(super) const PATTERNS: [Pattern; 4] = [
    Pattern {
        n: 12,
        m: 4,
        rows: with_gamma(SIX_DOF_PHI, [4, 2, 1, 4, 2, 1, 2, 4, 8, 2, 4, 8]),
    },
    Pattern {
        n: 12,
        m: 4,
        rows: with_gamma(SIX_DOF_PHI, [5, 10, 15, 5, 10, 15, 10, 5, 15, 10, 5, 15]),
    },
    Pattern {
        n: 12,
        m: 0,
        rows: SIX_DOF_PHI,
    },
    Pattern {
        n: 6,
        m: 4,
        rows: [0x289, 0x152, 0x3e4, 0x288, 0x150, 0x3e0, 0, 0, 0, 0, 0, 0],
    },
];

/// Pattern `p`'s rows ORed in groups of `per_group` rows (for the one-run kernel): bit 16 g + j
/// is set when column j has an entry in some row of group g.
pub(super) const fn group_mask(p: usize, per_group: usize) -> u64 {
    let (rows, mut mask, mut i) = (&PATTERNS[p].rows, 0u64, 0);
    while i < 12 {
        mask |= (rows[i] as u64) << (16 * (i / per_group));
        i += 1;
    }
    mask
}

/// The pattern whose group mask ([`group_mask`]) is `mask`, for n states and m inputs, if any.
pub(super) fn group_pattern(n: usize, m: usize, mask: u64, per_group: usize) -> Option<usize> {
    (0..PATTERNS.len())
        .find(|&p| PATTERNS[p].n == n && PATTERNS[p].m == m && group_mask(p, per_group) == mask)
}

/// Whether `keep` (n × (n + m)) uses every entry of Φ.
pub(super) fn dense_phi(n: usize, m: usize, keep: &[bool]) -> bool {
    (0..n).all(|i| keep[i * (n + m)..i * (n + m) + n].iter().all(|&k| k))
}

/// The pattern equal to `keep` (n × (n + m)), if any.
pub(super) fn pattern(n: usize, m: usize, keep: &[bool]) -> Option<usize> {
    let w = n + m;
    PATTERNS.iter().position(|p| {
        p.n == n && p.m == m && (0..n).all(|i| (0..w).all(|j| keep[i * w + j] == p.has(i, j)))
    })
}
