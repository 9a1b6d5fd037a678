//! Centreline graph: one node per centreline point, edges along each polyline and across
//! junctions, weighted by length (mm). Path length is the shortest by length (Dijkstra).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::{Branch, BranchPos, Junction};

const NONE: u32 = u32::MAX;

#[derive(Debug, Clone)]
pub(crate) struct Graph {
    /// First node id of each branch.
    offset: Vec<usize>,
    /// Branch of each node.
    node_branch: Vec<u32>,
    /// Adjacency: (neighbour, length mm).
    adj: Vec<Vec<(u32, f64)>>,
}

impl Graph {
    pub(crate) fn build(branches: &[Branch], junctions: &[Junction]) -> Self {
        let mut offset = Vec::with_capacity(branches.len());
        let mut node_branch = Vec::new();
        for (bi, b) in branches.iter().enumerate() {
            offset.push(node_branch.len());
            node_branch.extend(std::iter::repeat_n(bi as u32, b.points.len()));
        }
        let mut adj = vec![Vec::new(); node_branch.len()];
        let mut link = |a: usize, b: usize, w: f64| {
            adj[a].push((b as u32, w));
            adj[b].push((a as u32, w));
        };
        for (bi, b) in branches.iter().enumerate() {
            for s in 0..b.segments() {
                link(offset[bi] + s, offset[bi] + s + 1, b.segment_length(s));
            }
        }
        for j in junctions {
            let b = &branches[j.branch];
            let end = offset[j.branch] + if j.at_end { b.points.len() - 1 } else { 0 };
            let o = &j.onto;
            let len = branches[o.branch].segment_length(o.segment);
            link(end, offset[o.branch] + o.segment, o.t * len + j.gap_mm);
            link(
                end,
                offset[o.branch] + o.segment + 1,
                (1.0 - o.t) * len + j.gap_mm,
            );
        }
        Graph {
            offset,
            node_branch,
            adj,
        }
    }

    fn node(&self, branch: usize, point: usize) -> usize {
        self.offset[branch] + point
    }

    pub(crate) fn dijkstra(&self, branches: &[Branch], from: BranchPos) -> DistanceField {
        let n = self.node_branch.len();
        let mut dist = vec![f64::INFINITY; n];
        let mut prev = vec![NONE; n];
        let mut heap = BinaryHeap::new();
        let len = branches[from.branch].segment_length(from.segment);
        for (k, d) in [(0, from.t * len), (1, (1.0 - from.t) * len)] {
            let v = self.node(from.branch, from.segment + k);
            if d < dist[v] {
                dist[v] = d;
                heap.push(Entry(d, v as u32));
            }
        }
        while let Some(Entry(d, v)) = heap.pop() {
            let v = v as usize;
            if d > dist[v] {
                continue;
            }
            for &(w, l) in &self.adj[v] {
                let nd = d + l;
                if nd < dist[w as usize] {
                    dist[w as usize] = nd;
                    prev[w as usize] = v as u32;
                    heap.push(Entry(nd, w));
                }
            }
        }
        DistanceField {
            source: from,
            offset: self.offset.clone(),
            dist,
            prev,
        }
    }
}

/// Shortest centreline distances (mm) from one source position to every centreline point;
/// answers path-length queries to any position in O(1).
#[derive(Debug, Clone)]
pub struct DistanceField {
    source: BranchPos,
    offset: Vec<usize>,
    dist: Vec<f64>,
    prev: Vec<u32>,
}

impl DistanceField {
    /// Which end of `pos`'s segment the shortest path arrives through, and the length (mm).
    fn best_end(&self, branches: &[Branch], pos: &BranchPos) -> (f64, Option<usize>) {
        let len = branches[pos.branch].segment_length(pos.segment);
        let a = self.offset[pos.branch] + pos.segment;
        let via_a = self.dist[a] + pos.t * len;
        let via_b = self.dist[a + 1] + (1.0 - pos.t) * len;
        let mut best = if via_a <= via_b {
            (via_a, Some(a))
        } else {
            (via_b, Some(a + 1))
        };
        if pos.branch == self.source.branch && pos.segment == self.source.segment {
            let direct = (pos.t - self.source.t).abs() * len;
            if direct <= best.0 {
                best = (direct, None);
            }
        }
        best
    }

    /// Shortest path length along the centrelines from the source to `pos` (mm).
    pub fn path_length(&self, branches: &[Branch], pos: &BranchPos) -> f64 {
        self.best_end(branches, pos).0
    }

    /// Branch indices along the shortest route from the source to `pos`, in order.
    pub(crate) fn route_branches(
        &self,
        graph: &Graph,
        branches: &[Branch],
        pos: &BranchPos,
    ) -> Vec<usize> {
        let mut nodes = Vec::new();
        let (_, mut cur) = self.best_end(branches, pos);
        while let Some(v) = cur {
            nodes.push(graph.node_branch[v] as usize);
            cur = (self.prev[v] != NONE).then_some(self.prev[v] as usize);
        }
        let mut route = vec![self.source.branch];
        route.extend(nodes.into_iter().rev());
        route.push(pos.branch);
        route.dedup();
        route
    }
}

/// Min-heap entry ordered by distance.
#[derive(PartialEq)]
struct Entry(f64, u32);
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .0
            .total_cmp(&self.0)
            .then_with(|| other.1.cmp(&self.1))
    }
}
