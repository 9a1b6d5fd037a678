//! Vessel anatomy: branches (centreline polyline + lumen radius per point, mm), the junctions
//! found from the data, the graph over them (shortest path length along the centrelines), the
//! insertion point and the named target regions (LICA / RICA) with their train/test split.
//!
//! All positions are in the simulation frame (mm): the config's `frame.remap` is applied on
//! load. The anatomy knows nothing about devices. [`check`] holds the checks every anatomy
//! passes; [`generate`] draws new patients (arch types I–III, bovine) in the same files.

pub mod check;
mod config;
mod error;
pub mod generate;
mod graph;
mod mesh_radius;
mod obj;
mod slicer;

use std::path::{Path, PathBuf};

pub use config::{AnatomyConfig, LumenConfig, RadiusSource, TargetRegionConfig};
pub use error::AnatomyError;
pub use graph::DistanceField;
pub use obj::{TriangleMesh, load_obj};
pub use slicer::{MarkupsCurve, load_markups_curve, markups_curve_json};

use crate::fluoro::Fluoro;

/// A 3D vector or point in mm.
pub type Vec3 = nalgebra::Vector3<f64>;

/// One vessel branch: a centreline polyline with a lumen radius at every point.
#[derive(Debug, Clone)]
pub struct Branch {
    /// File stem of the curve, e.g. "LCCA".
    pub name: String,
    /// Centreline points (mm, simulation frame), from the branch origin outwards.
    pub points: Vec<Vec3>,
    /// Lumen radius at each point (mm): the config's `lumen.radius` source.
    pub radii: Vec<f64>,
    /// The radius stored in the curve file (Slicer's inscribed-sphere `Radius`, mm).
    pub file_radii: Vec<f64>,
    /// Cumulative arc length at each point (mm); `arc[0] = 0`.
    pub arc: Vec<f64>,
}

impl Branch {
    /// A branch from centreline points and radii (mm); `file_radii` starts equal to `radii`.
    pub fn new(name: String, points: Vec<Vec3>, radii: Vec<f64>) -> Self {
        let mut arc = Vec::with_capacity(points.len());
        let mut s = 0.0;
        for (i, p) in points.iter().enumerate() {
            if i > 0 {
                s += (p - points[i - 1]).norm();
            }
            arc.push(s);
        }
        Branch {
            name,
            points,
            file_radii: radii.clone(),
            radii,
            arc,
        }
    }

    /// Centreline length (mm).
    pub fn length(&self) -> f64 {
        *self.arc.last().unwrap_or(&0.0)
    }

    /// Smallest and largest lumen radius (mm).
    pub fn radius_range(&self) -> (f64, f64) {
        self.radii
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &r| {
                (lo.min(r), hi.max(r))
            })
    }

    /// The segment whose lumen is nearest to `p`: (distance from `p` to the segment minus the
    /// local radius (mm; < 0 inside), segment, parameter t along it).
    pub fn nearest_lumen(&self, p: &Vec3) -> (f64, usize, f64) {
        let mut best = (f64::INFINITY, 0, 0.0);
        for s in 0..self.segments() {
            let (score, t) = self.segment_score(p, s);
            if score < best.0 {
                best = (score, s, t);
            }
        }
        best
    }

    /// Distance from `p` to segment `s` minus the radius there (mm), and the parameter t of
    /// the segment's point nearest to `p`.
    #[inline]
    fn segment_score(&self, p: &Vec3, s: usize) -> (f64, f64) {
        let (a, c) = (&self.points[s], &self.points[s + 1]);
        let t = segment_param(p, a, c);
        let q = a * (1.0 - t) + c * t;
        let r = self.radii[s] * (1.0 - t) + self.radii[s + 1] * t;
        ((p - q).norm() - r, t)
    }

    /// Number of polyline segments.
    pub fn segments(&self) -> usize {
        self.points.len() - 1
    }

    /// Length of segment `i` (mm).
    pub fn segment_length(&self, i: usize) -> f64 {
        self.arc[i + 1] - self.arc[i]
    }

    /// The position of centreline point `i` (as the start of its segment; the last point as
    /// the end of the last segment). `index` is this branch's index in the anatomy.
    pub fn point_pos(&self, index: usize, i: usize) -> BranchPos {
        let n = self.segments();
        if i < n {
            BranchPos {
                branch: index,
                segment: i,
                t: 0.0,
            }
        } else {
            BranchPos {
                branch: index,
                segment: n - 1,
                t: 1.0,
            }
        }
    }

    /// The position at arc length `s` (mm), clamped to the branch.
    pub fn at_arc(&self, index: usize, s: f64) -> BranchPos {
        let s = s.clamp(0.0, self.length());
        let seg = match self.arc.partition_point(|&a| a <= s) {
            0 => 0,
            k => (k - 1).min(self.segments() - 1),
        };
        let len = self.segment_length(seg);
        let t = if len > 0.0 {
            ((s - self.arc[seg]) / len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        BranchPos {
            branch: index,
            segment: seg,
            t,
        }
    }
}

/// A place on a centreline: branch index, segment index and fraction `t ∈ [0, 1]` along it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BranchPos {
    pub branch: usize,
    pub segment: usize,
    pub t: f64,
}

/// Where a branch end joins another branch.
#[derive(Debug, Clone)]
pub struct Junction {
    /// The branch whose end lies on `onto`.
    pub branch: usize,
    /// Which end: `false` = first point (origin), `true` = last point.
    pub at_end: bool,
    /// The nearest place on the other branch.
    pub onto: BranchPos,
    /// Distance between the end and `onto` (mm).
    pub gap_mm: f64,
}

/// Insertion point and direction of the devices (simulation frame).
#[derive(Debug, Clone)]
pub struct Insertion {
    pub point: Vec3,
    /// Unit vector.
    pub direction: Vec3,
    /// The centreline position nearest to `point`.
    pub pos: BranchPos,
}

/// Training or held-out evaluation target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Test,
}

/// One target: a centreline point of a target region.
#[derive(Debug, Clone)]
pub struct Target {
    /// Index within the region, proximal to distal (0-based).
    pub index: usize,
    pub split: Split,
    pub point: Vec3,
    pub pos: BranchPos,
}

/// A named target region (e.g. "lica") on one branch.
#[derive(Debug, Clone)]
pub struct TargetRegion {
    pub name: String,
    pub branch: usize,
    pub targets: Vec<Target>,
}

impl TargetRegion {
    /// Targets of one split, in index order.
    pub fn split(&self, split: Split) -> impl Iterator<Item = &Target> {
        self.targets.iter().filter(move |t| t.split == split)
    }
}

/// Axis-aligned 2D box in image coordinates (mm).
#[derive(Debug, Clone, Copy)]
pub struct Bounds2 {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

/// The whole vessel model.
#[derive(Debug, Clone)]
pub struct Anatomy {
    pub id: String,
    /// The TOML this anatomy was loaded from.
    pub config_path: PathBuf,
    pub config: AnatomyConfig,
    /// Sorted by name.
    pub branches: Vec<Branch>,
    pub junctions: Vec<Junction>,
    pub insertion: Insertion,
    pub regions: Vec<TargetRegion>,
    pub fluoro: Fluoro,
    /// Parent branch of each branch in the tree rooted at the insertion branch.
    pub parent: Vec<Option<usize>>,
    graph: graph::Graph,
    snap_index: SnapIndex,
}

/// Centreline segments per run of [`SnapIndex`].
const SNAP_RUN: usize = 8;

/// Bounding spheres of runs of [`SNAP_RUN`] consecutive centreline segments, so that
/// [`Anatomy::snap`] skips runs that cannot hold the nearest lumen (the scripted expert and
/// the path-length reward snap the device tips every control step).
#[derive(Debug, Clone)]
struct SnapIndex {
    /// In (branch, first segment) order.
    runs: Vec<SnapRun>,
}

#[derive(Debug, Clone)]
struct SnapRun {
    branch: usize,
    segments: std::ops::Range<usize>,
    /// A sphere holding every centreline point of the run (mm).
    centre: Vec3,
    radius: f64,
    /// The largest lumen radius of the run (mm).
    max_lumen: f64,
}

impl SnapIndex {
    fn new(branches: &[Branch]) -> Self {
        let mut runs = Vec::new();
        for (bi, b) in branches.iter().enumerate() {
            let n = b.segments();
            for first in (0..n).step_by(SNAP_RUN) {
                let segments = first..(first + SNAP_RUN).min(n);
                let pts = &b.points[segments.start..=segments.end];
                let (lo, hi) = pts
                    .iter()
                    .fold((pts[0], pts[0]), |(lo, hi), q| (lo.inf(q), hi.sup(q)));
                let centre = (lo + hi) * 0.5;
                let radius = pts.iter().map(|q| (q - centre).norm()).fold(0.0, f64::max);
                let max_lumen = b.radii[segments.start..=segments.end]
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max);
                runs.push(SnapRun {
                    branch: bi,
                    segments,
                    centre,
                    radius,
                    max_lumen,
                });
            }
        }
        SnapIndex { runs }
    }

    /// The same position as a scan of every segment of every branch in order (the first
    /// segment with the smallest score): a run is skipped only when a lower bound of its
    /// scores (distance to its sphere minus its largest radius) is not below the best so far.
    fn snap(&self, branches: &[Branch], p: &Vec3) -> BranchPos {
        // (score, branch, segment, t) of the best segment so far.
        let mut best = (f64::INFINITY, 0, 0, 0.0);
        for run in &self.runs {
            // 1 nm of margin against the bound's own rounding.
            let bound = (p - run.centre).norm() - run.radius - run.max_lumen - 1e-6;
            if bound >= best.0 {
                continue;
            }
            for s in run.segments.clone() {
                let (score, t) = branches[run.branch].segment_score(p, s);
                if score < best.0 {
                    best = (score, run.branch, s, t);
                }
            }
        }
        BranchPos {
            branch: best.1,
            segment: best.2,
            t: best.3,
        }
    }
}

impl Anatomy {
    /// Loads an anatomy from its TOML config and the data files it names.
    pub fn load(config_path: &Path) -> Result<Self, AnatomyError> {
        let config = AnatomyConfig::load(config_path)?;
        let base = config_path.parent().unwrap_or(Path::new("."));
        let dir = base.join(&config.centerlines);
        let entries = std::fs::read_dir(&dir).map_err(|source| AnatomyError::Io {
            path: dir.clone(),
            source,
        })?;
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.to_string_lossy().ends_with(".mrk.json"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(AnatomyError::Invalid {
                path: dir,
                cause: "no .mrk.json centreline curves in the directory".into(),
            });
        }
        let remap = nalgebra::Matrix3::from_fn(|r, c| config.frame.remap[r][c]);
        let mut branches = Vec::with_capacity(files.len());
        for file in &files {
            let curve = load_markups_curve(file)?;
            let name = file
                .file_name()
                .map(|n| {
                    n.to_string_lossy()
                        .trim_end_matches(".mrk.json")
                        .to_string()
                })
                .unwrap_or_default();
            let points = curve.points.iter().map(|p| remap * p).collect();
            branches.push(Branch::new(name, points, curve.radii));
        }
        if let (RadiusSource::Mesh, Some(rel)) = (config.lumen.radius, &config.mesh) {
            let mesh_path = base.join(rel);
            let mut mesh = load_obj(&mesh_path)?;
            for v in &mut mesh.vertices {
                *v = remap * *v;
            }
            let tm = mesh_radius::trimesh(&mesh, &mesh_path)?;
            for b in &mut branches {
                b.radii = mesh_radius::mesh_radii(b, &tm, config.lumen.rays);
            }
        }
        Self::from_branches(config_path, config, branches)
    }

    /// Builds the anatomy from already loaded branches (simulation frame). Used by `load` and
    /// by tests that construct synthetic vessels.
    pub fn from_branches(
        config_path: &Path,
        config: AnatomyConfig,
        mut branches: Vec<Branch>,
    ) -> Result<Self, AnatomyError> {
        branches.sort_by(|a, b| a.name.cmp(&b.name));
        let junctions = find_junctions(&branches, config.junction_tolerance_mm);
        if config.lumen.radius == RadiusSource::Mesh {
            for j in &junctions {
                let o = &j.onto;
                let ro = &branches[o.branch].radii;
                let parent_r = ro[o.segment] * (1.0 - o.t) + ro[o.segment + 1] * o.t;
                let b = &mut branches[j.branch];
                let k = if j.at_end { b.radii.len() - 1 } else { 0 };
                b.radii[k] = b.radii[k].min(parent_r);
            }
        }
        let graph = graph::Graph::build(&branches, &junctions);
        let fluoro =
            Fluoro::from_degrees(config.fluoroscopy.rot_z_deg, config.fluoroscopy.rot_x_deg);
        let point = Vec3::from(config.insertion.point_mm);
        let direction = Vec3::from(config.insertion.direction).normalize();
        let pos = snap_directed(&branches, &point, &direction);
        check_insertion_near_lumen(config_path, &branches, &point, &pos)?;
        let insertion = Insertion {
            point,
            direction,
            pos,
        };
        let parent = spanning_tree(branches.len(), &junctions, pos.branch);
        if let Some(unreached) = parent
            .iter()
            .enumerate()
            .find(|&(i, p)| p.is_none() && i != pos.branch)
            .map(|(i, _)| i)
        {
            return Err(AnatomyError::Invalid {
                path: config_path.to_path_buf(),
                cause: format!(
                    "branch `{}` is not connected to the insertion branch `{}` (no junction within {} mm)",
                    branches[unreached].name,
                    branches[pos.branch].name,
                    config.junction_tolerance_mm
                ),
            });
        }
        let mut regions = Vec::new();
        for (i, rc) in config.target_region.iter().enumerate() {
            let b = branches
                .iter()
                .position(|b| b.name == rc.branch)
                .ok_or_else(|| {
                    AnatomyError::field(
                        config_path,
                        format!("target_region[{i}].branch"),
                        format!("no branch named `{}`", rc.branch),
                    )
                })?;
            if rc.arc_end_mm > branches[b].length() {
                return Err(AnatomyError::field(
                    config_path,
                    format!("target_region[{i}].arc_end_mm"),
                    format!(
                        "{} mm is beyond the end of `{}` ({:.1} mm)",
                        rc.arc_end_mm,
                        rc.branch,
                        branches[b].length()
                    ),
                ));
            }
            let targets = (0..rc.count)
                .map(|k| {
                    let s = rc.arc_start_mm
                        + (rc.arc_end_mm - rc.arc_start_mm) * k as f64 / (rc.count - 1) as f64;
                    let pos = branches[b].at_arc(b, s);
                    Target {
                        index: k,
                        split: if k % rc.test_every == rc.test_offset {
                            Split::Test
                        } else {
                            Split::Train
                        },
                        point: position_of(&branches, &pos),
                        pos,
                    }
                })
                .collect();
            regions.push(TargetRegion {
                name: rc.name.clone(),
                branch: b,
                targets,
            });
        }
        let snap_index = SnapIndex::new(&branches);
        Ok(Anatomy {
            id: config.id.clone(),
            config_path: config_path.to_path_buf(),
            config,
            branches,
            junctions,
            insertion,
            regions,
            fluoro,
            parent,
            graph,
            snap_index,
        })
    }

    /// Branch index by name.
    pub fn branch_index(&self, name: &str) -> Option<usize> {
        self.branches.iter().position(|b| b.name == name)
    }

    /// Target region by name ("lica", "rica").
    pub fn region(&self, name: &str) -> Option<&TargetRegion> {
        self.regions.iter().find(|r| r.name == name)
    }

    /// Children of a branch in the insertion-rooted tree.
    pub fn children(&self, branch: usize) -> Vec<usize> {
        (0..self.branches.len())
            .filter(|&i| self.parent[i] == Some(branch))
            .collect()
    }

    /// Whether `branch` is `ancestor` or lies below it in the insertion-rooted tree.
    pub fn is_within(&self, mut branch: usize, ancestor: usize) -> bool {
        loop {
            if branch == ancestor {
                return true;
            }
            match self.parent[branch] {
                Some(p) => branch = p,
                None => return false,
            }
        }
    }

    /// 3D point of a centreline position (mm).
    pub fn position(&self, pos: &BranchPos) -> Vec3 {
        position_of(&self.branches, pos)
    }

    /// Lumen radius at a centreline position (mm), linearly interpolated.
    pub fn radius(&self, pos: &BranchPos) -> f64 {
        let r = &self.branches[pos.branch].radii;
        r[pos.segment] * (1.0 - pos.t) + r[pos.segment + 1] * pos.t
    }

    /// Arc length of a position along its branch (mm).
    pub fn arc(&self, pos: &BranchPos) -> f64 {
        let b = &self.branches[pos.branch];
        b.arc[pos.segment] + pos.t * b.segment_length(pos.segment)
    }

    /// The centreline position whose lumen is nearest to `p`: the segment minimising
    /// (distance to the segment − local radius), so a point inside a vessel snaps to that
    /// vessel even where a wider one runs close by.
    pub fn snap(&self, p: &Vec3) -> BranchPos {
        self.snap_index.snap(&self.branches, p)
    }

    /// Shortest distances along the centrelines from `from` to every graph node.
    pub fn distance_field(&self, from: BranchPos) -> DistanceField {
        self.graph.dijkstra(&self.branches, from)
    }

    /// Shortest centreline path length between the snapped positions of two points (mm).
    pub fn path_length(&self, a: &Vec3, b: &Vec3) -> f64 {
        let field = self.distance_field(self.snap(a));
        field.path_length(&self.branches, &self.snap(b))
    }

    /// The branches the shortest route from `from` to `to` passes, in order, with its length.
    pub fn route(&self, from: BranchPos, to: BranchPos) -> (f64, Vec<usize>) {
        let field = self.distance_field(from);
        let length = field.path_length(&self.branches, &to);
        (
            length,
            field.route_branches(&self.graph, &self.branches, &to),
        )
    }

    /// The image-plane extent of the whole tree including the lumen radii (mm).
    pub fn projected_bounds(&self) -> Bounds2 {
        let mut b = Bounds2 {
            min: [f64::INFINITY; 2],
            max: [f64::NEG_INFINITY; 2],
        };
        for br in &self.branches {
            for (p, r) in br.points.iter().zip(&br.radii) {
                let q = self.fluoro.project(p);
                for (k, qk) in q.iter().enumerate() {
                    b.min[k] = b.min[k].min(qk - r);
                    b.max[k] = b.max[k].max(qk + r);
                }
            }
        }
        b
    }

    /// The lumen surface named by the config, in the simulation frame, if there is one.
    pub fn load_mesh(&self) -> Result<Option<TriangleMesh>, AnatomyError> {
        let Some(rel) = &self.config.mesh else {
            return Ok(None);
        };
        let base = self.config_path.parent().unwrap_or(Path::new("."));
        let mut mesh = load_obj(&base.join(rel))?;
        let remap = nalgebra::Matrix3::from_fn(|r, c| self.config.frame.remap[r][c]);
        for v in &mut mesh.vertices {
            *v = remap * *v;
        }
        Ok(Some(mesh))
    }
}

fn position_of(branches: &[Branch], pos: &BranchPos) -> Vec3 {
    let p = &branches[pos.branch].points;
    p[pos.segment] * (1.0 - pos.t) + p[pos.segment + 1] * pos.t
}

/// Closest point parameter of `p` on segment `a`–`b`, clamped to [0, 1].
fn segment_param(p: &Vec3, a: &Vec3, b: &Vec3) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    if l2 <= 0.0 {
        0.0
    } else {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    }
}

/// How far outside the lumen the configured insertion point may lie (mm). The devices enter
/// on the centreline point nearest to it, so a point farther out names another place than
/// the one meant (a typo, another frame), and the simulation would start somewhere else.
pub const INSERTION_TOLERANCE_MM: f64 = 5.0;

/// `Err` naming the distance when the insertion point lies more than
/// [`INSERTION_TOLERANCE_MM`] outside the lumen (its distance to the snapped centreline point
/// minus the radius there).
fn check_insertion_near_lumen(
    config_path: &Path,
    branches: &[Branch],
    point: &Vec3,
    pos: &BranchPos,
) -> Result<(), AnatomyError> {
    let b = &branches[pos.branch];
    let r = b.radii[pos.segment] * (1.0 - pos.t) + b.radii[pos.segment + 1] * pos.t;
    let outside = (point - position_of(branches, pos)).norm() - r;
    if outside > INSERTION_TOLERANCE_MM {
        return Err(AnatomyError::field(
            config_path,
            "insertion.point_mm",
            format!(
                "{:?} lies {outside:.1} mm outside the lumen (nearest vessel: `{}`); it must be within {INSERTION_TOLERANCE_MM} mm of it",
                [point.x, point.y, point.z],
                b.name
            ),
        ));
    }
    Ok(())
}

/// The centreline position nearest to `p` (Euclidean); among positions equally near (within
/// 0.5 mm, e.g. a point where branches meet) the one whose centreline runs most parallel to
/// `direction`. Used for the insertion point, which usually sits where iliac branches meet.
fn snap_directed(branches: &[Branch], p: &Vec3, direction: &Vec3) -> BranchPos {
    let mut near: Vec<(f64, f64, BranchPos)> = Vec::new();
    for (bi, b) in branches.iter().enumerate() {
        for s in 0..b.segments() {
            let (a, c) = (&b.points[s], &b.points[s + 1]);
            let t = segment_param(p, a, c);
            let d = (p - (a * (1.0 - t) + c * t)).norm();
            let align = (c - a).normalize().dot(direction).abs();
            near.push((
                d,
                align,
                BranchPos {
                    branch: bi,
                    segment: s,
                    t,
                },
            ));
        }
    }
    let dmin = near.iter().map(|n| n.0).fold(f64::INFINITY, f64::min);
    near.into_iter()
        .filter(|n| n.0 <= dmin + 0.5)
        .max_by(|x, y| x.1.total_cmp(&y.1))
        .map(|n| n.2)
        .unwrap_or(BranchPos {
            branch: 0,
            segment: 0,
            t: 0.0,
        })
}

/// For every branch end, the nearest place on any other branch; kept when within `tol` mm.
/// Several branches often meet at one point (kcl-mt: the BCT, the LCCA and the arch at arch
/// point 21). Among places equally near (within 0.01 mm), one inside or at the far end of a
/// branch is preferred to another branch's origin, so a branch joins its parent vessel, not a
/// sibling that starts at the same point.
fn find_junctions(branches: &[Branch], tol: f64) -> Vec<Junction> {
    const TIE_MM: f64 = 0.01;
    let mut out = Vec::new();
    for (bi, b) in branches.iter().enumerate() {
        for at_end in [false, true] {
            let e = if at_end {
                b.points[b.points.len() - 1]
            } else {
                b.points[0]
            };
            let mut near: Vec<(f64, BranchPos)> = Vec::new();
            for (oi, o) in branches.iter().enumerate() {
                if oi == bi {
                    continue;
                }
                for s in 0..o.segments() {
                    let t = segment_param(&e, &o.points[s], &o.points[s + 1]);
                    let d = (e - (o.points[s] * (1.0 - t) + o.points[s + 1] * t)).norm();
                    if d <= tol {
                        near.push((
                            d,
                            BranchPos {
                                branch: oi,
                                segment: s,
                                t,
                            },
                        ));
                    }
                }
            }
            let Some(dmin) = near.iter().map(|n| n.0).min_by(f64::total_cmp) else {
                continue;
            };
            let is_origin = |p: &BranchPos| p.segment == 0 && p.t <= 1e-9;
            let best = near.iter().filter(|n| n.0 <= dmin + TIE_MM).min_by(|x, y| {
                is_origin(&x.1)
                    .cmp(&is_origin(&y.1))
                    .then(x.0.total_cmp(&y.0))
            });
            if let Some(&(gap_mm, onto)) = best {
                out.push(Junction {
                    branch: bi,
                    at_end,
                    onto,
                    gap_mm,
                });
            }
        }
    }
    out
}

/// Breadth-first tree over branch adjacency, rooted at `root`; `parent[root] = None`.
fn spanning_tree(n: usize, junctions: &[Junction], root: usize) -> Vec<Option<usize>> {
    let mut adj = vec![Vec::new(); n];
    for j in junctions {
        adj[j.branch].push(j.onto.branch);
        adj[j.onto.branch].push(j.branch);
    }
    for a in &mut adj {
        a.sort_unstable();
        a.dedup();
    }
    let mut parent = vec![None; n];
    let mut seen = vec![false; n];
    seen[root] = true;
    let mut queue = std::collections::VecDeque::from([root]);
    while let Some(b) = queue.pop_front() {
        for &c in &adj[b] {
            if !seen[c] {
                seen[c] = true;
                parent[c] = Some(b);
                queue.push_back(c);
            }
        }
    }
    parent
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn indexed_snap_equals_the_full_scan() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/anatomy/kcl-mt.toml");
        let a = Anatomy::load(&path).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let (mut inside, mut far) = (0, 0);
        for k in 0..20_000 {
            // Points scattered about the centrelines (inside and outside the lumen) and, one
            // in ten, anywhere in a box around the whole tree.
            let p = if k % 10 == 0 {
                Vec3::from_fn(|_, _| rng.random_range(-300.0..300.0))
            } else {
                let b = &a.branches[rng.random_range(0..a.branches.len())];
                let q = b.points[rng.random_range(0..b.points.len())];
                q + Vec3::from_fn(|_, _| rng.random_range(-8.0..8.0))
            };
            // The reference: every segment of every branch in order, the first smallest
            // score.
            let mut want = (f64::INFINITY, 0, 0, 0.0);
            for (bi, b) in a.branches.iter().enumerate() {
                let (score, s, t) = b.nearest_lumen(&p);
                if score < want.0 {
                    want = (score, bi, s, t);
                }
            }
            let got = a.snap(&p);
            assert_eq!(
                (want.1, want.2, want.3.to_bits()),
                (got.branch, got.segment, got.t.to_bits()),
                "{p:?}"
            );
            let (score, _) = a.branches[got.branch].segment_score(&p, got.segment);
            if score < 0.0 {
                inside += 1;
            } else if score > 20.0 {
                far += 1;
            }
        }
        // Both kinds of query were exercised.
        assert!(inside > 5_000 && far > 500, "{inside} inside, {far} far");
    }
}
