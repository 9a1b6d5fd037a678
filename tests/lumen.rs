//! Lumen wall queries on synthetic tubes and on kcl-mt.

use std::path::Path;

use mtnav::anatomy::{Anatomy, AnatomyConfig, Branch, Vec3};
use mtnav::lumen::Lumen;

fn synthetic(branches: Vec<Branch>) -> Anatomy {
    let toml = "id = \"synthetic\"\ncenterlines = \".\"\n[frame]\nremap = [[1.0,0.0,0.0],[0.0,1.0,0.0],[0.0,0.0,1.0]]\n\
                [insertion]\npoint_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 1.0]\n[fluoroscopy]\nrot_z_deg = 0.0\nrot_x_deg = 0.0\n";
    let cfg = AnatomyConfig::parse(Path::new("synthetic.toml"), toml).unwrap();
    Anatomy::from_branches(Path::new("synthetic.toml"), cfg, branches).unwrap()
}

fn tube(name: &str, a: Vec3, b: Vec3, r: f64) -> Branch {
    let n = ((b - a).norm() / 1.0).ceil() as usize;
    let pts: Vec<Vec3> = (0..=n)
        .map(|k| a + (b - a) * (k as f64 / n as f64))
        .collect();
    Branch::new(name.into(), pts.clone(), vec![r; pts.len()])
}

#[test]
fn straight_tube_depth_penetration_and_normal() {
    let r = 2.0;
    let a = synthetic(vec![tube(
        "t",
        Vec3::zeros(),
        Vec3::new(0.0, 0.0, 100.0),
        r,
    )]);
    let lumen = Lumen::new(&a);
    // On the centreline: depth = -radius.
    for z in [10.0, 50.3, 87.9] {
        let (d, _) = lumen.signed_distance(&Vec3::new(0.0, 0.0, z));
        assert!((d + r).abs() < 1e-4, "depth {d}");
    }
    // 1 mm outside the wall, in several directions: penetration 1 mm and the outward normal.
    for k in 0..8 {
        let th = k as f64 * std::f64::consts::TAU / 8.0;
        let dir = Vec3::new(th.cos(), th.sin(), 0.0);
        let p = Vec3::new(0.0, 0.0, 42.0) + dir * (r + 1.0);
        let c = lumen.query(&p, 0.0);
        assert!(
            (c.penetration - 1.0).abs() < 0.05,
            "penetration {}",
            c.penetration
        );
        assert!(
            c.normal.dot(&dir) > 0.999,
            "normal {:?} vs {:?}",
            c.normal,
            dir
        );
        assert!((c.wall_point - (Vec3::new(0.0, 0.0, 42.0) + dir * r)).norm() < 1e-6);
        // A device of radius 0.5 mm 1 mm inside the wall has 0.5 mm clearance.
        let inside = Vec3::new(0.0, 0.0, 42.0) + dir * (r - 1.0);
        assert!((lumen.query(&inside, 0.5).penetration + 0.5).abs() < 1e-6);
    }
}

#[test]
fn points_in_a_bifurcation_are_inside_the_union() {
    let j = Vec3::new(0.0, 0.0, 50.0);
    let a = synthetic(vec![
        tube("a_trunk", Vec3::zeros(), j, 3.0),
        tube("b_left", j, Vec3::new(-30.0, 0.0, 90.0), 2.0),
        tube("c_right", j, Vec3::new(30.0, 0.0, 90.0), 2.0),
    ]);
    let lumen = Lumen::new(&a);
    let probes = [
        j,
        j + Vec3::new(0.0, 0.0, 2.0),
        j + Vec3::new(-3.0, 0.0, 4.0),
        j + Vec3::new(3.0, 0.0, 4.0),
        j + Vec3::new(-1.5, 1.0, 1.0),
    ];
    for p in probes {
        let (d, _) = lumen.signed_distance(&p);
        assert!(d < 0.0, "{p:?} inside the union, got {d}");
    }
    // Between the two daughters, far from both, is outside.
    let (d, _) = lumen.signed_distance(&Vec3::new(0.0, 0.0, 80.0));
    assert!(d > 0.0);
}

#[test]
fn kcl_grid_matches_exact_scan_and_centrelines_are_inside() {
    let a = Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).unwrap();
    let lumen = Lumen::new(&a);
    let mut worst: f64 = 0.0;
    let mut n = 0;
    for b in &a.branches {
        for (i, (p, &r)) in b.points.iter().zip(&b.radii).enumerate() {
            let (d, _) = lumen.signed_distance(p);
            assert!(d <= -0.5 * r, "{} point {i}: {d}", b.name);
            // Probe near the wall in a few directions and compare with the exact scan.
            for k in 0..6 {
                let th = k as f64 * 1.047 + i as f64;
                let dir = Vec3::new(th.cos(), th.sin(), 0.3 * (th * 2.0).sin()).normalize();
                for off in [-1.0, 0.0, 0.8, 2.0] {
                    let q = p + dir * (r + off);
                    let fast = lumen.signed_distance(&q).0;
                    worst = worst.max((fast - lumen.signed_distance_exact(&q)).abs());
                    n += 1;
                }
            }
        }
    }
    assert!(n > 10_000);
    assert!(worst < 1e-3, "grid vs exact: worst {worst} mm");
}

#[test]
fn kcl_lumen_agrees_with_the_mesh() {
    let a = Anatomy::load(Path::new("configs/anatomy/kcl-mt.toml")).unwrap();
    let lumen = Lumen::new(&a);
    let mesh = a.load_mesh().unwrap().unwrap();
    let agree = lumen.agreement(&mesh.vertices);
    assert_eq!(agree.vertices, 1786);
    // The mesh-calibrated tubes sit within ~1 mm of the mesh vertices (median).
    assert!(agree.median_mm < 1.5, "{agree:?}");
}
