//! Centreline path length from a device tip to each target (paper: "the distance between the
//! guidewire tip and the target along the centerlines of the arteries").
//!
//! One [`DistanceField`] per target (Dijkstra from the target, once, when the environment is
//! built), so a query is one snap of the tip to the centrelines ([`Anatomy::snap`], the same
//! rule the rest of mtnav uses for path lengths) plus an O(1) look-up.
//!
//! Cost: the snap scans all centreline segments, ≈ 17 µs in kcl-mt (1,950 segments), about
//! 3 % of a control step. The lumen grid's nearest cone would be ≈ 0.25 µs but disagrees with
//! `Anatomy::snap` on ~15 % of points near junctions and overlapping vessels (up to 3 mm of
//! path length), so the exact rule is kept for consistency with evaluation and demos.

use crate::anatomy::{Anatomy, DistanceField, Vec3};

/// Distance fields of every target of every region, indexed `[region][target.index]`.
#[derive(Debug)]
pub struct PathLengths {
    fields: Vec<Vec<DistanceField>>,
}

impl PathLengths {
    pub fn new(anatomy: &Anatomy) -> Self {
        let fields = anatomy
            .regions
            .iter()
            .map(|r| {
                r.targets
                    .iter()
                    .map(|t| anatomy.distance_field(t.pos))
                    .collect()
            })
            .collect();
        PathLengths { fields }
    }

    /// The field of target `index` (within the whole region) of region `region`.
    pub fn field(&self, region: usize, index: usize) -> &DistanceField {
        &self.fields[region][index]
    }

    /// Path length (mm) from the snapped point `p` to the target.
    pub fn path_length(&self, anatomy: &Anatomy, region: usize, index: usize, p: &Vec3) -> f64 {
        let pos = anatomy.snap(p);
        self.fields[region][index].path_length(&anatomy.branches, &pos)
    }
}
