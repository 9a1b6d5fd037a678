//! Lumen radius per centreline point measured on the surface mesh.
//!
//! The Slicer `Radius` is the maximal inscribed sphere, which in kcl-mt's neck vessels is
//! about half of the mesh's cross-section (mesh / Slicer ≈ 1.6–2.5 in the carotids and
//! vertebrals, ≈ 1.0 in the aorta; `mtnav anatomy` prints the resulting agreement). The
//! simulation's wall must match the mesh the paper's SOFA scene collided with, so each point's
//! radius is the median distance to the mesh along `rays` rays in the plane perpendicular to
//! the centreline (parry's BVH ray cast). The median ignores rays that escape into side
//! branches or open vessel ends. Where fewer than half the rays hit within
//! 3 × Slicer radius + 5 mm (open ends, mesh gaps) the Slicer radius is kept. The Slicer
//! radius is a lower bound (the inscribed sphere lies inside the lumen by construction; rays
//! near a bifurcation can hit the carina), so the result is clamped to 1–3 × the Slicer
//! radius and smoothed with a 5-point running median. At a junction the joining end takes
//! the smaller of its own and its parent's radius there, so a branch's end sphere never
//! bulges out of the vessel it joins (a pocket that would trap a device tip).

use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh;

use super::{AnatomyError, Branch, TriangleMesh, Vec3};

/// Builds parry's ray-cast structure (BVH) for a mesh.
pub(crate) fn trimesh(
    mesh: &TriangleMesh,
    path: &std::path::Path,
) -> Result<TriMesh, AnatomyError> {
    let vertices = mesh
        .vertices
        .iter()
        .map(|v| Vector::new(v.x as f32, v.y as f32, v.z as f32))
        .collect();
    TriMesh::new(vertices, mesh.triangles.clone()).map_err(|e| AnatomyError::Invalid {
        path: path.to_path_buf(),
        cause: format!("cannot build a triangle mesh: {e}"),
    })
}

/// Mesh-measured radii for one branch (mm), one per centreline point.
pub(crate) fn mesh_radii(branch: &Branch, mesh: &TriMesh, rays: usize) -> Vec<f64> {
    let n = branch.points.len();
    let raw: Vec<f64> = (0..n)
        .map(|i| {
            let (prev, next) = (i.saturating_sub(1), (i + 1).min(n - 1));
            let tangent = (branch.points[next] - branch.points[prev]).normalize();
            let u = tangent
                .cross(&if tangent.x.abs() < 0.9 {
                    Vec3::x()
                } else {
                    Vec3::y()
                })
                .normalize();
            let w = tangent.cross(&u);
            let r0 = branch.radii[i];
            let max = 3.0 * r0 + 5.0;
            let p = branch.points[i];
            let origin = Vector::new(p.x as f32, p.y as f32, p.z as f32);
            let mut hits: Vec<f64> = (0..rays)
                .filter_map(|k| {
                    let th = k as f64 * std::f64::consts::TAU / rays as f64;
                    let d = u * th.cos() + w * th.sin();
                    let ray = Ray::new(origin, Vector::new(d.x as f32, d.y as f32, d.z as f32));
                    mesh.cast_local_ray(&ray, max as f32, false).map(f64::from)
                })
                .collect();
            if hits.len() * 2 < rays {
                return r0;
            }
            hits.sort_by(f64::total_cmp);
            hits[hits.len() / 2].clamp(r0, 3.0 * r0)
        })
        .collect();
    (0..n)
        .map(|i| {
            let mut win: Vec<f64> = raw[i.saturating_sub(2)..(i + 3).min(n)].to_vec();
            win.sort_by(f64::total_cmp);
            win[win.len() / 2]
        })
        .collect()
}
